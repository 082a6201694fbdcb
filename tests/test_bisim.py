"""RadBisim-v0: the bisimulation game against a pure-Python reference, the Gymnasium and torchrl
APIs, autoreset modes, buffers, bad input, and random-policy statistics."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import reference_bisim as ref
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.wrappers import RecordEpisodeStatistics
from gymnasium.wrappers.vector import RecordEpisodeStatistics as RecordVectorEpisodeStatistics

from rad_envs import (
    DFA,
    ListSampler,
    ParitySampler,
    RADSampler,
    ReachAvoidRedemptionSampler,
    ReachAvoidSampler,
    ReachSampler,
)
from rad_envs.engines import BisimEngine
from rad_envs.envs.bisim import BisimEnv, BisimVectorEnv

MODES = [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED]


def decode(task: dict[str, np.ndarray], i: int) -> ref.Dfa:
    """Row ``i`` of a batched task observation as a reference DFA, checking its padding."""
    n = int(task["n_states"][i])
    table = task["transitions"][i][:n].tolist()
    accepting = task["accepting"][i][:n].tolist()
    rows, acc, _ = ref.pad((table, accepting), task["transitions"].shape[1])
    assert task["transitions"][i].tolist() == rows
    assert task["accepting"][i].tolist() == acc
    return table, accepting


def check_fresh_pair(obs: dict, i: int) -> tuple[ref.Dfa, ref.Dfa]:
    left, right = decode(obs["left"], i), decode(obs["right"], i)
    assert ref.minimize(*left) == left, "left is not canonical"
    assert ref.minimize(*right) == right, "right is not canonical"
    assert not ref.bisimilar(left, right), "a bisimilar pair was drawn"
    return left, right


def from_ref(d: ref.Dfa) -> DFA:
    return DFA(np.array(d[0]), np.array(d[1]))


def chain(tokens: list[int], n_tokens: int) -> DFA:
    """Accepts once ``tokens`` were seen in order (other tokens stutter)."""
    n = len(tokens) + 1
    table = np.tile(np.arange(n)[:, None], (1, n_tokens))
    for q, a in enumerate(tokens):
        table[q, a] = q + 1
    return DFA(table, np.arange(n) == n - 1)


def relabelled_copy(d: DFA) -> DFA:
    """A bisimilar, non-minimal copy of ``d``: states reversed plus an unreachable duplicate."""
    n, k = d.n_states, d.n_tokens
    perm = np.arange(n)[::-1]
    inv = np.argsort(perm)
    table = np.zeros((n + 1, k), np.int64)
    table[:n] = perm[d.transitions[inv]]
    table[n] = table[perm[0]]
    accepting = np.append(d.accepting[inv], d.accepting[0])
    return DFA(table, accepting, perm[0])


# --- the game against the reference -------------------------------------------------------


SOURCES = {
    "rad": dict(),
    "rad-binary": dict(binary_reward=True),
    "reach-avoid-padded": dict(sampler=ReachAvoidSampler(n_tokens=4, max_size=6), max_states=9),
    "parity-short": dict(sampler=ParitySampler(n_tokens=5, max_size=7), max_episode_steps=6),
    "rar": dict(sampler=ReachAvoidRedemptionSampler(n_tokens=4, max_size=9), binary_reward=True),
    "tiny-reach": dict(sampler=ReachSampler(n_tokens=2, max_size=3)),
}


@pytest.mark.parametrize("name", sorted(SOURCES))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_game_matches_reference_step_by_step(name, seed):
    kw = SOURCES[name]
    binary = kw.get("binary_reward", False)
    max_steps = kw.get("max_episode_steps", 100)
    n = 12
    game = BisimVectorEnv(n, **kw)
    env = RecordVectorEpisodeStatistics(game)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    pairs = [check_fresh_pair(obs, i) for i in range(n)]
    elapsed, ret = [0] * n, [0] * n
    ended = [False] * n
    for _ in range(120):
        actions = rng.integers(0, game.n_tokens, n)
        obs, reward, term, trunc, info = env.step(actions)
        for i in range(n):
            if ended[i]:
                # NEXT_STEP: this step reset env i.
                assert (reward[i], term[i], trunc[i]) == (0.0, False, False)
                pairs[i] = check_fresh_pair(obs, i)
                elapsed[i], ret[i], ended[i] = 0, 0, False
                continue
            left, right, r, te, tr = ref.step(
                *pairs[i], int(actions[i]), elapsed[i], binary, max_steps
            )
            assert decode(obs["left"], i) == left
            assert decode(obs["right"], i) == right
            assert reward[i] == r
            assert (bool(term[i]), bool(trunc[i])) == (te, tr)
            assert info["label"][i] == actions[i]
            assert info["task_changed"][i] == ((left, right) != pairs[i])
            assert info["success"][i] == (te and r > 0)
            pairs[i] = (left, right)
            elapsed[i] += 1
            ret[i] += r
            if te or tr:
                ended[i] = True
                assert info["_episode"][i]
                assert info["episode"]["r"][i] == ret[i]
                assert info["episode"]["l"][i] == elapsed[i]
            else:
                assert "episode" not in info or not info["_episode"][i]
        assert game.left(0) == from_ref(pairs[0][0]) and game.right(0) == from_ref(pairs[0][1])


def test_binary_rejection_does_not_end_the_episode():
    # Left: token 0 rejects for good, token 1 accepts. Right: token 1 rejects, token 0 accepts.
    left = DFA(np.array([[2, 1], [1, 1], [2, 2]]), np.array([False, True, False]))
    right = DFA(np.array([[1, 2], [1, 1], [2, 2]]), np.array([False, True, False]))
    for binary, want in [(False, (-2.0, True)), (True, (-1.0, True))]:
        env = BisimEnv(pairs=[(left, right)], binary_reward=binary)
        env.reset(seed=0)
        _, r, term, _, _ = env.step(0)
        assert (r, term) == want
    env = RecordEpisodeStatistics(
        BisimEnv(
            pairs=[(left, DFA(np.array([[0, 1], [1, 1]]), np.array([False, True])))],
            binary_reward=True,
        )
    )
    env.reset(seed=0)
    _, r, term, _, _ = env.step(0)  # left rejects: invisible with binary rewards
    assert (r, term) == (0.0, False)
    _, r, term, _, info = env.step(1)  # right accepts
    assert (r, term) == (-1.0, True)
    assert (info["episode"]["r"], info["episode"]["l"]) == (-1.0, 2)


@pytest.mark.parametrize(
    "sampler",
    [RADSampler(), ReachSampler(n_tokens=2, max_size=3), ReachAvoidSampler(n_tokens=2, max_size=3)],
    ids=["rad", "tiny-reach", "tiny-reach-avoid"],
)
def test_no_bisimilar_pair_is_ever_drawn(sampler):
    n = 64
    env = BisimVectorEnv(n, sampler=sampler, autoreset_mode="disabled")
    rng = np.random.default_rng(0)
    for seed in range(15):
        obs, _ = env.reset(seed=seed)
        for i in range(n):
            check_fresh_pair(obs, i)
        mask = rng.random(n) < 0.5
        mask[0] = True
        obs, _ = env.reset(options={"reset_mask": mask})
        for i in np.flatnonzero(mask):
            check_fresh_pair(obs, i)


def test_list_sampler_redraws_bisimilar_representations():
    a = chain([0, 1], 3)
    b = chain([1], 3)
    sampler = ListSampler([a, relabelled_copy(a), b])
    env = BisimVectorEnv(200, sampler=sampler)
    obs, _ = env.reset(seed=3)
    seen = set()
    for i in range(200):
        pair = (env.left(i), env.right(i))
        assert pair in [(a, b), (b, a)]
        seen.add(pair[0] == a)
        check_fresh_pair(obs, i)
    assert seen == {True, False}


def test_pairs_are_drawn_uniformly_in_order():
    p0 = (chain([0], 3), chain([1], 3))
    p1 = (chain([2, 2], 3), chain([2], 3))
    env = BisimVectorEnv(400, pairs=[p0, p1])
    env.reset(seed=0)
    firsts = [env.left(i) == p0[0] and env.right(i) == p0[1] for i in range(400)]
    for i in range(400):
        assert (env.left(i), env.right(i)) in (p0, p1)
    assert 120 < sum(firsts) < 280


# --- Gymnasium API ------------------------------------------------------------------------


def test_check_env_passes_without_warnings():
    # check_env wants a spec (to test every render mode), so the envs come from gym.make.
    check_env(gym.make("RadBisim-v0").unwrapped)
    check_env(gym.make("RadBisim-v0", binary_reward=True, sampler=ReachSampler(4)).unwrapped)
    env = gym.make("RadBisim-v0", render_mode="ansi")
    check_env(env.unwrapped)
    # The passive checker of gym.make watches every call (pytest turns warnings into errors).
    env.reset(seed=0)
    for _ in range(300):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    assert env.spec.max_episode_steps == 100
    assert "left (" in env.render() and "right (" in env.render()


def test_make_vec_uses_the_native_vector_env():
    env = gym.make_vec("RadBisim-v0", num_envs=5)
    assert isinstance(env, BisimVectorEnv)
    assert env.engine.max_episode_steps == 100
    assert env.autoreset_mode == AutoresetMode.NEXT_STEP
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    env = gym.make_vec("RadBisim-v0", num_envs=3, autoreset_mode=AutoresetMode.DISABLED)
    assert env.metadata["autoreset_mode"] == AutoresetMode.DISABLED
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["left"]["transitions"].shape == (3, 10, 10)


def assert_same(a, b, where="obs"):
    if isinstance(a, dict):
        assert isinstance(b, dict) and sorted(a) == sorted(b), f"{where}: {sorted(a)} vs {b}"
        for k in a:
            assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert a.shape == b.shape
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert (x is None) == (y is None), f"{where}[{i}]"
            if x is not None:
                assert_same(x, y, f"{where}[{i}]")
    else:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=where)


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.value)
@pytest.mark.parametrize("binary", [False, True])
def test_vector_env_equals_single_envs(mode, binary):
    n = 6
    seeds = [11 * i + 5 for i in range(n)]
    vec = BisimVectorEnv(n, binary_reward=binary, autoreset_mode=mode)
    # Game i with its own seed replays the single env of stream index i seeded so.
    sync = SyncVectorEnv(
        [
            lambda i=i: BisimEnv(binary_reward=binary, max_episode_steps=100, env_index=i)
            for i in range(n)
        ],
        autoreset_mode=mode,
    )
    assert vec.single_observation_space == sync.single_observation_space
    assert vec.observation_space == sync.observation_space
    assert vec.action_space == sync.action_space
    a, ia = vec.reset(seed=seeds)
    b, ib = sync.reset(seed=seeds)
    assert_same(a, b)
    assert_same(ia, ib, "reset info")
    rng = np.random.default_rng(1)
    ended = 0
    for t in range(150):
        actions = rng.integers(0, 10, n)
        got = vec.step(actions)
        want = sync.step(actions)
        for name, x, y in zip(
            ("obs", "reward", "terminated", "truncated", "info"), got, want, strict=True
        ):
            assert_same(x, y, f"step {t} {name}")
        done = got[2] | got[3]
        ended += done.sum()
        if mode == AutoresetMode.DISABLED and done.any():
            a, _ = vec.reset(options={"reset_mask": done})
            b, _ = sync.reset(options={"reset_mask": done.copy()})
            assert_same(a, b, f"reset {t}")
    assert ended > 20


def test_seeding_is_per_env_stream():
    a = BisimVectorEnv(3)
    b = BisimVectorEnv(7)
    oa, _ = a.reset(seed=9)
    ob, _ = b.reset(seed=9)
    for side in ("left", "right"):
        for k in oa[side]:
            np.testing.assert_array_equal(oa[side][k], ob[side][k][:3])
    single = BisimEnv()
    o, _ = single.reset(seed=9)
    np.testing.assert_array_equal(o["left"]["transitions"], oa["left"]["transitions"][0])
    # A different seed gives different pairs; the same seed the same rollout.
    oc, _ = a.reset(seed=10)
    assert not np.array_equal(oc["left"]["transitions"], oa["left"]["transitions"])
    actions = np.array([1, 2, 3])
    runs = []
    for _ in range(2):
        a.reset(seed=4)
        runs.append([a.step(actions)[1].tolist() for _ in range(30)])
    assert runs[0] == runs[1]


def test_unseeded_resets_differ_between_instances():
    a, _ = BisimVectorEnv(32).reset()
    b, _ = BisimVectorEnv(32).reset()
    assert not np.array_equal(a["left"]["transitions"], b["left"]["transitions"])


def test_disabled_mode_resets_by_mask_only():
    n = 8
    env = BisimVectorEnv(n, autoreset_mode="disabled")
    obs, _ = env.reset(seed=2)
    before = {s: {k: v.copy() for k, v in obs[s].items()} for s in obs}
    mask = np.zeros(n, bool)
    mask[[1, 4]] = True
    obs, _ = env.reset(options={"reset_mask": mask})
    for s in obs:
        for k in obs[s]:
            np.testing.assert_array_equal(obs[s][k][~mask], before[s][k][~mask])
    assert not np.array_equal(obs["left"]["transitions"][mask], before["left"]["transitions"][mask])
    while True:
        _, _, term, trunc, _ = env.step(np.zeros(n, np.int64))
        done = term | trunc
        if done.any():
            break
    with pytest.raises(ResetNeeded, match="episode has ended"):
        env.step(np.zeros(n, np.int64))
    env.reset(options={"reset_mask": done})
    env.step(np.zeros(n, np.int64))


def test_same_step_final_obs_is_the_last_observation():
    n = 16
    same = BisimVectorEnv(n, autoreset_mode="same_step")
    nxt = BisimVectorEnv(n, autoreset_mode="next_step")
    same.reset(seed=0)
    nxt.reset(seed=0)
    rng = np.random.default_rng(0)
    first_done = np.zeros(n, bool)
    for _ in range(40):
        actions = rng.integers(0, 10, n)
        o1, r1, te1, tr1, i1 = same.step(actions)
        o2, r2, te2, tr2, i2 = nxt.step(actions)
        done = te1 | tr1
        live = ~first_done
        np.testing.assert_array_equal(r1[live], r2[live])
        for i in np.flatnonzero(done & live):
            final = i1["final_obs"][i]
            np.testing.assert_array_equal(
                final["left"]["transitions"], o2["left"]["transitions"][i]
            )
            assert final["right"]["n_states"].shape == ()
            assert i1["final_info"]["success"][i] == i2["success"][i]
            assert i1["final_info"]["label"][i] == actions[i] and i1["label"][i] == -1
            # ...and the observation returned is the first of the next episode.
            check_fresh_pair(o1, i)
        first_done |= done
    assert first_done.sum() > n // 2


def test_render_ansi_shows_both_dfas():
    env = BisimEnv(render_mode="ansi", max_episode_steps=100)
    env.reset(seed=0)
    text = env.render()
    assert text.startswith("bisimulation game: step 0/100, ternary reward")
    unlimited = BisimEnv(render_mode="ansi")  # no time limit of its own (gym.make adds one)
    unlimited.reset(seed=0)
    assert unlimited.render().startswith("bisimulation game: step 0, ternary reward")
    assert f"left ({env.left.n_states} states" in text
    assert f"right ({env.right.n_states} states" in text
    assert text.count("accepting") >= 2
    vec = BisimVectorEnv(3, render_mode="ansi")
    vec.reset(seed=0)
    frames = vec.render()
    assert len(frames) == 3 and all("right (" in f for f in frames)
    assert BisimEnv().render() is None


def test_render_rgb_draws_both_dfas_as_graphs_with_their_current_states():
    from rad_envs.envs.bisim import (
        ACCEPTING,
        CURRENT,
        EDGE,
        OTHER,
        PANEL,
        node_centres,
        node_radius,
        render_dfa,
    )

    env = BisimEnv(render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.dtype == np.uint8 and img.shape == (PANEL + 8, 2 * PANEL + 4, 3)
    for k, d in enumerate((env.left, env.right)):
        panel = img[8:, k * (PANEL + 4) : k * (PANEL + 4) + PANEL]
        np.testing.assert_array_equal(panel, render_dfa(d))
        r = node_radius(d.n_states)
        for q, (y, x) in enumerate(node_centres(d.n_states).round().astype(int)):
            assert tuple(panel[y, x]) == (ACCEPTING if d.accepting[q] else OTHER)
            ringed = tuple(panel[y - r + 2, x]) == CURRENT  # just inside the disc's edge
            assert ringed == (q == d.start)
    # A chain 0 -a-> 1 -a-> 2 (accepting sink), every other token a self-loop.
    chain = DFA([[1, 0], [2, 1], [2, 2]], [False, False, True])
    pic = render_dfa(chain)
    c = node_centres(3)
    assert tuple(pic[tuple(((c[0] + c[1]) / 2).round().astype(int))]) == EDGE
    assert tuple(pic[tuple(((c[1] + c[2]) / 2).round().astype(int))]) == EDGE
    assert tuple(pic[tuple(((c[0] + c[2]) / 2).round().astype(int))]) == (255, 255, 255)
    assert tuple(pic[tuple(c[2].round().astype(int))]) == ACCEPTING
    # The picture follows the game: it changes when a DFA progresses.
    before = env.render()
    for token in range(env.n_tokens):
        _, _, term, trunc, info = env.step(token)
        if info["task_changed"] or term or trunc:
            break
    assert not np.array_equal(env.render(), before)
    vec = BisimVectorEnv(2, render_mode="rgb_array")
    vec.reset(seed=0)
    frames = vec.render()
    assert len(frames) == 2 and all(f.shape == img.shape for f in frames)


# --- buffers ------------------------------------------------------------------------------


def test_engine_outputs_are_the_declared_buffers():
    engine = BisimEngine(3)
    layout = engine.layout()
    assert layout["left_transitions"] == ("uint8", (3, 10, 10), "obs")
    assert layout["reward"] == ("float32", (3,), "step")
    assert layout["final_right_n_states"] == ("int64", (3,), "final")
    out = engine.reset(seed=0)
    assert sorted(out) == sorted(k for k, (_, _, g) in layout.items() if g == "obs")
    out = engine.step(np.zeros(3, np.int64), "same_step")
    assert sorted(out) == sorted(layout)
    for name, (dtype, shape, _) in layout.items():
        assert (out[name].dtype, out[name].shape) == (np.dtype(dtype), shape), name


@pytest.mark.parametrize("mode", ["next_step", "same_step", "disabled"])
def test_step_into_writes_the_given_buffers(mode):
    a, b = BisimEngine(20), BisimEngine(20)
    obs_a = a.reset(seed=1)
    out = b.make_buffers()
    b.reset_into(out, seed=1)
    for k in obs_a:
        np.testing.assert_array_equal(obs_a[k], out[k])
    ids = {id(x) for x in (out["reward"], out["left_transitions"])}
    rng = np.random.default_rng(0)
    for _ in range(50):
        actions = rng.integers(0, 10, 20)
        got = a.step(actions, mode)
        b.step_into(actions, out, mode)
        done = got["terminated"] | got["truncated"]
        for k, v in got.items():
            if k.startswith("final_"):
                np.testing.assert_array_equal(v[done], out[k][done], err_msg=k)
            else:
                np.testing.assert_array_equal(v, out[k], err_msg=k)
        if mode == "disabled" and done.any():
            a.reset(reset_mask=done)
            b.reset_into(out, reset_mask=done)
    assert ids == {id(x) for x in (out["reward"], out["left_transitions"])}


def test_default_calls_return_fresh_arrays():
    env = BisimVectorEnv(4)
    o1, _ = env.reset(seed=0)
    o2, _, _, _, _ = env.step(np.zeros(4, np.int64))
    o3, r3, _, _, _ = env.step(np.zeros(4, np.int64))
    for side in ("left", "right"):
        for k in o1[side]:
            assert not np.shares_memory(o1[side][k], o2[side][k])
            assert not np.shares_memory(o2[side][k], o3[side][k])
    assert r3.dtype == np.float32


def test_step_into_rejects_bad_buffers():
    engine = BisimEngine(4)
    engine.reset(seed=0)
    zeros = np.zeros(4, np.int64)
    out = engine.make_buffers()
    out["reward"] = np.zeros(4, np.float64)
    with pytest.raises(TypeError, match="reward"):
        engine.step_into(zeros, out)
    out = engine.make_buffers()
    out["left_transitions"] = np.zeros((4, 10, 9), np.uint8)
    with pytest.raises(ValueError, match=r"left_transitions.*shape \[4, 10, 10\]"):
        engine.step_into(zeros, out)
    out = engine.make_buffers()
    out["left_transitions"] = np.asfortranarray(out["left_transitions"])
    with pytest.raises(ValueError, match="C-contiguous"):
        engine.step_into(zeros, out)
    out = engine.make_buffers()
    del out["terminated"]
    with pytest.raises(ValueError, match="terminated"):
        engine.step_into(zeros, out)
    out = engine.make_buffers(final=False)
    with pytest.raises(ValueError, match="final_left_transitions"):
        engine.step_into(zeros, out, "same_step")
    with pytest.raises(ValueError, match="autoreset_mode"):
        engine.step(zeros, "sometimes")


def test_bad_actions_and_options_raise_clear_errors():
    env = BisimVectorEnv(4)
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(4, np.int64))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="outside 0..10"):
        env.step(np.array([0, 1, 10, 2]))
    with pytest.raises(ValueError, match="outside 0..10"):
        env.step(np.array([0, -1, 0, 2]))
    with pytest.raises(TypeError, match="integer"):
        env.step(np.zeros(4))
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        env.step(np.zeros(3, np.int64))
    with pytest.raises(ValueError, match="shape"):
        env.reset(options={"reset_mask": np.ones(3, bool)})
    with pytest.raises(TypeError, match="reset_mask"):
        env.reset(options={"reset_mask": np.ones(4, np.float32)})
    with pytest.raises(ValueError, match="one seed per env"):
        env.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="seed: must be >= 0"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="seed: must be >= 0"):
        env.reset(seed=[0, 1, -2, 3])
    single = BisimEnv(max_episode_steps=100)
    with pytest.raises(ResetNeeded):
        single.step(0)
    single.reset(seed=0)
    with pytest.raises(ValueError, match="outside 0..10"):
        single.step(10)
    with pytest.raises(ValueError, match="outside 0..10"):
        single.step(-1)
    with pytest.raises(TypeError, match="expected an int"):
        single.step(1.5)
    while True:
        _, _, term, trunc, _ = single.step(0)
        if term or trunc:
            break
    with pytest.raises(ResetNeeded, match="ended"):
        single.step(0)


def test_bad_constructor_arguments_raise_clear_errors():
    a, b = chain([0], 3), chain([1], 3)
    with pytest.raises(ValueError, match="num_envs"):
        BisimVectorEnv(0)
    with pytest.raises(ValueError, match="max_episode_steps"):
        BisimEnv(max_episode_steps=0)
    with pytest.raises(ValueError, match="max_states"):
        BisimEnv(max_states=5)
    with pytest.raises(TypeError, match="sampler"):
        BisimEnv(sampler="rad")
    with pytest.raises(TypeError, match="binary_reward"):
        BisimEnv(binary_reward=1)
    with pytest.raises(ValueError, match="not both"):
        BisimEnv(sampler=RADSampler(), pairs=[(a, b)])
    with pytest.raises(ValueError, match="pair 1 is bisimilar"):
        BisimEnv(pairs=[(a, b), (a, relabelled_copy(a))])
    never_0 = DFA([[0, 0, 0]], [True]).product(chain([0], 3), "minus")
    with pytest.raises(ValueError, match="pair 0, DFA 1: state 0 is accepting but token 0 leads"):
        BisimEnv(pairs=[(a, never_0)])
    with pytest.raises(ValueError, match="tokens"):
        BisimEnv(pairs=[(a, chain([1], 4))])
    with pytest.raises(ValueError, match="empty"):
        BisimEnv(pairs=[])
    with pytest.raises(TypeError, match="pair of DFAs"):
        BisimEnv(pairs=[(a, "b")])
    with pytest.raises(TypeError, match=r"sequence of \(DFA, DFA\) pairs"):
        BisimEnv(pairs=[a, b])
    with pytest.raises(ValueError, match="the same DFA"):
        BisimEnv(sampler=ListSampler([a, relabelled_copy(a)]))
    with pytest.raises(ValueError, match="autoreset_mode"):
        BisimVectorEnv(2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="render_mode"):
        BisimEnv(render_mode="human")


# --- random-policy statistics -------------------------------------------------------------

# The JAX DFABisimEnv under a uniform random policy: (episodes, P(return), mean length).
# docs/semantics.md#bisimulation-game's table (300 episodes), and larger runs of
# `benchmarks/anchor/bench_bisim.py --episodes 4096 --sizes 256 [--binary --episodes 2048]`
# (the first episodes of each of 256 envs, so that long episodes are not left out).
JAX_RANDOM_POLICY = {
    False: [
        (300, {-2: 0.003, -1: 0.497, 0: 0.030, 1: 0.457, 2: 0.013}, 4.8),
        (4096, {-2: 0.01587, -1: 0.47803, 0: 0.04126, 1: 0.44873, 2: 0.01611}, 4.5066),
    ],
    True: [
        (300, {-1: 0.457, 0: 0.127, 1: 0.417}, 18.7),
        (2048, {-1: 0.44434, 0: 0.13672, 1: 0.41895}, 18.3604),
    ],
}


def random_episodes(binary: bool, n_envs: int, per_env: int):
    """The first ``per_env`` episodes of each of ``n_envs`` games under a uniform random policy.

    Taking a fixed number per env keeps the sample unbiased (stopping at a fixed total would
    leave out the longest episodes, still running at the end).
    """
    env = RecordVectorEpisodeStatistics(BisimVectorEnv(n_envs, binary_reward=binary))
    env.reset(seed=123)
    rng = np.random.default_rng(7)
    count = np.zeros(n_envs, np.int64)
    returns, lengths = [], []
    while (count < per_env).any():
        _, _, _, _, info = env.step(rng.integers(0, 10, n_envs))
        if "episode" in info:
            done = info["_episode"]
            keep = done & (count < per_env)
            returns.extend(info["episode"]["r"][keep].tolist())
            lengths.extend(info["episode"]["l"][keep].tolist())
            count += done
    return np.array(returns), np.array(lengths)


@pytest.mark.parametrize("binary", [False, True])
def test_random_policy_returns_match_the_jax_env(binary):
    """Our distribution agrees with each JAX sample within 3.5 standard errors of the difference
    (we draw 20,000 episodes), and is symmetric in left and right."""
    returns, lengths = random_episodes(binary, 250, 80)
    n = len(returns)
    assert n == 20_000
    for n_jax, table, jax_length in JAX_RANDOM_POLICY[binary]:
        assert set(np.unique(returns)) <= set(table)
        for value, p_jax in table.items():
            p = (returns == value).mean()
            pooled = (p * n + p_jax * n_jax) / (n + n_jax)
            se = math.sqrt(pooled * (1 - pooled) * (1 / n + 1 / n_jax))
            assert abs(p - p_jax) < 3.5 * se + 1e-3, f"P(return={value}) = {p:.4f} vs {p_jax}"
        se_len = lengths.std() * math.sqrt(1 / n + 1 / n_jax)
        assert abs(lengths.mean() - jax_length) < 3.5 * se_len, (lengths.mean(), jax_length)
    assert lengths.max() <= 100 and lengths.min() >= 1
    # Swapping left and right negates the return, and both DFAs are drawn alike.
    for value in (1, 2) if not binary else (1,):
        p, q = (returns == value).mean(), (returns == -value).mean()
        assert abs(p - q) < 3.5 * math.sqrt((p + q) / n) + 1e-3


# --- torchrl ------------------------------------------------------------------------------


def test_torchrl_env_passes_check_env_specs():
    pytest.importorskip("torchrl")
    from torchrl.envs.utils import check_env_specs

    from rad_envs.torchrl.bisim import BisimTorchEnv

    env = BisimTorchEnv(4, seed=0)
    check_env_specs(env)
    check_env_specs(BisimTorchEnv(3, binary_reward=True, sampler=ReachSampler(n_tokens=4)))
    assert env.action_key == "action"
    assert env.action_spec.space.n == 10
    assert env.reward_spec.shape == (4, 1) and env.reward_spec.dtype.is_floating_point
    assert ("left", "transitions") in env.observation_spec.keys(True, True)
    td = env.reset()
    assert td["left", "transitions"].shape == (4, 10, 10)
    assert td["right", "n_states"].shape == (4,)


def test_torchrl_env_plays_the_same_game_as_the_vector_env():
    torch = pytest.importorskip("torch")
    pytest.importorskip("torchrl")
    from tensordict import TensorDict

    from rad_envs.torchrl.bisim import BisimTorchEnv

    n, steps = 6, 80
    actions = np.random.default_rng(0).integers(0, 10, (steps, n))
    env = BisimTorchEnv(n)
    env.set_seed(5)
    calls = iter(range(steps))

    def policy(td):
        td["action"] = torch.as_tensor(actions[next(calls)])
        return td

    roll = env.rollout(steps, policy, break_when_any_done=False)
    vec = BisimVectorEnv(n, autoreset_mode="disabled")
    obs, _ = vec.reset(seed=5)
    returns = np.zeros(n)
    for t in range(steps):
        np.testing.assert_array_equal(
            roll["left", "transitions"][:, t].numpy(), obs["left"]["transitions"]
        )
        obs, reward, term, trunc, _ = vec.step(actions[t])
        nxt = roll["next"][:, t]
        np.testing.assert_array_equal(nxt["reward"].squeeze(-1).numpy(), reward)
        np.testing.assert_array_equal(nxt["terminated"].squeeze(-1).numpy(), term)
        np.testing.assert_array_equal(nxt["right", "n_states"].numpy(), obs["right"]["n_states"])
        returns += reward
        done = term | trunc
        np.testing.assert_array_equal(nxt["done"].squeeze(-1).numpy(), done)
        np.testing.assert_array_equal(nxt["episode_return"].squeeze(-1).numpy(), returns)
        if done.any():
            returns[done] = 0
            obs, _ = vec.reset(options={"reset_mask": done})
    assert roll["next", "done"].sum() > 10
    # A partial reset redraws only the masked games (torchrl passes the current data along).
    before = env.reset()
    games = [(env.left(i), env.right(i)) for i in range(n)]
    mask = torch.tensor([True, False, True, False, False, False])
    td = before.clone()
    td["_reset"] = mask.unsqueeze(-1)
    after = env.reset(td)
    for i in range(n):
        assert ((env.left(i), env.right(i)) == games[i]) == (not mask[i])
        assert torch.equal(after["left", "transitions"][i], before["left", "transitions"][i]) == (
            not mask[i]
        )
    assert not after["done"].any()
    # _reset itself reports the current pair of the games it does not reset.
    raw = env._reset(TensorDict({"_reset": mask.unsqueeze(-1)}, batch_size=[n]))
    assert torch.equal(raw["left", "transitions"][~mask], after["left", "transitions"][~mask])


def test_torchrl_gym_wrapper_accepts_the_disabled_vector_env():
    pytest.importorskip("torchrl")
    from torchrl.envs import GymWrapper
    from torchrl.envs.utils import check_env_specs

    env = GymWrapper(BisimVectorEnv(4, autoreset_mode=AutoresetMode.DISABLED))
    check_env_specs(env)
    env.rollout(30, break_when_any_done=False)
