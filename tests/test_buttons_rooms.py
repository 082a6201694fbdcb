"""Buttons-and-rooms engine: layouts, dynamics vs the pure-Python reference, tasks, seeding."""

import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from hypothesis import settings
from hypothesis import strategies as hst
from hypothesis.stateful import RuleBasedStateMachine, initialize, precondition, rule
from reference_buttons import RefEnv, RefLayout, parse

from rad_envs import DFA, RADSampler, ReachSampler
from rad_envs.engines.buttons_rooms import (
    LAYOUTS,
    ButtonsRoomsEngine,
    layout_text,
    parse_layout,
)

DOWN, RIGHT, UP, LEFT, NOOP = range(5)


def reset(env: ButtonsRoomsEngine, seed=None, mask=None) -> dict:
    """The engine's masked reset, as the nested observation."""
    return env.observation(env.reset(seed=seed, reset_mask=mask))


def step(env: ButtonsRoomsEngine, actions, mode: str = "disabled"):
    """One engine step as ``(obs, reward, terminated, truncated, outputs)``."""
    out = env.step(actions, mode)
    return env.observation(out), out["reward"], out["terminated"], out["truncated"], out


# docs/semantics.md#layouts: grid, agents, n_tokens, token repeat, buttons, button repeat, walls,
# channels.
ACC_MARL = {
    "2buttons_2agents": ((9, 9), [(2, 0), (6, 0)], 10, 2, 2, 6, 27, 20),
    "2rooms_2agents": ((9, 9), [(4, 3), (4, 5)], 10, 1, 1, 3, 39, 17),
    "4buttons_4agents": ((9, 17), [(1, 8), (3, 8), (5, 8), (7, 8)], 10, 3, 4, 6, 54, 28),
    "4rooms_4agents": ((9, 17), [(4, 3), (3, 6), (5, 10), (4, 13)], 10, 2, 1, 7, 69, 19),
}


# A task that no short episode finishes: visit tokens 0, 1, 0, 1 in order.
def _long_task(k: int) -> DFA:
    t = np.array([[i] * k for i in range(5)])
    for i, tok in enumerate([0, 1, 0, 1]):
        t[i, tok] = i + 1
    return DFA(t, [False] * 4 + [True])


# -- layouts --------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(ACC_MARL))
def test_acc_marl_layouts_parse_to_the_notes(name):
    (h, w), agents, k, rep, b, brep, walls, channels = ACC_MARL[name]
    info = parse_layout(name)
    assert (info["height"], info["width"]) == (h, w)
    assert [tuple(a) for a in info["agents"].tolist()] == agents
    assert (info["n_tokens"], info["token_repeat"]) == (k, rep)
    assert (info["n_buttons"], info["button_repeat"], info["n_walls"]) == (b, brep, walls)
    assert int(info["walls"].sum()) == walls
    env = ButtonsRoomsEngine(1, name)
    assert env.n_channels == channels
    assert env.observation_space["grid"].shape == (channels, h, w)


def test_4rooms_button_cells_and_doors():
    info = parse_layout("4rooms_4agents")
    cells = [tuple(c) for c in info["buttons"][0].tolist()]
    assert cells == [(3, 10), (4, 1), (4, 4), (4, 8), (4, 12), (4, 15), (5, 6)]
    assert [tuple(c) for c in info["doors"][0].tolist()] == [(4, 4), (4, 8), (4, 12)]


@pytest.mark.parametrize("name", LAYOUTS)
def test_every_layout_matches_the_reference_parser(name):
    text = layout_text(name)
    ref = parse(text)
    info = parse_layout(text)
    assert (info["height"], info["width"]) == (ref.height, ref.width)
    assert [tuple(a) for a in info["agents"].tolist()] == ref.agents
    assert sorted(map(tuple, np.argwhere(info["walls"]).tolist())) == sorted(ref.walls)
    assert [[tuple(c) for c in t.tolist()] for t in info["tokens"]] == ref.tokens
    assert [[tuple(c) for c in t.tolist()] for t in info["buttons"]] == ref.buttons
    env = ButtonsRoomsEngine(1, name)
    expect = 1 + 2 + len(ref.tokens) + len(ref.agents) - 1 + 3 * len(ref.buttons)
    assert env.n_channels == expect


