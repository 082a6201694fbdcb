"""The compositional samplers: the law of the number of conjuncts, no empty languages, seeds."""

import os
import pickle
import subprocess
import sys
import threading

import numpy as np
import pytest

import rad_envs
import rad_envs.envs
from rad_envs import (
    CDFA,
    CompositionalParitySampler,
    CompositionalRADSampler,
    CompositionalReachAvoidRedemptionSampler,
    CompositionalReachAvoidSampler,
    CompositionalReachSampler,
    CompositionalSampler,
    ReachSampler,
)

CLASSES = [
    CompositionalRADSampler,
    CompositionalReachSampler,
    CompositionalReachAvoidSampler,
    CompositionalParitySampler,
    CompositionalReachAvoidRedemptionSampler,
]


def truncated_geometric(lo, hi, p):
    w = np.array([p**k for k in range(lo, hi + 1)])
    return w / w.sum()


@pytest.mark.parametrize(("lo", "hi", "p"), [(1, 5, 0.5), (2, 4, 0.5), (1, 3, None), (1, 5, 0.8)])
def test_number_of_conjuncts_follows_the_law(lo, hi, p):
    # Reach conjuncts over many tokens: never empty together and almost never equal, so the
    # canonical count is the drawn k.
    conjunct = ReachSampler(n_tokens=60, min_size=6, max_size=10, prob_stutter=0.5)
    s = CompositionalSampler(conjunct, lo, hi, p)
    n = 4000
    counts = s.sample_batch(n, seed=5).n_conjuncts
    observed = np.bincount(counts, minlength=hi + 1)[lo:] / n
    want = truncated_geometric(lo, hi, 1.0 if p is None else p)
    # Five standard errors of a binomial share: fails only for a wrong law.
    tol = 5 * np.sqrt(want * (1 - want) / n)
    assert (np.abs(observed - want) <= tol).all(), (observed, want)
    assert counts.min() >= lo and counts.max() <= hi


@pytest.mark.parametrize("cls", CLASSES)
def test_samples_are_canonical_and_never_empty(cls):
    s = cls(n_tokens=6)
    batch = s.sample_batch(300, seed=1)
    tasks = [batch.get(i) for i in range(300)]
    for t in tasks:
        assert 1 <= t.n_conjuncts <= 5
        assert t == CDFA(t.conjuncts)
        assert not t.is_rejecting() and t.reward() == 0
        assert all(2 <= d.n_states <= 10 and d.accepting_are_sinks for d in t.conjuncts)
    assert (batch.rewards() == 0).all()
    assert len({t.n_conjuncts for t in tasks}) >= 3


def test_empty_conjunctions_are_redrawn():
    # ReachAvoid over two tokens: one reaches, the other fails, so two different conjuncts
    # (different reach tokens, or lengths that disagree) often cannot both be satisfied.
    s = CompositionalReachAvoidSampler(n_tokens=2, min_size=3, max_size=4, prob_stutter=1.0)
    tasks = [s.sample(i) for i in range(200)]
    assert all(not t.is_rejecting() for t in tasks)
    # Unconstrained draws of the same conjuncts are empty often, so redraws really happened.
    conj = rad_envs.ReachAvoidSampler(n_tokens=2, min_size=3, max_size=4, prob_stutter=1.0)
    raw = [CDFA([conj.sample(2 * i), conj.sample(2 * i + 1)]) for i in range(200)]
    assert sum(t.is_rejecting() for t in raw) > 20


def test_same_seed_same_batch():
    s = CompositionalRADSampler(n_tokens=8)
    # 600 conjunctions are drawn on several threads, 20 on one.
    a, b = s.sample_batch(600, seed=9), s.sample_batch(20, seed=9)
    assert [a.get(i) for i in range(20)] == [b.get(i) for i in range(20)]
    assert s.sample(9) == a.get(0)
    assert s.sample_batch(50, seed=10).get(0) != a.get(0) or s.sample(11) != s.sample(12)
    again = pickle.loads(pickle.dumps(s))
    assert again.sample_batch(50, seed=9).get(49) == a.get(49)
    assert repr(again) == repr(s)


