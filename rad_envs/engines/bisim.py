"""The bisimulation game's engine: ``N`` games of the automata bisimulation game in one Rust batch.

:class:`BisimEngine` is the numpy face of ``rad_envs._core.BisimVec``; the Gymnasium envs
(``RadBisim-v0``), the torchrl env used for pretraining and the rerun recorder are adapters
over it. The semantics are documented on :class:`rad_envs.envs.BisimEnv`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from rad_envs import _core
from rad_envs._core import CDFA, DFA
from rad_envs.compositional import CompositionalSampler
from rad_envs.engines._engine import Engine, arguments
from rad_envs.samplers import Sampler
from rad_envs.spaces import conjunction_space, task_space

#: The episode length of the authors' ``DFABisimEnv`` (and of ``RadBisim-v0``).
DEFAULT_MAX_EPISODE_STEPS = 100

_TASK_KEYS = ("transitions", "accepting", "n_states", "n_conjuncts")


def pair_space(
    max_states: int,
    n_tokens: int,
    lead: tuple[int, ...] = (),
    max_conjuncts: int | None = None,
) -> spaces.Dict:
    """The observation space of a game: ``{"left": task, "right": task}``, each a
    :func:`~rad_envs.spaces.task_space`, or a :func:`~rad_envs.spaces.conjunction_space` of
    ``max_conjuncts`` conjuncts for conjunction games.
    """  # noqa: D205

    def side() -> spaces.Dict:
        if max_conjuncts is None:
            return task_space(max_states, n_tokens, lead)
        return conjunction_space(max_conjuncts, max_states, n_tokens, lead)

    return spaces.Dict({"left": side(), "right": side()})


class BisimEngine(Engine):
    """``num_envs`` bisimulation games in one Rust batch (see :class:`rad_envs.envs.BisimEnv`).

    Outputs (flat dicts, :meth:`layout`): the observation ``left_transitions``,
    ``left_accepting``, ``left_n_states`` (conjunction games: ``[N, C, ...]`` and
    ``left_n_conjuncts``) and the same for ``right_``; the step outputs
    ``reward``, ``terminated``, ``truncated``, ``label`` (the token played),
    ``task_changed`` (either DFA changed), ``stepped``, ``success``, ``episode_return``,
    ``episode_length``; ``final_*`` observations for same-step autoreset.

    Args:
        num_envs: Number of games.
        sampler: Where both DFAs of a pair are drawn from (default :class:`RADSampler`); a
            :class:`~rad_envs.CompositionalSampler` makes the games pairs of conjunctions
            (:class:`~rad_envs.CDFA`) whose languages differ.
        pairs: Instead of a sampler, a list of non-bisimilar ``(DFA, DFA)`` pairs drawn uniformly.
        binary_reward: Rejection gives 0 and does not end the episode (the JAX env's option).
        max_episode_steps: Episodes are truncated after this many steps (None: never).
        max_states: State capacity of the observation (default: the largest DFA drawn).
        max_conjuncts: Conjunct capacity ``C`` of conjunction games (default: the sampler's
            largest draw).
        first_index: The stream index of game 0.

    Raises:
        TypeError: A source of the wrong type, or a non-bool ``binary_reward``.
        ValueError: Bad sizes, both sources given, bisimilar pairs, a sampler that cannot
            produce two different DFAs, ``max_conjuncts`` without a compositional sampler, or
            a compositional sampler whose product searches ``max_product_states`` cannot
            bound.

    Thread safety: not safe to share between threads (see :class:`~rad_envs.engines.Engine`).
    """

    def __init__(
        self,
        num_envs: int = 1,
        sampler: Sampler | None = None,
        pairs: Sequence[tuple[DFA, DFA]] | None = None,
        binary_reward: bool = False,
        max_episode_steps: int | None = DEFAULT_MAX_EPISODE_STEPS,
        max_states: int | None = None,
        first_index: int = 0,
        max_conjuncts: int | None = None,
    ) -> None:
        init = arguments(locals())
        if sampler is not None and not isinstance(sampler, Sampler | CompositionalSampler):
            raise TypeError(
                "sampler: expected a rad_envs Sampler or CompositionalSampler, got "
                f"{type(sampler).__name__}"
            )
        if not isinstance(binary_reward, bool | np.bool_):
            raise TypeError(f"binary_reward: expected a bool, got {type(binary_reward).__name__}")
        if pairs is not None:
            try:
                pairs = [tuple(p) for p in pairs]
            except TypeError:
                raise TypeError("pairs: expected a sequence of (DFA, DFA) pairs") from None
        super().__init__(
            init=init,
            core=_core.BisimVec(
                num_envs,
                sampler=None if sampler is None else sampler.native,
                pairs=pairs,
                max_states=max_states,
                max_conjuncts=max_conjuncts,
                binary_reward=bool(binary_reward),
                max_episode_steps=max_episode_steps,
                first_index=first_index,
            ),
        )
        self.sampler = sampler
        self.pairs = pairs

    @property
    def max_states(self) -> int:
        """State capacity ``S`` of each observed DFA."""
        return self._core.max_states

    @property
    def n_tokens(self) -> int:
        """Size of the alphabet: the number of actions."""
        return self._core.n_tokens

    @property
    def max_conjuncts(self) -> int | None:
        """Conjunct capacity ``C`` of conjunction games (None: DFA pairs)."""
        return self._core.max_conjuncts

    @property
    def binary_reward(self) -> bool:
        """Whether rewards are binary."""
        return self._core.binary_reward

    @property
    def max_episode_steps(self) -> int | None:
        """Episodes are truncated after this many steps (None: never)."""
        return self._core.max_episode_steps

    @property
    def first_index(self) -> int:
        """The stream index of game 0."""
        return self._core.first_index

    @property
    def observation_space(self) -> spaces.Dict:
        """One game's observation: ``{"left": task, "right": task}``."""
        return pair_space(self.max_states, self.n_tokens, max_conjuncts=self.max_conjuncts)

    @property
    def action_space(self) -> spaces.Discrete:
        """One game's actions: the tokens."""
        return spaces.Discrete(self.n_tokens)

    @staticmethod
    def observation(out: dict[str, np.ndarray], prefix: str = "") -> dict[str, Any]:
        """The nested observation (``left``, ``right``) in a flat output dict."""
        return {
            side: {
                k: out[f"{prefix}{side}_{k}"] for k in _TASK_KEYS if f"{prefix}{side}_{k}" in out
            }
            for side in ("left", "right")
        }

    def left(self, i: int) -> DFA | CDFA:
        """The current left task of game ``i`` (a :class:`~rad_envs.CDFA` in conjunction games)."""
        return self._core.left(i)

    def right(self, i: int) -> DFA | CDFA:
        """The current right task of game ``i`` (a :class:`~rad_envs.CDFA` in conjunction games)."""
        return self._core.right(i)

    def elapsed(self, i: int) -> int:
        """Steps taken in the current episode of game ``i``."""
        return self._core.elapsed(i)

    def episode_stats(self) -> tuple[np.ndarray, np.ndarray]:
        """``(episode_return float32 [N], episode_length int64 [N])`` of the current episodes."""
        return self._core.episode_stats()

    def render_ansi(self, i: int) -> str:
        """Game ``i`` as text (see :func:`render_pair`)."""
        return render_pair(
            self.left(i), self.right(i), self.elapsed(i), self.max_episode_steps, self.binary_reward
        )

    def __repr__(self) -> str:
        return (
            f"BisimEngine(num_envs={self.num_envs}, n_tokens={self.n_tokens}, "
            f"max_states={self.max_states}, binary_reward={self.binary_reward}, "
            f"max_episode_steps={self.max_episode_steps}"
            + ("" if self.max_conjuncts is None else f", max_conjuncts={self.max_conjuncts}")
            + ")"
        )


def describe(dfa: DFA) -> list[str]:
    """One line per state of a canonical DFA: its moves, grouped by target (self-loops left out)."""
    table = dfa.transitions
    accepting = dfa.accepting
    lines = []
    for q in range(dfa.n_states):
        row = table[q]
        if accepting[q]:
            lines.append(f"  {q}: accepting")
            continue
        if (row == q).all():
            lines.append(f"  {q}: rejecting sink")
            continue
        moves = []
        for target in sorted(set(row.tolist()) - {q}):
            tokens = ",".join(str(a) for a in np.flatnonzero(row == target))
            moves.append(f"{tokens}->{target}")
        lines.append(f"  {q}: " + "  ".join(moves))
    return lines


def render_pair(
    left: DFA | CDFA, right: DFA | CDFA, elapsed: int, max_steps: int | None, binary: bool
) -> str:
    """The ``ansi`` text of one game: the step count and both tasks, state by state (each
    conjunct of a conjunction in turn).
    """  # noqa: D205
    reward = "binary" if binary else "ternary"
    limit = "" if max_steps is None else f"/{max_steps}"
    out = [f"bisimulation game: step {elapsed}{limit}, {reward} reward"]
    for name, task in (("left", left), ("right", right)):
        if isinstance(task, CDFA):
            out.append(f"{name}: a conjunction of {task.n_conjuncts} DFAs")
            for c, d in enumerate(task.conjuncts):
                out.append(f" conjunct {c} ({d.n_states} states, start 0; other tokens stay):")
                out.extend(describe(d))
            continue
        out.append(f"{name} ({task.n_states} states, start 0; other tokens stay):")
        out.extend(describe(task))
    return "\n".join(out) + "\n"
