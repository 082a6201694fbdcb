"""Stable-Baselines3 faces of rad_envs (the ``sb3`` extra: ``pip install 'rad_envs[sb3]'``).

- :class:`RadVecEnv`: SB3's ``VecEnv`` over a native rad_envs vector env
  (``RadLetter-v0``, ``RadBisim-v0``, ``RadToken-v0``): all ``N`` envs step in one Rust call,
  with SB3's autoreset (``terminal_observation``, ``TimeLimit.truncated``) done in the core;
- :class:`FlatObservation`: the Gymnasium wrapper that gives one env the same flat ``Dict``
  observation, for SB3's own ``DummyVecEnv`` and ``SubprocVecEnv``.

SB3 supports no nested ``Dict`` observations, so both observe the flat layout of
:mod:`rad_envs.sb3.observation` (every entry 1-D; ``obs="embedding"`` /
``embedding=True`` observes ``Ψ(task)`` instead of the DFA, with the ``embedding`` extra).
SB3's ``MultiInputPolicy`` takes it as is.

Recipe, the native vector env (fast)::

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor
    from rad_envs.sb3 import RadVecEnv

    venv = VecMonitor(RadVecEnv("RadLetter-v0", num_envs=16, obs="embedding"))
    model = PPO("MultiInputPolicy", venv, seed=0).learn(100_000)

Recipe, the single env with SB3's vector envs::

    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv
    from rad_envs.sb3 import FlatObservation

    def make(i):
        # env_index=i: env i replays env i of RadVecEnv under the same seeds.
        return lambda: FlatObservation(gym.make("RadLetter-v0", env_index=i))

    venv = SubprocVecEnv([make(i) for i in range(16)])  # or DummyVecEnv

Recipe, ``VecNormalize``: it normalises every ``Box`` entry unless told which, and a normalised
DFA table is no longer a table, so name the others (``norm_obs_keys``), or normalise rewards only
(``norm_obs=False``, for ``RadBisim-v0``, whose observation is two tables)::

    from stable_baselines3.common.vec_env import VecNormalize

    venv = VecNormalize(RadVecEnv("RadLetter-v0", num_envs=16), norm_obs_keys=["grid"])
    venv = VecNormalize(RadVecEnv("RadLetter-v0", num_envs=16, obs="embedding"),
                        norm_obs_keys=["grid", "task"])  # embeddings may be normalised

``FlatObservation(env, embedding=True)`` embeds the task (``gymnasium.wrappers.FlattenObservation``
also works, as one ``Box`` of every entry concatenated, but it is not ``RadVecEnv``'s layout).
"""

import importlib.util

if importlib.util.find_spec("stable_baselines3") is None:  # pragma: no cover - environment
    raise ImportError("rad_envs.sb3 needs stable-baselines3: pip install 'rad_envs[sb3]'")

from rad_envs.sb3.observation import FlatObservation  # noqa: E402
from rad_envs.sb3.vec_env import RadVecEnv  # noqa: E402

__all__ = ["FlatObservation", "RadVecEnv"]
