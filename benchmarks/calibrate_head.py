"""The game head's symmetric term, calibrated on validation pairs: ``U = a W``, one scalar ``a``.

    python benchmarks/calibrate_head.py --encoder rad-12-and --seed 7 --pairs 1000 \\
        --alpha 0 0.05 0.1 0.15 0.2 0.25 0.3 0.35 --output OUT.safetensors

The authors' head, ``W(l − r) + b``, cannot rank a tie token low in both orders of a pair
(``docs/encoder.md#ties-what-the-authors-head-cannot-rank-low``); a term ``U(l + r)`` can. PPO
on the frozen encoder leaves ``U`` near zero, so this script fits it instead, as a one-parameter
family ``U = a W`` (logits ``W((1 + a) l − (1 − a) r) + b``). For each ``a`` of the grid it plays
every task class's pairs with the acyclic player, as ``rad-envs evaluate-encoder --policy
acyclic`` does, and divides the solve rate by the best possible on the same pairs
(``benchmarks/game_bound.py``'s exhaustive search). The chosen ``a`` has the largest smallest
share over the classes (the first of a tie). The pairs are drawn with ``--seed``: give it a seed
other than the evaluation's (1,000,003), so that the reported solve rates are measured on pairs
the choice never saw.

The encoder written to ``--output`` is the input's, the same embeddings bit for bit, with that
term added to its game head; its JSON's metadata gains ``head_calibration`` (the grid, every
share, the choice and this command). An input that has the term already, as the shipped
``rad-12-and`` has, is calibrated again from its authors' head alone, so the command above
reproduces the shipped file.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time

import torch
from game_bound import solvable

from rad_envs.torchrl.encoder import SHIPPED, RadEncoder, shipped_path
from rad_envs.train import evaluate as ev


def best_possible(sampler, n: int, seed: int) -> float:
    """The share of the class's pairs that some word wins (``game_bound.py``'s search)."""
    return solvable(sampler, n, seed)["solvable"]


def with_alpha(encoder: RadEncoder, a: float) -> RadEncoder:
    """A copy of ``encoder`` whose head's symmetric term is ``a`` times its linear kernel."""
    out = encoder.with_symmetric_head()
    with torch.no_grad():
        out.policy_head_sym.weight.copy_(a * out.policy_head.weight)
    return out.requires_grad_(False).eval()


def shares_of(
    encoder: RadEncoder, classes: dict, pairs: int, seed: int, grid: list[float]
) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
    """The best possible per class, and per ``a`` of the grid the acyclic player's share of it."""
    best = {}
    for name, sampler in classes.items():
        best[name] = best_possible(sampler, pairs, seed)
        print(f"{name}: best possible {best[name]:.2%}", file=sys.stderr)
    shares: dict[str, dict[str, float]] = {}
    for a in grid:
        probe = with_alpha(encoder, a)
        t0 = time.perf_counter()
        row = {}
        for name, sampler in classes.items():
            r = ev.evaluate_class(probe, name, sampler, pairs, seed, policy="acyclic")
            row[name] = r.accepted / best[name] if best[name] else 1.0
        shares[str(a)] = row
        print(
            f"a = {a}: smallest share {min(row.values()):.2%} ({min(row, key=row.get)}), "
            f"{time.perf_counter() - t0:.0f} s",
            file=sys.stderr,
        )
    return best, shares


def choose(grid: list[float], shares: dict[str, dict[str, float]]) -> float:
    """The ``a`` whose smallest share over the classes is largest (the first of a tie)."""
    return max(grid, key=lambda a: (min(shares[str(a)].values()), -grid.index(a)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--encoder", default="rad-12-and", help=f"{SHIPPED} or a .safetensors file")
    p.add_argument("--n-tokens", type=int, default=10, help="the classes' alphabet")
    p.add_argument("--classes", nargs="+", default=None, help="default: every class")
    p.add_argument("--pairs", type=int, default=1000)
    p.add_argument("--seed", type=int, default=7, help="not the evaluation's (1,000,003)")
    p.add_argument("--alpha", type=float, nargs="+", required=True)
    p.add_argument("--output", default=None, help="write the calibrated encoder here")
    args = p.parse_args()
    if args.seed == 1_000_003:
        p.error("--seed: the evaluation's own pairs; calibrate on other pairs")
    torch.set_num_threads(1)
    path = shipped_path(args.encoder) if args.encoder in SHIPPED else args.encoder
    full = RadEncoder.load(path)
    if full.policy_head_sym is not None:
        print("--encoder: its symmetric term is dropped and fitted again", file=sys.stderr)
        full = full.without_symmetric_head()
    enc = full.restricted(args.n_tokens).requires_grad_(False).eval()
    every = ev.all_task_classes(args.n_tokens)
    classes = {name: every[name] for name in args.classes or every}
    best, shares = shares_of(enc, classes, args.pairs, args.seed, args.alpha)
    print("| a | " + " | ".join(classes) + " | smallest |")
    print("|---:|" + "---:|" * (len(classes) + 1))
    for a, row in shares.items():
        cells = " | ".join(f"{row[n]:.1%}" for n in classes)
        print(f"| {a} | {cells} | {min(row.values()):.1%} |")
    chosen = choose(args.alpha, shares)
    print(f"chosen: a = {chosen}")
    if args.output:
        meta = dict(full.metadata)
        meta["head_calibration"] = {
            "alpha": chosen,
            "grid": args.alpha,
            "seed": args.seed,
            "pairs": args.pairs,
            "n_tokens": args.n_tokens,
            "player": "acyclic",
            "best_possible": best,
            "shares": shares,
            "command": "python benchmarks/calibrate_head.py " + shlex.join(sys.argv[1:]),
        }
        with_alpha(full, chosen).save(args.output, metadata=meta)
        print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
