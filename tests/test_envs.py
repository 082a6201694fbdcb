"""Every registered id, Gymnasium and PettingZoo: the library checkers, seeded determinism,
pickling, render modes, Gymnasium's wrappers, torchrl's generic GymEnv, and one contract for the
time limit and the info keys."""

from __future__ import annotations

import copy
import pickle

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import rad_envs  # noqa: F401  (registers the ids)
from rad_envs import CompositionalRADSampler, CompositionalReachAvoidSampler
from rad_envs.envs import EngineVectorEnv
from rad_envs.registration import PETTINGZOO_BUTTONS_ROOMS

GYM_IDS = sorted(
    env_id
    for env_id, spec in gym.registry.items()
    if isinstance(spec.entry_point, str) and spec.entry_point.startswith("rad_envs.")
)
PZ_IDS = [env_id for env_id, _ in PETTINGZOO_BUTTONS_ROOMS]
INFO_KEYS = {"label", "task_changed", "success"}
# The ids that take conjunction tasks, with a compositional sampler over their alphabet.
CONJUNCTION_GYM = {
    "RadLetter-v0": lambda: CompositionalRADSampler(n_tokens=12),
    "RadToken-v0": lambda: CompositionalRADSampler(n_tokens=10, max_size=5),
}


def conjunction_sampler(env_id: str):
    """A compositional sampler for ``env_id`` (the PettingZoo maps have 10 tokens)."""
    if env_id in CONJUNCTION_GYM:
        return CONJUNCTION_GYM[env_id]()
    return CompositionalReachAvoidSampler(n_tokens=10, max_conjuncts=3)


def test_the_registry_holds_every_family():
    assert GYM_IDS == ["RadBisim-v0", "RadLetter-v0", "RadToken-v0"]


def same(a, b) -> None:
    """Exact equality of nested observations (dicts of arrays), dtypes included."""
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            same(a[k], b[k])
    else:
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)


def rollout(env, seed: int, steps: int, action_seed: int = 0) -> list:
    """``steps`` steps with seeded random actions, resetting after each episode."""
    rng = np.random.default_rng(action_seed)
    n = int(env.action_space.n)
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(int(rng.integers(n)))
        out.append((obs, r, term, trunc, info))
        if term or trunc:
            out.append(env.reset())
    return out


def same_rollouts(a: list, b: list) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        same(x[0], y[0])
        assert x[1:] == y[1:]


# --- Gymnasium ids -------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_check_env_and_every_render_mode(env_id):
    check_env(gym.make(env_id).unwrapped, skip_render_check=False)
    for mode in gym.make(env_id).metadata["render_modes"]:
        env = gym.make(env_id, render_mode=mode)
        env.reset(seed=0)
        frame = env.render()
        if mode == "rgb_array":
            assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
        else:
            assert isinstance(frame, str) and frame


def flat(obs) -> np.ndarray:
    """Every array of an observation, concatenated."""
    if isinstance(obs, dict):
        return np.concatenate([flat(obs[k]) for k in sorted(obs)])
    return np.asarray(obs, np.int64).ravel()


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_same_seed_same_rollout(env_id):
    same_rollouts(rollout(gym.make(env_id), 5, 300), rollout(gym.make(env_id), 5, 300))
    first = [flat(step[0]) for step in rollout(gym.make(env_id), 5, 50)]
    other = [flat(step[0]) for step in rollout(gym.make(env_id), 6, 50)]
    assert any(not np.array_equal(x, y) for x, y in zip(first, other, strict=False))


