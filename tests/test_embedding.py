import gymnasium
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from _scripts import run_without_torch  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.vector import AutoresetMode, SyncVectorEnv  # noqa: E402
from torchrl.envs import GymWrapper, TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from rad_envs import DFA, DFABatch, RADSampler, ReachSampler  # noqa: E402
from rad_envs.embedding import (  # noqa: E402
    EmbeddingCache,
    Encoder,
    RadEmbeddingVectorWrapper,
    RadEmbeddingWrapper,
)
from rad_envs.spaces import task_space  # noqa: E402
from rad_envs.torchrl.embedding import RadEmbedding  # noqa: E402
from rad_envs.torchrl.encoder import RadEncoder  # noqa: E402


class TaskEnv(gymnasium.Env):
    """A tiny DFA-solving env from a sampler: the action is a token; ±1 on accept/reject."""

    metadata = {"render_modes": []}

    def __init__(self, sampler=None, max_steps=8):
        self.sampler = sampler or ReachSampler(max_size=5)
        self.max_steps = max_steps
        S, K = self.sampler.max_states, self.sampler.n_tokens
        self.observation_space = gymnasium.spaces.Dict(
            {"task": task_space(S, K), "t": gymnasium.spaces.Box(0, max_steps, (), np.int64)}
        )
        self.action_space = gymnasium.spaces.Discrete(K)

    def _obs(self):
        b = DFABatch.from_dfas([self.dfa], max_states=self.sampler.max_states)
        task = {"transitions": b.transitions[0], "accepting": b.accepting[0]}
        task["n_states"] = b.n_states[0].copy()
        return {"task": task, "t": np.array(self.t, np.int64)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.dfa = self.sampler.sample(int(self.np_random.integers(2**31)))
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.dfa = self.dfa.advance(int(action))
        self.t += 1
        r = float(self.dfa.reward())
        return self._obs(), r, r != 0, self.t >= self.max_steps, {}


@pytest.fixture(scope="module")
def encoder():
    torch.manual_seed(0)
    return RadEncoder().eval()


def _as_obs(batch):
    return {
        "transitions": batch.transitions,
        "accepting": batch.accepting,
        "n_states": batch.n_states,
    }


def test_cache_is_exact_and_counts_hits(encoder):
    cache = EmbeddingCache(encoder)
    batch = RADSampler().sample_batch(64, seed=0)
    with torch.no_grad():
        want = encoder(batch)
    z = cache(_as_obs(batch))
    assert isinstance(z, np.ndarray) and np.array_equal(z, want.numpy())
    distinct = len(np.unique(batch.transitions.reshape(64, -1), axis=0))
    assert len(cache) <= distinct and cache.misses == 64 and cache.hits == 0
    assert np.array_equal(cache(batch), want)  # a DFABatch works too, all hits now
    assert cache.hits == 64 and cache.hit_rate == 0.5
    # torch tensors and leading dims
    tobs = {k: torch.from_numpy(v).reshape(4, 16, *v.shape[1:]) for k, v in _as_obs(batch).items()}
    assert np.array_equal(cache(tobs), want.reshape(4, 16, 32))


def test_cache_bisimilar_copies_share_the_entry(encoder):
    cache = EmbeddingCache(encoder)
    d = RADSampler().sample(3)
    # the same DFA with an unreachable extra state and shuffled ids, canonicalised by from_dfas
    n = d.n_states
    t = np.vstack([d.transitions, np.zeros((1, 10), np.int64)])
    perm = np.random.default_rng(0).permutation(n + 1)
    relabelled = np.empty_like(t)
    relabelled[perm] = perm[t]
    copy = DFA(relabelled, np.append(d.accepting, False)[np.argsort(perm)], start=int(perm[0]))
    cache(DFABatch.from_dfas([d], max_states=10))
    z = cache(DFABatch.from_dfas([copy], max_states=10))
    assert cache.hits == 1 and len(cache) == 1
    with torch.no_grad():
        assert np.array_equal(z, encoder([d]))


def test_cache_eviction_keeps_results_exact(encoder):
    cache = EmbeddingCache(encoder, max_entries=10)
    with torch.no_grad():
        for seed in range(4):
            batch = RADSampler().sample_batch(8, seed=seed)
            assert np.array_equal(cache(batch), encoder(batch))
            assert len(cache) <= 10


def test_cache_rejects_bad_input(encoder):
    cache = EmbeddingCache(encoder)
    obs = _as_obs(RADSampler(n_tokens=12).sample_batch(2, seed=0))
    with pytest.raises(ValueError, match="12 tokens, the encoder was built for 10"):
        cache(obs)
    obs = _as_obs(RADSampler().sample_batch(2, seed=0))
    with pytest.raises(TypeError, match="transitions: expected dtype uint8"):
        cache({**obs, "transitions": obs["transitions"].astype(np.int32)})
    with pytest.raises(TypeError, match="n_states: expected dtype int64"):
        cache({**obs, "n_states": obs["n_states"].astype(np.int32)})
    with pytest.raises(KeyError, match="n_states"):
        cache({"transitions": obs["transitions"], "accepting": obs["accepting"]})


# check_env warns that it is given a wrapped env; checking the wrapper is the point here
@pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")
def test_gymnasium_wrapper_passes_check_env(encoder):
    env = RadEmbeddingWrapper(TaskEnv(), encoder=encoder)
    box = env.observation_space["task"]
    assert box.shape == (32,) and box.dtype == np.float32 and np.all(box.high > 0)
    np.testing.assert_array_equal(box.low, -box.high)
    assert env.observation_space["t"] == TaskEnv().observation_space["t"]
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=1)
    raw, _ = env.unwrapped.reset(seed=1)
    with torch.no_grad():
        want = encoder(raw["task"]).numpy()
    np.testing.assert_array_equal(obs["task"], want)
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
    assert 0 < env.hit_rate < 1