def test_named_aliases_are_the_same_maps():
    for a, b in [
        ("dfa_gym_readme", "2buttons_2agents"),
        ("dfa_gym_utils_1", "4buttons_4agents"),
        ("dfa_gym_utils_2", "4rooms_4agents"),
        ("dfa_gym_utils_3", "2buttons_2agents"),
        ("dfa_gym_utils_4", "2rooms_2agents"),
    ]:
        x, y = parse_layout(a), parse_layout(b)
        assert (x["walls"] == y["walls"]).all()
        assert all((p == q).all() for p, q in zip(x["tokens"], y["tokens"], strict=True))


@pytest.mark.parametrize(
    "text, where",
    [
        ("[ A ][   ]\n[   ]", "row 1, column 1"),  # ragged
        ("[ A ][ ?? ]", "row 0, column 1: unknown cell content"),
        ("[ A ][   ]\n[   ][#,B]", "row 1, column 1: an agent cannot start on a wall"),
        ("[ A ][ 0 ]\n[ A ][ 1 ]", "row 1, column 0: agent A is already placed at row 0, column 0"),
        ("[ # ][ 0 ]\n[ 1 ][   ]", "no agents"),
        ("[ A ][ 0 ][ C ]", "row 0, column 2: agent C is placed but agent B is missing"),
        ("[ A ][ 0,a ]", "row 0, column 1: a token and a button"),
        ("[ A ][ #,3 ]", "row 0, column 1: a token cannot lie on a wall"),
        ("[ A ][ 0", "row 0, column 1: missing closing"),
        ("   \n  ", "no cells"),
    ],
)
def test_malformed_layouts_name_row_and_column(text, where):
    with pytest.raises(ValueError, match="layout") as e:
        ButtonsRoomsEngine(1, text)
    assert where in str(e.value)
    with pytest.raises(ValueError):
        parse_layout(text)


def test_unknown_layout_name_lists_the_names():
    with pytest.raises(ValueError, match="2rooms_2agents"):
        ButtonsRoomsEngine(1, "3rooms")


# -- alignment with the reference -----------------------------------------------------------


def _ref(env: ButtonsRoomsEngine, i: int, layout: RefLayout, **kw) -> RefEnv:
    st = env.state(i)
    return RefEnv(
        layout=layout,
        pos=[tuple(p) for p in st["positions"].tolist()],
        tokens=[[tuple(c) for c in t.tolist()] for t in st["tokens"]],
        tasks=[env.task(i, j) for j in range(env.n_agents)],
        wall_channels=env.channels["walls"] is not None,
        max_states=env.max_states,
        **kw,
    )


def _compare_obs(env, obs, refs):
    for i, ref in enumerate(refs):
        for j in range(env.n_agents):
            np.testing.assert_array_equal(obs["grid"][i, j], ref.grid_obs(j), f"copy {i} agent {j}")
            task = ref.task_obs(j, env.n_tokens)
            for key, want in task.items():
                np.testing.assert_array_equal(obs["task"][key][i, j], want, key)


CASES = [
    ("2buttons_2agents", {}),
    ("2buttons_2agents", {"phantom_padding": True, "gamma": 0.9}),
    ("2rooms_2agents", {"finished": "stop", "binary_reward": False}),
    ("4buttons_4agents", {"phantom_padding": True, "finished": "stop", "gamma": 0.5}),
    ("4rooms_4agents", {"binary_reward": False, "gamma": 0.99}),
    ("dfa_gym_test_3", {}),
    ("dfa_gym_parse_example", {"phantom_padding": True}),
    (None, {"n_agents": 3, "grid_shape": (5, 6), "n_tokens": 4, "n_token_repeat": 2}),
    (None, {"n_agents": 2, "grid_shape": (4, 4), "n_tokens": 3, "fixed_map_seed": 7}),
]


