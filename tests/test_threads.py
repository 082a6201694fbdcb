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
