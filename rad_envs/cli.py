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


def _torchrl_command(p: argparse.ArgumentParser, module: str, add: str, run: str) -> None:
    # The torchrl extra is imported only when the command runs (and its options are listed).
    import importlib

    try:
        mod = importlib.import_module(module)
    except ImportError as e:
        p.set_defaults(run=lambda args, e=e: sys.exit(f"{p.prog}: {e}"))
        return
    getattr(mod, add)(p)
    p.set_defaults(run=getattr(mod, run))


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``rad-envs``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    # torch is imported only for the command that needs it
    wanted = next((a for a in argv if not a.startswith("-")), None)
    parser = argparse.ArgumentParser(prog="rad-envs", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("demo", help="sample RAD DFAs and explain them (the main job, for now)")
    p.add_argument("-n", type=int, default=3, help="number of DFAs")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-tokens", type=int, default=10)
    p.set_defaults(run=_explain)
    p = sub.add_parser(
        "pretrain",
        help="pretrain a RAD encoder on the bisimulation game (PPO, torchrl)",
        description="Trains a RAD encoder with torchrl PPO on RadBisim-v0 (the JAX anchor's "
        "hyperparameters) and writes rad_encoder.safetensors/.json, learning_curve.csv/.png.",
    )
    if wanted == "pretrain":
        _torchrl_command(p, "rad_envs.torchrl.pretrain", "add_arguments", "run_cli")
    p = sub.add_parser(
        "evaluate-encoder",
        help="bisimulation-game solve rate, exactness and collisions of a RAD encoder",
        description="Greedy solve rate on fresh pairs, distance 0 for bisimilar copies and the "
        "collision rate of non-bisimilar pairs, per task class.",
    )
    if wanted == "evaluate-encoder":
        _torchrl_command(p, "rad_envs.torchrl.evaluate", "add_arguments", "run_cli")
    args = parser.parse_args(argv)
    args.argv = argv[1:]
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
