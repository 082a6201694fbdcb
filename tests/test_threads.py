"""Threads: no race between a caller writing its arrays and a Rust call can panic or tear, and
every public class of the DFA layer is either safe to share or refuses concurrent use."""

import threading

import numpy as np
import pytest

from rad_envs import RADSampler, _core
from rad_envs.torchrl import RadEncoder


def _race(call, t, n_calls=3000):
    """Runs ``call`` while another thread keeps scribbling 255s over ``t`` and restoring it:
    a row seen mid-write is refused (naming it), never indexed.
    """  # noqa: D205
    return _race_input(call, t, 255, n_calls, ["transitions", "n_states"])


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


# ---------------------------------------------------------------- inputs read without the GIL


def _race_input(call, arr, bad, n_calls, names):
    """Calls ``call`` ``n_calls`` times while another thread keeps rewriting the input ``arr``
    between its good values and ``bad`` (out of range). Each call either works or refuses the
    input with a ``ValueError`` naming one of ``names``; a Rust panic (``PanicException``, a
    ``BaseException``) or any other error fails the test. Returns the number of refusals.
    """  # noqa: D205
    good = arr.copy()
    stop = threading.Event()

    def scribble():
        while not stop.is_set():
            arr[...] = bad
            arr[...] = good

    writer = threading.Thread(target=scribble)
    writer.start()
    refused = 0
    try:
        for _ in range(n_calls):
            try:
                call()
            except ValueError as e:
                assert any(name in str(e) for name in names), e
                refused += 1
    finally:
        stop.set()
        writer.join()
    arr[...] = good
    return refused


def _captured_train_inputs(monkeypatch):
    """The arguments of one real ``_core.train_forward`` call (an embedding with gradients)."""
    import torch

    from rad_envs.torchrl import encoder as torch_encoder

    seen = {}
    real = _core.train_forward

    def capture(*args):
        seen["args"] = args
        return real(*args)

    monkeypatch.setattr(torch_encoder._core, "train_forward", capture)
    enc = RadEncoder(10)
    with torch.enable_grad():
        enc.embed_batch(RADSampler().sample_batch(32, seed=3)).sum()
    monkeypatch.undo()
    return seen["args"]


def _entry(name, monkeypatch):
    """``(call, input array, bad value, error names)`` of the entry point ``name``."""
    from rad_envs.engines import BisimEngine, ButtonsRoomsEngine, LetterEngine

    if name == "advance":
        b = RADSampler().sample_batch(20_000, seed=1)
        tok = np.zeros(len(b), np.int64)
        call = lambda: _core.batch_advance(b.transitions, b.accepting, b.n_states, tok)  # noqa: E731
        return call, tok, 2**40, ["tokens"]
    if name == "conjunctions":
        b = RADSampler().sample_batch(400, seed=1)
        group = np.arange(len(b), dtype=np.int64) // 4  # conjunctions of 4 DFAs

        def call():
            t, a, n = b.transitions, b.accepting, b.n_states
            return _core.batch_featurize_conjunctions(t, a, n, group, len(b) // 4, 4 * 10 + 1)

        return call, group, 2**40, ["group"]
    if name == "train_forward":
        args = _captured_train_inputs(monkeypatch)
        src = args[6]
        return (lambda: _core.train_forward(*args)), src, 2**40, ["src", "tgt"]
    engine_name, method = name.split(".")
    engines = {
        "letter": lambda: LetterEngine(256),
        "bisim": lambda: BisimEngine(256),
        "buttons": lambda: ButtonsRoomsEngine(256),
    }
    engine = engines[engine_name]()
    engine.reset(seed=0)
    core = engine._core
    shape = (256, engine.n_agents) if engine_name == "buttons" else (256,)
    acts = np.zeros(shape, np.int64)
    names = ["actions"]
    if method == "step":
        return (lambda: core.step(acts, "next_step")), acts, 2**40, names
    if method == "step_into":
        buffers = engine.make_buffers()
        return (lambda: core.step_into(acts, buffers, "next_step")), acts, 2**40, names
    rows = np.zeros((20, *shape), np.int64)  # bench: T steps of actions
    return (lambda: core.bench(rows, "next_step")), rows, 2**40, names


@pytest.mark.parametrize(
    "name",
    [
        "advance",
        "conjunctions",
        "train_forward",
        "letter.step",
        "letter.step_into",
        "letter.bench",
        "bisim.step",
        "bisim.step_into",
        "bisim.bench",
        "buttons.step",
        "buttons.step_into",
        "buttons.bench",
    ],
)
def test_inputs_rewritten_during_a_call_never_panic(name, monkeypatch):
    # Every input a call reads with the GIL released is copied first: a second thread that
    # rewrites it mid-call gets the call to use its values from before or after the write,
    # or a ValueError naming it, never a Rust panic.
    call, arr, bad, names = _entry(name, monkeypatch)
    _race_input(call, arr, bad, n_calls=200, names=names)
