"""LetterWorld (``RadLetter-v0``): alignment with the pure-Python reference, vector == single
envs, autoreset modes, map validity, the view, wrap-around, the time limit, bad input, Gymnasium
conformance."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from hypothesis import given
from hypothesis import strategies as st
from reference_letter import ReferenceLetter, is_valid_map

from rad_envs import DFA, ListSampler, MixtureSampler, ReachSampler
from rad_envs.envs import LetterEnv, LetterVectorEnv

# The task that accepts everything, over LetterWorld's 12 letters.
TOP = DFA(np.zeros((1, 12), int), np.array([True]))


def never_letter_0() -> DFA:
    """ "Never letter 0": its accepting start state leaves on letter 0. ``DFA()`` refuses such a
    table, but a product can make one, and no env can end an episode on it."""
    eventually_0 = DFA(np.array([[1] + [0] * 11, [1] * 12]), [False, True])
    return TOP.product(eventually_0, "minus")


CONFIGS = [
    {},
    {"fixed_map": False},
    {"sampler": "reach_avoid", "fixed_map": False},
    {"sampler": "parity"},
    {"sampler": "reach_avoid_redemption", "max_episode_steps": 20},
    {"sampler": "reach"},
    {"grid_size": 5, "n_letters": 4, "repeats": 3, "fixed_map": False},
    {"grid_size": 9, "n_letters": 6, "repeats": 1, "max_states": 14},
]


def chain(letters: list[int], n_letters: int = 12) -> DFA:
    """Visit ``letters`` in order; every other letter stutters."""
    n = len(letters) + 1
    table = np.array([[q] * n_letters for q in range(n)])
    for q, letter in enumerate(letters):
        table[q, letter] = q + 1
    accepting = np.zeros(n, bool)
    accepting[-1] = True
    return DFA(table, accepting)


def same(a, b) -> None:
    """Recursive exact equality of observations (dicts of arrays), dtypes included."""
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            same(a[k], b[k])
    else:
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape, (a.dtype, b.dtype, a.shape, b.shape)
        np.testing.assert_array_equal(a, b)


def reference_for(env: LetterEnv) -> ReferenceLetter:
    engine = env.engine
    return ReferenceLetter(engine.n_letters, engine.max_states, engine.max_episode_steps)


# --- alignment with the reference -------------------------------------------------------------


@given(
    config=st.sampled_from(CONFIGS),
    seed=st.integers(0, 2**40),
    action_seed=st.integers(0, 2**32),
    n_steps=st.integers(1, 400),
)
def test_rust_env_agrees_with_the_reference(config, seed, action_seed, n_steps):
    actions = np.random.default_rng(action_seed).integers(0, 4, n_steps).tolist()
    env = LetterEnv(**config)
    ref = reference_for(env)
    obs, _ = env.reset(seed=seed)
    same(obs, ref.reset(env.letter_map(), obs["task"]))
    for a in actions:
        obs, reward, term, trunc, info = env.step(a)
        r_obs, r_reward, r_term, r_trunc, r_info = ref.step(a)
        same(obs, r_obs)
        assert (reward, term, trunc) == (r_reward, r_term, r_trunc)
        assert info == r_info
        assert env.agent_pos == (ref.row, ref.col)
        if term or trunc:
            obs, _ = env.reset()
            same(obs, ref.reset(env.letter_map(), obs["task"]))


# --- the vector env ---------------------------------------------------------------------------


def compare_infos(a: dict, b: dict) -> None:
    """Equal key sets and masks, equal values where the masks are set."""
    assert a.keys() == b.keys()
    for key in a:
        if key.startswith("_"):
            np.testing.assert_array_equal(a[key], b[key])
            continue
        mask = a[f"_{key}"]
        if isinstance(a[key], dict):
            compare_infos(a[key], b[key])
        elif key == "final_obs":
            for i in np.flatnonzero(mask):
                same(a[key][i], b[key][i])
        else:
            assert a[key].dtype == b[key].dtype, key
            np.testing.assert_array_equal(a[key][mask], b[key][mask])


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize("config", [{}, {"fixed_map": False, "max_episode_steps": 30}])
def test_vector_env_equals_sync_vector_env_of_single_envs(mode, config):
    n = 4
    ours = LetterVectorEnv(n, autoreset_mode=mode, **config)
    single = {"max_episode_steps": 75, **config}  # the vector env's default time limit
    theirs = SyncVectorEnv(
        [lambda i=i: LetterEnv(env_index=i, **single) for i in range(n)], autoreset_mode=mode
    )
    assert ours.single_observation_space == theirs.single_observation_space
    assert ours.observation_space == theirs.observation_space
    o1, i1 = ours.reset(seed=123)
    o2, i2 = theirs.reset(seed=[123] * n)  # env i of ours uses stream i of the one seed
    same(o1, o2)
    compare_infos(i1, i2)
    step_in_lockstep(ours, theirs, n, mode, 200)


def step_in_lockstep(ours, theirs, n: int, mode: AutoresetMode, steps: int) -> None:
    """Steps two vector envs with the same random actions and asserts equal outputs (with
    ``Disabled`` autoreset, resetting ended envs by mask); more than ``n`` episodes must end.
    """  # noqa: D205
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(steps):
        actions = rng.integers(0, 4, n)
        r1, r2 = ours.step(actions), theirs.step(actions)
        same(r1[0], r2[0])
        for k in (1, 2, 3):
            np.testing.assert_array_equal(r1[k], r2[k])
        compare_infos(r1[4], r2[4])
        done = r1[2] | r1[3]
        ended += done.sum()
        if mode == AutoresetMode.DISABLED and done.any():
            same(
                ours.reset(options={"reset_mask": done})[0],
                theirs.reset(options={"reset_mask": done.copy()})[0],
            )
    assert ended > n


def test_rollouts_do_not_depend_on_num_envs():
    small, big = LetterVectorEnv(3, fixed_map=False), LetterVectorEnv(11, fixed_map=False)
    o_small, _ = small.reset(seed=9)
    o_big, _ = big.reset(seed=9)
    rng = np.random.default_rng(1)
    for _ in range(150):
        a = rng.integers(0, 4, 11)
        o_small, r_small, *_ = small.step(a[:3])
        o_big, r_big, *_ = big.step(a)
        np.testing.assert_array_equal(o_small["grid"], o_big["grid"][:3])
        np.testing.assert_array_equal(
            o_small["task"]["transitions"], o_big["task"]["transitions"][:3]
        )
        np.testing.assert_array_equal(r_small, r_big[:3])


def test_per_env_seeds_and_env_index():
    v = LetterVectorEnv(3)
    obs, _ = v.reset(seed=[5, 6, 5])
    for i, s in enumerate([5, 6, 5]):
        single = LetterEnv(env_index=i)
        o, _ = single.reset(seed=s)
        same(o, {"grid": obs["grid"][i], "task": {k: x[i] for k, x in obs["task"].items()}})
        np.testing.assert_array_equal(single.letter_map(), v.letter_maps()[i])
    maps = v.letter_maps()
    np.testing.assert_array_equal(maps[0], maps[2])  # the fixed map is a function of the seed
    assert not np.array_equal(maps[0], maps[1])


def test_fixed_map_is_shared_and_kept():
    v = LetterVectorEnv(5)
    v.reset(seed=3)
    first = v.letter_maps()
    assert all(np.array_equal(m, first[0]) for m in first)
    rng = np.random.default_rng(2)
    for _ in range(300):  # several episodes each
        v.step(rng.integers(0, 4, 5))
    np.testing.assert_array_equal(v.letter_maps(), first)
    v.reset(seed=4)
    assert not np.array_equal(v.letter_maps()[0], first[0])
    random_maps = LetterVectorEnv(5, fixed_map=False)
    random_maps.reset(seed=3)
    before = random_maps.letter_maps()
    assert len({m.tobytes() for m in before}) == 5
    random_maps.reset()
    assert not np.array_equal(random_maps.letter_maps(), before)


def test_unseeded_first_reset_is_random_then_reproducible():
    a, b = LetterVectorEnv(2, fixed_map=False), LetterVectorEnv(2, fixed_map=False)
    a.reset()
    b.reset()
    assert not np.array_equal(a.letter_maps(), b.letter_maps())
    same(a.reset(seed=1)[0], b.reset(seed=1)[0])


# --- autoreset semantics ----------------------------------------------------------------------


def run_until_done(env, rng, n_steps=400):
    for _ in range(n_steps):
        out = env.step(rng.integers(0, 4, env.num_envs))
        if (out[2] | out[3]).any():
            return out
    raise AssertionError("no episode ended")


def test_next_step_resets_on_the_step_after_the_end():
    env = LetterVectorEnv(8, max_episode_steps=10)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    obs, reward, term, trunc, info = run_until_done(env, rng)
    done = term | trunc
    obs, reward, term, trunc, info = env.step(rng.integers(0, 4, 8))
    assert not (term | trunc)[done].any() and (reward[done] == 0).all()
    np.testing.assert_array_equal(env.engine.elapsed()[done], 0)
    np.testing.assert_array_equal(env.agent_positions()[done], 0)
    # Info keys are there for every env; a reset row read no label.
    assert info["_label"].all() and (info["label"][done] == -1).all()
    assert not info["success"][done].any()


def test_same_step_reports_the_final_observation():
    same_env = LetterVectorEnv(6, autoreset_mode="SameStep", max_episode_steps=12)
    off_env = LetterVectorEnv(6, autoreset_mode=AutoresetMode.DISABLED, max_episode_steps=12)
    same_env.reset(seed=4)
    off_env.reset(seed=4)
    rng = np.random.default_rng(3)
    for _ in range(60):
        a = rng.integers(0, 4, 6)
        o1, r1, t1, u1, i1 = same_env.step(a)
        o2, r2, t2, u2, i2 = off_env.step(a)
        np.testing.assert_array_equal(r1, r2)
        done = t2 | u2
        if not done.any():
            assert "final_obs" not in i1
            same(o1, o2)
            continue
        np.testing.assert_array_equal(i1["_final_obs"], done)
        for i in np.flatnonzero(done):
            same(
                i1["final_obs"][i],
                {"grid": o2["grid"][i], "task": {k: v[i] for k, v in o2["task"].items()}},
            )
            assert i1["final_info"]["label"][i] == i2["label"][i]
            assert i1["final_info"]["success"][i] == i2["success"][i]
            assert i1["label"][i] == -1  # the top-level info is the reset's
        o2, _ = off_env.reset(options={"reset_mask": done})
        same(o1, o2)  # the returned observation starts the new episode
        np.testing.assert_array_equal(same_env.engine.elapsed()[done], 0)


def test_disabled_waits_for_reset_mask():
    long = {"sampler": chain([0, 1] * 40), "max_states": 81}  # cannot end within 5 steps
    env = LetterVectorEnv(4, autoreset_mode=AutoresetMode.DISABLED, max_episode_steps=5, **long)
    env.reset(seed=0)
    for _ in range(5):
        _, _, _, trunc, _ = env.step(np.zeros(4, np.int64))
    assert trunc.all()
    np.testing.assert_array_equal(env.engine.elapsed(), 5)
    with pytest.raises(gym.error.ResetNeeded, match="env 0's episode has ended"):
        env.step(np.zeros(4, np.int64))
    np.testing.assert_array_equal(env.engine.elapsed(), 5)  # nothing moved
    mask = np.array([True, False, True, False])
    env.reset(options={"reset_mask": mask})
    np.testing.assert_array_equal(env.engine.elapsed(), [0, 5, 0, 5])
    with pytest.raises(gym.error.ResetNeeded, match="env 1's"):
        env.step(np.zeros(4, np.int64))
    env.reset(options={"reset_mask": [False, True, False, True]})  # any bools, or 0/1
    np.testing.assert_array_equal(env.engine.elapsed(), 0)
    env.step(np.zeros(4, np.int64))
    with pytest.raises(TypeError, match="reset_mask"):
        env.reset(options={"reset_mask": np.ones(4, np.float32)})
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.array([2, 0, 0, 0])})
    with pytest.raises(ValueError, match="shape"):
        env.reset(options={"reset_mask": np.ones(3, bool)})


def test_step_before_the_first_reset_needs_a_reset():
    for env in (LetterVectorEnv(3), gym.make_vec("RadLetter-v0", num_envs=2), LetterEnv()):
        actions = 0 if isinstance(env, LetterEnv) else np.zeros(env.num_envs, np.int64)
        with pytest.raises(gym.error.ResetNeeded, match="never been reset"):
            env.step(actions)
    env = LetterVectorEnv(3)
    with pytest.raises(ValueError, match="first reset must include every env"):
        env.reset(options={"reset_mask": np.array([True, False, True])})


def test_autoreset_mode_is_kwarg_attribute_and_metadata():
    for mode in AutoresetMode:
        env = gym.make_vec("RadLetter-v0", num_envs=2, autoreset_mode=mode)
        assert isinstance(env, LetterVectorEnv)
        assert env.autoreset_mode is mode and env.metadata["autoreset_mode"] is mode
    assert LetterVectorEnv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP


# --- the map, the view, movement, the time limit ----------------------------------------------


@pytest.mark.parametrize(
    "config", [{}, {"grid_size": 5, "n_letters": 5, "repeats": 3}, {"grid_size": 9, "repeats": 3}]
)
def test_maps_are_valid_with_the_right_letter_counts(config):
    env = LetterVectorEnv(200, fixed_map=False, **config)
    n_letters, repeats = config.get("n_letters", 12), config.get("repeats", 2)
    for seed in range(2):
        env.reset(seed=seed)
        for cells in env.letter_maps():
            assert cells[0, 0] == -1
            assert is_valid_map(cells.tolist())
            counts = np.bincount(cells[cells >= 0], minlength=n_letters)
            np.testing.assert_array_equal(counts, repeats)
            assert len(counts) == n_letters


def test_the_reference_validity_check_rejects_blocked_maps():
    cells = [[-1] * 3 for _ in range(3)]
    for r, c in [(0, 1), (1, 0), (1, 2), (2, 1)]:
        cells[r][c] = 0
    assert not is_valid_map(cells)  # (1, 1) is walled in by letters
    cells[0][1] = -1
    assert is_valid_map(cells)


def test_view_is_agent_centred():
    env = LetterEnv()
    obs, _ = env.reset(seed=8)
    rng = np.random.default_rng(0)
    for _ in range(40):
        cells, (ar, ac) = env.letter_map(), env.agent_pos
        grid = obs["grid"]
        assert grid.shape == (13, 7, 7)
        agent = np.zeros((7, 7), np.uint8)
        agent[3, 3] = 1
        np.testing.assert_array_equal(grid[12], agent)
        for r in range(7):
            for c in range(7):
                view = grid[:12, (r - ar + 3) % 7, (c - ac + 3) % 7]
                expect = np.zeros(12, np.uint8)
                if cells[r, c] >= 0:
                    expect[cells[r, c]] = 1
                np.testing.assert_array_equal(view, expect)
        obs, _, term, trunc, _ = env.step(int(rng.integers(4)))
        if term or trunc:
            obs, _ = env.reset()


def test_moves_wrap_around():
    env = LetterEnv(sampler=chain(list(range(10))))  # cannot finish in a few moves
    env.reset(seed=0)
    assert env.agent_pos == (0, 0)
    for action, pos in [(0, (6, 0)), (3, (6, 1)), (1, (0, 1)), (2, (0, 0)), (2, (0, 6))]:
        env.step(action)
        assert env.agent_pos == pos
    for _ in range(7):
        env.step(1)
    assert env.agent_pos == (0, 6)


@pytest.mark.parametrize("limit", [75, 76, 3])
def test_time_limit(limit):
    # Letters 0 and 1 alternating 40 times: a walk straight down cannot finish it in time.
    env = LetterEnv(sampler=chain([0, 1] * 40), max_states=81, max_episode_steps=limit)
    env.reset(seed=0)
    for t in range(1, limit + 1):
        _, _, term, trunc, info = env.step(1)
        assert not term
        assert trunc == (t == limit)
    assert info["success"] is False


@pytest.mark.parametrize("limit", [None, 200, 3])
def test_registered_time_limit_is_75_steps_and_make_changes_it(limit):
    kwargs = {} if limit is None else {"max_episode_steps": limit}
    want = 75 if limit is None else limit
    env = gym.make("RadLetter-v0", sampler=chain([0, 1] * 40), max_states=81, **kwargs)
    env.reset(seed=0)
    for t in range(1, want + 1):
        _, _, _, trunc, info = env.step(1)
        assert trunc == (t == want)
    assert env.spec.max_episode_steps == want
    lengths = []
    venv = gym.wrappers.vector.RecordEpisodeStatistics(
        gym.make_vec("RadLetter-v0", num_envs=64, **kwargs)
    )
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(want + 50):
        *_, info = venv.step(rng.integers(0, 4, 64))
        if "episode" in info:
            lengths += info["episode"]["l"][info["_episode"]].tolist()
    assert max(lengths) == want and min(lengths) >= 1


def test_rewards_follow_the_task():
    # Reach letter 3: +1 and terminated when the agent steps on a 'd'.
    env = LetterEnv(sampler=chain([3]))
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    while True:
        _, reward, term, trunc, info = env.step(int(rng.integers(4)))
        if info["label"] == 3:
            assert (reward, term, info["task_changed"], info["success"]) == (1.0, True, True, True)
            break
        assert (reward, term) == (0.0, False)
    # Avoid letter 0 (rejecting sink), reach letter 1.
    table = np.array([[2, 1] + [0] * 10, [1] * 12, [2] * 12])
    avoid = DFA(table, np.array([False, True, False]))
    env = LetterEnv(sampler=avoid)
    env.reset(seed=2)
    while True:
        _, reward, term, _, info = env.step(int(rng.integers(4)))
        if term:
            assert reward == (1.0 if info["label"] == 1 else -1.0)
            assert info["success"] == (reward > 0)
            break


# --- bad input --------------------------------------------------------------------------------


BAD_ACTIONS = [
    (np.array([0, 1, 2, 4]), ValueError, "outside"),
    (np.array([0, -1, 2, 3]), ValueError, "outside"),
    (np.array([0, 1, 2]), ValueError, "shape"),
    (np.zeros((2, 2), np.int64), ValueError, "shape"),
    (np.array([0.0, 1.0, np.nan, 2.0]), TypeError, "integers"),
    (np.array([0.0, 1.0, 2.0, 3.0]), TypeError, "integers"),
    (np.array([True, False, True, False]), TypeError, "integers"),
    ("left", TypeError, "actions"),
    (None, TypeError, "actions"),
]


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize("actions, error, match", BAD_ACTIONS)
def test_vector_env_rejects_bad_actions_and_stays_usable(mode, actions, error, match):
    # A task that cannot end within these few steps, so that DISABLED needs no resets.
    opts = {"autoreset_mode": mode, "sampler": chain([0, 1] * 40), "max_states": 81}
    env, twin = LetterVectorEnv(4, **opts), LetterVectorEnv(4, **opts)
    env.reset(seed=0)
    twin.reset(seed=0)
    good = np.array([0, 1, 2, 3])
    env.step(good)
    twin.step(good)
    with pytest.raises(error, match=match):
        env.step(actions)
    buffers = env.make_buffers()
    with pytest.raises(error, match=match):
        env.step_into(actions, buffers)
    a, b = env.step(good), twin.step(good)  # nothing changed
    same(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


@pytest.mark.parametrize("action", [4, -1, 1.0, float("nan"), True, "up", None, np.array([1, 2])])
def test_single_env_rejects_bad_actions(action):
    env, twin = LetterEnv(), LetterEnv()
    env.reset(seed=0)
    twin.reset(seed=0)
    with pytest.raises((TypeError, ValueError), match="action"):
        env.step(action)
    same(env.step(2)[0], twin.step(2)[0])
    assert env.step(np.int64(1))[1:4] == twin.step(1)[1:4]
    assert env.step(np.array(3))[1:4] == twin.step(3)[1:4]


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"grid_size": 6}, ValueError, "grid_size"),
        ({"grid_size": 1}, ValueError, "grid_size"),
        ({"grid_size": 7.0}, TypeError, "grid_size"),
        ({"grid_size": True}, TypeError, "grid_size"),
        ({"n_letters": 0}, ValueError, "n_letters"),
        ({"n_letters": 27}, ValueError, "n_letters"),
        ({"repeats": 0}, ValueError, "repeats"),
        ({"repeats": -1}, ValueError, "repeats"),
        ({"repeats": 5}, ValueError, "repeats"),  # 60 letter cells on 48 free cells
        ({"grid_size": 3, "n_letters": 4}, ValueError, "no map"),
        ({"max_episode_steps": 0}, ValueError, "max_episode_steps"),
        ({"max_states": 5}, ValueError, "max_states"),
        ({"max_states": 300}, ValueError, "max_states"),
        ({"sampler": ReachSampler(n_tokens=10)}, ValueError, "alphabet"),
        ({"sampler": "nonsense"}, ValueError, "unknown family"),
        ({"sampler": 3}, TypeError, "sampler"),
        ({"sampler": []}, ValueError, "empty"),
        ({"sampler": DFA(np.zeros((1, 12), int), np.array([True]))}, ValueError, "already"),
        # Inside a mixture, a list is checked all the same.
        (
            {"sampler": MixtureSampler([ReachSampler(n_tokens=12), ListSampler([TOP])])},
            ValueError,
            "listed DFA 0 is already accepting",
        ),
        ({"fixed_map": "yes"}, TypeError, "fixed_map"),
        ({"render_mode": "human"}, ValueError, "render_mode"),
    ],
)
def test_bad_options_are_refused(kwargs, error, match):
    with pytest.raises(error, match=match):
        LetterEnv(**kwargs)
    with pytest.raises(error, match=match):
        LetterVectorEnv(2, **kwargs)


def test_bad_vector_options_are_refused():
    with pytest.raises(ValueError, match="autoreset_mode"):
        LetterVectorEnv(2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="num_envs"):
        LetterVectorEnv(0)
    with pytest.raises(ValueError, match="seed"):
        LetterVectorEnv(2).reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="seed"):
        LetterVectorEnv(2).reset(seed=-1)


# --- Gymnasium conformance --------------------------------------------------------------------


@pytest.mark.parametrize("render_mode", [None, "rgb_array", "ansi"])
@pytest.mark.parametrize("config", [{}, {"fixed_map": False, "grid_size": 5, "n_letters": 3}])
def test_check_env_passes(render_mode, config):
    check_env(gym.make("RadLetter-v0", render_mode=render_mode, **config).unwrapped)


def test_make_gives_a_checked_env_without_warnings():
    env = gym.make("RadLetter-v0")  # PassiveEnvChecker, OrderEnforcing, TimeLimit
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space
    for a in range(20):
        obs, *_ = env.step(a % 4)
        assert obs in env.observation_space


def test_declared_spaces_match_the_data_exactly():
    env = LetterVectorEnv(3, max_states=12)
    space = env.single_observation_space
    assert space["grid"].shape == (13, 7, 7) and space["grid"].dtype == np.uint8
    assert space["task"]["transitions"].shape == (12, 12)
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space
    for o, s in [
        (obs["grid"], env.observation_space["grid"]),
        *((obs["task"][k], env.observation_space["task"][k]) for k in obs["task"]),
    ]:
        assert o.dtype == s.dtype and o.shape == s.shape
    obs, reward, term, trunc, _ = env.step(np.array([0, 1, 2]))
    assert obs in env.observation_space
    assert reward.dtype == np.float32 and term.dtype == trunc.dtype == np.bool_
    single = LetterEnv()
    o, _ = single.reset(seed=0)
    assert o in single.observation_space
    assert o["task"]["n_states"].shape == () and isinstance(o["task"]["n_states"], np.ndarray)


def test_fresh_arrays_by_default_and_step_into_writes_the_buffers():
    env, twin = LetterVectorEnv(4), LetterVectorEnv(4)
    a, _ = env.reset(seed=0)
    twin.reset(seed=0)
    b, *_ = env.step(np.zeros(4, np.int64))
    assert not np.shares_memory(a["grid"], b["grid"])
    env.reset(seed=0)
    buffers = env.make_buffers()
    for step in range(30):
        actions = np.full(4, step % 4)
        out = env.step_into(actions, buffers)
        ref = twin.step(actions)
        assert out[0]["grid"] is buffers["grid"] and out[1] is buffers["reward"]
        same(out[0], ref[0])
        compare_infos(out[4], ref[4])
    with pytest.raises(ValueError, match="grid"):
        env.step_into(actions, {**buffers, "grid": np.zeros((4, 13, 7, 6), np.uint8)})
    with pytest.raises(TypeError, match="reward"):
        env.step_into(actions, {**buffers, "reward": np.zeros(4, np.float64)})
    with pytest.raises(ValueError, match="missing"):
        env.step_into(actions, {k: v for k, v in buffers.items() if k != "label"})


def test_rendering():
    env = LetterEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (7 * 24, 7 * 24, 3) and frame.dtype == np.uint8
    text = LetterEnv(render_mode="ansi")
    text.reset(seed=0)
    picture = text.render()
    assert picture.splitlines()[0].startswith("[.]")  # the agent starts at (0, 0), no letter
    assert sum(ch in "abcdefghijkl" for ch in picture.split("step")[0]) == 24
    frames = LetterVectorEnv(3, render_mode="rgb_array")
    frames.reset(seed=0)
    assert len(frames.render()) == 3
    assert LetterVectorEnv(2).render() is None


def test_tasks_whose_accepting_states_are_not_sinks_are_refused():
    never_0 = never_letter_0()
    assert never_0.n_states == 2 and not never_0.accepting_are_sinks
    env = LetterEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="task: state 0 is accepting but token 0 leads to state 1"):
        env.engine.set_task(0, never_0)
    # Nor may a saved state bring one in.
    engine = env.engine
    saved = engine.__getstate__()
    state = {**saved, "state": {k: v.copy() for k, v in saved["state"].items()}}
    st_ = state["state"]
    st_["transitions"][0, :2] = never_0.transitions
    st_["accepting"][0] = False
    st_["accepting"][0, :2] = never_0.accepting
    st_["n_states"][0] = 2
    with pytest.raises(
        ValueError, match="state: task 0: .*accepting state 0 goes to 1 on token 0; it must loop"
    ):
        pickle.loads(pickle.dumps(engine)).__setstate__(state)
    # Padding states are rejecting self-loops, as in the observation.
    state = {**saved, "state": {k: v.copy() for k, v in saved["state"].items()}}
    state["state"]["accepting"][0, -1] = True
    with pytest.raises(ValueError, match="state: task 0: .*padding"):
        pickle.loads(pickle.dumps(engine)).__setstate__(state)


@pytest.mark.parametrize("engine_name", ["letter", "bisim", "buttons_rooms"])
def test_saved_state_with_impossible_elapsed_time_is_refused(engine_name):
    # A running episode is below the time limit (it would have been truncated), so a saved
    # state past it is refused whole, the engine unchanged; the largest possible count loads.
    from rad_envs.engines import BisimEngine, ButtonsRoomsEngine, LetterEngine

    make = {"letter": LetterEngine, "bisim": BisimEngine, "buttons_rooms": ButtonsRoomsEngine}
    engine = make[engine_name](2, max_episode_steps=50)
    engine.reset(seed=0)
    saved = engine.__getstate__()
    for bad in (50, 10**9, -1):
        state = {**saved, "state": {**saved["state"]}}
        state["state"]["elapsed"] = np.full(2, bad, np.int64)
        with pytest.raises(ValueError, match="elapsed .* is out of range for a running episode"):
            pickle.loads(pickle.dumps(engine)).__setstate__(state)
    state = {**saved, "state": {**saved["state"], "elapsed": np.full(2, 49, np.int64)}}
    copy = pickle.loads(pickle.dumps(engine))
    copy.__setstate__(state)
    assert copy.__getstate__()["state"]["elapsed"].tolist() == [49, 49]
