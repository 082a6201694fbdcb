"""Env steps/s of the authors' JAX ``TokenEnv(n_agents=1)`` + ``DFAWrapper`` (dfa-gym), vmapped.

Runs in the anchor venv (benchmarks/README.md#the-authors-jax-stack), never in the project's own:

    /root/.cache/rad_envs/venv-anchor/bin/python benchmarks/anchor/bench_token_env.py --sizes 1 64

``benchmarks/bench_letter.py`` calls it as a subprocess. Settings are as close to ``RadLetter-v0``
as ``TokenEnv`` allows: 7x7 torus, 12 tokens twice each, a random fixed map, 75 steps per episode,
``DFAWrapper`` with the default ``RADSampler(n_tokens=12)`` (max 10 states), uniformly random
actions. ``env.step`` auto-resets, as in the authors' PPO loop. The step is
``jax.jit(jax.vmap(...))`` and its first call (compilation) is excluded; every timed call ends with
``block_until_ready``.
Prints one JSON object per size.
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from dfa_gym import DFAWrapper, TokenEnv  # noqa: E402
from dfax.samplers import RADSampler  # noqa: E402


def bench(n: int, seconds: float, min_calls: int) -> dict:
    base = TokenEnv(n_agents=1, n_tokens=12, max_steps_in_episode=75, fixed_map_seed=0)
    env = DFAWrapper(base, sampler=RADSampler(n_tokens=12))
    agent = env.agents[0]
    n_actions = env.action_space(agent).n
    reset = jax.jit(jax.vmap(env.reset))
    step = jax.jit(jax.vmap(env.step))
    key = jax.random.PRNGKey(0)
    key, k = jax.random.split(key)
    t0 = time.perf_counter()
    _, state = reset(jax.random.split(k, n))
    jax.block_until_ready(state)
    key, ka, ks = jax.random.split(key, 3)
    actions = {agent: jax.random.randint(ka, (n,), 0, n_actions)}
    out = step(jax.random.split(ks, n), state, actions)  # compiles
    jax.block_until_ready(out)
    compile_s = time.perf_counter() - t0
    state = out[1]
    calls, start = 0, time.perf_counter()
    while calls < min_calls or time.perf_counter() - start < seconds:
        key, ka, ks = jax.random.split(key, 3)
        actions = {agent: jax.random.randint(ka, (n,), 0, n_actions)}
        obs, state, reward, done, _ = step(jax.random.split(ks, n), state, actions)
        jax.block_until_ready((obs, reward))
        calls += 1
    elapsed = time.perf_counter() - start
    return {
        "num_envs": n,
        "steps_per_s": calls * n / elapsed,
        "calls": calls,
        "compile_s": compile_s,
        "jax": jax.__version__,
        "devices": str(jnp.zeros(1).devices()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--min-calls", type=int, default=3)
    args = parser.parse_args()
    for n in args.sizes:
        print(json.dumps(bench(n, args.seconds, args.min_calls)), flush=True)


if __name__ == "__main__":
    main()
