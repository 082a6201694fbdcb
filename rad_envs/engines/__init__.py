"""Engines: one numpy facade per environment family over the Rust core.

Each engine steps ``N`` envs of its family in one Rust call and is the only code that talks to
``rad_envs._core`` for it; the Gymnasium, PettingZoo, torchrl and rerun adapters consume only
these facades. They share one contract (:class:`Engine`): flat dicts of named outputs, the same
seeding, masked resets, autoreset modes, caller-owned buffers and pickling.
"""

from rad_envs.engines._engine import Engine, entropy_seed
from rad_envs.engines.bisim import BisimEngine
from rad_envs.engines.buttons_rooms import ButtonsRoomsEngine
from rad_envs.engines.letter import LetterEngine

__all__ = ["BisimEngine", "ButtonsRoomsEngine", "Engine", "LetterEngine", "entropy_seed"]
