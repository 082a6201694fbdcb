"""The authors' training settings as presets of the buttons-and-rooms trainer (no torch needed).

``rad-envs train --env RadToken-v0 --preset ac-rl`` and ``--env rad/Buttons2-v0 --preset
acc-marl`` (any buttons-and-rooms layout) start from these values; the command line overrides
them. Every value, and the file of the authors' code it comes from, is in
``docs/semantics.md#the-authors-training-presets``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

#: ACC-MARL (``rad-dfa/acc-marl``): ``acc_marl/config/<layout>.yaml``, ``acc_marl/ppo.py``,
#: ``acc_marl/train_policy.py``. Its value loss is ``VF_COEF · 0.5 · max(clipped, unclipped)``
#: of squared errors, torchrl's is ``value_coef · max(...)``: value_coef 0.25 is the same loss.
ACC_MARL: dict[str, Any] = {
    "total_frames": 10_000_000,
    "num_envs": 64,
    "steps_per_env": 1024,
    "epochs": 8,
    "minibatches": 8,
    "lr": 3e-4,
    "adam_eps": 1e-5,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "clip_epsilon": 0.2,
    "clip_value": True,
    "value_coef": 0.25,
    "entropy_coef": 0.02,
    "max_grad_norm": 0.5,
    "max_episode_steps": 200,
    "shaping": True,
    "binary_reward": True,
    "tasks": "rad",
    "hidden": 256,
    "conv": (16, 32, 64),
    "agent_id": True,
    "task_mlp": True,
}
#: ACC-MARL's entropy weight in its 4-agent layouts' configs.
ACC_MARL_ENTROPY_4_AGENTS = 0.05
#: AC-RL (``rad-dfa/ac-rl``): ``ac_rl/train.py`` (the config without dynamic alphabet, the
#: TokenEnv and DFAWrapper arguments, the ActorCritic), ``ac_rl/ppo.py`` (Adam, value clipping).
AC_RL: dict[str, Any] = {
    "layout": "token",
    "total_frames": 1_000_000,
    "num_envs": 16,
    "steps_per_env": 128,
    "epochs": 8,
    "minibatches": 8,
    "lr": 3e-4,
    "adam_eps": 1e-5,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "clip_epsilon": 0.2,
    "clip_value": True,
    "value_coef": 0.25,
    "entropy_coef": 0.01,
    "max_grad_norm": 0.5,
    "max_episode_steps": 100,
    "shaping": False,
    "binary_reward": False,
    "fixed_map": True,
    "tasks": "rad",
    "conv": (16, 32, 64),
    "agent_id": False,
    "task_mlp": False,
}
#: Preset name -> values.
PRESETS: dict[str, dict[str, Any]] = {"acc-marl": ACC_MARL, "ac-rl": AC_RL}


def values(name: str, layout: str) -> dict[str, Any]:
    """The preset's field values for a run on ``layout`` (``"token"``: ``RadToken-v0``).

    Raises:
        ValueError: an unknown preset, or one for another env.
    """
    if name not in PRESETS:
        raise ValueError(f"preset: expected one of {sorted(PRESETS)}, got {name!r}")
    if name == "ac-rl" and layout != "token":
        raise ValueError("preset: ac-rl is AC-RL's single-agent env, --env RadToken-v0")
    if name == "acc-marl" and layout == "token":
        raise ValueError("preset: acc-marl is for the buttons-and-rooms layouts, not RadToken-v0")
    out = dict(PRESETS[name])
    if name == "acc-marl" and layout.startswith("4"):
        out["entropy_coef"] = ACC_MARL_ENTROPY_4_AGENTS
    return out


def apply(name: str, config: Any) -> Any:
    """``config`` (a ``ButtonsRoomsPPOConfig``) with the preset's values."""
    return dataclasses.replace(config, **values(name, config.layout))


__all__ = ["AC_RL", "ACC_MARL", "PRESETS", "apply", "values"]
