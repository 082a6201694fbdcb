"""The native torchrl LetterWorld: specs, partial resets, seeding, equality with the Gym env."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from gymnasium.vector import AutoresetMode  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from rad_envs import DFA  # noqa: E402
from rad_envs.envs import LetterVectorEnv  # noqa: E402
from rad_envs.torchrl.letter import LetterTorchEnv  # noqa: E402


@pytest.mark.parametrize("config", [{}, {"fixed_map": False, "grid_size": 5, "n_letters": 4}])
def test_check_env_specs(config):
    env = LetterTorchEnv(4, **config)
    check_env_specs(env, break_when_any_done="both")
    check_env_specs(env, seed=0)


def test_specs_use_current_class_names_and_batch_shape():
    env = LetterTorchEnv(3)
    assert env.batch_size == torch.Size([3])
    obs = env.observation_spec
    assert isinstance(obs, Composite) and obs.shape == torch.Size([3])
    assert isinstance(obs["grid"], Bounded) and obs["grid"].shape == (3, 13, 7, 7)
    assert obs["grid"].dtype == torch.uint8
    assert isinstance(obs["task"]["accepting"], Binary)
    assert obs["task"]["transitions"].shape == (3, 10, 12)
    assert obs["task"]["n_states"].shape == (3,)
    assert isinstance(env.action_spec, Categorical) and env.action_spec.shape == (3,)
    assert isinstance(env.reward_spec, Unbounded) and env.reward_spec.shape == (3, 1)
    assert env.full_done_spec["truncated"].dtype == torch.bool


def test_partial_reset_resets_only_the_masked_envs():
    # Letters 0, 1 alternating 40 times: no episode ends within these steps.
    table = np.array([[q] * 12 for q in range(81)])
    for q in range(80):
        table[q, q % 2] = q + 1
    long = DFA(table, np.arange(81) == 80)
    env = LetterTorchEnv(4, fixed_map=False, sampler=long, max_states=81)
    env.set_seed(1)
    td = env.reset()
    for a in range(6):
        td["action"] = torch.full((4,), a % 4)
        td = env.step(td)["next"]
    before = td.clone()
    mask = torch.tensor([True, False, False, True]).unsqueeze(-1)
    raw = env._reset(TensorDict({"_reset": mask}, batch_size=[4]))  # returns every env's obs
    assert torch.equal(raw["grid"][1:3], before["grid"][1:3])
    env.set_seed(1)
    td = env.reset()
    for a in range(6):
        td["action"] = torch.full((4,), a % 4)
        td = env.step(td)["next"]
    td["_reset"] = mask  # as collectors do: the current data plus the mask
    out = env.reset(td)
    np.testing.assert_array_equal(env.engine.elapsed(), [0, 6, 6, 0])
    for i in (1, 2):
        assert torch.equal(out["grid"][i], before["grid"][i])
        assert torch.equal(out["task", "transitions"][i], before["task", "transitions"][i])
    assert not out["done"].any()


def test_seeded_rollouts_are_reproducible_and_match_the_gym_vector_env():
    n, steps = 5, 160
    env = LetterTorchEnv(n, max_episode_steps=20)
    env.set_seed(7)
    torch.manual_seed(0)
    td = env.rollout(steps, break_when_any_done=False)
    again = LetterTorchEnv(n, max_episode_steps=20)
    again.set_seed(7)
    torch.manual_seed(0)
    assert torch.equal(
        td["next", "grid"], again.rollout(steps, break_when_any_done=False)["next", "grid"]
    )

    gym_env = LetterVectorEnv(n, autoreset_mode=AutoresetMode.DISABLED, max_episode_steps=20)
    obs, _ = gym_env.reset(seed=7)
    assert td["next", "done"].any()
    for t in range(steps):
        np.testing.assert_array_equal(td["grid"][:, t].numpy(), obs["grid"])
        obs, reward, term, trunc, _ = gym_env.step(td["action"][:, t].numpy())
        np.testing.assert_array_equal(td["next", "grid"][:, t].numpy(), obs["grid"])
        np.testing.assert_array_equal(td["next", "reward"][:, t, 0].numpy(), reward)
        np.testing.assert_array_equal(td["next", "terminated"][:, t, 0].numpy(), term)
        np.testing.assert_array_equal(td["next", "truncated"][:, t, 0].numpy(), trunc)
        done = term | trunc
        if done.any():
            obs, _ = gym_env.reset(options={"reset_mask": done})


def test_step_without_an_action_names_it():
    env = LetterTorchEnv(2)
    td = env.reset()
    with pytest.raises(ValueError, match="action: the step's tensordict has no 'action' entry"):
        env.step(td)
    td["action"] = torch.zeros(2, dtype=torch.float32)
    with pytest.raises(TypeError, match="action: expected integer actions"):
        env.step(td)
    td["action"] = torch.zeros((2, 3), dtype=torch.int64)
    with pytest.raises(ValueError, match="action: expected 2 actions"):
        env.step(td)
