"""Gymnasium environments of rad_envs (single envs and native vector envs)."""

from rad_envs.envs._adapter import EngineEnv, EngineVectorEnv
from rad_envs.envs.bisim import BisimEnv, BisimVectorEnv
from rad_envs.envs.letter import LetterEnv
from rad_envs.envs.letter_vector import LetterVectorEnv
from rad_envs.envs.token import TokenEnv, TokenVectorEnv

__all__ = [
    "BisimEnv",
    "BisimVectorEnv",
    "EngineEnv",
    "EngineVectorEnv",
    "LetterEnv",
    "LetterVectorEnv",
    "TokenEnv",
    "TokenVectorEnv",
]
