"""Gymnasium environments of rad_envs (single envs and native vector envs)."""

from rad_envs.envs.letter import LetterEnv
from rad_envs.envs.letter_vector import LetterVectorEnv

__all__ = ["LetterEnv", "LetterVectorEnv"]