@pytest.mark.parametrize("layout, options", CASES)
@pytest.mark.parametrize("seed", [0, 1])
def test_step_by_step_alignment_with_the_reference(layout, options, seed):
    n = 3
    env_kw = dict(options)
    ref_kw = {
        "max_steps": 30,
        "binary": options.get("binary_reward", True),
        "gamma": options.get("gamma"),
        "finished_mode": options.get("finished", "act"),
        "phantom": options.get("phantom_padding", False),
    }
    env = ButtonsRoomsEngine(n, layout, max_episode_steps=30, **env_kw)
    if layout is None:
        h, w = env.grid_shape
        lay = RefLayout(h, w, [], [], [], [])
    else:
        lay = parse(layout_text(layout))
    obs = reset(env, seed=seed)
    refs = [_ref(env, i, lay, **ref_kw) for i in range(n)]
    _compare_obs(env, obs, refs)
    rng = np.random.default_rng(seed)
    ended = 0
    for _ in range(90):
        actions = rng.integers(0, 5, (n, env.n_agents))
        obs, rewards, term, trunc, info = step(env, actions)
        for i, ref in enumerate(refs):
            want = ref.step(actions[i].tolist())
            np.testing.assert_array_equal(info["label"][i], want["labels"])
            np.testing.assert_allclose(rewards[i], want["rewards"], rtol=1e-6)
            np.testing.assert_array_equal(term[i], want["terminated"])
            np.testing.assert_array_equal(trunc[i], want["truncated"])
            assert info["env_terminated"][i] == want["env_terminated"]
            assert info["env_truncated"][i] == want["env_truncated"]
        _compare_obs(env, obs, refs)
        done = info["env_terminated"] | info["env_truncated"]
        assert (done == env.ended()).all()
        if done.any():
            ended += int(done.sum())
            obs = reset(env, mask=done)
            for i in np.flatnonzero(done):
                refs[i] = _ref(env, i, lay, **ref_kw)
            _compare_obs(env, obs, refs)
    assert ended >= n  # every copy saw at least one episode end (30-step limit)


# -- micro-behaviours of the original (docs/semantics.md#micro-behaviours) -----------------------


def _micro(text: str, n_tokens: int = 2) -> ButtonsRoomsEngine:
    info = parse_layout(text)
    task = _long_task(info["n_tokens"])
    env = ButtonsRoomsEngine(1, text, tasks=[task] * info["n_agents"])
    reset(env, seed=0)
    return env


def _pos(env):
    return [tuple(p) for p in env.state(0)["positions"].tolist()]


def test_wrap_around_inside_a_layout_and_walls():
    env = _micro("[ A ][   ][ 0 ]\n[   ][   ][   ]\n[ 1 ][   ][ # ]")
    step(env, [[UP]])
    assert _pos(env) == [(2, 0)]
    step(env, [[LEFT]])  # onto the wall at (2, 2), across the edge
    assert _pos(env) == [(2, 0)]


def test_swaps_and_shared_targets_block():
    env = _micro("[ A ][ B ][ 0 ]\n[ 1 ][ # ][ # ]")
    step(env, [[RIGHT, LEFT]])
    assert _pos(env) == [(0, 0), (0, 1)]
    env = _micro("[ A ][   ][ B ]\n[ 0 ][ 1 ][ # ]")
    step(env, [[RIGHT, LEFT]])
    assert _pos(env) == [(0, 0), (0, 2)]


def test_followers_move_and_blocked_chains_revert():
    env = _micro("[ A ][ B ][   ][ # ]\n[ 0 ][ 1 ][ # ][ # ]")
    step(env, [[RIGHT, RIGHT]])
    assert _pos(env) == [(0, 1), (0, 2)]
    step(env, [[RIGHT, RIGHT]])
    assert _pos(env) == [(0, 1), (0, 2)]


