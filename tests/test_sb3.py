"""The Stable-Baselines3 adapter: SB3's env checker, the VecEnv contract against SB3's own
DummyVecEnv over the single envs, and PPO learning through the adapter."""

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor  # noqa: E402
from stable_baselines3.common.vec_env.base_vec_env import tile_images  # noqa: E402

from rad_envs import ReachSampler  # noqa: E402
from rad_envs.sb3 import FlatObservation, RadVecEnv  # noqa: E402
from rad_envs.sb3.observation import default_cache  # noqa: E402

# Short time limits, so that a few hundred steps see both terminations and truncations.
SHORT = {"RadLetter-v0": 12, "RadBisim-v0": 3, "RadToken-v0": 12}
IDS = list(SHORT)


def _dummy(env_id, n, embedding=False, cache=None, **kwargs):
    def make(i):
        return lambda: FlatObservation(
            gym.make(env_id, env_index=i, **kwargs), embedding=embedding, cache=cache
        )

    return DummyVecEnv([make(i) for i in range(n)])


def _assert_obs_equal(a, b, where):
    assert a.keys() == b.keys(), where
    for k in a:
        assert a[k].dtype == b[k].dtype, (where, k)
        np.testing.assert_array_equal(a[k], b[k], err_msg=f"{where}: {k}")


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("embedding", [False, True])
def test_flat_observation_passes_sb3_check_env(env_id, embedding):
    # warn=True: any warning (nested Dict, odd shapes, ...) is an error under the pytest config.
    env = FlatObservation(gym.make(env_id), embedding=embedding)
    check_env(env, warn=True)
    for space in env.observation_space.values():
        assert len(space.shape) == 1


@pytest.mark.parametrize("env_id", IDS)
def test_vec_env_observes_what_flat_observation_declares(env_id):
    venv = RadVecEnv(env_id, num_envs=3)
    single = FlatObservation(gym.make(env_id))
    assert venv.observation_space == single.observation_space
    assert venv.action_space == single.action_space
    venv.seed(1)
    obs = venv.reset()
    for _ in range(20):
        for k, space in venv.observation_space.items():
            assert obs[k].shape == (3, *space.shape)
            assert all(space.contains(row) for row in obs[k])
        obs, *_ = venv.step(np.array([venv.action_space.sample() for _ in range(3)]))


def _run_both(venv, dummy, n, steps, seed):
    """Steps both with the same random actions; returns the episode-end counts (term, trunc)."""
    rng = np.random.default_rng(seed)
    n_actions = int(venv.action_space.n)
    assert venv.seed(seed) == dummy.seed(seed) == [seed + i for i in range(n)]
    _assert_obs_equal(venv.reset(), dummy.reset(), "reset")
    ends = np.zeros(2, int)
    for t in range(steps):
        actions = rng.integers(0, n_actions, n)
        obs, rew, done, infos = venv.step(actions)
        obs_d, rew_d, done_d, infos_d = dummy.step(actions)
        _assert_obs_equal(obs, obs_d, f"step {t}")
        assert rew.dtype == rew_d.dtype == np.float32 and done.dtype == done_d.dtype == np.bool_
        np.testing.assert_array_equal(rew, rew_d, err_msg=f"step {t}")
        np.testing.assert_array_equal(done, done_d, err_msg=f"step {t}")
        assert len(infos) == n
        for i in range(n):
            if not done[i]:
                assert infos[i] == {}, (t, i)  # only rows that need keys get them
                assert not infos_d[i]["TimeLimit.truncated"]
                continue
            _assert_obs_equal(
                infos[i]["terminal_observation"], infos_d[i]["terminal_observation"], f"{t}/{i}"
            )
            assert infos[i]["TimeLimit.truncated"] == infos_d[i]["TimeLimit.truncated"]
            assert infos[i]["is_success"] == infos_d[i]["success"]
            ends[int(infos[i]["TimeLimit.truncated"])] += 1
    return ends


@pytest.mark.parametrize("env_id", IDS)
def test_vec_env_matches_dummy_vec_env_over_the_single_envs(env_id):
    n, limit = 4, SHORT[env_id]
    venv = RadVecEnv(env_id, num_envs=n, max_episode_steps=limit)
    dummy = _dummy(env_id, n, max_episode_steps=limit)
    ends = _run_both(venv, dummy, n, 150, seed=3)
    assert ends.min() > 0, f"no termination or no truncation seen: {ends}"
    # A reseed in the middle of a run restarts both the same way.
    ends = _run_both(venv, dummy, n, 40, seed=11)
    assert venv.reset_infos == [
        {"label": -1, "task_changed": False, "success": False} for _ in range(n)
    ]


def test_vec_env_embedding_matches_dummy_vec_env():
    # One cache: the embeddings of both sides come from the same lookups.
    n, env_id = 3, "RadLetter-v0"
    cache = default_cache(gym.make(env_id).observation_space)
    venv = RadVecEnv(env_id, num_envs=n, obs="embedding", cache=cache, max_episode_steps=12)
    dummy = _dummy(env_id, n, embedding=True, cache=cache, max_episode_steps=12)
    assert venv.observation_space == dummy.observation_space
    assert venv.observation_space["task"].shape == (cache.dim,)
    ends = _run_both(venv, dummy, n, 60, seed=5)
    assert ends.sum() > 0


