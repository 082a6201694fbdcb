"""Renders the pictures of the environment pages into ``docs/_static/`` (``make docs`` runs it).

Each picture is the env's own ``rgb_array`` render after a seeded reset and a few seeded random
steps, so the pages always show what the installed code draws. The bisimulation game's ``ansi``
render is written as text too and included verbatim.

Run: ``python docs/make_figures.py [OUT_DIR]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

# Render the tree this file lives in, not whatever rad_envs is installed.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import gymnasium as gym  # noqa: E402
import matplotlib  # noqa: E402
import numpy as np  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import rad_envs  # noqa: E402, F401  (registers the ids)
from rad_envs.pettingzoo import buttons_rooms_v0  # noqa: E402

STEPS = 3
MIN_WIDTH = 320  # pixels; small renders are enlarged by whole factors (nearest neighbour)


def _gym_frame(env_id: str, steps: int = STEPS):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(steps):
        env.step(env.action_space.sample())
    return env.render()


def _buttons_frame(layout: str):
    world = buttons_rooms_v0.parallel_env(layout=layout, render_mode="rgb_array")
    world.reset(seed=0)
    return world.render()


def main(out: Path) -> None:
    """Writes every picture and text render to ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    frames = {
        "letterworld.png": _gym_frame("RadLetter-v0"),
        "token.png": _gym_frame("RadToken-v0"),
        "bisim.png": _gym_frame("RadBisim-v0", steps=0),
    }
    for layout in ("2buttons_2agents", "2rooms_2agents", "4buttons_4agents", "4rooms_4agents"):
        frames[f"{layout}.png"] = _buttons_frame(layout)
    for name, frame in frames.items():
        factor = max(1, -(-MIN_WIDTH // frame.shape[1]))
        plt.imsave(out / name, np.repeat(np.repeat(frame, factor, axis=0), factor, axis=1))

    # A game may end within a few random tokens: both renders show the start of one.
    game = gym.make("RadBisim-v0", render_mode="ansi")
    game.reset(seed=0)
    (out / "bisim.txt").write_text(game.render())


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "_static")
