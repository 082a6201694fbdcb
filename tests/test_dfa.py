"""rad_envs.DFA against the shared corpus, the pure-Python reference and the ``dfa`` library."""

import pickle
import tomllib
from pathlib import Path

import dfa as dfalib
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference import RefDFA

from rad_envs import DFA
from rad_envs.interop import from_dfa, to_dfa

CORPUS = tomllib.loads((Path(__file__).parent / "data" / "dfa_cases.toml").read_text())


def optional_word(v):
    return None if v == "none" else v


@pytest.mark.parametrize("case", CORPUS["case"], ids=lambda c: c["name"])
def test_dfa_corpus_case(case):
    d = DFA(case["transitions"], case["accepting"], case["start"])
    ref = RefDFA.of(case["transitions"], case["accepting"], case["start"])
    for m in (d.minimize(), ref.minimize()):
        assert np.asarray(m.transitions).tolist() == case["canonical_transitions"]
        assert np.asarray(m.accepting).tolist() == case["canonical_accepting"]
    for w in case["accepts"]:
        assert d.accepts(w) and ref.accepts(w)
    for w in case["rejects"]:
        assert not d.accepts(w) and not ref.accepts(w)
    assert d.reward() == ref.reward() == case["reward"]
    want = optional_word(case["shortest_accepting_word"])
    assert d.shortest_accepting_word() == ref.shortest_accepting_word() == want


@pytest.mark.parametrize("pair", CORPUS["pair"], ids=lambda p: p["name"])
def test_dfa_corpus_pair(pair):
    left = DFA(**pair["left"])
    right = DFA(**pair["right"])
    assert left.is_bisimilar(right) == (left == right) == pair["bisimilar"]
    assert (hash(left) == hash(right)) or not pair["bisimilar"]
    want = optional_word(pair["distinguishing_word"])
    assert left.shortest_distinguishing_word(right) == want
    ref_l, ref_r = RefDFA.of(**pair["left"]), RefDFA.of(**pair["right"])
    assert ref_l.shortest_distinguishing_word(ref_r) == want


@st.composite
def dfas(draw, n_tokens=None, max_states=6, sinks=True):
    n = draw(st.integers(1, max_states))
    k = n_tokens or draw(st.integers(1, 4))
    table = draw(
        st.lists(st.lists(st.integers(0, n - 1), min_size=k, max_size=k), min_size=n, max_size=n)
    )
    accepting = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    start = draw(st.integers(0, n - 1))
    if sinks:
        table = [[q] * k if accepting[q] else row for q, row in enumerate(table)]
    return table, accepting, start


@st.composite
def pairs(draw, sinks=True):
    k = draw(st.integers(1, 3))
    left = draw(dfas(n_tokens=k, sinks=sinks))
    if draw(st.booleans()):
        # A relabelled copy with the states permuted, so that bisimilar pairs are common.
        t, acc, start = left
        perm = draw(st.permutations(range(len(acc))))
        inv = {p: i for i, p in enumerate(perm)}
        right = (
            [[perm[t[inv[q]][a]] for a in range(k)] for q in range(len(acc))],
            [acc[inv[q]] for q in range(len(acc))],
            perm[start],
        )
    else:
        right = draw(dfas(n_tokens=k, sinks=sinks))
    return left, right


words = st.lists(st.integers(0, 3), max_size=8)


def make(spec, sinks=True):
    t, acc, start = spec
    d = (
        DFA(t, acc, start)
        if sinks
        else DFA.from_dict({"transitions": t, "accepting": acc, "start": start})
    )
    return d, RefDFA.of(t, acc, start)


@given(dfas())
def test_dfa_minimize_matches_reference(spec):
    d, ref = make(spec)
    m, rm = d.minimize(), ref.minimize()
    assert m.transitions.tolist() == [list(r) for r in rm.transitions]
    assert m.accepting.tolist() == list(rm.accepting)
    assert m.is_canonical() and m == d
    assert d.reward() == ref.reward() and d.reward(binary=True) == ref.reward(binary=True)
    assert d.is_accepting() == ref.is_accepting() and d.is_rejecting() == ref.is_rejecting()


@given(dfas(), words, words)
def test_dfa_advance_matches_reference(spec, w1, w2):
    d, ref = make(spec)
    k = d.n_tokens
    w1, w2 = [a % k for a in w1], [a % k for a in w2]
    a = d.advance(w1)
    ra = ref.advance(w1)
    assert a.transitions.tolist() == [list(r) for r in ra.transitions]
    assert a.advance(w2) == d.advance(w1 + w2)
    if w1:
        assert d.advance(w1[0]) == d.advance([w1[0]])
    assert d.accepts(w1) == ref.accepts(w1)


