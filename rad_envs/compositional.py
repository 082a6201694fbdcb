"""Compositional tasks: conjunctions of DFAs (:class:`~rad_envs.CDFA`), batches and samplers.

A task made of several objectives is a conjunction of DFAs over one alphabet. The product of
``k`` DFAs of ``n`` states can have ``nᵏ`` states, so a :class:`~rad_envs.CDFA` keeps its
conjuncts and progresses each on its own; only the reward's emptiness test and
``CDFA.to_dfa`` explore the product, lazily and with a bound (``max_states``, ``ValueError``
past it).

Canonical form (so ``==`` and ``hash`` are structural): every conjunct minimised, conjuncts that
accept everything dropped (the conjunction accepting everything has no conjunct), any conjunct
with an empty language making the whole the rejecting task (the one conjunct A⊥), duplicates
removed, conjuncts sorted. Conjunctions that differ by the order or by bisimilar copies of their
conjuncts are equal; two whose product languages agree but whose conjuncts differ are not
(compare their ``to_dfa()`` for that).

Reward: +1 when every conjunct accepts everything (no conjunct is left), −1 when a conjunct or
the conjunction as a whole has an empty language (0 with ``binary=True``), else 0.

The samplers draw the cDFA paper's compositional task classes: ``k`` conjuncts with
``P(k) ∝ 0.5ᵏ`` on ``min_conjuncts..max_conjuncts`` (1..5 by default), each from a single-DFA
sampler of :mod:`rad_envs.samplers`; a conjunction with an empty language is redrawn, as the
paper's sampler does (``docs/semantics.md#compositional-samplers`` says where the paper's
scripts and its code differ). Every env takes them as its ``sampler=`` (LetterWorld,
``RadToken-v0``, the bisimulation game, buttons-and-rooms): its tasks are then conjunctions and
its task observation the conjunction layout (``docs/compositional.md#in-the-envs``).

Examples:
    >>> from rad_envs import CDFA, DFA
    >>> reach = lambda t: DFA([[1 if a == t else 0 for a in range(3)], [1, 1, 1]], [False, True])
    >>> task = CDFA([reach(0), reach(1)])
    >>> task == CDFA([reach(1), reach(0), reach(1)])
    True
    >>> task.reward(), task.advance([0]).n_conjuncts, task.advance([0, 1]).reward()
    (0, 1, 1)
    >>> task.to_dfa().n_states
    4
"""

from __future__ import annotations

from rad_envs import _core
from rad_envs._checks import integer, real
from rad_envs._core import CDFA, CDFABatch
from rad_envs.samplers import (
    ParitySampler,
    RADSampler,
    ReachAvoidRedemptionSampler,
    ReachAvoidSampler,
    ReachSampler,
    Sampler,
)

# CDFA and CDFABatch are documented with the package (as DFA is); this module adds the samplers.
__all__ = [
    "CompositionalParitySampler",
    "CompositionalRADSampler",
    "CompositionalReachAvoidRedemptionSampler",
    "CompositionalReachAvoidSampler",
    "CompositionalReachSampler",
    "CompositionalSampler",
]

#: The default bound on the product states explored to reject a conjunction with an empty
#: language (far above what five conjuncts of ten states need in practice).
DEFAULT_SAMPLER_PRODUCT_STATES = 1 << 20


