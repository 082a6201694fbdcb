"""DFABatch: batched progression, canonicalisation and featurisation against per-DFA results."""

import numpy as np
import pytest
from reference import RefDFA

from rad_envs import DFA, DFABatch, RADSampler, ReachAvoidSampler


@pytest.fixture
def batch():
    return RADSampler().sample_batch(256, seed=3)


def test_batch_advance_matches_dfa_advance(batch):
    rng = np.random.default_rng(0)
    dfas = batch.to_dfas()
    for _ in range(5):
        tokens = rng.integers(-1, 10, size=len(batch))
        batch.advance(tokens)
        dfas = [d if t < 0 else d.advance(int(t)) for d, t in zip(dfas, tokens, strict=True)]
        assert batch.to_dfas() == dfas
        for b in range(len(batch)):
            row = batch.transitions[b, : batch.n_states[b]].tolist()
            assert row == dfas[b].transitions.tolist(), "rows stay canonical"
        # Padding rows are non-accepting self-loops.
        for b in range(0, len(batch), 17):
            n = batch.n_states[b]
            assert not batch.accepting[b, n:].any()
            assert (batch.transitions[b, n:] == np.arange(n, 10)[:, None]).all()


def test_batch_large_is_parallel_and_equal_to_small():
    big = RADSampler().sample_batch(20_000, seed=5)
    small = DFABatch(
        big.transitions[:100].copy(), big.accepting[:100].copy(), big.n_states[:100].copy()
    )
    tokens = (np.arange(20_000) % 10).astype(np.int64)
    big.advance(tokens)
    small.advance(tokens[:100])
    assert np.array_equal(big.transitions[:100], small.transitions)
    assert np.array_equal(big.n_states[:100], small.n_states)


def test_batch_canonicalize_after_editing_by_hand():
    # Row 0: duplicate states 1, 2 (not canonical); row 1: a shuffled reach DFA.
    t = np.zeros((2, 4, 2), np.uint8)
    t[0] = [[1, 2], [3, 3], [3, 3], [3, 3]]
    t[1] = [[0, 1], [1, 1], [2, 2], [3, 3]]
    acc = np.array([[False, False, False, True], [False, True, False, False]])
    b = DFABatch(t, acc, np.array([4, 2]))
    b.canonicalize()
    assert b.n_states.tolist() == [3, 2]
    assert b[0] == DFA([[1, 2], [3, 3], [3, 3], [3, 3]], [False, False, False, True])
    assert b.transitions[1, :2].tolist() == [[0, 1], [1, 1]]


def test_batch_rewards():
    acc, rej = DFA([[0, 0]], [True]), DFA([[0, 0]], [False])
    mid = DFA([[1, 0], [1, 1]], [False, True])
    b = DFABatch.from_dfas([acc, rej, mid])
    assert b.rewards().tolist() == [1, -1, 0]
    assert b.rewards(binary=True).tolist() == [1, 0, 0]


def test_batch_featurize_matches_reference(batch):
    batch.advance(np.zeros(len(batch), np.int64))
    nf, et, em = batch.featurize()
    assert nf.shape == (256, 10, 4) and et.shape == (256, 10, 10, 10) and em.shape == (256, 10, 10)
    assert nf.dtype == np.float32 and et.dtype == np.float32 and em.dtype == np.bool_
    for b in range(0, 256, 7):
        d = batch[b]
        ref = RefDFA.of(d.transitions, d.accepting, d.start)
        want_nf, want_et, want_em = ref.features(10)
        assert nf[b].tolist() == want_nf
        assert et[b].tolist() == want_et
        assert em[b].tolist() == want_em


def test_batch_featurize_conjunctions():
    dfas = ReachAvoidSampler(n_tokens=4, max_size=4).sample_batch(5, seed=0)
    group = np.array([0, 0, 1, 1, 1])
    nf, et, em, n_nodes = dfas.featurize_conjunctions(group)
    sizes = dfas.n_states
    assert n_nodes.tolist() == [1 + sizes[:2].sum(), 1 + sizes[2:].sum()]
    assert nf.shape[2] == 5 and nf[:, 0, 4].tolist() == [1.0, 1.0]
    single, single_et, _ = dfas.featurize()
    # Graph 1 holds DFAs 2, 3, 4 after its AND node; the AND node points to each initial state.
    off = 1
    for r in (2, 3, 4):
        n = sizes[r]
        assert em[1, 0, off]
        assert (nf[1, off : off + n, :4] == single[r, :n]).all()
        assert (et[1, off : off + n, off : off + n] == single_et[r, :n, :n]).all()
        off += n
    assert em[1, 0].sum() == 3 and not et[1, 0].any()
    with pytest.raises(
        ValueError,
        match=f"max_nodes: conjunction 0 needs {n_nodes[0]} nodes, more than max_nodes = 4",
    ):
        dfas.featurize_conjunctions(group, max_nodes=4)
    with pytest.raises(ValueError, match="group: conjunction 1 has no DFA"):
        dfas.featurize_conjunctions(np.zeros(5, np.int64), n_groups=2)


def test_batch_from_dfas_and_back():
    dfas = [RADSampler().sample(s) for s in range(20)]
    b = DFABatch.from_dfas(dfas, max_states=12)
    assert b.max_states == 12 and b.to_dfas() == dfas and b[-1] == dfas[-1]
    with pytest.raises(ValueError, match="dfas: item 0: max_states: a DFA has"):
        DFABatch.from_dfas(dfas, max_states=1)


