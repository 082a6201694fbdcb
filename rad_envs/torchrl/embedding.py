"""Observing ``Ψ(task)`` instead of the DFA: the RAD embedding as an observation transform.

- :class:`EmbeddingCache`: a frozen encoder's embeddings, cached by the exact bytes of each
  canonical DFA (bisimilar tasks have equal canonical bytes, so the cache is exact);
- :class:`RadEmbeddingWrapper` (``gymnasium.ObservationWrapper``) and
  :class:`RadEmbeddingVectorWrapper` (``gymnasium.vector.VectorObservationWrapper``);
- :class:`RadEmbedding`, a torchrl ``Transform`` (specs updated, applied on reset too).

Each replaces the task entries of an observation (the ``transitions``/``accepting``/``n_states``
dicts: ``"task"`` in the grid envs, ``"left"`` and ``"right"`` in the bisimulation game,
``("agents", "task")`` in buttons-and-rooms) with a ``float32 [..., encoder_dim]`` embedding.
By default every such entry is replaced and the encoder is the shipped default for the env's
alphabet (:meth:`RadEncoder.pretrained` with ``n_tokens``); where none is shipped, the error
names the ``rad-envs pretrain`` command that trains one.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import VectorObservationWrapper
from gymnasium.vector.utils import batch_space
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from rad_envs.batch import DFABatch
from rad_envs.torchrl.encoder import TASK_KEYS, RadEncoder, row_keys, task_arrays


class EmbeddingCache:
    """Embeddings of a frozen encoder, cached by canonical DFA bytes.

    Lookups hash the padded rows of a batch (table, accepting mask, size) and embed the misses
    together in one batched pass under ``torch.inference_mode``. Canonical rows of bisimilar DFAs
    are byte-identical, so a hit returns exactly what the encoder would compute.

    Thread safety: safe to share between threads and wrappers. A lock guards the table; the
    encoder runs outside it, so threads embed their misses in parallel.

    Args:
        encoder: the encoder (made frozen: ``eval()``, no gradients); default
            the shipped default for ``n_tokens`` (:meth:`RadEncoder.pretrained`).
        max_entries: when the cache would grow beyond this, it is emptied first.
        freeze: make the encoder frozen (``eval()``, no gradients). ``False`` is for a cache
            that lives only while the parameters stay fixed, cleared after each change (as
            pretraining does between updates).
        n_tokens: without ``encoder``, the alphabet size whose default encoder to load
            (default 10).
    """

    def __init__(
        self,
        encoder: RadEncoder | None = None,
        max_entries: int = 1_000_000,
        freeze: bool = True,
        n_tokens: int | None = None,
    ) -> None:
        encoder = encoder if encoder is not None else RadEncoder.pretrained(n_tokens=n_tokens)
        self.encoder = encoder.requires_grad_(False).eval() if freeze else encoder
        self.max_entries = int(max_entries)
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
        """``float32 [dim]`` bounds on the embeddings' absolute values.

        The readout is linear in node states that lie in ``[-1, 1]`` (after ``tanh``), so
        ``|z_j| <= Σ_i |W_g[j, i]|`` (with a margin for float32 rounding).
        """
        w = self.encoder.g_embed.weight.detach().double().abs().sum(1).cpu().numpy()
        return (w * (1 + 1e-5) + 1e-6).astype(np.float32)

    @property
    def hit_rate(self) -> float:
        """Fraction of lookups served from the cache since creation (or :meth:`reset_stats`)."""
        total = self.hits + self.misses
        return self.hits / total if total else 0.0

    def __len__(self) -> int:
        return len(self._index)

    def clear(self) -> None:
        """Drops every cached embedding (the statistics are kept)."""
        with self._lock:
            self._clear()

    def _clear(self) -> None:
        self._index: dict[bytes, int] = {}
        self._table = torch.empty(1024, self.dim)  # rows past len(self) are free capacity

    def reset_stats(self) -> None:
        """Zeroes the hit and miss counters."""
        with self._lock:
            self.hits = self.misses = 0

    def __call__(self, task: Any) -> torch.Tensor:
        """Embeddings ``float32 [*lead, dim]`` of a task observation with leading shape ``lead``.

        ``task`` is a mapping (dict or TensorDict) of ``transitions uint8 [*lead, S, K]``,
        ``accepting bool [*lead, S]`` and ``n_states int64 [*lead]`` (numpy or torch, canonical
        rows), or a :class:`~rad_envs.DFABatch`.
        """
        if isinstance(task, DFABatch):
            t, a, n, lead = task.transitions, task.accepting, task.n_states, (task.batch_size,)
        else:
            t, a, n, lead = task_arrays(task, self.n_tokens)
        B = t.shape[0]
        keys = row_keys(t, a, n).tolist()
        # Rows embedded by this call: the table may be cleared by another thread between the
        # encoder call (made without the lock) and the lookup, so they are kept here too.
        mine: dict[bytes, torch.Tensor] = {}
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
                    out = self._table[torch.from_numpy(np.maximum(idx, 0))]
                    for i in np.flatnonzero(idx < 0).tolist():
                        out[i] = mine[keys[i]]
                    return out.reshape(*lead, self.dim)
            first: dict[bytes, int] = {}
            for i in todo:
                first.setdefault(keys[i], i)
            rows = np.fromiter(first.values(), np.int64, len(first))
            batch = DFABatch(t[rows], a[rows], n[rows])
            with torch.inference_mode():
                z = self.encoder.embed_batch(batch, dedup=False).to(torch.float32)
            mine.update(zip(first, z, strict=True))
            with self._lock:
                self._insert(first, z)

    def _insert(self, keys: dict[bytes, int], z: torch.Tensor) -> None:
        """Stores embeddings ``z`` of ``keys`` not stored yet (the caller holds the lock)."""
        new = [j for j, k in enumerate(keys) if k not in self._index]
        if len(self._index) + len(new) > self.max_entries:
            self._clear()
            new = list(range(len(keys)))
        base = len(self._index)
        if base + len(new) > len(self._table):  # grow geometrically: appends stay O(1) amortised
            grown = torch.empty(max(2 * len(self._table), base + len(new)), self.dim)
            grown[:base] = self._table[:base]
            self._table = grown
        self._table[base : base + len(new)] = z[new]
        all_keys = list(keys)
        for j, row in enumerate(new):
            self._index[all_keys[row]] = base + j


# ----------------------------------------------------------------------------------- Gymnasium


def _is_task_space(space: spaces.Space) -> bool:
    return isinstance(space, spaces.Dict) and set(space.spaces) == set(TASK_KEYS)


def _task_keys(space: spaces.Space, keys: Sequence[str] | None) -> list[str] | None:
    """The keys to replace (``None``: the observation is itself a task)."""
    if keys is None:
        if _is_task_space(space):
            return None
        if isinstance(space, spaces.Dict):
            found = [k for k, s in space.spaces.items() if _is_task_space(s)]
            if found:
                return found
        raise ValueError(f"keys: the observation space has no task entry: {space}")
    if isinstance(keys, str):
        keys = [keys]
    if not isinstance(space, spaces.Dict):
        raise ValueError(f"keys: the observation space is not a Dict: {space}")
    for k in keys:
        if k not in space.spaces or not _is_task_space(space.spaces[k]):
            raise ValueError(f"keys: {k!r} is not a task entry of the observation space")
    return list(keys)


def _space_tokens(space: spaces.Space, keys: list[str] | None) -> int:
    """The alphabet size of the task entries ``keys`` of ``space`` (they must agree)."""
    tasks = [space] if keys is None else [space.spaces[k] for k in keys]
    sizes = sorted({int(t.spaces["transitions"].shape[-1]) for t in tasks})
    if len(sizes) != 1:
        raise ValueError(f"keys: the task entries have different alphabets {sizes}")
    return sizes[0]


def _default_cache(
    space: spaces.Space, keys: list[str] | None, encoder: RadEncoder | None
) -> EmbeddingCache:
    # Without an encoder, the shipped default for the env's alphabet.
    if encoder is not None:
        return EmbeddingCache(encoder)
    return EmbeddingCache(n_tokens=_space_tokens(space, keys))


def _embedded_space(task: spaces.Dict, cache: EmbeddingCache) -> spaces.Box:
    t = task.spaces["transitions"]
    if t.dtype != np.uint8:
        raise TypeError(f"transitions: expected dtype uint8, got {t.dtype}")
    if t.shape[-1] != cache.n_tokens:
        raise ValueError(
            f"transitions: the DFAs have {t.shape[-1]} tokens, the encoder was built for "
            f"{cache.n_tokens}"
        )
    high = np.broadcast_to(cache.bound, (*t.shape[:-2], cache.dim))
    return spaces.Box(-high, high, dtype=np.float32)


def _transform_space(
    space: spaces.Space, keys: list[str] | None, cache: EmbeddingCache
) -> spaces.Space:
    if keys is None:
        return _embedded_space(space, cache)
    new = dict(space.spaces)
    for k in keys:
        new[k] = _embedded_space(space.spaces[k], cache)
    return spaces.Dict(new)


def _transform_obs(obs: Any, keys: list[str] | None, cache: EmbeddingCache) -> Any:
    if keys is None:
        return cache(obs).numpy()
    out = dict(obs)
    for k in keys:
        out[k] = cache(obs[k]).numpy()
    return out


class RadEmbeddingWrapper(gymnasium.ObservationWrapper):
    """Replaces the task entries of a Gymnasium env's observation with their RAD embeddings.

    Args:
        env: any env whose observation is a task Dict or a Dict holding task Dicts.
        encoder: a frozen encoder (default: the shipped default for the env's alphabet,
            :meth:`RadEncoder.pretrained`).
        keys: which entries to replace (default: every task entry).
        cache: an :class:`EmbeddingCache` to share between wrappers (overrides ``encoder``).

    Examples:
        >>> env = RadEmbeddingWrapper(gymnasium.make("RadBisim-v0"))
        >>> space = env.observation_space["left"]
        >>> space.shape, space.dtype
        ((32,), dtype('float32'))
        >>> obs, _ = env.reset(seed=0)
        >>> space.contains(obs["left"])
        True
    """

    def __init__(
        self,
        env: gymnasium.Env,
        encoder: RadEncoder | None = None,
        keys: Sequence[str] | None = None,
        cache: EmbeddingCache | None = None,
    ) -> None:
        super().__init__(env)
        self.keys = _task_keys(env.observation_space, keys)
        if cache is None:
            cache = _default_cache(env.observation_space, self.keys, encoder)
        self.cache = cache
        self.observation_space = _transform_space(env.observation_space, self.keys, self.cache)

    @property
    def hit_rate(self) -> float:
        """The cache's hit rate."""
        return self.cache.hit_rate

    def observation(self, observation: Any) -> Any:
        """The observation with each task replaced by its embedding."""
        return _transform_obs(observation, self.keys, self.cache)


