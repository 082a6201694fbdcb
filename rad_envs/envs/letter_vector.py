"""The native Gymnasium vector env of LetterWorld: ``N`` envs stepped in one Rust call."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from rad_envs.engines.letter import LetterEngine
from rad_envs.envs._adapter import EngineVectorEnv


class LetterVectorEnv(EngineVectorEnv):
    """``num_envs`` LetterWorld envs (:class:`~rad_envs.envs.LetterEnv`) in one Rust batch.

    Returned by ``gymnasium.make_vec("RadLetter-v0", num_envs=N)``. Each env follows
    :class:`~rad_envs.envs.LetterEnv` exactly; this class adds batching, autoreset and seeding.

    Autoreset modes, infos and buffers follow :class:`~rad_envs.envs.EngineVectorEnv`; seeding
    follows :class:`~rad_envs.engines.Engine`: ``reset(seed=s)`` gives env ``i`` the random
    stream ``rad_core::rng::stream(s, i)``, and its later episodes keep drawing from it. With the
    default fixed map, the map is a function of ``s`` alone and shared by all envs (as in the
    paper's training runs). ``LetterEnv(env_index=i).reset(seed=s)`` replays env ``i``.

    Args:
        num_envs: Number of envs.
        autoreset_mode: An ``AutoresetMode`` or its value (``"NextStep"``, ...).
        render_mode: ``"rgb_array"`` or ``"ansi"``; ``render()`` returns one frame per env.
        max_episode_steps: The time limit (75, as ``RadLetter-v0``; None: none).
        **options: The other options of :class:`~rad_envs.envs.LetterEnv` (``grid_size``,
            ``n_letters``, ``repeats``, ``fixed_map``, ``sampler``, ``max_states``,
            ``max_conjuncts``).
    """

    metadata = {
        "render_modes": ["rgb_array", "ansi"],
        "render_fps": 4,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        max_episode_steps: int | None = 75,
        **options: Any,
    ) -> None:
        engine = LetterEngine(num_envs, max_episode_steps=max_episode_steps, **options)
        super().__init__(engine, autoreset_mode, render_mode)

    def letter_maps(self) -> np.ndarray:
        """Every env's map: ``int8 [N, G, G]``, the letter on each cell or −1."""
        return self.engine.cells()

    def agent_positions(self) -> np.ndarray:
        """Every agent's cell: ``int64 [N, 2]`` (row, col)."""
        return self.engine.agents()

    def render(self) -> tuple[Any, ...] | None:
        """One frame per env (see :meth:`rad_envs.envs.LetterEnv.render`)."""
        if self.render_mode == "rgb_array":
            return tuple(self.engine.render_rgb(i) for i in range(self.num_envs))
        if self.render_mode == "ansi":
            return tuple(self.engine.render_ansi(i) for i in range(self.num_envs))
        return None
