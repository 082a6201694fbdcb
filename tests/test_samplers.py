"""Samplers: validity, determinism, and the size distributions dfax's samplers produce."""

import numpy as np
import pytest
from reference import RefDFA

from rad_envs import (
    DFA,
    ListSampler,
    MixtureSampler,
    ParitySampler,
    RADSampler,
    ReachAvoidRedemptionSampler,
    ReachAvoidSampler,
    ReachSampler,
)

ALL = [RADSampler, ReachSampler, ReachAvoidSampler, ParitySampler, ReachAvoidRedemptionSampler]


@pytest.mark.parametrize("cls", ALL)
def test_sampler_outputs_are_canonical_tasks(cls):
    sampler = cls()
    for seed in range(200):
        d = sampler.sample(seed)
        ref = RefDFA.of(d.transitions, d.accepting, d.start)
        assert ref.minimize() == ref, "samples are canonical"
        assert d.accepting_are_sinks
        assert 2 <= d.n_states <= sampler.max_states
        assert d.reward() == 0, "samples are neither trivially accepting nor rejecting"


@pytest.mark.parametrize("cls", ALL)
def test_sampler_is_deterministic_and_batch_invariant(cls):
    sampler = cls()
    small, large = sampler.sample_batch(5, seed=7), sampler.sample_batch(300, seed=7)
    assert small.to_dfas() == large.to_dfas()[:5]
    assert np.array_equal(small.transitions, large.transitions[:5])
    assert sampler.sample(7) == large[0]
    assert sampler.sample_batch(300, seed=8).to_dfas() != large.to_dfas()
    # Large batches run on several threads; rows still depend on (seed, row) only.
    big = sampler.sample_batch(20_000, seed=7)
    assert np.array_equal(big.transitions[:300], large.transitions)


def size_distribution(sampler, n=4000):
    sizes = sampler.sample_batch(n, seed=12345).n_states
    return {int(s): float(np.mean(sizes == s)) for s in np.unique(sizes)}, float(sizes.mean())


# Reachable-state distributions measured from dfax (docs/semantics.md#sampler-distributions).
DFAX = {
    "RADSampler()": (
        RADSampler(),
        {2: 0.200, 3: 0.344, 4: 0.218, 5: 0.131, 6: 0.052, 7: 0.030, 8: 0.014, 9: 0.007, 10: 0.004},
        3.70,
    ),
    "RADSampler(max_size=5, p=None)": (
        RADSampler(max_size=5, p=None),
        {2: 0.118, 3: 0.252, 4: 0.329, 5: 0.300},
        3.81,
    ),
    "RADSampler(p=None)": (
        RADSampler(p=None),
        {2: 0.050, 3: 0.090, 4: 0.128, 5: 0.132, 6: 0.136, 7: 0.138, 8: 0.116, 9: 0.106, 10: 0.102},
        6.24,
    ),
}


@pytest.mark.parametrize("name", DFAX)
def test_sampler_size_distribution_matches_dfax(name):
    sampler, want, mean = DFAX[name]
    got, got_mean = size_distribution(sampler)
    # Two samples of 2000 and 4000 draws: a few standard errors of a proportion (≤ 0.011).
    for size, p in want.items():
        assert abs(got.get(size, 0.0) - p) < 0.04, (size, got.get(size), p)
    assert abs(got_mean - mean) < 0.15


def test_reach_and_reach_avoid_sizes_are_spread_like_dfax():
    got, mean = size_distribution(ReachSampler())
    assert set(got) <= set(range(2, 11)) and abs(mean - 6.0) < 0.2
    got, mean = size_distribution(ReachAvoidSampler())
    assert set(got) <= set(range(3, 11)) and abs(mean - 6.39) < 0.25


@pytest.mark.parametrize("cls", [RADSampler, ReachSampler, ReachAvoidSampler])
def test_sampler_out_of_distribution_sizes(cls):
    sizes = cls(min_size=11, max_size=20).sample_batch(500, seed=1).n_states
    assert sizes.max() <= 20 and sizes.mean() > 8


@pytest.mark.parametrize("cls", [ParitySampler, ReachAvoidRedemptionSampler])
def test_level_samplers_out_of_distribution_sizes(cls):
    sizes = cls(n_tokens=12, min_size=11, max_size=20).sample_batch(500, seed=1).n_states
    assert set(np.unique(sizes)) == {11, 13, 15, 17, 19}


def test_parity_semantics():
    # One level: the odd token toggles a recovery mode; the reach token only counts outside it.
    d = ParitySampler(n_tokens=3, min_size=3, max_size=3).sample(0)
    reach = next(a for a in range(3) if d.advance(a).is_accepting())
    odd = next(a for a in range(3) if a != reach and d.advance(a) != d)
    assert not d.accepts([odd, reach]) and d.accepts([odd, odd, reach])


def test_reach_avoid_redemption_semantics():
    d = ReachAvoidRedemptionSampler(n_tokens=3, min_size=3, max_size=3).sample(0)
    reach = next(a for a in range(3) if d.advance(a).is_accepting())
    avoid = next(a for a in range(3) if a != reach and d.advance(a) != d)
    fix = ({0, 1, 2} - {reach, avoid}).pop()
    assert not d.accepts([avoid, reach]) and d.accepts([avoid, fix, reach])
    assert not d.accepts([avoid, avoid, reach])


