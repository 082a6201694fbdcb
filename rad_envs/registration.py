"""Registers the rad_envs environments with Gymnasium (called when rad_envs is imported)."""

from __future__ import annotations


def register_envs() -> None:
    """Registers every rad_envs id with Gymnasium; idempotent."""
    import gymnasium as gym  # noqa: F401  (used by the registrations below)