def test_gymnasium_wrapper_errors(encoder):
    with pytest.raises(ValueError, match="12 tokens, the encoder was built for 10"):
        RadEmbeddingWrapper(TaskEnv(ReachSampler(n_tokens=12)), encoder=encoder)
    with pytest.raises(ValueError, match="'t' is not a task entry"):
        RadEmbeddingWrapper(TaskEnv(), encoder=encoder, keys=["t"])


def test_vector_wrapper_batches_lookups(encoder):
    vec = SyncVectorEnv([TaskEnv for _ in range(4)])
    env = RadEmbeddingVectorWrapper(vec, encoder=encoder)
    assert env.single_observation_space["task"].shape == (32,)
    assert env.observation_space["task"].shape == (4, 32)
    obs, _ = env.reset(seed=3)
    raw, _ = vec.reset(seed=3)
    with torch.no_grad():
        np.testing.assert_array_equal(obs["task"], encoder(raw["task"]).numpy())
    for _ in range(10):
        obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
    same = SyncVectorEnv([TaskEnv for _ in range(2)], autoreset_mode=AutoresetMode.SAME_STEP)
    with pytest.raises(ValueError, match="NEXT_STEP or DISABLED"):
        RadEmbeddingVectorWrapper(same, encoder=encoder)


def test_torchrl_transform_specs_reset_and_step(encoder):
    base = GymWrapper(TaskEnv())
    env = TransformedEnv(base, RadEmbedding(["task"], encoder=encoder))
    spec = env.observation_spec
    assert spec["task"].shape == (32,) and spec["task"].dtype == torch.float32
    assert "t" in spec.keys()
    check_env_specs(env, seed=0)
    td = env.reset()
    assert td["task"].shape == (32,)  # applied on reset too
    roll = env.rollout(6, break_when_any_done=False)
    assert roll["next", "task"].shape == (6, 32)
    # the embeddings are the encoder's
    raw = base.rollout(3, break_when_any_done=False)
    with torch.no_grad():
        want = encoder(raw["next", "task"])
    t = RadEmbedding(["task"], encoder=encoder)
    got = t(raw["next"].clone())["task"]
    assert torch.equal(got, want)


