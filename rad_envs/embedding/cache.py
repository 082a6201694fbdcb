"""Embeddings of a frozen encoder, cached by the exact bytes of each canonical DFA."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from rad_envs._core import CDFABatch
from rad_envs.batch import DFABatch
from rad_envs.embedding.encoder import (
    Encoder,
    conjunction_key_bytes,
    conjunction_numpy,
    is_conjunction,
    row_keys,
    task_arrays,
)


class Embedder(Protocol):
    """What :class:`EmbeddingCache` needs of an encoder (``Encoder``, torch's ``RadEncoder``)."""

    @property
    def n_tokens(self) -> int: ...  # noqa: D102

    @property
    def encoder_dim(self) -> int: ...  # noqa: D102

    @property
    def bound(self) -> np.ndarray: ...  # noqa: D102

    def embed_numpy(self, batch: DFABatch | CDFABatch, dedup: bool = True) -> np.ndarray: ...  # noqa: D102


class EmbeddingCache:
    """Embeddings of a frozen encoder, cached by canonical DFA (or conjunction) bytes.

    Lookups hash the padded rows of a batch (table, accepting mask, size) and embed the misses
    together in one batched pass. Canonical rows of bisimilar DFAs are byte-identical, so a hit
    returns exactly what the encoder would compute. Results are numpy ``float32``; torchrl's
    :class:`~rad_envs.torchrl.RadEmbedding` wraps them as tensors without a copy, so a cache
    shared by Gymnasium wrappers and torchrl transforms gives them identical embeddings.

    Thread safety: safe to share between threads and wrappers. A lock guards the table; the
    encoder runs outside it, so threads embed their misses in parallel.

    Args:
        encoder: an :class:`Encoder`, or a torch ``RadEncoder`` (anything with ``n_tokens``,
            ``encoder_dim``, ``bound`` and ``embed_numpy``); default the shipped default for
            ``n_tokens`` (:meth:`Encoder.pretrained`).
        max_entries: when the cache would grow beyond this, it is emptied first.
        n_tokens: without ``encoder``, the alphabet size whose default encoder to load
            (default 10).

    Examples:
        >>> from rad_envs import RADSampler
        >>> cache = EmbeddingCache(n_tokens=10)
        >>> batch = RADSampler().sample_batch(4, seed=0)
        >>> z = cache(batch)
        >>> z.shape, bool((cache(batch) == z).all()), cache.hit_rate
        ((4, 32), True, 0.5)
    """

    def __init__(
        self,
        encoder: Embedder | None = None,
        max_entries: int = 1_000_000,
        n_tokens: int | None = None,
    ) -> None:
        if encoder is not None and not all(
            hasattr(encoder, a) for a in ("n_tokens", "encoder_dim", "bound", "embed_numpy")
        ):
            raise TypeError(
                "encoder: expected an Encoder, a torch RadEncoder or None (the shipped default; "
                f"Encoder.pretrained(name) loads another), got {type(encoder).__name__}"
            )
        self.encoder: Embedder = (
            encoder if encoder is not None else Encoder.pretrained(n_tokens=n_tokens)
        )
        if isinstance(max_entries, bool) or not isinstance(max_entries, int) or max_entries < 1:
            raise ValueError(f"max_entries: expected a positive int, got {max_entries!r}")
        self.max_entries = max_entries
        self.hits = 0
        self.misses = 0
        self._lock = threading.Lock()
        self.clear()

    @property
    def n_tokens(self) -> int:
        """Alphabet size of the encoder."""
        return self.encoder.n_tokens

    @property
    def dim(self) -> int:
        """Embedding size."""
        return self.encoder.encoder_dim

    @property
    def bound(self) -> np.ndarray:
        """``float32 [dim]`` bounds on the embeddings' absolute values."""
        return self.encoder.bound

    @property
    def and_node(self) -> bool:
        """Whether the encoder has an AND node (it embeds conjunctions of several conjuncts)."""
        return bool(getattr(getattr(self.encoder, "config", None), "and_node", False))

    def check_conjuncts(self, max_conjuncts: int, key: Any = "task") -> None:
        """Checks, when a space is wrapped, that its conjunctions can be embedded.

        Raises:
            ValueError: conjunctions of up to ``max_conjuncts > 1`` conjuncts and an encoder
                without AND node (it embeds conjunctions of at most one conjunct).
        """
        if max_conjuncts > 1 and not self.and_node:
            raise ValueError(
                f"{key}: conjunctions of up to {max_conjuncts} conjuncts, and the encoder has no "
                "AND node (it embeds single DFAs only); pass an encoder with one "
                "(config.and_node, RadEncoder.with_and_node, or one pretrained on conjunctions)"
            )

    @property
    def hit_rate(self) -> float:
        """Fraction of lookups served from the cache since creation (or :meth:`reset_stats`)."""
        total = self.hits + self.misses
        return self.hits / total if total else 0.0

    def __len__(self) -> int:
        return len(self._index)

    def __getstate__(self) -> dict[str, Any]:
        # A copy (pickle, deepcopy, a worker process) gets the encoder, the statistics and the
        # filled rows of the table; a lock cannot be copied, so it gets a fresh one.
        with self._lock:
            state = self.__dict__.copy()
            state["_table"] = self._table[: len(self._index)].copy()
            state["_index"] = dict(self._index)
        del state["_lock"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def clear(self) -> None:
        """Drops every cached embedding (the statistics are kept)."""
        with self._lock:
            self._clear()

    def _clear(self) -> None:
        self._index: dict[bytes, int] = {}
        self._table = np.empty((1024, self.dim), np.float32)  # rows past len(self) are free

    def reset_stats(self) -> None:
        """Zeroes the hit and miss counters."""
        with self._lock:
            self.hits = self.misses = 0

    def __call__(self, task: Any) -> np.ndarray:
        """Embeddings ``float32 [*lead, dim]`` of a task observation with leading shape ``lead``.

        ``task`` is a mapping (dict or TensorDict) of ``transitions uint8 [*lead, S, K]``,
        ``accepting bool [*lead, S]`` and ``n_states int64 [*lead]`` (numpy or torch, canonical
        rows), or a :class:`~rad_envs.DFABatch`; or a conjunction observation, a mapping with
        ``n_conjuncts`` as well (the layout of :class:`~rad_envs.CDFABatch`, canonical rows, read
        as :func:`~rad_envs.embedding.encoder.conjunction_arrays` reads it), or a
        :class:`~rad_envs.CDFABatch`. Conjunctions are cached by their exact canonical bytes
        (:func:`~rad_envs.embedding.encoder.conjunction_key_bytes`) and embedded as
        ``encoder.embed_numpy`` embeds a :class:`~rad_envs.CDFABatch` (read out at the AND
        node).

        Raises:
            ValueError: a conjunction of several conjuncts for an encoder without AND node,
                or a task that breaks its layout.
        """
        lead, keys, sub = _rows(task, self.n_tokens)
        B = len(keys)
        if B == 0:  # as Encoder.embed_batch: no rows, no embeddings
            return np.zeros((*lead, self.dim), np.float32)
        # Rows embedded by this call: the table may be cleared by another thread between the
        # encoder call (made without the lock) and the lookup, so they are kept here too.
        mine: dict[bytes, np.ndarray] = {}
        first_round = True
        while True:
            with self._lock:
                get = self._index.get
                idx = np.array([get(k, -1) for k in keys], dtype=np.int64)
                todo = [i for i in np.flatnonzero(idx < 0).tolist() if keys[i] not in mine]
                if first_round:
                    self.hits += B - len(todo)
                    self.misses += len(todo)
                    first_round = False
                if not todo:
                    out = self._table[np.maximum(idx, 0)]
                    for i in np.flatnonzero(idx < 0).tolist():
                        out[i] = mine[keys[i]]
                    return out.reshape(*lead, self.dim)
            first: dict[bytes, int] = {}
            for i in todo:
                first.setdefault(keys[i], i)
            rows = np.fromiter(first.values(), np.int64, len(first))
            z = np.asarray(self.encoder.embed_numpy(sub(rows), dedup=False), np.float32)
            mine.update(zip(first, z, strict=True))
            with self._lock:
                self._insert(first, z)

    def _insert(self, keys: dict[bytes, int], z: np.ndarray) -> None:
        """Stores embeddings ``z`` of ``keys`` not stored yet (the caller holds the lock)."""
        new = [j for j, k in enumerate(keys) if k not in self._index]
        if len(self._index) + len(new) > self.max_entries:
            self._clear()
            new = list(range(len(keys)))
        base = len(self._index)
        if base + len(new) > len(self._table):  # grow geometrically: appends stay O(1) amortised
            grown = np.empty((max(2 * len(self._table), base + len(new)), self.dim), np.float32)
            grown[:base] = self._table[:base]
            self._table = grown
        self._table[base : base + len(new)] = z[new]
        all_keys = list(keys)
        for j, row in enumerate(new):
            self._index[all_keys[row]] = base + j


def _rows(
    task: Any, n_tokens: int
) -> tuple[tuple, list[bytes], Callable[[np.ndarray], DFABatch | CDFABatch]]:
    """The lead shape of a task (DFA or conjunction), the exact key of each of its rows, and
    the batch of the rows at given indices.
    """  # noqa: D205
    if isinstance(task, CDFABatch) or (not isinstance(task, DFABatch) and is_conjunction(task)):
        if isinstance(task, CDFABatch):
            t, a, n, nc = task.transitions, task.accepting, task.n_states, task.n_conjuncts
            lead = (len(task),)
        else:
            # Keys from the arrays as given (canonical, as observations are): only the misses
            # are checked and canonicalised, by CDFABatch.from_arrays, as DFABatch checks the
            # missed rows of a DFA task.
            (t, a, n, nc), lead = conjunction_numpy(task, n_tokens)
        keys = conjunction_key_bytes(t, a, n, nc).tolist() if len(nc) else []
        return lead, keys, lambda r: CDFABatch.from_arrays(t[r], a[r], n[r], nc[r])
    if isinstance(task, DFABatch):
        t, a, n, lead = task.transitions, task.accepting, task.n_states, (task.batch_size,)
    else:
        t, a, n, lead = task_arrays(task, n_tokens)
    keys = row_keys(t, a, n).tolist() if len(n) else []
    return lead, keys, lambda r: DFABatch(t[r], a[r], n[r])