def test_vec_env_unseeded_resets_continue_and_seeded_resets_repeat():
    venv = RadVecEnv("RadLetter-v0", num_envs=4, fixed_map=False)
    venv.seed(2)
    first = venv.reset()
    again = venv.reset()  # no seed: the envs keep drawing from their streams
    assert any(not np.array_equal(first[k], again[k]) for k in first)
    venv.seed(2)
    _assert_obs_equal(venv.reset(), first, "reseeded")


def test_vec_env_attributes_methods_and_render():
    n = 3
    venv = RadVecEnv("RadLetter-v0", num_envs=n, render_mode="rgb_array")
    dummy = _dummy("RadLetter-v0", n, render_mode="rgb_array")
    assert venv.render_mode == "rgb_array"
    assert venv.get_attr("render_mode") == [venv.vector_env.render_mode] * n
    assert venv.get_attr("num_envs", indices=[0, 2]) == [n, n]
    assert venv.has_attr("letter_maps") and not venv.has_attr("no_such_attribute")
    assert venv.env_is_wrapped(gym.Wrapper) == [False] * n
    venv.seed(4)
    dummy.seed(4)
    venv.reset()
    dummy.reset()
    maps = venv.env_method("letter_maps")
    assert len(maps) == n and maps[0].shape == (n, 7, 7)
    image = venv.render()
    np.testing.assert_array_equal(image, dummy.render())
    np.testing.assert_array_equal(image, tile_images(venv.get_images()))
    venv.set_attr("custom", 5)
    assert venv.get_attr("custom") == [5] * n
    with pytest.raises(ValueError, match="indices"):
        venv.set_attr("custom", 6, indices=[0])
    with pytest.raises(ValueError, match="indices"):
        venv.env_method("letter_maps", indices=1)
    venv.close()


def test_vec_env_bad_input():
    with pytest.raises(ValueError, match="obs"):
        RadVecEnv("RadLetter-v0", obs="nested")
    with pytest.raises(TypeError, match="native vector env"):
        RadVecEnv(gym.make_vec("RadLetter-v0", num_envs=2, vectorization_mode="sync"))
    same_step = gym.make_vec("RadLetter-v0", num_envs=2, autoreset_mode=AutoresetMode.SAME_STEP)
    with pytest.raises(TypeError, match="kwargs"):
        RadVecEnv(same_step, grid_size=5)
    with pytest.raises(TypeError, match="env"):
        RadVecEnv(gym.make("RadLetter-v0"))
    venv = RadVecEnv(same_step)
    venv.reset()
    with pytest.raises(ValueError, match="one per env"):
        venv.step(np.zeros(3, np.int64))
    with pytest.raises(ValueError, match="action"):
        venv.step(np.array([0, 4]))
    with pytest.raises(RuntimeError, match="step_async"):
        venv.step_wait()
    venv.set_options({"foo": 1})
    with pytest.raises(ValueError, match="options"):
        venv.reset()
    with pytest.raises(ValueError, match="render_mode"):
        venv.get_images()


def _easy(n):
    # Reach one of two letters on a 5x5 torus in 6 steps: the policy must read the task.
    return VecMonitor(
        RadVecEnv(
            "RadLetter-v0",
            num_envs=n,
            grid_size=5,
            n_letters=2,
            repeats=1,
            sampler=ReachSampler(n_tokens=2, min_size=2, max_size=2),
            max_episode_steps=6,
        )
    )


def _success_rate(policy, seed, episodes=300):
    env = _easy(16)
    env.seed(seed)
    obs, ended, solved = env.reset(), 0, 0
    while ended < episodes:
        obs, _, dones, infos = env.step(policy(obs))
        for i in np.flatnonzero(dones):
            ended += 1
            solved += infos[i]["is_success"]
    return solved / ended


def test_ppo_learns_through_the_adapter():
    torch.set_num_threads(1)
    env = _easy(8)
    model = PPO(
        "MultiInputPolicy",
        env,
        n_steps=64,
        batch_size=128,
        n_epochs=4,
        learning_rate=1e-3,
        ent_coef=0.01,
        policy_kwargs={"net_arch": [64, 64]},
        seed=0,
        device="cpu",
    )
    model.learn(10_240)
    assert model.num_timesteps == 10_240
    assert len(model.ep_info_buffer) > 0 and len(model.ep_success_buffer) > 0
    rng = np.random.default_rng(0)
    random = _success_rate(lambda obs: rng.integers(0, 4, 16), seed=1000)
    learned = _success_rate(lambda obs: model.predict(obs, deterministic=True)[0], seed=1000)
    # Measured: random about 0.2, the learned policy about 0.9.
    assert random < 0.35
    assert learned > 0.7, (random, learned)


def test_vec_normalize_with_norm_obs_keys_leaves_the_dfa_tables_alone():
    from stable_baselines3.common.vec_env import VecNormalize

    plain = RadVecEnv("RadLetter-v0", num_envs=4)
    norm = VecNormalize(RadVecEnv("RadLetter-v0", num_envs=4), norm_obs_keys=["grid"])
    plain.seed(0)
    norm.seed(0)
    x, y = plain.reset(), norm.reset()
    rng = np.random.default_rng(0)
    tables = ("task_transitions", "task_accepting", "task_n_states")
    for _ in range(60):
        for k in tables:
            np.testing.assert_array_equal(x[k], y[k])
        assert not np.array_equal(x["grid"], y["grid"])  # the grid is normalised
        actions = rng.integers(4, size=4)
        x, *_ = plain.step(actions)
        y, *_ = norm.step(actions)
