"""The binding boundary: every bad input gives a ValueError/TypeError naming the argument."""

import numpy as np
import pytest

from rad_envs import DFA

GOOD = [[1, 0], [1, 1]]


@pytest.mark.parametrize(
    ("args", "kwargs", "error", "match"),
    [
        (
            ([[0.5, 1]], [False]),
            {},
            TypeError,
            "transitions: expected integers, got an array of dtype float64",
        ),
        ((["a"], [False]), {}, TypeError, "transitions: expected integers"),
        (
            ([1, 0], [False, False]),
            {},
            ValueError,
            r"transitions: expected a 2-D table \[n_states, n_tokens\]",
        ),
        (([[]], [False]), {}, ValueError, r"transitions: the alphabet is empty"),
        (
            (np.zeros((0, 2), np.int64), []),
            {},
            ValueError,
            "transitions: a DFA needs at least one state",
        ),
        (
            ([[1, 2], [1, 1]], [False, True]),
            {},
            ValueError,
            "transitions: state 0 on token 1 goes to 2, outside 0..2",
        ),
        (
            ([[1, -1], [1, 1]], [False, True]),
            {},
            ValueError,
            "transitions: state 0 on token 1 goes to -1",
        ),
        (
            (np.array([[1, 2**63 + 5], [1, 1]], np.uint64), [False, True]),
            {},
            ValueError,
            "transitions: value",
        ),
        (
            (GOOD, [False]),
            {},
            ValueError,
            r"accepting: expected a mask of n_states = 2 booleans, got shape \[1\]",
        ),
        (
            (GOOD, [0, 2]),
            {},
            ValueError,
            r"accepting: expected booleans \(or 0/1 integers\), found 2",
        ),
        ((GOOD, [0.0, 1.0]), {}, TypeError, "accepting: expected booleans"),
        ((GOOD, [False, True], 2), {}, ValueError, "start: 2 is outside 0..2"),
        ((GOOD, [False, True], -1), {}, ValueError, "start: -1 is outside 0..2"),
        ((GOOD, [False, True], 1.0), {}, TypeError, "start: expected an int, got float"),
        ((GOOD, [False, True], True), {}, TypeError, "start: expected an int, got a bool"),
        (
            ([[1, 0], [0, 1]], [False, True]),
            {},
            ValueError,
            "accepting: state 1 is accepting but token 0 leads to state 0",
        ),
    ],
)
def test_dfa_constructor_rejects(args, kwargs, error, match):
    with pytest.raises(error, match=match):
        DFA(*args, **kwargs)


def test_dfa_accepts_integer_dtypes_and_int_masks():
    for dtype in (np.uint8, np.int16, np.int32, np.uint64):
        d = DFA(np.array(GOOD, dtype), np.array([0, 1], np.int8), np.int64(0))
        assert d == DFA(GOOD, [False, True])


@pytest.mark.parametrize(
    ("word", "error", "match"),
    [
        (2, ValueError, "word: token 2 at position 0 is outside 0..2"),
        ([0, -1], ValueError, "word: token -1 at position 1 is outside 0..2"),
        ([[0]], ValueError, "word: expected a token or a 1-D sequence"),
        ([0.5], TypeError, "word: expected integers"),
        ("ab", TypeError, "word: expected integers"),
    ],
)
def test_dfa_bad_words(word, error, match):
    d = DFA(GOOD, [False, True])
    for method in (d.advance, d.accepts):
        with pytest.raises(error, match=match):
            method(word)
    assert d.advance([]) == d and d.accepts(np.array([0], np.uint8))


def test_dfa_other_operand_must_be_a_dfa():
    d = DFA(GOOD, [False, True])
    with pytest.raises(TypeError):
        d.is_bisimilar("x")
    assert (d == "x") is False and d != 3
    with pytest.raises(ValueError, match="n_tokens differ"):
        d.shortest_distinguishing_word(DFA([[0]], [True]))
    assert not d.is_bisimilar(DFA([[0]], [True]))


def test_dfa_from_dict_errors():
    with pytest.raises(ValueError, match='data: missing key "start"'):
        DFA.from_dict({"transitions": GOOD, "accepting": [False, True]})
    with pytest.raises(ValueError, match="start: 5 is outside"):
        DFA.from_dict({"transitions": GOOD, "accepting": [False, True], "start": 5})
