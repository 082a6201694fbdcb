"""Gymnasium spaces of rad_envs observations; nothing else constructs them.

The task part of every observation is a canonical DFA in padded arrays, the layout of
:class:`rad_envs.DFABatch`: ``transitions uint8 [S, K]``, ``accepting bool [S]`` and
``n_states int64 []``, with an optional leading shape (one DFA per agent, for example). A
conjunction task is the layout of :class:`rad_envs.CDFABatch`: its conjuncts padded to
``max_conjuncts`` such rows, plus ``n_conjuncts int64 []``.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces


def task_space(max_states: int, n_tokens: int, lead: tuple[int, ...] = ()) -> spaces.Dict:
    """The space of a canonical DFA padded to ``max_states`` states (``lead``: leading dims).

    A DFA has ``1..max_states`` states; the space admits 0 as well, the value of a zero-filled
    placeholder row (torchrl, for one, zero-fills the final observations of the envs of a batch
    whose episode did not end, and checks them against the space).
    """
    return spaces.Dict(
        {
            "transitions": spaces.Box(
                0, max_states - 1, (*lead, max_states, n_tokens), dtype=np.uint8
            ),
            "accepting": spaces.Box(0, 1, (*lead, max_states), dtype=np.bool_),
            "n_states": spaces.Box(0, max_states, lead, dtype=np.int64),
        }
    )


def conjunction_space(
    max_conjuncts: int, max_states: int, n_tokens: int, lead: tuple[int, ...] = ()
) -> spaces.Dict:
    """The space of a canonical conjunction padded as :class:`rad_envs.CDFABatch` pads it.

    ``transitions uint8 [C, S, K]``, ``accepting bool [C, S]``, ``n_states int64 [C]`` (the
    conjuncts in canonical order, the unused rows A⊤: one accepting state) and ``n_conjuncts
    int64 []`` in ``0..C`` (0: the task accepts everything); ``lead`` prefixes every shape.
    """
    rows = task_space(max_states, n_tokens, (*lead, max_conjuncts))
    return spaces.Dict(
        {**rows.spaces, "n_conjuncts": spaces.Box(0, max_conjuncts, lead, dtype=np.int64)}
    )
