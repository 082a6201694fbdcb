"""SB3's ``VecEnv`` over a native rad_envs vector env: ``N`` envs stepped in one Rust call."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvStepReturn,
)

from rad_envs.engines import Engine
from rad_envs.sb3.observation import FlatLayout, default_cache

_OBS_MODES = ("flat", "embedding")


class RadVecEnv(VecEnv):
    """A Stable-Baselines3 ``VecEnv`` over ``gym.make_vec(env_id, num_envs=N)``.

    Each step is one call of the vector env's engine in same-step autoreset mode, which is
    SB3's contract: the Rust core resets an env inside the step that ended its episode and
    writes the final observation beside the new one, so no second call is needed, and no
    Python runs per env except for the ``infos`` of the envs whose episode ended.

    - ``reset()`` returns the observations only; seeds come from :meth:`seed` (SB3's
      ``seed + i`` for env ``i``), used at the next reset only. Env ``i`` seeded ``s`` replays
      ``gym.make(env_id, env_index=i)`` reset with seed ``s``. With per-env seeds, a
      LetterWorld ``fixed_map`` differs between envs (it is a function of the seed).
    - ``step_wait()`` returns ``(obs, rewards float32 [N], dones bool [N], infos)``; ``infos``
      is a list of ``N`` dicts, empty except for the envs whose episode ended:
      ``terminal_observation`` (the final observation, same layout as ``obs``),
      ``TimeLimit.truncated`` (truncated and not terminated) and ``is_success`` (the task was
      accepted; SB3 logs it as ``rollout/success_rate``). Episode returns and lengths come
      from SB3's ``VecMonitor``.
    - Observations are the flat ``Dict`` of :mod:`rad_envs.sb3.observation` (``obs="flat"``),
      or the same with each task replaced by its RAD embedding (``obs="embedding"``). They are
      views of fresh arrays the Rust core fills each step (the rollout buffer may keep them).
    - The ``N`` envs share one native vector env: :meth:`get_attr` reads its attribute (one
      value per index), :meth:`set_attr` and :meth:`env_method` act on it for all envs at once
      and take no subset of indices. No env is wrapped by a Gymnasium wrapper.

    Args:
        env: A registered id with a native vector env (``"RadLetter-v0"``, ``"RadBisim-v0"``,
            ``"RadToken-v0"``), or such a vector env already built (``gym.make_vec(id)``; it
            is stepped in same-step mode whatever its ``autoreset_mode``).
        num_envs: Number of envs (with an id).
        obs: ``"flat"`` or ``"embedding"`` (needs the ``embedding`` extra).
        cache: The ``EmbeddingCache`` for ``obs="embedding"`` (default: the shipped encoder for
            the env's alphabet).
        **kwargs: Options of the env (``max_episode_steps``, ``render_mode``, ``grid_size``, …).

    Raises:
        ValueError: For an unknown ``obs``.
        TypeError: For an env that is not a rad_envs native vector env, or options given
            with a built one.

    Examples:
        >>> venv = RadVecEnv("RadLetter-v0", num_envs=4)
        >>> _ = venv.seed(0)
        >>> obs = venv.reset()
        >>> obs["grid"].shape, obs["task_transitions"].shape
        ((4, 637), (4, 120))
        >>> obs, rewards, dones, infos = venv.step(np.zeros(4, np.int64))
        >>> rewards.dtype, dones.dtype, len(infos)
        (dtype('float32'), dtype('bool'), 4)
    """

    def __init__(
        self,
        env: str | VectorEnv = "RadLetter-v0",
        num_envs: int = 1,
        *,
        obs: str = "flat",
        cache: Any = None,
        **kwargs: Any,
    ) -> None:
        if obs not in _OBS_MODES:
            raise ValueError(f"obs: expected one of {_OBS_MODES}, got {obs!r}")
        if isinstance(env, str):
            env = gym.make_vec(
                env,
                num_envs=num_envs,
                vectorization_mode="vector_entry_point",
                autoreset_mode=AutoresetMode.SAME_STEP,
                **kwargs,
            )
        elif not isinstance(env, VectorEnv):
            raise TypeError(f"env: expected an env id or a gymnasium VectorEnv, got {type(env)}")
        elif kwargs:
            raise TypeError(f"kwargs: options {sorted(kwargs)} need an env id, not a vector env")
        engine = getattr(env, "engine", None)
        if not isinstance(engine, Engine):
            raise TypeError(f"env: expected a rad_envs native vector env, got {type(env).__name__}")
        self.vector_env = env
        self._engine = engine
        self._final_keys = [k for k, (*_, group) in engine.layout().items() if group == "final"]
        # Actions as the engine takes them: one per agent for the one-agent token world.
        self._action_shape = (
            env.num_envs,
            *((engine.n_agents,) if hasattr(engine, "n_agents") else ()),
        )
        if obs == "embedding" and cache is None:
            cache = default_cache(env.single_observation_space)
        self.layout = FlatLayout(
            env.single_observation_space, cache if obs == "embedding" else None
        )
        self._actions: np.ndarray | None = None
        super().__init__(env.num_envs, self.layout.observation_space, env.single_action_space)

    def reset(self) -> dict[str, np.ndarray]:
        """Resets every env (with the seeds of :meth:`seed`, if any); returns the observations.

        Raises:
            ValueError: If reset options were set (:meth:`set_options`): these envs take none.
        """
        if any(self._options):
            raise ValueError(
                f"options: the rad_envs envs take no reset options, got {self._options}"
            )
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, info = self.vector_env.reset(seed=seeds)
        self._reset_seeds()
        self._reset_options()
        self._actions = None
        # Reset is rare: one dict per env, as DummyVecEnv keeps the envs' reset infos.
        values = {k: v for k, v in info.items() if not k.startswith("_")}
        self.reset_infos = [
            {k: v[i].item() for k, v in values.items()} for i in range(self.num_envs)
        ]
        return self.layout.flatten(obs, (self.num_envs,))

    def step_async(self, actions: np.ndarray) -> None:
        """Keeps the actions for :meth:`step_wait` (the step itself is synchronous)."""
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Steps every env; returns ``(obs, rewards, dones, infos)`` (see the class docs).

        Raises:
            RuntimeError: Without a :meth:`step_async` first.
            ValueError: For not one action per env, or invalid actions (the envs unchanged).
        """
        if self._actions is None:
            raise RuntimeError("step_wait: call step_async(actions) first")
        actions, self._actions = np.asarray(self._actions), None
        n = self.num_envs
        if actions.size != n:
            raise ValueError(f"actions: expected one per env ({n}), got shape {actions.shape}")
        # The engine's own same-step autoreset: one Rust call writes the new episodes'
        # observations and, beside them, the final ones (fresh arrays, so SB3 may keep them).
        out = self._engine.step(actions.reshape(self._action_shape), "same_step")
        terminated, truncated = out["terminated"].reshape(n), out["truncated"].reshape(n)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(n)]
        ended = np.flatnonzero(dones)
        if ended.size:
            self._end_episodes(infos, ended, out, terminated, truncated)
        obs = self.layout.flatten(self._engine.observation(out), (n,))
        return obs, out["reward"].reshape(n).astype(np.float32, copy=False), dones, infos

    def _end_episodes(
        self,
        infos: list[dict[str, Any]],
        ended: np.ndarray,
        out: dict[str, np.ndarray],
        terminated: np.ndarray,
        truncated: np.ndarray,
    ) -> None:
        """Puts the SB3 keys on the rows of the envs whose episode ended."""
        # The ended rows of the final observations, gathered: one embedding lookup for all.
        final = {k: out[k].take(ended, 0) for k in self._final_keys}
        terminal = self.layout.flatten(self._engine.observation(final, "final_"), (ended.size,))
        time_limit = (truncated & ~terminated)[ended].tolist()
        success = out["success"].reshape(self.num_envs)[ended].tolist()
        for j, i in enumerate(ended.tolist()):
            infos[i] = {
                "terminal_observation": {k: v[j] for k, v in terminal.items()},
                "TimeLimit.truncated": time_limit[j],
                "is_success": success[j],
            }

    def close(self) -> None:
        """Closes the native vector env."""
        self.vector_env.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One ``rgb_array`` frame per env (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array":
            raise ValueError(
                f"render_mode: images need render_mode='rgb_array', got {self.render_mode!r}"
            )
        return list(self.vector_env.render())

    def _all(self, indices: VecEnvIndices, what: str) -> None:
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError(
                f"indices: the {self.num_envs} envs share one native vector env; {what} acts on "
                f"all of them (indices=None), got {indices!r}"
            )

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The native vector env's attribute, once per index (``AttributeError`` if absent)."""
        value = getattr(self.vector_env, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Sets an attribute of the native vector env (all envs; ``indices`` must be all)."""
        self._all(indices, "set_attr")
        setattr(self.vector_env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        """Calls a method of the native vector env once; returns its result once per env."""
        self._all(indices, "env_method")
        result = getattr(self.vector_env, method_name)(*method_args, **method_kwargs)
        return [result for _ in range(self.num_envs)]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """False for every env: the native envs carry no Gymnasium wrapper."""
        return [False for _ in self._get_indices(indices)]

    def __repr__(self) -> str:
        return f"RadVecEnv({self.vector_env!r}, num_envs={self.num_envs})"
