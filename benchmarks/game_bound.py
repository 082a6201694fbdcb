"""The best solve rate any policy can reach on bisimulation-game pairs (exhaustive search).

    python benchmarks/game_bound.py [--pairs 10000] [--max-steps 10] [--n-tokens 10]
    python benchmarks/game_bound.py --classes cRAD cReach cReachAvoid cParity cReachAvoidRedemption

For each pair (drawn as ``rad-envs evaluate-encoder`` draws them) a breadth-first search over
the product of the two DFAs finds whether some word of at most ``max_steps`` tokens ends the
game with a positive reward (the left DFA accepts or the right one rejects first, test.py's
"accepted"), a negative one only, or neither. A pair whose left language is a subset of the
right one can never end positively, which bounds every encoder's solve rate below 100%.

Pairs of conjunctions (the compositional classes of ``rad_envs.train.evaluate``) are searched
over the joint game state without building any product: the two canonical conjunctions, each
progressed by ``CDFABatch.advance`` and rewarded by ``CDFABatch.rewards`` exactly as the game
does, the states of a pair deduplicated by their canonical bytes (canonical forms of
equivalent conjunction states are equal, so the search is over the game's own states).
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np

from rad_envs import CDFABatch
from rad_envs.embedding.encoder import conjunction_key_bytes
from rad_envs.train.evaluate import all_task_classes, default_steps, draw_pairs, task_classes

#: Pairs searched together by :func:`conjunction_bound` (bounds the frontier's memory).
CHUNK = 64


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
    left: CDFABatch, right: CDFABatch, max_steps: int, binary: bool = False
) -> dict[str, float]:
    """:func:`bound` for pairs of conjunctions: a BFS over the game's states of each pair."""
    win = np.zeros(len(left), bool)
    lose = np.zeros(len(left), bool)
    for lo in range(0, len(left), CHUNK):
        idx = np.arange(lo, min(lo + CHUNK, len(left)))
        w, l_ = _search(_rows(left, idx), _rows(right, idx), max_steps, binary)
        win[idx], lose[idx] = w, l_
    return {"solvable": float(win.mean()), "only_negative": float((lose & ~win).mean())}


def _rows(b: CDFABatch, idx: np.ndarray) -> tuple[np.ndarray, ...]:
    return b.transitions[idx], b.accepting[idx], b.n_states[idx], b.n_conjuncts[idx]


def _search(left: tuple, right: tuple, max_steps: int, binary: bool) -> tuple:
    P = len(left[0])
    K = left[0].shape[-1]
    win, lose = np.zeros(P, bool), np.zeros(P, bool)
    pair = np.arange(P)
    seen: set[bytes] = set()
    for _ in range(max_steps):
        if not len(pair):
            break
        M = len(pair)
        sides = []
        for rows in (left, right):
            succ = CDFABatch.from_arrays(*(np.repeat(x, K, 0) for x in rows))
            succ.advance(np.tile(np.arange(K), M))
            sides.append(succ)
        rl, rr = sides[0].rewards(binary), sides[1].rewards(binary)
        pp = np.repeat(pair, K)
        ended = (rl != 0) | (rr != 0)
        win[pp[ended & (rl > rr)]] = True
        lose[pp[ended & (rl < rr)]] = True
        cont = np.flatnonzero(~ended & ~win[pp])  # a won pair needs no more search
        if not len(cont):
            break
        left, right = (_rows(s, cont) for s in sides)
        kl, kr = conjunction_key_bytes(*left), conjunction_key_bytes(*right)
        fresh = []
        for j in range(len(cont)):
            key = pp[cont[j]].tobytes() + kl[j].tobytes() + kr[j].tobytes()
            digest = hashlib.blake2b(key, digest_size=16).digest()
            if digest not in seen:
                seen.add(digest)
                fresh.append(j)
        keep = np.asarray(fresh, np.int64)
        pair = pp[cont[keep]]
        left = tuple(x[keep] for x in left)
        right = tuple(x[keep] for x in right)
    return win, lose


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
        left, right = draw_pairs(s, args.pairs, args.seed)
        steps = args.max_steps or default_steps(s)
        search = conjunction_bound if isinstance(left, CDFABatch) else bound
        r = search(left, right, steps)
        print(
            f"| {name} | {args.pairs} | {steps} | {r['solvable']:.2%} | {r['only_negative']:.2%} |"
        )
        out[name] = r["solvable"]
    if args.json:
        import json

        with open(args.json, "w") as f:
            json.dump({"pairs": args.pairs, "seed": args.seed, "solvable": out}, f, indent=2)


if __name__ == "__main__":
    main()
