"""``CDFABatch.game_bound``: the exact game bound on pairs of conjunctions, against the slow
numpy search of ``reference_bound`` (docs/compositional.md#the-best-possible-solve-rate).
"""  # noqa: D205

import numpy as np
import pytest
import reference_bound

from rad_envs import (
    CDFA,
    DFA,
    CDFABatch,
    CompositionalParitySampler,
    CompositionalRADSampler,
    CompositionalReachAvoidRedemptionSampler,
    CompositionalReachAvoidSampler,
    CompositionalReachSampler,
)

# Small members of every compositional class: 3-4 tokens, conjuncts of at most 4-5 states.
CLASSES = {
    "cRAD": CompositionalRADSampler(n_tokens=3, max_size=4, max_conjuncts=3),
    "cReach": CompositionalReachSampler(n_tokens=4, max_size=4, max_conjuncts=3),
    "cReachAvoid": CompositionalReachAvoidSampler(n_tokens=4, max_size=4, max_conjuncts=3),
    "cParity": CompositionalParitySampler(n_tokens=3, max_size=5, max_conjuncts=3),
    "cReachAvoidRedemption": CompositionalReachAvoidRedemptionSampler(
        n_tokens=3, max_size=5, max_conjuncts=3
    ),
}


@pytest.mark.parametrize("name", list(CLASSES))
def test_game_bound_matches_the_reference_search(name):
    sampler = CLASSES[name]
    left = sampler.sample_batch(120, seed=11)
    right = sampler.sample_batch(120, seed=12)
    seen = set()
    for binary in (False, True):
        for steps in (1, 3, 7):
            got = left.game_bound(right, steps, binary=binary)
            want = reference_bound.conjunction_bound(left, right, steps, binary)
            np.testing.assert_array_equal(got[0], want[0], err_msg=f"{binary=} {steps=}")
            np.testing.assert_array_equal(got[1], want[1], err_msg=f"{binary=} {steps=}")
            assert got[0].dtype == bool and got[0].shape == (120,)
            seen.add((got[0].mean(), got[1].mean()))
    assert len(seen) > 1  # the limits and reward modes change the answer on these draws


def _reach(k: int, good: int, bad: int | None = None) -> DFA:
    # Accepts once `good` is seen; rejects for good once `bad` is seen first.
    table = [[1 if a == good else 2 if a == bad else 0 for a in range(k)], [1] * k, [2] * k]
    return DFA(table, [False, True, False])


def _bound(left: CDFA, right: CDFA, steps: int, binary: bool = False) -> tuple[bool, bool]:
    one = CDFABatch.from_cdfas([left]).game_bound(CDFABatch.from_cdfas([right]), steps, binary)
    return bool(one[0][0]), bool(one[1][0])


def test_game_bound_of_a_hand_made_pair():
    # Left: reach 0, and reach 1 avoiding 2; right: reach 0 and reach 1. Left's language is
    # inside right's, so no word ends the game positively.
    left = CDFA([_reach(3, 0), _reach(3, 1, 2)])
    right = CDFA([_reach(3, 0), _reach(3, 1)])
    assert _bound(left, right, 1) == (False, True)  # "2": left rejects (ternary)
    assert _bound(left, right, 2, binary=True) == (False, False)  # rejection does not end it
    assert _bound(left, right, 3, binary=True) == (False, True)  # "2 0 1": right accepts
    assert _bound(right, left, 3, binary=True) == (True, False)
    assert _bound(right, left, 1) == (True, False)
    assert _bound(right, left, 0) == (False, False)
    # Equal languages (reordered, bisimilar conjuncts): the game never ends with a reward.
    copy = CDFA([_reach(3, 1, 2), _reach(3, 0), _reach(3, 0)])
    assert _bound(left, copy, 6) == (False, False)


def test_game_bound_rejects_bad_arguments():
    s = CLASSES["cReach"]
    left, right = s.sample_batch(8, seed=1), s.sample_batch(8, seed=2)
    with pytest.raises(ValueError, match="max_states: pair 0: .*more than 1 states"):
        left.game_bound(right, 6, max_states=1)
    with pytest.raises(ValueError, match="max_steps: must be >= 0"):
        left.game_bound(right, -1)
    with pytest.raises(ValueError, match="right: holds 4 conjunctions"):
        left.game_bound(s.sample_batch(4, seed=3), 3)
    with pytest.raises(ValueError, match="right: .* over 3 tokens"):
        left.game_bound(CLASSES["cRAD"].sample_batch(8, seed=3), 3)
    with pytest.raises(TypeError, match="right: expected a CDFABatch"):
        left.game_bound(CDFA([_reach(4, 0)]), 3)