@pytest.mark.parametrize(
    ("mutate", "error", "match"),
    [
        (
            lambda t, a, n: (t.astype(np.int64), a, n),
            TypeError,
            "transitions: expected dtype uint8",
        ),
        (lambda t, a, n: (t, a.astype(np.uint8), n), TypeError, "accepting: expected dtype bool"),
        (lambda t, a, n: (t[0], a, n), ValueError, "transitions: expected 3 dimensions"),
        (lambda t, a, n: (t, a[:2], n), ValueError, r"accepting: expected shape \[256, 10\]"),
        (lambda t, a, n: (t, a, n * 0), ValueError, "n_states: row 0 has n_states 0"),
        (
            lambda t, a, n: (t, a, n + 20),
            ValueError,
            r"n_states: row 0 has n_states \d+, outside 1..=10",
        ),
    ],
)
def test_batch_bad_arrays(batch, mutate, error, match):
    with pytest.raises(error, match=match):
        DFABatch(*mutate(batch.transitions, batch.accepting, batch.n_states))


def test_batch_bad_transition_target(batch):
    t = batch.transitions.copy()
    t[3, 0, 0] = 9 if batch.n_states[3] < 10 else 0
    if batch.n_states[3] < 10:
        with pytest.raises(ValueError, match="transitions: row 3: state 0 on token 0 goes to 9"):
            DFABatch(t, batch.accepting, batch.n_states)


def test_batch_bad_tokens_leave_batch_unchanged(batch):
    before = batch.transitions.copy()
    with pytest.raises(ValueError, match="tokens: token 10 for row 1 is outside 0..10"):
        batch.advance(np.array([0, 10] + [0] * 254))
    with pytest.raises(ValueError, match=r"tokens: expected shape \(256,\)"):
        batch.advance(np.zeros(3, np.int64))
    with pytest.raises(TypeError, match="tokens: expected integers"):
        batch.advance(np.zeros(256))
    assert np.array_equal(before, batch.transitions)


def test_batch_advance_rejects_huge_unsigned_tokens(batch):
    before = batch.transitions.copy()
    tokens = np.zeros(256, np.uint64)
    tokens[1] = 2**63
    with pytest.raises(ValueError, match="tokens: token 9223372036854775808 for row 1 is outside"):
        batch.advance(tokens)
    with pytest.raises(ValueError, match="word: value 9223372036854775808 is too large"):
        batch[0].advance(tokens[1:2])
    assert np.array_equal(before, batch.transitions)
    tokens[1] = 9  # large-but-valid unsigned tokens still work
    batch.advance(tokens)


def test_batch_from_dfas_names_a_non_dfa_item():
    d = DFA([[1, 0], [1, 1]], [False, True])
    with pytest.raises(TypeError, match="dfas: item 1 is not a DFA \\(got str\\)"):
        DFABatch.from_dfas([d, "x"])


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        # Row 0 of the fixture batch: a padding state made accepting, or not a self-loop.
        (lambda t, a, n: a.__setitem__((0, 9), True), "accepting: row 0: padding state 9"),
        (
            lambda t, a, n: t.__setitem__((0, 9, 3), 0),
            "transitions: row 0: padding state 9 .* goes to 0 on token 3",
        ),
        # An accepting state that is not a sink.
        (
            lambda t, a, n: t.__setitem__((0, int(np.flatnonzero(a[0])[0]), 2), 0),
            r"transitions: row 0: accepting state \d+ goes to 0 on token 2; it must loop",
        ),
    ],
)
def test_batch_constructor_checks_padding_and_accepting_sinks(edit, match):
    b = RADSampler(max_size=9).sample_batch(4, seed=0, max_states=10)
    t, a, n = b.transitions.copy(), b.accepting.copy(), b.n_states.copy()
    edit(t, a, n)
    with pytest.raises(ValueError, match=match):
        DFABatch(t, a, n)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"max_nodes": 10**6}, ValueError, r"max_nodes: must be in 1..=65536, got 1000000"),
        ({"max_nodes": 2**32}, ValueError, r"max_nodes: must be in 1..=65536"),
        ({"n_groups": 10**12, "max_nodes": 21}, ValueError, "n_groups: 1000000000000 conj"),
        # Within the bounds but beyond any address space (156 TiB): MemoryError, not an abort.
        ({"max_nodes": 65536}, MemoryError, "edge_tokens: cannot allocate"),
    ],
)
def test_featurize_conjunctions_huge_sizes_raise(kwargs, error, match):
    b = RADSampler().sample_batch(1024, seed=0)
    with pytest.raises(error, match=match):
        b.featurize_conjunctions(np.arange(1024), **kwargs)


def test_huge_products_are_bounded():
    from rad_envs import _core

    d = DFA([[1, 0], [1, 1]], [False, True])
    # The bound is clamped to the largest DFA, whatever the caller asks.
    assert d.product(d, "and", max_states=2**63).n_states == 2
    assert _core.DEFAULT_MAX_PRODUCT_STATES == 65536


@pytest.mark.parametrize("name", ["transitions", "accepting", "n_states"])
def test_read_only_arrays_are_refused_at_construction(name):
    b = RADSampler().sample_batch(3, seed=0)
    arrays = {"transitions": b.transitions, "accepting": b.accepting, "n_states": b.n_states}
    arrays = {k: v.copy() for k, v in arrays.items()}
    arrays[name].setflags(write=False)
    with pytest.raises(ValueError, match=f"{name}: the array is read-only"):
        DFABatch(**arrays)
