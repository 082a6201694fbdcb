"""Per-env adapters: what a recording shows of each rad_envs env, read from its state.

An :class:`Adapter` turns one env's observation and state into a :class:`Frame` after a reset
and after every step: the map as class ids (world coordinates, not the agent-centred view),
each agent's cell, the label each agent read, each task DFA as observed, the rewards, and the
events only the env knows of (a door opened, a collision). The recorder
(:mod:`rad_envs.rerun.log`) does the rest, the same way for every env: DFA graphs and their
current states, paths, returns, event lines, files.

Adapters read the env through its public inspection methods (``letter_map``/``agent_pos``,
``state``/``static_layout``, the observation itself), so they cost nothing unless a recorder
calls them. They import no rerun: the classes of the map are plain ``(id, name, rgb)`` tuples.

To support a new env, subclass :class:`Adapter` and add a line to :data:`_ADAPTERS`.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

#: ``(class id, name, (r, g, b))``: one entry of the map's annotation context.
ClassInfo = tuple[int, str, tuple[int, int, int]]

_EMPTY = (0, "empty", (245, 245, 245))

# Ten well separated colours (matplotlib's tab10), as the buttons-and-rooms renderer uses.
_TAB10 = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)
# Agents: dark, saturated colours that stand out on the pale map.
_AGENT_COLOURS = (
    (20, 20, 20),
    (200, 0, 120),
    (0, 90, 200),
    (230, 120, 0),
    (0, 140, 70),
    (110, 40, 170),
)


class Task:
    """A task as observed: a DFA, or a conjunction of DFAs (its conjuncts in canonical order).

    A DFA is the canonical DFA of the remaining task (state 0 is current). A conjunction is
    what ``rad_envs.spaces.conjunction_space`` holds: ``n_conjuncts`` conjuncts, each such a
    DFA (:meth:`conjunct`). Wraps the padded arrays without copying (``row``: the task at that
    index of arrays with a leading dimension, e.g. every agent's task); the unpadded arrays are
    cut only when asked for (the recorder usually needs the state counts alone).
    """

    __slots__ = ("_task", "_at")

    def __init__(self, task: Any, row: int | None = None) -> None:
        self._task = task
        self._at: tuple[int, ...] = () if row is None else (row,)

    @classmethod
    def from_obs(cls, task: Any, row: int | None = None) -> Task:
        """From a mapping with ``transitions``, ``accepting`` and ``n_states`` (and
        ``n_conjuncts`` for a conjunction).
        """  # noqa: D205
        return cls(task, row)

    def _get(self, key: str) -> np.ndarray:
        v = np.asarray(self._task[key])
        return v[self._at] if self._at else v

    @property
    def is_conjunction(self) -> bool:
        """Whether the task is a conjunction (the observation has ``n_conjuncts``)."""
        return len(self._at) <= 1 and "n_conjuncts" in self._task

    @property
    def n_conjuncts(self) -> int:
        """Number of conjuncts (a conjunction)."""
        return int(self._get("n_conjuncts"))

    def conjunct(self, c: int) -> Task:
        """Conjunct ``c`` of a conjunction, as a DFA."""
        out = Task(self._task)
        out._at = (*self._at, c)
        return out

    @property
    def sizes(self) -> list[int]:
        """The state count of each conjunct (a conjunction)."""
        return self._get("n_states")[: self.n_conjuncts].tolist()

    @property
    def max_states(self) -> int:
        """The padded state capacity ``S``."""
        return int(self._get("accepting").shape[-1])

    @property
    def n_states(self) -> int:
        """Number of states (a DFA)."""
        return int(self._get("n_states"))

    @property
    def transitions(self) -> np.ndarray:
        """``[n, K]`` next states (a DFA)."""
        return self._get("transitions")[: self.n_states]

    @property
    def accepting(self) -> np.ndarray:
        """``bool [n]`` (a DFA)."""
        return self._get("accepting")[: self.n_states]


class Frame:
    """What an adapter reads of one env after a reset (step 0) or a step.

    Attributes:
        tasks: One :class:`Task` per task name (None: not observed now, e.g. an agent that
            left; the recorder keeps its last state).
        tokens: Per task, the token that progressed it in this step (-1: none). Empty at reset.
        rewards: Per reward stream (``Adapter.reward_names``), floats; None at reset.
        grid: The map as class ids ``uint8 [H, W]``, or None when it did not change (always
            given at reset by grid envs).
        positions: Agent cells ``int [A, 2]`` (or one ``(row, col)`` for a single agent),
            world coordinates. Kept as given: pass arrays nothing will overwrite.
        labels: Per agent, the token read after the move (-1: none); None for envs without a
            map.
        events: ``(level, text)`` lines only the env knows of (doors, collisions).
        values: Extra per-step integers to log (e.g. the action), name → value.
    """

    __slots__ = ("tasks", "tokens", "rewards", "grid", "positions", "labels", "events", "values")

    def __init__(
        self,
        tasks: list[Task | None],
        tokens: Sequence[int] = (),
        rewards: Sequence[float] | np.ndarray | None = None,
        grid: np.ndarray | None = None,
        positions: Any = None,
        labels: Sequence[int] | np.ndarray | None = None,
        events: Sequence[tuple[str, str]] = (),
        values: dict[str, int] | None = None,
    ) -> None:
        self.tasks, self.tokens, self.rewards, self.grid = tasks, tokens, rewards, grid
        self.positions, self.labels, self.events = positions, labels, events
        self.values = {} if values is None else values


class Adapter:
    """How one env is drawn: names, map classes, and the :class:`Frame` of each step.

    Attributes:
        env_name: A readable name of the env (the recording's description).
        agents: Agent names, the entity names of their points, paths and labels (empty: no
            map).
        task_names: One name per task DFA (one per agent, or ``left``/``right``).
        reward_names: One name per reward series.
        token_names: The name of each token (letters, token digits).
        classes: The map's annotation classes (class 0 is the empty cell).
        agent_classes: The class id of each agent (its colour and name in the map view).
        grid_shape: ``(H, W)`` of the map, or None for envs without one.
        plays_word: The tokens form a word worth showing (the bisimulation game).
        max_conjuncts: The conjunct capacity ``C`` when the tasks are conjunctions of DFAs
            (each conjunct drawn as its own graph), None for single DFAs.
    """

    env_name: str = "env"
    agents: tuple[str, ...] = ()
    task_names: tuple[str, ...] = ("task",)
    reward_names: tuple[str, ...] = ("reward",)
    token_names: tuple[str, ...] = ()
    classes: list[ClassInfo] = []
    agent_classes: tuple[int, ...] = ()
    grid_shape: tuple[int, int] | None = None
    plays_word: bool = False
    max_conjuncts: int | None = None

    def start(self, obs: Any, info: dict[str, Any]) -> Frame:
        """The frame right after a reset (``obs``, ``info``: this env's, not batched)."""
        raise NotImplementedError

    def step(
        self,
        action: Any,
        obs: Any,
        reward: Any,
        terminated: Any,
        truncated: Any,
        info: dict[str, Any],
        *,
        final: bool = False,
    ) -> Frame:
        """The frame after a step.

        ``final=True`` says that the env was already reset in this same step (a vector env in
        ``SAME_STEP`` mode): ``obs``/``info`` are then the final ones from ``infos``, and the env's
        state is the next episode's, so the adapter must not read positions from it.
        """
        raise NotImplementedError


# --- LetterWorld -------------------------------------------------------------------------------


class LetterAdapter(Adapter):
    """``RadLetter-v0``: letters on a torus, one agent; env ``index`` of a batch.

    Map classes: 0 empty, ``1 + l`` letter ``l`` (the env's render colours), then the agent.
    """

    def __init__(self, engine: Any, index: int = 0) -> None:
        from rad_envs.engines.letter import ACTION_DELTAS, LETTERS, palette

        n_letters, grid_size = engine.n_letters, engine.grid_size
        self._maps = lambda: engine.cells()[index]
        self._position = lambda: engine.agents()[index]
        self._deltas = np.array(ACTION_DELTAS)
        self.env_name = "RadLetter-v0"
        self.agents = ("agent",)
        self.task_names = ("task",)
        self.reward_names = ("reward",)
        self.token_names = tuple(LETTERS[:n_letters])
        colours = palette(n_letters)
        self.classes = [_EMPTY] + [
            (1 + k, f"letter {LETTERS[k]}", tuple(int(x) for x in colours[k]))
            for k in range(n_letters)
        ]
        self.agent_classes = (1 + n_letters,)
        self.classes.append((1 + n_letters, "agent", _AGENT_COLOURS[0]))
        self.grid_shape = (grid_size, grid_size)
        self.max_conjuncts = engine.max_conjuncts
        self._pos = np.zeros(2, np.int64)

    def start(self, obs: Any, info: dict[str, Any]) -> Frame:
        """Map, agent cell and task after a reset."""
        self._pos = np.array(self._position(), np.int64)
        grid = (self._maps().astype(np.int16) + 1).astype(np.uint8)  # letter -1 (none) -> 0
        return Frame([Task(obs["task"])], grid=grid, positions=self._pos, labels=(-1,))

    def step(self, action, obs, reward, terminated, truncated, info, *, final=False) -> Frame:
        """The agent's new cell, the letter it read and the task (the map does not change)."""
        a = int(action)
        if final:  # the env already holds the next episode: every move succeeds on a torus
            self._pos = (np.asarray(self._pos) + self._deltas[a]) % self.grid_shape[0]
        else:
            self._pos = self._position()  # a fresh array from the env: safe to keep
        label = int(info.get("label", -1))
        return Frame(
            [Task(obs["task"])],
            (label,),
            (float(reward),),
            positions=self._pos,
            labels=(label,),
            values={"action": a},
        )


# --- buttons and rooms (RadToken-v0 and the PettingZoo env) --------------------------------------


class ButtonsAdapter(Adapter):
    """Buttons-and-rooms worlds (``RadToken-v0``, ``rad_envs.pettingzoo.buttons_rooms_v0``).

    Map classes: 0 empty, 1 wall, 2 closed door, 3 open door, then one class per button
    (``button a``, …), one per token (``token 0``, …), one per agent. Events: a door opening or
    closing, and a collision (an agent's move onto a free cell cancelled by another agent).
    """

    WALL, DOOR_CLOSED, DOOR_OPEN = 1, 2, 3

    def __init__(
        self,
        world: Any,
        agents: tuple[str, ...],
        *,
        index: int = 0,
        env_name: str = "buttons_rooms_v0",
    ) -> None:
        from rad_envs.engines.buttons_rooms import ACTIONS

        self._world, self._i = world, index
        self._action_names = ACTIONS
        self._deltas = np.array([(1, 0), (0, 1), (-1, 0), (0, -1), (0, 0)])  # dfa-gym order
        self.env_name = env_name
        self.agents = agents
        self.task_names = agents if len(agents) > 1 else ("task",)
        self.reward_names = agents if len(agents) > 1 else ("reward",)
        self.grid_shape = tuple(world.grid_shape)
        self.max_conjuncts = world.max_conjuncts
        n_b, n_t = world.n_buttons, world.n_tokens
        self.token_names = tuple(str(k) for k in range(n_t))
        self.classes = [
            _EMPTY,
            (self.WALL, "wall", (64, 64, 64)),
            (self.DOOR_CLOSED, "door closed", (139, 90, 43)),
            (self.DOOR_OPEN, "door open", (222, 196, 160)),
        ]
        self._button0 = 4
        for b in range(n_b):
            colour = _TAB10[(b + 5) % len(_TAB10)]
            self.classes.append((self._button0 + b, f"button {chr(ord('a') + b)}", colour))
        self._token0 = self._button0 + n_b
        for k in range(n_t):
            self.classes.append((self._token0 + k, f"token {k}", _TAB10[k % len(_TAB10)]))
        agent0 = self._token0 + n_t
        self.agent_classes = tuple(agent0 + j for j in range(len(agents)))
        for j, name in enumerate(agents):
            self.classes.append((agent0 + j, name, _AGENT_COLOURS[j % len(_AGENT_COLOURS)]))
        layout = world.static_layout()
        self._walls = np.asarray(layout["walls"], bool)
        self._buttons = [np.asarray(b, np.int64).reshape(-1, 2) for b in layout["buttons"]]
        # Every door cell at once: (row, col) and its button.
        doors = [np.asarray(d, np.int64).reshape(-1, 2) for d in layout["doors"]]
        self._door_rc = np.concatenate(doors + [np.zeros((0, 2), np.int64)])
        self._door_of = np.concatenate(
            [np.full(len(d), b) for b, d in enumerate(doors)] + [np.zeros(0, np.int64)]
        )
        self._hw = np.array(self.grid_shape)
        self._stop = world.finished == "stop"
        self._grid = np.zeros(self.grid_shape, np.uint8)
        self._blocking = np.zeros(self.grid_shape, bool)
        self._doors_closed = np.zeros(len(self._door_rc), bool)
        self._pos = np.zeros((len(agents), 2), np.int64)
        self._finished = np.zeros(len(agents), bool)

    def _paint_doors(self) -> None:
        r, c = self._door_rc[:, 0], self._door_rc[:, 1]
        self._grid[r, c] = np.where(self._doors_closed, self.DOOR_CLOSED, self.DOOR_OPEN)

    def start(self, obs: Any, info: dict[str, Any]) -> Frame:
        """Walls, doors, buttons and this episode's tokens; agent cells; every task."""
        st = self._world.state(self._i)
        grid = np.zeros(self.grid_shape, np.uint8)
        grid[self._walls] = self.WALL
        for b, cells in enumerate(self._buttons):
            if len(cells):
                grid[cells[:, 0], cells[:, 1]] = self._button0 + b
        for k, cells in enumerate(st["tokens"]):
            cells = np.asarray(cells).reshape(-1, 2)
            if len(cells):
                grid[cells[:, 0], cells[:, 1]] = self._token0 + k
        self._grid = grid
        self._blocking = np.asarray(st["blocking"], bool)
        self._doors_closed = self._blocking[self._door_rc[:, 0], self._door_rc[:, 1]]
        self._paint_doors()
        self._pos = np.asarray(st["positions"], np.int64)
        self._finished = np.asarray(st["finished"], bool)
        return Frame(
            self._tasks(obs),
            grid=self._grid.copy(),
            positions=self._pos,
            labels=(-1,) * len(self.agents),
        )

    def _tasks(self, obs: Any) -> list[Task | None]:
        if len(self.agents) == 1:  # RadToken-v0: one agent, its own task
            return [Task(obs["task"])]
        # PettingZoo: each live agent observes every task, its own first (row 0).
        return [Task(obs[a]["task"], 0) if a in obs else None for a in self.agents]

    def step(self, action, obs, reward, terminated, truncated, info, *, final=False) -> Frame:
        """New cells, labels, tasks, doors (an image row only when one changed), collisions."""
        if len(self.agents) == 1:
            actions = [int(action)]
            labels = (int(info.get("label", -1)),)
            rewards = (float(reward),)
            values = {"action": actions[0]}
        else:
            actions = [int(action.get(a, 4)) for a in self.agents]
            labels = tuple(int(info[a]["label"]) if a in info else -1 for a in self.agents)
            rewards = tuple(float(reward.get(a, 0.0)) for a in self.agents)
            values = {f"{a}_action": x for a, x in zip(self.agents, actions, strict=True)}
        if final:
            # The env already holds the next episode. A move is judged by the cells that blocked
            # before the step (docs/semantics.md); RadToken-v0, the only one of these worlds
            # whose vector env autoresets, has one agent, so no collision.
            acts = np.array(actions)
            target = (self._pos + self._deltas[acts]) % self._hw
            blocked = self._blocking[target[:, 0], target[:, 1]]
            self._pos = np.where(blocked[:, None], self._pos, target)
            return Frame(
                self._tasks(obs), labels, rewards, positions=self._pos, labels=labels, values=values
            )
        st = self._world.state(self._i)  # fresh arrays: kept without copies
        pos = st["positions"]
        blocking = st["blocking"]
        events: list[tuple[str, str]] = []
        # A move onto a cell that did not block before the step, cancelled: another agent.
        moved = (pos != self._pos).any(1)
        acts = np.array(actions)
        target = (self._pos + self._deltas[acts]) % self._hw
        stuck = (acts < 4) & ~moved & ~self._blocking[target[:, 0], target[:, 1]]
        if self._stop:
            stuck &= ~self._finished
        for j in np.flatnonzero(stuck):
            name = self._action_names[actions[j]]
            events.append(("WARN", f"{self.agents[j]}: collision, move {name} blocked"))
        grid = None
        closed = blocking[self._door_rc[:, 0], self._door_rc[:, 1]]
        if (closed != self._doors_closed).any():
            for b in np.unique(self._door_of[closed != self._doors_closed]):
                shut = closed[self._door_of == b].any()
                events.append(
                    ("INFO", f"door {chr(ord('a') + b)} {'closed' if shut else 'opened'}")
                )
            self._doors_closed = closed
            self._paint_doors()
            grid = self._grid.copy()
        self._blocking = blocking
        self._pos = pos
        self._finished = st["finished"]
        return Frame(
            self._tasks(obs),
            labels,
            rewards,
            grid=grid,
            positions=pos,
            labels=labels,
            events=events,
            values=values,
        )


# --- the bisimulation game ----------------------------------------------------------------------


class BisimAdapter(Adapter):
    """``RadBisim-v0``: two DFAs, one token played in both at every step; no map."""

    def __init__(self, n_tokens: int, max_conjuncts: int | None = None) -> None:
        self.env_name = "RadBisim-v0"
        self.agents = ()
        self.task_names = ("left", "right")
        self.reward_names = ("reward",)
        self.token_names = tuple(str(k) for k in range(n_tokens))
        self.classes = []
        self.grid_shape = None
        self.plays_word = True
        self.max_conjuncts = max_conjuncts

    def start(self, obs: Any, info: dict[str, Any]) -> Frame:
        """Both DFAs of the new pair."""
        return Frame(tasks=[Task.from_obs(obs["left"]), Task.from_obs(obs["right"])])

    def step(self, action, obs, reward, terminated, truncated, info, *, final=False) -> Frame:
        """The token played progresses both DFAs."""
        a = int(action)
        return Frame(
            tasks=[Task.from_obs(obs["left"]), Task.from_obs(obs["right"])],
            tokens=[a, a],
            rewards=np.array([reward], np.float64),
            values={"token": a},
        )


# --- lookup ------------------------------------------------------------------------------------


def _letter(env: Any, index: int | None) -> Adapter:
    return LetterAdapter(env.engine, 0 if index is None else index)


def _token(env: Any, index: int | None) -> Adapter:
    return ButtonsAdapter(env.engine, ("agent",), env_name="RadToken-v0", index=index or 0)


def _buttons_rooms(env: Any, index: int | None) -> Adapter:
    return ButtonsAdapter(env.engine, tuple(env.possible_agents))


def _bisim(env: Any, index: int | None) -> Adapter:
    return BisimAdapter(int(env.n_tokens), env.max_conjuncts)


#: ``(module, class name, factory(unwrapped env, index or None))``. Only modules already
#: imported are looked at: an env can only be an instance of a class whose module is loaded.
_ADAPTERS: list[tuple[str, str, Callable[[Any, int | None], Adapter]]] = [
    ("rad_envs.envs.letter", "LetterEnv", _letter),
    ("rad_envs.envs.letter_vector", "LetterVectorEnv", _letter),
    ("rad_envs.envs.token", "TokenEnv", _token),
    ("rad_envs.envs.token", "TokenVectorEnv", _token),
    ("rad_envs.pettingzoo.buttons_rooms", "ButtonsRoomsEnv", _buttons_rooms),
    ("rad_envs.envs.bisim", "BisimEnv", _bisim),
    ("rad_envs.envs.bisim", "BisimVectorEnv", _bisim),
]


def adapter_for(env: Any, index: int | None = None) -> Adapter:
    """The adapter of ``env`` (wrappers are looked through); ``index`` picks a vector env's env.

    Vector envs: the rad_envs native ones, or a ``SyncVectorEnv`` of rad_envs envs.

    Raises:
        TypeError: For an env that no adapter knows (the message lists those known).
    """
    base = getattr(env, "unwrapped", env)
    if index is not None and isinstance(base, gym.vector.SyncVectorEnv | gym.vector.AsyncVectorEnv):
        if isinstance(base, gym.vector.AsyncVectorEnv):
            raise TypeError("env: an AsyncVectorEnv's envs live in other processes; use sync")
        return adapter_for(base.envs[index])  # its sub-env holds the state
    for module, name, factory in _ADAPTERS:
        mod = sys.modules.get(module)
        cls = getattr(mod, name, None) if mod is not None else None
        if cls is not None and isinstance(base, cls):
            return factory(base, index)
    known = ", ".join(name for _, name, _ in _ADAPTERS)
    raise TypeError(
        f"env: no rerun adapter for {type(base).__name__}; known envs: {known} "
        "(subclass rad_envs.rerun.Adapter and pass adapter=... for others)"
    )
