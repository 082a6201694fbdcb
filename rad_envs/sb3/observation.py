"""Flat observations for Stable-Baselines3: one level of 1-D ``Box`` entries.

SB3 accepts ``Dict`` observations of ``Box`` entries but no nested ``Dict`` (its env checker
warns, and its policies fail), and it treats a 3-D ``Box`` as an image for its CNNs (which need
``uint8`` in ``0..255`` and at least 36×36 pixels). rad_envs observations nest the task DFA
(``{"grid", "task": {"transitions", "accepting", "n_states"}}``), so both faces of this
package observe their flat form:

- every ``Box`` leaf becomes a 1-D entry (C-order reshape, a view of the env's array), named
  by its path joined with ``_``: ``grid``, ``task_transitions``, ``task_accepting``,
  ``task_n_states`` (shape ``(1,)``) for LetterWorld and ``RadToken-v0``;
  ``left_transitions``, …, ``right_n_states`` for ``RadBisim-v0``; a conjunction task (a
  compositional sampler) adds ``task_n_conjuncts`` (shape ``(1,)``), its other entries holding
  its ``C`` padded conjuncts;
- with ``embedding=True``, each task entry is first replaced by its RAD embedding ``Ψ(task)``,
  ``float32 [dim]`` under its own name (``task``, or ``left`` and ``right``); a conjunction of
  several conjuncts needs an encoder with an AND node (a ``ValueError`` when wrapping, else).

:class:`FlatObservation` is the Gymnasium wrapper for one env (for SB3's ``DummyVecEnv`` and
``SubprocVecEnv``); :class:`rad_envs.sb3.RadVecEnv` observes exactly the same arrays.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

#: The entries of a task observation (:func:`rad_envs.spaces.task_space`).
TASK_KEYS = frozenset({"transitions", "accepting", "n_states"})
#: The entries of a conjunction task observation (:func:`rad_envs.spaces.conjunction_space`).
CONJUNCTION_KEYS = TASK_KEYS | {"n_conjuncts"}


def embedding_module() -> Any:
    """:mod:`rad_envs.embedding` (the ``embedding`` extra: numpy and safetensors, no torch).

    Only ``EmbeddingCache(n_tokens=K)`` and its ``n_tokens``, ``dim``, ``bound``,
    ``check_conjuncts`` and ``__call__`` (task arrays to ``float32 [*lead, dim]``) are used.
    """
    from rad_envs import embedding

    return embedding


def is_task_space(space: spaces.Space) -> bool:
    """Whether ``space`` is a task observation (a ``Dict`` of exactly :data:`TASK_KEYS`, or of
    :data:`CONJUNCTION_KEYS` for a conjunction task).
    """  # noqa: D205
    return isinstance(space, spaces.Dict) and set(space.spaces) in (TASK_KEYS, CONJUNCTION_KEYS)


class FlatLayout:
    """How a (possibly nested) ``Dict`` observation maps to flat 1-D entries.

    Built once from the space; :meth:`flatten` then only reshapes (views of C-contiguous
    arrays, no copy) and, with ``cache``, embeds the task entries in one batched lookup each.

    Args:
        space: One env's observation space (a ``Dict``; nested ``Dict`` entries are joined).
        cache: An ``EmbeddingCache``: task entries become ``float32 [dim]`` embeddings
            (None: they are flattened like any other entry).

    Raises:
        TypeError: For a space that is not a ``Dict`` of ``Dict`` and ``Box`` entries.
        ValueError: For two entries whose joined names collide.
    """

    def __init__(self, space: spaces.Space, cache: Any = None) -> None:
        if not isinstance(space, spaces.Dict):
            raise TypeError(f"observation_space: expected a gymnasium Dict, got {space}")
        self.cache = cache
        # (name, path, is_task): is_task entries are embedded, the others reshaped.
        self.entries: list[tuple[str, tuple[str, ...], bool]] = []
        out: dict[str, spaces.Box] = {}

        def visit(sub: spaces.Space, path: tuple[str, ...]) -> None:
            name = "_".join(path)
            if cache is not None and is_task_space(sub):
                self._add(out, name, path, True, _embedded_space(sub, cache))
            elif isinstance(sub, spaces.Dict):
                for key, child in sub.spaces.items():
                    visit(child, (*path, key))
            elif isinstance(sub, spaces.Box):
                shape = (max(int(np.prod(sub.shape)), 1),)
                box = spaces.Box(sub.low.reshape(shape), sub.high.reshape(shape), dtype=sub.dtype)
                self._add(out, name, path, False, box)
            else:
                raise TypeError(f"observation_space: {name!r} is {sub}, expected a Box or a Dict")

        for key, sub in space.spaces.items():
            visit(sub, (key,))
        self.observation_space = spaces.Dict(out)

    def _add(
        self,
        out: dict[str, spaces.Box],
        name: str,
        path: tuple[str, ...],
        is_task: bool,
        box: spaces.Box,
    ) -> None:
        if name in out:
            raise ValueError(f"observation_space: two entries flatten to the name {name!r}")
        out[name] = box
        self.entries.append((name, path, is_task))

    def flatten(self, obs: Any, lead: tuple[int, ...] = ()) -> dict[str, np.ndarray]:
        """The flat observation of ``obs`` (leading shape ``lead``: ``(N,)`` for a batch)."""
        flat = {}
        for name, path, is_task in self.entries:
            value = obs
            for key in path:
                value = value[key]
            if is_task:
                # np.asarray: the cache may give a CPU torch tensor or a numpy array.
                flat[name] = np.asarray(self.cache(value)).reshape(*lead, -1)
            else:
                flat[name] = np.asarray(value).reshape(*lead, -1)
        return flat


def _embedded_space(task: spaces.Dict, cache: Any) -> spaces.Box:
    n_tokens = int(task.spaces["transitions"].shape[-1])
    if n_tokens != cache.n_tokens:
        raise ValueError(
            f"cache: the tasks have {n_tokens} tokens, the encoder was built for {cache.n_tokens}"
        )
    if "n_conjuncts" in task.spaces:  # several conjuncts need an AND-node encoder
        cache.check_conjuncts(int(task.spaces["transitions"].shape[-3]))
    return spaces.Box(-cache.bound, cache.bound, dtype=np.float32)


def default_cache(space: spaces.Space) -> Any:
    """An ``EmbeddingCache`` of the shipped encoder for the alphabet of ``space``'s tasks."""
    tasks: list[spaces.Dict] = []

    def visit(sub: spaces.Space) -> None:
        if is_task_space(sub):
            tasks.append(sub)
        elif isinstance(sub, spaces.Dict):
            for child in sub.spaces.values():
                visit(child)

    visit(space)
    sizes = sorted({int(t.spaces["transitions"].shape[-1]) for t in tasks})
    if len(sizes) != 1:
        raise ValueError(
            f"observation_space: expected task entries of one alphabet, found sizes {sizes}"
        )
    return embedding_module().EmbeddingCache(n_tokens=sizes[0])


