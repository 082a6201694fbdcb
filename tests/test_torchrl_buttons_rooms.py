"""torchrl adapter of buttons-and-rooms: specs, the ("agents", ...) layout, resets, seeding."""

import numpy as np
import pytest

torch = pytest.importorskip("torchrl") and pytest.importorskip("torch")

from torchrl.envs.utils import check_env_specs  # noqa: E402

from rad_envs.engines import ButtonsRoomsEngine  # noqa: E402
from rad_envs.torchrl.buttons_rooms import ButtonsRoomsTorchEnv  # noqa: E402


@pytest.mark.parametrize(
    "layout, kw",
    [
        ("2buttons_2agents", {}),
        ("4rooms_4agents", {"finished": "stop", "gamma": 0.99}),
        (None, {"n_agents": 1}),
    ],
)
@pytest.mark.parametrize("num_envs", [1, 5])
def test_check_env_specs(layout, kw, num_envs):
    env = ButtonsRoomsTorchEnv(num_envs, layout, seed=0, max_episode_steps=12, **kw)
    check_env_specs(env)
    check_env_specs(env, break_when_any_done="all")


def test_multi_agent_keys_follow_the_tutorials():
    env = ButtonsRoomsTorchEnv(3, "4buttons_4agents", seed=1)
    assert env.action_key == ("agents", "action")
    assert env.reward_key == ("agents", "reward")
    assert set(env.done_keys) >= {"done", ("agents", "terminated")}
    td = env.rollout(5, break_when_any_done=False)
    assert td.batch_size == (3, 5)
    assert td["next", "agents", "grid"].shape == (3, 5, 4, 28, 9, 17)
    assert td["next", "agents", "task", "transitions"].shape == (3, 5, 4, 4, 5, 10)
    assert td["next", "agents", "reward"].shape == (3, 5, 4, 1)
    assert td["next", "done"].shape == (3, 5, 1)
    assert td["agents", "action"].shape == (3, 5, 4)


def test_matches_the_numpy_engine_through_partial_resets():
    n = 6
    env = ButtonsRoomsTorchEnv(n, "2rooms_2agents", seed=4, max_episode_steps=15)
    ref = ButtonsRoomsEngine(n, "2rooms_2agents", max_episode_steps=15)
    td = env.reset()
    obs = ref.observation(ref.reset(seed=4))
    np.testing.assert_array_equal(td["agents", "grid"].numpy(), obs["grid"])
    rng = np.random.default_rng(0)
    resets = 0
    for _ in range(40):
        actions = rng.integers(0, 5, (n, 2))
        td["agents", "action"] = torch.from_numpy(actions)
        td, td_next = env.step_and_maybe_reset(td)
        out = ref.step(actions, "disabled")
        obs = ref.observation(out)
        np.testing.assert_array_equal(td["next", "agents", "grid"].numpy(), obs["grid"])
        np.testing.assert_array_equal(td["next", "agents", "reward"].numpy()[..., 0], out["reward"])
        np.testing.assert_array_equal(
            td["next", "agents", "terminated"].numpy()[..., 0], out["terminated"]
        )
        done = out["env_terminated"] | out["env_truncated"]
        np.testing.assert_array_equal(td["next", "done"].numpy()[:, 0], done)
        if done.any():
            resets += int(done.sum())
            obs = ref.observation(ref.reset(reset_mask=done))
        # Copies that were not reset carry on from the step's observation.
        np.testing.assert_array_equal(td_next["agents", "grid"].numpy(), obs["grid"])
        np.testing.assert_array_equal(
            td_next["agents", "task", "n_states"].numpy(), obs["task"]["n_states"]
        )
        assert not td_next["done"].any()
        td = td_next
    assert resets >= n


def test_fast_maybe_reset_equals_the_generic_one_and_keeps_terminal_observations():
    from torchrl.envs import EnvBase

    a = ButtonsRoomsTorchEnv(8, "2rooms_2agents", seed=2, max_episode_steps=6)
    b = ButtonsRoomsTorchEnv(8, "2rooms_2agents", seed=2, max_episode_steps=6)
    ta, tb = a.reset(), b.reset()
    gen = torch.Generator().manual_seed(1)
    for _ in range(14):
        actions = torch.randint(0, 5, (8, 2), generator=gen)
        ta["agents", "action"] = actions
        tb["agents", "action"] = actions.clone()
        ta = a.step(ta)
        tb = b.step(tb)
        terminal = ta["next", "agents", "grid"].clone()
        na = a.maybe_reset(a._step_mdp(ta))
        nb = EnvBase.maybe_reset(b, b._step_mdp(tb))
        assert set(na.keys(True, True)) == set(nb.keys(True, True))
        for key in na.keys(True, True):
            assert torch.equal(na[key], nb[key]), key
        assert torch.equal(ta["next", "agents", "grid"], terminal)  # not overwritten
        ta, tb = na, nb


def test_set_seed_fixes_the_rollout():
    def first_tasks(seed):
        env = ButtonsRoomsTorchEnv(4, "2buttons_2agents")
        env.set_seed(seed)
        return env.reset()["agents", "task", "transitions"]

    assert torch.equal(first_tasks(3), first_tasks(3))
    assert not torch.equal(first_tasks(3), first_tasks(4))


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # torchrl's collectors module, on import
def test_collector_runs():
    from torchrl.collectors import Collector

    env = ButtonsRoomsTorchEnv(8, "2buttons_2agents", seed=0)
    collector = Collector(env, None, frames_per_batch=8 * 30, total_frames=8 * 60)
    batches = [b for b in collector]
    collector.shutdown()
    assert len(batches) == 2
    assert batches[0]["next", "agents", "grid"].shape[:2] == (8, 30)


def test_bad_actions_raise():
    env = ButtonsRoomsTorchEnv(2, "2rooms_2agents", seed=0)
    td = env.reset()
    td["agents", "action"] = torch.full((2, 2), 7)
    with pytest.raises(ValueError, match="outside 0..5"):
        env.step(td)
    td["agents", "action"] = torch.full((2, 2), 4)
    env.step(td)


def test_partial_reset_rows_are_valid_under_the_embedding_transform():
    # A masked reset returns every world's current observation, so a transform that reads
    # every row (the RAD embedding validates each DFA) works under TransformedEnv's generic
    # reset path. It used to return uninitialised rows for the worlds not reset.
    from torchrl.envs import TransformedEnv

    from rad_envs.torchrl import RadEmbedding

    base = ButtonsRoomsTorchEnv(6, "2rooms_2agents", seed=4, max_episode_steps=3)
    env = TransformedEnv(base, RadEmbedding([("agents", "task")], [("agents", "task_embedding")]))
    td = env.rollout(12, break_when_any_done=False)
    assert td["next", "agents", "task_embedding"].shape == (6, 12, 2, 2, 32)
    mask = torch.tensor([True, False, True, False, False, False]).unsqueeze(-1)
    before = base.reset()
    out = base._reset(before.set("_reset", mask))
    for key in ("grid", ("task", "transitions"), ("task", "n_states")):
        k = ("agents", *key) if isinstance(key, tuple) else ("agents", key)
        assert torch.equal(out[k][~mask.squeeze(-1)], before[k][~mask.squeeze(-1)]), k
