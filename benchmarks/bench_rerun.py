"""What recording one env of a batch with ``rad_envs.rerun`` costs per step, in one run.

Run from the repository root (``make build-inplace`` first):

    python benchmarks/bench_rerun.py                        # num_envs 1 256 1024, 20000 steps
    python benchmarks/bench_rerun.py --sizes 1024 --steps 50000 --repeats 5

For each ``num_envs`` it times the same loop of random ``RadLetter-v0`` steps (actions drawn
beforehand, NEXT_STEP autoreset, the native ``LetterVectorEnv``) three ways, interleaved and
repeated (the median is reported):

- **unrecorded**: the bare vector env (the baseline of every ratio);
- **recorded**: wrapped in ``RerunVectorRecorder(index=0)`` writing an ``.rrd`` file, ``close()``
  (sending the last episodes and completing the file) included in the time;
- **exhausted**: the same wrapper with ``max_episodes=5``, i.e. the cost left once a recorder has
  stopped recording (the wrapper's own bookkeeping).

Times are CPU time of the whole process (``time.process_time``: the loop plus rerun's writer
threads), which a busy shared machine disturbs far less than wall time; wall times are given
too. A warm-up recording runs first, so rerun's one-time costs (first use of each archetype, about
50 ms; importing rerun, about 0.5 s) are left out and reported separately. Everything is pinned
to one CPU (``os.sched_setaffinity``; rerun's writer threads inherit it, so their encoding and
compression count in the time) with ``RAYON_NUM_THREADS=1``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ["RAYON_NUM_THREADS"] = "1"
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))  # this checkout's rad_envs, not an installed one

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import rad_envs  # noqa: E402, F401  (registers RadLetter-v0)


def loop(env, actions: np.ndarray, close: bool) -> tuple[float, float]:
    """(CPU seconds of the process, wall seconds) for reset + every step (+ close)."""
    c0, t0 = time.process_time(), time.perf_counter()
    env.reset(seed=0)
    for a in actions:
        env.step(a)
    if close:
        env.close()
    return time.process_time() - c0, time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 256, 1024])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--cpu", type=int, default=0, help="the CPU to pin to")
    args = parser.parse_args()
    os.sched_setaffinity(0, {args.cpu})

    t0 = time.perf_counter()
    from rad_envs.rerun import RerunVectorRecorder

    import_s = time.perf_counter() - t0
    tmp = Path(tempfile.mkdtemp(prefix="bench_rerun_"))
    rng = np.random.default_rng(0)

    # Warm-up: rerun's first use of each archetype and of the file sink.
    warm = RerunVectorRecorder(gym.make_vec("RadLetter-v0", num_envs=1), tmp / "warm.rrd")
    w0 = time.perf_counter()
    loop(warm, rng.integers(0, 4, (2000, 1)), close=True)
    warm_s = time.perf_counter() - w0

    print(f"# {platform.node()} {platform.machine()}, {os.cpu_count()} CPUs, pinned to CPU "
          f"{args.cpu}; python {platform.python_version()}; {args.steps} steps, median of "
          f"{args.repeats}")  # fmt: skip
    print(f"# import rad_envs.rerun: {import_s:.2f} s; warm-up recording of 2000 steps: "
          f"{warm_s:.2f} s (one-time costs included)")  # fmt: skip
    print(
        "| num_envs | unrecorded µs/step | recorded µs/step | overhead µs/step | recorded / "
        "unrecorded | exhausted overhead µs/step | wall: unrecorded, recorded µs/step | "
        "file KiB per 1000 frames |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n in args.sizes:
        actions = rng.integers(0, 4, (args.steps, n))
        base, rec, done = [], [], []
        frames = size = 0
        for r in range(args.repeats):
            base.append(loop(gym.make_vec("RadLetter-v0", num_envs=n), actions, close=False))
            path = tmp / f"n{n}_{r}.rrd"
            env = RerunVectorRecorder(gym.make_vec("RadLetter-v0", num_envs=n), path)
            rec.append(loop(env, actions, close=True))
            frames = sum(s.length + 1 for s in env.recording.summaries)
            size = path.stat().st_size
            path.unlink()
            path = tmp / f"n{n}_{r}_x.rrd"
            env = RerunVectorRecorder(
                gym.make_vec("RadLetter-v0", num_envs=n), path, max_episodes=5
            )
            done.append(loop(env, actions, close=True))
            path.unlink()

        def per_step(runs: list, i: int) -> float:
            return statistics.median(r[i] for r in runs) / args.steps * 1e6

        b, rc, d = (per_step(x, 0) for x in (base, rec, done))
        bw, rw = per_step(base, 1), per_step(rec, 1)
        print(
            f"| {n} | {b:.1f} | {rc:.1f} | {rc - b:.1f} | {rc / b:.2f} | {d - b:.1f} | "
            f"{bw:.1f}, {rw:.1f} | {size / 1024 / frames * 1000:.0f} |"
        )


if __name__ == "__main__":
    main()
