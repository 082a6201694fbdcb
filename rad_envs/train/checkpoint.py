"""Checkpoints of a training run: everything the next update depends on, so that a run stopped
and resumed ends bit-identical to one run straight through.

A checkpoint (:data:`FILE` in a run's directory, replaced atomically) holds the trainer's kind
and config, the networks' and the optimiser's state, every random stream (torch, numpy,
Python's), the env (its Rust engine, which pickles bit-identically with its task samplers'
streams, and the torchrl adapter's pending state), the observation carried over to the next
batch, the frames, the evaluation schedule, the timings and the curve so far.
"""  # noqa: D205

from __future__ import annotations

import os
import pickle
import random
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

#: The checkpoint's file name in a run's directory.
FILE = "checkpoint.pt"
#: Attributes of the torchrl env adapters that make up an env's state (engine and pending
#: resets); everything else is rebuilt from the config.
ENV_STATE = ("engine", "_engine", "_pending", "_after_reset", "_pending_seed")
#: Config fields a resumed run may change: the budget only (the schedule depends on nothing
#: else that is not saved).
RESUMABLE_CHANGES = ("total_frames",)


def rng_state() -> dict[str, Any]:
    """Every global random stream a trainer draws from."""
    state = {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "python": random.getstate(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Restores what :func:`rng_state` saved."""
    torch.set_rng_state(state["torch"])
    if "cuda" in state:
        torch.cuda.set_rng_state_all(state["cuda"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def _base(env: Any) -> Any:
    return getattr(env, "base_env", env)


def env_state(env: Any) -> bytes:
    """The state of a rad_envs torchrl env (transformed or not) as bytes."""
    base = _base(env)
    return pickle.dumps({k: base.__dict__[k] for k in ENV_STATE if k in base.__dict__})


def set_env_state(env: Any, blob: bytes) -> None:
    """Puts the state :func:`env_state` saved into ``env`` (built from the same config)."""
    base = _base(env)
    for k, v in pickle.loads(blob).items():  # noqa: S301 - our own file
        setattr(base, k, v)


def path_in(directory: str | os.PathLike) -> Path:
    """The checkpoint file of a run directory."""
    return Path(directory) / FILE


def save(directory: str | os.PathLike, state: dict[str, Any]) -> Path:
    """Writes ``state`` to the directory's checkpoint (a crash leaves the last one intact)."""
    path = path_in(directory)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)
    return path


def load(directory: str | os.PathLike, kind: str, config: Any) -> dict[str, Any] | None:
    """The directory's checkpoint for a ``kind`` run of ``config``, or None if it has none.

    Raises:
        ValueError: the checkpoint is another trainer's, or of a config that differs in
            anything but the budget.
    """
    path = path_in(directory)
    if not path.is_file():
        return None
    state = torch.load(path, weights_only=False, map_location="cpu")
    if state.get("kind") != kind:
        raise ValueError(f"resume: {path} is a {state.get('kind')!r} checkpoint, not {kind!r}")
    ours = asdict(config)
    theirs = state["config"]
    differ = sorted(
        k
        for k in set(ours) | set(theirs)
        if k not in RESUMABLE_CHANGES and _differ(ours, theirs, k)
    )
    if differ:
        raise ValueError(f"resume: {path} is of a run whose config differs in {differ}")
    return state


def saved_curve(directory: str | os.PathLike) -> list[dict[str, Any]]:
    """The curve (rows so far) of the directory's checkpoint; empty if it has none."""
    path = path_in(directory)
    if not path.is_file():
        return []
    return torch.load(path, weights_only=False, map_location="cpu")["progress"]["curve"]


def _differ(a: dict[str, Any], b: dict[str, Any], k: str) -> bool:
    x, y = a.get(k), b.get(k)
    if isinstance(x, list | tuple) and isinstance(y, list | tuple):
        return list(x) != list(y)
    return x != y


@dataclass
class Progress:
    """Where a run stands between two updates (what a checkpoint saves besides the state)."""

    update: int = 0
    """Updates done."""
    frames: int = 0
    """Frames collected."""
    next_eval: int = 0
    """Frames at which the next evaluation is due."""
    seconds: float = 0.0
    """Wall clock of the run so far."""
    curve: list[dict[str, Any]] = field(default_factory=list)
    """The rows so far."""
    profile: dict[str, float] = field(default_factory=dict)
    """Seconds per phase so far."""


def snapshot(
    kind: str,
    config: Any,
    progress: Progress,
    network: torch.nn.Module,
    optim: torch.optim.Optimizer,
    env: Any,
    carry: Any,
) -> dict[str, Any]:
    """A checkpoint's content: a ``kind`` run of ``config`` at ``progress``, its networks,
    optimiser, env, the observation ``carry`` of its rollout and the random streams now.
    """  # noqa: D205
    return {
        "kind": kind,
        "config": asdict(config),
        "progress": asdict(progress),
        "network": network.state_dict(),
        "optim": optim.state_dict(),
        "rng": rng_state(),
        "env": env_state(env),
        "carry": carry,
    }


def restore(
    saved: dict[str, Any], network: torch.nn.Module, optim: torch.optim.Optimizer, env: Any
) -> tuple[Progress, Any]:
    """Loads a :func:`snapshot` into a run built from the same config; returns its progress
    and the rollout's carry. The random streams are restored last: call it after building
    everything that draws from them.
    """  # noqa: D205
    network.load_state_dict(saved["network"])
    optim.load_state_dict(saved["optim"])
    set_env_state(env, saved["env"])
    set_rng_state(saved["rng"])
    return Progress(**saved["progress"]), saved["carry"]


class Schedule:
    """When a run writes checkpoints: every ``every`` frames and at the end (``every`` 0 or no
    ``directory``: never).
    """  # noqa: D205

    def __init__(self, directory: str | os.PathLike | None, every: int, frames: int = 0) -> None:
        if isinstance(every, bool) or not isinstance(every, int) or every < 0:
            raise ValueError(f"checkpoint_every: must be an int >= 0, got {every!r}")
        self.directory = None if directory is None or every == 0 else Path(directory)
        self.every = every
        self.last = frames

    def due(self, frames: int, final: bool) -> bool:
        """Whether a checkpoint is due after an update that reached ``frames``."""
        if self.directory is None:
            return False
        return final or frames - self.last >= self.every

    def write(self, frames: int, state: dict[str, Any]) -> None:
        """Writes the checkpoint and restarts the count."""
        assert self.directory is not None
        save(self.directory, state)
        self.last = frames


__all__ = [
    "ENV_STATE",
    "FILE",
    "Progress",
    "Schedule",
    "env_state",
    "load",
    "path_in",
    "restore",
    "rng_state",
    "save",
    "saved_curve",
    "set_env_state",
    "set_rng_state",
    "snapshot",
]
