"""The automata bisimulation game (paper §3.2) as Gymnasium environments: ``RadBisim-v0``.

:class:`BisimEnv` is one game, :class:`BisimVectorEnv` ``N`` games stepped in one Rust call
(a native Gymnasium ``VectorEnv``). Both are faces of :class:`rad_envs.engines.BisimEngine`; the
native torchrl env is :class:`rad_envs.torchrl.bisim.BisimTorchEnv`. :func:`render_rgb` draws a
game: both DFAs as graphs, their current states marked (``render_mode="rgb_array"``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from rad_envs import CDFA, DFA
from rad_envs.engines.bisim import DEFAULT_MAX_EPISODE_STEPS, BisimEngine
from rad_envs.envs._adapter import EngineEnv, EngineVectorEnv


class BisimEnv(EngineEnv):
    """The automata bisimulation game of the RAD paper (§3.2): tell two DFAs apart.

    ## Description
    Each episode draws a pair of DFAs ``(A, A′)`` that are not bisimilar (from a sampler, RAD by
    default, redrawing bisimilar pairs; or from a fixed list of pairs). At every step the agent
    plays a token ``σ`` and both DFAs progress: ``A ← A/σ``, ``A′ ← A′/σ`` (kept in canonical
    minimal form). A good policy plays a word that one DFA accepts (or rejects) and the other does
    not. This is the game on which the RAD encoder is pretrained; it follows the authors' JAX
    ``DFABisimEnv`` (dfa-gym).

    ## Action Space
    ``Discrete(n_tokens)``: the token played, ``0..n_tokens-1`` (10 for the default sampler).

    ## Observation
    ``Dict({"left": task, "right": task})`` where each ``task`` is
    :func:`rad_envs.spaces.task_space` — the canonical DFA padded to ``max_states`` states:
    ``transitions uint8 [S, K]``, ``accepting bool [S]``, ``n_states int64 []``. State 0 is the
    current state; padding states are non-accepting self-loops.

    With a :class:`~rad_envs.CompositionalSampler` (``sampler=``) the game is played on pairs
    of conjunctions (:class:`~rad_envs.CDFA`) whose languages differ, and each ``task`` is
    :func:`rad_envs.spaces.conjunction_space` instead: ``transitions uint8 [C, S, K]``,
    ``accepting bool [C, S]``, ``n_states int64 [C]``, ``n_conjuncts int64 []``
    (``docs/compositional.md#the-bisimulation-game``).

    ## Rewards
    ``r(A/σ) − r(A′/σ)`` where ``r`` is +1 if the DFA became A⊤ (accepts everything), −1 if it
    became A⊥ (rejects everything), 0 otherwise (a conjunction's: :meth:`rad_envs.CDFA.reward`):
    the reward lies in ``{−2, −1, 0, 1, 2}``. With ``binary_reward=True``, A⊥ gives 0 instead
    of −1 (the reward lies in ``{−1, 0, 1}``).

    ## Termination
    Terminated as soon as either side's ``r`` is nonzero (binary: as soon as either DFA accepts;
    rejection does not end the episode). Truncated after ``max_episode_steps`` steps, also when
    that step terminates: 100 for ``RadBisim-v0`` (``gym.make``'s ``TimeLimit``; the class
    itself has no limit unless given one, as Gymnasium's own envs).

    ## Info
    ``label`` (the token played), ``task_changed`` (either DFA changed) and ``success`` (the
    episode ended with a positive reward) on every step and at reset. Episode returns and lengths
    come from Gymnasium's ``RecordEpisodeStatistics``.

    ## Registered ids
    ``RadBisim-v0``: RAD pairs over 10 tokens with up to 10 states, ternary reward, 100 steps.
    ``gym.make_vec("RadBisim-v0", num_envs=N)`` builds :class:`BisimVectorEnv`.

    Args:
        sampler: Source of both tasks (default ``RADSampler()``; a ``CompositionalSampler``:
            conjunction games).
        pairs: Instead of a sampler, a list of non-bisimilar ``(DFA, DFA)`` pairs.
        binary_reward: Binary instead of ternary reward.
        max_episode_steps: Truncation length (None: none).
        max_states: State capacity of the observed DFAs (default: the largest drawn).
        max_conjuncts: Conjunct capacity of conjunction games (default: the sampler's largest
            draw).
        render_mode: ``"ansi"`` (text), ``"rgb_array"`` (both DFAs as graphs,
            :func:`render_rgb`) or None.
        env_index: Seed stream index (this env replays game ``env_index`` of a vector env).
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(
        self,
        sampler: Any = None,
        pairs: Sequence[tuple[DFA, DFA]] | None = None,
        binary_reward: bool = False,
        max_episode_steps: int | None = None,
        max_states: int | None = None,
        render_mode: str | None = None,
        env_index: int = 0,
        max_conjuncts: int | None = None,
    ) -> None:
        engine = BisimEngine(
            1,
            sampler,
            pairs,
            binary_reward,
            max_episode_steps,
            max_states,
            first_index=env_index,
            max_conjuncts=max_conjuncts,
        )
        super().__init__(engine, render_mode)

    @property
    def n_tokens(self) -> int:
        """Size of the alphabet (the number of actions)."""
        return self.engine.n_tokens

    @property
    def max_states(self) -> int:
        """State capacity of the observed DFAs."""
        return self.engine.max_states

    @property
    def max_conjuncts(self) -> int | None:
        """Conjunct capacity of conjunction games (None: DFA pairs)."""
        return self.engine.max_conjuncts

    @property
    def binary_reward(self) -> bool:
        """Whether rewards are binary."""
        return self.engine.binary_reward

    @property
    def left(self) -> DFA | CDFA:
        """The current left task ``A`` (a :class:`~rad_envs.CDFA` in conjunction games)."""
        return self.engine.left(0)

    @property
    def right(self) -> DFA | CDFA:
        """The current right task ``A′`` (a :class:`~rad_envs.CDFA` in conjunction games)."""
        return self.engine.right(0)

    def render(self) -> str | np.ndarray | None:
        """The game as text (``ansi``) or an image (``rgb_array``); None without a render mode."""
        if self.render_mode == "rgb_array":
            return render_rgb(self.left, self.right, capacity=self.max_conjuncts)
        return self.engine.render_ansi(0) if self.render_mode == "ansi" else None


class BisimVectorEnv(EngineVectorEnv):
    """``num_envs`` bisimulation games (:class:`BisimEnv`) stepped together in Rust.

    A native Gymnasium ``VectorEnv`` (no Python loop over envs). Observations are the batched
    :class:`BisimEnv` observation: ``{"left": {...}, "right": {...}}`` with a leading
    ``num_envs`` dimension; rewards are float32.

    Autoreset modes, infos and buffers follow :class:`~rad_envs.envs.EngineVectorEnv`; seeding
    follows :class:`~rad_envs.engines.Engine`: ``reset(seed=s)`` gives game ``i`` stream ``i`` of
    ``s``, so that ``BisimEnv(env_index=i).reset(seed=s)`` replays it.

    Args:
        num_envs: Number of games.
        sampler: Source of both tasks (default ``RADSampler()``; a ``CompositionalSampler``:
            conjunction games).
        pairs: Instead of a sampler, a list of non-bisimilar ``(DFA, DFA)`` pairs.
        binary_reward: Binary instead of ternary reward.
        max_episode_steps: Truncation length (``gym.make_vec`` passes the registered 100).
        max_states: State capacity of the observed DFAs.
        max_conjuncts: Conjunct capacity of conjunction games.
        render_mode: ``"ansi"``, ``"rgb_array"`` or None (as :class:`BisimEnv`).
        autoreset_mode: ``NEXT_STEP`` (default), ``SAME_STEP`` or ``DISABLED``.
    """

    metadata = {
        "render_modes": ["ansi", "rgb_array"],
        "render_fps": 4,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        sampler: Any = None,
        pairs: Sequence[tuple[DFA, DFA]] | None = None,
        binary_reward: bool = False,
        max_episode_steps: int | None = DEFAULT_MAX_EPISODE_STEPS,
        max_states: int | None = None,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        max_conjuncts: int | None = None,
    ) -> None:
        engine = BisimEngine(
            num_envs,
            sampler,
            pairs,
            binary_reward,
            max_episode_steps,
            max_states,
            max_conjuncts=max_conjuncts,
        )
        super().__init__(engine, autoreset_mode, render_mode)

    @property
    def n_tokens(self) -> int:
        """Size of the alphabet (the number of actions)."""
        return self.engine.n_tokens

    @property
    def max_states(self) -> int:
        """State capacity of the observed DFAs."""
        return self.engine.max_states

    @property
    def max_conjuncts(self) -> int | None:
        """Conjunct capacity of conjunction games (None: DFA pairs)."""
        return self.engine.max_conjuncts

    @property
    def binary_reward(self) -> bool:
        """Whether rewards are binary."""
        return self.engine.binary_reward

    def left(self, i: int) -> DFA | CDFA:
        """The current left task of game ``i``."""
        return self.engine.left(i)

    def right(self, i: int) -> DFA | CDFA:
        """The current right task of game ``i``."""
        return self.engine.right(i)

    def render(self) -> tuple[str, ...] | tuple[np.ndarray, ...] | None:
        """Every game's text (``ansi``) or image (``rgb_array``); None without a render mode."""
        if self.render_mode == "rgb_array":
            return tuple(
                render_rgb(self.left(i), self.right(i), capacity=self.max_conjuncts)
                for i in range(self.num_envs)
            )
        if self.render_mode != "ansi":
            return None
        return tuple(self.engine.render_ansi(i) for i in range(self.num_envs))


# --- the rgb_array picture ----------------------------------------------------------------------

#: Side of one DFA's square panel, in pixels.
PANEL = 256
#: Colours of the picture: the band above each panel (left, right), accepting and other states,
#: transitions, the current state's ring.
LEFT_BAND, RIGHT_BAND = (70, 110, 200), (230, 140, 40)
ACCEPTING, OTHER = (120, 200, 120), (215, 215, 215)
EDGE, CURRENT = (110, 110, 110), (0, 0, 0)


def node_radius(n_states: int, size: int = PANEL) -> int:
    """The radius of a state's disc in a panel of ``size`` pixels holding ``n_states`` states."""
    return int(max(5, min(size // 12, size * 1.2 / (3 * max(n_states, 1)))))


def node_centres(n_states: int, size: int = PANEL) -> np.ndarray:
    """``float [n_states, 2]`` pixel centres ``(row, column)`` of the states in a panel.

    The states lie on a circle, state 0 at the top and the others clockwise (one state: the
    middle), far enough from the border for the self-loops drawn outside it.
    """
    mid = (size - 1) / 2
    if n_states == 1:
        return np.array([[mid, mid]])
    r = mid - 3 * node_radius(n_states, size) - 2
    angle = -np.pi / 2 + 2 * np.pi * np.arange(n_states) / n_states
    return np.stack([mid + r * np.sin(angle), mid + r * np.cos(angle)], axis=1)


def render_dfa(dfa: DFA, size: int = PANEL) -> np.ndarray:
    """``uint8 [size, size, 3]``: ``dfa`` as a graph, its current state (``start``) ringed black.

    States are discs (green: accepting, grey: not), transitions grey lines with a dot near the
    target (one line per pair of states, whatever the tokens), self-loops small rings outside.
    """
    img = np.full((size, size, 3), 255, np.uint8)
    n, table = dfa.n_states, dfa.transitions
    centres, radius = node_centres(n, size), node_radius(n, size)
    mid = np.array([(size - 1) / 2] * 2)
    for q in range(n):
        for t in sorted(set(table[q].tolist())):
            if t == q:
                out = centres[q] - mid
                out = out / (np.linalg.norm(out) or 1.0) if n > 1 else np.array([-1.0, 0.0])
                _ring(img, centres[q] + out * 1.6 * radius, 0.8 * radius, 2, EDGE)
                continue
            a, b = centres[q], centres[t]
            _line(img, a, b, EDGE)
            tip = b + (a - b) / np.linalg.norm(a - b) * (radius + 4)
            _disc(img, tip, 3.5, EDGE)
    accepting = dfa.accepting
    for q in range(n):
        _disc(img, centres[q], radius, ACCEPTING if accepting[q] else OTHER)
        current = q == dfa.start
        _ring(img, centres[q], radius, 4 if current else 1, CURRENT if current else EDGE)
    return img


def render_task(task: DFA | CDFA, size: int = PANEL, capacity: int | None = None) -> np.ndarray:
    """``uint8 [size, size, 3]``: a DFA as :func:`render_dfa` draws it; a conjunction as its
    conjuncts in a grid of ``ceil(sqrt(capacity))²`` cells (``capacity``: the conjunct capacity,
    so that the picture keeps its layout as conjuncts disappear), the empty cells white.
    """  # noqa: D205
    if not isinstance(task, CDFA):
        return render_dfa(task, size)
    side = math.ceil(math.sqrt(max(capacity or task.n_conjuncts, 1)))
    cell = size // side
    img = np.full((size, size, 3), 255, np.uint8)
    for c, d in enumerate(task.conjuncts):
        r0, c0 = (c // side) * cell, (c % side) * cell
        img[r0 : r0 + cell, c0 : c0 + cell] = render_dfa(d, cell)
    return img


def render_rgb(
    left: DFA | CDFA, right: DFA | CDFA, size: int = PANEL, capacity: int | None = None
) -> np.ndarray:
    """``uint8 [size + 8, 2 * size + 4, 3]``: the two tasks side by side (:func:`render_task`),
    under a blue band (left) and an orange band (right).
    """  # noqa: D205
    panels = []
    for task, band in ((left, LEFT_BAND), (right, RIGHT_BAND)):
        panel = np.full((size + 8, size, 3), 255, np.uint8)
        panel[:6] = band
        panel[8:] = render_task(task, size, capacity)
        panels.append(panel)
    gap = np.full((size + 8, 4, 3), 160, np.uint8)
    return np.concatenate([panels[0], gap, panels[1]], axis=1)


def _distance2(img: np.ndarray, centre: np.ndarray) -> np.ndarray:
    rows, cols = np.ogrid[: img.shape[0], : img.shape[1]]
    return (rows - centre[0]) ** 2 + (cols - centre[1]) ** 2


def _disc(img: np.ndarray, centre: np.ndarray, r: float, colour: tuple) -> None:
    img[_distance2(img, centre) <= r * r] = colour


def _ring(img: np.ndarray, centre: np.ndarray, r: float, width: float, colour: tuple) -> None:
    d2 = _distance2(img, centre)
    img[(d2 <= r * r) & (d2 > (r - width) ** 2)] = colour


def _line(img: np.ndarray, a: np.ndarray, b: np.ndarray, colour: tuple) -> None:
    n = int(np.abs(b - a).max()) + 1
    points = np.linspace(a, b, n).round().astype(int)
    for dr, dc in ((0, 0), (0, 1), (1, 0)):  # two pixels wide
        rows = np.clip(points[:, 0] + dr, 0, img.shape[0] - 1)
        cols = np.clip(points[:, 1] + dc, 0, img.shape[1] - 1)
        img[rows, cols] = colour
