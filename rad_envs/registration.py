"""Registers the rad_envs environments with Gymnasium (called when rad_envs is imported)."""

from __future__ import annotations


def register_envs() -> None:
    """Registers every rad_envs id with Gymnasium; idempotent."""
    import gymnasium as gym  # noqa: F401  (used by the registrations below)

    if "RadBisim-v0" not in gym.registry:
        gym.register(
            id="RadBisim-v0",
            entry_point="rad_envs.envs.bisim:BisimEnv",
            vector_entry_point="rad_envs.envs.bisim:BisimVectorEnv",
            max_episode_steps=100,
        )
