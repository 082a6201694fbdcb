"""The PettingZoo embedding wrappers over every PettingZoo id: the library's API tests, the
embeddings against the encoder on the raw observations, copies, and no torch needed."""  # noqa: D205

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

pettingzoo = pytest.importorskip("pettingzoo")

from _scripts import run_without_torch  # noqa: E402
from pettingzoo.test import api_test, parallel_api_test  # noqa: E402

import rad_envs.pettingzoo  # noqa: E402, F401  (registers the ids)
from rad_envs import DFABatch  # noqa: E402
from rad_envs.embedding import EmbeddingCache, Encoder  # noqa: E402
from rad_envs.pettingzoo.embedding import (  # noqa: E402
    RadEmbeddingAECWrapper,
    RadEmbeddingParallelWrapper,
)
from rad_envs.registration import PETTINGZOO_BUTTONS_ROOMS  # noqa: E402

PZ_IDS = [env_id for env_id, _ in PETTINGZOO_BUTTONS_ROOMS]


def reference(encoder: Encoder, obs: dict) -> np.ndarray:
    """The encoder run directly on one agent's raw task rows (no cache)."""
    t = obs["task"]
    return encoder.embed_batch(DFABatch(t["transitions"], t["accepting"], t["n_states"]))


@pytest.mark.parametrize("env_id", PZ_IDS)
def test_the_wrappers_pass_the_pettingzoo_api_tests(env_id):
    parallel_api_test(RadEmbeddingParallelWrapper(pettingzoo.make("parallel", env_id)), 60)
    api_test(RadEmbeddingAECWrapper(pettingzoo.make("aec", env_id)), num_cycles=60)


@pytest.mark.parametrize("env_id", PZ_IDS)
def test_every_agents_task_is_its_embedding(env_id):
    raw = pettingzoo.make("parallel", env_id)
    par = RadEmbeddingParallelWrapper(pettingzoo.make("parallel", env_id))
    encoder = par.cache.encoder
    assert encoder.name == "rad-12" and encoder.n_tokens == raw.engine.n_tokens
    n_agents = len(raw.possible_agents)
    for a in par.possible_agents:
        space = par.observation_space(a)
        assert space is par.observation_space(a) and space["task"].shape == (n_agents, 32)
        assert space["grid"] == raw.observation_space(a)["grid"]
    x, y = raw.reset(seed=4), par.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(30):
        assert x[1] == y[1]
        for a, obs in x[0].items():
            np.testing.assert_array_equal(y[0][a]["grid"], obs["grid"])
            assert y[0][a]["task"].tobytes() == reference(encoder, obs).tobytes()
            assert par.observation_space(a).contains(y[0][a])
        if not raw.agents:
            break
        actions = {a: int(rng.integers(5)) for a in raw.agents}
        x, y = raw.step(actions), par.step(actions)
        assert x[1:4] == y[1:4]
    np.testing.assert_array_equal(par.state(), raw.state())


@pytest.mark.parametrize("env_id", PZ_IDS[:2])
def test_the_aec_wrapper_observes_the_embedding(env_id):
    raw = pettingzoo.make("aec", env_id)
    aec = RadEmbeddingAECWrapper(pettingzoo.make("aec", env_id))
    raw.reset(seed=2)
    aec.reset(seed=2)
    encoder = aec.cache.encoder
    for agent in raw.agent_iter(40):
        assert aec.agent_selection == agent
        obs, *rest = raw.last()
        mine, *mine_rest = aec.last()
        assert mine_rest == rest
        assert mine["task"].tobytes() == reference(encoder, obs).tobytes()
        action = None if rest[1] or rest[2] else int(raw.action_space(agent).sample())
        raw.step(action)
        aec.step(action)


def test_the_wrappers_share_one_cache_and_reject_other_envs():
    cache = EmbeddingCache(n_tokens=10)
    a = RadEmbeddingParallelWrapper(pettingzoo.make("parallel", "rad/Buttons2-v0"), cache=cache)
    b = RadEmbeddingAECWrapper(pettingzoo.make("aec", "rad/Rooms2-v0"), cache=cache)
    assert a.cache is cache and b.cache is cache
    assert all(e.cache is cache for e in a.embeddings.values())
    with pytest.raises(TypeError, match="env: expected a pettingzoo ParallelEnv"):
        RadEmbeddingParallelWrapper(gym.make("RadLetter-v0"))
    with pytest.raises(TypeError, match="env: expected a pettingzoo AECEnv"):
        RadEmbeddingAECWrapper(pettingzoo.make("parallel", "rad/Buttons2-v0"))
    with pytest.raises(ValueError, match="keys: 'grid' is not a task entry"):
        RadEmbeddingParallelWrapper(pettingzoo.make("parallel", "rad/Buttons2-v0"), keys="grid")
    with pytest.raises(ValueError, match="the encoder was built for 5"):
        small = Encoder.pretrained(n_tokens=5)
        RadEmbeddingParallelWrapper(pettingzoo.make("parallel", "rad/Buttons2-v0"), small)


@pytest.mark.parametrize("env_id", PZ_IDS)
@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_a_copied_wrapper_continues_bit_identically(env_id, how):
    par = RadEmbeddingParallelWrapper(pettingzoo.make("parallel", env_id))
    par.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(5):
        par.step({a: int(rng.integers(5)) for a in par.agents})
    twin = pickle.loads(pickle.dumps(par)) if how == "pickle" else copy.deepcopy(par)
    while par.agents:
        actions = {a: int(rng.integers(5)) for a in par.agents}
        x, y = par.step(actions), twin.step(actions)
        for a in x[0]:
            assert x[0][a]["task"].tobytes() == y[0][a]["task"].tobytes()
            np.testing.assert_array_equal(x[0][a]["grid"], y[0][a]["grid"])
        assert x[1:] == y[1:]
    assert not twin.agents


def test_the_pettingzoo_wrappers_need_no_torch():
    run_without_torch("""
from rad_envs.pettingzoo import buttons_rooms_v0
from rad_envs.pettingzoo.embedding import RadEmbeddingAECWrapper, RadEmbeddingParallelWrapper
par = RadEmbeddingParallelWrapper(buttons_rooms_v0.parallel_env(layout="4rooms_4agents"))
obs, _ = par.reset(seed=0)
assert obs["agent_3"]["task"].shape == (4, 32)
aec = RadEmbeddingAECWrapper(buttons_rooms_v0.env())
aec.reset(seed=0)
assert aec.last()[0]["task"].shape == (2, 32)
""")
