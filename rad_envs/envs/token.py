"""``RadToken-v0``: the single-agent token world of AC-RL (dfa-gym ``TokenEnv(n_agents=1)`` +
``DFAWrapper``) on the buttons-and-rooms engine: the single env and the native vector env.
"""  # noqa: D205

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from rad_envs.engines.buttons_rooms import ACTIONS, ButtonsRoomsEngine
from rad_envs.envs._adapter import EngineEnv, EngineVectorEnv
from rad_envs.spaces import conjunction_space, task_space


def _engine(num_envs: int, first_index: int = 0, **options: Any) -> ButtonsRoomsEngine:
    return ButtonsRoomsEngine(num_envs, None, n_agents=1, first_index=first_index, **options)


def _single_agent(obs: dict[str, Any]) -> dict[str, Any]:
    """The one agent's observation in a batched ``[N, 1, ...]`` buttons-and-rooms one."""
    return {
        "grid": obs["grid"][:, 0],
        "task": {k: v[:, 0, 0] for k, v in obs["task"].items()},
    }


def _observation_space(engine: ButtonsRoomsEngine) -> spaces.Dict:
    return spaces.Dict(
        {
            "grid": engine.observation_space["grid"],
            "task": task_space(engine.max_states, engine.n_tokens)
            if engine.max_conjuncts is None
            else conjunction_space(engine.max_conjuncts, engine.max_states, engine.n_tokens),
        }
    )


class TokenEnv(EngineEnv):
    """One agent on a random token map with a DFA task (AC-RL's environment).

    ## Description
    A ``7×7`` torus without walls; ``n_tokens`` (10) tokens, each on ``n_token_repeat`` (2)
    cells, and the agent on distinct uniform cells, drawn afresh every episode (or once, with
    ``fixed_map_seed``, as AC-RL does with its training seed). After each move the token under
    the agent, if any, progresses the task DFA. The same Rust engine as the multi-agent
    buttons-and-rooms worlds (:class:`rad_envs.engines.ButtonsRoomsEngine`).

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
    (:func:`rad_envs.spaces.task_space`). With a compositional sampler
    (``sampler=CompositionalRADSampler(...)``) the task is a conjunction of DFAs padded as
    :class:`~rad_envs.CDFABatch` pads it: ``transitions [C, S, K]``, ``accepting [C, S]``,
    ``n_states [C]`` and ``n_conjuncts int64 []`` (:func:`rad_envs.spaces.conjunction_space`;
    ``C`` is ``max_conjuncts``, default the sampler's largest draw).

    ## Rewards
    When the episode ends: 1 if the task is accepted, else 0 (``binary_reward=False``: −1 if it
    was rejected; for a conjunction, as ``CDFA.reward``). Tasks are RAD DFAs of up to 5 states by
    default (any ``sampler``).

    ## Termination
    ``terminated`` when the task is accepted or rejected; ``truncated`` after
    ``max_episode_steps`` steps: 100 for ``RadToken-v0`` (``gym.make``'s ``TimeLimit``; the
    class itself has no limit unless given one, as Gymnasium's own envs).

    ## Info
    ``label`` (the token under the agent, −1 for none), ``task_changed`` and ``success`` (the
    episode ended with the task accepted), on every step and at reset.

    ## Registered ids
    ``RadToken-v0`` (``gym.make``; ``gym.make_vec`` builds the native :class:`TokenVectorEnv`).
    """

    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}
    action_names = ACTIONS
    engine_action_shape = (1, 1)

    def __init__(
        self,
        *,
        grid_shape: tuple[int, int] = (7, 7),
        n_tokens: int = 10,
        n_token_repeat: int = 2,
        fixed_map_seed: int | None = None,
        max_episode_steps: int | None = None,
        sampler: Any = None,
        max_states: int | None = None,
        max_conjuncts: int | None = None,
        binary_reward: bool = True,
        wall_channels: bool = False,
        render_mode: str | None = None,
        env_index: int = 0,
    ) -> None:
        """Builds the env; the options are described in the class docstring."""
        engine = _engine(
            1,
            env_index,
            grid_shape=grid_shape,
            n_tokens=n_tokens,
            n_token_repeat=n_token_repeat,
            fixed_map_seed=fixed_map_seed,
            max_episode_steps=max_episode_steps,
            sampler=sampler,
            max_states=max_states,
            max_conjuncts=max_conjuncts,
            binary_reward=binary_reward,
            wall_channels=wall_channels,
        )
        super().__init__(engine, render_mode)
        self.observation_space = _observation_space(engine)

    def _row(self, out: dict[str, np.ndarray]) -> Any:
        obs = _single_agent(self.engine.observation(out))
        # `[0, ...]` keeps 0-d arrays (not numpy scalars) for n_states.
        return {
            "grid": obs["grid"][0],
            "task": {k: v[0, ...] for k, v in obs["task"].items()},
        }

    def render(self) -> str | np.ndarray | None:
        """``ansi`` text or an ``rgb_array`` image of the map."""
        if self.render_mode == "rgb_array":
            return self.engine.render_rgb(0)
        if self.render_mode == "ansi":
            return self.engine.render_ansi(0)
        return None


class TokenVectorEnv(EngineVectorEnv):
    """``num_envs`` :class:`TokenEnv` worlds in one Rust batch: ``gym.make_vec("RadToken-v0")``.

    Autoreset modes, infos and buffers follow :class:`~rad_envs.envs.EngineVectorEnv`; seeding
    follows :class:`~rad_envs.engines.Engine` (``TokenEnv(env_index=i)`` replays env ``i``).

    Args:
        num_envs: Number of worlds.
        autoreset_mode: ``NEXT_STEP`` (default), ``SAME_STEP`` or ``DISABLED``.
        render_mode: ``"rgb_array"`` or ``"ansi"``; ``render()`` returns one frame per env.
        max_episode_steps: The time limit (100, as ``RadToken-v0``; None: none).
        **options: The other options of :class:`TokenEnv`.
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
        max_episode_steps: int | None = 100,
        **options: Any,
    ) -> None:
        options.setdefault("wall_channels", False)
        engine = _engine(num_envs, max_episode_steps=max_episode_steps, **options)
        # The spaces of one agent, before the base class batches them.
        super().__init__(engine, autoreset_mode, render_mode)
        self.single_observation_space = _observation_space(engine)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

    def _observation(self, out: dict[str, np.ndarray], prefix: str = "") -> Any:
        return _single_agent(self.engine.observation(out, prefix))

    def _scalar(self, out: dict[str, np.ndarray], key: str) -> np.ndarray:
        v = out[key]
        return v[:, 0] if v.ndim == 2 else v

    def _engine_actions(self, actions: Any) -> Any:
        a = np.asarray(actions)
        if a.shape != (self.num_envs,):
            raise ValueError(f"actions: expected shape ({self.num_envs},), got {a.shape}")
        return a[:, None]

    def render(self) -> tuple[Any, ...] | None:
        """One frame per env (see :meth:`TokenEnv.render`)."""
        if self.render_mode == "rgb_array":
            return tuple(self.engine.render_rgb(i) for i in range(self.num_envs))
        if self.render_mode == "ansi":
            return tuple(self.engine.render_ansi(i) for i in range(self.num_envs))
        return None
