"""Padded batches of canonical DFAs, stepped and featurised in Rust with the GIL released."""

from __future__ import annotations

import threading
from collections.abc import Iterator, Sequence

import numpy as np

from rad_envs import _core
from rad_envs._core import DFA


class DFABatch:
    """``B`` canonical DFAs as padded struct-of-arrays numpy buffers.

    Attributes:
        transitions: ``uint8 [B, max_states, n_tokens]``; row ``b`` uses its first
            ``n_states[b]`` states (start 0), padding states are non-accepting self-loops.
        accepting: ``bool [B, max_states]``.
        n_states: ``int64 [B]``.

    The same layout is the task observation of every rad_envs environment. Methods that change
    the batch do so in place, in one Rust call, without a Python loop over DFAs.

    Thread safety: methods may be called from several threads; a lock serialises them. Writing
    the arrays from another thread during a call is a data race: the call then raises
    ``ValueError`` or sees either version of a row, but never crashes.

    Examples:
        >>> from rad_envs import RADSampler
        >>> batch = RADSampler().sample_batch(4, seed=0)
        >>> batch.transitions.shape
        (4, 10, 10)
        >>> batch.advance(np.array([0, 1, -1, 2]))  # -1: no token for that row
    """

    def __init__(
        self, transitions: np.ndarray, accepting: np.ndarray, n_states: np.ndarray
    ) -> None:
        """Wraps three arrays (dtypes uint8 / bool / int64) after checking every row.

        Raises:
            TypeError: for a wrong dtype.
            ValueError: for a read-only array (advance and canonicalize write in place), a
                wrong shape, or a row that breaks the layout: ``n_states`` outside
                ``1..max_states``, a transition past ``n_states``, an accepting state that is
                not a sink, or a padding state that is accepting or not a self-loop.
        """
        self.transitions = _checked(transitions, np.uint8, 3, "transitions")
        self.accepting = _checked(accepting, np.bool_, 2, "accepting")
        self.n_states = _checked(n_states, np.int64, 1, "n_states")
        self._lock = threading.Lock()
        _core.batch_validate(self.transitions, self.accepting, self.n_states)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        del state["_lock"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    @classmethod
    def empty(cls, batch: int, max_states: int, n_tokens: int) -> DFABatch:
        """A batch of one-state rejecting DFAs, ready to be filled."""
        if not 1 <= max_states <= 256:
            raise ValueError(f"max_states: must be in 1..=256, got {max_states}")
        if n_tokens < 1:
            raise ValueError(f"n_tokens: must be positive, got {n_tokens}")
        t = np.broadcast_to(
            np.arange(max_states, dtype=np.uint8)[:, None], (batch, max_states, n_tokens)
        ).copy()
        return cls(t, np.zeros((batch, max_states), bool), np.ones(batch, np.int64))

    @classmethod
    def from_dfas(
        cls, dfas: Sequence[DFA], max_states: int | None = None, n_tokens: int | None = None
    ) -> DFABatch:
        """Packs DFAs (canonicalised) into a batch; ``max_states`` defaults to the largest."""
        dfas = list(dfas)
        for i, d in enumerate(dfas):
            if not isinstance(d, DFA):
                raise TypeError(f"dfas: item {i} is not a DFA (got {type(d).__name__})")
        if n_tokens is None:
            if not dfas:
                raise ValueError("n_tokens: required for an empty list of DFAs")
            n_tokens = dfas[0].n_tokens
        if max_states is None:
            max_states = max((d.minimize().n_states for d in dfas), default=1)
        t, a, n = _core.batch_from_dfas(dfas, max_states, n_tokens)
        return cls(t, a, n)

    @property
    def batch_size(self) -> int:
        """Number of DFAs ``B``."""
        return self.transitions.shape[0]

    @property
    def max_states(self) -> int:
        """State capacity of every row."""
        return self.transitions.shape[1]

    @property
    def n_tokens(self) -> int:
        """Size of the alphabet."""
        return self.transitions.shape[2]

    def __len__(self) -> int:
        return self.batch_size

    def __getitem__(self, b: int) -> DFA:
        """Row ``b`` as a :class:`DFA`."""
        if b < 0:
            b += self.batch_size
        with self._lock:
            return _core.batch_get(self.transitions, self.accepting, self.n_states, b)

    def __iter__(self) -> Iterator[DFA]:
        return (self[b] for b in range(self.batch_size))

    def to_dfas(self) -> list[DFA]:
        """Every row as a :class:`DFA`."""
        return list(self)

    def copy(self) -> DFABatch:
        """A deep copy."""
        return DFABatch(self.transitions.copy(), self.accepting.copy(), self.n_states.copy())

    def advance(self, tokens: np.ndarray | Sequence[int]) -> None:
        """Progresses row ``b`` by ``tokens[b]`` in place; a negative token leaves it unchanged."""
        tokens = np.ascontiguousarray(tokens)
        if tokens.dtype.kind not in "iu":
            raise TypeError(f"tokens: expected integers, got dtype {tokens.dtype}")
        if tokens.shape != (self.batch_size,):
            raise ValueError(f"tokens: expected shape ({self.batch_size},), got {tokens.shape}")
        if tokens.dtype.kind == "u" and tokens.size and tokens.max() > np.iinfo(np.int64).max:
            # Casting would wrap them to negative values, i.e. "no token".
            b = int(np.argmax(tokens > np.iinfo(np.int64).max))
            raise ValueError(
                f"tokens: token {tokens[b]} for row {b} is outside 0..{self.n_tokens} "
                "(negative means no token)"
            )
        tokens = tokens.astype(np.int64, copy=False)
        with self._lock:
            _core.batch_advance(self.transitions, self.accepting, self.n_states, tokens)

    def canonicalize(self) -> None:
        """Minimises every row into canonical form in place (after editing the arrays by hand)."""
        with self._lock:
            _core.batch_canonicalize(self.transitions, self.accepting, self.n_states)

    def rewards(self, binary: bool = False) -> np.ndarray:
        """The task reward of every row: +1 accepting, −1 rejecting (0 if ``binary``), else 0."""
        one = self.n_states == 1
        acc = self.accepting[:, 0]
        r = np.where(one & acc, 1, 0)
        if not binary:
            r = np.where(one & ~acc, -1, r)
        return r.astype(np.int64)

    def featurize(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Graph features for the encoder: ``node_features float32 [B, S, 4]`` (initial,
        accepting, rejecting, other), ``edge_tokens float32 [B, S, S, K]`` (multi-hot tokens
        of each (source, target) pair) and ``edge_mask bool [B, S, S]``.
        """  # noqa: D205
        with self._lock:
            return _core.batch_featurize(self.transitions, self.accepting, self.n_states)

    def featurize_conjunctions(
        self,
        group: np.ndarray | Sequence[int],
        n_groups: int | None = None,
        max_nodes: int | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Graphs of conjunctions (paper Remark 3.3): row ``b`` belongs to conjunction ``group[b]``.

        Each graph has an AND node (node 0, feature column 4) with an edge to the initial state of
        each of its DFAs, then their states; no product is built. Returns ``node_features
        [G, N, 5]``, ``edge_tokens [G, N, N, K]``, ``edge_mask [G, N, N]`` and ``n_nodes [G]``.
        """
        group = np.ascontiguousarray(group, dtype=np.int64)
        if group.shape != (self.batch_size,):
            raise ValueError(f"group: expected shape ({self.batch_size},), got {group.shape}")
        if n_groups is None:
            n_groups = int(group.max()) + 1 if group.size else 0
        if max_nodes is None:
            counts = np.bincount(group, weights=self.n_states, minlength=n_groups)
            max_nodes = int(counts.max()) + 1 if n_groups else 1
        with self._lock:
            return _core.batch_featurize_conjunctions(
                self.transitions, self.accepting, self.n_states, group, n_groups, max_nodes
            )

    def __repr__(self) -> str:
        return (
            f"DFABatch(batch_size={self.batch_size}, max_states={self.max_states}, "
            f"n_tokens={self.n_tokens})"
        )


def _checked(arr: np.ndarray, dtype: type, ndim: int, name: str) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.dtype != dtype:
        raise TypeError(f"{name}: expected dtype {np.dtype(dtype)}, got {arr.dtype}")
    if arr.ndim != ndim:
        raise ValueError(f"{name}: expected {ndim} dimensions, got shape {arr.shape}")
    arr = np.ascontiguousarray(arr)
    if not arr.flags.writeable:
        # Refused here rather than at the first in-place call (advance, canonicalize).
        raise ValueError(
            f"{name}: the array is read-only, and a DFABatch is rewritten in place "
            "(pass a copy: arr.copy())"
        )
    return arr
