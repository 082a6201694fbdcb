"""LetterWorld's engine: ``N`` envs of the LTL2Action / cDFA grid world in one Rust batch.

:class:`LetterEngine` is the numpy face of ``rad_envs._core.LetterVec``; the Gymnasium envs
(:class:`rad_envs.envs.LetterEnv`, :class:`rad_envs.envs.LetterVectorEnv`), the torchrl env
and the rerun recorder are adapters over it. The semantics are documented on
:class:`rad_envs.envs.LetterEnv`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from rad_envs import _core
from rad_envs._checks import integer
from rad_envs._core import CDFA, DFA
from rad_envs.compositional import CompositionalSampler
from rad_envs.engines._engine import Engine, arguments
from rad_envs.samplers import (
    ListSampler,
    ParitySampler,
    RADSampler,
    ReachAvoidRedemptionSampler,
    ReachAvoidSampler,
    ReachSampler,
    Sampler,
)
from rad_envs.spaces import conjunction_space, task_space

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


def resolve_sampler(sampler: Any, n_letters: int) -> Sampler | CompositionalSampler:
    """The task sampler for ``sampler``, an option of every LetterWorld constructor.

    Args:
        sampler: ``None`` (RAD over the letters), a family name (``"rad"``, ``"reach"``,
            ``"reach_avoid"``, ``"parity"``, ``"reach_avoid_redemption"``, with that family's
            defaults over ``n_letters`` tokens), a :class:`~rad_envs.Sampler`, a
            :class:`~rad_envs.CompositionalSampler` (conjunction tasks), one fixed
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
    if isinstance(sampler, Sampler | CompositionalSampler):
        return sampler
    if isinstance(sampler, DFA):
        return ListSampler([sampler])
    if isinstance(sampler, Sequence) and all(isinstance(d, DFA) for d in sampler):
        if not sampler:
            raise ValueError("sampler: the list of DFAs is empty")
        return ListSampler(sampler)
    raise TypeError(
        "sampler: expected None, a family name, a rad_envs.Sampler, a "
        f"rad_envs.CompositionalSampler, a DFA or a list of DFAs, got {type(sampler).__name__}"
    )


