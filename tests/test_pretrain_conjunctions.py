"""Pretraining and evaluating the AND-node encoder on conjunction games (docs/encoder.md)."""

import itertools

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from _scripts import load_script  # noqa: E402
from test_train_pretrain import TINY as SINGLE_TINY  # noqa: E402

from rad_envs import (  # noqa: E402
    CompositionalParitySampler,
    CompositionalRADSampler,
    CompositionalReachAvoidSampler,
    CompositionalReachSampler,
    DFABatch,
)
from rad_envs.envs.bisim import BisimVectorEnv  # noqa: E402
from rad_envs.torchrl.bisim import BisimTorchEnv  # noqa: E402
from rad_envs.torchrl.encoder import RadEncoder, noop_tokens  # noqa: E402
from rad_envs.train import evaluate as ev  # noqa: E402
from rad_envs.train import pretrain as P  # noqa: E402

game_bound = load_script("game_bound")

# A small conjunction game that PPO learns within seconds: conjunctions of 1-3 of the
# single-DFA tests' 4-state ReachAvoid DFAs over 4 tokens.
TINY = {**SINGLE_TINY, "and_node": True, "max_conjuncts": 3}


def _tiny_class():
    return CompositionalReachAvoidSampler(n_tokens=4, max_size=4, max_conjuncts=3)


# --------------------------------------------------------------------------- the no-op mask


def _noop_reference(env: BisimVectorEnv, i: int) -> np.ndarray:
    # Slow and obvious: token a is a no-op iff every conjunct of both sides stays at state 0.
    sides = [env.left(i), env.right(i)]
    K = sides[0].n_tokens
    return np.array(
        [all(int(d.transitions[0, a]) == 0 for s in sides for d in s.conjuncts) for a in range(K)]
    )


@pytest.mark.parametrize(
    "sampler",
    [
        CompositionalRADSampler(n_tokens=5, max_size=5),
        CompositionalReachSampler(n_tokens=4, max_size=4),
        CompositionalParitySampler(n_tokens=4, max_size=5),
    ],
    ids=["rad", "reach", "parity"],
)
def test_noop_mask_matches_a_slow_reference_and_the_policy_head(sampler):
    n = 64
    env = BisimVectorEnv(n, sampler=sampler, max_episode_steps=6)
    obs, _ = env.reset(seed=4)
    rng = np.random.default_rng(0)
    enc = RadEncoder(sampler.n_tokens, and_node=True).eval()
    head = P._PolicyHead(enc, conjunctions=True)
    z = torch.zeros(n, enc.encoder_dim)
    seen = 0
    decided = np.zeros(n, bool)  # a game that has just ended shows its final (decided) tasks
    for _ in range(6):
        got = noop_tokens(obs["left"], obs["right"])
        want = np.stack([_noop_reference(env, i) for i in range(n)])
        np.testing.assert_array_equal(got, want)
        seen += int(want.sum())
        logits = head(
            z,
            z,
            torch.from_numpy(obs["left"]["transitions"]),
            torch.from_numpy(obs["right"]["transitions"]),
        )
        np.testing.assert_array_equal((logits <= -1e8).numpy(), want)
        assert (~want[~decided]).any(1).all()  # an undecided game always has a move
        obs, _, decided, _, _ = env.step(rng.integers(0, sampler.n_tokens, n))
    assert seen > 0  # the mask was exercised


def test_masked_actor_never_plays_a_noop_in_conjunction_games():
    enc = RadEncoder(4, and_node=True)
    _, actor, _ = P.make_modules(enc, noop_mask=True, conjunctions=True)
    env = BisimTorchEnv(64, sampler=_tiny_class(), seed=1)
    with torch.no_grad():
        roll = env.rollout(6, actor, break_when_any_done=False)
    a = roll["action"]  # [64, 6]
    stays = []
    for side in ("left", "right"):
        t = roll[side, "transitions"][..., 0, :]  # [64, 6, C, K]
        idx = a[..., None, None].expand(*t.shape[:-1], 1)
        stays.append((t.gather(-1, idx)[..., 0] == 0).all(-1))
    assert not (stays[0] & stays[1]).any()


# ------------------------------------------------------------------------------ pretraining


def test_config_wraps_the_distribution_in_a_compositional_sampler():
    cfg = P.PretrainConfig(**{**TINY, "sampler": "reach_avoid,reach", "p_conjuncts": None})
    cfg.validate()
    s = cfg.make_sampler()
    assert (s.min_conjuncts, s.max_conjuncts, s.p_conjuncts) == (1, 3, None)
    assert s.n_tokens == 4 and s.max_states == 4
    assert s.max_product_states >= 4**3  # every progressed conjunction decided exactly
    with pytest.raises(ValueError, match="max_conjuncts: conjunction games need"):
        P.PretrainConfig(**{**TINY, "and_node": False}).validate()
    with pytest.raises(ValueError, match="max_conjuncts: must be in 1..64"):
        P.PretrainConfig(**{**TINY, "max_conjuncts": 65}).validate()
    with pytest.raises(TypeError, match="p_conjuncts"):
        P.PretrainConfig(**{**TINY, "p_conjuncts": "half"}).validate()


