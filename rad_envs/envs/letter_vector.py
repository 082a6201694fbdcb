"""The native Gymnasium vector env of LetterWorld: ``N`` envs stepped in one Rust call."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from rad_envs.envs.letter import (
    ACTIONS,
    check_seed,
    make_core,
    observation_space,
    render_ansi,
    render_rgb,
)

_MODE_NAMES = {
    AutoresetMode.NEXT_STEP: "next_step",
    AutoresetMode.SAME_STEP: "same_step",
    AutoresetMode.DISABLED: "disabled",
}
_STEP_KEYS = (
    "grid",
    "transitions",
    "accepting",
    "n_states",
    "reward",
    "terminated",
    "truncated",
    "label",
    "task_changed",
    "stepped",
    "episode_return",
    "episode_length",
    "success",
)
_FINAL_KEYS = ("final_grid", "final_transitions", "final_accepting", "final_n_states")


class LetterVectorEnv(VectorEnv):
    """``num_envs`` LetterWorld envs (:class:`~rad_envs.envs.LetterEnv`) in one Rust batch.

    Returned by ``gymnasium.make_vec("RadLetter-v0", num_envs=N)``. Each env follows
    :class:`~rad_envs.envs.LetterEnv` exactly; this class adds batching, autoreset and seeding.

    ## Autoreset
    ``autoreset_mode`` (constructor option, also the attribute ``autoreset_mode`` and
    ``metadata["autoreset_mode"]``), with Gymnasium's semantics (as ``SyncVectorEnv``):

    - ``NEXT_STEP`` (default): the step after an env's episode ended resets it instead of
      moving (its action is ignored; reward 0, ``terminated = truncated = False``).
    - ``SAME_STEP``: an env whose episode ends is reset in the same step; the returned
      observation is the new episode's, the final one is in ``infos["final_obs"]`` (object
      array, mask ``infos["_final_obs"]``) and the final step's info in ``infos["final_info"]``.
    - ``DISABLED``: nothing resets by itself; call
      ``reset(options={"reset_mask": mask})`` with a boolean mask of the envs to reset.

    ## Info
    Gymnasium's vector convention: every key comes with a boolean mask ``_key`` telling which
    envs have it. ``label`` and ``task_changed`` are present for envs that moved in this step;
    ``episode_return``, ``episode_length`` and ``success`` for envs whose episode ended.
    Keys that no env has are left out, exactly as ``SyncVectorEnv`` over the single env does.

    ## Seeding
    ``reset(seed=s)`` gives env ``i`` the random stream ``rad_envs.rng.stream(s, i)`` (Rust
    ``rad_core::rng::stream``); its later episodes keep drawing from it. Each reset draws the
    map (only if ``fixed_map=False``), then the task. With the default fixed map, the map is a
    function of ``s`` alone and shared by all envs (as in the paper's training runs). Rollouts
    thus depend on ``s``, ``i`` and the actions only: the same for any ``num_envs`` and thread
    count. ``seed`` may also be one int per env. A first reset without a seed draws one from
    ``np_random``. ``LetterEnv(env_index=i).reset(seed=s)`` replays env ``i``.

    ## Buffers
    ``step`` and ``reset`` return fresh arrays. For maximum speed, :meth:`step_into` writes
    into caller-owned arrays from :meth:`make_buffers` (and returns views of them, which the
    next call overwrites).

    Args:
        num_envs: Number of envs.
        autoreset_mode: An ``AutoresetMode`` or its value (``"NextStep"``, ...).
        render_mode: ``"rgb_array"`` or ``"ansi"``; ``render()`` returns one frame per env.
        **options: The options of :class:`~rad_envs.envs.LetterEnv` (``grid_size``,
            ``n_letters``, ``repeats``, ``fixed_map``, ``max_episode_steps``, ``sampler``,
            ``max_states``).
    """

    metadata = {
        "render_modes": ["rgb_array", "ansi"],
        "render_fps": 4,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        grid_size: int = 7,
        n_letters: int = 12,
        repeats: int = 2,
        fixed_map: bool = True,
        max_episode_steps: int = 75,
        sampler: Any = None,
        max_states: int | None = None,
    ) -> None:
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode: expected one of {[m.value for m in AutoresetMode]}, "
                f"got {autoreset_mode!r}"
            ) from None
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: expected one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self._core = make_core(
            num_envs,
            grid_size=grid_size,
            n_letters=n_letters,
            repeats=repeats,
            fixed_map=fixed_map,
            max_episode_steps=max_episode_steps,
            sampler=sampler,
            max_states=max_states,
        )
        self._mode = _MODE_NAMES[self.autoreset_mode]
        self.num_envs = self._core.num_envs
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.max_episode_steps = self._core.max_episode_steps
        self.single_observation_space = observation_space(self._core)
        self.single_action_space = spaces.Discrete(len(ACTIONS))
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._seeded = False

    @staticmethod
    def _obs(grid, transitions, accepting, n_states) -> dict[str, Any]:
        return {
            "grid": grid,
            "task": {"transitions": transitions, "accepting": accepting, "n_states": n_states},
        }

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Resets every env, or those in ``options["reset_mask"]``; returns all observations.

        Raises:
            TypeError: If ``reset_mask`` is not a boolean numpy array.
            ValueError: If ``reset_mask`` has the wrong shape or selects no env.
        """
        check_seed(seed)
        super().reset(seed=int(seed) if isinstance(seed, int | np.integer) else None)
        mask = None
        if options is not None and "reset_mask" in options:
            mask = options["reset_mask"]
            if not isinstance(mask, np.ndarray):
                raise TypeError(
                    f"options['reset_mask']: expected a numpy array, got {type(mask).__name__}"
                )
            if mask.shape != (self.num_envs,):
                raise ValueError(
                    f"options['reset_mask']: expected shape ({self.num_envs},), got {mask.shape}"
                )
            if mask.dtype != np.bool_:
                raise TypeError(f"options['reset_mask']: expected dtype bool, got {mask.dtype}")
            if not mask.any():
                raise ValueError("options['reset_mask']: must select at least one env")
        if seed is None and not self._seeded:
            seed = int(self.np_random.integers(2**63))
        if seed is not None:
            self._seeded = True
        return self._obs(*self._core.reset(seed=seed, mask=mask)), {}

    def step(
        self, actions: Any
    ) -> tuple[dict[str, Any], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Steps every env (actions: ints in 0..3, one per env) with the autoreset mode.

        Raises:
            TypeError: For actions that are not integers (floats, NaN, bools).
            ValueError: For actions outside 0..3 or not one per env. The envs are unchanged.
        """
        return self._pack(self._core.step(actions, self._mode))

    def make_buffers(self) -> dict[str, np.ndarray]:
        """Caller-owned output arrays for :meth:`step_into` (one per output, see ``_core``)."""
        n, g, c = self.num_envs, self._core.grid_size, self._core.n_channels
        s, k = self._core.max_states, self._core.n_letters
        obs = [
            ((n, c, g, g), np.uint8),
            ((n, s, k), np.uint8),
            ((n, s), np.bool_),
            ((n,), np.int64),
        ]
        vec = [np.float32, np.bool_, np.bool_, np.int64, np.bool_, np.bool_]
        vec += [np.float32, np.int64, np.bool_]
        shapes = obs + [((n,), d) for d in vec]
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            shapes += obs
        keys = _STEP_KEYS + (_FINAL_KEYS if self.autoreset_mode == AutoresetMode.SAME_STEP else ())
        return {
            key: np.zeros(shape, dtype) for key, (shape, dtype) in zip(keys, shapes, strict=True)
        }

    def step_into(
        self, actions: Any, buffers: dict[str, np.ndarray]
    ) -> tuple[dict[str, Any], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Like :meth:`step`, writing into ``buffers`` (from :meth:`make_buffers`); no allocation.

        The returned observation, rewards and flags are the buffers themselves (overwritten by
        the next call); copy what you keep.
        """
        self._core.step_into(actions, buffers, self._mode)
        keys = _STEP_KEYS + (_FINAL_KEYS if self.autoreset_mode == AutoresetMode.SAME_STEP else ())
        return self._pack(tuple(buffers[k] for k in keys))

    def _pack(self, out: tuple[np.ndarray, ...]):
        obs = self._obs(*out[:4])
        reward, term, trunc, label, changed, stepped, ep_ret, ep_len, success = out[4:13]
        done = term | trunc
        infos: dict[str, Any] = {}
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            stepped = ~done  # Ended envs report their reset's (empty) info at top level.
            if done.any():
                fg, ft, fa, fn = out[13:17]
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(done):
                    final_obs[i] = {
                        "grid": fg[i],
                        "task": {
                            "transitions": ft[i],
                            "accepting": fa[i],
                            "n_states": fn[i : i + 1].reshape(()),
                        },
                    }
                infos["final_obs"], infos["_final_obs"] = final_obs, done
                final_info = {
                    "label": label,
                    "_label": done,
                    "task_changed": changed,
                    "_task_changed": done,
                }
                _add_episode(final_info, done, ep_ret, ep_len, success)
                infos["final_info"], infos["_final_info"] = final_info, done
        else:
            _add_episode(infos, done, ep_ret, ep_len, success)
        if stepped.any():
            infos["label"], infos["_label"] = label, stepped
            infos["task_changed"], infos["_task_changed"] = changed, stepped
        return obs, reward, term, trunc, infos

    def letter_maps(self) -> np.ndarray:
        """Every env's map: ``int8 [N, G, G]``, the letter on each cell or −1."""
        return self._core.cells()

    def agent_positions(self) -> np.ndarray:
        """Every agent's cell: ``int64 [N, 2]`` (row, col)."""
        return self._core.agents()

    def render(self) -> tuple[Any, ...] | None:
        """One frame per env (see :meth:`rad_envs.envs.LetterEnv.render`)."""
        if self.render_mode is None:
            return None
        maps, agents = self.letter_maps(), self.agent_positions()
        if self.render_mode == "rgb_array":
            return tuple(render_rgb(m, tuple(a)) for m, a in zip(maps, agents, strict=True))
        elapsed = self._core.elapsed()
        return tuple(
            render_ansi(maps[i], tuple(agents[i]), self._core.task(i), int(elapsed[i]))
            for i in range(self.num_envs)
        )


def _add_episode(infos: dict, done: np.ndarray, ret, length, success) -> None:
    if done.any():
        infos["episode_return"], infos["_episode_return"] = ret, done
        infos["episode_length"], infos["_episode_length"] = length, done
        infos["success"], infos["_success"] = success, done
