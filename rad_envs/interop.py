"""Conversion to and from the ``dfa`` library (PyPI ``dfa``, the ``interop`` extra).

Examples:
    >>> from rad_envs import DFA
    >>> from rad_envs.interop import from_dfa, to_dfa
    >>> d = DFA([[1, 0], [1, 1]], [False, True])
    >>> from_dfa(to_dfa(d)) == d
    True
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rad_envs._core import DFA


def _dfa_module() -> Any:
    try:
        import dfa
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(
            "rad_envs.interop needs the 'dfa' library: pip install 'rad_envs[interop]'"
        ) from e
    return dfa


def to_dfa(d: DFA) -> Any:
    """The ``dfa.DFA`` with inputs ``0..n_tokens-1`` and states ``0..n_states-1`` of ``d``."""
    lib = _dfa_module()
    table = d.transitions.tolist()
    accepting = d.accepting.tolist()
    return lib.DFA(
        start=d.start,
        inputs=range(d.n_tokens),
        label=lambda s: accepting[s],
        transition=lambda s, a: table[s][a],
    )


def from_dfa(obj: Any, tokens: Sequence[Any] | None = None, sink_accepting: bool = False) -> DFA:
    """The :class:`DFA` of a ``dfa.DFA``; token ``i`` is ``tokens[i]`` (default: sorted inputs)."""
    lib = _dfa_module()
    if not isinstance(obj, lib.DFA):
        raise TypeError(f"obj: expected a dfa.DFA, got {type(obj).__name__}")
    if obj.inputs is None:
        raise ValueError("obj: the dfa.DFA has no finite set of inputs")
    if tokens is None:
        tokens = sorted(obj.inputs)
    tokens = list(tokens)
    if set(tokens) != set(obj.inputs) or len(tokens) != len(set(tokens)):
        raise ValueError("tokens: must list every input of the dfa.DFA exactly once")
    states = list(obj.states())
    index = {s: i for i, s in enumerate(states)}
    transitions = [[index[obj._transition(s, a)] for a in tokens] for s in states]
    accepting = [bool(obj._label(s)) for s in states]
    return DFA(transitions, accepting, index[obj.start], sink_accepting=sink_accepting)