@given(pairs(sinks=False))
def test_dfa_bisimilarity_matches_reference(pair):
    (d, ref), (e, ref_e) = make(pair[0], sinks=False), make(pair[1], sinks=False)
    same = ref.same_language(ref_e)
    assert d.is_bisimilar(e) == (d == e) == same
    if same:
        assert hash(d) == hash(e)
    w = d.shortest_distinguishing_word(e)
    rw = ref.shortest_distinguishing_word(ref_e)
    assert (w is None) == (rw is None)
    if w is not None:
        assert len(w) == len(rw) and d.accepts(w) != e.accepts(w)


@given(pairs(sinks=False), st.sampled_from(["and", "or", "xor", "minus"]))
def test_dfa_products_match_reference(pair, op):
    (d, ref), (e, ref_e) = make(pair[0], sinks=False), make(pair[1], sinks=False)
    p = d.product(e, op)
    want = ref.product(ref_e, op)
    assert p.is_bisimilar(
        DFA.from_dict({"transitions": want.transitions, "accepting": want.accepting, "start": 0})
    )
    assert p == {"and": d & e, "or": d | e, "xor": d ^ e, "minus": d - e}[op]
    assert (~d).shortest_distinguishing_word(d) == []  # a complement disagrees everywhere


def to_lib(d: DFA):
    acc, table = d.accepting.tolist(), d.transitions.tolist()
    return dfalib.DFA(
        start=d.start,
        inputs=range(d.n_tokens),
        label=lambda s: acc[s],
        transition=lambda s, a: table[s][a],
    )


@given(pairs(sinks=False))
def test_dfa_operations_agree_with_dfa_library(pair):
    (d, _), (e, _) = make(pair[0], sinks=False), make(pair[1], sinks=False)
    ld, le = to_lib(d), to_lib(e)
    # The dfa library's == is language equivalence: an independent second oracle.
    assert (ld == le) == (d == e)
    for ours, theirs in [(d & e, ld & le), (d | e, ld | le), (d ^ e, ld ^ le), (~d, ~ld)]:
        assert to_lib(ours) == theirs
    assert to_lib(d.minimize()) == ld
    if d.n_tokens > 0:
        assert to_lib(d.advance(0)) == ld.advance([0])


@given(dfas())
def test_dfa_shortest_accepting_word_matches_reference(spec):
    d, ref = make(spec)
    w = d.shortest_accepting_word()
    assert w == ref.shortest_accepting_word()
    assert (w is None) == d.is_rejecting()


@given(dfas(sinks=False))
def test_dfa_round_trips(spec):
    d, _ = make(spec, sinks=False)
    for back in (
        pickle.loads(pickle.dumps(d)),
        DFA.from_dict(d.to_dict()),
        from_dfa(to_dfa(d), sink_accepting=False) if d.accepting_are_sinks else d,
    ):
        assert back == d
    assert pickle.loads(pickle.dumps(d)).transitions.tolist() == d.transitions.tolist()


def test_dfa_from_dfa_library_object():
    lib = dfalib.DFA(
        start="idle",
        inputs={"b", "a"},
        label=lambda s: s == "done",
        transition=lambda s, c: "done" if s == "done" or (s == "idle" and c == "a") else s,
    )
    d = from_dfa(lib)
    assert d.accepts([0]) and not d.accepts([1])
    assert from_dfa(lib, tokens=["b", "a"]).accepts([1])
    with pytest.raises(ValueError, match="tokens"):
        from_dfa(lib, tokens=["a"])
    with pytest.raises(TypeError, match="obj"):
        from_dfa(object())


def test_dfa_attributes_are_read_only_numpy():
    d = DFA([[1, 0], [1, 1]], [False, True])
    assert d.transitions.dtype == np.int64 and d.transitions.shape == (2, 2)
    assert d.accepting.dtype == np.bool_
    with pytest.raises(ValueError):
        d.transitions[0, 0] = 1
    with pytest.raises(ValueError):
        d.accepting[0] = True
    assert (d.start, d.n_states, d.n_tokens) == (0, 2, 2)


def test_dfa_sink_accepting_option():
    with pytest.raises(
        ValueError, match="accepting: state 1 is accepting but token 0 leads to state 0"
    ):
        DFA([[1], [0]], [False, True])
    d = DFA([[1], [0]], [False, True], sink_accepting=True)
    assert d.accepting_are_sinks and d.accepts([0, 0])
    g = DFA.from_dict({"transitions": [[1], [0]], "accepting": [False, True], "start": 0})
    assert not g.accepting_are_sinks and not g.accepts([0, 0])
    assert g.sink_accepting() == d


