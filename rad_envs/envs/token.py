"""``RadToken-v0``: the single-agent token world of AC-RL (dfa-gym ``TokenEnv(n_agents=1)`` +
``DFAWrapper``) on the buttons-and-rooms engine.
"""  # noqa: D205

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rad_envs.envs.buttons_rooms import ButtonsRooms
from rad_envs.samplers import Sampler
from rad_envs.spaces import task_space


class TokenEnv(gym.Env):
    """One agent on a random token map with a DFA task (AC-RL's environment).

    ## Description
    A ``7×7`` torus without walls; ``n_tokens`` (10) tokens, each on ``n_token_repeat`` (2)
    cells, and the agent on distinct uniform cells, drawn afresh every episode (or once, with
    ``fixed_map_seed``, as AC-RL does with its training seed). After each move the token under
    the agent, if any, progresses the task DFA. The same Rust engine as the multi-agent
    buttons-and-rooms worlds (:class:`rad_envs.envs.buttons_rooms.ButtonsRooms`).

    ## Action Space
    ``Discrete(5)``:

    | Num | Name  | Action     |
    |-----|-------|------------|
    | 0   | down  | row + 1    |
    | 1   | right | column + 1 |
    | 2   | up    | row − 1    |
    | 3   | left  | column − 1 |
    | 4   | noop  | stay       |

    ## Observation
    A ``Dict``: ``grid`` ``uint8 [C, H, W]`` 0/1 planes, egocentric (the agent at ``(0, 0)``):
    the agent, then one plane per token (``C = 1 + n_tokens``; ``wall_channels=True`` adds the
    two all-zero wall planes that dfa-gym's fixed-map mode has); ``task``: the canonical DFA as
    ``transitions uint8 [S, K]``, ``accepting bool [S]``, ``n_states int64 []``
    (:func:`rad_envs.spaces.task_space`).

    ## Rewards
    When the episode ends: 1 if the task is accepted, else 0 (``binary_reward=False``: −1 if it
    was rejected). Tasks are RAD DFAs of up to 5 states by default (any ``sampler``).

    ## Termination
    ``terminated`` when the task is accepted or rejected; ``truncated`` after ``max_steps``
    (100) steps. ``info``: ``label`` (the token under the agent, −1 for none) and ``n_states``.

    ## Registered ids
    ``RadToken-v0``.
    """

    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}

    def __init__(
        self,
        *,
        grid_shape: tuple[int, int] = (7, 7),
        n_tokens: int = 10,
        n_token_repeat: int = 2,
        fixed_map_seed: int | None = None,
        max_steps: int = 100,
        sampler: Sampler | None = None,
        max_states: int | None = None,
        binary_reward: bool = True,
        wall_channels: bool = False,
        render_mode: str | None = None,
    ) -> None:
        """Builds the env; the options are described in the class docstring."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: expected one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self._env = ButtonsRooms(
            1,
            None,
            n_agents=1,
            grid_shape=grid_shape,
            n_tokens=n_tokens,
            n_token_repeat=n_token_repeat,
            fixed_map_seed=fixed_map_seed,
            max_steps=max_steps,
            sampler=sampler,
            max_states=max_states,
            binary_reward=binary_reward,
            wall_channels=wall_channels,
        )
        e = self._env
        self.observation_space = spaces.Dict(
            {
                "grid": e.observation_space["grid"],
                "task": task_space(e.max_states, e.n_tokens),
            }
        )
        self.action_space = spaces.Discrete(5)
        self._actions = np.zeros((1, 1), np.int64)

    @staticmethod
    def _single(obs: dict[str, Any]) -> dict[str, Any]:
        task = obs["task"]
        return {
            "grid": obs["grid"][0, 0],
            # Trailing `...` keeps 0-d arrays (not numpy scalars) for n_states.
            "task": {k: v[0, 0, 0, ...] for k, v in task.items()},
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Starts an episode; ``seed`` fixes it and the episodes after it."""
        super().reset(seed=seed)
        obs = self._single(self._env.reset(seed=seed))
        return obs, {"label": -1, "n_states": int(obs["task"]["n_states"])}

    def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        """Moves the agent.

        Raises:
            ValueError: for an action outside ``0..4``; the env is unchanged.
        """
        if isinstance(action, bool | float) or not isinstance(action, int | np.integer):
            a = np.asarray(action)
            if a.shape not in ((), (1,)) or a.dtype.kind not in "iu":
                raise ValueError(f"action: expected an int in 0..4, got {action!r}")
            action = a.reshape(())
        self._actions[0, 0] = int(action)
        obs, rewards, term, trunc, info = self._env.step(self._actions)
        out = self._single(obs)
        return (
            out,
            float(rewards[0, 0]),
            bool(term[0, 0]),
            bool(trunc[0, 0]),
            {"label": int(info["labels"][0, 0]), "n_states": int(out["task"]["n_states"])},
        )

    def render(self) -> str | np.ndarray | None:
        """``ansi`` text or an ``rgb_array`` image of the map."""
        if self.render_mode == "rgb_array":
            return self._env.render_rgb(0)
        if self.render_mode == "ansi":
            return self._env.render_ansi(0)
        gym.logger.warn("render: no render_mode was given at construction")
        return None