@pytest.mark.parametrize("env_id", GYM_IDS)
@pytest.mark.parametrize("how", ["pickle", "cloudpickle", "deepcopy"])
def test_a_copied_env_continues_bit_identically(env_id, how):
    env = gym.make(env_id)
    rollout(env, 3, 57)  # mid-episode, generators advanced
    copied = {
        "pickle": lambda e: pickle.loads(pickle.dumps(e)),
        "cloudpickle": lambda e: cloudpickle.loads(cloudpickle.dumps(e)),
        "deepcopy": copy.deepcopy,
    }[how](env)
    rng = np.random.default_rng(1)
    for _ in range(200):
        a = int(rng.integers(env.action_space.n))
        x, y = env.step(a), copied.step(a)
        same(x[0], y[0])
        assert x[1:] == y[1:]
        if x[2] or x[3]:
            same(env.reset()[0], copied.reset()[0])


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_info_keys_are_the_same_everywhere_and_on_every_step(env_id):
    env = gym.make(env_id)
    _, info = env.reset(seed=0)
    assert set(info) == INFO_KEYS
    for step in rollout(env, 0, 120)[1:]:
        assert set(step[-1]) == INFO_KEYS
    venv = gym.make_vec(env_id, num_envs=3)
    _, infos = venv.reset(seed=0)
    assert set(infos) == INFO_KEYS | {f"_{k}" for k in INFO_KEYS}
    for _ in range(60):
        *_, infos = venv.step(venv.action_space.sample())
        assert set(infos) == INFO_KEYS | {f"_{k}" for k in INFO_KEYS}


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_gymnasium_wrappers(env_id):
    env = gym.wrappers.RecordEpisodeStatistics(gym.make(env_id, max_episode_steps=7))
    env = gym.wrappers.FlattenObservation(env)
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space and obs.ndim == 1
    lengths = []
    for _ in range(40):
        obs, _, term, trunc, info = env.step(env.action_space.sample())
        assert obs in env.observation_space
        if term or trunc:
            lengths.append(info["episode"]["l"])
            env.reset()
    assert lengths and max(lengths) <= 7
    venv = gym.wrappers.vector.RecordEpisodeStatistics(gym.make_vec(env_id, num_envs=4))
    venv.reset(seed=0)
    ended = 0
    for _ in range(150):
        *_, info = venv.step(venv.action_space.sample())
        ended += int(info.get("_episode", np.zeros(4, bool)).sum())
    assert ended > 0


@pytest.mark.parametrize("env_id", GYM_IDS)
@pytest.mark.parametrize("limit", [None, 3, 250])
def test_max_episode_steps_is_honoured_by_make_and_make_vec(env_id, limit):
    kwargs = {} if limit is None else {"max_episode_steps": limit}
    want = gym.spec(env_id).max_episode_steps if limit is None else limit
    env = gym.make(env_id, **kwargs)
    venv = gym.make_vec(env_id, num_envs=2, **kwargs)
    assert isinstance(venv, EngineVectorEnv)  # the native vector env, not a SyncVectorEnv
    assert venv.engine.max_episode_steps == want
    assert env.spec.max_episode_steps == want
    assert env.unwrapped.engine.max_episode_steps is None  # the TimeLimit wrapper decides


@pytest.mark.parametrize("env_id", GYM_IDS)
@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_native_vector_env_equals_the_sync_vector_env(env_id, mode):
    n = 3
    native = gym.make_vec(env_id, num_envs=n, autoreset_mode=mode)
    limit = native.engine.max_episode_steps
    # Env i of the native env replays the single env of stream index i, given the same limit.
    sync = gym.vector.SyncVectorEnv(
        [
            lambda i=i: type(gym.make(env_id).unwrapped)(env_index=i, max_episode_steps=limit)
            for i in range(n)
        ],
        autoreset_mode=mode,
    )
    same(native.reset(seed=4)[0], sync.reset(seed=[4] * n)[0])
    lockstep(native, sync, mode, np.random.default_rng(0))


def lockstep(native, sync, mode: AutoresetMode, rng, steps: int = 120) -> None:
    """Steps both vector envs alike, comparing every output (resetting ended envs by mask when
    autoreset is disabled).
    """  # noqa: D205
    n = native.num_envs
    for _ in range(steps):
        a = rng.integers(native.single_action_space.n, size=n)
        x, y = native.step(a), sync.step(a)
        same(x[0], y[0])
        for u, v in zip(x[1:4], y[1:4], strict=True):
            np.testing.assert_array_equal(u, v)
        for key in INFO_KEYS:
            np.testing.assert_array_equal(x[4][key], y[4][key])
        done = x[2] | x[3]
        if mode == AutoresetMode.DISABLED and done.any():
            same(
                native.reset(options={"reset_mask": done})[0],
                sync.reset(options={"reset_mask": done.copy()})[0],
            )


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_vector_envs_pickle_and_continue(env_id):
    venv = gym.make_vec(env_id, num_envs=4)
    venv.reset(seed=2)
    for _ in range(20):
        venv.step(venv.action_space.sample())
    twin = pickle.loads(pickle.dumps(venv))
    rng = np.random.default_rng(3)
    for _ in range(100):
        a = rng.integers(venv.single_action_space.n, size=4)
        x, y = venv.step(a), twin.step(a)
        same(x[0], y[0])
        np.testing.assert_array_equal(x[1], y[1])


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_async_vector_env_runs_in_worker_processes(env_id):
    # The factories cross the process boundary pickled; "rad_envs:<id>" makes a spawned worker
    # import rad_envs (which registers the ids) before it makes the env.
    venv = gym.vector.AsyncVectorEnv([lambda: gym.make(f"rad_envs:{env_id}")] * 2, context="spawn")
    try:
        venv.reset(seed=0)
        for _ in range(5):
            venv.step(venv.action_space.sample())
    finally:
        venv.close()


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_torchrl_generic_gym_env(env_id):
    pytest.importorskip("torchrl")
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    # torchrl's workers start by spawning: "rad_envs:<id>" makes them import rad_envs.
    check_env_specs(GymEnv(env_id))
    env = GymEnv(f"rad_envs:{env_id}", num_envs=4)
    try:
        check_env_specs(env)
        td = env.rollout(10, break_when_any_done=False)
        assert td["next", "label"].shape == (4, 10)
    finally:
        env.close()


