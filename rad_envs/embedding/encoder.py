"""The shipped RAD encoders on numpy: the Rust inference kernel over safetensors weights.

:class:`Encoder` computes exactly what :class:`rad_envs.torchrl.RadEncoder` computes without
gradients (both call ``rad_envs._core.Encoder``), from the same files, with numpy and
``safetensors`` only: a Gymnasium user embeds tasks without installing torch.

An encoder with an AND node (``EncoderConfig.and_node``, ``docs/encoder.md#the-and-node``)
embeds conjunctions (:class:`~rad_envs.CDFA`, :class:`~rad_envs.CDFABatch`) read out at their
AND node, and a single DFA as the conjunction of one. One without (the shipped ``rad-12``)
embeds DFAs at their initial state, and conjunctions of at most one conjunct as that DFA.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from rad_envs import _core
from rad_envs._core import CDFA, DFA, CDFABatch
from rad_envs._extras import require
from rad_envs.batch import DFABatch

#: The entries of a task observation (the layout of :class:`~rad_envs.DFABatch`).
TASK_KEYS = ("transitions", "accepting", "n_states")
#: The entries of a conjunction task observation (the layout of :class:`~rad_envs.CDFABatch`).
CONJUNCTION_KEYS = (*TASK_KEYS, "n_conjuncts")
#: Node feature columns: initial, accepting, rejecting, other.
NODE_FEATURES = 4
#: The encoders shipped in ``rad_envs/data``: name -> file stem (``docs/encoder.md`` and
#: :meth:`rad_envs.torchrl.RadEncoder.pretrained` say how each was trained).
SHIPPED = {
    "rad-12": "rad_12",
    "rad-12-and": "rad_12_and",
    "rad-paper": "rad_encoder",
}
#: The default encoder. It reads 12 tokens and serves every alphabet of ``k <= 12`` tokens:
#: a DFA over ``k`` tokens is embedded as if tokens ``k..11`` did not exist
#: (:meth:`Encoder.restricted`).
DEFAULT = "rad-12"
#: The alphabet assumed when none is given (``RadBisim-v0``, ``RadToken-v0``, buttons-and-rooms).
DEFAULT_TOKENS = 10
#: The weights the inference kernel reads, in its argument order (``[in, out]`` each).
KERNEL_WEIGHTS = (
    "linear_h.weight",
    "linear_e.weight",
    "gatv2.W_a.weight",
    "gatv2.W_m.weight",
    "gatv2.a.weight",
    "g_embed.weight",
)
#: The AND node's weights (``[hidden]`` each), after :data:`KERNEL_WEIGHTS` in the kernel's
#: arguments: its initial state and its term in the features of its edges.
AND_WEIGHTS = ("and_node.h0", "and_node.edge")
#: The bisimulation game's policy head: in every saved file, read only by the torch encoder.
HEAD_WEIGHTS = ("policy_head.weight", "policy_head.bias")
#: The head's symmetric term (``EncoderConfig.symmetric_head``), read only by the torch encoder.
SYMMETRIC_HEAD_WEIGHT = "policy_head_sym.weight"


@dataclass(frozen=True)
class EncoderConfig:
    """Hyperparameters of a RAD encoder (stored next to its weights as JSON)."""

    n_tokens: int = 10
    encoder_dim: int = 32
    n_heads: int = 4
    max_rounds: int | None = None
    #: An AND node (conjunctions read out at it); files from before it have none.
    and_node: bool = False
    #: The game head has a symmetric term in ``left + right`` beside the authors' linear term
    #: in ``left − right`` (it changes the game's policy only, never the embeddings).
    symmetric_head: bool = False

    @property
    def hidden_dim(self) -> int:
        """Width of node states: twice the embedding size, as in the JAX encoder."""
        return 2 * self.encoder_dim


def weight_schema(config: EncoderConfig) -> dict[str, tuple[int, ...]]:
    """The shape of every weight of an encoder file (torch's ``[out, in]`` layout), by name.

    The one schema both :class:`Encoder` and ``rad_envs.torchrl.RadEncoder.load`` check
    (:func:`check_weights`); it is ``RadEncoder``'s ``state_dict``.
    """
    h, k, d, heads = config.hidden_dim, config.n_tokens, config.encoder_dim, config.n_heads
    return {
        "linear_h.weight": (h, NODE_FEATURES),
        "linear_e.weight": (h, k + 2 * NODE_FEATURES),
        "gatv2.W_a.weight": (heads * h, 5 * h),
        "gatv2.W_m.weight": (heads * h, 3 * h),
        "gatv2.a.weight": (1, h),
        "g_embed.weight": (d, h),
        **({name: (h,) for name in AND_WEIGHTS} if config.and_node else {}),
        "policy_head.weight": (k, d),
        "policy_head.bias": (k,),
        **({SYMMETRIC_HEAD_WEIGHT: (k, d)} if config.symmetric_head else {}),
    }


def kernel_weights(config: EncoderConfig) -> tuple[str, ...]:
    """The weights the inference kernel of ``config`` reads, in its argument order."""
    return KERNEL_WEIGHTS + (AND_WEIGHTS if config.and_node else ())


def check_weights(
    config: EncoderConfig, weights: Mapping[str, Any], required: tuple[str, ...] | None = None
) -> None:
    """Checks ``weights`` (numpy arrays or torch tensors) against :func:`weight_schema`.

    Every ``required`` name (default: :func:`kernel_weights`) must be present, no name outside
    the schema may be, and each present weight must have its exact shape, a floating dtype and
    only finite values.

    Raises:
        ValueError: naming the first bad tensor (or the missing and unknown names).
    """
    schema = weight_schema(config)
    required = kernel_weights(config) if required is None else required
    missing = [k for k in required if k not in weights]
    if missing:
        raise ValueError(f"weights: missing {missing}")
    unknown = sorted(set(weights) - set(schema))
    if unknown:
        hint = (
            " (AND-node weights need and_node=True in the config)"
            if set(unknown) & set(AND_WEIGHTS)
            else ""
        )
        raise ValueError(f"weights: unknown tensors {unknown} (expected {sorted(schema)}){hint}")
    for name, want in schema.items():
        if name not in weights:
            continue
        w = weights[name]
        shape = tuple(getattr(w, "shape", ()))
        if shape != want:
            raise ValueError(f"{name}: expected shape {want}, got {shape}")
        torch_float = getattr(w, "is_floating_point", None)  # a torch tensor's
        if callable(torch_float):
            ok, values = torch_float(), w.detach().cpu().double().numpy() if torch_float() else None
        else:
            ok = np.issubdtype(np.asarray(w).dtype, np.floating)
            values = np.asarray(w, np.float64) if ok else None
        if not ok:
            raise ValueError(f"{name}: expected floating-point weights, got dtype {w.dtype}")
        bad = values[~np.isfinite(values)]
        if bad.size:
            raise ValueError(f"{name}: weights must be finite, found {bad[0]}")


class Encoder:
    """A frozen RAD encoder: tasks in, ``float32 [B, encoder_dim]`` embeddings out, on numpy.

    Tasks are DFAs, or with an AND node (``config.and_node``) conjunctions as well
    (:meth:`embed`).

    Load one with :meth:`pretrained` (the shipped files) or :meth:`load` (a file written by
    ``RadEncoder.save`` or ``rad-envs pretrain``).

    Thread safety: immutable, safe to share between threads.

    Args:
        config: the architecture.
        weights: ``{name: float array}`` in torch's ``[out, in]`` layout (a ``state_dict``
            or a safetensors file): at least :func:`kernel_weights`, each of the shape
            :func:`weight_schema` gives, finite (:func:`check_weights`).
        metadata: free-form (how it was trained).
        name: the shipped name, if any.

    Examples:
        >>> from rad_envs import RADSampler
        >>> enc = Encoder.pretrained(n_tokens=10)
        >>> enc.embed_batch(RADSampler().sample_batch(3, seed=0)).shape
        (3, 32)
    """

    def __init__(
        self,
        config: EncoderConfig,
        weights: Mapping[str, np.ndarray],
        metadata: Mapping[str, Any] | None = None,
        name: str | None = None,
    ) -> None:
        check_weights(config, weights)
        self.config = config
        names = kernel_weights(config)
        self.weights = {k: np.asarray(weights[k], dtype=np.float32) for k in names}
        self.metadata = dict(metadata or {})
        self.name = name
        self._kernel = make_kernel(config, [self.weights[k] for k in names])

    @classmethod
    def load(cls, path: str | os.PathLike) -> Encoder:
        """An encoder from ``path`` (``.safetensors``) and its ``.json`` config beside it."""
        load_file = require("safetensors.numpy", "embedding", "Encoder.load").load_file

        path = Path(path)
        info = json.loads(path.with_suffix(".json").read_text())
        return cls(EncoderConfig(**info["config"]), load_file(path), info.get("metadata"))

    @classmethod
    def pretrained(cls, name: str | None = None, n_tokens: int | None = None) -> Encoder:
        """A shipped encoder for DFAs over ``n_tokens`` tokens (default 10).

        Args:
            name: one of :data:`SHIPPED` (default :data:`DEFAULT`; ``docs/encoder.md`` gives
                each one's training command and solve rates).
            n_tokens: the alphabet size of the DFAs to embed; an encoder over more tokens is
                :meth:`restricted` to it.

        Raises:
            ValueError: an unknown name, or an alphabet larger than the encoder's (the
                message names the ``rad-envs pretrain`` command that trains one).
        """
        name = DEFAULT if name is None else name
        enc = cls.load(shipped_path(name))
        enc.name = name
        k = DEFAULT_TOKENS if n_tokens is None else n_tokens
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise ValueError(f"n_tokens: expected a positive int, got {n_tokens!r}")
        if k > enc.n_tokens:
            raise ValueError(no_encoder_message(int(k)))
        return enc.restricted(int(k)) if k < enc.n_tokens else enc

    @property
    def n_tokens(self) -> int:
        """Alphabet size the encoder reads."""
        return self.config.n_tokens

    @property
    def encoder_dim(self) -> int:
        """Embedding size."""
        return self.config.encoder_dim

    @property
    def bound(self) -> np.ndarray:
        """``float32 [encoder_dim]`` bounds on the embeddings' absolute values."""
        return embedding_bound(self.weights["g_embed.weight"])

    def restricted(self, n_tokens: int) -> Encoder:
        """This encoder for DFAs over its first ``n_tokens`` tokens.

        A DFA over ``k`` tokens is embedded as if tokens ``k..K-1`` did not exist: their
        columns of the edge features would be zero, which is the same as dropping those input
        columns of ``linear_e``. Bisimilar DFAs keep identical embeddings.
        """
        c = self.config
        if isinstance(n_tokens, bool) or not isinstance(n_tokens, int) or n_tokens < 1:
            raise ValueError(f"n_tokens: expected a positive int, got {n_tokens!r}")
        if n_tokens > c.n_tokens:
            raise ValueError(f"n_tokens: the encoder reads {c.n_tokens} tokens, got {n_tokens}")
        weights = dict(self.weights)
        weights["linear_e.weight"] = weights["linear_e.weight"][:, keep_columns(c, n_tokens)]
        config = replace(c, n_tokens=n_tokens)
        return Encoder(config, weights, self.metadata, self.name)

    @property
    def and_node(self) -> bool:
        """Whether the encoder has an AND node (it embeds conjunctions)."""
        return self.config.and_node

    def embed(self, tasks: Any) -> np.ndarray:
        """Embeddings ``float32 [B, encoder_dim]`` of ``tasks``: a DFA, a CDFA, a sequence of
        them, a :class:`~rad_envs.DFABatch` or a :class:`~rad_envs.CDFABatch`.

        A single DFA or CDFA gives ``[1, encoder_dim]``; a sequence that holds a CDFA is
        embedded as conjunctions (a DFA in it as the conjunction of one).
        """  # noqa: D205
        return self.embed_batch(task_batch(tasks, self.n_tokens))

    def embed_batch(self, batch: DFABatch | CDFABatch, dedup: bool = True) -> np.ndarray:
        """Embeddings ``float32 [B, encoder_dim]`` of the canonical rows of ``batch``.

        Identical rows (conjunctions) are embedded once (``dedup``), so they get
        bitwise-identical embeddings.

        Raises:
            TypeError: ``batch`` is neither a :class:`~rad_envs.DFABatch` (``DFABatch.from_dfas``
                makes one from DFAs) nor a :class:`~rad_envs.CDFABatch`.
            ValueError: a conjunction of several conjuncts for an encoder without AND node.
        """
        if isinstance(batch, CDFABatch):
            return embed_conjunctions(self._kernel, batch, self.n_tokens, dedup)
        if not isinstance(batch, DFABatch):
            raise TypeError(
                "batch: expected a DFABatch (DFABatch.from_dfas(dfas) makes one from DFAs) or a "
                f"CDFABatch, got {type(batch).__name__}"
            )
        if batch.n_tokens != self.n_tokens:
            raise ValueError(
                f"transitions: the DFAs have {batch.n_tokens} tokens, the encoder was built for "
                f"{self.n_tokens}"
            )
        t, a, n = batch.transitions, batch.accepting, batch.n_states
        if batch.batch_size == 0:
            return np.zeros((0, self.encoder_dim), np.float32)
        if not dedup:
            return self._kernel.embed(t, a, n)
        _, first, inverse = np.unique(row_keys(t, a, n), return_index=True, return_inverse=True)
        return self._kernel.embed(t[first], a[first], n[first])[inverse.reshape(-1)]

    embed_numpy = embed_batch

    def to_dict(self) -> dict[str, Any]:
        """The JSON side of the file format (config and metadata)."""
        return {"config": asdict(self.config), "metadata": self.metadata}

    def __repr__(self) -> str:
        c = self.config
        return (
            f"Encoder(name={self.name!r}, n_tokens={c.n_tokens}, encoder_dim={c.encoder_dim}, "
            f"n_heads={c.n_heads}, max_rounds={c.max_rounds}, and_node={c.and_node})"
        )


