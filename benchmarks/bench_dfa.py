"""DFA engine throughput: rad_envs vs the authors' JAX dfax vs the ``dfa`` library, in one run.

    python benchmarks/bench_dfa.py [--no-anchor] [--seconds 1.0]

Measures RAD sampling, advance + canonicalise, minimise and featurise, as single calls from
Python and as batches of 1024 and 4096 on one core (RAYON_NUM_THREADS=1; batches this size run
serially anyway). dfax runs in its own venv (benchmarks/README.md) as a subprocess, compile time
excluded. Prints a markdown table of items/s and the ratio to dfax.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("RAYON_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from rad_envs import RADSampler  # noqa: E402
from rad_envs.interop import to_dfa  # noqa: E402

ANCHOR = Path(os.environ.get("RAD_ANCHOR_VENV", "/root/.cache/rad_envs/venv-anchor")) / "bin/python"


def rate(fn, items, seconds):
    fn()
    calls, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds or calls < 3:
        fn()
        calls += 1
    return calls * items / elapsed


def ours(seconds, sizes):
    sampler = RADSampler()
    out = {}
    seeds = iter(range(10**9))
    out["sample_single"] = rate(lambda: sampler.sample(next(seeds)), 1, seconds)
    d = sampler.sample(0)
    out["advance_minimize_single"] = rate(lambda: d.advance(1), 1, seconds)
    for n in sizes:
        out[f"sample_batch_{n}"] = rate(lambda n=n: sampler.sample_batch(n, seed=1), n, seconds)
        base = sampler.sample_batch(n, seed=1)
        tokens = (np.arange(n) % 10).astype(np.int64)
        work = base.copy()

        def advance(work=work, base=base, tokens=tokens):
            # Restore the tasks first so every call does real progressions, not stutters.
            np.copyto(work.transitions, base.transitions)
            np.copyto(work.accepting, base.accepting)
            np.copyto(work.n_states, base.n_states)
            work.advance(tokens)

        out[f"advance_minimize_{n}"] = rate(advance, n, seconds)

        def minimize(work=work, base=base):
            np.copyto(work.transitions, base.transitions)
            np.copyto(work.accepting, base.accepting)
            np.copyto(work.n_states, base.n_states)
            work.canonicalize()

        out[f"minimize_{n}"] = rate(minimize, n, seconds)
        out[f"featurize_{n}"] = rate(base.featurize, n, seconds)
    return out


def dfa_library(seconds):
    dfas = [to_dfa(d) for d in RADSampler().sample_batch(200, seed=2)]
    it = iter(range(10**9))

    def step():
        i = next(it)
        dfas[i % 200].advance([i % 10]).minimize()

    return {"advance_minimize_single": rate(step, 1, seconds)}


def anchor(sizes):
    if not ANCHOR.exists():
        print(f"(no anchor venv at {ANCHOR}: dfax column left empty)", file=sys.stderr)
        return {}
    script = Path(__file__).parent / "anchor" / "bench_dfax.py"
    cmd = [str(ANCHOR), str(script), "--json", "--sizes", *map(str, sizes)]
    res = subprocess.run(
        cmd, capture_output=True, text=True, check=True, env={**os.environ, "JAX_PLATFORMS": "cpu"}
    )
    return json.loads(res.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=1.0)
    parser.add_argument("--no-anchor", action="store_true")
    parser.add_argument("--sizes", type=int, nargs="*", default=[1024, 4096])
    args = parser.parse_args()
    us = ours(args.seconds, args.sizes)
    lib = dfa_library(args.seconds)
    jx = {} if args.no_anchor else anchor(args.sizes)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores; RAYON_NUM_THREADS=1\n")
    print("| operation | rad_envs (/s) | dfax (/s) | dfa library (/s) | rad_envs / dfax |")
    print("|---|---:|---:|---:|---:|")
    for key, value in us.items():
        j, lb = jx.get(key), lib.get(key)
        ratio = f"{value / j:,.0f}×" if j else "–"
        cells = [f"{value:,.0f}", f"{j:,.0f}" if j else "–", f"{lb:,.0f}" if lb else "–", ratio]
        print(f"| {key} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