def test_hold_the_door():
    env = _micro("[ A ][ a ][ # ][ 0 ]\n[ B ][   ][#,a][ 1 ]\n[ # ][ # ][ # ][ # ]")
    step(env, [[RIGHT, RIGHT]])  # A presses; B reaches the cell before the door
    assert _pos(env) == [(0, 1), (1, 1)]
    assert env.state(0)["pressed"].tolist() == [True]
    step(env, [[NOOP, RIGHT]])  # the door opened after the last step: B enters it
    assert _pos(env)[1] == (1, 2)
    step(env, [[LEFT, NOOP]])  # A leaves the button; B in the door holds it open
    assert env.state(0)["pressed"].tolist() == [True]
    assert not env.state(0)["blocking"][1, 2]
    step(env, [[NOOP, RIGHT]])  # B walks on; the door closes behind it
    assert _pos(env)[1] == (1, 3)
    assert env.state(0)["blocking"][1, 2]
    step(env, [[NOOP, LEFT]])
    assert _pos(env)[1] == (1, 3)


def test_doors_open_only_from_the_next_step():
    env = _micro("[ A ][ a ][ 0 ]\n[ B ][#,a][ 1 ]\n[ # ][ # ][ # ]")
    step(env, [[RIGHT, RIGHT]])  # A presses while B tries the closed door: blocked
    assert _pos(env) == [(0, 1), (1, 0)]
    step(env, [[NOOP, RIGHT]])
    assert _pos(env) == [(0, 1), (1, 1)]


def test_2buttons_torus_wrap_is_live():
    env = ButtonsRoomsEngine(1, "2buttons_2agents", tasks=[_long_task(10)] * 2)
    reset(env, seed=0)
    labels = []
    for _ in range(3):
        _, _, _, _, info = step(env, [[UP, NOOP]])
        labels.append(int(info["label"][0, 0]))
    assert _pos(env)[0] == (8, 0)
    assert labels == [-1, 0, 2]  # (1, 0), then token 0 at (0, 0), then token 2 at (8, 0)
    step(env, [[LEFT, NOOP]])  # column 8 is a wall in every row
    assert _pos(env)[0] == (8, 0)


# -- observations ---------------------------------------------------------------------------


def test_phantom_tokens_only_on_request():
    for phantom in (False, True):
        env = ButtonsRoomsEngine(1, "2buttons_2agents", phantom_padding=phantom)
        obs = reset(env, seed=0)
        grid = obs["grid"][0, 0]  # agent A at (2, 0): absolute (8, 8) is egocentric (6, 8)
        t0 = env.channels["tokens"]
        corner = grid[t0 : t0 + 10, (8 - 2) % 9, (8 - 0) % 9]
        # Tokens 0-3 occur twice, 4-9 once: dfa-gym pads 4-9 and draws them at (8, 8), a wall.
        assert corner.tolist() == [0] * 4 + [int(phantom)] * 6


def test_egocentric_view_and_own_task_first():
    env = ButtonsRoomsEngine(2, "4rooms_4agents")
    obs = reset(env, seed=3)
    for i in range(2):
        st = env.state(i)
        for j in range(4):
            g = obs["grid"][i, j]
            assert g[0, 0, 0] == 1 and g[0].sum() == 1
            assert obs["task"]["n_states"][i, j, 0] == env.task(i, j).n_states
            others = [k for k in range(4) if k != j]
            for slot, k in enumerate(others, start=1):
                assert obs["task"]["n_states"][i, j, slot] == env.task(i, k).n_states
            o = env.channels["others"]
            r0, c0 = st["positions"][j]
            for slot, k in enumerate(others):
                r, c = st["positions"][k]
                assert g[o + slot, (r - r0) % 9, (c - c0) % 17] == 1


def test_observations_are_in_the_declared_space():
    for layout, kw in CASES:
        env = ButtonsRoomsEngine(2, layout, **kw)
        obs = reset(env, seed=1)
        space = env.observation_space
        for i in range(2):
            for j in range(env.n_agents):
                one = {
                    "grid": obs["grid"][i, j],
                    "task": {k: v[i, j] for k, v in obs["task"].items()},
                }
                assert space.contains(one), (layout, kw)


