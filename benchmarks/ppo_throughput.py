"""Frames per second of the whole PPO loop: LetterWorld per way of using the cores, and the
faster loop against the old one for both trainers.

    python benchmarks/ppo_throughput.py --frames 32768            # LetterWorld setups
    python benchmarks/ppo_throughput.py --compare --rounds 3      # old vs new loop, both trainers
    python benchmarks/ppo_throughput.py --compare --threads 2     # the same, 2 torch threads
    python benchmarks/ppo_throughput.py --compare --trainers letter   # LetterWorld only

Without ``--compare`` it runs, one after another in this process, the same short LetterWorld
training (evaluation excluded from the timing) with: one collector process and 1 or 2 torch
threads; torchrl's ``MultiSyncCollector`` with 2 worker processes; torchrl's
``DistributedCollector`` with 2 local nodes (``"mp"``). Each for the frozen encoder and the
end-to-end one.

With ``--compare`` it runs the old loop (``shared_trunk=False``: torchrl's step machinery and
tensordict modules in collection, separate trunk passes for actor, critic and values, torchrl's
``ClipPPOLoss``, Adam stepped tensor by tensor) and the new one (the default: each trainer's
``FastRollout`` stepping the Rust engine directly, one trunk pass per minibatch, values from the
collection's features, the loss as plain tensor ops (in buttons-and-rooms with the two heads'
first layers in one matmul), fused Adam) alternately, ``--rounds`` times each, at the trainers'
default settings (``--threads`` torch threads, default 1), so that both see the same machine
load; it prints
frames/s of each (wall time, and the process's CPU time, which other jobs on a shared machine
disturb less), their ratios, the FLOPs per frame of each (the profiler's matmul and convolution
counts over one update: collection, values, every minibatch's forward and backward) and what
share of this machine's measured float32 matmul peak (a 1024² ``torch.mm`` loop) the new loop's
frames/s reach. For LetterWorld it also prints the floor of any loop with the same maths and
torch's kernels (:func:`letter_floor`): the frames/s of an update that did only the work its
maths cannot skip (the network's passes, the draws, the env steps, the loss terms, the
clipping and the optimiser steps).
"""  # noqa: D205

from __future__ import annotations

import argparse
import functools
import os
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from rad_envs.train import _update, buttons_rooms, letter  # noqa: E402

TRAINERS = ("letter", "buttons_rooms")
SETUPS = {
    "Collector, 1 thread": dict(threads=1, collectors=1),
    "Collector, 2 threads": dict(threads=2, collectors=1),
    "MultiSyncCollector, 2 workers": dict(threads=1, collectors=2),
    "DistributedCollector, 2 local nodes": dict(threads=1, collectors=2, distributed="mp"),
}