def test_torchrl_transform_out_keys_and_errors(encoder):
    env = TransformedEnv(GymWrapper(TaskEnv()), RadEmbedding(["task"], ["z"], encoder=encoder))
    assert "z" in env.observation_spec.keys() and "task" not in env.observation_spec.keys()
    check_env_specs(env, seed=1)
    wide = GymWrapper(TaskEnv(ReachSampler(n_tokens=12)))
    with pytest.raises(ValueError, match="12 tokens"):  # when attached, not at the first step
        TransformedEnv(wide, RadEmbedding(["task"], encoder=encoder))


@pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")
def test_wrappers_on_the_bisimulation_game(encoder):
    from rad_envs.envs.bisim import BisimEnv

    check_env(RadEmbeddingWrapper(BisimEnv(), encoder=encoder), skip_render_check=True)
    env = RadEmbeddingWrapper(gymnasium.make("RadBisim-v0"), encoder=encoder)
    assert env.keys == ["left", "right"]  # every task entry, found automatically
    assert env.observation_space["left"].shape == (32,)
    obs, _ = env.reset(seed=0)
    raw = env.unwrapped.reset(seed=0)[0]
    with torch.no_grad():
        np.testing.assert_array_equal(obs["right"], encoder(raw["right"]).numpy())
    vec = gymnasium.make_vec("RadBisim-v0", num_envs=8)
    venv = RadEmbeddingVectorWrapper(vec, encoder=encoder)
    obs, _ = venv.reset(seed=1)
    assert obs["left"].shape == (8, 32) and venv.observation_space.contains(obs)
    for _ in range(20):
        obs, *_ = venv.step(venv.action_space.sample())
        assert venv.observation_space.contains(obs)
    assert venv.hit_rate > 0


def test_torchrl_transform_on_the_native_bisim_env(encoder):
    from rad_envs.torchrl.bisim import BisimTorchEnv

    env = TransformedEnv(BisimTorchEnv(4, seed=0), RadEmbedding(["left", "right"], encoder=encoder))
    check_env_specs(env, seed=0)
    roll = env.rollout(10, break_when_any_done=False)
    assert roll["left"].shape == (4, 10, 32) and roll["next", "right"].shape == (4, 10, 32)
    assert env.transform.hit_rate > 0


def test_default_encoder_is_the_shipped_one():
    from rad_envs.torchrl.bisim import BisimTorchEnv

    td = TransformedEnv(BisimTorchEnv(2, seed=0), RadEmbedding(["left", "right"])).reset()
    raw = BisimTorchEnv(2, seed=0).reset()
    with torch.no_grad():
        want = RadEncoder.pretrained()(raw["left"])
    assert torch.equal(td["left"], want)