def test_random_maps_channels_and_distinct_cells():
    env = ButtonsRoomsEngine(4, None, n_agents=1)
    assert env.n_channels == 11  # dfa-gym: (11, 7, 7) single-agent
    assert ButtonsRoomsEngine(1, None).n_channels == 13  # the 3-agent default
    for _ in range(5):
        reset(env, seed=0)
        for i in range(4):
            st = env.state(i)
            cells = [tuple(p) for p in st["positions"].tolist()]
            for t in st["tokens"]:
                assert len(t) == 2
                cells += [tuple(c) for c in t.tolist()]
            assert len(set(cells)) == 21


def test_fixed_map_seed_keeps_the_map():
    env = ButtonsRoomsEngine(3, None, n_agents=2, fixed_map_seed=5)
    first = None
    for _ in range(3):
        reset(env, seed=0)
        for i in range(3):
            st = env.state(i)
            key = (st["positions"].tolist(), [t.tolist() for t in st["tokens"]])
            first = first or key
            assert key == first


# -- tasks and rewards ----------------------------------------------------------------------


def test_acc_marl_assignment_fraction_of_trivial_tasks():
    # A uniform number 0..n-1 of agents gets the trivial task: expected fraction (n-1)/(2n).
    for name, want in (("2rooms_2agents", 0.25), ("4rooms_4agents", 0.375)):
        env = ButtonsRoomsEngine(400, name)
        obs = reset(env, seed=11)
        own = obs["task"]["n_states"][:, :, 0]
        trivial = own == 1
        assert trivial.any(axis=1).mean() > 0.3
        assert not trivial.all(axis=1).any()  # at least one real task per copy
        assert abs(trivial.mean() - want) < 0.04
        assert own[~trivial].max() <= 5


def test_explicit_sampler_and_tasks():
    env = ButtonsRoomsEngine(8, "2rooms_2agents", sampler=ReachSampler(10, max_size=3))
    obs = reset(env, seed=0)
    assert env.max_states == 3
    assert obs["task"]["n_states"].max() <= 3
    task = _long_task(10)
    env = ButtonsRoomsEngine(2, "2rooms_2agents", tasks=[task, task], trivial_tasks=False)
    obs = reset(env, seed=0)
    assert (obs["task"]["n_states"] == 5).all()
    env = ButtonsRoomsEngine(
        64, "2rooms_2agents", sampler=RADSampler(10, max_size=4), trivial_tasks=False
    )
    assert (reset(env, seed=0)["task"]["n_states"] > 1).all()
    with pytest.raises(ValueError, match="sampler"):
        ButtonsRoomsEngine(1, "2rooms_2agents", sampler=RADSampler(n_tokens=5))
    with pytest.raises(ValueError, match="tasks"):
        ButtonsRoomsEngine(1, "2rooms_2agents", tasks=[task])
    with pytest.raises(ValueError, match="not both"):
        ButtonsRoomsEngine(1, "2rooms_2agents", tasks=[task, task], sampler=RADSampler())
    with pytest.raises(ValueError, match="max_states"):
        ButtonsRoomsEngine(1, "2rooms_2agents", tasks=[task, task], max_states=3)


def test_team_reward_is_paid_when_every_task_is_accepted():
    # A must reach token 0 (right of it); B holds the trivially accepting task.
    layout = "[ A ][ 0 ][ 1 ]\n[ B ][   ][   ]"
    reach0 = DFA([[1, 0], [1, 1]], [False, True])
    accept = DFA([[0, 0]], [True])
    for binary, gamma, want_a in ((True, None, 1.0), (False, 0.5, 1.5)):
        env = ButtonsRoomsEngine(
            1, layout, tasks=[reach0, accept], binary_reward=binary, gamma=gamma
        )
        reset(env, seed=0)
        _, r, term, trunc, info = step(env, [[NOOP, NOOP]])
        assert r.tolist() == [[0.0, 0.0]] and term.tolist() == [[False, True]]
        _, r, term, trunc, info = step(env, [[RIGHT, NOOP]])
        assert r.tolist() == [[want_a, 1.0]] and term.all() and not trunc.any()
        assert info["env_terminated"].tolist() == [True]


