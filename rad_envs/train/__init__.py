"""Trainers on torchrl: single-agent PPO on LetterWorld (:mod:`~rad_envs.train.letter`),
multi-agent PPO on buttons-and-rooms (:mod:`~rad_envs.train.buttons_rooms`) and RAD encoder
pretraining on the bisimulation game (:mod:`~rad_envs.train.pretrain`), sharing one config base
(:class:`~rad_envs.train.config.PPOConfig`); encoder evaluation (:mod:`~rad_envs.train.evaluate`).
``rad-envs train``, ``rad-envs pretrain`` and ``rad-envs evaluate-encoder`` run them. Needs the
``torchrl`` extra: ``pip install 'rad_envs[torchrl]'``.
"""  # noqa: D205

import importlib.util

if importlib.util.find_spec("torchrl") is None:  # pragma: no cover - depends on the environment
    raise ImportError("rad_envs.train needs torchrl: pip install 'rad_envs[torchrl]'")
