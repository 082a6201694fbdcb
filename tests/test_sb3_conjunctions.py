"""The Stable-Baselines3 adapter with conjunction tasks: SB3's checker, flat entries, the
embedding against ``Encoder.embed_batch`` on the engine's own tasks, and PPO steps."""

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_checker import check_env  # noqa: E402
from test_sb3 import _dummy, _run_both  # noqa: E402

from rad_envs import CDFABatch, CompositionalRADSampler  # noqa: E402
from rad_envs.embedding import EmbeddingCache, Encoder  # noqa: E402
from rad_envs.sb3 import FlatObservation, RadVecEnv  # noqa: E402
from rad_envs.torchrl.encoder import RadEncoder  # noqa: E402

#: Each id with a compositional sampler over its alphabet.
ALPHABETS = {"RadLetter-v0": 12, "RadBisim-v0": 10, "RadToken-v0": 10}


@pytest.fixture(scope="module")
def encoder():
    """The shipped encoder over 12 tokens with an AND node (seeded), on numpy."""
    enc = RadEncoder.pretrained(n_tokens=12).with_and_node(torch.Generator().manual_seed(0))
    return Encoder(enc.config, enc.state_dict())


def _sampler(env_id):
    return CompositionalRADSampler(n_tokens=ALPHABETS[env_id], max_size=5)


def _cache(encoder, env_id):
    k = ALPHABETS[env_id]
    return EmbeddingCache(encoder if k == encoder.n_tokens else encoder.restricted(k))


@pytest.mark.parametrize("env_id", sorted(ALPHABETS))
@pytest.mark.parametrize("embedding", [False, True])
def test_flat_observation_passes_sb3_check_env(env_id, embedding, encoder):
    base = gym.make(env_id, sampler=_sampler(env_id))
    cache = _cache(encoder, env_id) if embedding else None
    env = FlatObservation(base, embedding=embedding, cache=cache)
    check_env(env, warn=True)  # any warning is an error under the pytest config
    space = env.observation_space
    assert all(len(s.shape) == 1 for s in space.values())
    prefix = "task" if env_id != "RadBisim-v0" else "left"
    if embedding:
        assert space[prefix].shape == (cache.dim,)
    else:
        C, S, K = base.observation_space[prefix]["transitions"].shape
        assert space[f"{prefix}_transitions"].shape == (C * S * K,)
        assert space[f"{prefix}_n_states"].shape == (C,)
        assert space[f"{prefix}_n_conjuncts"].shape == (1,)


def test_embedding_needs_an_and_node_when_wrapping():
    base = gym.make("RadLetter-v0", sampler=_sampler("RadLetter-v0"))
    with pytest.raises(ValueError, match="AND node"):
        FlatObservation(base, embedding=True)  # the shipped default has none
    with pytest.raises(ValueError, match="AND node"):
        RadVecEnv("RadLetter-v0", 2, obs="embedding", sampler=_sampler("RadLetter-v0"))


def test_vec_env_matches_dummy_vec_env_and_embeds_the_engines_tasks(encoder):
    n, env_id = 3, "RadLetter-v0"
    cache = _cache(encoder, env_id)
    kw = {"sampler": _sampler(env_id), "max_episode_steps": 12}
    venv = RadVecEnv(env_id, n, obs="embedding", cache=cache, **kw)
    dummy = _dummy(env_id, n, embedding=True, cache=cache, **kw)
    assert venv.observation_space == dummy.observation_space
    assert _run_both(venv, dummy, n, 40, seed=5).sum() > 0
    flat = RadVecEnv(env_id, n, **kw)
    assert _run_both(flat, _dummy(env_id, n, **kw), n, 40, seed=5).sum() > 0
    venv.seed(7)
    obs, rng = venv.reset(), np.random.default_rng(0)
    for _ in range(15):
        tasks = [venv._engine.task(i) for i in range(n)]
        want = encoder.embed_batch(CDFABatch.from_cdfas(tasks))
        np.testing.assert_array_equal(obs["task"], want)
        # On an end, the observation is the next episode's (autoreset), as the engine's task.
        obs, *_ = venv.step(rng.integers(0, 4, n))


def test_ppo_steps_on_conjunction_tasks(encoder):
    torch.set_num_threads(1)
    env_id = "RadLetter-v0"
    kw = {"sampler": _sampler(env_id), "max_episode_steps": 12}
    for venv in (
        RadVecEnv(env_id, 4, obs="embedding", cache=_cache(encoder, env_id), **kw),
        RadVecEnv(env_id, 4, **kw),
    ):
        model = PPO(
            "MultiInputPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu"
        )
        model.learn(128)
        assert model.num_timesteps == 128