def replays_the_vector_env(td, venv, seed: int) -> None:
    """``td`` (a torchrl rollout after ``set_seed(seed)``) equals ``venv`` stepped by hand."""
    venv.reset(seed=seed)
    obs, _ = venv.reset()  # the rollout's own first reset
    actions = td["action"].argmax(-1).numpy()  # torchrl's one-hot Discrete actions
    for t in range(actions.shape[1]):
        same(obs, as_numpy(td, obs, t))
        obs, reward, term, trunc, _ = venv.step(actions[:, t])
        same(obs, as_numpy(td["next"], obs, t))
        np.testing.assert_array_equal(td["next", "reward"][:, t, 0].numpy(), reward)
        done = term | trunc
        np.testing.assert_array_equal(td["next", "done"][:, t, 0].numpy(), done)
        if done.any():
            obs, _ = venv.reset(options={"reset_mask": done})


def as_numpy(td, like: dict, t: int) -> dict:
    """The entries of ``like`` at rollout step ``t`` of ``td``, as nested numpy arrays."""
    return {
        k: as_numpy(td[k], v, t) if isinstance(v, dict) else td[k][:, t].numpy().reshape(v.shape)
        for k, v in like.items()
    }


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_torchrl_recipe_wraps_the_native_vector_env(env_id):
    """The documented fast path (docs/torchrl.md): GymWrapper over the native vector env."""
    pytest.importorskip("torchrl")
    from torchrl.envs import GymWrapper
    from torchrl.envs.utils import check_env_specs

    def make():
        return gym.make_vec(
            env_id, num_envs=3, vectorization_mode="vector_entry_point", autoreset_mode="Disabled"
        )

    env = GymWrapper(make())
    check_env_specs(env)
    env.set_seed(5)
    td = env.rollout(120, break_when_any_done=False)
    assert td["next", "done"].any()  # episodes ended and were reset inside the rollout
    replays_the_vector_env(td, make(), seed=5)
    from rad_envs.embedding import RadEmbeddingVectorWrapper

    embedded = GymWrapper(RadEmbeddingVectorWrapper(make()))
    check_env_specs(embedded)
    assert embedded.rollout(5)["next", "task" if "task" in td.keys() else "left"].shape[-1] == 32


@pytest.mark.parametrize("env_id", sorted(CONJUNCTION_GYM))
@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_conjunction_tasks_pass_the_checkers_and_replay(env_id, mode):
    sampler = conjunction_sampler(env_id)
    check_env(gym.make(env_id, sampler=sampler).unwrapped, skip_render_check=False)
    env = gym.make(env_id, sampler=sampler)
    assert "n_conjuncts" in env.observation_space["task"].spaces
    same_rollouts(rollout(env, 5, 200), rollout(gym.make(env_id, sampler=sampler), 5, 200))
    n = 3
    native = gym.make_vec(env_id, num_envs=n, autoreset_mode=mode, sampler=sampler)
    limit = native.engine.max_episode_steps
    sync = gym.vector.SyncVectorEnv(
        [
            lambda i=i: type(env.unwrapped)(env_index=i, max_episode_steps=limit, sampler=sampler)
            for i in range(n)
        ],
        autoreset_mode=mode,
    )
    assert native.single_observation_space == sync.single_observation_space
    obs, _ = native.reset(seed=4)
    same(obs, sync.reset(seed=[4] * n)[0])
    assert obs in native.observation_space
    rng = np.random.default_rng(0)
    lockstep(native, sync, mode, rng)
    if mode != AutoresetMode.DISABLED:
        twin = pickle.loads(pickle.dumps(native))
        for _ in range(30):
            a = rng.integers(native.single_action_space.n, size=n)
            same(native.step(a)[0], twin.step(a)[0])