def test_bad_parameters_name_the_argument():
    with pytest.raises(ValueError, match="min_conjuncts"):
        CompositionalRADSampler(min_conjuncts=0)
    with pytest.raises(ValueError, match="max_conjuncts"):
        CompositionalRADSampler(min_conjuncts=3, max_conjuncts=2)
    with pytest.raises(ValueError, match="max_conjuncts"):
        CompositionalRADSampler(max_conjuncts=65)
    with pytest.raises(ValueError, match="p_conjuncts"):
        CompositionalRADSampler(p_conjuncts=0.0)
    for bad in (True, "0.5"):
        with pytest.raises(TypeError, match="p_conjuncts: expected a float"):
            CompositionalRADSampler(p_conjuncts=bad)
    with pytest.raises(ValueError, match="max_product_states"):
        CompositionalRADSampler(max_product_states=0)
    with pytest.raises(TypeError, match="min_conjuncts"):
        CompositionalRADSampler(min_conjuncts=1.5)
    with pytest.raises(ValueError, match="max_conjuncts"):
        CompositionalRADSampler(max_conjuncts=2**70)
    with pytest.raises(TypeError, match="conjunct"):
        CompositionalSampler("rad")
    with pytest.raises(ValueError, match="n_tokens"):
        CompositionalReachAvoidRedemptionSampler(n_tokens=2)
    s = CompositionalRADSampler(n_tokens=4)
    with pytest.raises(ValueError, match="max_conjuncts"):
        s.sample_batch(4, seed=0, max_conjuncts=2)
    with pytest.raises(ValueError, match="max_states"):
        s.sample_batch(4, seed=0, max_states=5)
    with pytest.raises(ValueError, match="seed"):
        s.sample(-1)
    with pytest.raises(ValueError, match="n: "):
        s.sample_batch(2**70, seed=0)
    with pytest.raises(TypeError, match="max_states"):
        s.sample_batch(2, seed=0, max_states=2.0)


def test_product_bound_is_reported():
    s = CompositionalReachAvoidSampler(
        n_tokens=2,
        min_size=3,
        max_size=4,
        prob_stutter=1.0,
        min_conjuncts=3,
        max_product_states=1,
    )
    with pytest.raises(ValueError, match="max_product_states"):
        s.sample_batch(20, seed=0)


def test_sampler_and_cdfa_are_safe_to_share():
    s = CompositionalRADSampler(n_tokens=6)
    want = [s.sample_batch(300, seed=j) for j in range(4)]
    results, errors = [None] * 4, []
    barrier = threading.Barrier(4)
    task = s.sample(0)

    def work(j):
        barrier.wait()
        try:
            results[j] = (s.sample_batch(300, seed=j), task.advance([j]), task.reward())
        except BaseException as e:  # noqa: BLE001 - re-raised below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(j,)) for j in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors, errors
    for j, (batch, after, reward) in enumerate(results):
        assert np.array_equal(batch.transitions, want[j].transitions)
        assert np.array_equal(batch.n_conjuncts, want[j].n_conjuncts)
        assert after == task.advance([j]) and reward == task.reward()


def test_same_seed_same_batch_whatever_the_thread_count():
    code = (
        "import hashlib, rad_envs; "
        "b = rad_envs.CompositionalRADSampler().sample_batch(2000, seed=4); "
        "h = hashlib.sha256(b.transitions.tobytes() + b.n_conjuncts.tobytes()); "
        "h.update(b.rewards().tobytes()); print(h.hexdigest())"
    )
    digests = set()
    for threads in ("1", "3"):
        env = {**os.environ, "RAYON_NUM_THREADS": threads}
        out = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        )
        digests.add(out.stdout.strip())
    assert len(digests) == 1