class RadEmbeddingVectorWrapper(VectorObservationWrapper):
    """The vector-env version of :class:`RadEmbeddingWrapper` (one batched lookup per step).

    Gymnasium only allows it over envs in ``NEXT_STEP`` or ``DISABLED`` autoreset mode (the final
    observations of ``SAME_STEP`` live in ``infos`` and would not be transformed). The wrapper
    exposes ``autoreset_mode`` as an attribute so torchrl's ``GymWrapper`` can read it.
    """

    def __init__(
        self,
        env: gymnasium.vector.VectorEnv,
        encoder: RadEncoder | None = None,
        keys: Sequence[str] | None = None,
        cache: EmbeddingCache | None = None,
    ) -> None:
        mode = env.metadata.get("autoreset_mode")
        if mode is not None and mode not in (
            gymnasium.vector.AutoresetMode.NEXT_STEP,
            gymnasium.vector.AutoresetMode.DISABLED,
        ):
            raise ValueError(
                "env: RadEmbeddingVectorWrapper needs autoreset_mode NEXT_STEP or DISABLED "
                f"(the final observations of {mode} are not transformed); got {mode}"
            )
        super().__init__(env)
        self.autoreset_mode = getattr(env, "autoreset_mode", mode)
        self.keys = _task_keys(env.single_observation_space, keys)
        if cache is None:
            cache = _default_cache(env.single_observation_space, self.keys, encoder)
        self.cache = cache
        self.single_observation_space = _transform_space(
            env.single_observation_space, self.keys, self.cache
        )
        self.observation_space = batch_space(self.single_observation_space, env.num_envs)

    @property
    def hit_rate(self) -> float:
        """The cache's hit rate."""
        return self.cache.hit_rate

    def observations(self, observations: Any) -> Any:
        """The batched observations with each task replaced by its embedding."""
        return _transform_obs(observations, self.keys, self.cache)


