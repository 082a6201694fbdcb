"""Buttons-and-rooms (ACC-MARL) as a PettingZoo ``ParallelEnv``; the AEC form is the standard
conversion. Import the versioned alias :mod:`rad_envs.pettingzoo.buttons_rooms_v0`.
"""  # noqa: D205

from __future__ import annotations

import copy
import threading
from typing import Any

import numpy as np
from gymnasium import logger, spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec, parallel_to_aec_wrapper

from rad_envs.engines.buttons_rooms import ACTIONS, ButtonsRoomsEngine


class ButtonsRoomsEnv(ParallelEnv):
    """Buttons-and-rooms for PettingZoo: one world, agents ``agent_0``, ``agent_1``, ….

    ## Description
    The ACC-MARL grid worlds of dfa-gym's ``TokenEnv`` with one DFA task per agent; every
    option and the dynamics are those of :class:`rad_envs.engines.ButtonsRoomsEngine`
    (``layout`` defaults to ``"2buttons_2agents"``). The time limit is ``max_episode_steps``
    (100), as for every rad_envs env; PettingZoo's name ``max_cycles`` is accepted too (the
    registry passes it).

    ## Action Space
    ``Discrete(5)`` per agent: 0 down, 1 right, 2 up, 3 left, 4 noop.

    ## Observation
    Per agent a ``Dict``: ``grid`` ``uint8 [C, H, W]`` (egocentric planes) and ``task`` (every
    agent's canonical DFA, own first: ``transitions [A, S, K]``, ``accepting [A, S]``,
    ``n_states [A]``; with a compositional sampler, every agent's conjunction, own first:
    ``transitions [A, C, S, K]``, ``accepting [A, C, S]``, ``n_states [A, C]``, ``n_conjuncts
    [A]``). ``infos[agent]`` holds ``label`` (the token under the agent, −1 for none),
    ``task_changed`` and ``success`` (the episode ended with every task accepted), as every
    rad_envs env, and ``task_finished``.

    ## State
    :meth:`state` is the world seen from above, for centralised critics: one flat ``int16``
    vector in :attr:`state_space` (a ``Box``; ``int16`` because state counts reach 256). It
    concatenates, in this order, the allocentric ``[P, H, W]`` planes (walls, walls blocking
    now, one plane per token, one per agent in index order, then per button its pressable cells
    and its doors: ``P = 2 + K + A + 2B``) and every agent's task in index order
    (``transitions [A, S, K]``, ``accepting [A, S]``, ``n_states [A]``; for conjunction tasks
    ``[A, C, ...]`` and ``n_conjuncts [A]``). :meth:`state_layout` gives each part's offset and
    shape.

    ## Rewards
    The team reward when the episode ends: 1 to every agent if every task is accepted, else 0
    (``binary_reward=False``: −1 if some task was rejected); optional ACC-MARL shaping (``gamma``).

    ## Termination
    With ``finished="act"`` (default) a finished agent keeps acting (ACC-MARL's helpers press
    buttons and hold doors for the others), so no agent leaves before the episode ends: when
    every task is finished all agents terminate, at ``max_cycles`` steps all are done (agents
    whose task finished are terminated, the others truncated), and ``infos`` says whose task
    finished meanwhile. With ``finished="stop"`` an agent terminates (and leaves ``agents``) in
    the step its task is accepted or rejected, and its body stays still until the episode ends;
    agents that left receive no later reward (the team reward goes to the agents still live).

    ## Thread safety
    ``reset``, ``step`` and ``state`` hold one lock per env, so calls from several threads run
    one at a time and leave the env as some sequential order of them would: like a Gymnasium
    env, it is not made for concurrent stepping (the order of two threads' steps is up to
    the scheduler); give each thread its own env.

    ## Registered ids
    ``pettingzoo.make("parallel", "rad/ButtonsRooms-v0")`` (and ``"aec"``), and the paper's
    layouts as ``rad/Buttons2-v0``, ``rad/Rooms2-v0``, ``rad/Buttons4-v0``, ``rad/Rooms4-v0``,
    after ``import rad_envs.pettingzoo``.
    """

    metadata = {
        "name": "buttons_rooms_v0",
        "render_modes": ["human", "rgb_array", "ansi"],
        "is_parallelizable": True,
        "render_fps": 4,
    }

    def __init__(
        self,
        layout: str | None = "2buttons_2agents",
        *,
        max_episode_steps: int | None = None,
        max_cycles: int | None = None,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        """Builds one world; ``kwargs`` are the options of ``ButtonsRoomsEngine`` (not
        ``num_envs``).
        """  # noqa: D205
        if "num_envs" in kwargs:
            raise TypeError("num_envs: a PettingZoo env is one world")
        if max_cycles is not None and max_episode_steps not in (None, max_cycles):
            raise ValueError(
                f"max_cycles / max_episode_steps: two time limits ({max_cycles} and "
                f"{max_episode_steps}); give one"
            )
        limit = max_episode_steps if max_cycles is None else max_cycles
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: expected one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.engine = ButtonsRoomsEngine(
            1, layout, max_episode_steps=100 if limit is None else limit, **kwargs
        )
        self.max_episode_steps = self.engine.max_episode_steps
        self.max_cycles = self.max_episode_steps
        self.render_mode = render_mode
        self.possible_agents = [f"agent_{i}" for i in range(self.engine.n_agents)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self.observation_spaces = {
            a: copy.deepcopy(self.engine.observation_space) for a in self.possible_agents
        }
        self.action_spaces = {a: spaces.Discrete(len(ACTIONS)) for a in self.possible_agents}
        self._actions = np.full((1, self.engine.n_agents), ACTIONS.index("noop"), np.int64)
        self._state_layout = self._layout_of_state()
        size = sum(int(np.prod(shape)) for _, shape, _ in self._state_layout.values())
        high = np.zeros(size, np.int16)
        for offset, shape, top in self._state_layout.values():
            high[offset : offset + int(np.prod(shape))] = top
        low = np.zeros(size, np.int16)
        n_states = self._state_layout["n_states"]
        low[n_states[0] : n_states[0] + int(np.prod(n_states[1]))] = 1
        self.state_space = spaces.Box(low, high, dtype=np.int16)
        self._task: dict[str, np.ndarray] | None = None
        self._lock = threading.Lock()

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        del state["_lock"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def observation_space(self, agent: str) -> spaces.Space:
        """The observation space of ``agent`` (the same object on every call)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        """The action space of ``agent`` (the same object on every call)."""
        return self.action_spaces[agent]

    def _observations(self, obs: dict[str, Any], agents: list[str]) -> dict[str, Any]:
        task = obs["task"]
        out = {}
        for a in agents:
            j = self._index[a]
            out[a] = {
                "grid": obs["grid"][0, j],
                "task": {k: v[0, j] for k, v in task.items()},
            }
        return out

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, Any], dict[str, dict]]:
        """Starts an episode (``seed`` fixes it and the episodes after it)."""
        with self._lock:
            return self._reset(seed)

    def _reset(self, seed: int | None) -> tuple[dict[str, Any], dict[str, dict]]:
        obs = self.engine.observation(self.engine.reset(seed=seed))
        self.agents = self.possible_agents[:]
        self._task = obs["task"]
        infos = {
            a: {"label": -1, "task_changed": False, "success": False, "task_finished": False}
            for a in self.agents
        }
        return self._observations(obs, self.agents), infos

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[dict, dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict]]:
        """Moves every live agent at once.

        Raises:
            ValueError: if a live agent has no action, an agent name is unknown, or an action is
                not in ``0..4``; the env is unchanged and usable.
            RuntimeError: if the episode is over (call ``reset``).
        """
        with self._lock:
            return self._step(actions)

    def _step(
        self, actions: dict[str, Any]
    ) -> tuple[dict, dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict]]:
        if not self.agents:
            raise RuntimeError("step: the episode is over (no live agents); call reset()")
        if not isinstance(actions, dict):
            raise TypeError(f"actions: expected a dict agent -> action, got {type(actions)}")
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise ValueError(
                f"actions: unknown agents {unknown}; agents are {self.possible_agents}"
            )
        missing = [a for a in self.agents if a not in actions or actions[a] is None]
        if missing:
            raise ValueError(f"actions: no action for live agents {missing}")
        acts = self._actions
        acts.fill(4)  # agents that left stand still (and the engine ignores them in "stop")
        for a in self.agents:
            x = actions[a]
            if isinstance(x, bool | float) or not isinstance(x, int | np.integer):
                x = np.asarray(x)
                if x.shape != () or x.dtype.kind not in "iu":
                    raise ValueError(f"actions: {a} must be an int in 0..4, got {actions[a]!r}")
            acts[0, self._index[a]] = int(x)
        out = self.engine.step(acts, "disabled")
        obs = self.engine.observation(out)
        self._task = obs["task"]
        rewards, term, trunc = out["reward"], out["terminated"], out["truncated"]
        live = self.agents
        ended = bool(out["env_terminated"][0] or out["env_truncated"][0])
        stop = self.engine.finished == "stop"
        terminations, truncations, rews, infos = {}, {}, {}, {}
        for a in live:
            j = self._index[a]
            done_task = bool(term[0, j])
            if stop or ended:
                terminations[a] = done_task
                truncations[a] = bool(trunc[0, j]) or (ended and not done_task)
            else:
                terminations[a] = truncations[a] = False
            rews[a] = float(rewards[0, j])
            infos[a] = {
                "label": int(out["label"][0, j]),
                "task_changed": bool(out["task_changed"][0, j]),
                "success": bool(out["success"][0]),
                "task_finished": done_task,
            }
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        return self._observations(obs, live), rews, terminations, truncations, infos

    def render(self) -> str | np.ndarray | None:
        """Renders in ``render_mode``: ``ansi`` text, an ``rgb_array`` image, or ``human`` (prints
        the text and returns None).
        """  # noqa: D205
        if self.render_mode is None:
            logger.warn("render: no render_mode was given at construction")
            return None
        if self.render_mode == "rgb_array":
            return self.engine.render_rgb(0)
        text = self.engine.render_ansi(0)
        if self.render_mode == "ansi":
            return text
        print(text)
        return None

    def close(self) -> None:
        """Nothing to release."""

    def _layout_of_state(self) -> dict[str, tuple[int, tuple[int, ...], int]]:
        e = self.engine
        h, w = e.grid_shape
        a, s, k, b = e.n_agents, e.max_states, e.n_tokens, e.n_buttons
        rows = (a,) if e.max_conjuncts is None else (a, e.max_conjuncts)
        parts = [
            ("planes", (2 + k + a + 2 * b, h, w), 1),
            ("transitions", (*rows, s, k), s - 1),
            ("accepting", (*rows, s), 1),
            ("n_states", rows, s),
        ]
        if e.max_conjuncts is not None:
            parts.append(("n_conjuncts", (a,), e.max_conjuncts))
        out, offset = {}, 0
        for name, shape, top in parts:
            out[name] = (offset, shape, top)
            offset += int(np.prod(shape))
        return out

    def state_layout(self) -> dict[str, tuple[int, tuple[int, ...]]]:
        """Where each part of :meth:`state` lies: ``{name: (offset, shape)}`` for ``planes``,
        ``transitions``, ``accepting`` and ``n_states`` (and ``n_conjuncts`` for conjunction
        tasks).
        """  # noqa: D205
        return {name: (off, shape) for name, (off, shape, _) in self._state_layout.items()}

    def state(self) -> np.ndarray:
        """The world seen from above, as one flat ``int16`` vector (see the class docs).

        Raises:
            gymnasium.error.ResetNeeded: Before the first reset.
        """
        with self._lock:
            return self._state()

    def _state(self) -> np.ndarray:
        if self._task is None:
            from gymnasium.error import ResetNeeded

            raise ResetNeeded("state: call reset() first")
        e = self.engine
        st, lay = e.state(0), e.static_layout()
        k, a = e.n_tokens, e.n_agents
        planes = np.zeros(self._state_layout["planes"][1], np.uint8)
        planes[0] = lay["walls"]
        planes[1] = st["blocking"]
        for t, cells in enumerate(st["tokens"]):
            planes[2 + t][tuple(cells.T)] = 1
        for j, (r, c) in enumerate(st["positions"]):
            planes[2 + k + j, r, c] = 1
        for btn, (cells, doors) in enumerate(zip(lay["buttons"], lay["doors"], strict=True)):
            planes[2 + k + a + 2 * btn][tuple(cells.T)] = 1
            planes[2 + k + a + 2 * btn][tuple(doors.T)] = 0
            planes[2 + k + a + 2 * btn + 1][tuple(doors.T)] = 1
        # Agent 0's task arrays list every agent's task in index order (its own comes first).
        task = {name: v[0, 0] for name, v in self._task.items()}
        keys = [k for k in ("transitions", "accepting", "n_states", "n_conjuncts") if k in task]
        return np.concatenate([planes.ravel(), *(task[k].ravel() for k in keys)]).astype(np.int16)


def parallel_env(**kwargs: Any) -> ButtonsRoomsEnv:
    """The parallel env (see :class:`ButtonsRoomsEnv` for the options)."""
    return ButtonsRoomsEnv(**kwargs)


def raw_env(**kwargs: Any) -> AECEnv:
    """The AEC env without the order-enforcing wrapper (PettingZoo's ``parallel_to_aec``)."""
    return parallel_to_aec_wrapper(ButtonsRoomsEnv(**kwargs))


def env(**kwargs: Any) -> AECEnv:
    """The AEC env: PettingZoo's standard conversion ``parallel_to_aec(parallel_env(...))``."""
    return parallel_to_aec(ButtonsRoomsEnv(**kwargs))
