"""Buttons-and-rooms env steps/s: raw Rust, the Python batch API and torchrl, against JAX dfa-gym.

Run from the repository root (with the extension built into ``rad_envs/``):

    python benchmarks/bench_buttons_rooms.py                 # everything, about 5 minutes
    python benchmarks/bench_buttons_rooms.py --no-jax --seconds 1

One env step is every agent of one world acting once. Each measurement is a loop of batched
steps with uniform random actions and full observations (egocentric grids and all agents'
tasks), resetting the worlds whose episode ended:

- **raw Rust**: ``ButtonsRoomsEngine.bench``, the step loop (next-step autoreset) inside Rust
  over pre-drawn actions, buffers reused — the engine's ceiling;
- **Python**: :class:`rad_envs.engines.ButtonsRoomsEngine` — ``step`` with next-step autoreset
  (fresh numpy arrays every call), actions from numpy;
- **torchrl**: :class:`rad_envs.torchrl.buttons_rooms.ButtonsRoomsTorchEnv.step_and_maybe_reset`
  (what collectors call), actions from ``torch.randint``;
- **JAX**: dfa-gym ``TokenEnv(layout=...)`` + ``DFAWrapper`` with ACC-MARL's RAD sampler,
  ``jit(vmap(step))`` with auto-reset, compile excluded (``benchmarks/anchor/bench_buttons.py``
  in the anchor venv, run as a subprocess in the same invocation).

Configuration everywhere: the named ACC-MARL layout, 100-step episodes, RAD tasks of up to 5
states mixed with trivial ones (ACC-MARL's assignment), binary team reward, no shaping. Prints a
markdown table (figures in env steps/s; ratios to the JAX pair measured in the same run).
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

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # idle BLAS threads spin on small machines

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from rad_envs.engines import ButtonsRoomsEngine  # noqa: E402

ANCHOR_PY = Path("/root/.cache/rad_envs/venv-anchor/bin/python")


def timed(loop, seconds: float) -> float:
    """Runs ``loop(k)`` (k steps, returns env steps done) until ``seconds`` passed; steps/s."""
    loop(2)  # warm-up
    done, start, k = 0, time.perf_counter(), 1
    while True:
        done += loop(k)
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return done / elapsed
        k = min(2 * k, 1 << 16)


def bench_rust(layout: str, n: int, seconds: float) -> float:
    env = ButtonsRoomsEngine(n, layout)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 5, (256, n, env.n_agents))

    def loop(k: int) -> int:
        for start in range(0, k, 256):
            env.bench(actions[: min(256, k - start)])
        return k * n

    return timed(loop, seconds)


def bench_python(layout: str, n: int, seconds: float) -> float:
    env = ButtonsRoomsEngine(n, layout)
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def loop(k: int) -> int:
        for _ in range(k):
            env.step(rng.integers(0, 5, (n, env.n_agents)), "next_step")
        return k * n

    return timed(loop, seconds)


def bench_torchrl(layout: str, n: int, seconds: float, threads: int) -> float:
    import torch

    from rad_envs.torchrl.buttons_rooms import ButtonsRoomsTorchEnv

    torch.set_num_threads(threads)

    env = ButtonsRoomsTorchEnv(n, layout, seed=0)
    state = {"td": env.reset()}
    gen = torch.Generator().manual_seed(0)

    def loop(k: int) -> int:
        td = state["td"]
        for _ in range(k):
            td["agents", "action"] = torch.randint(0, 5, (n, env.n_agents), generator=gen)
            _, td = env.step_and_maybe_reset(td)
        state["td"] = td
        return k * n

    return timed(loop, seconds)


def bench_jax(layouts: list[str], sizes: list[int], seconds: float) -> dict:
    if not ANCHOR_PY.exists():
        print(f"# JAX anchor venv missing ({ANCHOR_PY}); skipping the JAX column", file=sys.stderr)
        return {}
    cmd = [str(ANCHOR_PY), str(ROOT / "benchmarks/anchor/bench_buttons.py"), "--layouts"]
    cmd += layouts + ["--sizes", *map(str, sizes), "--seconds", str(seconds)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    return {(r["layout"], r["num_envs"]): r for r in rows}


def machine() -> str:
    cpu = platform.processor() or "cpu"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", nargs="+", default=["2buttons_2agents", "4rooms_4agents"])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--no-jax", action="store_true", help="skip the JAX anchor")
    parser.add_argument("--no-torchrl", action="store_true")
    parser.add_argument(
        "--torch-threads",
        type=int,
        default=1,
        help="torch intra-op threads (the env's work is in Rust; idle torch threads contend)",
    )
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args()

    jax = {} if args.no_jax else bench_jax(args.layouts, args.sizes, args.seconds)
    rows = []
    for layout in args.layouts:
        for n in args.sizes:
            row = {"layout": layout, "num_envs": n}
            row["rust"] = bench_rust(layout, n, args.seconds)
            row["python"] = bench_python(layout, n, args.seconds)
            if not args.no_torchrl:
                row["torchrl"] = bench_torchrl(layout, n, args.seconds, args.torch_threads)
            if (layout, n) in jax:
                row["jax"] = jax[(layout, n)]["steps_per_s"]
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)

    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
    ).stdout.strip()
    threads = os.environ.get("RAYON_NUM_THREADS", "all")
    print(
        f"\nmachine: {machine()}; commit {commit}; rayon threads: {threads}; "
        f"torch threads: {args.torch_threads}"
    )
    print("command: python benchmarks/bench_buttons_rooms.py " + " ".join(sys.argv[1:]))
    print()
    print(
        "| layout | num_envs | raw Rust | Python batch | torchrl | JAX dfa-gym "
        "| Rust / JAX | Python / JAX | torchrl / JAX |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")

    def fmt(x: float | None) -> str:
        return "—" if x is None else f"{x:,.0f}"

    def ratio(a: float | None, b: float | None) -> str:
        return "—" if a is None or b is None else f"{a / b:,.0f}×"

    for r in rows:
        j = r.get("jax")
        print(
            f"| {r['layout']} | {r['num_envs']} | {fmt(r['rust'])} | {fmt(r['python'])} "
            f"| {fmt(r.get('torchrl'))} | {fmt(j)} | {ratio(r['rust'], j)} "
            f"| {ratio(r['python'], j)} "
            f"| {ratio(r.get('torchrl'), j)} |"
        )
    if args.json:
        args.json.write_text(json.dumps({"machine": machine(), "commit": commit, "rows": rows}))


if __name__ == "__main__":
    main()