def test_pretraining_on_conjunction_games_learns_the_game():
    run = P.pretrain(P.PretrainConfig(**TINY))
    curve = run.curve
    assert len(curve) == 12 and curve[-1]["steps"] == 12 * 512
    first = np.mean([r["loss_critic"] for r in curve[:3]])
    last = np.mean([r["loss_critic"] for r in curve[-3:]])
    assert last < 0.7 * first, (first, last)
    sampler = _tiny_class()
    res = ev.evaluate_class(run.encoder, "tiny", sampler, n=300, seed=99)
    torch.manual_seed(TINY["seed"])
    start = RadEncoder(4, and_node=True).eval()  # the run's start (same seed, same init)
    before = ev.evaluate_class(start, "tiny", sampler, n=300, seed=99)
    assert res.accepted > before.accepted + 0.1, (res.accepted, before.accepted)
    assert res.bisimilar_zero == 300 and res.collisions == 0


# ------------------------------------------------------------------------------- evaluation


def test_evaluating_a_compositional_class():
    torch.manual_seed(0)
    enc = RadEncoder(4, and_node=True).eval()
    s = _tiny_class()
    assert ev.default_steps(s) == 4 * 3
    for policy in ev.POLICIES:
        r = ev.evaluate_class(enc, "c", s, n=200, seed=5, policy=policy)
        assert r.pairs == 200 and r.max_steps == 12
        assert r.accepted + r.rejected + r.undecided == pytest.approx(1.0)
        # bisimilar copies (relabelled, reordered, repeated conjuncts) at distance exactly 0
        assert r.bisimilar_zero == 200 and r.bisimilar_max_distance == 0.0
        assert r.collisions == 0
    left, right = ev.draw_pairs(s, 50, 5)
    assert left.shape[1:] == (3, 4, 4) and (left.n_conjuncts >= 1).all()
    assert all(left.get(i) != right.get(i) for i in range(50))
    with pytest.raises(ValueError, match="classes: unknown"):
        ev.evaluate(enc, ["cBogus"], n=10)
    assert set(ev.compositional_classes(4)) <= set(ev.all_task_classes(4))


# -------------------------------------------------------------------------- the exact bound


def _brute_force(left, right, max_steps: int) -> tuple[bool, bool]:
    # Every word of at most max_steps tokens, played as the game plays it.
    K = left.n_tokens
    win = lose = False
    for n in range(1, max_steps + 1):
        for word in itertools.product(range(K), repeat=n):
            rl, rr = left.advance(word).reward(), right.advance(word).reward()
            ended_before = any(
                left.advance(word[:j]).reward() != 0 or right.advance(word[:j]).reward() != 0
                for j in range(1, n)
            )
            if ended_before or (rl == 0 and rr == 0):
                continue
            win |= rl > rr
            lose |= rl < rr
    return win, lose


def test_conjunction_bound_matches_brute_force_over_every_word():
    sampler = CompositionalRADSampler(n_tokens=3, min_size=3, max_size=4, max_conjuncts=3)
    left, right = ev.draw_pairs(sampler, 40, 7)
    steps = 5
    wins, only_neg = [], []
    for i in range(40):
        w, lo = _brute_force(left.get(i), right.get(i), steps)
        wins.append(w)
        only_neg.append(lo and not w)
    got = game_bound.conjunction_bound(left, right, steps)
    assert got["solvable"] == pytest.approx(np.mean(wins))
    assert got["only_negative"] == pytest.approx(np.mean(only_neg))
    assert 0 < got["solvable"] < 1 or 0 < np.mean(only_neg)  # not a trivial sample


def test_conjunction_bound_of_single_dfas_is_the_product_bound():
    # Conjunctions of one are the DFAs: the game-state search agrees with the DFA-pair BFS.
    one = CompositionalReachSampler(n_tokens=4, max_size=5, max_conjuncts=1)
    left, right = ev.draw_pairs(one, 300, 3)
    dfa_l = DFABatch.from_dfas([left.get(i).conjuncts[0] for i in range(300)], max_states=5)
    dfa_r = DFABatch.from_dfas([right.get(i).conjuncts[0] for i in range(300)], max_states=5)
    for steps in (3, 6):
        assert game_bound.conjunction_bound(left, right, steps) == game_bound.bound(
            dfa_l, dfa_r, steps
        )
