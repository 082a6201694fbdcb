"""The ``rad-envs`` command."""

from __future__ import annotations

import argparse
import sys


def _explain(args: argparse.Namespace) -> int:
    from rad_envs import RADSampler

    sampler = RADSampler(n_tokens=args.n_tokens)
    print(f"{args.n} DFAs from {sampler!r}, seed {args.seed}:\n")
    for i in range(args.n):
        d = sampler.sample(args.seed + i)
        word = d.shortest_accepting_word()
        print(f"DFA {i}: {d.n_states} states, accepting {d.accepting.nonzero()[0].tolist()}")
        for q in range(d.n_states):
            moves = {}
            for a, t in enumerate(d.transitions[q].tolist()):
                moves.setdefault(t, []).append(a)
            out = ", ".join(f"{toks} -> {t}" for t, toks in moves.items() if t != q)
            kind = "accepting sink" if d.accepting[q] else ("rejecting sink" if not out else "")
            print(f"  state {q}: {out or ''}{kind}")
        print(f"  shortest accepted word: {word}")
        if word:
            print(f"  progression by {word[0]}: {d.advance(word[0]).n_states} states\n")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``rad-envs``."""
    parser = argparse.ArgumentParser(prog="rad-envs", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("demo", help="sample RAD DFAs and explain them (the main job, for now)")
    p.add_argument("-n", type=int, default=3, help="number of DFAs")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-tokens", type=int, default=10)
    p.set_defaults(run=_explain)
    args = parser.parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
