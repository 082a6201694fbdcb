"""LetterWorld with conjunction tasks: alignment with a Python replay through ``CDFA``, the
padded observation, vector == single envs, independence of the batch size, pickling, Gymnasium
conformance, bad input."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_letter import MOVES
from test_letter import never_letter_0, same, step_in_lockstep

from rad_envs import (
    CDFA,
    DFA,
    CDFABatch,
    CompositionalRADSampler,
    CompositionalReachAvoidSampler,
    CompositionalReachSampler,
    RADSampler,
)
from rad_envs.envs import LetterEnv, LetterVectorEnv

# A product bound far above what these samplers' conjunctions can need (checked by the env).
BOUND = 1 << 20


def samplers():
    return [
        CompositionalRADSampler(n_tokens=12),
        CompositionalReachAvoidSampler(n_tokens=12, min_conjuncts=2, max_conjuncts=3),
        CompositionalReachSampler(n_tokens=12, max_conjuncts=4, p_conjuncts=None),
    ]


CONFIGS = [
    {"sampler": CompositionalRADSampler(n_tokens=12)},
    {"sampler": CompositionalReachAvoidSampler(n_tokens=12, min_conjuncts=2), "fixed_map": False},
    {"sampler": CompositionalReachSampler(n_tokens=12, max_conjuncts=4), "max_conjuncts": 6},
    {
        "sampler": CompositionalRADSampler(n_tokens=4, max_conjuncts=3),
        "grid_size": 5,
        "n_letters": 4,
        "repeats": 3,
        "max_states": 12,
    },
]


def task_of(obs_task: dict) -> CDFA:
    """The conjunction in a padded task observation (conjuncts read row by row)."""
    conjuncts = []
    k = obs_task["transitions"].shape[-1]
    for c in range(int(obs_task["n_conjuncts"])):
        n = int(obs_task["n_states"][c])
        table = obs_task["transitions"][c, :n].astype(np.int64)
        conjuncts.append(DFA(table, obs_task["accepting"][c, :n]))
    return CDFA(conjuncts, n_tokens=k)


class ReferenceConjunctionLetter:
    """One LetterWorld episode in plain Python, its task a ``CDFA`` progressed by ``advance``."""

    def __init__(self, engine) -> None:
        self.n_letters = engine.n_letters
        self.max_states = engine.max_states
        self.max_conjuncts = engine.max_conjuncts
        self.limit = engine.max_episode_steps

    def reset(self, cells: np.ndarray, task: CDFA) -> dict:
        self.cells = [[int(x) for x in row] for row in cells]
        self.g = len(self.cells)
        self.task = task
        self.row = self.col = self.t = 0
        return self.observation()

    def observation(self) -> dict:
        g, h, n = self.g, self.g // 2, self.n_letters
        grid = np.zeros((n + 1, g, g), np.uint8)
        for r in range(g):
            for c in range(g):
                if self.cells[r][c] >= 0:
                    grid[self.cells[r][c], (r - self.row + h) % g, (c - self.col + h) % g] = 1
        grid[n, h, h] = 1
        # The padding of the spec: CDFABatch's.
        b = CDFABatch.from_cdfas([self.task], self.max_conjuncts, self.max_states)
        task = {
            "transitions": b.transitions[0],
            "accepting": b.accepting[0],
            "n_states": b.n_states[0],
            "n_conjuncts": b.n_conjuncts[0],
        }
        return {"grid": grid, "task": task}

    def step(self, action: int):
        dr, dc = MOVES[action]
        self.row, self.col = (self.row + dr) % self.g, (self.col + dc) % self.g
        self.t += 1
        label = self.cells[self.row][self.col]
        reward, changed = 0.0, False
        if label >= 0:
            after = self.task.advance([label])
            changed = after != self.task
            self.task = after
            if changed:
                reward = float(after.reward(max_states=BOUND))
        terminated = reward != 0.0
        truncated = self.limit is not None and self.t >= self.limit
        info = {"label": label, "task_changed": changed, "success": terminated and reward > 0}
        return self.observation(), reward, terminated, truncated, info


@settings(max_examples=40, deadline=None)
@given(
    config=st.sampled_from(range(len(CONFIGS))),
    seed=st.integers(0, 2**40),
    action_seed=st.integers(0, 2**32),
    n_steps=st.integers(1, 300),
)
def test_rust_env_agrees_with_a_cdfa_replay(config, seed, action_seed, n_steps):
    actions = np.random.default_rng(action_seed).integers(0, 4, n_steps).tolist()
    env = LetterEnv(**CONFIGS[config])
    ref = ReferenceConjunctionLetter(env.engine)
    obs, _ = env.reset(seed=seed)
    assert env.task == task_of(obs["task"])
    same(obs, ref.reset(env.letter_map(), env.task))
    for a in actions:
        obs, reward, term, trunc, info = env.step(a)
        r_obs, r_reward, r_term, r_trunc, r_info = ref.step(a)
        same(obs, r_obs)
        assert (reward, term, trunc) == (r_reward, r_term, r_trunc)
        assert info == r_info
        assert env.task == ref.task
        if term or trunc:
            obs, _ = env.reset()
            same(obs, ref.reset(env.letter_map(), env.task))


def test_episodes_end_both_ways_and_tasks_are_undecided_at_reset():
    env = LetterVectorEnv(64, sampler=CompositionalRADSampler(n_tokens=12))
    obs, _ = env.reset(seed=0)
    assert (obs["task"]["n_conjuncts"] >= 1).all()
    rewards, counts = [], set()
    rng = np.random.default_rng(0)
    for _ in range(300):
        obs, r, term, trunc, info = env.step(rng.integers(0, 4, 64))
        rewards.extend(r[term].tolist())
        counts.update(obs["task"]["n_conjuncts"].tolist())
        assert (info["success"] == (term & (r > 0))).all()
    assert 1.0 in rewards and -1.0 in rewards and set(rewards) <= {1.0, -1.0}
    assert {1, 2, 3} <= counts


def test_a_conjunct_satisfied_leaves_the_others_and_the_padding_is_accepting():
    def reach(t: int) -> DFA:
        table = np.zeros((2, 12), np.int64)
        table[0, t], table[1] = 1, 1
        return DFA(table, [False, True])

    env = LetterEnv(sampler=CompositionalReachSampler(n_tokens=12, max_conjuncts=3))
    env.reset(seed=3)
    env.engine.set_task(0, CDFA([reach(1), reach(2)]))
    # Walk until a letter 1 or 2 is read; the conjunction loses one conjunct, unrewarded.
    cells = env.letter_map()
    for a in np.random.default_rng(0).integers(0, 4, 500):
        obs, reward, term, *_ = env.step(int(a))
        r, c = env.agent_pos
        if cells[r, c] in (1, 2):
            break
    assert env.task == CDFA([reach(3 - int(cells[r, c]))])
    assert (reward, term, int(obs["task"]["n_conjuncts"])) == (0.0, False, 1)
    np.testing.assert_array_equal(obs["task"]["n_states"], [2, 1, 1])
    assert obs["task"]["accepting"][1:, 0].all() and not obs["task"]["accepting"][1:, 1:].any()


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_vector_env_equals_sync_vector_env_of_single_envs(mode):
    n, sampler = 4, CompositionalRADSampler(n_tokens=12)
    ours = LetterVectorEnv(n, autoreset_mode=mode, sampler=sampler, max_episode_steps=40)
    theirs = SyncVectorEnv(
        [
            lambda i=i: LetterEnv(env_index=i, sampler=sampler, max_episode_steps=40)
            for i in range(n)
        ],
        autoreset_mode=mode,
    )
    assert ours.single_observation_space == theirs.single_observation_space
    same(ours.reset(seed=7)[0], theirs.reset(seed=[7] * n)[0])
    step_in_lockstep(ours, theirs, n, mode, 150)


def test_rollouts_do_not_depend_on_num_envs():
    sampler = CompositionalRADSampler(n_tokens=12)
    small = LetterVectorEnv(3, fixed_map=False, sampler=sampler)
    big = LetterVectorEnv(300, fixed_map=False, sampler=sampler)  # two chunks
    o_small, _ = small.reset(seed=9)
    o_big, _ = big.reset(seed=9)
    rng = np.random.default_rng(1)
    for _ in range(120):
        a = rng.integers(0, 4, 300)
        o_small, r_small, *_ = small.step(a[:3])
        o_big, r_big, *_ = big.step(a)
        for k in o_small["task"]:
            np.testing.assert_array_equal(o_small["task"][k], o_big["task"][k][:3])
        np.testing.assert_array_equal(o_small["grid"], o_big["grid"][:3])
        np.testing.assert_array_equal(r_small, r_big[:3])


def test_pickled_env_continues_identically_and_bad_states_are_refused():
    env = LetterVectorEnv(5, sampler=CompositionalRADSampler(n_tokens=12), fixed_map=False)
    env.reset(seed=2)
    rng = np.random.default_rng(2)
    for _ in range(30):
        env.step(rng.integers(0, 4, 5))
    copy = pickle.loads(pickle.dumps(env))
    for _ in range(80):
        a = rng.integers(0, 4, 5)
        r1, r2 = env.step(a), copy.step(a)
        same(r1[0], r2[0])
        np.testing.assert_array_equal(r1[1], r2[1])
    engine = env.engine
    saved = engine.__getstate__()
    for key, value, match in [
        ("n_conjuncts", 99, "n_conjuncts 99"),
        ("n_conjuncts", -1, "n_conjuncts -1"),
    ]:
        state = {**saved, "state": {**saved["state"]}}
        state["state"][key] = np.full(5, value, np.int64)
        with pytest.raises(ValueError, match=match):
            pickle.loads(pickle.dumps(engine)).__setstate__(state)
    # Unused slots hold the padding the layout specifies, not leftovers.
    state = {**saved, "state": {k: v.copy() for k, v in saved["state"].items()}}
    b = int(np.argmin(state["state"]["n_conjuncts"]))  # an env with an unused slot
    slot = int(state["state"]["n_conjuncts"][b])
    state["state"]["n_states"][b, slot] = 3
    with pytest.raises(ValueError, match=f"task {b}: .*slot {slot}: an unused slot"):
        pickle.loads(pickle.dumps(engine)).__setstate__(state)
    # Two copies of one conjunct are not a canonical conjunction.
    state = {**saved, "state": {k: v.copy() for k, v in saved["state"].items()}}
    st_ = state["state"]
    st_["n_conjuncts"][0] = 2
    for k in ("transitions", "accepting", "n_states"):
        st_[k][0, 1] = st_[k][0, 0]
    with pytest.raises(ValueError, match="canonical"):
        pickle.loads(pickle.dumps(engine)).__setstate__(state)


@pytest.mark.parametrize("render_mode", [None, "rgb_array", "ansi"])
def test_check_env_passes(render_mode):
    sampler = CompositionalRADSampler(n_tokens=12)
    check_env(gym.make("RadLetter-v0", sampler=sampler, render_mode=render_mode).unwrapped)


def test_make_and_make_vec_follow_the_declared_spaces():
    sampler = CompositionalReachAvoidSampler(n_tokens=12, max_conjuncts=3)
    env = gym.make("RadLetter-v0", sampler=sampler)
    obs, _ = env.reset(seed=0)
    space = env.observation_space["task"]
    assert space["transitions"].shape == (3, 10, 12) and space["n_conjuncts"].shape == ()
    assert obs in env.observation_space
    for a in range(30):
        obs, *_ = env.step(a % 4)
        assert obs in env.observation_space
    vec = gym.make_vec("RadLetter-v0", num_envs=3, sampler=sampler, max_conjuncts=5)
    obs, _ = vec.reset(seed=0)
    assert obs in vec.observation_space
    assert obs["task"]["transitions"].shape == (3, 5, 10, 12)
    assert obs["task"]["n_conjuncts"].dtype == np.int64
    for k, s in vec.observation_space["task"].items():
        assert obs["task"][k].dtype == s.dtype and obs["task"][k].shape == s.shape


def test_single_dfa_observation_is_unchanged_by_the_task_layer():
    env = LetterEnv()
    obs, _ = env.reset(seed=0)
    assert set(obs["task"]) == {"transitions", "accepting", "n_states"}
    assert "n_conjuncts" not in env.engine.layout()
    assert isinstance(env.task, DFA)


def test_rendering_lists_the_conjuncts():
    env = LetterEnv(sampler=CompositionalRADSampler(n_tokens=12), render_mode="ansi")
    env.reset(seed=1)
    text = env.render()
    assert f"a conjunction of {env.task.n_conjuncts} DFAs" in text
    assert text.count("shortest accepted word") == env.task.n_conjuncts


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"sampler": CompositionalRADSampler(n_tokens=10)}, ValueError, "alphabet"),
        (
            {"sampler": CompositionalRADSampler(n_tokens=12), "max_conjuncts": 4},
            ValueError,
            "max_conjuncts",
        ),
        (
            {"sampler": CompositionalRADSampler(n_tokens=12), "max_conjuncts": 65},
            ValueError,
            "max_conjuncts",
        ),
        (
            {"sampler": CompositionalRADSampler(n_tokens=12), "max_states": 5},
            ValueError,
            "max_states",
        ),
        ({"sampler": RADSampler(n_tokens=12), "max_conjuncts": 3}, ValueError, "max_conjuncts"),
        (
            {"sampler": CompositionalRADSampler(n_tokens=12, max_product_states=1000)},
            ValueError,
            "max_product_states",
        ),
    ],
)
def test_bad_options_are_refused(kwargs, error, match):
    with pytest.raises(error, match=match):
        LetterEnv(**kwargs)
    with pytest.raises(error, match=match):
        LetterVectorEnv(2, **kwargs)


def reach_avoid(goal: int, avoid: int) -> DFA:
    """Letter ``goal`` before letter ``avoid``: 3 states."""
    t = [[1 if a == goal else 2 if a == avoid else 0 for a in range(12)], [1] * 12, [2] * 12]
    return DFA(np.array(t), [False, True, False])


# Conjunctions of two 3-state conjuncts need at most 9 product states; these envs hold up to
# five conjuncts, whose products can need 3⁵ = 243.
SMALL_PRODUCTS = CompositionalReachSampler(
    n_tokens=12, max_size=3, max_conjuncts=2, max_product_states=100
)


@pytest.mark.parametrize("engine_name", ["letter", "bisim"])
def test_tasks_past_the_product_bound_are_refused(engine_name):
    # A task that fits the observation but whose emptiness the env could not decide within the
    # sampler's bound is refused by set_task and by a saved state, instead of failing a later
    # step; 3⁴ = 81 states fit the bound and run.
    from rad_envs.engines import BisimEngine, LetterEngine

    make = {"letter": LetterEngine, "bisim": BisimEngine}[engine_name]
    engine = make(1, sampler=SMALL_PRODUCTS, max_states=10, max_conjuncts=5)
    engine.reset(seed=0)
    five = CDFA([reach_avoid(2 * i, 2 * i + 1) for i in range(5)])
    saved = engine.__getstate__()
    state = {**saved, "state": {k: v.copy() for k, v in saved["state"].items()}}
    padded = CDFABatch.from_cdfas([five], max_conjuncts=5, max_states=10)
    prefix = "" if engine_name == "letter" else "left_"
    for field in ("transitions", "accepting", "n_states", "n_conjuncts"):
        key = prefix + field
        state["state"][key][...] = getattr(padded, field).reshape(state["state"][key].shape)
    too_many = "243, more than the sampler's max_product_states = 100"
    with pytest.raises(ValueError, match=f"state: task 0: .*{too_many}"):
        pickle.loads(pickle.dumps(engine)).__setstate__(state)
    if engine_name == "bisim":
        return
    with pytest.raises(ValueError, match=f"task: .*{too_many}"):
        engine.set_task(0, five)
    four = CDFA(five.conjuncts[:4])
    engine.set_task(0, four)
    assert engine.task(0) == four
    rng, progressed = np.random.default_rng(0), 0
    for _ in range(300):
        out = engine.step(rng.integers(0, 4, 1))
        progressed += int(out["task_changed"][0])
        if out["terminated"][0] or out["truncated"][0]:
            break
    assert progressed > 0


def test_conjuncts_whose_accepting_states_are_not_sinks_are_refused():
    never_0 = never_letter_0()
    env = LetterEnv(sampler=CompositionalReachSampler(n_tokens=12, max_conjuncts=2))
    env.reset(seed=0)
    with pytest.raises(
        ValueError, match="task: conjunct 0: state 0 is accepting but token 0 leads"
    ):
        env.engine.set_task(0, CDFA([never_0]))
    engine = env.engine
    saved = engine.__getstate__()
    state = {**saved, "state": {k: v.copy() for k, v in saved["state"].items()}}
    padded = CDFABatch.from_cdfas([CDFA([reach_avoid(2, 3)])], 2, engine.max_states)
    st_ = state["state"]
    for field in ("transitions", "accepting", "n_states", "n_conjuncts"):
        st_[field][...] = getattr(padded, field).reshape(st_[field].shape)
    st_["transitions"][0, 0, :2] = never_0.transitions  # conjunct 0 becomes "never letter 0"
    st_["accepting"][0, 0] = False
    st_["accepting"][0, 0, 0] = True
    st_["n_states"][0, 0] = 2
    with pytest.raises(
        ValueError,
        match="task 0, conjunct 0: .*accepting state 0 goes to 1 on token 0; it must loop",
    ):
        pickle.loads(pickle.dumps(engine)).__setstate__(state)


def test_set_task_checks_the_kind_and_the_capacity():
    env = LetterEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="single DFAs"):
        env.engine.set_task(0, CDFA([env.task]))
    with pytest.raises(TypeError, match="task"):
        env.engine.set_task(0, "a")
    conj = LetterEnv(sampler=CompositionalReachSampler(n_tokens=12, max_conjuncts=2))
    conj.reset(seed=0)
    reach = [
        DFA(np.array([[1 if a == t else 0 for a in range(12)], [1] * 12]), [False, True])
        for t in range(3)
    ]
    with pytest.raises(ValueError, match="max_conjuncts"):
        conj.engine.set_task(0, CDFA(reach))
    conj.engine.set_task(0, reach[0])  # a DFA is the conjunction of one
    assert conj.task == CDFA([reach[0]])
