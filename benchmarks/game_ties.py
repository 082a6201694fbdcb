"""First moves of the greedy game head, by outcome: a win, a loss, a tie, or a move that goes on.

    python benchmarks/game_ties.py --encoder rad-12-and --classes cReachAvoid --pairs 1000
    python benchmarks/game_ties.py --classes cReachAvoid --authors-head
    python benchmarks/game_ties.py --classes cReachAvoid --seed 7 --alpha 0 0.1 0.25 0.5

For each pair of ``rad-envs evaluate-encoder``'s draw (same seed, same pairs), the head's argmax
token is played once and classed by the rewards of both tasks after it: *win* (the game ends
with a positive reward), *lose*, *tie* (it ends at 0: both tasks rejecting, or both accepting)
or *go* (it does not end). Ties are counted again by whether a winning token was there.

``--authors-head`` drops the encoder's symmetric term first (the shipped ``rad-12-and`` has
one). ``--alpha a ...`` is a probe, not a player: the head's symmetric term set by hand to ``a``
times the authors' kernel (``U = a W``, so the logits are ``W(l − r) + a W(l + r) + b``), then
the whole game played by the ``acyclic`` player. Run it on pairs other than the reported ones
(``--seed``).
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np
import torch

from rad_envs.embedding import EmbeddingCache
from rad_envs.torchrl.encoder import SHIPPED, RadEncoder
from rad_envs.train import evaluate as ev


def first_moves(encoder: RadEncoder, name: str, n: int, seed: int) -> Counter:
    """Outcome counts of the head's first move on ``n`` pairs of class ``name``."""
    sampler = ev.all_task_classes(encoder.n_tokens)[name]
    left, right = ev.draw_pairs(sampler, n, seed)
    cache = EmbeddingCache(encoder)
    with torch.inference_mode():
        logits = encoder.logits(ev._embed(cache, left), ev._embed(cache, right)).numpy()
    tasks = [
        x.to_dfas() if hasattr(x, "to_dfas") else [x.get(i) for i in range(n)]
        for x in (left, right)
    ]
    out: Counter = Counter()
    for lt, rt, lg in zip(*tasks, logits, strict=True):
        r = np.array([(lt.advance([k]).reward(), rt.advance([k]).reward()) for k in range(len(lg))])
        rl, rr = r[int(lg.argmax())]
        kind = "win" if rl > rr else "lose" if rl < rr else "tie" if rl != 0 else "go"
        out[kind] += 1
        if kind == "tie":
            out["tie, a win was there" if (r[:, 0] > r[:, 1]).any() else "tie, no win there"] += 1
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--encoder", default="rad-12-and", help=f"{SHIPPED} or a .safetensors file")
    p.add_argument("--n-tokens", type=int, default=10)
    p.add_argument("--classes", nargs="+", default=["cReachAvoid"])
    p.add_argument("--pairs", type=int, default=1000)
    p.add_argument("--seed", type=int, default=1_000_003, help="evaluate-encoder's by default")
    p.add_argument("--alpha", type=float, nargs="*", default=None)
    p.add_argument(
        "--authors-head",
        action="store_true",
        help="play the first moves with the authors' head alone (drop a symmetric term)",
    )
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.encoder in SHIPPED:
        enc = RadEncoder.pretrained(args.encoder, n_tokens=args.n_tokens)
    else:
        enc = RadEncoder.load(args.encoder).restricted(args.n_tokens)
    enc = enc.requires_grad_(False).eval()
    if args.authors_head and enc.policy_head_sym is not None:
        enc = enc.without_symmetric_head()
    # The probes start from the authors' head alone, whatever head the encoder has.
    base = enc if enc.policy_head_sym is None else enc.without_symmetric_head()
    for name in args.classes:
        counts = first_moves(enc, name, args.pairs, args.seed)
        print(f"{name}: first moves of {args.pairs} pairs (seed {args.seed}): {dict(counts)}")
        for a in args.alpha or []:
            probe = base.with_symmetric_head()
            with torch.no_grad():
                probe.policy_head_sym.weight.copy_(a * probe.policy_head.weight)
            sampler = ev.all_task_classes(enc.n_tokens)[name]
            r = ev.evaluate_class(probe, name, sampler, args.pairs, args.seed, policy="acyclic")
            print(
                f"{name}, U = {a} W, acyclic: accepted {r.accepted:.2%}, rejected "
                f"{r.rejected:.2%}, undecided {r.undecided:.2%}"
            )


if __name__ == "__main__":
    main()