# ------------------------------------------------------------------------------------- torchrl


class RadEmbedding(Transform):
    """torchrl transform replacing task sub-tensordicts with their RAD embeddings.

    Args:
        in_keys: task entries (each a sub-tensordict with ``transitions``/``accepting``/
            ``n_states``), e.g. ``["task"]``, ``["left", "right"]`` or
            ``[("agents", "task")]``; default: every task entry of the observation spec (or,
            applied to data without an env, of the first tensordict it sees).
        out_keys: where the embeddings go (default: in place of the tasks).
        encoder: a frozen encoder (default: the shipped default for the tasks' alphabet,
            :meth:`RadEncoder.pretrained`, chosen once the alphabet is known).
        cache: an :class:`EmbeddingCache` to share (overrides ``encoder``).

    The observation spec is updated (``Unbounded float32 [*batch, *lead, encoder_dim]``) and
    the transform runs on ``reset`` as well as on ``step``; :meth:`forward` applies it to
    stored data (replay buffers).

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from rad_envs.torchrl.bisim import BisimTorchEnv
        >>> env = TransformedEnv(BisimTorchEnv(4, seed=0), RadEmbedding())
        >>> env.reset()["left"].shape
        torch.Size([4, 32])
    """

    def __init__(
        self,
        in_keys: Sequence[Any] | None = None,
        out_keys: Sequence[Any] | None = None,
        encoder: RadEncoder | None = None,
        cache: EmbeddingCache | None = None,
    ) -> None:
        self._auto_keys = in_keys is None
        if self._auto_keys and out_keys is not None:
            raise ValueError("out_keys: give in_keys too (the default in_keys are found later)")
        in_keys = [] if in_keys is None else list(in_keys)
        out_keys = list(in_keys) if out_keys is None else list(out_keys)
        if len(out_keys) != len(in_keys):
            raise ValueError(f"out_keys: expected {len(in_keys)} keys, got {len(out_keys)}")
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        if cache is None and encoder is not None:
            cache = EmbeddingCache(encoder)
        self._cache = cache  # None: the alphabet's default, loaded once the tasks are seen

    @property
    def cache(self) -> EmbeddingCache:
        """The embedding cache (the alphabet's default encoder unless one was given)."""
        if self._cache is None:
            raise RuntimeError(
                "cache: the default encoder is chosen from the tasks' alphabet, which this "
                "transform has not seen yet (attach it to an env or call it on data first)"
            )
        return self._cache

    @property
    def hit_rate(self) -> float:
        """The cache's hit rate."""
        return self.cache.hit_rate

    def _resolve(self, tasks: Any) -> None:
        """Finds the task entries (if not given) and the default encoder for their alphabet.

        ``tasks`` is an observation spec or a tensordict: both map keys to sub-entries.
        """
        if self._auto_keys and not self.in_keys:
            found = _find_task_keys(tasks)
            if not found:
                raise KeyError(f"{type(self).__name__}: no task entry found in {tasks}")
            self.in_keys = found
            self.out_keys = list(found)
        if self._cache is None and self.in_keys:
            sizes = sorted({int(tasks[k]["transitions"].shape[-1]) for k in self.in_keys})
            if len(sizes) != 1:
                raise ValueError(f"in_keys: the task entries have different alphabets {sizes}")
            self._cache = EmbeddingCache(n_tokens=sizes[0])

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self._cache is None or not self.in_keys:
            self._resolve(next_tensordict)
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            task = next_tensordict.get(in_key, None)
            if task is None:
                if not self.missing_tolerance:
                    raise KeyError(f"{self}: {in_key!r} not found in {next_tensordict}")
                continue
            if not isinstance(task, TensorDictBase):
                raise TypeError(f"{in_key}: expected a task sub-tensordict, got {type(task)}")
            z = self.cache(task).to(next_tensordict.device or "cpu")
            del next_tensordict[in_key]
            next_tensordict.set(out_key, z)
        return next_tensordict

    forward = _call

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """Swaps each task spec for the spec of its embedding."""
        if self._cache is None or not self.in_keys:
            self._resolve(observation_spec)
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            task = observation_spec[in_key]
            t = task["transitions"]
            if t.dtype != torch.uint8:
                raise TypeError(f"transitions: expected dtype uint8, got {t.dtype}")
            if t.shape[-1] != self.cache.n_tokens:
                raise ValueError(
                    f"transitions: the DFAs have {t.shape[-1]} tokens, the encoder was built "
                    f"for {self.cache.n_tokens}"
                )
            shape = (*t.shape[:-2], self.cache.dim)
            del observation_spec[in_key]
            observation_spec[out_key] = Unbounded(
                shape=shape, dtype=torch.float32, device=observation_spec.device
            )
        return observation_spec


def _find_task_keys(tasks: Any, prefix: tuple = ()) -> list:
    """The keys (nested as tuples) of every task entry of a spec or tensordict, in order."""
    found: list = []
    for k in list(tasks.keys()):
        sub = tasks[k]
        if not hasattr(sub, "keys"):
            continue
        keys = set(sub.keys())
        key = (*prefix, k)
        if set(TASK_KEYS) <= keys:
            found.append(key[0] if len(key) == 1 else key)
        else:
            found.extend(_find_task_keys(sub, key))
    return found
