"""The caller-buffer rule of the binding: arrays read or written in place must be C-contiguous,
aligned, native-endian, of the exact dtype and shape, and writable where written."""

import numpy as np
import pytest

from rad_envs import DFA, DFABatch, RADSampler, _core
from rad_envs.torchrl import RadEncoder


@pytest.fixture
def dfa():
    return DFA([[1, 0], [1, 2], [2, 2]], [False, False, True])


def test_fortran_transitions_are_refused_not_misread(dfa):
    b = DFABatch.from_dfas([dfa])
    b.transitions = np.asfortranarray(b.transitions)
    assert not b.transitions.flags.c_contiguous
    with pytest.raises(ValueError, match="transitions: must be C-contiguous"):
        b[0]
    for call in (
        lambda: b.advance([0]),
        b.canonicalize,
        b.featurize,
        lambda: b.featurize_conjunctions([0]),
    ):
        with pytest.raises(ValueError, match="transitions: must be C-contiguous"):
            call()


def test_sample_into_refuses_fortran_buffers():
    s = RADSampler()
    b = DFABatch.empty(3, 10, 10)
    t = np.asfortranarray(b.transitions)
    with pytest.raises(ValueError, match="transitions: must be C-contiguous"):
        s.native.sample_into(0, t, b.accepting, b.n_states)
    acc = np.asfortranarray(b.accepting)
    with pytest.raises(ValueError, match="accepting: must be C-contiguous"):
        s.native.sample_into(0, b.transitions, acc, b.n_states)


def test_strided_byteswapped_misaligned_and_readonly_buffers():
    b = RADSampler().sample_batch(4, seed=0)
    t, a, n = b.transitions, b.accepting, b.n_states
    with pytest.raises(ValueError, match="n_states: must be C-contiguous"):
        _core.batch_get(t[:2], a[:2], np.repeat(n[:2], 2)[::2], 0)
    with pytest.raises(ValueError, match="n_states: must be in native byte order"):
        _core.batch_get(t, a, n.astype(n.dtype.newbyteorder()), 0)
    raw = np.zeros(4 * 8 + 1, np.uint8)[1:].view(np.int64)
    raw[:] = n
    assert not raw.flags.aligned
    with pytest.raises(ValueError, match="n_states: must be aligned"):
        _core.batch_get(t, a, raw, 0)
    ro = t.copy()
    ro.setflags(write=False)
    with pytest.raises(ValueError, match="transitions: the array is read-only"):
        _core.batch_canonicalize(ro, a, n)
    assert _core.batch_get(ro, a, n, 1) == b[1]  # reading a read-only array is fine


def test_dtype_shape_and_type_errors_name_the_argument():
    b = RADSampler().sample_batch(4, seed=0)
    t, a, n = b.transitions, b.accepting, b.n_states
    with pytest.raises(TypeError, match="accepting: expected dtype bool, got uint8"):
        _core.batch_featurize(t, a.astype(np.uint8), n)
    with pytest.raises(ValueError, match=r"n_states: expected shape \[4\], got \[3\]"):
        _core.batch_featurize(t, a, n[:3])
    with pytest.raises(TypeError, match="transitions: expected a numpy array of dtype uint8"):
        _core.batch_featurize(t.tolist(), a, n)
    with pytest.raises(ValueError, match=r"group: expected shape \[4\]"):
        _core.batch_featurize_conjunctions(t, a, n, np.zeros(2, np.int64), 1, 41)
    with pytest.raises(ValueError, match=r"tokens: expected shape \[4\]"):
        _core.batch_advance(t, a, n, np.zeros(2, np.int64))


def test_encoder_refuses_fortran_rows():
    enc = RadEncoder.pretrained()
    b = RADSampler().sample_batch(3, seed=1)
    kernel = enc._kernel()
    z = kernel.embed(b.transitions, b.accepting, b.n_states)
    with pytest.raises(ValueError, match="transitions: must be C-contiguous"):
        kernel.embed(np.asfortranarray(b.transitions), b.accepting, b.n_states)
    assert z.shape == (3, 32)


def test_dfa_constructor_reads_fortran_tables_in_logical_order(dfa):
    t = np.asfortranarray(np.array([[1, 0], [1, 2], [2, 2]]))
    assert DFA(t, [False, False, True]) == dfa
    assert DFA(t.T.copy().T, [False, False, True]).transitions.tolist() == t.tolist()