def test_cache_shared_by_threads_returns_each_dfas_own_embedding(encoder):
    import threading

    batches = [RADSampler().sample_batch(64, seed=s) for s in range(8)]
    with torch.inference_mode():
        want = [encoder.embed_batch(b) for b in batches]
    for max_entries in (1_000_000, 300):  # 300: clears race with lookups too
        cache = EmbeddingCache(encoder, max_entries=max_entries)
        errors = []

        def work(j, cache=cache, errors=errors):
            for _ in range(6):
                for i in range(j, j + 8):
                    z = cache(batches[i % 8])
                    if not np.array_equal(z, want[i % 8]):
                        errors.append(i % 8)

        threads = [threading.Thread(target=work, args=(j,)) for j in range(4)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        assert not errors, f"wrong embeddings for batches {sorted(set(errors))}"
        for i in range(8):  # and the cache is not left corrupted
            assert np.array_equal(cache(batches[i]), want[i])
        assert cache.hits + cache.misses == 4 * 6 * 8 * 64 + 8 * 64


def test_numpy_encoder_matches_the_torch_encoder_bitwise():
    batch = RADSampler().sample_batch(64, seed=3)
    for name in ("rad-12", "rad-paper"):
        for k in (10, 4):
            want = RadEncoder.pretrained(name, n_tokens=k)
            got = Encoder.pretrained(name, n_tokens=k)
            b = RADSampler(n_tokens=k).sample_batch(64, seed=3) if k != 10 else batch
            with torch.no_grad():
                assert np.array_equal(got.embed_batch(b), want.embed_batch(b).numpy())
            assert np.array_equal(got.bound, want.bound)


def test_shared_cache_gives_wrapper_and_transform_the_same_embeddings():
    from rad_envs.torchrl.bisim import BisimTorchEnv

    cache = EmbeddingCache(n_tokens=10)
    td = TransformedEnv(BisimTorchEnv(4, seed=5), RadEmbedding(cache=cache)).reset()
    raw = BisimTorchEnv(4, seed=5).reset()
    left = {k: raw["left", k].numpy() for k in ("transitions", "accepting", "n_states")}
    assert np.array_equal(td["left"].numpy(), cache(left)) and cache.hits >= 4
    # The Gymnasium wrapper over the same cache embeds the same pairs identically.
    env = RadEmbeddingWrapper(TaskPairEnv(left), cache=cache)
    assert np.array_equal(env.reset()[0]["left"], td["left"].numpy())
    # And a fresh cache (a fresh numpy encoder) agrees bit for bit.
    assert np.array_equal(EmbeddingCache(n_tokens=10)(left), td["left"].numpy())


class TaskPairEnv(gymnasium.Env):
    """Serves fixed task rows as the ``"left"`` entry, to feed a wrapper known inputs."""

    def __init__(self, left):
        self.left = left
        b, s, k = left["transitions"].shape
        self.observation_space = gymnasium.spaces.Dict({"left": task_space(s, k, (b,))})
        self.action_space = gymnasium.spaces.Discrete(k)

    def reset(self, *, seed=None, options=None):
        return {"left": self.left}, {}

    def step(self, action):
        return {"left": self.left}, 0.0, True, False, {}


def test_embedding_needs_no_torch():
    """The Gymnasium wrappers run in a process where importing torch fails."""
    script = """
import gymnasium as gym
import numpy as np
from rad_envs.embedding import Encoder, RadEmbeddingVectorWrapper, RadEmbeddingWrapper
for env_id in ("RadLetter-v0", "RadToken-v0", "RadBisim-v0"):
    env = RadEmbeddingWrapper(gym.make(env_id))
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs), env_id
        if terminated or truncated:
            obs, _ = env.reset()
venv = RadEmbeddingVectorWrapper(gym.make_vec("RadLetter-v0", num_envs=4))
obs, _ = venv.reset(seed=0)
assert obs["task"].shape == (4, 32) and obs["task"].dtype == np.float32
assert Encoder.pretrained().name == "rad-12"
"""
    run_without_torch(script)


def test_empty_batches_and_wrong_types_are_clear():
    enc = Encoder.pretrained()
    empty = DFABatch.empty(0, 10, 10)
    assert enc.embed_batch(empty).shape == (0, 32)
    assert EmbeddingCache(enc)(empty).shape == (0, 32)
    task = {"transitions": np.zeros((3, 0, 4, 10), np.uint8)}
    task |= {"accepting": np.zeros((3, 0, 4), bool), "n_states": np.ones((3, 0), np.int64)}
    assert EmbeddingCache(enc)(task).shape == (3, 0, 32)
    with pytest.raises(TypeError, match="batch: expected a DFABatch"):
        enc.embed_batch([RADSampler().sample(0)])
    with pytest.raises(TypeError, match="encoder: expected an Encoder, a torch RadEncoder or None"):
        EmbeddingCache(encoder="rad-12")
