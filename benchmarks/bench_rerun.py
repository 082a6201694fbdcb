"""What recording one env of a batch with ``rad_envs.rerun`` costs per step, in one run.

Run from the repository root (``make build-inplace`` first):

    python benchmarks/bench_rerun.py                        # the default table, about 2 minutes
    python benchmarks/bench_rerun.py --envs RadLetter-v0 --sizes 1024 --steps 50000 --repeats 5
    python benchmarks/bench_rerun.py --envs RadLetter-v0 RadLetter-v0+cdfa --sizes 1 256

An env given as ``ID+cdfa`` gets conjunction tasks (``sampler=CompositionalRADSampler(...)``
over the env's alphabet): each conjunct is its own graph in the recording.

For each env and ``num_envs`` it times the same loop of random steps (actions drawn beforehand,
NEXT_STEP autoreset, the native vector env of ``gymnasium.make_vec``) three ways, interleaved
and repeated (the median is reported):

- **unrecorded**: the bare vector env, the baseline of every ratio;
- **recorded**: wrapped in ``RerunVectorRecorder(index=0)`` writing an ``.rrd`` file, with
  ``close()`` (sending the last episodes and completing the file) inside the time;
- **exhausted**: the same wrapper with ``max_episodes=5``: the cost left once a recorder has
  stopped recording (its bookkeeping), which is also the cost of the episodes ``every=N`` skips.

``--parallel`` adds the PettingZoo buttons-and-rooms env (one world, every agent recorded by
``RerunParallelRecorder``) against the same loop unrecorded.

Times are CPU time of the whole process (``time.process_time``: the loop plus rerun's writer
threads), which a busy shared machine disturbs far less than wall time; wall times are given
too. A warm-up recording runs first, so rerun's one-time costs (importing it, the first use of
each archetype) are left out and reported separately. Everything is pinned to one CPU
(``os.sched_setaffinity``; rerun's threads inherit it, so their encoding and compression count)
with ``RAYON_NUM_THREADS=1``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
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

import rad_envs  # noqa: E402  (registers the ids)

N_ACTIONS = {"RadLetter-v0": 4, "RadBisim-v0": 10}
N_TOKENS = {"RadLetter-v0": 12, "RadBisim-v0": 10}  # the alphabets of ``ID+cdfa`` samplers


def make(spec: str, n: int, **kwargs):
    """The native vector env of ``ID`` or ``ID+cdfa`` (conjunction tasks)."""
    env_id, _, kind = spec.partition("+")
    if kind == "cdfa":
        kwargs["sampler"] = rad_envs.CompositionalRADSampler(n_tokens=N_TOKENS[env_id])
    elif kind:
        raise SystemExit(f"--envs: {spec!r}: expected ID or ID+cdfa")
    return gym.make_vec(env_id, num_envs=n, **kwargs)


def n_actions(spec: str) -> int:
    return N_ACTIONS[spec.partition("+")[0]]


def loop(env, actions, close: bool) -> tuple[float, float]:
    """(CPU seconds of the process, wall seconds) for reset + every step (+ close)."""
    c0, t0 = time.process_time(), time.perf_counter()
    env.reset(seed=0)
    for a in actions:
        env.step(a)
    if close:
        env.close()
    return time.process_time() - c0, time.perf_counter() - t0


def parallel_loop(env, actions, close: bool) -> tuple[float, float]:
    """The same for a PettingZoo parallel env: ``actions[t]`` is a dict, reset when done."""
    c0, t0 = time.process_time(), time.perf_counter()
    env.reset(seed=0)
    for a in actions:
        if not env.agents:
            env.reset()
        env.step(a)
    if close:
        env.close()
    return time.process_time() - c0, time.perf_counter() - t0


def median_us(runs: list, i: int, steps: int) -> float:
    return statistics.median(r[i] for r in runs) / steps * 1e6


def row(label: str, base: list, rec: list, done: list, steps: int, size: tuple) -> str:
    """A table row; ``size``: (file bytes, frames, episodes) of the last recorded run."""
    b, rc = median_us(base, 0, steps), median_us(rec, 0, steps)
    d = f"{median_us(done, 0, steps) - b:.1f}" if done else "–"
    bw, rw = median_us(base, 1, steps), median_us(rec, 1, steps)
    nbytes, frames, episodes = size
    return (
        f"| {label} | {frames / episodes - 1:.1f} | {b:.1f} | {rc:.1f} | {rc - b:.1f} | "
        f"{rc / b:.2f} | {d} | {bw:.1f}, {rw:.1f} | {nbytes / 1024 / frames * 1000:.0f} |"
    )


def size_of(path: Path, env) -> tuple:
    summaries = env.recording.summaries
    frames = sum(s.length + 1 for s in summaries)
    out = (path.stat().st_size, frames, len(summaries))
    path.unlink()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", nargs="+", default=["RadLetter-v0", "RadBisim-v0"])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 256, 1024])
    parser.add_argument("--steps", type=int, default=10000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--parallel", action="store_true", help="also the PettingZoo env")
    parser.add_argument("--cpu", type=int, default=0, help="the CPU to pin to")
    args = parser.parse_args()
    os.sched_setaffinity(0, {args.cpu})

    t0 = time.perf_counter()
    from rad_envs.rerun import RerunParallelRecorder, RerunVectorRecorder

    import_s = time.perf_counter() - t0
    tmp = Path(tempfile.mkdtemp(prefix="bench_rerun_"))
    rng = np.random.default_rng(0)
    warm_s = 0.0
    for env_id in args.envs:  # warm-up: rerun's first use of each archetype and the file sink
        warm = RerunVectorRecorder(make(env_id, 1), tmp / "warm.rrd")
        w0 = time.perf_counter()
        loop(warm, rng.integers(0, n_actions(env_id), (2000, 1)), close=True)
        warm_s += time.perf_counter() - w0

    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
    ).stdout.strip()
    print(
        f"# {platform.node()} {platform.machine()}, {os.cpu_count()} CPUs, pinned to CPU "
        f"{args.cpu}; load average {os.getloadavg()[0]:.1f}; python "
        f"{platform.python_version()}; commit {commit}; {args.steps} steps, median of "
        f"{args.repeats}"
    )
    print(
        f"# import rad_envs.rerun: {import_s:.2f} s; warm-up recordings (2000 steps per env): "
        f"{warm_s:.2f} s, one-time costs included"
    )
    print(
        "| env, num_envs | steps per episode | unrecorded µs/step | recorded µs/step | overhead "
        "µs/step | recorded / unrecorded | exhausted overhead µs/step | wall µs/step: "
        "unrecorded, recorded | file KiB per 1000 frames |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for env_id in args.envs:
        for n in args.sizes:
            actions = rng.integers(0, n_actions(env_id), (args.steps, n))
            base, rec, done = [], [], []
            for r in range(args.repeats):
                base.append(loop(make(env_id, n), actions, close=False))
                path = tmp / f"{env_id}_{n}_{r}.rrd"
                env = RerunVectorRecorder(make(env_id, n), path)
                rec.append(loop(env, actions, close=True))
                size = size_of(path, env)
                path = tmp / f"{env_id}_{n}_{r}_x.rrd"
                env = RerunVectorRecorder(make(env_id, n), path, max_episodes=5)
                done.append(loop(env, actions, close=True))
                path.unlink()
            print(row(f"{env_id}, {n}", base, rec, done, args.steps, size))
    if args.parallel:
        import rad_envs.pettingzoo.buttons_rooms_v0 as pz

        agents = pz.parallel_env().possible_agents
        picks = rng.integers(0, 5, (args.steps, len(agents)))
        actions = [dict(zip(agents, p.tolist(), strict=True)) for p in picks]
        base, rec = [], []
        for r in range(args.repeats):
            base.append(parallel_loop(pz.parallel_env(), actions, close=False))
            path = tmp / f"pz_{r}.rrd"
            env = RerunParallelRecorder(pz.parallel_env(), path)
            rec.append(parallel_loop(env, actions, close=True))
            size = size_of(path, env)
        print(row("buttons_rooms_v0 (2 agents), 1 world", base, rec, [], args.steps, size))


if __name__ == "__main__":
    main()