class CompositionalSampler:
    """Conjunctions of ``k`` DFAs drawn from ``conjunct``, ``P(k) ∝ p_conjunctsᵏ``.

    ``k`` lies in ``min_conjuncts..max_conjuncts`` (uniform when ``p_conjuncts`` is None); each
    conjunct is an independent draw of ``conjunct``, and a conjunction whose language is empty
    is redrawn (``ValueError`` after 1000 empty draws in a row). Drawn conjuncts that are
    bisimilar count once in the canonical form, so a sample may have fewer than ``k``.

    Like every sampler here it is deterministic: ``sample(seed)`` and ``sample_batch(n, seed)``
    depend on the seed alone (conjunction ``i`` of a batch on its own stream), never on the
    batch size or the number of threads. Not a :class:`~rad_envs.Sampler`, but every
    environment's ``sampler=`` takes it: the tasks are then conjunctions.

    Args:
        conjunct: The sampler of every conjunct (any :class:`~rad_envs.Sampler`).
        min_conjuncts: The least number of conjuncts drawn (>= 1).
        max_conjuncts: The largest number of conjuncts drawn (<= 64).
        p_conjuncts: The ratio of the truncated geometric law of ``k``; None for uniform.
        max_product_states: Bound on the product states explored to decide emptiness.
    """

    def __init__(
        self,
        conjunct: Sampler,
        min_conjuncts: int = 1,
        max_conjuncts: int = 5,
        p_conjuncts: float | None = 0.5,
        max_product_states: int = DEFAULT_SAMPLER_PRODUCT_STATES,
    ) -> None:
        if not isinstance(conjunct, Sampler):
            raise TypeError(f"conjunct: expected a rad_envs Sampler, got {type(conjunct).__name__}")
        self.conjunct = conjunct
        self.min_conjuncts = integer("min_conjuncts", min_conjuncts)
        self.max_conjuncts = integer("max_conjuncts", max_conjuncts)
        self.p_conjuncts = None if p_conjuncts is None else real("p_conjuncts", p_conjuncts)
        self.max_product_states = integer("max_product_states", max_product_states)
        self._core = _core.CDFASampler(
            conjunct.native,
            self.min_conjuncts,
            self.max_conjuncts,
            self.p_conjuncts,
            self.max_product_states,
        )

    @property
    def native(self) -> _core.CDFASampler:
        """The Rust sampler."""
        return self._core

    @property
    def n_tokens(self) -> int:
        """Size of the alphabet of every sample."""
        return self._core.n_tokens

    @property
    def max_states(self) -> int:
        """The largest number of states of a conjunct."""
        return self._core.max_states

    def sample(self, seed: int) -> CDFA:
        """Draws one conjunction, fixed by ``seed``."""
        return self._core.sample(seed)

    def sample_batch(
        self,
        n: int,
        seed: int,
        max_conjuncts: int | None = None,
        max_states: int | None = None,
    ) -> CDFABatch:
        """Draws ``n`` conjunctions into a padded :class:`~rad_envs.CDFABatch`.

        The capacities default to the largest draw; conjunction ``i`` depends on ``seed`` and
        ``i`` only.
        """
        return self._core.sample_batch(n, seed, max_conjuncts, max_states)

    def _params(self) -> dict:
        return dict(
            min_conjuncts=self.min_conjuncts,
            max_conjuncts=self.max_conjuncts,
            p_conjuncts=self.p_conjuncts,
            max_product_states=self.max_product_states,
        )

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self._params().items())
        return f"{type(self).__name__}({self.conjunct!r}, {args})"

    def __reduce__(self) -> tuple:
        return _rebuild, (type(self), self.conjunct, self._params())

    def __copy__(self) -> CompositionalSampler:
        return self

    def __deepcopy__(self, memo: dict) -> CompositionalSampler:
        # Immutable (sampling is a function of the seed alone), as the single-DFA samplers.
        return self


def _rebuild(
    cls: type[CompositionalSampler], conjunct: Sampler, params: dict
) -> CompositionalSampler:
    """Unpickles a compositional sampler (subclass constructors take other arguments)."""
    sampler = cls.__new__(cls)
    CompositionalSampler.__init__(sampler, conjunct, **params)
    return sampler


class CompositionalRADSampler(CompositionalSampler):
    """Conjunctions of RAD DFAs (:class:`~rad_envs.RADSampler`): the cDFA paper's training class.

    The conjunct arguments are those of :class:`~rad_envs.RADSampler`; the others those of
    :class:`CompositionalSampler`.

    Examples:
        >>> s = CompositionalRADSampler(n_tokens=10)
        >>> task = s.sample(0)
        >>> 1 <= task.n_conjuncts <= 5, task.reward()
        (True, 0)
    """

    def __init__(
        self,
        n_tokens: int = 10,
        min_size: int = 3,
        max_size: int = 10,
        p: float | None = 0.5,
        prob_stutter: float = 0.9,
        max_mutations: int = 5,
        min_conjuncts: int = 1,
        max_conjuncts: int = 5,
        p_conjuncts: float | None = 0.5,
        max_product_states: int = DEFAULT_SAMPLER_PRODUCT_STATES,
    ) -> None:
        conjunct = RADSampler(n_tokens, min_size, max_size, p, prob_stutter, max_mutations)
        super().__init__(conjunct, min_conjuncts, max_conjuncts, p_conjuncts, max_product_states)


class CompositionalReachSampler(CompositionalSampler):
    """Conjunctions of Reach DFAs (:class:`~rad_envs.ReachSampler`); never empty."""

    def __init__(
        self,
        n_tokens: int = 10,
        min_size: int = 2,
        max_size: int = 10,
        prob_stutter: float = 0.9,
        min_conjuncts: int = 1,
        max_conjuncts: int = 5,
        p_conjuncts: float | None = 0.5,
        max_product_states: int = DEFAULT_SAMPLER_PRODUCT_STATES,
    ) -> None:
        conjunct = ReachSampler(n_tokens, min_size, max_size, prob_stutter)
        super().__init__(conjunct, min_conjuncts, max_conjuncts, p_conjuncts, max_product_states)


