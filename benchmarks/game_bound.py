"""The best solve rate any policy can reach on bisimulation-game pairs (exhaustive search).

    python benchmarks/game_bound.py [--pairs 10000] [--max-steps 10] [--n-tokens 10]
    python benchmarks/game_bound.py --classes cRAD cReach cReachAvoid cParity cReachAvoidRedemption

For each pair (drawn as ``rad-envs evaluate-encoder`` draws them) a breadth-first search over
the product of the two DFAs finds whether some word of at most ``max_steps`` tokens ends the
game with a positive reward (the left DFA accepts or the right one rejects first, test.py's
"accepted"), a negative one only, or neither. A pair whose left language is a subset of the
right one can never end positively, which bounds every encoder's solve rate below 100%.

Pairs of conjunctions (the compositional classes of ``rad_envs.train.evaluate``) are searched
over the game's own states without building any product, by ``CDFABatch.game_bound`` (in
Rust, pairs in parallel): the two canonical conjunctions, each progressed and rewarded exactly
as the game does, every conjunction a side reaches interned once with its reward and its
successors, the joint states of a pair deduplicated by their canonical forms
(``docs/compositional.md#the-best-possible-solve-rate``).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from rad_envs import CDFABatch
from rad_envs.compositional import DEFAULT_SAMPLER_PRODUCT_STATES
from rad_envs.train.evaluate import all_task_classes, default_steps, draw_pairs, task_classes


def reward_of(t: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """Per state: +1 accepting, -1 rejecting sink, 0 otherwise (``[B, S]``)."""
    S = t.shape[1]
    sink = (t == np.arange(S)[None, :, None]).all(-1)
    return np.where(acc, 1, np.where(sink, -1, 0))


def bound(left, right, max_steps: int) -> dict[str, float]:
    tl, tr = left.transitions.astype(np.int64), right.transitions.astype(np.int64)
    rl, rr = reward_of(tl, left.accepting), reward_of(tr, right.accepting)
    B, S, K = tl.shape
    alive = np.zeros((B, S, S), bool)
    alive[:, 0, 0] = True
    win = np.zeros(B, bool)
    lose = np.zeros(B, bool)
    b = np.arange(B)[:, None, None]
    p = np.arange(S)[None, :, None]
    q = np.arange(S)[None, None, :]
    for _ in range(max_steps):
        nxt = np.zeros_like(alive)
        for a in range(K):
            p2 = np.broadcast_to(tl[:, :, a][:, :, None], alive.shape)
            q2 = np.broadcast_to(tr[:, :, a][:, None, :], alive.shape)
            r = rl[b, p2] - rr[b, q2]
            ended = (rl[b, p2] != 0) | (rr[b, q2] != 0)
            win |= (alive & ended & (r > 0)).any((1, 2))
            lose |= (alive & ended & (r < 0)).any((1, 2))
            cont = alive & ~ended
            idx = np.nonzero(cont)
            nxt[idx[0], p2[idx], q2[idx]] = True
        alive = nxt
        _ = p, q
    return {"solvable": float(win.mean()), "only_negative": float((lose & ~win).mean())}


def conjunction_bound(
    left: CDFABatch,
    right: CDFABatch,
    max_steps: int,
    binary: bool = False,
    max_product_states: int = DEFAULT_SAMPLER_PRODUCT_STATES,
) -> dict[str, float]:
    """:func:`bound` for pairs of conjunctions: ``CDFABatch.game_bound``'s search of each pair."""
    win, only_negative = left.game_bound(
        right, max_steps, binary=binary, max_product_states=max_product_states
    )
    return {"solvable": float(win.mean()), "only_negative": float(only_negative.mean())}


def solvable(sampler, n: int, seed: int, max_steps: int | None = None) -> dict[str, float]:
    """:func:`bound` or :func:`conjunction_bound` of ``n`` pairs of ``sampler`` (drawn with
    ``seed``, as ``rad-envs evaluate-encoder`` draws them), ``max_steps`` by default the class's.
    """  # noqa: D205
    left, right = draw_pairs(sampler, n, seed)
    steps = max_steps or default_steps(sampler)
    if isinstance(left, CDFABatch):
        return conjunction_bound(left, right, steps, max_product_states=sampler.max_product_states)
    return bound(left, right, steps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=1_000_003)
    ap.add_argument("--max-steps", type=int, default=None)
    ap.add_argument("--classes", nargs="*", default=None, help="default: the single-DFA classes")
    ap.add_argument("--json", default=None, help="also write {class: solvable} as JSON")
    ap.add_argument("--n-tokens", type=int, default=10, help="the classes' alphabet size")
    args = ap.parse_args()
    out = {}
    classes = all_task_classes(args.n_tokens)
    print("| task class | pairs | max steps | solvable (best policy) | only a negative end |")
    print("|---|---|---|---|---|")
    for name in args.classes or list(task_classes(args.n_tokens)):
        s = classes[name]
        steps = args.max_steps or default_steps(s)
        t0 = time.perf_counter()
        r = solvable(s, args.pairs, args.seed, steps)
        took = time.perf_counter() - t0
        print(
            f"| {name} | {args.pairs} | {steps} | {r['solvable']:.2%} | {r['only_negative']:.2%} |"
        )
        print(f"{name}: searched in {took:.1f} s", file=sys.stderr)
        out[name] = r["solvable"]
    if args.json:
        import json

        with open(args.json, "w") as f:
            json.dump({"pairs": args.pairs, "seed": args.seed, "solvable": out}, f, indent=2)


if __name__ == "__main__":
    main()
