"""The bisimulation game on conjunctions: every drawn pair differs in language (checked on the
products), a Python replay through ``CDFA`` gives the same rewards and observations, vector ==
single envs, independence of the batch size, pickling, Gymnasium conformance, bad input; and
``CDFA.shortest_distinguishing_word`` against the products' ``DFA`` one."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from hypothesis import given, settings
from hypothesis import strategies as st
from test_bisim import assert_same
from test_letter_conjunctions import task_of

from rad_envs import (
    CDFA,
    DFA,
    CDFABatch,
    CompositionalRADSampler,
    CompositionalReachAvoidSampler,
    CompositionalReachSampler,
    CompositionalSampler,
    ListSampler,
    RADSampler,
)
from rad_envs.envs import BisimEnv, BisimVectorEnv

BOUND = 1 << 20

SAMPLERS = [
    CompositionalRADSampler(n_tokens=10, max_conjuncts=3),
    CompositionalReachAvoidSampler(n_tokens=6, min_conjuncts=2, max_conjuncts=3),
    CompositionalReachSampler(n_tokens=4, max_conjuncts=4, p_conjuncts=None),
]


def padded(task: CDFA, env) -> dict:
    """``task`` padded as the observation pads it (``CDFABatch``'s layout)."""
    b = CDFABatch.from_cdfas([task], env.max_conjuncts, env.max_states)
    return {
        "transitions": b.transitions[0],
        "accepting": b.accepting[0],
        "n_states": b.n_states[0],
        "n_conjuncts": b.n_conjuncts[0],
    }


def same_task_obs(got: dict, want: dict, where: str) -> None:
    assert sorted(got) == sorted(want), where
    for k in want:
        np.testing.assert_array_equal(got[k], want[k], err_msg=f"{where}: {k}")


@pytest.mark.parametrize("binary", [False, True])
@pytest.mark.parametrize("sampler", SAMPLERS, ids=lambda s: type(s).__name__)
def test_game_matches_a_cdfa_replay(sampler, binary):
    env = BisimEnv(sampler=sampler, binary_reward=binary, max_episode_steps=30)
    rng = np.random.default_rng(0)
    ends = 0
    for seed in range(12):
        obs, _ = env.reset(seed=seed)
        left, right = env.left, env.right
        assert isinstance(left, CDFA) and isinstance(right, CDFA)
        # The pair differs in language: the products disagree on a word.
        word = left.shortest_distinguishing_word(right, max_states=BOUND)
        assert word is not None
        assert left.to_dfa().accepts(word) != right.to_dfa().accepts(word)
        same_task_obs(obs["left"], padded(left, env), "reset left")
        same_task_obs(obs["right"], padded(right, env), "reset right")
        assert task_of(obs["left"]) == left
        for t in range(30):
            # Even seeds play the distinguishing word (one side then accepts), odd ones
            # random tokens.
            scripted = seed % 2 == 0 and t < len(word)
            a = int(word[t]) if scripted else int(rng.integers(env.n_tokens))
            left, right = left.advance([a]), right.advance([a])
            rl = left.reward(binary=binary, max_states=BOUND)
            rr = right.reward(binary=binary, max_states=BOUND)
            before = (env.left, env.right)
            obs, reward, terminated, truncated, info = env.step(a)
            assert reward == rl - rr, (seed, t)
            assert terminated == (rl != 0 or rr != 0)
            assert info["task_changed"] == (left != before[0] or right != before[1])
            assert info["success"] == (terminated and reward > 0)
            assert (env.left, env.right) == (left, right)
            same_task_obs(obs["left"], padded(left, env), f"seed {seed} step {t}")
            same_task_obs(obs["right"], padded(right, env), f"seed {seed} step {t}")
            if terminated or truncated:
                ends += terminated
                break
        # Playing the whole word ends the episode at its last token at the latest.
        assert terminated or seed % 2 == 1 or len(word) > 30, (seed, word)
    assert ends >= 6, ends


def test_drawn_pairs_always_differ_and_sometimes_share_conjuncts():
    sampler = CompositionalReachSampler(n_tokens=3, max_conjuncts=3, max_size=3)
    game = gym.make_vec("RadBisim-v0", num_envs=200, sampler=sampler)
    game.reset(seed=0)
    shared = 0
    for i in range(200):
        left, right = game.unwrapped.left(i), game.unwrapped.right(i)
        assert left.to_dfa() != right.to_dfa()
        shared += bool(set(left.conjuncts) & set(right.conjuncts))
    # A small alphabet makes near-equal pairs common: the redraw test is exercised.
    assert shared > 10, shared


def test_check_env_and_observation_space():
    env = gym.make("RadBisim-v0", sampler=SAMPLERS[0])
    check_env(env.unwrapped)
    space = env.observation_space["left"]
    assert space["transitions"].shape == (3, 10, 10)
    assert space["n_conjuncts"].shape == ()
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    text = gym.make("RadBisim-v0", sampler=SAMPLERS[0], render_mode="ansi")
    text.reset(seed=0)
    assert "conjunct 0" in text.render()
    pic = gym.make("RadBisim-v0", sampler=SAMPLERS[0], render_mode="rgb_array")
    pic.reset(seed=0)
    frame = pic.render()
    assert frame.shape == (264, 516, 3) and frame.dtype == np.uint8


@pytest.mark.parametrize("mode", list(AutoresetMode), ids=lambda m: m.value)
def test_vector_env_equals_single_envs_and_any_batch_size(mode):
    n = 5
    sampler = SAMPLERS[1]
    vec = BisimVectorEnv(n, sampler=sampler, autoreset_mode=mode)
    big = BisimVectorEnv(40, sampler=sampler, autoreset_mode=mode)
    sync = SyncVectorEnv(
        [
            lambda i=i: BisimEnv(sampler=sampler, max_episode_steps=100, env_index=i)
            for i in range(n)
        ],
        autoreset_mode=mode,
    )
    assert vec.observation_space == sync.observation_space
    # Game i seeded with s replays the single env of stream index i seeded so.
    seeds = [11 * i + 5 for i in range(40)]
    a, _ = vec.reset(seed=seeds[:n])
    b, _ = sync.reset(seed=seeds[:n])
    c, _ = big.reset(seed=seeds)
    assert_same(a, b)
    assert_same(a, {s: {k: v[:n] for k, v in c[s].items()} for s in c})
    rng = np.random.default_rng(1)
    ended = 0
    for t in range(80):
        actions = rng.integers(0, vec.n_tokens, 40)
        got, want, wide = vec.step(actions[:n]), sync.step(actions[:n]), big.step(actions)
        for name, x, y in zip(
            ("obs", "reward", "terminated", "truncated"), got[:4], want[:4], strict=True
        ):
            assert_same(x, y, f"step {t} {name}")
        np.testing.assert_array_equal(got[1], wide[1][:n])
        for i in range(n):
            assert (vec.left(i), vec.right(i)) == (big.left(i), big.right(i)), (t, i)
        done = got[2] | got[3]
        ended += done.sum()
        wide_done = wide[2] | wide[3]
        if mode == AutoresetMode.DISABLED and wide_done.any():
            big.reset(options={"reset_mask": wide_done})
        if mode == AutoresetMode.DISABLED and done.any():
            assert_same(
                vec.reset(options={"reset_mask": done})[0],
                sync.reset(options={"reset_mask": done.copy()})[0],
            )
    assert ended > n


def test_pickling_keeps_the_game():
    env = BisimEnv(sampler=SAMPLERS[0], max_episode_steps=50)
    env.reset(seed=5)
    env.step(1)
    copy = pickle.loads(pickle.dumps(env))
    assert (copy.left, copy.right) == (env.left, env.right)
    for a in (2, 3, 0, 1, 4, 5, 6, 7, 8, 9):
        mine, theirs = env.step(a), copy.step(a)
        assert mine[1:] == theirs[1:]
        assert (copy.left, copy.right) == (env.left, env.right)
        if mine[2] or mine[3]:
            break


def test_bad_input_names_the_argument():
    with pytest.raises(ValueError, match="max_conjuncts"):
        BisimEnv(sampler=SAMPLERS[0], max_conjuncts=2)
    with pytest.raises(ValueError, match="max_conjuncts"):
        BisimEnv(sampler=RADSampler(), max_conjuncts=3)
    with pytest.raises(ValueError, match="max_product_states"):
        BisimEnv(sampler=CompositionalRADSampler(n_tokens=10, max_product_states=100))
    with pytest.raises(ValueError, match="sampler"):
        # Conjunctions of one DFA: every draw is the same task, so no pair can differ.
        one = CompositionalSampler(ListSampler([reach(0, 2)]), max_conjuncts=2)
        BisimEnv(sampler=one)
    with pytest.raises(TypeError, match="sampler"):
        BisimEnv(sampler="rad")
    env = BisimEnv(sampler=SAMPLERS[0])
    env.reset(seed=0)
    with pytest.raises(ValueError, match="outside 0..10"):
        env.step(10)
    engine = env.unwrapped.engine
    for call in (engine.left, engine.right, engine.elapsed):
        assert call(0) is not None
        with pytest.raises(ValueError, match="i: 1 is outside 0..1"):
            call(1)
        with pytest.raises(ValueError, match="i: must be >= 0, got -1"):
            call(-1)


def reach(token: int, k: int) -> DFA:
    return DFA([[1 if a == token else 0 for a in range(k)], [1] * k], [False, True])


def dfas(k: int):
    """Small random DFAs over ``k`` tokens, their accepting states made sinks (as ``DFA``
    requires)."""

    @st.composite
    def build(draw):
        n = draw(st.integers(1, 4))
        table = [[draw(st.integers(0, n - 1)) for _ in range(k)] for _ in range(n)]
        accepting = [draw(st.booleans()) for _ in range(n)]
        for q in range(n):
            if accepting[q]:
                table[q] = [q] * k
        return DFA(table, accepting)

    return build()


@settings(max_examples=150, deadline=None)
@given(st.lists(dfas(2), max_size=3), st.lists(dfas(2), max_size=3), st.booleans())
def test_distinguishing_word_is_the_products(left, right, share):
    a = CDFA(left, n_tokens=2)
    b = CDFA(left[::-1] + right if share else right, n_tokens=2)
    want = a.to_dfa().shortest_distinguishing_word(b.to_dfa())
    assert a.shortest_distinguishing_word(b) == want
    assert b.shortest_distinguishing_word(a) == want
    assert (want is None) == (a.to_dfa() == b.to_dfa())


def test_distinguishing_word_bounds_and_alphabet():
    both = CDFA([reach(0, 3), reach(1, 3)])
    product = CDFA([reach(0, 3) & reach(1, 3)])
    assert both != product and both.shortest_distinguishing_word(product) is None
    assert both.shortest_distinguishing_word(CDFA([reach(0, 3)])) == [0]
    with pytest.raises(ValueError, match="2"):
        both.shortest_distinguishing_word(product, max_states=2)
    with pytest.raises(ValueError, match="other"):
        both.shortest_distinguishing_word(CDFA([reach(0, 2)]))