def test_list_sampler_draws_from_the_list():
    dfas = [DFA([[1, 0], [1, 1]], [False, True]), DFA([[0, 1], [1, 1]], [False, True])]
    sampler = ListSampler(dfas)
    drawn = set(sampler.sample_batch(200, seed=0).to_dfas())
    assert drawn == set(dfas)
    with pytest.raises(ValueError, match="dfas: the list is empty"):
        ListSampler([])
    with pytest.raises(TypeError, match="item 1"):
        ListSampler([dfas[0], "x"])
    # "Never token 0" (made by a product; DFA() refuses the table): no env or batch layout can
    # hold a DFA whose accepting states are not sinks, so no sampler draws one.
    never_0 = DFA([[0, 0]], [True]).product(dfas[0], "minus")
    assert not never_0.accepting_are_sinks
    with pytest.raises(ValueError, match="dfas: DFA 1: state 0 is accepting but token 0 leads"):
        ListSampler([dfas[0], never_0])


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: RADSampler(n_tokens=1), "n_tokens: rad needs at least 2 tokens"),
        (lambda: RADSampler(min_size=2), "min_size: rad needs min_size >= 3"),
        (lambda: RADSampler(max_size=2), "max_size"),
        (lambda: RADSampler(p=0.0), "p: must be a positive number"),
        (lambda: RADSampler(prob_stutter=1.5), r"prob_stutter: must be in \[0, 1\]"),
        (lambda: ReachAvoidRedemptionSampler(n_tokens=2), "n_tokens"),
        (lambda: ParitySampler(min_size=4, max_size=4), "no odd size"),
        (lambda: RADSampler(n_tokens=-1), "n_tokens: expected a non-negative int"),
        (lambda: RADSampler(max_size=1.5), "max_size: expected a non-negative int"),
    ],
)
def test_sampler_bad_parameters(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_sampler_bad_seed_and_capacity():
    with pytest.raises(ValueError, match="seed: must be >= 0"):
        RADSampler().sample(-1)
    with pytest.raises(ValueError, match="max_states: the sampler draws up to 10 states"):
        RADSampler().sample_batch(3, seed=0, max_states=5)
    with pytest.raises(ValueError, match="max_states: must be in 1..=256"):
        RADSampler(max_size=300).sample_batch(3, seed=0)


def test_mixture_draws_each_component_in_proportion():
    reach, parity = ReachSampler(max_size=5), ParitySampler(min_size=11, max_size=11)
    mix = MixtureSampler([reach, parity], weights=[3, 1])
    assert (mix.kind, mix.max_states, mix.n_tokens) == ("mixture", 11, 10)
    batch = mix.sample_batch(4000, seed=1)
    share = float((batch.n_states == 11).mean())  # only the parity component has 11 states
    assert 0.22 < share < 0.28, share
    # every draw is a canonical task of one of the components
    for d in batch.to_dfas()[:200]:
        assert d == d.minimize() and d.n_states in (2, 3, 4, 5, 11)
    # same seed, same rows, whatever the batch size
    assert mix.sample_batch(10, seed=1)[7] == batch[7]


def test_mixture_pickles_and_checks_its_arguments():
    import pickle

    mix = MixtureSampler([RADSampler(), ReachSampler()])
    assert mix.weights == [1.0, 1.0]
    back = pickle.loads(pickle.dumps(mix))
    assert all(back.sample(s) == mix.sample(s) for s in range(20))
    with pytest.raises(ValueError, match="samplers: sampler 1 draws DFAs over 4 tokens"):
        MixtureSampler([RADSampler(), RADSampler(n_tokens=4)])
    with pytest.raises(ValueError, match="weights: must be positive"):
        MixtureSampler([RADSampler()], weights=[-1])
    with pytest.raises(ValueError, match="weights: expected 1 weights"):
        MixtureSampler([RADSampler()], weights=[1, 2])
    with pytest.raises(ValueError, match="samplers: a mixture needs at least one"):
        MixtureSampler([])
    with pytest.raises(TypeError, match="samplers: expected rad_envs samplers"):
        MixtureSampler([RADSampler(), "rad"])


def test_sample_batch_rejects_bad_max_states():
    s = RADSampler()
    for bad in (0, -3, 257):
        with pytest.raises(ValueError, match=f"max_states: must be in 1..=256, got {bad}"):
            s.sample_batch(2, seed=0, max_states=bad)
    with pytest.raises(TypeError, match="max_states: expected an int or None"):
        s.sample_batch(2, seed=0, max_states=True)
    assert s.sample_batch(2, seed=0, max_states=12).max_states == 12


def test_max_mutations_is_bounded():
    with pytest.raises(ValueError, match=r"max_mutations: must be in 0..=1000, got 1000000000"):
        RADSampler(max_mutations=10**9)
    RADSampler(max_mutations=1000).sample(0)
