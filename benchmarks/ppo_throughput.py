"""Frames per second of the whole LetterWorld PPO loop, per way of using the cores.

    python benchmarks/ppo_throughput.py --frames 32768

Runs, one after another in this process, the same short training (evaluation excluded from the
timing) with: one collector process and 1 or 2 torch threads; torchrl's ``MultiSyncCollector``
with 2 worker processes; torchrl's ``DistributedCollector`` with 2 local nodes (``"mp"``). Each
for the frozen encoder and the end-to-end one.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import replace

from rad_envs.train import letter

SETUPS = {
    "Collector, 1 thread": dict(threads=1, collectors=1),
    "Collector, 2 threads": dict(threads=2, collectors=1),
    "MultiSyncCollector, 2 workers": dict(threads=1, collectors=2),
    "DistributedCollector, 2 local nodes": dict(threads=1, collectors=2, distributed="mp"),
}


def main(argv: list[str] | None = None) -> int:
    """Prints a markdown table of frames/s per setup and encoder mode."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=32768)
    p.add_argument(
        "--modes", nargs="+", default=["frozen", "scratch"], choices=letter.ENCODER_MODES
    )
    args = p.parse_args(argv)
    base = letter.LetterPPOConfig(
        total_frames=args.frames, eval_every=10**12, eval_episodes=16, ood_episodes=16
    )
    print(f"load average at the start: {os.getloadavg()[0]:.2f}\n")
    print("| setup | " + " | ".join(f"{m} frames/s" for m in args.modes) + " |")
    print("|---|" + "---:|" * len(args.modes))
    for name, kw in SETUPS.items():
        cells = []
        for mode in args.modes:
            result = letter.train(replace(base, encoder=mode, **kw), ood=False)
            # the collector's start-up is in the first update; the rate is over the rest
            first, last = result.curve[1], result.curve[-1]
            rate = (last["frames"] - first["frames"]) / (
                last["train_seconds"] - first["train_seconds"]
            )
            cells.append(f"{rate:.0f}")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
