"""Observing ``Ψ(task)`` instead of the DFA, in torchrl: the RAD embedding as a ``Transform``.

:class:`RadEmbedding` replaces task sub-tensordicts (``"task"`` in the grid envs, ``"left"`` and
``"right"`` in the bisimulation game, ``("agents", "task")`` in buttons-and-rooms) with
``float32 [..., encoder_dim]`` embeddings, updating the specs and running on reset too. The
embeddings come from :class:`rad_envs.embedding.EmbeddingCache`, the cache the Gymnasium
wrappers (:mod:`rad_envs.embedding`) use: one cache shared by both gives identical embeddings.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import EnvBase
from torchrl.envs.transforms import Transform

from rad_envs.embedding import TASK_KEYS, Embedder, EmbeddingCache


class RadEmbedding(Transform):
    """torchrl transform replacing task sub-tensordicts with their RAD embeddings.

    Args:
        in_keys: task entries (each a sub-tensordict with ``transitions``/``accepting``/
            ``n_states``, and ``n_conjuncts`` for a conjunction task), e.g. ``["task"]``,
            ``["left", "right"]`` or ``[("agents", "task")]``; default: every task entry of the
            observation spec (or, applied to data without an env, of the first tensordict it
            sees).
        out_keys: where the embeddings go (default: in place of the tasks).
        encoder: a frozen encoder (default: the shipped default for the tasks' alphabet,
            :meth:`rad_envs.embedding.Encoder.pretrained`, chosen once the alphabet is
            known); a torch ``RadEncoder`` works too.
        cache: an :class:`EmbeddingCache` to share (overrides ``encoder``).

    A conjunction entry of more than one conjunct needs an encoder with an AND node: without
    one, the spec transform (when the transform is attached to an env) raises ``ValueError``.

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
        encoder: Embedder | None = None,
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
            z = torch.from_numpy(self.cache(task)).to(next_tensordict.device or "cpu")
            del next_tensordict[in_key]
            next_tensordict.set(out_key, z)
        return next_tensordict

    forward = _call

    def set_container(self, container: Transform | EnvBase) -> None:
        """Attaches the transform, and checks the env's task entries now, not at the first
        step (a conjunction entry needs an AND-node encoder: ``transform_observation_spec``).
        """  # noqa: D205
        super().set_container(container)
        parent = self.parent
        if parent is not None:
            self.transform_observation_spec(parent.observation_spec.clone())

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
            rows = 2  # [S, K] per DFA; a conjunction has [C, S, K]
            if "n_conjuncts" in task.keys():
                rows = 3
                self.cache.check_conjuncts(int(t.shape[-3]), in_key)
            shape = (*t.shape[:-rows], self.cache.dim)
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
