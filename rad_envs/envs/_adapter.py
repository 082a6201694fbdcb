"""Gymnasium faces over an engine: the single env and the native vector env every family shares.

:class:`EngineEnv` is one env of an engine with ``num_envs=1``; :class:`EngineVectorEnv` is
Gymnasium's native vector env over an engine of ``N`` envs (autoreset modes, infos with
``_key`` masks, caller-owned buffers). A family subclasses them with its constructor, spaces
and rendering; the step logic is written once, here.

## Info (every env, every step, and at reset)
``label`` (int: the token read in this step, −1 for none or a reset), ``task_changed`` (bool)
and ``success`` (bool: the episode ended in this step with its task accepted). No key belongs
to a Gymnasium wrapper (``RecordEpisodeStatistics`` adds ``episode``), and every key is present
on every step, so torchrl's ``GymEnv`` can spec them.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from rad_envs.engines import Engine

#: The info keys of every rad_envs env, with the value of a step that read nothing.
INFO_DEFAULTS: dict[str, Any] = {"label": -1, "task_changed": False, "success": False}


_MODE_NAMES = {"next_step": "NextStep", "same_step": "SameStep", "disabled": "Disabled"}


def autoreset_mode_of(mode: AutoresetMode | str) -> AutoresetMode:
    """An ``AutoresetMode``, its value (``"NextStep"``) or its snake-case name (``"next_step"``)."""
    try:
        return AutoresetMode(_MODE_NAMES.get(mode, mode) if isinstance(mode, str) else mode)
    except ValueError:
        raise ValueError(
            f"autoreset_mode: expected an AutoresetMode or one of "
            f"{[m.value for m in AutoresetMode]} (or 'next_step', 'same_step', 'disabled'), "
            f"got {mode!r}"
        ) from None


def check_render_mode(render_mode: str | None, modes: list[str]) -> None:
    """Raises ``ValueError`` for a render mode the env does not offer."""
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode: expected one of {modes}, got {render_mode!r}")


def check_action(action: Any, n_actions: int, names: tuple[str, ...]) -> int:
    """One env's action as an int in ``0..n_actions``, or a clear ``TypeError``/``ValueError``."""
    if isinstance(action, np.ndarray) and action.shape == ():
        action = action[()]
    if isinstance(action, bool | np.bool_) or not isinstance(action, int | np.integer):
        raise TypeError(
            f"action: expected an int in 0..{n_actions - 1}, got {action!r} "
            f"({type(action).__name__})"
        )
    if not 0 <= action < n_actions:
        what = f" ({', '.join(names)})" if names else ""
        raise ValueError(f"action: {action} is outside 0..{n_actions}{what}")
    return int(action)


class EngineEnv(gym.Env):
    """One env of ``engine`` (built with ``num_envs=1``) as a Gymnasium env.

    Subclasses set ``metadata``, build the engine and call this constructor, and may override
    :meth:`_row` (how one env's observation is cut from the batch) and :meth:`render`.
    """

    #: The action names, for error messages.
    action_names: tuple[str, ...] = ()
    #: The shape of the engine's actions for its one env (``(1, 1)`` for one agent of a
    #: multi-agent engine).
    engine_action_shape: tuple[int, ...] = (1,)

    def __init__(self, engine: Engine, render_mode: str | None = None) -> None:
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.engine = engine
        self.render_mode = render_mode
        self.observation_space = engine.observation_space
        self.action_space = engine.action_space

    def _row(self, out: dict[str, np.ndarray]) -> Any:
        return _index(self.engine.observation(out), 0)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Starts an episode; ``seed`` reseeds the env (see the class docs)."""
        # The engine validates the seed first, with an error naming it.
        out = self.engine.reset(seed=seed)
        super().reset(seed=seed)
        return self._row(out), dict(INFO_DEFAULTS)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Takes one action; returns ``(obs, reward, terminated, truncated, info)``."""
        a = check_action(action, int(self.action_space.n), self.action_names)
        out = self.engine.step(np.full(self.engine_action_shape, a, np.int64), "disabled")
        info = {
            "label": int(out["label"].flat[0]),
            "task_changed": bool(out["task_changed"].flat[0]),
            "success": bool(out["success"].flat[0]),
        }
        return (
            self._row(out),
            float(out["reward"].flat[0]),
            bool(out["terminated"].flat[0]),
            bool(out["truncated"].flat[0]),
            info,
        )