def test_dfa_to_dot_lists_states_and_edges():
    dot = DFA([[1, 0], [1, 1]], [False, True]).to_dot()
    assert (
        "1 [shape=doublecircle]" in dot
        and '0 -> 1 [label="0"]' in dot
        and '0 -> 0 [label="1"]' in dot
    )


def test_dfa_product_bound():
    chain = DFA([[1, 0], [1, 1]], [False, True])
    other = DFA([[0, 1], [1, 1]], [False, True])
    assert (chain & other).n_states == 4
    with pytest.raises(
        ValueError, match="max_states: the reachable product has more than 2 states"
    ):
        chain.product(other, "and", max_states=2)
    with pytest.raises(ValueError, match="op"):
        chain.product(other, "nand")
    with pytest.raises(ValueError, match="n_tokens differ"):
        chain & DFA([[0]], [True])
    with pytest.raises(TypeError, match="unsupported operand"):
        chain & 3
    with pytest.raises(TypeError, match="unsupported operand"):
        3 | chain
    with pytest.raises(TypeError, match="other: expected a DFA"):
        chain.product(3, "and")


@st.composite
def large_dfas(draw):
    """DFAs of 65..90 states (past the size where minimisation switches algorithm), built as
    chains with random extra edges so that most states are reachable and some merge."""
    n = draw(st.integers(65, 90))
    k = draw(st.integers(1, 3))
    jumps = draw(st.lists(st.integers(0, n - 1), min_size=n * k, max_size=n * k))
    use_jump = draw(st.lists(st.booleans(), min_size=n * k, max_size=n * k))
    table = [
        [jumps[q * k + a] if use_jump[q * k + a] else min(q + 1, n - 1) for a in range(k)]
        for q in range(n)
    ]
    accepting = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    return table, accepting, 0


@settings(max_examples=10)
@given(large_dfas())
def test_dfa_minimize_large_matches_reference(spec):
    d = DFA.from_dict({"transitions": spec[0], "accepting": spec[1], "start": spec[2]})
    ref = RefDFA.of(*spec)
    m, rm = d.minimize(), ref.minimize()
    assert m.transitions.tolist() == [list(r) for r in rm.transitions]
    assert m.accepting.tolist() == list(rm.accepting)


def test_dfa_minimize_long_chain_is_fast_and_exact():
    # 40k states: 16 s with the old quadratic refinement; the canonical form is the chain.
    n = 40_000
    t = np.stack([np.minimum(np.arange(n) + 1, n - 1), np.arange(n)], 1)
    a = np.zeros(n, bool)
    a[-1] = True
    d = DFA(t, a)
    m = d.minimize()
    assert m.transitions.tolist() == t.tolist()
    assert d == m and hash(d) == hash(m)
    assert d.advance([0] * (n - 2)).n_states == 2


def test_dfa_minimize_releases_the_gil():
    import threading
    import time

    n = 400_000
    t = np.stack([np.minimum(np.arange(n) + 1, n - 1), np.arange(n)], 1)
    a = np.zeros(n, bool)
    a[-1] = True
    d = DFA(t, a)
    ticks = []
    stop = threading.Event()

    def tick():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    th = threading.Thread(target=tick)
    th.start()
    time.sleep(0.01)
    t0 = time.perf_counter()
    d.minimize()
    t1 = time.perf_counter()
    stop.set()
    th.join()
    during = [x for x in ticks if t0 < x < t1]
    # With the GIL held the other thread could not run at all during the call.
    assert len(during) >= 2, (t1 - t0, len(during))


def test_dfa_ctrl_c_interrupts_a_long_product():
    import os
    import signal
    import threading
    import time

    # Two random 3000-state DFAs: their product has millions of reachable states, far more
    # work than the interrupt allows (the product loop asks for signals every 4096 states).
    rng = np.random.default_rng(0)
    left = DFA.from_dict(
        {
            "transitions": rng.integers(0, 3000, (3000, 2)),
            "accepting": rng.random(3000) < 0.5,
            "start": 0,
        }
    )
    right = DFA.from_dict(
        {
            "transitions": rng.integers(0, 3000, (3000, 2)),
            "accepting": rng.random(3000) < 0.5,
            "start": 0,
        }
    )
    sent = []

    def interrupt():
        time.sleep(0.3)
        sent.append(time.perf_counter())
        os.kill(os.getpid(), signal.SIGINT)

    # Other tests' libraries may have replaced the handler: use Python's default one here.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    th = threading.Thread(target=interrupt)
    th.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            left.product(right, "xor", max_states=10**7)
        caught = time.perf_counter()
    finally:
        th.join()
        signal.signal(signal.SIGINT, previous)
    assert caught - sent[0] < 2.0, "the product did not stop soon after Ctrl-C"
