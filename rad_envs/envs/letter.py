"""LetterWorld (``RadLetter-v0``): the LTL2Action / cDFA grid world with a DFA task.

:class:`LetterEnv` is the single Gymnasium env; :class:`~rad_envs.envs.LetterVectorEnv` steps
``N`` of them in one Rust call. Both run on ``rad_envs._core.LetterVec``; the helpers here
(options, spaces, rendering) are shared by them and by the torchrl adapter.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rad_envs import _core
from rad_envs._core import DFA
from rad_envs.samplers import (
    ListSampler,
    ParitySampler,
    RADSampler,
    ReachAvoidRedemptionSampler,
    ReachAvoidSampler,
    ReachSampler,
    Sampler,
)
from rad_envs.spaces import task_space

#: Action names, in action order (LTL2Action's: up, down, left, right).
ACTIONS = ("up", "down", "left", "right")
#: ``(row, col)`` offset of each action.
ACTION_DELTAS = ((-1, 0), (1, 0), (0, -1), (0, 1))
#: Letter names: letter ``l`` is ``LETTERS[l]``.
LETTERS = "abcdefghijklmnopqrstuvwxyz"

_FAMILIES = {
    "rad": RADSampler,
    "reach": ReachSampler,
    "reach_avoid": ReachAvoidSampler,
    "parity": ParitySampler,
    "reach_avoid_redemption": ReachAvoidRedemptionSampler,
}


def resolve_sampler(sampler: Any, n_letters: int) -> Sampler:
    """The task sampler for ``sampler``, an option of every LetterWorld constructor.

    Args:
        sampler: ``None`` (RAD over the letters), a family name (``"rad"``, ``"reach"``,
            ``"reach_avoid"``, ``"parity"``, ``"reach_avoid_redemption"``, with that family's
            defaults over ``n_letters`` tokens), a :class:`~rad_envs.Sampler`, one fixed
            :class:`~rad_envs.DFA`, or a sequence of DFAs (drawn uniformly).
        n_letters: The number of letters, i.e. the tasks' alphabet.

    Raises:
        TypeError: For any other kind of value.
        ValueError: For an unknown family name or an empty list.
    """
    if sampler is None:
        sampler = "rad"
    if isinstance(sampler, str):
        if sampler not in _FAMILIES:
            raise ValueError(
                f"sampler: unknown family {sampler!r}; expected one of {', '.join(_FAMILIES)}"
            )
        return _FAMILIES[sampler](n_tokens=n_letters)
    if isinstance(sampler, Sampler):
        return sampler
    if isinstance(sampler, DFA):
        return ListSampler([sampler])
    if isinstance(sampler, Sequence) and all(isinstance(d, DFA) for d in sampler):
        if not sampler:
            raise ValueError("sampler: the list of DFAs is empty")
        return ListSampler(sampler)
    raise TypeError(
        "sampler: expected None, a family name, a rad_envs.Sampler, a DFA or a list of DFAs, "
        f"got {type(sampler).__name__}"
    )


def _int(name: str, value: Any) -> int:
    if isinstance(value, bool | np.bool_):
        raise TypeError(f"{name}: expected an int, got a bool")
    try:
        return operator.index(value)
    except TypeError:
        raise TypeError(f"{name}: expected an int, got {type(value).__name__}") from None


def check_seed(seed: Any) -> None:
    """Raises ``ValueError`` for a negative seed (before Gymnasium's own, less clear, error)."""
    seeds = np.ravel(np.asarray(seed, dtype=object)) if seed is not None else ()
    for s in seeds:
        if isinstance(s, int | np.integer) and not isinstance(s, bool) and s < 0:
            raise ValueError(f"seed: must be >= 0, got {s}")


def make_core(
    num_envs: int,
    *,
    grid_size: int = 7,
    n_letters: int = 12,
    repeats: int = 2,
    fixed_map: bool = True,
    max_episode_steps: int = 75,
    sampler: Any = None,
    max_states: int | None = None,
    first_index: int = 0,
) -> _core.LetterVec:
    """Builds the Rust batch behind every LetterWorld front end, checking the option types."""
    if not isinstance(fixed_map, bool | np.bool_):
        raise TypeError(f"fixed_map: expected a bool, got {type(fixed_map).__name__}")
    ints = dict(
        num_envs=num_envs,
        grid_size=grid_size,
        n_letters=n_letters,
        repeats=repeats,
        max_episode_steps=max_episode_steps,
        first_index=first_index,
    )
    ints = {k: _int(k, v) for k, v in ints.items()}
    if max_states is not None:
        max_states = _int("max_states", max_states)
    if not 1 <= ints["n_letters"] <= len(LETTERS):
        raise ValueError(f"n_letters: must be in 1..={len(LETTERS)}, got {ints['n_letters']}")
    task_sampler = resolve_sampler(sampler, ints["n_letters"])
    n = ints.pop("num_envs")
    return _core.LetterVec(
        n, task_sampler._core, fixed_map=bool(fixed_map), max_states=max_states, **ints
    )


def observation_space(core: _core.LetterVec) -> spaces.Dict:
    """The single-env observation space: ``grid`` (one-hot, channel-first) and ``task``."""
    g = core.grid_size
    return spaces.Dict(
        {
            "grid": spaces.Box(0, 1, (core.n_channels, g, g), dtype=np.uint8),
            "task": task_space(core.max_states, core.n_letters),
        }
    )


def _palette(n: int) -> np.ndarray:
    """``n`` distinct saturated colours (evenly spaced hues)."""
    h = np.arange(n) / max(n, 1)
    k = (np.array([5.0, 3.0, 1.0])[None, :] + h[:, None] * 6) % 6
    rgb = 1 - np.clip(np.minimum(k, 4 - k), 0, 1) * 0.75
    return (rgb * 255).astype(np.uint8)


# A 3x5 font for the letters (uppercase shapes read best at this size).
_FONT = dict(
    zip(
        LETTERS,
        (
            "010101111101101",
            "110101110101110",
            "011100100100011",
            "110101101101110",
            "111100110100111",
            "111100110100100",
            "011100101101011",
            "101101111101101",
            "111010010010111",
            "001001001101010",
            "101101110101101",
            "100100100100111",
            "101111111101101",
            "110101101101101",
            "010101101101010",
            "110101110100100",
            "010101101110011",
            "110101110101101",
            "011100010001110",
            "111010010010010",
            "101101101101111",
            "101101101101010",
            "101101111111101",
            "101101010101101",
            "101101010010010",
            "111001010100111",
        ),
        strict=True,
    )
)


def render_rgb(cells: np.ndarray, agent: tuple[int, int], tile: int = 24) -> np.ndarray:
    """An RGB image (``uint8 [G*tile, G*tile, 3]``) of one map in world coordinates.

    Letter cells are coloured by letter and carry its glyph; the agent is a black frame.
    """
    g = cells.shape[0]
    n = int(cells.max()) + 1 if cells.size else 0
    colours = _palette(max(n, 1))
    img = np.full((g * tile, g * tile, 3), 255, np.uint8)
    s = max(tile // 8, 1)  # glyph pixel size
    for r in range(g):
        for c in range(g):
            y, x = r * tile, c * tile
            img[y : y + tile, x, :] = img[y, x : x + tile, :] = 200  # grid lines
            letter = int(cells[r, c])
            if letter >= 0:
                img[y + 1 : y + tile, x + 1 : x + tile] = colours[letter]
                glyph = np.array([int(b) for b in _FONT[LETTERS[letter]]]).reshape(5, 3)
                oy, ox = y + (tile - 5 * s) // 2, x + (tile - 3 * s) // 2
                mask = np.kron(glyph, np.ones((s, s), int)).astype(bool)
                img[oy : oy + 5 * s, ox : ox + 3 * s][mask] = 0
    r, c = agent
    y, x, w = r * tile, c * tile, max(tile // 8, 2)
    img[y : y + tile, x : x + w] = img[y : y + tile, x + tile - w : x + tile] = 0
    img[y : y + w, x : x + tile] = img[y + tile - w : y + tile, x : x + tile] = 0
    return img


def render_ansi(cells: np.ndarray, agent: tuple[int, int], task: DFA, elapsed: int) -> str:
    """A text picture: letters, ``.`` for empty cells, the agent in brackets; then the task."""
    rows = []
    for r in range(cells.shape[0]):
        row = []
        for c in range(cells.shape[1]):
            ch = LETTERS[cells[r, c]] if cells[r, c] >= 0 else "."
            row.append(f"[{ch}]" if (r, c) == tuple(agent) else f" {ch} ")
        rows.append("".join(row))
    word = task.shortest_accepting_word()
    plan = "".join(LETTERS[t] for t in word) if word is not None else "none"
    rows.append(f"step {elapsed}; task: {task.n_states} states, shortest accepted word: {plan}")
    return "\n".join(rows) + "\n"


class LetterEnv(gym.Env):
    """LetterWorld with a DFA task: the cDFA paper's ``Letter-7x7-v3`` (LTL2Action's grid).

    ## Description
    A 7×7 torus holds the letters a–l, each on two cells. The agent starts every episode at
    the top-left cell (0, 0), which holds no letter; walking off an edge brings it back on the
    opposite one. Every map is drawn so that each cell can be reached from the start by a path
    that crosses no letter (LTL2Action's validity check), and the map is kept for every episode
    of a seed (``fixed_map=True``, as in the paper) or redrawn at every reset
    (``fixed_map=False``). A task DFA over the letters is drawn at each reset (RAD by default);
    after every move the letter under the agent, if any, progresses it (canonical form).

    This is the LTL2Action / cDFA LetterWorld, not dfa-gym's ``TokenEnv`` (agent at a random
    start, agent-at-origin view, five actions) nor the older token-env.

    ## Action Space
    ``Discrete(4)`` (LTL2Action's order):

    | Num | Name  | Action        |
    |-----|-------|---------------|
    | 0   | up    | row − 1       |
    | 1   | down  | row + 1       |
    | 2   | left  | column − 1    |
    | 3   | right | column + 1    |

    ## Observation
    A ``Dict``:

    - ``"grid"``: ``uint8 [C, G, G]`` one-hot, channel-first (ready for ``torch.nn.Conv2d``),
      ``C = n_letters + 1``: channel ``l`` marks the cells of letter ``l`` (a = 0), the last
      channel the agent. The view is agent-centred: the agent is always at the centre
      ``(G // 2, G // 2)`` and view cell ``(i, j)`` shows world cell
      ``((row + i − G//2) mod G, (col + j − G//2) mod G)``.
    - ``"task"``: the current task as its canonical DFA padded to ``max_states``
      (:func:`rad_envs.spaces.task_space`): ``transitions uint8 [S, n_letters]``,
      ``accepting bool [S]``, ``n_states int64 []``.

    ## Rewards
    +1 when the task becomes accepting, −1 when it becomes rejecting (no accepted word
    remains), 0 otherwise; only a change of the task can be rewarded.

    ## Termination
    ``terminated`` when the task becomes accepting or rejecting. ``truncated`` on step
    ``max_episode_steps`` (75), also if the task ended on that step. LTL2Action ends after
    ``timeout + 1 = 76`` steps (``time > timeout``); we read 75 as Gymnasium does, so an episode
    has at most 75 steps (pass ``max_episode_steps=76`` for the original count). ``gym.make``'s
    own ``max_episode_steps`` argument only changes Gymnasium's ``TimeLimit`` wrapper, which can
    shorten episodes but not lengthen them; pass the option to the constructor (or
    ``gym.make_vec``) to change the env's limit.

    ## Info
    ``label`` (the letter index under the agent after the move, −1 for none) and
    ``task_changed`` on every step; at the end of an episode also ``episode_return``,
    ``episode_length`` and ``success`` (the task was accepted). ``reset`` returns ``{}``.

    ## Seeding
    ``reset(seed=s)`` seeds the env from ``rad_envs`` stream ``env_index`` of ``s`` (see
    :class:`~rad_envs.envs.LetterVectorEnv`); with ``env_index=i`` this env replays env ``i``
    of a vector env reset with the same seed. The fixed map depends on ``s`` alone.

    ## Arguments
    ``grid_size`` (odd, 7), ``n_letters`` (12), ``repeats`` (2), ``fixed_map`` (True),
    ``max_episode_steps`` (75), ``sampler`` (see :func:`resolve_sampler`; RAD), ``max_states``
    (the task capacity; default: the sampler's largest DFA, 10 for RAD), ``render_mode``
    (``"rgb_array"`` or ``"ansi"``), ``env_index`` (0).

    ## Registered ids
    ``RadLetter-v0``: the defaults above (``gym.make`` and ``gym.make_vec``).
    """

    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}

    def __init__(
        self,
        *,
        grid_size: int = 7,
        n_letters: int = 12,
        repeats: int = 2,
        fixed_map: bool = True,
        max_episode_steps: int = 75,
        sampler: Any = None,
        max_states: int | None = None,
        render_mode: str | None = None,
        env_index: int = 0,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: expected one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self._core = make_core(
            1,
            grid_size=grid_size,
            n_letters=n_letters,
            repeats=repeats,
            fixed_map=fixed_map,
            max_episode_steps=max_episode_steps,
            sampler=sampler,
            max_states=max_states,
            first_index=env_index,
        )
        self.render_mode = render_mode
        self.observation_space = observation_space(self._core)
        self.action_space = spaces.Discrete(len(ACTIONS))
        self.max_episode_steps = self._core.max_episode_steps
        self._seeded = False

    @staticmethod
    def _obs(grid, transitions, accepting, n_states) -> dict[str, Any]:
        return {
            "grid": grid[0],
            "task": {
                "transitions": transitions[0],
                "accepting": accepting[0],
                "n_states": n_states.reshape(()),
            },
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Starts an episode: a new task (and, unless the map is fixed, a new map)."""
        check_seed(seed)
        super().reset(seed=seed)
        if seed is None and not self._seeded:
            seed = int(self.np_random.integers(2**63))
        self._seeded = True
        return self._obs(*self._core.reset(seed=seed)), {}

    def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        """Moves the agent; the letter under it progresses the task."""
        if isinstance(action, np.ndarray) and action.shape == ():
            action = action[()]
        if isinstance(action, bool | np.bool_) or not isinstance(action, int | np.integer):
            raise TypeError(
                f"action: expected an int in 0..{len(ACTIONS) - 1}, got {action!r} "
                f"({type(action).__name__})"
            )
        if not 0 <= action < len(ACTIONS):
            raise ValueError(f"action: {action} is outside 0..{len(ACTIONS) - 1} ({ACTIONS})")
        out = self._core.step(np.array([action], np.int64), "disabled")
        obs = self._obs(*out[:4])
        reward, term, trunc, label, changed = out[4:9]
        info: dict[str, Any] = {"label": int(label[0]), "task_changed": bool(changed[0])}
        if term[0] or trunc[0]:
            info["episode_return"] = np.float32(out[10][0])
            info["episode_length"] = int(out[11][0])
            info["success"] = bool(out[12][0])
        return obs, float(reward[0]), bool(term[0]), bool(trunc[0]), info

    def letter_map(self) -> np.ndarray:
        """The current map: ``int8 [G, G]``, the letter on each cell or −1."""
        return self._core.cells()[0]

    @property
    def agent_pos(self) -> tuple[int, int]:
        """The agent's cell ``(row, col)`` in world coordinates."""
        r, c = self._core.agents()[0]
        return int(r), int(c)

    @property
    def task(self) -> DFA:
        """The current task."""
        return self._core.task(0)

    def render(self) -> np.ndarray | str | None:
        """The world map (``rgb_array``: an image, ``ansi``: text), or None without a mode."""
        if self.render_mode == "rgb_array":
            return render_rgb(self.letter_map(), self.agent_pos)
        if self.render_mode == "ansi":
            return render_ansi(
                self.letter_map(), self.agent_pos, self.task, int(self._core.elapsed()[0])
            )
        return None