def test_rejection_gives_zero_or_minus_one_and_truncation():
    layout = "[ A ][ 1 ][ 0 ]\n[ B ][   ][   ]"
    avoid1 = DFA([[1, 2], [1, 1], [2, 2]], [False, True, False])  # reach 0, fail on 1
    for binary, want in ((True, 0.0), (False, -1.0)):
        env = ButtonsRoomsEngine(
            1, layout, tasks=[avoid1, _long_task(2)], binary_reward=binary, max_episode_steps=3
        )
        reset(env, seed=0)
        _, r, term, trunc, _ = step(env, [[RIGHT, NOOP]])  # A steps on 1: rejected
        assert term.tolist() == [[True, False]] and r.tolist() == [[0.0, 0.0]]
        step(env, [[NOOP, NOOP]])
        _, r, term, trunc, info = step(env, [[NOOP, NOOP]])
        assert trunc.tolist() == [[False, True]]
        assert info["env_truncated"].tolist() == [True]
        assert r.tolist() == [[want, want]]


def test_finished_agents_act_or_stop():
    layout = "[ A ][ 0 ][   ]\n[ B ][ 1 ][   ]"
    accept = DFA([[0, 0]], [True])
    for mode, moved in (("act", True), ("stop", False)):
        env = ButtonsRoomsEngine(1, layout, tasks=[accept, _long_task(2)], finished=mode)
        reset(env, seed=0)
        _, _, term, _, _ = step(env, [[RIGHT, NOOP]])  # A's task was accepted at reset
        assert term.tolist() == [[True, False]]
        assert (_pos(env)[0] == (0, 1)) == moved
        step(env, [[DOWN, NOOP]])
        assert (_pos(env)[0] == (1, 1)) == moved


# -- seeding --------------------------------------------------------------------------------


def _rollout(num_envs: int, seed: int, steps: int, layout="2buttons_2agents", **kw):
    env = ButtonsRoomsEngine(num_envs, layout, max_episode_steps=20, **kw)
    rng0, rest = np.random.default_rng(99), np.random.default_rng(num_envs)
    obs = reset(env, seed=seed)
    trace = [(obs["grid"][0].copy(), obs["task"]["transitions"][0].copy())]
    for _ in range(steps):
        actions = rest.integers(0, 5, (num_envs, env.n_agents))
        actions[0] = rng0.integers(0, 5, env.n_agents)
        obs, r, term, trunc, info = step(env, actions)
        trace.append((obs["grid"][0].copy(), obs["task"]["transitions"][0].copy(), r[0].copy()))
        done = env.ended()
        assert (done == (info["env_terminated"] | info["env_truncated"])).all()
        if done.any():
            obs = reset(env, mask=done)
        if done[0]:
            trace.append((obs["grid"][0].copy(), obs["task"]["transitions"][0].copy()))
    return trace


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            np.testing.assert_array_equal(u, v)


@pytest.mark.parametrize("layout", ["2buttons_2agents", None])
def test_same_seed_same_rollout_whatever_the_batch_size(layout):
    # Copy 0 gets the same actions in every run; the other copies (and their number) differ.
    one = _rollout(1, 5, 60, layout)
    _same(one, _rollout(7, 5, 60, layout))
    _same(one, _rollout(600, 5, 60, layout))  # large enough to run on several threads
    other = _rollout(1, 6, 60, layout)
    assert any((x[1] != y[1]).any() for x, y in zip(one, other, strict=False))


def test_reset_mask_keeps_the_other_copies():
    env = ButtonsRoomsEngine(4, "2rooms_2agents")
    reset(env, seed=1)
    obs, *_ = step(env, np.full((4, 2), RIGHT))
    before = env.state(2)
    again = env.reset(reset_mask=np.array([True, False, False, False]))
    np.testing.assert_array_equal(again["grid"][1:], obs["grid"][1:])
    assert env.state(2)["time"] == before["time"] == 1
    assert env.state(0)["time"] == 0


# -- bad input ------------------------------------------------------------------------------


