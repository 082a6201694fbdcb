"""Recording wrappers: Gymnasium (single and vector envs) and PettingZoo (parallel envs).

Each wrapper passes everything through unchanged and hands what it sees to a
:class:`~rad_envs.rerun.Recording`. The file is complete when the wrapper (or the recording) is
closed.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorWrapper

from rad_envs.rerun.adapters import Adapter, adapter_for
from rad_envs.rerun.log import Recording

try:  # the PettingZoo wrapper's base; the Gymnasium wrappers work without pettingzoo
    from pettingzoo.utils.wrappers import BaseParallelWrapper as _ParallelBase
except ImportError:  # pragma: no cover - depends on the environment
    _ParallelBase = object


def _recording(path, recording, adapter, kwargs) -> tuple[Recording, bool]:
    """The recording to write to and whether the wrapper owns (and closes) it."""
    if recording is not None:
        if path is not None or kwargs:
            raise ValueError("recording: pass either a Recording or a path (and its options)")
        return recording, False
    if path is None and "stream" not in kwargs:
        raise ValueError("path: give the .rrd file to write (or recording=... or stream=...)")
    return Recording(path, adapter, **kwargs), True


def _note(seed: Any) -> str:
    return "" if seed is None else f"seed {seed}"


class RerunRecorder(gym.Wrapper):
    """Records every episode of a single Gymnasium env (``RadLetter-v0``, ``RadToken-v0``,
    ``RadBisim-v0``) to an ``.rrd`` file.

    Each ``reset`` starts an episode, each ``step`` adds one; an episode ends when the env
    reports ``terminated`` or ``truncated``. Call ``close()`` to complete the file.

    Args:
        env: The env (wrappers such as ``gym.make``'s are fine).
        path: The ``.rrd`` file (its directory must exist). Or ``recording``.
        recording: A :class:`~rad_envs.rerun.Recording` to write to (several envs can share
            one); the wrapper's ``close`` does not close it.
        adapter: How to draw the env (default: :func:`~rad_envs.rerun.adapter_for`).
        **options: Options of :class:`~rad_envs.rerun.Recording` (``max_episodes``,
            ``application_id``, ``recording_id``, ``stream``, ``description``, ``blueprint``).

    Examples:
        >>> import gymnasium as gym, rad_envs
        >>> from rad_envs.rerun import RerunRecorder
        >>> env = RerunRecorder(gym.make("RadLetter-v0"), "letter.rrd")  # doctest: +SKIP
    """  # noqa: D205

    def __init__(
        self,
        env: gym.Env,
        path: str | os.PathLike | None = None,
        *,
        recording: Recording | None = None,
        adapter: Adapter | None = None,
        **options: Any,
    ) -> None:
        super().__init__(env)
        self.adapter = adapter or adapter_for(env)
        self.recording, self._owns = _recording(path, recording, self.adapter, options)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Resets the env and starts an episode of the recording."""
        obs, info = self.env.reset(seed=seed, options=options)
        self.recording.begin(lambda: self.adapter.start(obs, info), _note(seed))
        return obs, info

    def step(self, action: Any):
        """Steps the env and records the step."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.recording.recording:
            frame = self.adapter.step(action, obs, reward, terminated, truncated, info)
            self.recording.step(frame, terminated, truncated)
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        """Closes the env and completes the recording's file (if the wrapper made it)."""
        try:
            if self._owns:
                self.recording.close()
        finally:
            super().close()


class _Row(Mapping):
    """Row ``i`` of a (nested dict of) batched arrays, cut only where an adapter looks."""

    __slots__ = ("_tree", "_i")

    def __init__(self, tree: Mapping, i: int) -> None:
        self._tree, self._i = tree, i

    def __getitem__(self, key: str) -> Any:
        v = self._tree[key]
        return _Row(v, self._i) if isinstance(v, Mapping) else v[self._i, ...]

    def __iter__(self):
        return iter(self._tree)

    def __len__(self) -> int:
        return len(self._tree)


class _InfoRow(Mapping):
    """Env ``i``'s info from Gymnasium's vector convention (``key`` with the mask ``_key``)."""

    __slots__ = ("_infos", "_i")

    def __init__(self, infos: Mapping, i: int) -> None:
        self._infos, self._i = infos, i

    def get(self, key: str, default: Any = None) -> Any:
        """The value of ``key`` for env ``i``, or ``default`` where its mask is False."""
        infos = self._infos
        if key.startswith("_") or key not in infos:
            return default
        mask = infos.get("_" + key)
        if mask is not None and not mask[self._i]:
            return default
        v = infos[key]
        return _InfoRow(v, self._i) if isinstance(v, Mapping) else v[self._i]

    def __getitem__(self, key: str) -> Any:
        missing = object()
        v = self.get(key, missing)
        if v is missing:
            raise KeyError(key)
        return v

    def __contains__(self, key: object) -> bool:
        return isinstance(key, str) and self.get(key, _MISSING) is not _MISSING

    def __iter__(self):
        return (k for k in self._infos if k in self)

    def __len__(self) -> int:
        return sum(1 for _ in self)


_MISSING = object()


def _row(tree: Any, i: int) -> Any:
    return _Row(tree, i) if isinstance(tree, Mapping) else tree[i, ...]


def _info_row(infos: Mapping, i: int) -> Mapping:
    return _InfoRow(infos, i)


class RerunVectorRecorder(VectorWrapper):
    """Records env ``index`` of a Gymnasium vector env (``LetterVectorEnv``,
    ``BisimVectorEnv``) while the whole batch trains on.

    All three autoreset modes are followed: in ``NEXT_STEP`` the step after an episode's end
    starts the next episode; in ``SAME_STEP`` the final step is read from ``infos["final_obs"]``
    / ``infos["final_info"]`` and the next episode starts in the same step; in ``DISABLED`` a
    ``reset`` whose ``reset_mask`` selects the env starts it. The other envs of the batch cost
    nothing; the recorded one costs the figures in ``benchmarks/README.md``.

    Args:
        env: The vector env (must be a rad_envs one, possibly wrapped).
        path: The ``.rrd`` file. Or ``recording``.
        index: Which env of the batch to record.
        recording: A :class:`~rad_envs.rerun.Recording` to write to instead.
        adapter: How to draw the env (default: :func:`~rad_envs.rerun.adapter_for`).
        **options: Options of :class:`~rad_envs.rerun.Recording` (``max_episodes`` bounds
            the file in a long run).
    """  # noqa: D205

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        path: str | os.PathLike | None = None,
        *,
        index: int = 0,
        recording: Recording | None = None,
        adapter: Adapter | None = None,
        **options: Any,
    ) -> None:
        super().__init__(env)
        if isinstance(index, bool) or not 0 <= int(index) < env.num_envs:
            raise ValueError(f"index: expected an env in 0..{env.num_envs - 1}, got {index!r}")
        self.index = int(index)
        self.adapter = adapter or adapter_for(env, self.index)
        self.recording, self._owns = _recording(path, recording, self.adapter, options)
        self.autoreset_mode = getattr(env.unwrapped, "autoreset_mode", AutoresetMode.NEXT_STEP)
        self._ended = False  # the recorded env's episode ended in the last step

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        """Resets the batch; starts an episode when the recorded env is reset."""
        obs, infos = self.env.reset(seed=seed, options=options)
        mask = (options or {}).get("reset_mask")
        if mask is None or bool(mask[self.index]):
            s = seed[self.index] if isinstance(seed, list | tuple) else seed
            i = self.index
            self.recording.begin(
                lambda: self.adapter.start(_row(obs, i), _info_row(infos, i)), _note(s)
            )
            self._ended = False
        return obs, infos

    def step(self, actions: Any):
        """Steps the batch and records the recorded env's step."""
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        i, rec = self.index, self.recording
        if self._ended and self.autoreset_mode == AutoresetMode.NEXT_STEP:
            # This step reset env i instead of moving it.
            self._ended = False
            rec.begin(lambda: self.adapter.start(_row(obs, i), _info_row(infos, i)))
            return obs, rewards, terminations, truncations, infos
        term, trunc = bool(terminations[i]), bool(truncations[i])
        action = actions[i] if isinstance(actions, np.ndarray) else np.asarray(actions)[i]
        if rec.recording:
            if (term or trunc) and self.autoreset_mode == AutoresetMode.SAME_STEP:
                final_obs = infos["final_obs"][i]
                final_info = _info_row(infos["final_info"], i)
                frame = self.adapter.step(
                    action, final_obs, rewards[i], term, trunc, final_info, final=True
                )
            else:
                frame = self.adapter.step(
                    action, _row(obs, i), rewards[i], term, trunc, _info_row(infos, i)
                )
            rec.step(frame, term, trunc)
        if term or trunc:
            self._ended = True
            if self.autoreset_mode == AutoresetMode.SAME_STEP:
                self._ended = False
                rec.begin(lambda: self.adapter.start(_row(obs, i), {}))
        return obs, rewards, terminations, truncations, infos

    def close(self, **kwargs: Any) -> None:
        """Closes the env and completes the recording's file (if the wrapper made it)."""
        try:
            if self._owns:
                self.recording.close()
        finally:
            self.env.close(**kwargs)


