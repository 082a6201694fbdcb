"""The ``rad-envs`` command."""

from __future__ import annotations

import argparse
import json
import os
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


def _record(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    try:
        from rad_envs.rerun import record
    except ImportError as e:
        parser.error(str(e))
    if "" not in sys.path and os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())  # --policy mymodule:act finds ./mymodule.py
    try:
        env_kwargs = json.loads(args.env_kwargs) if args.env_kwargs else None
    except json.JSONDecodeError as e:
        parser.error(f"--env-kwargs: not JSON ({e})")
    if env_kwargs is not None and not isinstance(env_kwargs, dict):
        parser.error("--env-kwargs: expected a JSON object")
    policy, seed, mode = args.policy, args.seed, None
    if args.agent is not None:
        if args.policy is not None:
            parser.error("--agent, --policy: give one of them")
        if args.env != "RadLetter-v0":
            parser.error(f"--agent: a LetterWorld agent acts in RadLetter-v0, not {args.env}")
        policy, kwargs, seed, mode = _agent_policy(args.agent, parser)
        env_kwargs = {**kwargs, **(env_kwargs or {})}
        seed = args.seed if args.seed is not None else seed
    try:
        import contextlib

        with mode if mode is not None else contextlib.nullcontext():
            summaries = record(
                args.env,
                policy,
                args.episodes,
                args.out,
                seed=seed,
                env_kwargs=env_kwargs,
                max_steps=args.max_steps,
            )
    except (OSError, ValueError, TypeError) as e:
        parser.error(str(e))
    for s in summaries:
        ret = ", ".join(f"{k} {v:g}" for k, v in s.returns.items())
        end = "terminated" if s.terminated else ("truncated" if s.truncated else "stopped")
        tasks = ", ".join(f"{k} {v}" for k, v in s.outcomes.items())
        print(f"episode {s.index}: {s.length} steps, {end}, return {ret}; {tasks}")
    print(f"wrote {args.out} ({len(summaries)} episodes); view it with: rerun {args.out}")
    return 0


def _agent_policy(path: str, parser: argparse.ArgumentParser):
    """A saved LetterWorld PPO agent as a policy, with its env options and map seed."""
    try:
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        from rad_envs.torchrl import ppo
    except ImportError as e:
        parser.error(f"--agent: {e}")
    try:
        agent, config = ppo.load_agent(path)
    except (OSError, ValueError, KeyError) as e:
        parser.error(f"--agent: cannot load {path}: {e}")
    kwargs = ppo.gym_env_kwargs(config)
    # Actions are sampled, as in training and evaluation.
    mode = set_exploration_type(ExplorationType.RANDOM)
    return ppo.observation_policy(agent), kwargs, config.seed, mode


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
    p = sub.add_parser(
        "demo",
        help="the main job: PPO on RadLetter-v0 with the shipped RAD encoder (torchrl)",
        description="Trains a LetterWorld policy on the frozen pretrained RAD embedding of its "
        "task for a few minutes, evaluates it on fresh tasks and writes a learning-curve PNG, "
        "the weights and a rerun recording of evaluation episodes.",
    )
    if wanted == "demo":
        _torchrl_command(p, "rad_envs.torchrl.demo", "add_arguments", "run_cli")
    p = sub.add_parser("explain", help="sample RAD DFAs and explain them in words")
    p.add_argument("-n", type=int, default=3, help="number of DFAs")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-tokens", type=int, default=10)
    p.set_defaults(run=_explain)
    p = sub.add_parser(
        "record",
        help="record episodes to a rerun .rrd file (needs the rerun extra)",
        description="Runs a policy (random by default) in a rad_envs env and writes the episodes "
        "to an .rrd file that `rerun FILE` opens: map, agents and paths, labels read, the task "
        "DFA with its current state, rewards, events.",
    )
    p.add_argument("--env", default="RadLetter-v0", help="a Gymnasium or PettingZoo id")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--out", default="episodes.rrd", help="the .rrd file to write")
    p.add_argument(
        "--policy",
        default=None,
        help="module:callable, a callable observation -> action or a torchrl actor "
        "(default: random actions)",
    )
    p.add_argument(
        "--agent",
        default=None,
        help="a LetterWorld PPO agent (policy.safetensors of rad-envs demo or ppo.save_agent); "
        "the env then gets the agent's options and map (its seed)",
    )
    p.add_argument("--seed", type=int, default=None, help="seeds the env and the random policy")
    p.add_argument(
        "--env-kwargs", default=None, help="env options as JSON, e.g. '{\"fixed_map\": false}'"
    )
    p.add_argument("--max-steps", type=int, default=None, help="cut episodes after this many steps")
    p.set_defaults(run=lambda a, p=p: _record(a, p))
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