def test_bad_actions_raise_and_leave_the_env_usable():
    env = ButtonsRoomsEngine(2, "2rooms_2agents")
    reset(env, seed=0)
    with pytest.raises(ValueError, match="action 5 of env 1, agent 0"):
        step(env, [[0, 0], [5, 0]])
    with pytest.raises(ValueError, match="outside 0..5"):
        step(env, [[-1, 0], [0, 0]])
    with pytest.raises(ValueError, match="shape"):
        step(env, [0, 0])
    with pytest.raises(TypeError, match="integers"):
        step(env, [[0.5, 0], [0, 0]])
    with pytest.raises(TypeError, match="integers"):
        step(env, [[np.nan, 0], [0, 0]])
    assert (env.state(1)["time"], env.state(0)["time"]) == (0, 0)
    step(env, [[NOOP, NOOP], [NOOP, NOOP]])
    assert env.state(1)["time"] == 1


def test_bad_constructor_options():
    with pytest.raises(ValueError, match="num_envs"):
        ButtonsRoomsEngine(0)
    with pytest.raises(ValueError, match="finished"):
        ButtonsRoomsEngine(1, finished="pause")
    with pytest.raises(ValueError, match="max_episode_steps"):
        ButtonsRoomsEngine(1, max_episode_steps=0)
    with pytest.raises(ValueError, match="grid_shape"):
        ButtonsRoomsEngine(1, None, n_agents=40, grid_shape=(5, 5))
    with pytest.raises(ValueError, match="tokens"):
        ButtonsRoomsEngine(1, "[ A ][   ]")
    with pytest.raises(ValueError, match="seed"):
        ButtonsRoomsEngine(1).reset(seed=-3)
    with pytest.raises(TypeError, match="layout"):
        ButtonsRoomsEngine(1, layout=3)
    with pytest.raises(ValueError, match="fixed_map_seed"):
        ButtonsRoomsEngine(1, "2rooms_2agents", fixed_map_seed=3)
    with pytest.raises(ValueError, match="reset_mask"):
        ButtonsRoomsEngine(2).reset(reset_mask=np.array([True]))
    with pytest.raises(ValueError, match="first reset must include every env"):
        ButtonsRoomsEngine(2).reset(reset_mask=np.array([True, False]))
    # Integers reach the binding whole, or are refused by name (not a bare OverflowError).
    for name, bad, error, match in [
        ("max_states", -1, ValueError, "max_states: must be >= 0"),
        ("max_states", 2.5, TypeError, "max_states: expected an int"),
        ("max_episode_steps", 2**70, ValueError, "max_episode_steps: .* does not fit in 64 bits"),
        ("first_index", 2**63, ValueError, "first_index: .* does not fit in 64 bits"),
        ("gamma", "x", TypeError, "gamma: expected a float"),
    ]:
        with pytest.raises(error, match=match):
            ButtonsRoomsEngine(1, **{name: bad})
    engine = ButtonsRoomsEngine(1)
    reset(engine, seed=0)
    with pytest.raises(ValueError, match="agent: must be >= 0"):
        engine.task(0, -1)
    with pytest.raises(ValueError, match="i: .* does not fit in 64 bits"):
        engine.task(2**70, 0)


def test_render_ansi_and_rgb():
    env = ButtonsRoomsEngine(1, "2buttons_2agents")
    reset(env, seed=0)
    text = env.render_ansi()
    assert text.splitlines()[2].startswith("[ A ]") and "#,a" in text
    img = env.render_rgb(cell=8)
    assert img.shape == (72, 72, 3) and img.dtype == np.uint8


# -- random call sequences against the reference (hypothesis state machine) ---------------------

# Short episodes, so that random call sequences reach the time limit and the team reward.
LIMIT = 3
MACHINE_CASES = [
    ("2rooms_2agents", {"finished": "stop", "binary_reward": False}),
    ("2buttons_2agents", {"gamma": 0.9}),
    (None, {"n_agents": 2, "grid_shape": (4, 4), "n_tokens": 3, "n_token_repeat": 1}),
]