def make_kernel(config: EncoderConfig, weights: Sequence[Any]) -> _core.Encoder:
    """The Rust kernel of ``config`` from its :func:`kernel_weights` in torch's layout."""
    c = config
    arrays = [np.ascontiguousarray(np.asarray(w, np.float32).T) for w in weights]
    return _core.Encoder(c.n_tokens, c.hidden_dim, c.n_heads, c.encoder_dim, c.max_rounds, *arrays)


def task_batch(tasks: Any, n_tokens: int) -> DFABatch | CDFABatch:
    """``tasks`` (a DFA, a CDFA, a sequence of them, or a batch) as a DFA or CDFA batch."""
    if isinstance(tasks, DFABatch | CDFABatch):
        return tasks
    if isinstance(tasks, DFA | CDFA):
        tasks = [tasks]
    if isinstance(tasks, Sequence) and not isinstance(tasks, str | bytes):
        items = list(tasks)
        bad = [type(d).__name__ for d in items if not isinstance(d, DFA | CDFA)]
        if bad:
            raise TypeError(f"tasks: expected DFA or CDFA items, got {bad[0]}")
        if not any(isinstance(d, CDFA) for d in items):
            return DFABatch.from_dfas(items, n_tokens=n_tokens)
        for i, d in enumerate(items):
            if d.n_tokens != n_tokens:
                raise ValueError(
                    f"tasks: item {i} has {d.n_tokens} tokens, the encoder was built for {n_tokens}"
                )
        cdfas = [CDFA([d]) if isinstance(d, DFA) else d for d in items]
        if not cdfas:
            return DFABatch.empty(0, 1, n_tokens)
        return CDFABatch.from_cdfas(cdfas)
    raise TypeError(
        "tasks: expected a DFA, a CDFA, a sequence of them, a DFABatch or a CDFABatch, got "
        f"{type(tasks).__name__}"
    )