class CompositionalReachAvoidSampler(CompositionalSampler):
    """Conjunctions of ReachAvoid DFAs (:class:`~rad_envs.ReachAvoidSampler`)."""

    def __init__(
        self,
        n_tokens: int = 10,
        min_size: int = 3,
        max_size: int = 10,
        prob_stutter: float = 0.9,
        min_conjuncts: int = 1,
        max_conjuncts: int = 5,
        p_conjuncts: float | None = 0.5,
        max_product_states: int = DEFAULT_SAMPLER_PRODUCT_STATES,
    ) -> None:
        conjunct = ReachAvoidSampler(n_tokens, min_size, max_size, prob_stutter)
        super().__init__(conjunct, min_conjuncts, max_conjuncts, p_conjuncts, max_product_states)


class CompositionalParitySampler(CompositionalSampler):
    """Conjunctions of Parity DFAs (:class:`~rad_envs.ParitySampler`).

    A conjunct of ``L`` levels has ``2L + 1`` states, so the cDFA class
    ``CompositionalParity_a_b_c_d`` is ``min_size=2a+1, max_size=2b+1, min_conjuncts=c,
    max_conjuncts=d, p_conjuncts=None``.
    """

    def __init__(
        self,
        n_tokens: int = 10,
        min_size: int = 3,
        max_size: int = 10,
        min_conjuncts: int = 1,
        max_conjuncts: int = 5,
        p_conjuncts: float | None = 0.5,
        max_product_states: int = DEFAULT_SAMPLER_PRODUCT_STATES,
    ) -> None:
        conjunct = ParitySampler(n_tokens, min_size, max_size)
        super().__init__(conjunct, min_conjuncts, max_conjuncts, p_conjuncts, max_product_states)


class CompositionalReachAvoidRedemptionSampler(CompositionalSampler):
    """Conjunctions of ReachAvoidRedemption DFAs (the cDFA code's ReachAvoidFix).

    Conjuncts come from :class:`~rad_envs.ReachAvoidRedemptionSampler`; levels map to sizes as
    for :class:`CompositionalParitySampler`.
    """

    def __init__(
        self,
        n_tokens: int = 10,
        min_size: int = 3,
        max_size: int = 10,
        min_conjuncts: int = 1,
        max_conjuncts: int = 5,
        p_conjuncts: float | None = 0.5,
        max_product_states: int = DEFAULT_SAMPLER_PRODUCT_STATES,
    ) -> None:
        conjunct = ReachAvoidRedemptionSampler(n_tokens, min_size, max_size)
        super().__init__(conjunct, min_conjuncts, max_conjuncts, p_conjuncts, max_product_states)


#: Task classes by the names ``rad-envs train --sampler`` and ``rad-envs record --sampler``
#: take: the single-DFA classes of :mod:`rad_envs.samplers`, and conjunctions of 1..5 DFAs of
#: each class, ``P(k) ∝ 0.5ᵏ`` (``compositional_*``: conjunction tasks).
TASK_CLASSES: dict[str, type[Sampler] | type[CompositionalSampler]] = {
    "rad": RADSampler,
    "reach": ReachSampler,
    "reach_avoid": ReachAvoidSampler,
    "parity": ParitySampler,
    "reach_avoid_redemption": ReachAvoidRedemptionSampler,
    "compositional_rad": CompositionalRADSampler,
    "compositional_reach": CompositionalReachSampler,
    "compositional_reach_avoid": CompositionalReachAvoidSampler,
    "compositional_parity": CompositionalParitySampler,
    "compositional_reach_avoid_redemption": CompositionalReachAvoidRedemptionSampler,
}


def named_sampler(
    name: str, n_tokens: int, min_size: int | None = None, max_size: int | None = None
) -> Sampler | CompositionalSampler:
    """The sampler of task class ``name`` (a key of :data:`TASK_CLASSES`) over ``n_tokens``.

    Args:
        name: The class's name.
        n_tokens: The alphabet size.
        min_size: Smallest task in states (None: the class's default).
        max_size: Largest task in states (None: the class's default).

    Raises:
        ValueError: An unknown name (the message lists the names), or bad sizes.
    """
    if name not in TASK_CLASSES:
        raise ValueError(f"sampler: expected one of {sorted(TASK_CLASSES)}, got {name!r}")
    sizes = {"min_size": min_size, "max_size": max_size}
    return TASK_CLASSES[name](
        n_tokens=n_tokens, **{k: v for k, v in sizes.items() if v is not None}
    )
