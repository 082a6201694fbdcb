"""Env steps/s of the authors' JAX ``TokenEnv(layout=...)`` + ``DFAWrapper`` (dfa-gym), vmapped.

Runs in the anchor venv (benchmarks/README.md#the-authors-jax-stack), never in the project's own:

    /root/.cache/rad_envs/venv-anchor/bin/python benchmarks/anchor/bench_buttons.py \
        --layouts 2buttons_2agents --sizes 1 64

``benchmarks/bench_buttons_rooms.py`` calls it as a subprocess. The configuration is ACC-MARL's
(``acc_marl/train_policy.py``) with dfa-gym's default time limit: ``TokenEnv(layout=L,
max_steps_in_episode=100)`` wrapped in ``DFAWrapper(gamma=None, sampler=RADSampler(p=None,
max_size=5, prob_stutter=0.9, n_tokens=10))``; uniformly random actions for every agent. One env
step = every agent acting once. ``env.step`` auto-resets, as in the authors' PPO loop. The step is
``jax.jit(jax.vmap(...))``; its first call (compilation) is excluded and every timed call ends
with ``block_until_ready``. The layout texts are read from the repository (``rust/rad_core/src/
grid/layouts``), the same files rad_envs ships. Prints one JSON object per (layout, size).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from dfa_gym import DFAWrapper, TokenEnv  # noqa: E402
from dfax.samplers import RADSampler  # noqa: E402

LAYOUTS = pathlib.Path(__file__).resolve().parents[2] / "rust/rad_core/src/grid/layouts"


def bench(layout: str, n: int, seconds: float, min_calls: int) -> dict:
    text = (LAYOUTS / f"{layout}.txt").read_text()
    base = TokenEnv(layout=text, max_steps_in_episode=100)
    sampler = RADSampler(p=None, max_size=5, prob_stutter=0.9, n_tokens=10)
    env = DFAWrapper(base, gamma=None, sampler=sampler)
    agents = env.agents
    reset = jax.jit(jax.vmap(env.reset))
    step = jax.jit(jax.vmap(env.step))

    def random_actions(key):
        keys = jax.random.split(key, len(agents))
        return {a: jax.random.randint(k, (n,), 0, 5) for a, k in zip(agents, keys, strict=True)}

    key = jax.random.PRNGKey(0)
    key, k = jax.random.split(key)
    t0 = time.perf_counter()
    _, state = reset(jax.random.split(k, n))
    jax.block_until_ready(state)
    key, ka, ks = jax.random.split(key, 3)
    out = step(jax.random.split(ks, n), state, random_actions(ka))  # compiles
    jax.block_until_ready(out)
    compile_s = time.perf_counter() - t0
    state = out[1]
    calls, start = 0, time.perf_counter()
    while calls < min_calls or time.perf_counter() - start < seconds:
        key, ka, ks = jax.random.split(key, 3)
        obs, state, reward, done, _ = step(jax.random.split(ks, n), state, random_actions(ka))
        jax.block_until_ready((obs, reward))
        calls += 1
    elapsed = time.perf_counter() - start
    return {
        "layout": layout,
        "num_envs": n,
        "n_agents": len(agents),
        "steps_per_s": calls * n / elapsed,
        "calls": calls,
        "compile_s": compile_s,
        "jax": jax.__version__,
        "devices": str(jnp.zeros(1).devices()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", nargs="+", default=["2buttons_2agents", "4rooms_4agents"])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--min-calls", type=int, default=3)
    args = parser.parse_args()
    for layout in args.layouts:
        for n in args.sizes:
            print(json.dumps(bench(layout, n, args.seconds, args.min_calls)), flush=True)


if __name__ == "__main__":
    main()