class FlatObservation(gymnasium.ObservationWrapper):
    """A Gymnasium env whose ``Dict`` observation is flattened for SB3 (see the module docs).

    Args:
        env: A rad_envs env (``gym.make("RadLetter-v0")``), or any env with a ``Dict``
            observation of ``Box`` and ``Dict`` entries.
        embedding: Replace each task by its RAD embedding (needs the ``embedding`` extra).
        cache: The ``EmbeddingCache`` to embed with (default: the shipped encoder for the
            env's alphabet); share one between envs and with :class:`~rad_envs.sb3.RadVecEnv`.

    Examples:
        >>> import gymnasium as gym
        >>> env = FlatObservation(gym.make("RadLetter-v0"))
        >>> {k: s.shape for k, s in env.observation_space.items()}
        {'grid': (637,), 'task_accepting': (10,), 'task_n_states': (1,), 'task_transitions': (120,)}
    """

    def __init__(self, env: gymnasium.Env, embedding: bool = False, cache: Any = None) -> None:
        super().__init__(env)
        if embedding and cache is None:
            cache = default_cache(env.observation_space)
        self.layout = FlatLayout(env.observation_space, cache if embedding else None)
        self.observation_space = self.layout.observation_space

    def observation(self, observation: Any) -> dict[str, np.ndarray]:
        """The flat observation."""
        return self.layout.flatten(observation)
