"""The config base every trainer shares: budget, batch, optimiser, PPO loss, episodes, seeding.

Each trainer's config (:class:`~rad_envs.train.letter.LetterPPOConfig`,
:class:`~rad_envs.train.buttons_rooms.ButtonsRoomsPPOConfig`,
:class:`~rad_envs.train.pretrain.PretrainConfig`) extends :class:`PPOConfig` with its env's and
network's fields and its own defaults; ``rad-envs train``/``pretrain`` build their options from
these dataclasses (one option per field, named like it, with its docstring as help).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import tyro

#: ``total_frames`` on the command line: ``--total-frames``, ``--frames`` or ``--steps``.
Frames = Annotated[int, tyro.conf.arg(aliases=("--frames", "--steps"))]


@dataclass
class PPOConfig:
    """The fields every PPO run of rad_envs has (defaults: the LetterWorld trainer's)."""

    total_frames: Frames = 1_000_000
    """Env steps to train for (one step of one env of the batch)."""
    num_envs: int = 16
    """Envs stepped together (the batch)."""
    steps_per_env: int = 128
    """Steps of each env per PPO update."""
    epochs: int = 4
    """Passes over each batch."""
    lr: float = 3e-4
    """Adam step size."""
    adam_eps: float = 1e-8
    """Adam epsilon."""
    gamma: float = 0.94
    """Discount."""
    gae_lambda: float = 0.95
    """GAE lambda (0: one-step advantages)."""
    clip_epsilon: float = 0.2
    """PPO ratio clip."""
    value_coef: float = 0.5
    """Weight of the value loss."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus."""
    max_grad_norm: float = 0.5
    """Gradient norm clip."""
    max_episode_steps: int = 75
    """Time limit of an episode."""
    seed: int = 0
    """Seeds torch, the envs and the tasks: same seed, same run."""
    threads: int = 1
    """torch threads."""

    @property
    def frames_per_batch(self) -> int:
        """Env steps per PPO update (``num_envs × steps_per_env``)."""
        return self.num_envs * self.steps_per_env

    @property
    def updates(self) -> int:
        """Number of PPO updates (the budget rounded down to whole batches, at least one)."""
        return max(1, self.total_frames // self.frames_per_batch)

    def validate(self) -> None:
        """Raises ``ValueError`` naming the first bad shared field."""
        for name in (
            "total_frames",
            "num_envs",
            "steps_per_env",
            "epochs",
            "max_episode_steps",
            "threads",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: must be a positive int, got {v!r}")
        if not 0 <= self.gamma <= 1 or not 0 <= self.gae_lambda <= 1:
            raise ValueError("gamma, gae_lambda: must lie in [0, 1]")
        for name in ("lr", "adam_eps", "clip_epsilon", "max_grad_norm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be positive, got {getattr(self, name)!r}")
        for name in ("value_coef", "entropy_coef"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)!r}")
        if self.seed < 0:
            raise ValueError(f"seed: must be >= 0, got {self.seed}")


__all__ = ["Frames", "PPOConfig"]