def conjunction_rows(
    batch: CDFABatch,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The conjuncts of ``batch`` as DFA rows ``(t [R,S,K], a [R,S], n [R], group [R])``.

    Conjunction ``g`` gives its ``n_conjuncts[g]`` conjuncts in order, or, with none, the
    one-state accepting DFA (its canonical equivalent); ``group`` names each row's conjunction.
    """
    G, C, S, K = batch.shape
    nc = batch.n_conjuncts
    used = np.maximum(nc, 1)
    mask = np.arange(C)[None, :] < used[:, None]
    t = batch.transitions[mask]
    a = batch.accepting[mask].copy()
    n = batch.n_states[mask].copy()
    first = np.concatenate([[0], np.cumsum(used)[:-1]]).astype(np.int64)
    empty = first[nc == 0]
    t[empty] = 0
    a[empty] = False
    a[empty, 0] = True
    n[empty] = 1
    return t, a, n, np.repeat(np.arange(G, dtype=np.int64), used)


def embed_conjunctions(
    kernel: _core.Encoder, batch: CDFABatch, n_tokens: int, dedup: bool = True
) -> np.ndarray:
    """``kernel``'s embeddings ``float32 [G, dim]`` of the conjunctions of ``batch``."""
    G, C, S, K = batch.shape
    if K != n_tokens:
        raise ValueError(
            f"transitions: the conjunctions have {K} tokens, the encoder was built for {n_tokens}"
        )
    if G == 0:
        return np.zeros((0, kernel.dim), np.float32)
    t, a, n, nc = batch.transitions, batch.accepting, batch.n_states, batch.n_conjuncts
    if not dedup:
        return kernel.embed_conjunctions(t, a, n, nc)
    keys = conjunction_key_bytes(t, a, n, nc)
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    z = kernel.embed_conjunctions(t[first], a[first], n[first], nc[first])
    return z[inverse.reshape(-1)]


def conjunction_key_bytes(
    transitions: np.ndarray, accepting: np.ndarray, n_states: np.ndarray, n_conjuncts: np.ndarray
) -> np.ndarray:
    """One exact byte key per conjunction (``void [G]``) of a ``CDFABatch`` layout."""
    G = transitions.shape[0]
    rows = np.concatenate(
        [
            transitions.reshape(G, -1),
            accepting.reshape(G, -1).view(np.uint8),
            n_states.astype("<u2").view(np.uint8).reshape(G, -1),
            n_conjuncts.astype("<u2").view(np.uint8).reshape(G, 2),
        ],
        axis=1,
    )
    return np.ascontiguousarray(rows).view(np.dtype((np.void, rows.shape[1]))).reshape(G)


def shipped_path(name: str) -> Path:
    """The ``.safetensors`` file of the shipped encoder ``name``."""
    if name not in SHIPPED:
        raise ValueError(f"name: expected one of {sorted(SHIPPED)}, got {name!r}")
    path = Path(str(resources.files("rad_envs") / "data" / f"{SHIPPED[name]}.safetensors"))
    if not path.exists():
        raise FileNotFoundError(f"the shipped encoder is missing: {path}")
    return path


def keep_columns(config: EncoderConfig, n_tokens: int) -> list[int]:
    """The input columns of ``linear_e`` (``[h_src, tokens, h_tgt]``) over ``n_tokens`` tokens."""
    return [
        *range(NODE_FEATURES + n_tokens),
        *range(NODE_FEATURES + config.n_tokens, 2 * NODE_FEATURES + config.n_tokens),
    ]


def embedding_bound(g_embed: np.ndarray) -> np.ndarray:
    """``float32 [dim]`` bounds on ``|z|`` for readout weights ``g_embed [dim, hidden]``.

    The readout is linear in node states that lie in ``[-1, 1]`` (after ``tanh``), so
    ``|z_j| <= Σ_i |W_g[j, i]|`` (with a margin for float32 rounding).
    """
    w = np.abs(np.asarray(g_embed, np.float64)).sum(1)
    return (w * (1 + 1e-5) + 1e-6).astype(np.float32)


def no_encoder_message(n_tokens: int) -> str:
    """Why no shipped encoder fits DFAs over ``n_tokens`` tokens, and how to train one."""
    return (
        f"no shipped RAD encoder reads {n_tokens} tokens (the shipped ones serve alphabets of "
        f"1 to 12 tokens); train one with `rad-envs pretrain --n-tokens {n_tokens} --output "
        f"rad_pretrain_{n_tokens}` and pass "
        f"encoder=Encoder.load('rad_pretrain_{n_tokens}/rad_encoder.safetensors')"
    )


def row_keys(transitions: np.ndarray, accepting: np.ndarray, n_states: np.ndarray) -> np.ndarray:
    """One exact byte key per DFA row (``void`` dtype ``[B]``): its padded table, accepting
    mask and size. Canonical rows are equal iff their DFAs are bisimilar.
    """  # noqa: D205
    B = transitions.shape[0]
    rows = np.concatenate(
        [
            transitions.reshape(B, -1),
            accepting.reshape(B, -1).view(np.uint8),
            n_states.astype("<u2").view(np.uint8).reshape(B, 2),
        ],
        axis=1,
    )
    return rows.view(np.dtype((np.void, rows.shape[1]))).reshape(B)


def task_arrays(task: Any, n_tokens: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple]:
    """Flattens a task observation to ``([B,S,K], [B,S], [B], lead)`` numpy arrays, checked.

    ``task`` maps ``transitions``/``accepting``/``n_states`` to numpy arrays or tensors of
    shapes ``[*lead, S, K]``, ``[*lead, S]`` and ``[*lead]`` (or ``[*lead, 1]``).
    """
    try:
        t, a, n = (_to_numpy(task[k], k) for k in TASK_KEYS)
    except KeyError as e:
        raise KeyError(f"task: expected the entries {TASK_KEYS}, missing {e}") from None
    if t.dtype != np.uint8:
        raise TypeError(f"transitions: expected dtype uint8, got {t.dtype}")
    if a.dtype != np.bool_:
        raise TypeError(f"accepting: expected dtype bool, got {a.dtype}")
    if n.dtype != np.int64:
        raise TypeError(f"n_states: expected dtype int64, got {n.dtype}")
    if t.ndim < 2:
        raise ValueError(f"transitions: expected shape [..., S, K], got {t.shape}")
    lead, (S, K) = t.shape[:-2], t.shape[-2:]
    if K != n_tokens:
        raise ValueError(
            f"transitions: the DFAs have {K} tokens, the encoder was built for {n_tokens}"
        )
    if n.shape == (*lead, 1):
        n = n[..., 0]  # torchrl's GymWrapper gives 0-d Boxes a trailing dim of 1
    if a.shape != (*lead, S) or n.shape != lead:
        raise ValueError(
            f"accepting, n_states: expected shapes {(*lead, S)} and {lead}, got {a.shape} and "
            f"{n.shape}"
        )
    B = int(np.prod(lead, dtype=np.int64))
    return (
        np.ascontiguousarray(t).reshape(B, S, K),
        np.ascontiguousarray(a).reshape(B, S),
        np.ascontiguousarray(n).reshape(B),
        tuple(lead),
    )


def is_conjunction(task: Any) -> bool:
    """Whether a task observation (a mapping or a TensorDict) is a conjunction's."""
    return "n_conjuncts" in task.keys()


def conjunction_arrays(task: Any, n_tokens: int) -> tuple[CDFABatch, tuple]:
    """A conjunction task observation as a checked :class:`~rad_envs.CDFABatch` and its lead.

    ``task`` maps ``transitions``/``accepting``/``n_states``/``n_conjuncts`` to numpy arrays or
    tensors of shapes ``[*lead, C, S, K]``, ``[*lead, C, S]``, ``[*lead, C]`` and ``[*lead]``
    (or ``[*lead, 1]``); the batch holds the ``prod(lead)`` conjunctions in row-major order.

    Raises:
        KeyError: a missing entry.
        TypeError: an entry of another dtype.
        ValueError: inconsistent shapes, another alphabet than ``n_tokens``, or a
            conjunction that breaks the layout (:meth:`~rad_envs.CDFABatch.from_arrays`).
    """
    flat, lead = conjunction_numpy(task, n_tokens)
    return CDFABatch.from_arrays(*flat), lead


def conjunction_numpy(
    task: Any, n_tokens: int
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple]:
    """The four arrays of a conjunction task observation, flattened to ``[G, ...]``, and its
    lead: :func:`conjunction_arrays` before the layout check of each conjunction.

    Raises:
        KeyError: a missing entry.
        TypeError: an entry of another dtype.
        ValueError: inconsistent shapes or another alphabet than ``n_tokens``.
    """  # noqa: D205
    try:
        t, a, n, nc = (_to_numpy(task[k], k) for k in CONJUNCTION_KEYS)
    except KeyError as e:
        raise KeyError(f"task: expected the entries {CONJUNCTION_KEYS}, missing {e}") from None
    for v, name, dtype in zip(
        (t, a, n, nc), CONJUNCTION_KEYS, (np.uint8, np.bool_, np.int64, np.int64), strict=True
    ):
        if v.dtype != dtype:
            raise TypeError(f"{name}: expected dtype {np.dtype(dtype)}, got {v.dtype}")
    if t.ndim < 3:
        raise ValueError(f"transitions: expected shape [..., C, S, K], got {t.shape}")
    lead, (C, S, K) = t.shape[:-3], t.shape[-3:]
    if K != n_tokens:
        raise ValueError(
            f"transitions: the conjunctions have {K} tokens, the encoder was built for {n_tokens}"
        )
    if nc.shape == (*lead, 1):
        nc = nc[..., 0]  # torchrl's GymWrapper gives 0-d Boxes a trailing dim of 1
    if a.shape != (*lead, C, S) or n.shape != (*lead, C) or nc.shape != lead:
        raise ValueError(
            f"accepting, n_states, n_conjuncts: expected shapes {(*lead, C, S)}, {(*lead, C)} "
            f"and {lead}, got {a.shape}, {n.shape} and {nc.shape}"
        )
    G = int(np.prod(lead, dtype=np.int64))
    flat = (
        np.ascontiguousarray(t).reshape(G, C, S, K),
        np.ascontiguousarray(a).reshape(G, C, S),
        np.ascontiguousarray(n).reshape(G, C),
        np.ascontiguousarray(nc).reshape(G),
    )
    return flat, tuple(lead)


def _to_numpy(v: Any, name: str) -> np.ndarray:
    if isinstance(v, np.ndarray | np.generic):
        return np.asarray(v)
    # A torch tensor, recognised without importing torch (this module must not need it).
    if type(v).__module__.startswith("torch") and hasattr(v, "detach"):
        return v.detach().cpu().numpy()
    raise TypeError(f"{name}: expected a numpy array or a torch tensor, got {type(v).__name__}")
