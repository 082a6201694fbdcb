"""Buttons-and-rooms and ``RadToken-v0`` with conjunction tasks: alignment with the Python
reference replaying every agent's ``CDFA``, the team rule on conjunctions, the padded
observation, independence of the batch size, pickling, the Gymnasium and PettingZoo checkers,
bad input."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from reference_buttons import RefLayout, parse
from test_buttons_rooms import _compare_obs, _ref, reset, step

from rad_envs import (
    CDFA,
    DFA,
    CompositionalRADSampler,
    CompositionalReachAvoidSampler,
    CompositionalReachSampler,
    RADSampler,
)
from rad_envs.engines.buttons_rooms import ButtonsRoomsEngine, layout_text
from rad_envs.envs import TokenEnv, TokenVectorEnv

CASES = [
    ("2buttons_2agents", {"sampler": CompositionalRADSampler(n_tokens=10, max_size=5)}),
    (
        "2rooms_2agents",
        {
            "sampler": CompositionalReachSampler(n_tokens=10, max_conjuncts=3),
            "binary_reward": False,
            "finished": "stop",
            "max_conjuncts": 4,
        },
    ),
    (
        "4buttons_4agents",
        {
            "sampler": CompositionalReachAvoidSampler(n_tokens=10, min_conjuncts=2),
            "gamma": 0.9,
            "trivial_tasks": False,
        },
    ),
    (
        None,
        {
            "sampler": CompositionalRADSampler(n_tokens=4, max_conjuncts=3),
            "n_agents": 3,
            "grid_shape": (5, 5),
            "n_tokens": 4,
            "n_token_repeat": 2,
            "binary_reward": False,
        },
    ),
]


@pytest.mark.parametrize(("layout", "options"), CASES)
@pytest.mark.parametrize("seed", [0, 1])
def test_step_by_step_alignment_with_a_cdfa_replay(layout, options, seed):
    n = 3
    env = ButtonsRoomsEngine(n, layout, max_episode_steps=30, **options)
    ref_kw = {
        "max_steps": 30,
        "binary": options.get("binary_reward", True),
        "gamma": options.get("gamma"),
        "finished_mode": options.get("finished", "act"),
        "max_conjuncts": env.max_conjuncts,
    }
    if layout is None:
        h, w = env.grid_shape
        lay = RefLayout(h, w, [], [], [], [])
    else:
        lay = parse(layout_text(layout))
    obs = reset(env, seed=seed)
    refs = [_ref(env, i, lay, **ref_kw) for i in range(n)]
    assert all(isinstance(t, CDFA) for ref in refs for t in ref.tasks)
    _compare_obs(env, obs, refs)
    rng = np.random.default_rng(seed)
    ended = 0
    for _ in range(90):
        actions = rng.integers(0, 5, (n, env.n_agents))
        before = [list(ref.tasks) for ref in refs]
        obs, rewards, term, trunc, info = step(env, actions)
        for i, ref in enumerate(refs):
            want = ref.step(actions[i].tolist())
            np.testing.assert_array_equal(info["label"][i], want["labels"])
            np.testing.assert_allclose(rewards[i], want["rewards"], rtol=1e-6)
            np.testing.assert_array_equal(term[i], want["terminated"])
            np.testing.assert_array_equal(trunc[i], want["truncated"])
            assert info["env_terminated"][i] == want["env_terminated"]
            assert info["env_truncated"][i] == want["env_truncated"]
            changed = [a != b for a, b in zip(before[i], ref.tasks, strict=True)]
            np.testing.assert_array_equal(info["task_changed"][i], changed)
            for j in range(env.n_agents):
                assert env.task(i, j) == ref.tasks[j]
        _compare_obs(env, obs, refs)
        done = info["env_terminated"] | info["env_truncated"]
        if done.any():
            ended += int(done.sum())
            obs = reset(env, mask=done)
            for i in np.flatnonzero(done):
                refs[i] = _ref(env, i, lay, **ref_kw)
            _compare_obs(env, obs, refs)
    assert ended >= n


def _reach(k: int, t: int) -> DFA:
    table = np.zeros((2, k), np.int64)
    table[0, t], table[1] = 1, 1
    return DFA(table, [False, True])


def test_trivial_tasks_are_the_empty_conjunction_and_the_team_needs_every_conjunction():
    env = ButtonsRoomsEngine(
        200, "2rooms_2agents", sampler=CompositionalRADSampler(n_tokens=10, max_size=5)
    )
    out = env.reset(seed=0)
    counts = out["n_conjuncts"][:, :, 0]  # each agent's own conjunction
    assert (counts == 0).any() and (counts >= 1).any()
    for i, j in zip(*np.nonzero(counts == 0), strict=True):
        assert env.task(int(i), int(j)) == CDFA([], n_tokens=10)
    assert env.state(0)["finished"].tolist() == (counts[0] == 0).tolist()
    rng = np.random.default_rng(0)
    successes = 0
    for _ in range(300):
        out = env.step(rng.integers(0, 5, (200, 2)), "next_step")
        ended = out["env_terminated"] | out["env_truncated"]
        np.testing.assert_array_equal(out["success"], ended & (out["reward"][:, 0] > 0))
        successes += int(out["success"].sum())
    assert successes > 0


def test_observation_layout_and_space():
    sampler = CompositionalReachSampler(n_tokens=10, max_conjuncts=2)
    env = ButtonsRoomsEngine(2, "4rooms_4agents", sampler=sampler, max_conjuncts=3)
    space = env.observation_space["task"]
    assert space["transitions"].shape == (4, 3, env.max_states, 10)
    assert space["n_conjuncts"].shape == (4,)
    out = env.reset(seed=4)
    assert out["transitions"].shape == (2, 4, 4, 3, env.max_states, 10)
    assert out["n_conjuncts"].shape == (2, 4, 4)
    obs = env.observation(out)
    for i in range(2):
        for j in range(4):
            one = {"grid": obs["grid"][i, j], "task": {k: v[i, j] for k, v in obs["task"].items()}}
            assert one in env.observation_space
            # Own conjunction first, then the others in index order.
            order = [j] + [x for x in range(4) if x != j]
            np.testing.assert_array_equal(
                out["n_conjuncts"][i, j], [env.task(i, x).n_conjuncts for x in order]
            )


def test_rollouts_do_not_depend_on_num_envs():
    sampler = CompositionalRADSampler(n_tokens=10, max_size=5)
    small = ButtonsRoomsEngine(3, "2buttons_2agents", sampler=sampler)
    big = ButtonsRoomsEngine(300, "2buttons_2agents", sampler=sampler)  # two chunks
    o_small, o_big = small.reset(seed=9), big.reset(seed=9)
    rng = np.random.default_rng(1)
    for _ in range(120):
        for k in o_small:
            np.testing.assert_array_equal(o_small[k], o_big[k][:3], k)
        a = rng.integers(0, 5, (300, 2))
        o_small, o_big = small.step(a[:3], "next_step"), big.step(a, "next_step")


@pytest.mark.parametrize("sampler", [RADSampler(), CompositionalRADSampler(max_size=5)])
def test_task_and_state_indices_are_checked(sampler):
    env = ButtonsRoomsEngine(2, "2rooms_2agents", sampler=sampler)
    env.reset(seed=0)
    kind = CDFA if isinstance(sampler, CompositionalRADSampler) else DFA
    assert isinstance(env.task(1, 1), kind) and isinstance(env.task(np.int64(1), 0), kind)
    for i, j in [(2, 0), (0, 2), (5, 9)]:
        with pytest.raises(ValueError, match=rf"i, j: \({i}, {j}\) is outside 2 copies x 2 agents"):
            env.task(i, j)
    for args, name in [((-1, 0), "i"), ((0, -1), "agent"), ((-3,), "i")]:
        call = env.task if len(args) == 2 else env.state
        with pytest.raises(ValueError, match=rf"{name}: must be >= 0, got -"):
            call(*args)
    with pytest.raises(ValueError, match="i: 2 is outside 0..2"):
        env.state(2)
    with pytest.raises(TypeError):
        env.task(0.5, 0)


def test_pickled_engine_continues_identically_and_bad_states_are_refused():
    sampler = CompositionalRADSampler(n_tokens=10, max_size=5)
    env = ButtonsRoomsEngine(5, "2buttons_2agents", sampler=sampler)
    env.reset(seed=2)
    rng = np.random.default_rng(2)
    for _ in range(30):
        env.step(rng.integers(0, 5, (5, 2)), "next_step")
    twin = pickle.loads(pickle.dumps(env))
    for _ in range(80):
        a = rng.integers(0, 5, (5, 2))
        x, y = env.step(a, "next_step"), twin.step(a, "next_step")
        for k in x:
            np.testing.assert_array_equal(x[k], y[k], k)
    saved = env.__getstate__()
    assert saved["state"]["n_conjuncts"].shape == (5, 2)
    for value in (99, -1):
        state = {**saved, "state": {**saved["state"]}}
        state["state"]["n_conjuncts"] = np.full((5, 2), value, np.int64)
        with pytest.raises(ValueError, match=f"n_conjuncts {value}"):
            pickle.loads(pickle.dumps(env)).__setstate__(state)
    # Nothing stands on a wall (cell 4 of the top row; doors are walls an agent may be under).
    state = {**saved, "state": {k: v.copy() for k, v in saved["state"].items()}}
    state["state"]["position"][0, 0] = 4
    with pytest.raises(ValueError, match="copy 0: one of the agents is on the wall at cell 4"):
        pickle.loads(pickle.dumps(env)).__setstate__(state)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"sampler": CompositionalRADSampler(n_tokens=8)}, "sampler"),
        ({"sampler": CompositionalRADSampler(n_tokens=10), "max_conjuncts": 4}, "max_conjuncts"),
        ({"sampler": CompositionalRADSampler(n_tokens=10), "max_states": 3}, "max_states"),
        ({"sampler": RADSampler(n_tokens=10), "max_conjuncts": 3}, "max_conjuncts"),
        ({"max_conjuncts": 3}, "max_conjuncts"),
        (
            {"sampler": CompositionalRADSampler(n_tokens=10, max_product_states=1000)},
            "max_product_states",
        ),
    ],
)
def test_bad_options_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ButtonsRoomsEngine(1, "2buttons_2agents", **kwargs)
    with pytest.raises(ValueError, match=match):
        ButtonsRoomsEngine(1, None, n_agents=2, **kwargs)


def test_fixed_tasks_stay_single_dfas():
    env = ButtonsRoomsEngine(1, "2buttons_2agents", tasks=[_reach(10, 0), _reach(10, 1)])
    assert env.max_conjuncts is None and "n_conjuncts" not in env.layout()
    env.reset(seed=0)
    assert isinstance(env.task(0, 0), DFA)


# -- RadToken-v0 ------------------------------------------------------------------------------


def test_token_env_with_conjunctions_passes_check_env():
    sampler = CompositionalRADSampler(n_tokens=10, max_size=5)
    check_env(gym.make("RadToken-v0", sampler=sampler).unwrapped)
    env = gym.make("RadToken-v0", sampler=sampler, max_conjuncts=6)
    obs, _ = env.reset(seed=0)
    assert obs["task"]["transitions"].shape == (6, 5, 10)
    assert obs["task"]["n_conjuncts"].shape == () and obs in env.observation_space
    for a in range(40):
        obs, reward, term, trunc, _ = env.step(a % 5)
        assert obs in env.observation_space
        if term or trunc:
            obs, _ = env.reset()


def test_token_rewards_follow_the_conjunction():
    env = TokenEnv(sampler=CompositionalReachAvoidSampler(n_tokens=10), binary_reward=False)
    rewards = []
    for seed in range(30):
        env.reset(seed=seed)
        task = env.engine.task(0, 0)
        rng = np.random.default_rng(seed)
        for _ in range(100):
            _, reward, term, trunc, info = env.step(int(rng.integers(5)))
            if info["label"] >= 0:
                task = task.advance([info["label"]])
            assert env.engine.task(0, 0) == task
            if term or trunc:
                assert reward == (task.reward(max_states=1 << 20) if term else 0)
                rewards.append(reward)
                break
    assert 1 in rewards and -1 in rewards


def test_token_vector_env_matches_single_envs():
    sampler = CompositionalRADSampler(n_tokens=10, max_size=5)
    n = 4
    vec = gym.make_vec("RadToken-v0", num_envs=n, sampler=sampler)
    singles = [TokenEnv(sampler=sampler, env_index=i, max_episode_steps=100) for i in range(n)]
    obs, _ = vec.reset(seed=3)
    assert obs in vec.observation_space
    for i, e in enumerate(singles):
        o, _ = e.reset(seed=3)
        for k in o["task"]:
            np.testing.assert_array_equal(obs["task"][k][i], o["task"][k])
    rng = np.random.default_rng(0)
    ended = [False] * n
    for _ in range(60):
        a = rng.integers(0, 5, n)
        obs, r, term, trunc, _ = vec.step(a)
        for i, e in enumerate(singles):
            if ended[i]:
                o, _ = e.reset()
                ended[i] = False
                continue
            o, ri, ti, tri, _ = e.step(int(a[i]))
            assert (ri, ti, tri) == (r[i], term[i], trunc[i])
            np.testing.assert_array_equal(obs["grid"][i], o["grid"])
            ended[i] = ti or tri


def test_token_vector_env_is_in_its_space_and_pickles():
    sampler = CompositionalReachAvoidSampler(n_tokens=10, max_conjuncts=3)
    env = TokenVectorEnv(3, sampler=sampler)
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space
    rng = np.random.default_rng(5)
    for _ in range(20):
        env.step(rng.integers(0, 5, 3))
    twin = pickle.loads(pickle.dumps(env))
    for _ in range(50):
        a = rng.integers(0, 5, 3)
        x, y = env.step(a), twin.step(a)
        for k in x[0]["task"]:
            np.testing.assert_array_equal(x[0]["task"][k], y[0]["task"][k])
        np.testing.assert_array_equal(x[1], y[1])


# -- PettingZoo -------------------------------------------------------------------------------


@pytest.mark.parametrize("layout", ["2buttons_2agents", "4rooms_4agents"])
def test_pettingzoo_checkers_with_conjunctions(layout):
    pytest.importorskip("pettingzoo")
    from pettingzoo.test import parallel_api_test, parallel_seed_test
    from pettingzoo.test.state_test import test_parallel_env, test_state_space

    from rad_envs.pettingzoo.buttons_rooms import ButtonsRoomsEnv

    def make():
        return ButtonsRoomsEnv(layout, sampler=CompositionalRADSampler(n_tokens=10, max_size=5))

    parallel_api_test(make(), num_cycles=60)
    parallel_seed_test(make, num_cycles=60)
    par = make()
    test_state_space(par)
    test_parallel_env(par)
    par.reset(seed=0)
    state, layout_of = par.state(), par.state_layout()
    assert state in par.state_space
    off, shape = layout_of["n_conjuncts"]
    e = par.engine
    np.testing.assert_array_equal(
        state[off : off + shape[0]], [e.task(0, j).n_conjuncts for j in range(e.n_agents)]
    )
