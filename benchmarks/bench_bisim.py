"""Env steps/s of ``RadBisim-v0`` beside the authors' JAX ``DFABisimEnv``, in one run.

Run from the repository root with the project venv (the extension built in place):

    python benchmarks/bench_bisim.py                 # 16, 256, 1024 envs; JAX anchor included
    python benchmarks/bench_bisim.py --no-anchor --seconds 1

Measured, all with the default ``RADSampler()``, ternary reward, 100-step episodes and uniformly
random actions (drawn before timing, from a pool of 1000 steps):

- ``python``: ``BisimVectorEnv.step`` (the native Gymnasium vector env, NEXT_STEP autoreset,
  fresh arrays and the info dict every call);
- ``rust``: the core alone, ``cargo run --release --example bench_bisim`` (actions drawn in
  Rust; no Python);
- ``torchrl``: ``BisimTorchEnv.step_and_maybe_reset`` (what a torchrl collector calls);
- ``sync``: Gymnasium ``SyncVectorEnv`` over single ``BisimEnv``s (a Python loop over envs);
- ``jax``: the JAX ``DFABisimEnv`` vmapped and jitted, compile excluded, run by
  ``benchmarks/anchor/bench_bisim.py`` in the anchor venv (its ``step`` auto-resets).

Prints a markdown table (rows for benchmarks/README.md) with each figure's ratio to the JAX
anchor measured in the same run, then the machine and the command.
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

import numpy as np
from gymnasium.vector import SyncVectorEnv

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rad_envs.envs.bisim import BisimEnv, BisimVectorEnv  # noqa: E402

ANCHOR_PY = Path("/root/.cache/rad_envs/venv-anchor/bin/python")
POOL = 1000


def timed(step, n: int, seconds: float, min_calls: int = 3) -> tuple[float, float]:
    """Env steps per wall second and per CPU second of ``step(t)`` (one call steps ``n`` envs),
    after a short warm-up."""
    for t in range(10):
        step(t)
    calls, cpu, start = 0, time.process_time(), time.perf_counter()
    while calls < min_calls or time.perf_counter() - start < seconds:
        for _ in range(5):
            step(calls)
            calls += 1
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    return calls * n / wall, calls * n / cpu


def bench_python(n: int, seconds: float) -> tuple[float, float]:
    env = BisimVectorEnv(n)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, env.n_tokens, (POOL, n))
    return timed(lambda t: env.step(actions[t % POOL]), n, seconds)


def bench_sync(n: int, seconds: float) -> float:
    env = SyncVectorEnv([BisimEnv for _ in range(n)])
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 10, (POOL, n))
    return timed(lambda t: env.step(actions[t % POOL]), n, seconds)[0]


def bench_torchrl(n: int, seconds: float) -> float | None:
    try:
        import torch

        from rad_envs.torchrl.bisim import BisimTorchEnv
    except ImportError:
        return None
    # On 2 busy cores torch's intra-op threads make the small torch.where of torchrl's partial
    # resets ~50x slower (they spin for each other); one thread is what a 2-core run wants.
    torch.set_num_threads(1)
    env = BisimTorchEnv(n, seed=0)
    actions = torch.from_numpy(np.random.default_rng(0).integers(0, env.n_tokens, (POOL, n)))
    state = {"td": env.reset()}

    def step(t: int) -> None:
        td = state["td"]
        td["action"] = actions[t % POOL]
        _, state["td"] = env.step_and_maybe_reset(td)

    return timed(step, n, seconds)[0]


def bench_rust(sizes: list[int], seconds: float) -> dict[int, float]:
    cmd = ["cargo", "run", "--release", "-q", "-p", "rad_core", "--example", "bench_bisim", "--"]
    out = subprocess.run(
        [*cmd, str(seconds), *map(str, sizes)], cwd=ROOT, check=True, capture_output=True, text=True
    )
    return {d["num_envs"]: d for d in map(json.loads, out.stdout.splitlines())}


def bench_jax(sizes: list[int], seconds: float) -> tuple[dict[int, float], str]:
    if not ANCHOR_PY.exists():
        return {}, f"anchor venv missing ({ANCHOR_PY}); see benchmarks/README.md (JAX anchor)"
    script = ROOT / "benchmarks" / "anchor" / "bench_bisim.py"
    cmd = [str(ANCHOR_PY), str(script), "--seconds", str(seconds), "--sizes", *map(str, sizes)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    rows = [json.loads(line) for line in out.stdout.splitlines()]
    compile_s = ", ".join(f"{r['num_envs']}: {r['compile_s']:.0f} s" for r in rows)
    return {
        r["num_envs"]: r["steps_per_s"] for r in rows
    }, f"JAX {rows[0]['jax']}, compile {compile_s}"


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    threads = os.environ.get("RAYON_NUM_THREADS", "default")
    return f"{cpu}, {os.cpu_count()} logical CPUs, load average {load}, RAYON_NUM_THREADS={threads}"


def fmt(x: float | None) -> str:
    return "—" if x is None else f"{x:,.0f}"


def ratio(x: float | None, base: float | None) -> str:
    return "—" if x is None or not base else f"{x / base:,.0f}×"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[16, 256, 1024])
    parser.add_argument("--seconds", type=float, default=3.0, help="timing per figure")
    parser.add_argument("--no-anchor", action="store_true", help="skip the JAX anchor")
    parser.add_argument("--no-sync", action="store_true", help="skip SyncVectorEnv")
    args = parser.parse_args()
    sizes = args.sizes

    if args.no_anchor:
        jax, jax_note = {}, "JAX anchor skipped"
    else:
        jax, jax_note = bench_jax(sizes, 5.0)
        print(f"JAX anchor: {jax} ({jax_note})", file=sys.stderr, flush=True)
    rust = bench_rust(sizes, args.seconds)
    rows = []
    for n in sizes:
        py, py_cpu = bench_python(n, args.seconds)
        tr = bench_torchrl(n, args.seconds)
        sync = None if args.no_sync else bench_sync(n, args.seconds)
        ru = rust.get(n, {})
        rows.append(
            (n, py, py_cpu, ru.get("steps_per_s"), ru.get("steps_per_cpu_s"), tr, sync, jax.get(n))
        )

    print(
        "| num_envs | Python vector API | (per CPU-s) | raw Rust | (per CPU-s) | torchrl EnvBase "
        "| SyncVectorEnv | JAX DFABisimEnv | Python / JAX |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n, py, pc, ru, rc, tr, sync, jx in rows:
        cells = [fmt(x) for x in (py, pc, ru, rc, tr, sync, jx)]
        print(f"| {n} | " + " | ".join(cells) + f" | {ratio(py, jx)} |")
    print()
    print(
        "env steps/s (wall); '(per CPU-s)': steps per second of CPU time (all threads), less "
        "disturbed by other load on the machine; the ratio is to the JAX anchor of this run."
    )
    print(f"env steps/s; machine: {machine()}; {jax_note}")
    print(f"command: python benchmarks/bench_bisim.py {' '.join(sys.argv[1:])}".rstrip())


if __name__ == "__main__":
    main()