class ButtonsRoomsMachine(RuleBasedStateMachine):
    """The engine under random resets (all or masked, seeded or not), steps into fresh arrays
    or into ``make_buffers``, invalid actions and steps that need a reset, every copy checked
    against :class:`RefEnv` (autoreset disabled: the caller resets ended copies)."""

    @initialize(n=hst.integers(1, 3), case=hst.sampled_from(MACHINE_CASES))
    def setup(self, n, case):
        layout, options = case
        self.n = n
        self.env = ButtonsRoomsEngine(n, layout, max_episode_steps=LIMIT, **options)
        h, w = self.env.grid_shape
        self.lay = RefLayout(h, w, [], [], [], []) if layout is None else parse(layout_text(layout))
        self.ref_kw = {
            "max_steps": LIMIT,
            "binary": options.get("binary_reward", True),
            "gamma": options.get("gamma"),
            "finished_mode": options.get("finished", "act"),
            "phantom": options.get("phantom_padding", False),
        }
        self.buffers = self.env.make_buffers()
        self.refs: list = [None] * n
        self.ended = np.zeros(n, bool)
        self.started = False

    @rule(seed=hst.none() | hst.integers(0, 2**32), masked=hst.booleans(), data=hst.data())
    def reset(self, seed, masked, data):
        if seed is None and not self.started:
            seed = 0  # an unseeded first reset draws from the OS: hypothesis could not replay it
        mask = None
        if masked:
            mask = np.array(data.draw(hst.lists(hst.booleans(), min_size=self.n, max_size=self.n)))
            if not self.started and not mask.all():
                with pytest.raises(ValueError, match="first reset must include every env"):
                    self.env.reset(seed=seed, reset_mask=mask)
                return
        obs = reset(self.env, seed=seed, mask=mask)
        for i in range(self.n):
            if mask is None or mask[i]:
                self.refs[i] = _ref(self.env, i, self.lay, **self.ref_kw)
                self.ended[i] = False
        _compare_obs(self.env, obs, self.refs)
        self.started = True

    def actions(self, data):
        shape = (self.n, self.env.n_agents)
        flat = data.draw(
            hst.lists(
                hst.integers(0, 4), min_size=shape[0] * shape[1], max_size=shape[0] * shape[1]
            ),
            label="actions",
        )
        return np.array(flat, np.int64).reshape(shape)

    def can_step(self) -> bool:
        return self.started and not self.ended.any()

    @precondition(lambda self: self.can_step())
    @rule(data=hst.data(), into=hst.booleans())
    def step(self, data, into):
        actions = self.actions(data)
        if into:
            self.env.step_into(actions, self.buffers)
            out = self.buffers
            obs = self.env.observation(out)
        else:
            obs, _, _, _, out = step(self.env, actions)
        for i, ref in enumerate(self.refs):
            want = ref.step(actions[i].tolist())
            np.testing.assert_array_equal(out["label"][i], want["labels"])
            np.testing.assert_allclose(out["reward"][i], want["rewards"], rtol=1e-6)
            np.testing.assert_array_equal(out["terminated"][i], want["terminated"])
            np.testing.assert_array_equal(out["truncated"][i], want["truncated"])
            assert out["env_terminated"][i] == want["env_terminated"]
            assert out["env_truncated"][i] == want["env_truncated"]
        _compare_obs(self.env, obs, self.refs)
        self.ended = np.asarray(out["env_terminated"] | out["env_truncated"]).copy()
        assert (self.ended == self.env.ended()).all()

    @precondition(lambda self: not self.can_step())
    @rule(data=hst.data())
    def step_needs_reset(self, data):
        with pytest.raises(ResetNeeded):
            self.env.step(self.actions(data), "disabled")

    @precondition(lambda self: self.can_step())
    @rule(data=hst.data(), bad=hst.sampled_from([-1, 5, 2**40]))
    def invalid_action_changes_nothing(self, data, bad):
        actions = self.actions(data)
        actions[data.draw(hst.integers(0, self.n - 1)), 0] = bad
        with pytest.raises(ValueError, match="action"):
            self.env.step(actions, "disabled")


TestButtonsRoomsEngine = ButtonsRoomsMachine.TestCase
TestButtonsRoomsEngine.settings = settings(
    max_examples=max(settings.default.max_examples // 10, 10), stateful_step_count=30
)
