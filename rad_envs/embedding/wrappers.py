"""Observing ``Ψ(task)`` instead of the DFA, in Gymnasium: the RAD embedding as a wrapper.

- :class:`RadEmbeddingWrapper` (``gymnasium.ObservationWrapper``) and
  :class:`RadEmbeddingVectorWrapper` (``gymnasium.vector.VectorObservationWrapper``);
- :class:`TaskEmbedding`, what both do to one observation space, for other faces (the
  PettingZoo wrappers of :mod:`rad_envs.pettingzoo.embedding`).

Each replaces the task entries of an observation (the ``transitions``/``accepting``/``n_states``
dicts: ``"task"`` in the grid envs, ``"left"`` and ``"right"`` in the bisimulation game; with a
compositional sampler, conjunction entries with ``n_conjuncts`` as well) with a
``float32 [..., encoder_dim]`` embedding. A conjunction entry of more than one conjunct needs an
encoder with an AND node: without one, wrapping raises ``ValueError``. By default every such
entry is replaced and the encoder is the shipped default for the env's alphabet
(:meth:`Encoder.pretrained` with ``n_tokens``); where none is shipped, the error names the
``rad-envs pretrain`` command that trains one. Only numpy, Gymnasium and ``safetensors`` are
needed: the encoder runs in the Rust kernel.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorObservationWrapper
from gymnasium.vector.utils import batch_space

from rad_envs.embedding.cache import Embedder, EmbeddingCache
from rad_envs.embedding.encoder import CONJUNCTION_KEYS, TASK_KEYS


def _is_task_space(space: spaces.Space) -> bool:
    """A DFA task entry or a conjunction one (``n_conjuncts`` as well)."""
    return isinstance(space, spaces.Dict) and set(space.spaces) in (
        set(TASK_KEYS),
        set(CONJUNCTION_KEYS),
    )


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
    space: spaces.Space, keys: list[str] | None, encoder: Embedder | None
) -> EmbeddingCache:
    # Without an encoder, the shipped default for the env's alphabet.
    if encoder is not None:
        return EmbeddingCache(encoder)
    return EmbeddingCache(n_tokens=_space_tokens(space, keys))


def _embedded_space(task: spaces.Dict, cache: EmbeddingCache, key: Any = "task") -> spaces.Box:
    t = task.spaces["transitions"]
    if t.dtype != np.uint8:
        raise TypeError(f"transitions: expected dtype uint8, got {t.dtype}")
    if t.shape[-1] != cache.n_tokens:
        raise ValueError(
            f"transitions: the DFAs have {t.shape[-1]} tokens, the encoder was built for "
            f"{cache.n_tokens}"
        )
    rows = 2  # [S, K] per DFA; a conjunction has [C, S, K]
    if "n_conjuncts" in task.spaces:
        rows = 3
        cache.check_conjuncts(int(t.shape[-3]), key)
    high = np.broadcast_to(cache.bound, (*t.shape[:-rows], cache.dim))
    return spaces.Box(-high, high, dtype=np.float32)


def _transform_space(
    space: spaces.Space, keys: list[str] | None, cache: EmbeddingCache
) -> spaces.Space:
    if keys is None:
        return _embedded_space(space, cache)
    new = dict(space.spaces)
    for k in keys:
        new[k] = _embedded_space(space.spaces[k], cache, k)
    return spaces.Dict(new)


def _transform_obs(obs: Any, keys: list[str] | None, cache: EmbeddingCache) -> Any:
    if keys is None:
        return cache(obs)
    out = dict(obs)
    for k in keys:
        out[k] = cache(obs[k])
    return out


class TaskEmbedding:
    """The task entries of one observation space replaced by their RAD embeddings.

    Args:
        space: the observation space: a task ``Dict`` or a ``Dict`` holding task ``Dict`` s.
        encoder: a frozen encoder (default: the shipped default for the space's alphabet,
            :meth:`Encoder.pretrained`).
        keys: which entries to replace (default: every task entry).
        cache: an :class:`EmbeddingCache` to share (overrides ``encoder``).

    Attributes:
        keys: the replaced entries (``None``: the observation is itself a task).
        cache: the cache that embeds them.
        observation_space: the space of the embedded observations.
    """

    def __init__(
        self,
        space: spaces.Space,
        encoder: Embedder | None = None,
        keys: Sequence[str] | None = None,
        cache: EmbeddingCache | None = None,
    ) -> None:
        self.keys = _task_keys(space, keys)
        self.cache = cache if cache is not None else _default_cache(space, self.keys, encoder)
        self.observation_space = _transform_space(space, self.keys, self.cache)

    def __call__(self, observation: Any) -> Any:
        """The observation (one, or a batch) with each task replaced by its embedding."""
        return _transform_obs(observation, self.keys, self.cache)


class RadEmbeddingWrapper(gymnasium.ObservationWrapper):
    """Replaces the task entries of a Gymnasium env's observation with their RAD embeddings.

    Args:
        env: any env whose observation is a task Dict or a Dict holding task Dicts.
        encoder: a frozen encoder (default: the shipped default for the env's alphabet,
            :meth:`Encoder.pretrained`).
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
        encoder: Embedder | None = None,
        keys: Sequence[str] | None = None,
        cache: EmbeddingCache | None = None,
    ) -> None:
        super().__init__(env)
        self.embedding = TaskEmbedding(env.observation_space, encoder, keys, cache)
        self.keys, self.cache = self.embedding.keys, self.embedding.cache
        self.observation_space = self.embedding.observation_space

    @property
    def hit_rate(self) -> float:
        """The cache's hit rate."""
        return self.cache.hit_rate

    def observation(self, observation: Any) -> Any:
        """The observation with each task replaced by its embedding."""
        return self.embedding(observation)


class RadEmbeddingVectorWrapper(VectorObservationWrapper):
    """The vector-env version of :class:`RadEmbeddingWrapper` (one batched lookup per step).

    Gymnasium only allows it over envs in ``NEXT_STEP`` or ``DISABLED`` autoreset mode (the final
    observations of ``SAME_STEP`` live in ``infos`` and would not be transformed). The wrapper
    exposes ``autoreset_mode`` as an attribute so torchrl's ``GymWrapper`` can read it.
    """

    def __init__(
        self,
        env: gymnasium.vector.VectorEnv,
        encoder: Embedder | None = None,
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
        self.embedding = TaskEmbedding(env.single_observation_space, encoder, keys, cache)
        self.keys, self.cache = self.embedding.keys, self.embedding.cache
        self.single_observation_space = self.embedding.observation_space
        self.observation_space = batch_space(self.single_observation_space, env.num_envs)

    @property
    def hit_rate(self) -> float:
        """The cache's hit rate."""
        return self.cache.hit_rate

    def observations(self, observations: Any) -> Any:
        """The batched observations with each task replaced by its embedding."""
        return self.embedding(observations)