# --- PettingZoo ids ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pettingzoo():
    pz = pytest.importorskip("pettingzoo")
    import rad_envs.pettingzoo  # noqa: F401  (registers the ids)

    return pz


@pytest.mark.parametrize("env_id", PZ_IDS)
def test_pettingzoo_checkers(pettingzoo, env_id):
    from pettingzoo.test import parallel_api_test, parallel_seed_test
    from pettingzoo.test.state_test import test_parallel_env, test_state_space

    parallel_api_test(pettingzoo.make("parallel", env_id), num_cycles=60)
    parallel_seed_test(lambda: pettingzoo.make("parallel", env_id), num_cycles=60)
    par = pettingzoo.make("parallel", env_id)
    test_state_space(par)
    test_parallel_env(par)
    aec = pettingzoo.make("aec", env_id)
    aec.reset(seed=0)
    assert set(aec.infos[aec.agents[0]]) >= INFO_KEYS


@pytest.mark.parametrize("env_id", PZ_IDS)
def test_pettingzoo_checkers_with_conjunction_tasks(pettingzoo, env_id):
    from pettingzoo.test import parallel_api_test, parallel_seed_test
    from pettingzoo.test.state_test import test_parallel_env, test_state_space

    sampler = conjunction_sampler(env_id)
    par = pettingzoo.make("parallel", env_id, sampler=sampler)
    assert par.engine.max_conjuncts == 3
    parallel_api_test(par, num_cycles=60)
    parallel_seed_test(lambda: pettingzoo.make("parallel", env_id, sampler=sampler), num_cycles=60)
    par = pettingzoo.make("parallel", env_id, sampler=sampler)
    test_state_space(par)
    test_parallel_env(par)
    aec = pettingzoo.make("aec", env_id, sampler=sampler)
    aec.reset(seed=0)
    assert set(aec.infos[aec.agents[0]]) >= INFO_KEYS


@pytest.mark.parametrize("env_id", PZ_IDS)
def test_pettingzoo_state_is_the_world_from_above(pettingzoo, env_id):
    par = pettingzoo.make("parallel", env_id)
    par.reset(seed=0)
    layout = par.state_layout()
    state = par.state()
    e = par.engine
    off, shape = layout["planes"]
    planes = state[off : off + int(np.prod(shape))].reshape(shape)
    st = e.state(0)
    k = e.n_tokens
    for j, (r, c) in enumerate(st["positions"]):
        assert planes[2 + k + j, r, c] == 1 and planes[2 + k + j].sum() == 1
    np.testing.assert_array_equal(planes[1], st["blocking"])
    off, shape = layout["n_states"]
    np.testing.assert_array_equal(
        state[off : off + shape[0]], [e.task(0, j).n_states for j in range(e.n_agents)]
    )


@pytest.mark.parametrize("env_id", PZ_IDS)
def test_pettingzoo_env_pickles_and_continues(pettingzoo, env_id):
    par = pettingzoo.make("parallel", env_id)
    par.reset(seed=1)
    for _ in range(5):
        par.step({a: par.action_space(a).sample() for a in par.agents})
    twin = pickle.loads(pickle.dumps(par))
    rng = np.random.default_rng(0)
    while par.agents:
        actions = {a: int(rng.integers(5)) for a in par.agents}
        x, y = par.step(actions), twin.step(actions)
        for a in x[0]:
            same(x[0][a], y[0][a])
        assert x[1:] == y[1:]
    assert not twin.agents


@pytest.mark.parametrize("env_id", PZ_IDS)
def test_pettingzoo_time_limit_has_the_common_name(pettingzoo, env_id):
    assert pettingzoo.make("parallel", env_id, max_episode_steps=9).max_episode_steps == 9
    assert pettingzoo.make("parallel", env_id, max_cycles=8).max_episode_steps == 8
    assert pettingzoo.make("parallel", env_id).max_episode_steps == 100
    with pytest.raises(ValueError, match="two time limits"):
        pettingzoo.make("parallel", env_id, max_cycles=8, max_episode_steps=9)