class LetterEngine(Engine):
    """``num_envs`` LetterWorld envs in one Rust batch (see :class:`rad_envs.envs.LetterEnv`).

    Outputs (flat dicts, :meth:`layout`): the observation ``grid`` ``uint8 [N, C, G, G]``,
    ``transitions`` ``uint8 [N, S, K]``, ``accepting`` ``bool [N, S]``, ``n_states``
    ``int64 [N]`` (conjunction tasks: ``transitions [N, C, S, K]``, ``accepting [N, C, S]``,
    ``n_states [N, C]`` and ``n_conjuncts int64 [N]``); the step outputs ``reward``,
    ``terminated``, ``truncated``, ``label``, ``task_changed``, ``stepped``, ``success``,
    ``episode_return``, ``episode_length`` (each ``[N]``); ``final_*`` observations for
    same-step autoreset.

    Args:
        num_envs: Number of envs ``N``.
        grid_size: Side of the torus (odd).
        n_letters: The task alphabet.
        repeats: Cells per letter.
        fixed_map: One map per seed (True) or a new map at every reset.
        max_episode_steps: Episodes are truncated on this step (None: never).
        sampler: The task sampler (see :func:`resolve_sampler`); a compositional sampler makes
            the tasks conjunctions.
        max_states: Task capacity ``S`` (default: the sampler's largest DFA).
        max_conjuncts: Conjunct capacity ``C`` of conjunction tasks (default: the sampler's
            largest draw); only with a compositional sampler.
        first_index: The stream index of env 0 (env ``i`` draws from ``first_index + i``).

    Thread safety: not safe to share between threads (see :class:`~rad_envs.engines.Engine`).
    """

    def __init__(
        self,
        num_envs: int = 1,
        *,
        grid_size: int = 7,
        n_letters: int = 12,
        repeats: int = 2,
        fixed_map: bool = True,
        max_episode_steps: int | None = 75,
        sampler: Any = None,
        max_states: int | None = None,
        max_conjuncts: int | None = None,
        first_index: int = 0,
    ) -> None:
        init = arguments(locals())
        if not isinstance(fixed_map, bool | np.bool_):
            raise TypeError(f"fixed_map: expected a bool, got {type(fixed_map).__name__}")
        n_letters = integer("n_letters", n_letters)
        if not 1 <= n_letters <= len(LETTERS):
            raise ValueError(f"n_letters: must be in 1..={len(LETTERS)}, got {n_letters}")
        task_sampler = resolve_sampler(sampler, n_letters)
        super().__init__(
            init=init,
            core=_core.LetterVec(
                integer("num_envs", num_envs),
                task_sampler.native,
                grid_size=integer("grid_size", grid_size),
                n_letters=n_letters,
                repeats=integer("repeats", repeats),
                fixed_map=bool(fixed_map),
                max_episode_steps=None
                if max_episode_steps is None
                else integer("max_episode_steps", max_episode_steps),
                max_states=None if max_states is None else integer("max_states", max_states),
                max_conjuncts=None
                if max_conjuncts is None
                else integer("max_conjuncts", max_conjuncts),
                first_index=integer("first_index", first_index),
            ),
        )
        self.sampler = task_sampler

    @property
    def grid_size(self) -> int:
        """Side ``G`` of the torus."""
        return self._core.grid_size

    @property
    def n_letters(self) -> int:
        """Number of letters: the task alphabet ``K``."""
        return self._core.n_letters

    @property
    def repeats(self) -> int:
        """Cells per letter."""
        return self._core.repeats

    @property
    def n_channels(self) -> int:
        """Planes ``C = n_letters + 1`` of the grid observation."""
        return self._core.n_channels

    @property
    def max_states(self) -> int:
        """State capacity ``S`` of the task observation."""
        return self._core.max_states

    @property
    def max_conjuncts(self) -> int | None:
        """Conjunct capacity ``C`` of conjunction tasks (None: single-DFA tasks)."""
        return self._core.max_conjuncts

    @property
    def max_episode_steps(self) -> int | None:
        """Episodes are truncated on this step (None: never)."""
        return self._core.max_episode_steps

    @property
    def fixed_map(self) -> bool:
        """Whether the map is fixed per seed."""
        return self._core.fixed_map

    @property
    def first_index(self) -> int:
        """The stream index of env 0."""
        return self._core.first_index

    @property
    def observation_space(self) -> spaces.Dict:
        """One env's observation: ``grid`` (one-hot, channel-first) and ``task``."""
        g = self.grid_size
        c = self.max_conjuncts
        task = (
            task_space(self.max_states, self.n_letters)
            if c is None
            else conjunction_space(c, self.max_states, self.n_letters)
        )
        return spaces.Dict(
            {"grid": spaces.Box(0, 1, (self.n_channels, g, g), dtype=np.uint8), "task": task}
        )

    @property
    def action_space(self) -> spaces.Discrete:
        """One env's actions: up, down, left, right."""
        return spaces.Discrete(len(ACTIONS))

    @staticmethod
    def observation(out: dict[str, np.ndarray], prefix: str = "") -> dict[str, Any]:
        """The nested observation (``grid``, ``task``) in a flat output dict."""
        keys = ("transitions", "accepting", "n_states", "n_conjuncts")
        return {
            "grid": out[prefix + "grid"],
            "task": {k: out[prefix + k] for k in keys if prefix + k in out},
        }

    def cells(self) -> np.ndarray:
        """Every env's map: ``int8 [N, G, G]``, the letter on each cell or −1."""
        return self._core.cells()

    def agents(self) -> np.ndarray:
        """Every agent's cell: ``int64 [N, 2]`` (row, col), world coordinates."""
        return self._core.agents()

    def elapsed(self) -> np.ndarray:
        """Steps taken in each env's current episode: ``int64 [N]``."""
        return self._core.elapsed()

    def task(self, i: int) -> DFA | CDFA:
        """Env ``i``'s current task (a :class:`~rad_envs.CDFA` for conjunction tasks)."""
        return self._core.task(integer("i", i))

    def set_task(self, i: int, task: DFA | CDFA) -> None:
        """Replaces env ``i``'s current task (scripted tests and demos); with conjunction
        tasks a DFA becomes the conjunction of one.
        """  # noqa: D205
        self._core.set_task(integer("i", i), task)

    def render_rgb(self, i: int, tile: int = 24) -> np.ndarray:
        """Env ``i``'s map as an image (see :func:`render_rgb`)."""
        r, c = self.agents()[i]
        return render_rgb(self.cells()[i], (int(r), int(c)), tile)

    def render_ansi(self, i: int) -> str:
        """Env ``i``'s map and task as text (see :func:`render_ansi`)."""
        r, c = self.agents()[i]
        return render_ansi(self.cells()[i], (int(r), int(c)), self.task(i), int(self.elapsed()[i]))

    def __repr__(self) -> str:
        return (
            f"LetterEngine(num_envs={self.num_envs}, grid_size={self.grid_size}, "
            f"n_letters={self.n_letters}, repeats={self.repeats}, fixed_map={self.fixed_map}, "
            f"max_episode_steps={self.max_episode_steps}, max_states={self.max_states}"
            + ("" if self.max_conjuncts is None else f", max_conjuncts={self.max_conjuncts}")
            + ")"
        )


def palette(n: int) -> np.ndarray:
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
    colours = palette(max(n, 1))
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


def render_ansi(cells: np.ndarray, agent: tuple[int, int], task: DFA | CDFA, elapsed: int) -> str:
    """A text picture: letters, ``.`` for empty cells, the agent in brackets; then the task
    (each conjunct's line for a conjunction).
    """  # noqa: D205
    rows = []
    for r in range(cells.shape[0]):
        row = []
        for c in range(cells.shape[1]):
            ch = LETTERS[cells[r, c]] if cells[r, c] >= 0 else "."
            row.append(f"[{ch}]" if (r, c) == tuple(agent) else f" {ch} ")
        rows.append("".join(row))
    if isinstance(task, CDFA):
        rows.append(f"step {elapsed}; task: a conjunction of {task.n_conjuncts} DFAs")
        rows.extend(f"  {_describe(d)}" for d in task.conjuncts)
    else:
        rows.append(f"step {elapsed}; task: {_describe(task)}")
    return "\n".join(rows) + "\n"


def _describe(task: DFA) -> str:
    word = task.shortest_accepting_word()
    plan = "".join(LETTERS[t] for t in word) if word is not None else "none"
    return f"{task.n_states} states, shortest accepted word: {plan}"
