"""benchmarks/reproduction_report.py reads our runs with the authors' success measure."""

from collections import deque

import numpy as np
import pytest
from _scripts import load_script
from hypothesis import given
from hypothesis import strategies as st

report = load_script("reproduction_report")


def deque_reference(updates: list[list[bool]], window: int) -> list[float]:
    """The authors' logging callback: one deque of the last ``window`` episodes' outcomes."""
    last = deque(maxlen=window)
    out = []
    for outcomes in updates:
        last.extend(outcomes)
        out.append(sum(last) / len(last) if last else float("nan"))
    return out


@given(
    st.lists(st.tuples(st.booleans(), st.integers(1, 30)), min_size=1, max_size=40),
    st.integers(1, 200),
)
def test_equals_the_authors_deque_when_each_update_is_all_wins_or_all_losses(updates, window):
    # The order of episodes inside an update is not logged; with one outcome per update it
    # does not matter, so the statistic must equal the deque's exactly.
    episodes = [[won] * n for won, n in updates]
    share = np.array([float(won) for won, _ in updates])
    n = np.array([float(k) for _, k in updates])
    got = report.authors_measure(share, n, window)
    assert got == pytest.approx(deque_reference(episodes, window), abs=1e-12)


def test_the_oldest_update_counts_for_the_part_that_fits():
    # Window 10 after updates of 8 (half won) and 6 (all won) episodes: 4 of the first's 8.
    got = report.authors_measure(np.array([0.5, 1.0]), np.array([8.0, 6.0]), 10)
    assert got[0] == 0.5  # not full yet: all episodes so far
    assert got[1] == pytest.approx((6 + 4 * 0.5) / 10)


def test_needs_the_episode_counts():
    with pytest.raises(ValueError, match="train_episodes"):
        report.authors_measure(np.array([0.5]), np.array([np.nan]), 10)
