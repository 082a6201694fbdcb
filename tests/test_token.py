"""RadToken-v0: the single-agent random-map token world (AC-RL) on the buttons-and-rooms engine."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rad_envs  # noqa: F401  (registers the ids)
from rad_envs import ReachSampler
from rad_envs.envs.token import TokenEnv


def test_check_env_passes_without_warnings():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make("RadToken-v0").unwrapped)
        check_env(
            gym.make("RadToken-v0", render_mode="rgb_array").unwrapped, skip_render_check=False
        )
        check_env(gym.make("RadToken-v0", render_mode="ansi").unwrapped, skip_render_check=False)
    assert not caught, [str(w.message) for w in caught]


def test_make_and_spaces():
    env = gym.make("RadToken-v0")
    obs, info = env.reset(seed=0)
    assert obs["grid"].shape == (11, 7, 7)  # dfa-gym: (11, 7, 7) with one agent
    assert obs["task"]["transitions"].shape == (5, 10)
    assert isinstance(obs["task"]["n_states"], np.ndarray) and obs["task"]["n_states"].shape == ()
    assert env.observation_space.contains(obs)
    assert info["label"] == -1
    assert TokenEnv(wall_channels=True).observation_space["grid"].shape == (13, 7, 7)


def test_episodes_end_with_the_task_or_the_time_limit():
    env = TokenEnv(max_episode_steps=40)
    rng = np.random.default_rng(0)
    outcomes = set()
    for episode in range(30):
        obs, _ = env.reset(seed=episode)
        steps = 0
        while True:
            obs, r, term, trunc, info = env.step(int(rng.integers(5)))
            steps += 1
            assert env.observation_space.contains(obs)
            if term or trunc:
                break
        assert term != trunc
        if trunc:
            assert steps == 40 and r == 0.0
        else:
            assert obs["task"]["n_states"] == 1 and r == float(obs["task"]["accepting"][0])
            assert info["success"] == (r > 0)
        outcomes.add((term, r))
    assert outcomes == {(True, 1.0), (True, 0.0), (False, 0.0)}


def test_same_seed_same_episode_and_fixed_maps():
    def run(env, seed):
        obs, _ = env.reset(seed=seed)
        grids = [obs["grid"]]
        for a in [1, 1, 0, 2, 3, 4, 0, 0]:
            grids.append(env.step(a)[0]["grid"])
        return np.stack(grids)

    a, b = TokenEnv(), TokenEnv()
    np.testing.assert_array_equal(run(a, 3), run(b, 3))
    assert (run(a, 3) != run(a, 4)).any()
    fixed = TokenEnv(fixed_map_seed=1)
    first, _ = fixed.reset(seed=0)
    again, _ = fixed.reset()
    np.testing.assert_array_equal(first["grid"], again["grid"])


def test_sampler_option_and_bad_actions():
    env = TokenEnv(sampler=ReachSampler(10, max_size=3))
    obs, _ = env.reset(seed=0)
    assert obs["task"]["transitions"].shape == (3, 10)
    with pytest.raises(ValueError, match="outside 0..5"):
        env.step(7)
    with pytest.raises(TypeError, match="action"):
        env.step(1.5)
    env.step(np.int64(2))


def test_render_modes():
    text = TokenEnv(render_mode="ansi")
    text.reset(seed=0)
    rows = text.render().splitlines()[:7]
    assert len(rows) == 7 and sum(r.count("[") for r in rows) == 49 and "A" in "".join(rows)
    img = TokenEnv(render_mode="rgb_array")
    img.reset(seed=0)
    frame = img.render()
    assert frame.shape == (112, 112, 3) and frame.dtype == np.uint8
    with pytest.raises(ValueError, match="render_mode"):
        TokenEnv(render_mode="human")