def matmul_peak(seconds: float = 1.0, n: int = 1024) -> float:
    """float32 FLOP/s of a ``torch.mm`` loop on this machine with the current torch threads."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    torch.mm(a, b)
    done, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        torch.mm(a, b)
        done += 1
    return 2 * n**3 * done / (time.perf_counter() - start)


def _rate(curve: list[dict]) -> float:
    # the first update holds the start-up; the rate is over the rest
    first, last = curve[1], curve[-1]
    return (last["frames"] - first["frames"]) / (last["train_seconds"] - first["train_seconds"])


def _cpu_rate(marks: list[tuple[int, float]]) -> float:
    # frames per second of this process's CPU time, from the second update to the last but
    # one (the first holds the start-up, the last an evaluation): steadier than wall time on
    # a machine other jobs share
    (f0, c0), (f1, c1) = marks[1], marks[-2]
    return (f1 - f0) / (c1 - c0)


def _run(trainer: str, config, old: bool = False, **kw) -> tuple[list[dict], float]:
    """The curve of one run and its frames per CPU second."""
    module = letter if trainer == "letter" else buttons_rooms
    marks: list[tuple[int, float]] = []

    def mark(row: dict) -> None:
        marks.append((row["frames"], time.process_time()))

    # the old loop also stepped Adam tensor by tensor
    module.adam = functools.partial(_update.adam, fused=not old)
    try:
        if trainer == "letter":
            curve = letter.train(replace(config, **kw), mark, ood=False).curve
        else:
            curve = buttons_rooms.train(replace(config, **kw), mark).curve
    finally:
        module.adam = _update.adam
    return curve, _cpu_rate(marks) if len(marks) >= 4 else float("nan")


def flops_per_frame(trainer: str, config) -> float:
    """FLOPs per frame of one update (collection, values, every minibatch's forward and
    backward; two one-episode evaluations included), from the profiler's counts of the matmul
    and convolution ops (``torch.utils.flop_counter.FlopCounterMode`` cannot walk tensordict
    modules).
    """  # noqa: D205
    from torch.profiler import ProfilerActivity, profile

    one = replace(config, total_frames=config.frames_per_batch, eval_episodes=1)
    with profile(activities=[ProfilerActivity.CPU], with_flops=True) as prof:
        _run(trainer, one, old=not config.shared_trunk)
    total = sum(e.flops for e in prof.events() if e.flops)
    return total / one.frames_per_batch


def letter_floor(config: letter.LetterPPOConfig, rounds: int = 50) -> float:
    """Frames/s of a LetterWorld update that did only the work its maths cannot skip.

    Per update: ``steps_per_env`` collection steps (a forward pass of the trunk and policy head
    at a batch of ``num_envs`` without gradients, the categorical draw and its log-probability,
    one step of the Rust engine with a masked reset of the ended envs), then ``epochs ×
    minibatches`` minibatches (the trunk and both heads forward at ``minibatch_size``, the
    clipped PPO loss terms, the backward pass, the gradient-norm clipping, a fused Adam step).
    Grids and embeddings are random (the convolutions and matmuls are dense: their cost does
    not depend on the values); the embeddings of new tasks, GAE and every copy are left out.
    Timed on this thread's CPU clock. No loop with the same maths and torch's kernels can be
    faster.
    """
    env = letter.make_env(replace(config, encoder="no_task"), config.num_envs)
    engine = env.engine
    engine.reset(seed=0)
    shape = env.observation_spec["grid"].shape[-3:]
    agent = letter.make_agent(replace(config, encoder="frozen"), shape[0])
    trunk, policy, value = agent.trunk, agent.network["policy"], agent.network["value"]
    optim = _update.adam(agent.params, config.lr, config.adam_eps)
    clip = _update.ClipPPO(
        config.clip_epsilon, config.entropy_coef, config.value_coef, normalize_advantage=True
    )

    def inputs(n: int) -> tuple[torch.Tensor, torch.Tensor]:
        return torch.randint(0, 2, (n, *shape), dtype=torch.uint8), torch.randn(n, 32)

    def cost(f: Callable[[], object]) -> float:
        for _ in range(5):
            f()
        start = time.thread_time()
        for _ in range(rounds):
            f()
        return (time.thread_time() - start) / rounds

    small, big = inputs(config.num_envs), inputs(config.minibatch_size)
    m = config.minibatch_size
    action, old_log_prob = torch.randint(0, 4, (m,)), torch.full((m,), -1.4)
    advantage, target = torch.randn(m, 1), torch.randn(m, 1)

    def step() -> None:
        with torch.no_grad():
            logits = policy(trunk.features(*small))
            dist = torch.distributions.Categorical(logits=logits, validate_args=False)
            a = dist.sample()
            dist.log_prob(a)
        out = engine.step(a.numpy(), "disabled")
        done = out["terminated"] | out["truncated"]
        if done.any():
            engine.reset(reset_mask=done)

    def minibatch() -> None:
        x = trunk.features(*big)
        terms = clip(policy(x), value(x), action, old_log_prob, advantage, target)
        optim.zero_grad(set_to_none=True)
        sum(v for k, v in terms.items() if k.startswith("loss_")).backward()
        torch.nn.utils.clip_grad_norm_(agent.params, config.max_grad_norm)
        optim.step()

    n_minibatches = config.epochs * (config.frames_per_batch // config.minibatch_size)
    seconds = config.steps_per_env * cost(step) + n_minibatches * cost(minibatch)
    env.close()
    return config.frames_per_batch / seconds


def compare(frames: int, rounds: int, threads: int = 1, trainers: tuple = TRAINERS) -> None:
    """Old vs new loop of the trainers, alternately in this process."""
    kw = dict(eval_every=10**12, eval_episodes=4, threads=threads)
    configs = {
        "letter": letter.LetterPPOConfig(**kw),
        "buttons_rooms": buttons_rooms.ButtonsRoomsPPOConfig(**kw),
    }
    configs = {k: v for k, v in configs.items() if k in trainers}
    torch.set_num_threads(threads)
    peak = matmul_peak()
    print(f"load average at the start: {os.getloadavg()[0]:.2f}; matmul peak {peak / 1e9:.1f}")
    print(f"GFLOP/s (float32, {threads} torch thread(s))\n")
    print(
        "| trainer | old frames/s | new frames/s | new/old | old frames/CPU-s | new frames/CPU-s "
        "| new/old (CPU) | old FLOPs/frame | new FLOPs/frame | new share of matmul peak |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for trainer, base in configs.items():
        base = replace(base, total_frames=max(frames, 4 * base.frames_per_batch))
        rates: dict[bool, list[float]] = {False: [], True: []}
        cpu: dict[bool, list[float]] = {False: [], True: []}
        for _ in range(rounds):
            for shared in (False, True):
                run, per_cpu = _run(trainer, base, old=not shared, shared_trunk=shared)
                rates[shared].append(_rate(run))
                cpu[shared].append(per_cpu)
        old, new = (statistics.median(rates[k]) for k in (False, True))
        c_old, c_new = (statistics.median(cpu[k]) for k in (False, True))
        f_old = flops_per_frame(trainer, replace(base, shared_trunk=False))  # Adam: no FLOPs
        f_new = flops_per_frame(trainer, replace(base, shared_trunk=True))
        print(
            f"| {trainer} | {old:.0f} | {new:.0f} | {new / old:.2f} | {c_old:.0f} | {c_new:.0f} | "
            f"{c_new / c_old:.2f} | {f_old / 1e6:.2f} M | {f_new / 1e6:.2f} M | "
            f"{new * f_new / peak:.1%} |",
            flush=True,
        )
        if trainer == "letter":
            floor = letter_floor(base)
            print(
                f"floor (the work the maths cannot skip): {floor:.0f} frames/CPU-s, "
                f"{floor / c_old:.2f} × the old loop's, {c_new / floor:.0%} of it reached",
                flush=True,
            )
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f}")


def main(argv: list[str] | None = None) -> int:
    """Prints a markdown table of frames/s per setup and encoder mode (or ``--compare``'s)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=32768)
    p.add_argument(
        "--modes", nargs="+", default=["frozen", "scratch"], choices=letter.ENCODER_MODES
    )
    p.add_argument("--compare", action="store_true", help="old vs new loop, both trainers")
    p.add_argument("--rounds", type=int, default=3, help="--compare: runs of each loop")
    p.add_argument("--threads", type=int, default=1, help="--compare: torch threads")
    p.add_argument("--trainers", nargs="+", default=TRAINERS, choices=TRAINERS, help="--compare")
    args = p.parse_args(argv)
    if args.threads < 1:
        p.error(f"--threads: must be >= 1, got {args.threads}")
    if args.compare:
        compare(args.frames, args.rounds, args.threads, tuple(args.trainers))
        return 0
    base = letter.LetterPPOConfig(
        total_frames=args.frames, eval_every=10**12, eval_episodes=16, ood_episodes=16
    )
    print(f"load average at the start: {os.getloadavg()[0]:.2f}\n")
    print("| setup | " + " | ".join(f"{m} frames/s" for m in args.modes) + " |")
    print("|---|" + "---:|" * len(args.modes))
    for name, kw in SETUPS.items():
        cells = []
        for mode in args.modes:
            rate = _rate(letter.train(replace(base, encoder=mode, **kw), ood=False).curve)
            cells.append(f"{rate:.0f}")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
