"""Draws/s of the compositional samplers, and the bisimulation game's construction with one.

    python benchmarks/bench_cdfa_sampler.py [--seconds 1.0] [--json OUT]

Measures, on one thread, ``sample_batch(1024, seed)`` of each compositional class at its
defaults (10 tokens), and single ``sample(seed)`` calls of a sampler whose draws are almost all
empty (three ReachAvoid conjuncts of 6–7 states over 2 tokens, the bisimulation inputs the
``env`` fuzz target found slow; a call gives up with a ValueError after 1,000 empty draws in a
row); then that sampler's ``BisimVectorEnv(3, ...)`` construction (its probe at
construction) and first reset. For a before/after figure, run it in two source trees (each
with its extension built in place) one after the other on an otherwise idle core:

    PYTHONPATH=OTHER_TREE taskset -c 0 python benchmarks/bench_cdfa_sampler.py
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("RAYON_NUM_THREADS", "1")

import rad_envs  # noqa: E402
from rad_envs import (  # noqa: E402
    CompositionalParitySampler,
    CompositionalRADSampler,
    CompositionalReachAvoidRedemptionSampler,
    CompositionalReachAvoidSampler,
    CompositionalReachSampler,
    CompositionalSampler,
    ReachAvoidSampler,
)
from rad_envs.envs.bisim import BisimVectorEnv  # noqa: E402

BATCH = 1024


def mostly_empty() -> CompositionalSampler:
    conjunct = ReachAvoidSampler(n_tokens=2, min_size=6, max_size=7)
    return CompositionalSampler(
        conjunct, min_conjuncts=3, max_conjuncts=3, p_conjuncts=None, max_product_states=512
    )


def draws_per_s(sampler, seconds: float) -> float:
    n, seed, start = 0, 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds or n == 0:
        sampler.sample_batch(BATCH, seed=seed)
        n, seed = n + BATCH, seed + 1
    return n / elapsed


def calls_per_s(sampler, seconds: float) -> tuple[float, float]:
    """Single draws per second, and the share that gave up (a ValueError after the redraws)."""
    n, failed, start = 0, 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds or n == 0:
        try:
            sampler.sample(n)
        except ValueError:
            failed += 1
        n += 1
    return n / elapsed, failed / n


def seconds_of(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.0)
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args()
    samplers = {
        "cRAD": CompositionalRADSampler(),
        "cReach": CompositionalReachSampler(),
        "cReachAvoid": CompositionalReachAvoidSampler(),
        "cParity": CompositionalParitySampler(),
        "cReachAvoidRedemption": CompositionalReachAvoidRedemptionSampler(),
    }
    out = {name: draws_per_s(s, args.seconds) for name, s in samplers.items()}
    out["mostly empty"], out["mostly_empty_gave_up"] = calls_per_s(mostly_empty(), args.seconds)
    env = None

    def build() -> None:
        nonlocal env
        env = BisimVectorEnv(3, sampler=mostly_empty(), max_episode_steps=8)

    out["construct_s"] = min(seconds_of(build) for _ in range(3))
    out["reset_s"] = seconds_of(lambda: env.reset(seed=0))
    print(f"rad_envs from {os.path.dirname(rad_envs.__file__)}")
    print("| sampler | draws/s |\n|---|---:|")
    for name in samplers:
        print(f"| {name} | {out[name]:,.0f} |")
    gave_up = out["mostly_empty_gave_up"]
    print(f"| mostly empty (single calls; {gave_up:.0%} gave up) | {out['mostly empty']:,.0f} |")
    print(f"BisimVectorEnv(3, mostly empty): construct {out['construct_s']:.3f} s (best of 3), ")
    print(f"first reset {out['reset_s']:.3f} s")
    print(f"{platform.machine()}, {os.cpu_count()} cpus, load average {os.getloadavg()[0]:.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