class EngineVectorEnv(VectorEnv):
    """``engine``'s ``N`` envs as Gymnasium's native vector env.

    ## Autoreset
    ``autoreset_mode`` (constructor option, also the attribute ``autoreset_mode`` and
    ``metadata["autoreset_mode"]``), with Gymnasium's semantics (as ``SyncVectorEnv``):

    - ``NEXT_STEP`` (default): the step after an env's episode ended resets it instead of
      stepping it (its action is ignored; reward 0, ``terminated = truncated = False``).
    - ``SAME_STEP``: an env whose episode ends is reset in the same step; the returned
      observation is the new episode's, the final one is in ``infos["final_obs"]`` (object
      array, mask ``infos["_final_obs"]``) and the final step's info in ``infos["final_info"]``.
    - ``DISABLED``: nothing resets by itself; call ``reset(options={"reset_mask": mask})``
      with a boolean mask of the envs to reset before stepping them again.

    ## Info
    ``label``, ``task_changed`` and ``success`` for every env at every step, each with its
    ``_key`` mask (all true); a reset row reads ``label = -1``.

    ## Buffers
    ``step`` and ``reset`` return fresh arrays. :meth:`step_into` writes into caller-owned
    arrays from :meth:`make_buffers` instead (and returns views of them, overwritten by the
    next call).
    """

    def __init__(
        self,
        engine: Engine,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
    ) -> None:
        self.autoreset_mode = autoreset_mode_of(autoreset_mode)
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.engine = engine
        self.render_mode = render_mode
        self.num_envs = engine.num_envs
        self.single_observation_space = engine.observation_space
        self.single_action_space = engine.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._mode = self.autoreset_mode.value

    def _observation(self, out: dict[str, np.ndarray], prefix: str = "") -> Any:
        return self.engine.observation(out, prefix)

    def _scalar(self, out: dict[str, np.ndarray], key: str) -> np.ndarray:
        """``[N]`` values of a per-env output (single-agent families override for ``[N, 1]``)."""
        return out[key]

    def _engine_actions(self, actions: Any) -> Any:
        """The engine's actions for ``actions`` (one agent of a multi-agent engine overrides)."""
        return actions

    def reset(
        self, *, seed: Any = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Resets every env, or those in ``options["reset_mask"]`` (a bool array, one per env);
        returns every env's observation.
        """  # noqa: D205
        mask = None if options is None else options.get("reset_mask")
        # The engine validates the seed and mask first, with errors naming them.
        out = self.engine.reset(seed=seed, reset_mask=mask)
        super().reset(seed=int(seed) if isinstance(seed, int | np.integer) else None)
        return self._observation(out), self._info_defaults()

    def _info_defaults(self) -> dict[str, Any]:
        n, infos = self.num_envs, {}
        for key, value in INFO_DEFAULTS.items():
            infos[key] = np.full(n, value, dtype=np.int64 if key == "label" else np.bool_)
            infos["_" + key] = np.ones(n, np.bool_)
        return infos

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Steps every env (one action each) under the autoreset mode.

        Raises:
            TypeError: For actions that are not integers.
            ValueError: For invalid actions or not one per env; the envs are unchanged.
            gymnasium.error.ResetNeeded: Before the first reset, or (``DISABLED``) for an env
                whose episode ended and was not reset.
        """
        return self._pack(self.engine.step(self._engine_actions(actions), self._mode))

    def make_buffers(self) -> dict[str, np.ndarray]:
        """Caller-owned output arrays for :meth:`step_into`."""
        return self.engine.make_buffers(final=self.autoreset_mode == AutoresetMode.SAME_STEP)

    def step_into(
        self, actions: Any, buffers: dict[str, np.ndarray]
    ) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Like :meth:`step`, writing into ``buffers`` (from :meth:`make_buffers`)."""
        self.engine.step_into(self._engine_actions(actions), buffers, self._mode)
        return self._pack(buffers)

    def _pack(self, out: dict[str, np.ndarray]):
        obs = self._observation(out)
        reward = self._scalar(out, "reward")
        term, trunc = self._scalar(out, "terminated"), self._scalar(out, "truncated")
        values = {key: self._scalar(out, key) for key in INFO_DEFAULTS}
        infos: dict[str, Any] = {}
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            done = term | trunc
            if done.any():
                final_obs = np.full(self.num_envs, None, dtype=object)
                batch = self._observation(out, "final_")
                for i in np.flatnonzero(done):
                    final_obs[i] = _index(batch, i)
                infos["final_obs"], infos["_final_obs"] = final_obs, done
                final_info = {}
                for key, v in values.items():
                    # As SyncVectorEnv: zeros where no episode ended (the mask says where).
                    final_info[key], final_info["_" + key] = (
                        np.where(done, v, 0).astype(v.dtype),
                        done,
                    )
                infos["final_info"], infos["_final_info"] = final_info, done
                # Ended envs were reset: their top-level info is the reset's.
                for key, default in INFO_DEFAULTS.items():
                    values[key] = np.where(done, default, values[key])
        everywhere = np.ones(self.num_envs, np.bool_)
        for key, v in values.items():
            infos[key], infos["_" + key] = v, everywhere
        return obs, reward, term, trunc, infos


def _index(tree: Any, i: int) -> Any:
    """Row ``i`` of every array of a nested dict (0-d arrays for scalars per env)."""
    if isinstance(tree, dict):
        return {k: _index(v, i) for k, v in tree.items()}
    row = tree[i]
    return np.asarray(row) if np.ndim(row) == 0 else row
