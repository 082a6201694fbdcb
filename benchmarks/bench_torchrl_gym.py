"""torchrl over a registered id: the native vector env in ``GymWrapper`` against ``GymEnv``.

Run from the repository root (``make build-inplace`` first):

    python benchmarks/bench_torchrl_gym.py                       # RadLetter-v0, 8 envs
    python benchmarks/bench_torchrl_gym.py --env-id RadBisim-v0 --steps 500

Three ways to get ``N`` envs of one id into torchrl, one after another in one process:

- **recipe**: ``GymWrapper(gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point",
  autoreset_mode="Disabled"))``, the native vector env (all ``N`` envs in one Rust call; torchrl
  resets the envs that ended through ``reset_mask``);
- **GymEnv**: ``torchrl.envs.GymEnv(id, num_envs=N)``, torchrl's generic path (``N`` worker
  processes, each importing torch and making one env);
- **native** (``RadLetter-v0`` and ``RadBisim-v0``): ``LetterTorchEnv(N)`` / ``BisimTorchEnv(N)``,
  the ``EnvBase`` adapters over the engine.

*build s* is the constructor's wall time (torch and torchrl already imported); *steps/s* counts
env steps (``N`` per ``rollout`` step) of ``env.rollout(steps, break_when_any_done=False)`` with
random actions, after a warm-up rollout of 20 steps.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ["RAYON_NUM_THREADS"] = "1"
ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))  # this checkout's rad_envs, not an installed one

import gymnasium as gym  # noqa: E402
import torch  # noqa: E402
from torchrl.envs import GymEnv, GymWrapper  # noqa: E402

import rad_envs  # noqa: E402, F401  (registers the ids)


def recipe(env_id: str, num_envs: int) -> GymWrapper:
    """The documented fast path: the native vector env, autoreset left to torchrl."""
    venv = gym.make_vec(
        env_id,
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        autoreset_mode="Disabled",
    )
    return GymWrapper(venv)


def generic(env_id: str, num_envs: int) -> GymEnv:
    """torchrl's generic path; ``rad_envs:`` makes its spawned workers import rad_envs."""
    return GymEnv(f"rad_envs:{env_id}", num_envs=num_envs)


def native(env_id: str, num_envs: int):
    """The torchrl ``EnvBase`` adapter of the id's engine."""
    if env_id == "RadLetter-v0":
        from rad_envs.torchrl.letter import LetterTorchEnv

        return LetterTorchEnv(num_envs)
    from rad_envs.torchrl.bisim import BisimTorchEnv

    return BisimTorchEnv(num_envs)


def measure(make, env_id: str, num_envs: int, steps: int) -> dict[str, float]:
    """Build seconds and rollout env steps/s of ``make(env_id, num_envs)``."""
    t0 = time.perf_counter()
    env = make(env_id, num_envs)
    build = time.perf_counter() - t0
    try:
        env.set_seed(0)
        env.rollout(20, break_when_any_done=False)
        t0 = time.perf_counter()
        td = env.rollout(steps, break_when_any_done=False)
        elapsed = time.perf_counter() - t0
        assert td.batch_size[-1] == steps
    finally:
        env.close()
    return {"build_s": build, "steps_per_s": num_envs * steps / elapsed}


def main(argv: list[str] | None = None) -> None:
    """Runs the comparison and prints a Markdown table (``--json`` also writes the figures)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env-id", default="RadLetter-v0")
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--steps", type=int, default=1000, help="rollout steps (each of num_envs envs)")
    p.add_argument("--skip-generic", action="store_true", help="leave GymEnv out (slow to build)")
    p.add_argument("--json", type=Path, help="also write the figures here")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    ways = {"recipe": recipe}
    if args.env_id in ("RadLetter-v0", "RadBisim-v0"):
        ways["native"] = native
    if not args.skip_generic:
        ways["GymEnv"] = generic
    results = {
        name: measure(make, args.env_id, args.num_envs, args.steps) for name, make in ways.items()
    }
    print(f"{args.env_id}, num_envs={args.num_envs}, load average {os.getloadavg()[0]:.1f}")
    print("| way | build s | env steps/s |\n|---|---:|---:|")
    for name, r in results.items():
        print(f"| {name} | {r['build_s']:.2f} | {r['steps_per_s']:,.0f} |")
    if args.json:
        args.json.write_text(json.dumps({"args": vars(args) | {"json": str(args.json)}, **results}))


if __name__ == "__main__":
    main()
