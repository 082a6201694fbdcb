"""Seeded samplers of task DFAs: Reach, ReachAvoid, RAD, Parity, ReachAvoidRedemption, lists.

Every sampler is deterministic: ``sample(seed)`` and ``sample_batch(n, seed)`` depend on the seed
alone (DFA ``i`` of a batch comes from its own stream of the seed), never on the batch size or the
number of threads. Every sample is in canonical form, with accepting states that are sinks.

The generated families follow the authors' ``dfax`` samplers; see :class:`RADSampler` for how they
relate to the paper's Algorithm 1.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rad_envs import _core
from rad_envs._core import DFA
from rad_envs.batch import DFABatch


class Sampler:
    """A seeded source of canonical task DFAs; the base of every sampler here.

    Thread safety: immutable (a sample is a function of the seed alone); safe to share, and
    ``sample_batch`` releases the GIL while it fills the batch.
    """

    def __init__(self, core: _core.Sampler) -> None:
        self._core = core

    @property
    def native(self) -> _core.Sampler:
        """The Rust sampler, which the engines hand to the Rust envs."""
        return self._core

    @property
    def kind(self) -> str:
        """The family name: ``"rad"``, ``"reach"``, …, or ``"list"``."""
        return self._core.kind

    @property
    def n_tokens(self) -> int:
        """Size of the alphabet of every sample."""
        return self._core.n_tokens

    @property
    def max_states(self) -> int:
        """The largest number of states a sample can have."""
        return self._core.max_states

    def sample(self, seed: int) -> DFA:
        """Draws one DFA, fixed by ``seed``."""
        return self._core.sample(seed)

    def sample_batch(self, n: int, seed: int, max_states: int | None = None) -> DFABatch:
        """Draws ``n`` DFAs into a padded batch of ``max_states`` states (default: the largest).

        Row ``i`` depends on ``seed`` and ``i`` only.
        """
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ValueError(f"n: expected a non-negative int, got {n!r}")
        if max_states is None:
            max_states = self.max_states
        elif isinstance(max_states, bool) or not isinstance(max_states, int | np.integer):
            raise TypeError(f"max_states: expected an int or None, got {max_states!r}")
        elif max_states < 1:  # DFABatch.empty and the core check the other bounds
            raise ValueError(f"max_states: must be in 1..=256, got {max_states}")
        batch = DFABatch.empty(int(n), int(max_states), self.n_tokens)
        self._core.sample_into(seed, batch.transitions, batch.accepting, batch.n_states)
        return batch

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_tokens={self.n_tokens}, max_states={self.max_states})"

    def __copy__(self) -> Sampler:
        return self

    def __deepcopy__(self, memo: dict) -> Sampler:
        # Samplers are immutable (sampling is a function of the seed alone), so a copy is itself;
        # gym.make deep-copies an env spec's kwargs, which may hold a sampler.
        return self


class _Generated(Sampler):
    _kind = ""

    def __init__(
        self,
        n_tokens: int,
        min_size: int,
        max_size: int,
        p: float | None,
        prob_stutter: float,
        max_mutations: int = 0,
    ) -> None:
        self.params = dict(
            n_tokens=n_tokens,
            min_size=min_size,
            max_size=max_size,
            p=p,
            prob_stutter=prob_stutter,
            max_mutations=max_mutations,
        )
        for name in ("n_tokens", "min_size", "max_size", "max_mutations"):
            value = self.params[name]
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
                raise ValueError(f"{name}: expected a non-negative int, got {value!r}")
        super().__init__(
            _core.Sampler(self._kind, n_tokens, min_size, max_size, p, prob_stutter, max_mutations)
        )

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"

    def __reduce__(self) -> tuple:
        return _rebuild_generated, (type(self), self.params)


def _rebuild_generated(cls: type[_Generated], params: dict) -> _Generated:
    """Unpickles a generated sampler (subclass constructors take different arguments)."""
    sampler = cls.__new__(cls)
    _Generated.__init__(sampler, **params)
    return sampler


class ReachSampler(_Generated):
    """Reach tasks (dfax ``ReachSampler``): visit a random token at each of ``n - 1`` steps.

    ``n`` is uniform on ``min_size..max_size``; at each step one token moves on, every other
    token stays with probability ``prob_stutter`` and otherwise also moves on.
    """

    _kind = "reach"

    def __init__(
        self, n_tokens: int = 10, min_size: int = 2, max_size: int = 10, prob_stutter: float = 0.9
    ) -> None:
        super().__init__(n_tokens, min_size, max_size, None, prob_stutter)


class ReachAvoidSampler(_Generated):
    """ReachAvoid tasks (dfax ``ReachAvoidSampler``): Reach plus an avoid token per step.

    The avoid token leads to a rejecting sink; other tokens stay with probability
    ``prob_stutter``, else move on or to the rejecting sink (½ each).
    """

    _kind = "reach_avoid"

    def __init__(
        self, n_tokens: int = 10, min_size: int = 3, max_size: int = 10, prob_stutter: float = 0.9
    ) -> None:
        super().__init__(n_tokens, min_size, max_size, None, prob_stutter)


class RADSampler(_Generated):
    """ReachAvoidDerived DFAs: the paper's Algorithm 1 with the defaults of dfax's ``RADSampler``.

    1. A chain of ``n`` states, ``P(n) ∝ pⁿ`` on ``min_size..max_size`` (uniform if ``p`` is
       None; the paper says "uniform", dfax uses ``p = 0.5``): success ``n-2``, fail ``n-1``.
    2. At each step one token moves on, an avoid token (a coin flip decides whether the step has
       one) goes to fail, and every other token stays with probability ``prob_stutter``, else
       moves on or fails (½ each). The chain is minimised.
    3. ``m ~ U{0..max_mutations}`` mutations (``max_mutations <= 1000``, each costs one
       minimisation): redirect a uniform (state, token) to a uniform
       state, make accepting states sinks, minimise; keep the result unless it is trivial.

    Differences from dfax: our RNG (xoshiro256++) differs from JAX's, so samples differ one by one
    while the distribution is the same. Minimisation can merge states, so outputs have
    2..``max_size`` states (``min_size`` bounds the chain, as in dfax).
    """

    _kind = "rad"

    def __init__(
        self,
        n_tokens: int = 10,
        min_size: int = 3,
        max_size: int = 10,
        p: float | None = 0.5,
        prob_stutter: float = 0.9,
        max_mutations: int = 5,
    ) -> None:
        super().__init__(n_tokens, min_size, max_size, p, prob_stutter, max_mutations)


class ParitySampler(_Generated):
    """Parity tasks (the cDFA paper's ``Parity``, one conjunct): ``L`` levels, ``2L + 1`` states.

    At level ``i`` a reach token moves on and an "odd" token enters a recovery mode that only the
    same token leaves; the last level accepts. ``L`` is uniform among the levels whose size lies
    in ``min_size..max_size``.
    """

    _kind = "parity"

    def __init__(self, n_tokens: int = 10, min_size: int = 3, max_size: int = 10) -> None:
        super().__init__(n_tokens, min_size, max_size, None, 0.0)


class ReachAvoidRedemptionSampler(_Generated):
    """ReachAvoidRedemption tasks (cDFA ``ReachAvoidFix``, one conjunct): ``2L + 1`` states.

    At level ``i`` a reach token moves on and an avoid token enters a recovery mode that a third,
    redemption token leaves. ``L`` is uniform among the levels whose size fits the bounds.
    """

    _kind = "reach_avoid_redemption"

    def __init__(self, n_tokens: int = 10, min_size: int = 3, max_size: int = 10) -> None:
        super().__init__(n_tokens, min_size, max_size, None, 0.0)


class ListSampler(Sampler):
    """Uniform draws from a fixed list of DFAs (stored in canonical form).

    Every DFA must have accepting states that are sinks, as every task here does (``ValueError``
    naming ``dfas`` otherwise).
    """

    def __init__(self, dfas: Sequence[DFA]) -> None:
        self._dfas = list(dfas)
        super().__init__(_core.Sampler.from_list(self._dfas))

    def __reduce__(self) -> tuple:
        return ListSampler, (self._dfas,)


class MixtureSampler(Sampler):
    """Each draw picks one of ``samplers`` with probability ``weights[i] / sum(weights)``.

    The pick and the draw come from the same seed stream, so a mixture is as deterministic as
    its components. In the bisimulation game both sides of a pair are independent draws, so a
    pair may mix components (a Reach DFA against a Parity one).

    Args:
        samplers: the components (any samplers over one alphabet).
        weights: positive weights, one per component (default: uniform).

    Examples:
        >>> mix = MixtureSampler([ReachSampler(), ParitySampler(min_size=11, max_size=19)])
        >>> mix.max_states, mix.n_tokens
        (19, 10)
    """

    def __init__(self, samplers: Sequence[Sampler], weights: Sequence[float] | None = None) -> None:
        self.samplers = list(samplers)
        bad = [type(s).__name__ for s in self.samplers if not isinstance(s, Sampler)]
        if bad:
            raise TypeError(f"samplers: expected rad_envs samplers, got {bad[0]}")
        self.weights = (
            [1.0] * len(self.samplers) if weights is None else [float(w) for w in weights]
        )
        super().__init__(_core.Sampler.mixture([s._core for s in self.samplers], self.weights))

    def __repr__(self) -> str:
        return f"MixtureSampler({self.samplers!r}, weights={self.weights!r})"

    def __reduce__(self) -> tuple:
        return MixtureSampler, (self.samplers, self.weights)
