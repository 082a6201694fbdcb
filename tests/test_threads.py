"""Threads: no race between a caller writing its arrays and a Rust call can panic or tear, and
every public class of the DFA layer is either safe to share or refuses concurrent use."""

import threading

import numpy as np
import pytest

from rad_envs import RADSampler, _core
from rad_envs.torchrl import RadEncoder


def _race(call, t, n_calls=3000):
    """Runs ``call`` while another thread keeps scribbling 255s over ``t`` and restoring it."""
    good = t.copy()
    stop = threading.Event()

    def scribble():
        while not stop.is_set():
            t[...] = 255
            t[...] = good

    writer = threading.Thread(target=scribble)
    writer.start()
    refused = 0
    try:
        for _ in range(n_calls):
            try:
                call()
            except ValueError as e:  # a row seen mid-write is refused, never indexed
                assert "transitions" in str(e) or "n_states" in str(e), e
                refused += 1
    finally:
        stop.set()
        writer.join()
    t[...] = good
    return refused


@pytest.mark.parametrize("op", ["canonicalize", "advance", "featurize", "conjunctions", "embed"])
def test_writer_thread_cannot_make_rust_panic(op):
    b = RADSampler().sample_batch(64, seed=0)
    t, a, n = b.transitions, b.accepting, b.n_states
    zeros = np.zeros(64, np.int64)
    kernel = RadEncoder.pretrained()._kernel()
    calls = {
        "canonicalize": lambda: _core.batch_canonicalize(t, a, n),
        # Token 0 keeps every row's language but renumbers: rows keep being read as indices.
        "advance": lambda: _core.batch_advance(t, a, n, zeros),
        "featurize": lambda: _core.batch_featurize(t, a, n),
        "conjunctions": lambda: _core.batch_featurize_conjunctions(t, a, n, zeros, 1, 641),
        "embed": lambda: kernel.embed(t, a, n),
    }
    _race(calls[op], t, n_calls=300 if op == "embed" else 3000)
    if op != "advance":  # advance changed n_states under the restored table
        # Canonical rows are left as they were: nothing was torn.
        _core.batch_validate(t, a, n)


def _in_threads(fn, n_threads=4):
    """Runs ``fn(j)`` in ``n_threads`` threads at once; returns the results, re-raising errors."""
    results, errors = [None] * n_threads, []
    barrier = threading.Barrier(n_threads)

    def run(j):
        barrier.wait()
        try:
            results[j] = fn(j)
        except BaseException as e:  # noqa: BLE001 - re-raised in the main thread
            errors.append(e)

    threads = [threading.Thread(target=run, args=(j,)) for j in range(n_threads)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    if errors:
        raise errors[0]
    return results


def test_dfa_is_safe_to_share():
    from rad_envs import DFA

    n = 20_000  # large enough to be minimised without the GIL
    t = np.stack([np.minimum(np.arange(n) + 1, n - 1), np.arange(n)], 1)
    a = np.zeros(n, bool)
    a[-1] = True
    shared = [DFA(t, a) for _ in range(3)]  # canonical forms not computed yet
    want = DFA(t, a).minimize()

    def work(j):
        return [(d == want, hash(d), d.advance([0] * j).n_states) for d in shared]

    results = _in_threads(work)
    for j, res in enumerate(results):
        assert res == [(True, hash(want), n - j)] * 3


def test_dfa_batch_methods_are_serialised():
    # Each thread advances its own quarter of the rows (-1 elsewhere): serialised calls give a
    # result that does not depend on the interleaving. Concurrent unserialised calls on the
    # same arrays are refused by the binding (the arrays are in use).
    big = RADSampler().sample_batch(20_000, seed=2)
    serial = big.copy()
    words = np.random.default_rng(0).integers(0, 10, (4, 5))
    quarter = np.arange(len(big)) * 4 // len(big)

    def tokens(j, step):
        return np.where(quarter == j, words[j, step], -1)

    for step in range(5):
        for j in range(4):
            serial.advance(tokens(j, step))

    def work(j):
        for step in range(5):
            big.advance(tokens(j, step))
            big[j]  # a reader between the writers

    _in_threads(work)
    assert np.array_equal(big.transitions, serial.transitions)
    assert np.array_equal(big.n_states, serial.n_states)


def test_samplers_are_safe_to_share():
    s = RADSampler()
    want = [s.sample_batch(3000, seed=j) for j in range(4)]
    got = _in_threads(lambda j: s.sample_batch(3000, seed=j))
    for w, g in zip(want, got, strict=True):
        assert np.array_equal(w.transitions, g.transitions)


def test_encoder_inference_is_safe_to_share():
    import torch

    enc = RadEncoder.pretrained()
    batches = [RADSampler().sample_batch(200, seed=j) for j in range(4)]
    with torch.inference_mode():
        want = [enc.embed_batch(b) for b in batches]

        def work(j):
            return enc.embed_batch(batches[j])

        got = _in_threads(work)
    for w, g in zip(want, got, strict=True):
        assert torch.equal(w, g)
