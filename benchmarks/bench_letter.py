"""Env steps/s of ``RadLetter-v0`` on one core, side by side with its baselines, in one run.

Run from the repository root (``make build-inplace`` first):

    python benchmarks/bench_letter.py                     # sizes 1 64 1024 4096, 2 s each
    python benchmarks/bench_letter.py --sizes 1024 --seconds 5 --no-anchor

What it measures, per ``num_envs`` (random actions drawn beforehand; full observations, NEXT_STEP
autoreset everywhere; warm-up and JAX compilation excluded):

- **Rust batch call**: ``env.engine.bench``, the core's ``step`` looped in Rust into one
  set of buffers (no Python per step).
- **Python vector API**: ``gymnasium.make_vec("RadLetter-v0", num_envs=N).step(actions)``,
  fresh arrays and the Gymnasium info dict every step.
- **step_into**: the same env writing into caller-owned buffers.
- **SyncVectorEnv**: ``gymnasium.make_vec(..., vectorization_mode="sync")``, i.e. N single
  ``LetterEnv``s behind Gymnasium's wrappers (the baseline of the ratio column).
- **JAX**: the authors' ``TokenEnv(n_agents=1)`` + ``DFAWrapper`` (dfa-gym), ``jit(vmap(step))``,
  run by ``benchmarks/anchor/bench_token_env.py`` in the anchor venv as a subprocess.

Everything is pinned to one CPU (``os.sched_setaffinity``; the JAX subprocess inherits it) and
``RAYON_NUM_THREADS=1`` is set before ``rad_envs`` is imported.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

os.environ["RAYON_NUM_THREADS"] = "1"
# numpy's OpenBLAS threads would otherwise spin on the one pinned core.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))  # this checkout's rad_envs, not an installed one

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import rad_envs  # noqa: E402, F401  (registers RadLetter-v0)

ANCHOR_PY = Path("/root/.cache/rad_envs/venv-anchor/bin/python")


def timed(step, n: int, seconds: float, min_calls: int = 3) -> float:
    """Steps/s of calling ``step(t)`` repeatedly for about ``seconds`` (after 3 warm-up calls)."""
    for t in range(3):
        step(t)
    calls, start = 0, time.perf_counter()
    while calls < min_calls or time.perf_counter() - start < seconds:
        step(calls)
        calls += 1
    return calls * n / (time.perf_counter() - start)


def actions_for(n: int, rows: int = 64) -> np.ndarray:
    return np.random.default_rng(0).integers(0, 4, (rows, n), dtype=np.int64)


def bench_rust(n: int, seconds: float) -> float:
    env = gym.make_vec("RadLetter-v0", num_envs=n)
    env.reset(seed=0)
    core = env.engine
    acts = actions_for(n, 16)
    core.bench(acts)  # warm-up
    # Calibrate the number of steps per call to fill about `seconds`.
    per_step = core.bench(acts) / 16
    t = max(16, int(seconds / max(per_step, 1e-9)))
    acts = np.random.default_rng(1).integers(0, 4, (t, n), dtype=np.int64)
    return t * n / core.bench(acts)


def bench_vector(n: int, seconds: float) -> float:
    env = gym.make_vec("RadLetter-v0", num_envs=n)
    env.reset(seed=0)
    acts = actions_for(n)
    return timed(lambda t: env.step(acts[t % len(acts)]), n, seconds)


def bench_step_into(n: int, seconds: float) -> float:
    env = gym.make_vec("RadLetter-v0", num_envs=n)
    env.reset(seed=0)
    buffers = env.make_buffers()
    acts = actions_for(n)
    return timed(lambda t: env.step_into(acts[t % len(acts)], buffers), n, seconds)


def bench_sync(n: int, seconds: float) -> float:
    env = gym.make_vec("RadLetter-v0", num_envs=n, vectorization_mode="sync")
    env.reset(seed=0)
    acts = actions_for(n)
    return timed(lambda t: env.step(acts[t % len(acts)]), n, seconds, min_calls=2)


def bench_jax(sizes: list[int], seconds: float) -> dict[int, float]:
    script = ROOT / "anchor" / "bench_token_env.py"
    if not ANCHOR_PY.exists():
        print(f"anchor venv missing ({ANCHOR_PY}); skipping the JAX column", file=sys.stderr)
        return {}
    cmd = [str(ANCHOR_PY), str(script), "--sizes", *map(str, sizes), "--seconds", str(seconds)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    return {r["num_envs"]: r["steps_per_s"] for r in rows}


def fmt(x: float | None) -> str:
    if x is None:
        return "—"
    if x >= 1e6:
        return f"{x / 1e6:.2f} M"
    if x >= 1e3:
        return f"{x / 1e3:.1f} k"
    return f"{x:.0f}"


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--cpu", type=int, default=0, help="the CPU to pin to (-1: no pinning)")
    parser.add_argument("--no-anchor", action="store_true", help="skip the JAX column")
    parser.add_argument("--no-sync", action="store_true", help="skip the SyncVectorEnv column")
    args = parser.parse_args()
    if args.cpu >= 0:
        os.sched_setaffinity(0, {args.cpu})

    rows = []
    for n in args.sizes:
        row = {
            "num_envs": n,
            "rust": bench_rust(n, args.seconds),
            "vector": bench_vector(n, args.seconds),
            "step_into": bench_step_into(n, args.seconds),
            "sync": None if args.no_sync else bench_sync(n, args.seconds),
        }
        rows.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
    jax = {} if args.no_anchor else bench_jax(args.sizes, args.seconds)
    for row in rows:
        row["jax"] = jax.get(row["num_envs"])

    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
    ).stdout.strip()
    print(f"\nRadLetter-v0, env steps/s, one core of {cpu_name()}, commit {commit}")
    print(
        f"command: RAYON_NUM_THREADS=1 python benchmarks/bench_letter.py {' '.join(sys.argv[1:])}"
    )
    print()
    print(
        "| num_envs | Rust batch call | Python vector API | step_into | SyncVectorEnv "
        "| JAX TokenEnv+DFAWrapper | vector / Sync | vector / JAX |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        ratio_sync = f"{r['vector'] / r['sync']:,.0f}×" if r["sync"] else "—"
        ratio_jax = f"{r['vector'] / r['jax']:,.0f}×" if r["jax"] else "—"
        print(
            f"| {r['num_envs']} | {fmt(r['rust'])} | {fmt(r['vector'])} | {fmt(r['step_into'])} "
            f"| {fmt(r['sync'])} | {fmt(r['jax'])} | {ratio_sync} | {ratio_jax} |"
        )


if __name__ == "__main__":
    main()
