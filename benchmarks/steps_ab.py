"""Env steps/s of the Python vector APIs in two source trees, wall clock, alternating (A/B).

    python benchmarks/steps_ab.py OTHER_TREE [--rounds 3] [--seconds 2] [--cpu 0]

For each env family (``letter``, ``bisim``, ``buttons``) and task kind (``single``: the default
RAD tasks; ``conj``: ``CompositionalRADSampler`` conjunctions), runs a rollout of 256 envs with
random actions in a fresh process per tree, ``OTHER_TREE`` (a worktree of another commit with its
extension built into it) and this tree in turn, ``rounds`` times, each pinned to one CPU with
``RAYON_NUM_THREADS=1``, and prints the median steps/s of each tree and their ratio. The
alternation spreads a drift of the machine's speed over both trees; run it on an idle machine.
``callgrind_ab.py`` gives the load-independent instruction counts of the same rollouts.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

N = 256
ROLLOUT = """
import sys, time, numpy as np, gymnasium as gym
import rad_envs
from rad_envs import CompositionalRADSampler
from rad_envs.engines.buttons_rooms import ButtonsRoomsEngine
fam, kind, seconds, n = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
rng = np.random.default_rng(1)
tokens = 12 if fam == "letter" else 10
opts = {"sampler": CompositionalRADSampler(n_tokens=tokens)} if kind == "conj" else {}
if fam == "buttons":
    env = ButtonsRoomsEngine(n, "2buttons_2agents", **opts); env.reset(seed=0)
    actions = rng.integers(0, 5, (512, n, 2))
    step = lambda a: env.step(a, "next_step")
else:
    env = gym.make_vec("RadLetter-v0" if fam == "letter" else "RadBisim-v0", num_envs=n, **opts)
    env.reset(seed=0)
    actions = rng.integers(0, 4 if fam == "letter" else 10, (512, n))
    step = env.step
for a in actions[:64]:
    step(a)
steps, start = 0, time.perf_counter()
while (elapsed := time.perf_counter() - start) < seconds:
    for a in actions[:32]:
        step(a)
    steps += 32
print(steps * n / elapsed)
"""


def rate(tree: Path, family: str, kind: str, seconds: float, cpu: int) -> float:
    """Env steps/s of one rollout in ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree), "RAYON_NUM_THREADS": "1"}
    cmd = ["taskset", "-c", str(cpu), sys.executable, "-c", ROLLOUT]
    cmd += [family, kind, str(seconds), str(N)]
    out = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.split()[-1])


def main() -> None:
    """Prints one line per family and task kind."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("other", type=Path)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--cpu", type=int, default=0)
    parser.add_argument("--families", nargs="+", default=["letter", "bisim", "buttons"])
    args = parser.parse_args()
    trees = (args.other.resolve(), Path(__file__).resolve().parents[1])
    for family in args.families:
        for kind in ("single", "conj"):
            runs: list[list[float]] = [[], []]
            for _ in range(args.rounds):
                for i, tree in enumerate(trees):
                    runs[i].append(rate(tree, family, kind, args.seconds, args.cpu))
            a, b = (statistics.median(r) for r in runs)
            each = " / ".join(str([round(x) for x in r]) for r in runs)
            print(f"{family} {kind}: {trees[0].name} {a:,.0f}/s, this tree {b:,.0f}/s, "
                  f"ratio {b / a:.3f} (rounds {each})", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
