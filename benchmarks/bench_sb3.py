"""SB3 PPO frames/s on ``RadLetter-v0`` through ``rad_envs.sb3.RadVecEnv`` and SB3's vector envs.

Run from the repository root (``make build-inplace`` first):

    taskset -c 0,1 python benchmarks/bench_sb3.py                 # num_envs 8 32, 2 CPUs
    python benchmarks/bench_sb3.py --sizes 16 --frames 40960 --obs embedding

What it measures, per ``num_envs``, in one process and one run, with the same settings for
every backend (flat observations, SB3 ``MultiInputPolicy`` with a ``[64, 64]`` MLP, ``n_steps``
128, ``batch_size`` 256, 4 epochs; torch and rayon on one thread):

- **PPO frames/s**: ``PPO.learn(frames)`` wall time after one warm-up rollout and update
  (SB3's ``time/fps`` counts the same frames);
- **env steps/s**: ``VecEnv.step(random actions)`` alone, SB3's contract included (the
  ``infos`` list, terminal observations, copies).

Backends: ``RadVecEnv("RadLetter-v0", num_envs=N)`` (all envs in one Rust call), SB3's
``DummyVecEnv`` and ``SubprocVecEnv`` (forkserver) over ``N`` ×
``FlatObservation(gym.make("RadLetter-v0", env_index=i))``. The ratio columns divide by the
``SubprocVecEnv`` and ``DummyVecEnv`` figures of the same row.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ["RAYON_NUM_THREADS"] = "1"
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))  # this checkout's rad_envs, not an installed one

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv  # noqa: E402

import rad_envs  # noqa: E402, F401  (registers the ids)
from rad_envs.sb3 import FlatObservation, RadVecEnv  # noqa: E402
from rad_envs.sb3.observation import default_cache  # noqa: E402

ENV_ID = "RadLetter-v0"
PPO_KWARGS = {"n_steps": 128, "batch_size": 256, "n_epochs": 4, "device": "cpu", "seed": 0}


class _Single:
    """A picklable ``env_fn`` for SB3's vector envs (SubprocVecEnv sends it to a worker)."""

    def __init__(self, i: int, embedding: bool) -> None:
        self.i, self.embedding = i, embedding

    def __call__(self) -> gym.Env:
        return FlatObservation(gym.make(ENV_ID, env_index=self.i), embedding=self.embedding)


def make(backend: str, n: int, obs: str):
    embedding = obs == "embedding"
    if backend == "RadVecEnv":
        cache = default_cache(gym.make(ENV_ID).observation_space) if embedding else None
        return RadVecEnv(ENV_ID, num_envs=n, obs=obs, cache=cache)
    fns = [_Single(i, embedding) for i in range(n)]
    if backend == "DummyVecEnv":
        return DummyVecEnv(fns)
    return SubprocVecEnv(fns, start_method="forkserver")


def ppo_fps(venv, frames: int) -> float:
    model = PPO("MultiInputPolicy", venv, policy_kwargs={"net_arch": [64, 64]}, **PPO_KWARGS)
    model.learn(PPO_KWARGS["n_steps"] * venv.num_envs)  # warm-up: one rollout and update
    start = time.perf_counter()
    model.learn(frames, reset_num_timesteps=False)
    return frames / (time.perf_counter() - start)


def env_sps(venv, seconds: float) -> float:
    rng = np.random.default_rng(0)
    acts = rng.integers(0, 4, (64, venv.num_envs))
    venv.seed(0)
    venv.reset()
    for t in range(8):
        venv.step(acts[t])
    calls, start = 0, time.perf_counter()
    while calls < 8 or time.perf_counter() - start < seconds:
        venv.step(acts[calls % len(acts)])
        calls += 1
    return calls * venv.num_envs / (time.perf_counter() - start)


def fmt(x: float) -> str:
    return f"{x / 1e6:.2f} M" if x >= 1e6 else f"{x / 1e3:.1f} k" if x >= 1e3 else f"{x:.0f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[8, 32])
    parser.add_argument("--frames", type=int, default=32_768, help="PPO frames per measurement")
    parser.add_argument("--seconds", type=float, default=3.0, help="per env-steps measurement")
    parser.add_argument("--obs", choices=("flat", "embedding"), default="flat")
    args = parser.parse_args()
    torch.set_num_threads(1)
    backends = ("RadVecEnv", "DummyVecEnv", "SubprocVecEnv")

    rows = []
    for n in args.sizes:
        row: dict = {"num_envs": n}
        for backend in backends:
            venv = make(backend, n, args.obs)
            row[f"{backend} env"] = env_sps(venv, args.seconds)
            row[f"{backend} ppo"] = ppo_fps(venv, args.frames)
            venv.close()
        rows.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)

    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
    ).stdout.strip()
    cpus = sorted(os.sched_getaffinity(0))
    print(f"\n{ENV_ID}, obs={args.obs}, CPUs {cpus} of {os.cpu_count()}, commit {commit}")
    print(f"command: python benchmarks/bench_sb3.py {' '.join(sys.argv[1:])}\n")
    print(
        "| num_envs | what | RadVecEnv | DummyVecEnv | SubprocVecEnv "
        "| RadVecEnv / Subproc | RadVecEnv / Dummy |"
    )
    print("|---:|---|---:|---:|---:|---:|---:|")
    for r in rows:
        for what, label in (("ppo", "PPO frames/s"), ("env", "env steps/s")):
            rad, dummy, sub = (r[f"{b} {what}"] for b in backends)
            print(
                f"| {r['num_envs']} | {label} | {fmt(rad)} | {fmt(dummy)} | {fmt(sub)} "
                f"| {rad / sub:.1f}× | {rad / dummy:.1f}× |"
            )


if __name__ == "__main__":
    main()
