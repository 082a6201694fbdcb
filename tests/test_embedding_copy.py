"""Embedding-wrapped envs copy like the envs: pickle, cloudpickle and deepcopy of the kernel, the
cache and every wrapper over every registered id, continuing bit-identically."""  # noqa: D205

from __future__ import annotations

import copy
import pickle

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
from test_letter import same

import rad_envs  # noqa: F401  (registers the ids)
from rad_envs import RADSampler, _core
from rad_envs.embedding import (
    EmbeddingCache,
    Encoder,
    RadEmbeddingVectorWrapper,
    RadEmbeddingWrapper,
)
from rad_envs.embedding.encoder import KERNEL_WEIGHTS
from rad_envs.sb3.observation import FlatObservation

GYM_IDS = ["RadBisim-v0", "RadLetter-v0", "RadToken-v0"]
COPIES = {
    "pickle": lambda x: pickle.loads(pickle.dumps(x)),
    "cloudpickle": lambda x: cloudpickle.loads(cloudpickle.dumps(x)),
    "deepcopy": copy.deepcopy,
}
WRAPPERS = {
    "RadEmbeddingWrapper": RadEmbeddingWrapper,
    "FlatObservation": lambda env: FlatObservation(env, embedding=True),
}


def test_the_gym_ids_are_every_registered_id():
    registered = sorted(
        i for i, s in gym.registry.items() if str(s.entry_point).startswith("rad_envs.")
    )
    assert registered == GYM_IDS


def test_the_kernel_pickles_with_its_exact_weights():
    rng = np.random.default_rng(0)
    k, hid, heads, dim = 5, 8, 2, 4
    shapes = [(4, hid), (k + 8, hid), (5 * hid, heads * hid), (3 * hid, heads * hid), (hid, 1)]
    arrays = [rng.standard_normal(s).astype(np.float32) for s in [*shapes, (hid, dim)]]
    kernel = _core.Encoder(k, hid, heads, dim, 3, *arrays)
    given = [x.copy() for x in arrays]
    arrays[0][0, 0] = 99.0  # the kernel keeps its own copy of what it was built from
    for how, copy_of in COPIES.items():
        twin = copy_of(kernel)
        cls, args = twin.__reduce__()
        assert cls is _core.Encoder and args[:5] == (k, hid, heads, dim, 3), how
        for x, kept in zip(given, args[5:], strict=True):
            assert kept.dtype == np.float32 and kept.shape == x.shape
            assert kept.tobytes() == x.tobytes()
        batch = RADSampler(n_tokens=k).sample_batch(16, seed=1)
        t, a, n = batch.transitions, batch.accepting, batch.n_states
        assert twin.embed(t, a, n).tobytes() == kernel.embed(t, a, n).tobytes()


@pytest.mark.parametrize("how", COPIES)
def test_the_numpy_encoder_and_the_cache_copy_exactly(how):
    enc = Encoder.pretrained(n_tokens=7)  # a restricted encoder: its own weights
    cache = EmbeddingCache(enc)
    batch = RADSampler(n_tokens=7).sample_batch(64, seed=0)
    z = cache(batch)
    twin = COPIES[how](cache)
    assert (twin.hits, twin.misses, len(twin)) == (cache.hits, cache.misses, len(cache))
    for name in KERNEL_WEIGHTS:
        assert twin.encoder.weights[name].tobytes() == enc.weights[name].tobytes()
    assert twin(batch).tobytes() == z.tobytes()
    assert twin.hits == cache.hits + 64  # served from the copied table
    other = RADSampler(n_tokens=7).sample_batch(8, seed=5)
    assert twin(other).tobytes() == enc.embed_batch(other).tobytes()
    assert len(twin) > len(cache)  # the copy's table is its own


@pytest.mark.parametrize("env_id", GYM_IDS)
@pytest.mark.parametrize("wrapper", WRAPPERS)
@pytest.mark.parametrize("how", COPIES)
def test_a_copied_embedding_env_continues_bit_identically(env_id, wrapper, how):
    env = WRAPPERS[wrapper](gym.make(env_id))
    rng = np.random.default_rng(0)
    env.reset(seed=3)
    for _ in range(40):  # mid-episode, the cache filled and the generators advanced
        if any(env.step(int(rng.integers(env.action_space.n)))[2:4]):
            env.reset()
    twin = COPIES[how](env)
    for _ in range(150):
        a = int(rng.integers(env.action_space.n))
        x, y = env.step(a), twin.step(a)
        same(x[0], y[0])
        assert x[1:] == y[1:]
        if x[2] or x[3]:
            same(env.reset()[0], twin.reset()[0])


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_a_pickled_embedding_vector_env_continues_bit_identically(env_id):
    venv = RadEmbeddingVectorWrapper(gym.make_vec(env_id, num_envs=3))
    venv.reset(seed=1)
    rng = np.random.default_rng(2)
    for _ in range(20):
        venv.step(rng.integers(venv.single_action_space.n, size=3))
    twin = pickle.loads(pickle.dumps(venv))
    for _ in range(80):
        a = rng.integers(venv.single_action_space.n, size=3)
        x, y = venv.step(a), twin.step(a)
        same(x[0], y[0])
        for u, v in zip(x[1:4], y[1:4], strict=True):
            np.testing.assert_array_equal(u, v)


def test_a_used_torch_encoder_pickles():
    torch = pytest.importorskip("torch")
    from rad_envs.torchrl.encoder import RadEncoder

    enc = RadEncoder.pretrained(n_tokens=10)
    batch = RADSampler().sample_batch(8, seed=0)
    with torch.no_grad():
        z = enc.embed_numpy(batch)  # builds (and keeps) the Rust kernel
    twin = pickle.loads(pickle.dumps(enc))
    with torch.no_grad():
        assert twin.embed_numpy(batch).tobytes() == z.tobytes()