class RerunParallelRecorder(_ParallelBase):
    """Records every episode of a PettingZoo parallel env (buttons-and-rooms), all agents.

    A ``pettingzoo.utils.BaseParallelWrapper``: ``reset`` starts an episode, ``step`` adds
    one, and the episode ends when no agent is left. Each agent has its point, path, label,
    reward and task graph (``task/agent_0``, ...). Call ``close()`` to complete the file.

    Args:
        env: The parallel env.
        path: The ``.rrd`` file. Or ``recording``.
        recording: A :class:`~rad_envs.rerun.Recording` to write to instead.
        adapter: How to draw the env (default: :func:`~rad_envs.rerun.adapter_for`).
        **options: Options of :class:`~rad_envs.rerun.Recording`.

    Raises:
        ImportError: Without pettingzoo.
    """

    def __init__(
        self,
        env: Any,
        path: str | os.PathLike | None = None,
        *,
        recording: Recording | None = None,
        adapter: Adapter | None = None,
        **options: Any,
    ) -> None:
        if _ParallelBase is object:  # pragma: no cover - depends on the environment
            raise ImportError(
                "RerunParallelRecorder needs pettingzoo: pip install 'rad_envs[pettingzoo]'"
            )
        super().__init__(env)
        self.adapter = adapter or adapter_for(env)
        self.recording, self._owns = _recording(path, recording, self.adapter, options)

    @property
    def agents(self) -> list:
        """The live agents of the env."""
        return self.env.agents

    @property
    def possible_agents(self) -> list:
        """Every agent of the env."""
        return self.env.possible_agents

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Resets the env and starts an episode."""
        obs, infos = self.env.reset(seed=seed, options=options)
        self.recording.begin(lambda: self.adapter.start(obs, infos), _note(seed))
        return obs, infos

    def step(self, actions: dict):
        """Steps every agent and records the step; the episode ends when no agent is left."""
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        if self.recording.recording:
            over = not self.env.agents
            term = over and all(terms.values())
            frame = self.adapter.step(actions, obs, rewards, terms, truncs, infos)
            self.recording.step(frame, term, over and not term)
        return obs, rewards, terms, truncs, infos

    def close(self) -> None:
        """Closes the env and completes the recording's file (if the wrapper made it)."""
        try:
            if self._owns:
                self.recording.close()
        finally:
            self.env.close()
