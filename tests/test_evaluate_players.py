"""The greedy players of ``rad-envs evaluate-encoder`` against slow, obvious references."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from rad_envs import (  # noqa: E402
    CDFABatch,
    CompositionalParitySampler,
    DFABatch,
    ParitySampler,
    ReachAvoidRedemptionSampler,
)
from rad_envs.torchrl.encoder import RadEncoder  # noqa: E402
from rad_envs.train import evaluate as ev  # noqa: E402


def _tasks(batch):
    if isinstance(batch, CDFABatch):
        return [batch.get(i) for i in range(len(batch))]
    return batch.to_dfas()


def _embed(enc, task, max_states):
    if hasattr(task, "conjuncts"):
        batch = CDFABatch.from_cdfas([task], max_states=max_states)
    else:
        batch = DFABatch.from_dfas([task], max_states=max_states, n_tokens=task.n_tokens)
    return enc.embed_batch(batch)[0]


def _stays(task, k):
    # A no-op for this side: every conjunct (the DFA itself) stays at its initial state.
    parts = task.conjuncts if hasattr(task, "conjuncts") else [task]
    return all(int(d.transitions[0, k]) == 0 for d in parts)


def _acyclic_reference(enc, left, right, max_steps, max_states):
    # One game, move by move: the head's argmax among the tokens whose successor pair is not
    # one the game has been in (the no-ops, if every token leads back).
    w, b = enc.policy_head.weight.detach(), enc.policy_head.bias.detach()
    sym = enc.policy_head_sym
    u = torch.zeros_like(w) if sym is None else sym.weight.detach()
    K = left.n_tokens
    visited = set()
    for t in range(max_steps):
        visited.add((left, right))
        with torch.inference_mode():
            zl, zr = _embed(enc, left, max_states), _embed(enc, right, max_states)
            logits = (zl - zr) @ w.T + b + (zl + zr) @ u.T
        nxt = [(left.advance([k]), right.advance([k])) for k in range(K)]
        mask = [p in visited for p in nxt]
        if all(mask):
            mask = [_stays(left, k) and _stays(right, k) for k in range(K)]
        k = int(np.argmax(np.where(mask, -1e9, logits.numpy())))
        left, right = nxt[k]
        rl, rr = left.reward(), right.reward()
        if rl != 0 or rr != 0:
            return int(np.sign(rl - rr)), t + 1
    return 0, max_steps


@pytest.mark.parametrize(
    "sampler",
    [
        ParitySampler(n_tokens=4, max_size=6),
        ReachAvoidRedemptionSampler(n_tokens=4, max_size=6),
        CompositionalParitySampler(n_tokens=4, max_size=5, max_conjuncts=3),
    ],
    ids=["parity", "rar", "cparity"],
)
@pytest.mark.parametrize("symmetric", [False, True], ids=["authors_head", "symmetric_head"])
def test_acyclic_player_matches_a_slow_reference(sampler, symmetric):
    torch.manual_seed(0)
    conj = isinstance(sampler, CompositionalParitySampler)
    enc = RadEncoder(4, and_node=conj, symmetric_head=symmetric).requires_grad_(False).eval()
    if symmetric:  # a term of the size of the authors' one, so that it changes moves
        with torch.no_grad():
            enc.policy_head_sym.weight.normal_(0.0, 1.0)
            enc.policy_head.weight.normal_(0.0, 1.0)
    n, seed, steps = 120, 7, ev.default_steps(sampler)
    cache = ev.EmbeddingCache(enc)
    final, took, _ = ev.play(enc, cache, sampler, n, seed, steps, policy="acyclic")
    left, right = (_tasks(x) for x in ev.draw_pairs(sampler, n, seed))
    pairs = zip(left, right, strict=True)
    want = [_acyclic_reference(enc, a, b, steps, sampler.max_states) for a, b in pairs]
    np.testing.assert_array_equal(np.sign(final).astype(int), [r for r, _ in want])
    np.testing.assert_array_equal(took, [s for _, s in want])


@pytest.mark.parametrize(
    "sampler",
    [ParitySampler(n_tokens=4, max_size=6), CompositionalParitySampler(n_tokens=4, max_size=5)],
    ids=["parity", "cparity"],
)
def test_acyclic_player_wins_every_game_the_masked_player_wins(sampler):
    # They agree until the masked player would move back to a state of the game, after which
    # it repeats that cycle to the step limit; so the masked player's wins are a subset.
    torch.manual_seed(1)
    enc = RadEncoder(4, and_node=True).requires_grad_(False).eval()
    n, seed, steps = 400, 3, ev.default_steps(sampler)
    cache = ev.EmbeddingCache(enc)
    masked, _, _ = ev.play(enc, cache, sampler, n, seed, steps, policy="masked")
    acyclic, _, _ = ev.play(enc, cache, sampler, n, seed, steps, policy="acyclic")
    assert not ((masked > 0) & ~(acyclic > 0)).any()
    assert (acyclic > 0).sum() > (masked > 0).sum()  # the masked player's cycles did occur
    assert ((masked == 0) & (acyclic != 0)).any()
