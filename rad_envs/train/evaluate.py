"""Evaluating a RAD encoder: the bisimulation game, exactness and collisions, per task class.

For each task class, ``n`` fresh non-bisimilar pairs are drawn the way ``RadBisim-v0`` draws
them, and three things are measured:

1. **Solve rate** of the greedy policy (argmax of the linear head on the embedding
   difference), counted as the authors' ``test.py`` does: play at most ``max_steps`` tokens
   (default: the class's largest DFA size, ``test.py``'s ``--n-states``); the final reward
   decides — positive: *accepted* (solved), negative: *rejected*, zero: *undecided*.
2. **Exactness**: each left DFA against a bisimilar copy with every state duplicated and the
   ids shuffled (canonicalised before embedding): the distance must be exactly 0.
3. **Collisions**: the fraction of the (non-bisimilar) pairs whose distance is below ``1e-6``.

The compositional classes (:func:`compositional_classes`, the cDFA paper's: 1–5 conjuncts,
``P(k) ∝ 0.5ᵏ``) are measured the same way on pairs of conjunctions (an encoder with an AND
node): games of at most ``max_states × max_conjuncts`` steps (50), the bisimilar copy of a
conjunction is its conjuncts relabelled as above, in reverse order and with the first one
repeated, and the mask drops the tokens that leave every conjunct of both sides at its
initial state.

``rad-envs evaluate-encoder`` prints the results as markdown table rows;
``benchmarks/anchor/evaluate_jax_encoder.py`` computes the same figures for the authors' JAX
encoder on the same pairs (exported with ``--export``).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from rad_envs import CDFA, DFA, CDFABatch, DFABatch
from rad_envs import compositional as _c
from rad_envs import samplers as _s
from rad_envs.embedding import EmbeddingCache
from rad_envs.embedding.cache import _rows as task_rows
from rad_envs.embedding.encoder import conjunction_arrays, is_conjunction
from rad_envs.envs.bisim import BisimVectorEnv
from rad_envs.torchrl.encoder import SHIPPED, RadEncoder, noop_tokens

#: Collision threshold on the distance of two non-bisimilar DFAs.
COLLISION = 1e-6
#: The evaluated players: ``"head"`` the argmax of the linear head (the authors' ``solve``),
#: ``"masked"`` the same argmax among the tokens that change at least one DFA
#: (:func:`~rad_envs.torchrl.encoder.noop_tokens`), ``"acyclic"`` the same argmax among the
#: tokens that lead to a game state the game has not visited yet (:func:`revisited_tokens`),
#: ``"lookahead"`` the paper's one-step value lookahead.
POLICIES = ("head", "masked", "acyclic", "lookahead")


def task_classes(n_tokens: int = 10) -> dict[str, _s.Sampler]:
    """The evaluated task classes (the paper's generalisation classes, cDFA/NeuS code)."""
    return {
        "RAD": _s.RADSampler(n_tokens=n_tokens),
        "Reach": _s.ReachSampler(n_tokens=n_tokens),
        "ReachAvoid": _s.ReachAvoidSampler(n_tokens=n_tokens),
        "Parity": _s.ParitySampler(n_tokens=n_tokens),
        "ReachAvoidRedemption": _s.ReachAvoidRedemptionSampler(n_tokens=n_tokens),
        "RAD 11-20": _s.RADSampler(n_tokens=n_tokens, min_size=11, max_size=20, p=None),
    }


def compositional_classes(n_tokens: int = 10) -> dict[str, _c.CompositionalSampler]:
    """The evaluated compositional classes: the cDFA paper's conjunctions of each family."""
    return {
        "cRAD": _c.CompositionalRADSampler(n_tokens=n_tokens),
        "cReach": _c.CompositionalReachSampler(n_tokens=n_tokens),
        "cReachAvoid": _c.CompositionalReachAvoidSampler(n_tokens=n_tokens),
        "cParity": _c.CompositionalParitySampler(n_tokens=n_tokens),
        "cReachAvoidRedemption": _c.CompositionalReachAvoidRedemptionSampler(n_tokens=n_tokens),
    }


def all_task_classes(n_tokens: int = 10) -> dict[str, _s.Sampler | _c.CompositionalSampler]:
    """:func:`task_classes` and :func:`compositional_classes` by name."""
    return {**task_classes(n_tokens), **compositional_classes(n_tokens)}


def default_steps(sampler: _s.Sampler | _c.CompositionalSampler) -> int:
    """A game's step budget: the largest DFA size (``test.py``'s), times the conjuncts."""
    if isinstance(sampler, _c.CompositionalSampler):
        return sampler.max_states * sampler.max_conjuncts
    return sampler.max_states


@dataclass
class ClassResult:
    """The figures of one task class."""

    task_class: str
    pairs: int
    max_steps: int
    accepted: float
    rejected: float
    undecided: float
    bisimilar_zero: int
    bisimilar_max_distance: float
    collisions: int
    min_distance: float
    mean_steps_accepted: float

    def row(self) -> str:
        """A markdown table row."""
        return (
            f"| {self.task_class} | {self.pairs} | {self.max_steps} | {self.accepted:.2%} | "
            f"{self.rejected:.2%} | {self.undecided:.2%} | {self.bisimilar_zero}/{self.pairs} | "
            f"{self.collisions / self.pairs:.2%} ({self.collisions}) | {self.min_distance:.3g} |"
        )


HEADER = (
    "| task class | pairs | max steps | accepted | rejected | undecided | bisimilar copies at "
    "distance 0 | collisions (d < 1e-6) | min distance |\n|---|---|---|---|---|---|---|---|---|"
)


def relabelled_copy(d: DFA, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, int]:
    """A DFA bisimilar to ``d``: every state duplicated, successors picked among the two
    copies at random, ids shuffled. Returns ``(transitions, accepting, start)`` (not minimal).
    """  # noqa: D205
    t, acc, n = d.transitions, d.accepting, d.n_states
    copy = np.where(rng.integers(0, 2, size=(2 * n, t.shape[1])) == 1, n, 0)
    big = np.vstack([t, t]) + copy
    for q in range(2 * n):
        if acc[q % n]:
            big[q] = q  # accepting states stay sinks
    perm = rng.permutation(2 * n)
    relabelled = np.empty_like(big)
    relabelled[perm] = perm[big]
    accepting = np.concatenate([acc, acc])[np.argsort(perm)]
    return relabelled, accepting, int(perm[0])


def draw_pairs(
    sampler: _s.Sampler | _c.CompositionalSampler, n: int, seed: int
) -> tuple[DFABatch, DFABatch] | tuple[CDFABatch, CDFABatch]:
    """``n`` non-bisimilar pairs as ``RadBisim-v0``'s reset draws them (pair i: stream i).

    A compositional sampler gives pairs of conjunctions (two :class:`~rad_envs.CDFABatch`).
    """
    env = BisimVectorEnv(n, sampler=sampler, max_states=sampler.max_states)
    obs, _ = env.reset(seed=seed)
    env.close()
    return _batch(obs["left"]), _batch(obs["right"])


def _batch(task: dict) -> DFABatch | CDFABatch:
    # A side of a batch of game observations as the batch type of its tasks.
    if is_conjunction(task):
        return conjunction_arrays(task, task["transitions"].shape[-1])[0]
    return DFABatch(task["transitions"], task["accepting"], task["n_states"])


def bisimilar_copy(task: DFA | CDFA, rng: np.random.Generator) -> DFA | CDFA:
    """A task equivalent to ``task`` built differently: a DFA's :func:`relabelled_copy`; a
    conjunction's conjuncts each relabelled, in reverse order, the first one twice.
    """  # noqa: D205
    if isinstance(task, DFA):
        return _copy(task, rng)
    parts = [_copy(d, rng) for d in reversed(task.conjuncts)]
    return CDFA(parts + parts[-1:], n_tokens=task.n_tokens)


def _copy(d: DFA, rng: np.random.Generator) -> DFA:
    t, a, s = relabelled_copy(d, rng)
    return DFA(t, a, start=s)


def play(
    encoder: RadEncoder,
    cache: EmbeddingCache,
    sampler: _s.Sampler | _c.CompositionalSampler,
    n: int,
    seed: int,
    max_steps: int,
    binary_reward: bool = False,
    policy: str = "head",
    gamma: float = 0.9,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Plays a greedy policy on the ``n`` pairs of :func:`draw_pairs`; returns the final
    reward and the number of steps of each game, and the initial observation.

    ``policy="head"``: argmax of the linear head on the embedding difference (the authors'
    ``Encoder.solve``; plus its symmetric term, if the encoder has one); ``"masked"``: the same
    among the tokens that are not no-ops; ``"acyclic"``: the same among the tokens that do not
    lead back to a state of the game so far (:func:`revisited_tokens`; the no-ops are among
    them). ``policy="lookahead"``: the value-based policy of the paper (§3.2),
    ``argmax_σ R(A, A′, σ) + γ V(A/σ, A′/σ)`` with ``V`` the distance of the embeddings (0 once
    the game ends).
    """  # noqa: D205
    if policy not in POLICIES:
        raise ValueError(f"policy: expected one of {POLICIES}, got {policy!r}")
    env = BisimVectorEnv(
        n,
        sampler=sampler,
        max_states=sampler.max_states,
        max_episode_steps=max_steps,
        binary_reward=binary_reward,
    )
    obs, _ = env.reset(seed=seed)
    first = obs
    final = np.zeros(n, np.float32)
    steps = np.zeros(n, np.int64)
    active = np.ones(n, bool)
    visited: list[set] = [set() for _ in range(n)] if policy == "acyclic" else []
    for t in range(max_steps):
        idx = np.flatnonzero(active)
        actions = np.zeros(n, np.int64)
        if len(idx):
            sub = {s: {k: v[idx] for k, v in obs[s].items()} for s in ("left", "right")}
            with torch.inference_mode():
                if policy in ("head", "masked", "acyclic"):
                    zl, zr = _embed(cache, sub["left"]), _embed(cache, sub["right"])
                    mask = None
                    if policy != "head":
                        mask = noop_tokens(sub["left"], sub["right"])
                        if policy == "acyclic":
                            mask = revisited_tokens(sub, [visited[i] for i in idx], mask)
                        mask = torch.from_numpy(mask)
                    logits = encoder.logits(zl, zr, mask)
                    actions[idx] = logits.argmax(-1).numpy()
                else:
                    actions[idx] = _lookahead(cache, sub, gamma, binary_reward)
        obs, reward, term, trunc, _ = env.step(actions)
        ended = active & (term | trunc)
        final[ended] = reward[ended]
        steps[ended] = t + 1
        active &= ~ended
        if not active.any():
            break
    env.close()
    return final, steps, first


def _embed(cache: EmbeddingCache, task: Any) -> torch.Tensor:
    # DFAs through the cache; conjunctions (not cached) through the cache's encoder.
    if isinstance(task, dict) and is_conjunction(task):
        task = _batch(task)
    if isinstance(task, CDFABatch):
        return torch.as_tensor(cache.encoder.embed_batch(task))
    return torch.from_numpy(cache(task))


def revisited_tokens(obs: dict, visited: Sequence[set], fallback: np.ndarray) -> np.ndarray:
    """``bool [B, K]``: the tokens that lead each game back to a state it has visited.

    A game state is the pair of canonical tasks (equal iff the pairs are bisimilar side by
    side). ``visited[b]`` holds game ``b``'s states so far; its current one is added here. A
    player without memory that moves back to a state it has been in repeats the cycle until
    the step limit, so masking those moves loses no game that it would win. Where every token
    leads back, game ``b``'s row is ``fallback[b]`` (the no-op mask) instead.
    """  # noqa: D205
    B, K = fallback.shape
    keys = [task_rows(obs[s], K)[1] for s in ("left", "right")]
    for b, key in enumerate(zip(*keys, strict=True)):
        visited[b].add(key)
    nxt = zip(*(task_rows(x, K)[1] for x in _successors(obs)), strict=True)
    mask = np.fromiter((key in visited[i // K] for i, key in enumerate(nxt)), bool, B * K)
    mask = mask.reshape(B, K)
    stuck = mask.all(1)
    mask[stuck] = fallback[stuck]
    return mask


def _successors(obs: dict) -> list[DFABatch | CDFABatch]:
    # Both sides of every pair after each token: row b * K + k is pair b after token k.
    sides = []
    for name in ("left", "right"):
        o = obs[name]
        B, K = o["transitions"].shape[0], o["transitions"].shape[-1]
        succ = _batch({k: np.repeat(v, K, 0) for k, v in o.items()})
        succ.advance(np.tile(np.arange(K), B))
        sides.append(succ)
    return sides


def _lookahead(cache: EmbeddingCache, obs: dict, gamma: float, binary: bool) -> np.ndarray:
    # One step of the value-based policy for every pair: all successors in one batch.
    left, right = _successors(obs)
    B, K = obs["left"]["transitions"].shape[0], obs["left"]["transitions"].shape[-1]
    rl, rr = left.rewards(binary), right.rewards(binary)
    done = (rl != 0) | (rr != 0)
    v = RadEncoder.distance(_embed(cache, left), _embed(cache, right)).numpy()
    q = (rl - rr) + gamma * np.where(done, 0.0, v)
    return q.reshape(B, K).argmax(1)


def evaluate_class(
    encoder: RadEncoder,
    name: str,
    sampler: _s.Sampler | _c.CompositionalSampler,
    n: int = 10_000,
    seed: int = 1_000_003,
    max_steps: int | None = None,
    export: dict[str, np.ndarray] | None = None,
    policy: str = "head",
) -> ClassResult:
    """The figures of one task class (see the module docstring).

    ``export``, if given, receives the pairs and the bisimilar copies (numpy arrays) under keys
    prefixed by ``name``, for the JAX side-by-side script (single-DFA classes only: the JAX
    encoder has no AND node).
    """
    max_steps = max_steps or default_steps(sampler)
    cache = EmbeddingCache(encoder)
    left, right = draw_pairs(sampler, n, seed)
    with torch.inference_mode():
        zl, zr = _embed(cache, left), _embed(cache, right)
        d = RadEncoder.distance(zl, zr).numpy()
    rng = np.random.default_rng(seed)
    conj = isinstance(left, CDFABatch)
    if conj:
        tasks = [left.get(i) for i in range(len(left))]
        copy_tasks = [bisimilar_copy(c, rng) for c in tasks]
        batch = CDFABatch.from_cdfas(copy_tasks, left.shape[1], left.shape[2])
    else:
        dfas = left.to_dfas()
        copies = [relabelled_copy(x, rng) for x in dfas]
        copy_dfas = [DFA(t, a, start=s) for t, a, s in copies]
        batch = DFABatch.from_dfas(copy_dfas, max_states=left.max_states, n_tokens=left.n_tokens)
    with torch.inference_mode():
        zc = encoder.embed_batch(batch)  # computed afresh, not served from the cache
        dc = RadEncoder.distance(zl, zc).numpy()
    final, steps, first = play(encoder, cache, sampler, n, seed, max_steps, policy=policy)
    if not np.array_equal(first["left"]["transitions"], left.transitions):
        raise RuntimeError("the game did not start from the evaluated pairs")
    acc = final > 0
    if export is not None and not conj:
        S2 = 2 * left.max_states
        ct = np.repeat(np.arange(S2, dtype=np.int64)[None, :, None], n, 0)
        ct = np.repeat(ct, left.n_tokens, 2)
        ca = np.zeros((n, S2), bool)
        cs = np.zeros(n, np.int64)
        for i, (t, a, s) in enumerate(copies):
            ct[i, : len(t)] = t
            ca[i, : len(a)] = a
            cs[i] = s
        export.update(
            {
                f"{name}/left_transitions": left.transitions,
                f"{name}/left_accepting": left.accepting,
                f"{name}/left_n_states": left.n_states,
                f"{name}/right_transitions": right.transitions,
                f"{name}/right_accepting": right.accepting,
                f"{name}/right_n_states": right.n_states,
                f"{name}/copy_transitions": ct,
                f"{name}/copy_accepting": ca,
                f"{name}/copy_start": cs,
                f"{name}/max_steps": np.array(max_steps),
            }
        )
    return ClassResult(
        task_class=name if policy == "head" else f"{name} ({policy})",
        pairs=n,
        max_steps=max_steps,
        accepted=float(acc.mean()),
        rejected=float((final < 0).mean()),
        undecided=float((final == 0).mean()),
        bisimilar_zero=int((dc == 0).sum()),
        bisimilar_max_distance=float(dc.max()),
        collisions=int((d < COLLISION).sum()),
        min_distance=float(d.min()),
        mean_steps_accepted=float(steps[acc].mean()) if acc.any() else float("nan"),
    )


def evaluate(
    encoder: RadEncoder,
    classes: Sequence[str] | None = None,
    n: int = 10_000,
    seed: int = 1_000_003,
    max_steps: int | None = None,
    export: dict[str, np.ndarray] | None = None,
    policy: str = "head",
) -> list[ClassResult]:
    """:func:`evaluate_class` for each of ``classes`` (default: all of :func:`task_classes`;
    the names of :func:`compositional_classes` are accepted too).
    """  # noqa: D205
    all_classes = all_task_classes(encoder.n_tokens)
    names = list(all_classes) if classes is None else list(classes)
    unknown = [c for c in names if c not in all_classes]
    if unknown:
        raise ValueError(f"classes: unknown {unknown}; expected some of {list(all_classes)}")
    return [
        evaluate_class(encoder, c, all_classes[c], n, seed, max_steps, export, policy)
        for c in names
    ]


def run(args: Any) -> int:
    """``rad-envs evaluate-encoder`` (``args``: :class:`rad_envs.cli.EvaluateEncoder`)."""
    torch.set_num_threads(args.threads)
    if args.encoder is None or args.encoder in SHIPPED:
        encoder = RadEncoder.pretrained(args.encoder, n_tokens=args.n_tokens)
    else:
        encoder = RadEncoder.load(args.encoder)
        if args.n_tokens is not None and args.n_tokens != encoder.n_tokens:
            encoder = encoder.restricted(args.n_tokens)
    encoder.requires_grad_(False).eval()
    export: dict[str, np.ndarray] | None = {} if args.export is not None else None
    print(HEADER)
    results = []
    policies = list(POLICIES) if args.policy == "all" else [args.policy]
    for name in args.classes or list(task_classes(encoder.n_tokens)):
        for i, pol in enumerate(policies):
            ex = export if i == 0 else None
            (r,) = evaluate(encoder, [name], args.pairs, args.seed, args.max_steps, ex, pol)
            print(r.row(), flush=True)
            results.append(r)
    if args.json is not None:
        with open(args.json, "w") as f:
            json.dump([asdict(r) for r in results], f, indent=2)
    if export is not None:
        np.savez_compressed(args.export, **export)
        print(f"pairs written to {args.export}", file=sys.stderr)
    return 0


__all__ = [
    "ClassResult",
    "all_task_classes",
    "bisimilar_copy",
    "compositional_classes",
    "default_steps",
    "evaluate",
    "evaluate_class",
    "relabelled_copy",
    "revisited_tokens",
    "task_classes",
]
