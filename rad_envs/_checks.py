"""Argument checks shared by the Python facades.

A value reaches the Rust binding whole and of the right kind, or is refused with an error
naming the argument (the binding's typed arguments would raise a bare ``OverflowError``, or a
message without the name); each argument's own bounds are the binding's to check.
"""

from __future__ import annotations

import operator
from typing import Any

import numpy as np


def integer(name: str, value: Any, lo: int | None = None) -> int:
    """``value`` as an int (``operator.index``; not a bool) that fits 64 bits and is at least
    ``lo``, else a ``TypeError``/``ValueError`` naming ``name``.
    """  # noqa: D205
    if isinstance(value, bool | np.bool_):
        raise TypeError(f"{name}: expected an int, got a bool")
    try:
        v = operator.index(value)
    except TypeError:
        raise TypeError(f"{name}: expected an int, got {type(value).__name__}") from None
    if lo is not None and v < lo:
        raise ValueError(f"{name}: must be >= {lo}, got {v}")
    if not -(2**63) <= v < 2**63:
        raise ValueError(f"{name}: {v} does not fit in 64 bits")
    return v


def real(name: str, value: Any) -> float:
    """``value`` (an int or a float, not a bool) as a float, else a ``TypeError`` naming
    ``name``.
    """  # noqa: D205
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.number):
        raise TypeError(f"{name}: expected a float, got {type(value).__name__}")
    return float(value)
