"""rad_envs.CDFA and CDFABatch against the ``dfa`` library's products, and their canonical form."""

import pickle

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rad_envs import CDFA, DFA, CDFABatch, CompositionalRADSampler, RADSampler
from rad_envs.interop import from_dfa, to_dfa


def random_dfa(rng, k, max_states=5):
    """A random DFA over ``k`` tokens with accepting sinks (some with an empty language)."""
    n = int(rng.integers(1, max_states + 1))
    table = rng.integers(0, n, size=(n, k))
    accepting = rng.random(n) < 0.3
    table[accepting] = np.arange(n)[accepting, None]
    return DFA(table, accepting, int(rng.integers(0, n)))


def lib_reward(product):
    if (~product).find_word() is None:
        return 1
    return -1 if product.find_word() is None else 0


def random_words(rng, k, n=6, max_len=8):
    return [rng.integers(0, k, size=int(rng.integers(0, max_len + 1))).tolist() for _ in range(n)]


def test_oracle_against_the_dfa_library():
    """Language, product and reward of thousands of random conjunctions, against ``dfa``."""
    rng = np.random.default_rng(7)
    rad = RADSampler(n_tokens=3, max_size=5)
    n_empty = 0
    for i in range(2000):
        k = 3 if i % 2 else int(rng.integers(1, 4))
        n_conj = int(rng.integers(1, 4))
        if i % 2:  # task-like conjuncts, whose products are rarely trivial
            dfas = [rad.sample(int(rng.integers(0, 2**31))) for _ in range(n_conj)]
        else:
            dfas = [random_dfa(rng, k) for _ in range(n_conj)]
        task = CDFA(dfas)
        lib = to_dfa(dfas[0])
        for d in dfas[1:]:
            lib = lib & to_dfa(d)
        assert task.to_dfa() == from_dfa(lib.minimize()), i
        assert task.reward() == lib_reward(lib), i
        assert task.is_rejecting() == (lib.find_word() is None), i
        n_empty += task.reward() == -1
        for w in random_words(rng, k):
            assert task.accepts(w) == lib.label(w), (i, w)
            u, v = w[: len(w) // 2], w[len(w) // 2 :]
            assert task.advance(u).accepts(v) == lib.label(w), (i, w)
    assert n_empty > 100  # the empty-language branch was exercised


def test_empty_conjunction_without_an_empty_conjunct():
    # Reach 0 never seeing 1, and reach 1 never seeing 0: each possible, both not.
    a = DFA([[1, 2, 0], [1, 1, 1], [2, 2, 2]], [False, True, False])
    b = DFA([[2, 1, 0], [1, 1, 1], [2, 2, 2]], [False, True, False])
    task = CDFA([a, b])
    assert not task.has_empty_conjunct()
    assert task.n_conjuncts == 2
    assert task.is_rejecting()
    assert task.reward() == -1 and task.reward(binary=True) == 0
    assert task.to_dfa() == DFA([[0, 0, 0]], [False])


def test_product_search_is_bounded():
    d = RADSampler(n_tokens=4).sample(1)
    task = CDFA([d.advance([]), RADSampler(n_tokens=4).sample(2)])
    with pytest.raises(ValueError, match="max_states"):
        task.to_dfa(max_states=1)
    with pytest.raises(ValueError, match="max_states: must be >= 1"):
        task.reward(max_states=0)


def test_bad_input_is_a_clear_error():
    d = DFA([[1, 0], [1, 1]], [False, True])
    with pytest.raises(ValueError, match="dfas: DFA 1 has 3 tokens"):
        CDFA([d, DFA([[0, 0, 0]], [True])])
    with pytest.raises(TypeError, match="dfas: item 1"):
        CDFA([d, "x"])
    with pytest.raises(TypeError, match="one DFA"):
        CDFA(d)
    with pytest.raises(TypeError, match="dfas: expected a sequence"):
        CDFA(3)
    with pytest.raises(ValueError, match="n_tokens"):
        CDFA([])
    with pytest.raises(ValueError, match="n_tokens"):
        CDFA([], n_tokens=0)
    with pytest.raises(ValueError, match="word"):
        CDFA([d]).advance([2])
    with pytest.raises(ValueError, match="word"):
        CDFA([], n_tokens=2).accepts([-1])
    with pytest.raises(TypeError, match="other"):
        CDFA([d]) & 3
    wider = DFA([[1, 0, 0], [1, 1, 1]], [False, True])
    for other in (wider, CDFA([wider])):
        with pytest.raises(ValueError, match=r"other: n_tokens differ \(2 vs 3\)"):
            CDFA([d]) & other
    with pytest.raises(TypeError, match="n_tokens"):
        CDFA([d], n_tokens=True)
    with pytest.raises(ValueError, match="max_states"):
        CDFA([d, d.advance([1])]).to_dfa(max_states=2**70)
    with pytest.raises(TypeError, match="max_states"):
        CDFA([d]).reward(max_states="big")


def test_conjunction_accepting_everything():
    top = CDFA([], n_tokens=3)
    assert top.is_accepting() and top.reward() == 1 and len(top) == 0
    assert top.to_dfa() == DFA([[0, 0, 0]], [True])
    assert CDFA([DFA([[0, 0, 0], [1, 1, 1]], [True, True])]) == top


def test_operators_pickling_and_repr():
    a = DFA([[1, 0], [1, 1]], [False, True])
    b = DFA([[0, 1], [1, 1]], [False, True])
    task = CDFA([a]) & b
    assert task == CDFA([a]) & CDFA([b]) == CDFA([b, a])
    assert b & CDFA([a]) == task  # DFA & CDFA conjoins too
    assert isinstance(a & b, DFA)  # while DFA & DFA stays the product
    assert pickle.loads(pickle.dumps(task)) == task
    assert hash(pickle.loads(pickle.dumps(task))) == hash(task)
    assert "n_conjuncts=2" in repr(task)
    assert {task, CDFA([a, b])} == {task}
    assert task != a  # a CDFA is not a DFA, whatever their languages


# -- canonical form: hypothesis properties --------------------------------------------------


@st.composite
def tables(draw, k, max_states=5):
    n = draw(st.integers(1, max_states))
    t = draw(
        st.lists(st.lists(st.integers(0, n - 1), min_size=k, max_size=k), min_size=n, max_size=n)
    )
    acc = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    t = [[q] * k if acc[q] else row for q, row in enumerate(t)]
    return t, acc, draw(st.integers(0, n - 1))


def renumbered(t, acc, start, perm):
    inv = {p: i for i, p in enumerate(perm)}
    n = len(acc)
    return DFA(
        [[perm[t[inv[q]][a]] for a in range(len(t[0]))] for q in range(n)],
        [acc[inv[q]] for q in range(n)],
        perm[start],
    )


@st.composite
def conjunctions(draw):
    k = draw(st.integers(1, 3))
    return k, draw(st.lists(tables(k), min_size=1, max_size=4))


@given(conjunctions(), st.randoms(use_true_random=False))
def test_prop_order_does_not_matter(conj, rnd):
    _, parts = conj
    dfas = [DFA(*p) for p in parts]
    shuffled = list(dfas)
    rnd.shuffle(shuffled)
    assert CDFA(dfas) == CDFA(shuffled)
    assert hash(CDFA(dfas)) == hash(CDFA(shuffled))


@given(conjunctions(), st.data())
def test_prop_bisimilar_copies_collapse(conj, data):
    _, parts = conj
    t, acc, start = data.draw(st.sampled_from(parts))
    perm = data.draw(st.permutations(range(len(acc))))
    copy = renumbered(t, acc, start, perm)
    base = CDFA([DFA(*p) for p in parts])
    assert CDFA([*base.conjuncts, copy]) == base
    assert CDFA([DFA(*p) for p in parts] + [copy]).n_conjuncts == base.n_conjuncts


@given(conjunctions(), st.integers(1, 4))
def test_prop_accept_all_conjuncts_are_dropped(conj, n):
    k, parts = conj
    top = DFA([[(q + 1) % n] * k for q in range(n)], [True] * n, sink_accepting=True)
    dfas = [DFA(*p) for p in parts]
    task = CDFA([*dfas, top])
    assert task == CDFA(dfas)
    assert all(not d.is_accepting() for d in task.conjuncts)


@given(conjunctions(), st.integers(1, 4))
def test_prop_empty_conjunct_makes_the_rejecting_task(conj, n):
    k, parts = conj
    # n states, none accepting: an empty language however the table looks.
    empty = DFA([[(q + 1) % n] * k for q in range(n)], [False] * n)
    task = CDFA([*(DFA(*p) for p in parts), empty])
    assert task == CDFA([DFA([[0] * k], [False])])
    assert task.has_empty_conjunct() and task.reward() == -1 and len(task) == 1


@given(conjunctions(), st.lists(st.integers(0, 2), max_size=6))
def test_prop_canonical_after_progression(conj, word):
    k, parts = conj
    word = [a % k for a in word]
    task = CDFA([DFA(*p) for p in parts])
    after = task.advance(word)
    assert after == CDFA(after.conjuncts, n_tokens=k)
    assert all(d.is_canonical() for d in after.conjuncts)
    assert after.to_dfa() == task.to_dfa().advance(word)


# -- batches ---------------------------------------------------------------------------------


def test_batch_steps_like_cdfa():
    sampler = CompositionalRADSampler(n_tokens=6)
    batch = sampler.sample_batch(64, seed=3)
    want = [batch.get(i) for i in range(64)]
    assert batch.shape == (64, 5, 10, 6)
    rng = np.random.default_rng(0)
    for _ in range(15):
        tokens = rng.integers(-1, 6, size=64)
        batch.advance(tokens)
        want = [w.advance([int(a)]) if a >= 0 else w for w, a in zip(want, tokens, strict=True)]
        assert [batch.get(i) for i in range(64)] == want
        assert batch.rewards().tolist() == [w.reward() for w in want]
        assert batch.rewards(binary=True).tolist() == [w.reward(binary=True) for w in want]
    n_conj, n_states = batch.n_conjuncts, batch.n_states
    acc, table = batch.accepting, batch.transitions
    for i, w in enumerate(want):
        assert n_conj[i] == len(w)
        for j, d in enumerate(w.conjuncts):
            m = d.n_states
            assert n_states[i, j] == m
            assert table[i, j, :m].tolist() == d.transitions.tolist()
            assert acc[i, j, :m].tolist() == d.accepting.tolist()
        # Unused slots hold the DFA accepting everything.
        assert (n_states[i, len(w) :] == 1).all() and acc[i, len(w) :, 0].all()


def test_batch_from_cdfas_and_errors():
    a = DFA([[1, 0], [1, 1]], [False, True])
    b = DFA([[0, 1], [1, 1]], [False, True])
    batch = CDFABatch.from_cdfas([CDFA([a, b]), CDFA([a]), CDFA([], n_tokens=2)])
    assert batch.shape == (3, 2, 2, 2) and len(batch) == 3
    assert batch.rewards().tolist() == [0, 0, 1]
    batch.advance([0, 1, 0])
    assert batch.get(0) == CDFA([b]) and batch.get(1) == CDFA([a]) and batch.get(-1).is_accepting()
    with pytest.raises(ValueError, match="tokens"):
        batch.advance([0, 2, 0])
    with pytest.raises(ValueError, match="tokens"):
        batch.advance([0, 0])
    with pytest.raises(IndexError):
        batch.get(3)
    with pytest.raises(ValueError, match="max_conjuncts"):
        CDFABatch.from_cdfas([CDFA([a, b])], max_conjuncts=1)
    with pytest.raises(ValueError, match="max_states"):
        batch.set(0, CDFA([DFA([[1, 0], [2, 1], [2, 2]], [False, False, True])]))
    with pytest.raises(TypeError, match="CDFA"):
        batch.set(0, a)
    with pytest.raises(ValueError, match="cdfas"):
        CDFABatch.from_cdfas([])
    with pytest.raises(ValueError, match="max_conjuncts"):
        CDFABatch(2, 0, 3, 2)
    with pytest.raises(MemoryError, match="batch"):
        CDFABatch(2**40, 64, 256, 8)
    with pytest.raises(ValueError, match="batch"):
        CDFABatch(2**50, 64, 256, 4096)
