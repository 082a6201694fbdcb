"""CDFABatch.from_arrays and conjunction_arrays: conjunction observations back to batches."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from test_cdfa import conjunctions

from rad_envs import CDFA, DFA, CDFABatch, CompositionalRADSampler
from rad_envs.embedding.encoder import conjunction_arrays


def arrays(batch):
    return batch.transitions, batch.accepting, batch.n_states, batch.n_conjuncts


def same_arrays(x, y):
    return all(np.array_equal(u, v) and u.dtype == v.dtype for u, v in zip(x, y, strict=True))


@settings(max_examples=60, deadline=None)
@given(st.lists(conjunctions(), min_size=1, max_size=4), st.integers(0, 2), st.integers(0, 2))
def test_prop_round_trip_of_from_cdfas(tasks, extra_c, extra_s):
    k = tasks[0][0]
    cdfas = [
        CDFA([DFA(t, acc, start) for t, acc, start in tables], n_tokens=k)
        for kk, tables in tasks
        if kk == k
    ]
    c = max(1, *(x.n_conjuncts for x in cdfas)) + extra_c
    s = max(x.max_states for x in cdfas) + extra_s
    batch = CDFABatch.from_cdfas(cdfas, max_conjuncts=c, max_states=s)
    copy = CDFABatch.from_arrays(*arrays(batch))
    assert copy.shape == batch.shape
    assert same_arrays(arrays(copy), arrays(batch))
    assert [copy.get(i) for i in range(len(copy))] == cdfas


def test_rows_out_of_canonical_form_are_canonicalised():
    """Swapped conjuncts, a non-minimal conjunct and a used A⊤ row give the canonical batch."""
    a = DFA([[1, 0], [1, 1]], [False, True])  # reach 0
    b = DFA([[0, 1], [1, 1]], [False, True])  # reach 1
    want = CDFABatch.from_cdfas([CDFA([a, b])], max_conjuncts=3, max_states=3)
    t, acc, n, nc = (x.copy() for x in arrays(want))
    t[0, [0, 1]], acc[0, [0, 1]], n[0, [0, 1]] = t[0, [1, 0]], acc[0, [1, 0]], n[0, [1, 0]]
    got = CDFABatch.from_arrays(t, acc, n, nc)
    assert same_arrays(arrays(got), arrays(want))
    # Slot 0 (now reach 0) with a duplicated accepting state, slot 2 used and accepting all.
    t[0, 0] = [[2, 0], [1, 1], [2, 2]]
    acc[0, 0], n[0, 0], nc[0] = [False, True, True], 3, 3
    got = CDFABatch.from_arrays(t, acc, n, nc)
    assert got.get(0) == CDFA([a, b])
    assert same_arrays(arrays(got), arrays(want))


def test_env_observations_are_kept_and_any_reordering_gives_the_same_batch():
    """Observations come back as they are, equal to ``CDFA`` of each row's DFAs; reversed
    conjuncts and a duplicated conjunct (the rebuilt path) give the same batch.
    """  # noqa: D205
    import gymnasium as gym

    envs, rng = 16, np.random.default_rng(0)
    venv = gym.make_vec(
        "RadLetter-v0",
        envs,
        vectorization_mode="vector_entry_point",
        sampler=CompositionalRADSampler(n_tokens=12, max_size=6),
    )
    obs, _ = venv.reset(seed=5)
    changed = 0
    for _ in range(20):
        task = obs["task"]
        t, a, n = (np.array(task[key]) for key in ("transitions", "accepting", "n_states"))
        nc = np.array(task["n_conjuncts"]).reshape(-1)
        got = CDFABatch.from_arrays(t, a, n, nc)
        assert same_arrays(arrays(got), (t, a, n, nc))
        C = t.shape[1]
        for b in range(envs):
            rows = [DFA(t[b, j, : n[b, j]], a[b, j, : n[b, j]]) for j in range(nc[b])]
            assert got.get(b) == CDFA(rows, n_tokens=12)
        tr, ar, nr, ncr = (x.copy() for x in (t, a, n, nc))
        for b in range(envs):
            m = nc[b]
            order = list(range(m))[::-1] + ([0] if 0 < m < C else [])
            tr[b, : len(order)], ar[b, : len(order)] = t[b, order], a[b, order]
            nr[b, : len(order)], ncr[b] = n[b, order], len(order)
            changed += len(order) > 1
        assert same_arrays(arrays(CDFABatch.from_arrays(tr, ar, nr, ncr)), (t, a, n, nc))
        obs, *_ = venv.step(rng.integers(4, size=envs))
    venv.close()
    assert changed > 50


def test_bad_input_is_a_clear_error():
    # max_states past the sampler's 4: every used row has padding states.
    batch = CompositionalRADSampler(n_tokens=4, max_size=4).sample_batch(3, seed=1, max_states=6)
    t, a, n, nc = arrays(batch)
    C, S, K = batch.shape[1:]
    cases = [
        ((t.astype(np.int64), a, n, nc), TypeError, "transitions: expected dtype uint8"),
        ((t, a.astype(np.uint8), n, nc), TypeError, "accepting: expected dtype bool"),
        ((t, a, n.astype(np.int32), nc), TypeError, "n_states: expected dtype int64"),
        ((t, a, n, nc.astype(np.uint64)), TypeError, "n_conjuncts: expected dtype int64"),
        ((t[0], a, n, nc), ValueError, "transitions: expected shape"),
        ((t, a[:2], n, nc), ValueError, "accepting: expected shape"),
        ((t, a, n[:, :1], nc), ValueError, "n_states: expected shape"),
        ((t, a, n, nc[:, None]), ValueError, "n_conjuncts: expected shape"),
    ]
    for args, error, match in cases:
        with pytest.raises(error, match=match):
            CDFABatch.from_arrays(*args)
    bad = nc.copy()
    bad[1] = C + 1
    with pytest.raises(ValueError, match=rf"n_conjuncts: conjunction 1 .*outside 0..={C}"):
        CDFABatch.from_arrays(t, a, n, bad)
    bad[1] = -1
    with pytest.raises(ValueError, match="n_conjuncts: conjunction 1"):
        CDFABatch.from_arrays(t, a, n, bad)
    g = int(np.argmax(nc < C))  # a conjunction with an unused slot
    j = int(nc[g])
    for edit in [
        lambda t, a, n: n.__setitem__((g, j), 2),
        lambda t, a, n: a.__setitem__((g, j, 0), False),
        lambda t, a, n: a.__setitem__((g, j, 1), True),
        lambda t, a, n: t.__setitem__((g, j, 0, 0), 1),
    ]:
        tt, aa, nn = t.copy(), a.copy(), n.copy()
        edit(tt, aa, nn)
        with pytest.raises(ValueError, match=rf"conjunction {g}, slot {j}: an unused slot"):
            CDFABatch.from_arrays(tt, aa, nn, nc)
    g = int(np.argmax(nc > 0))  # a used slot
    tt, nn, aa = t.copy(), n.copy(), a.copy()
    nn[g, 0] = S + 1
    with pytest.raises(ValueError, match=rf"n_states: conjunction {g}, slot 0 has n_states"):
        CDFABatch.from_arrays(t, a, nn, nc)
    tt[g, 0, 0, 0] = n[g, 0]
    with pytest.raises(ValueError, match=rf"transitions: conjunction {g}, slot 0: state 0"):
        CDFABatch.from_arrays(tt, a, n, nc)
    aa[g, 0, S - 1] = True
    with pytest.raises(ValueError, match=rf"accepting: conjunction {g}, slot 0: padding"):
        CDFABatch.from_arrays(t, aa, n, nc)
    assert n[g, 0] > 1 and a[g, 0].any()  # a RAD conjunct has an accepting sink
    q = int(np.argmax(a[g, 0]))
    tt = t.copy()
    tt[g, 0, q, 0] = (q + 1) % n[g, 0]  # the sink now leaves
    with pytest.raises(ValueError, match=rf"conjunction {g}, slot 0: accepting state {q}"):
        CDFABatch.from_arrays(tt, a, n, nc)
    with pytest.raises(ValueError, match="max_conjuncts"):
        CDFABatch.from_arrays(t[:, :0], a[:, :0], n[:, :0], nc)


@pytest.mark.parametrize("as_torch", [False, True])
def test_conjunction_arrays_of_an_observation(as_torch):
    """Leading dims, torch tensors and torchrl's trailing ``[.., 1]`` give the same batch."""
    batch = CompositionalRADSampler(n_tokens=4, max_size=4).sample_batch(6, seed=3)
    G, C, S, K = batch.shape
    t, a, n, nc = arrays(batch)
    obs = {
        "transitions": t.reshape(2, 3, C, S, K),
        "accepting": a.reshape(2, 3, C, S),
        "n_states": n.reshape(2, 3, C),
        "n_conjuncts": nc.reshape(2, 3, 1),
    }
    if as_torch:
        obs = {k: torch.from_numpy(v) for k, v in obs.items()}
    got, lead = conjunction_arrays(obs, 4)
    assert lead == (2, 3) and same_arrays(arrays(got), arrays(batch))
    with pytest.raises(ValueError, match="tokens"):
        conjunction_arrays(obs, 5)
    with pytest.raises(KeyError, match="n_conjuncts"):
        conjunction_arrays({k: v for k, v in obs.items() if k != "n_conjuncts"}, 4)
    with pytest.raises(ValueError, match="n_conjuncts: expected shapes"):
        conjunction_arrays({**obs, "n_conjuncts": obs["n_conjuncts"][:1]}, 4)
    bad = {**obs, "n_states": obs["n_states"] * 0}
    with pytest.raises(ValueError, match="conjunction 0, slot 0"):
        conjunction_arrays(bad, 4)
