"""Env steps/s of the authors' JAX ``DFABisimEnv`` (dfa-gym), vmapped, compile excluded.

Runs in the anchor venv (benchmarks/README.md#the-authors-jax-stack), never in the project's own:

    /root/.cache/rad_envs/venv-anchor/bin/python benchmarks/anchor/bench_bisim.py --sizes 16 256

``benchmarks/bench_bisim.py`` calls it as a subprocess. Settings match ``RadBisim-v0``: the default
``RADSampler()``, ternary reward (``binary_reward=False``), 100 steps, uniformly random actions.
``env.step`` auto-resets, as in the authors' PPO loop. Prints one JSON object per size.
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from dfa_gym.dfa_bisim_env import DFABisimEnv  # noqa: E402
from dfax.samplers import RADSampler  # noqa: E402


def bench(n: int, seconds: float, min_calls: int) -> dict:
    env = DFABisimEnv(sampler=RADSampler(), max_steps_in_episode=100, binary_reward=False)
    agent = env.agents[0]
    reset = jax.jit(jax.vmap(env.reset))
    step = jax.jit(jax.vmap(env.step))
    key = jax.random.PRNGKey(0)
    key, k = jax.random.split(key)
    t0 = time.perf_counter()
    _, state = reset(jax.random.split(k, n))
    jax.block_until_ready(state)
    key, ka, ks = jax.random.split(key, 3)
    actions = {agent: jax.random.randint(ka, (n,), 0, env.sampler.n_tokens)}
    out = step(jax.random.split(ks, n), state, actions)  # compiles
    jax.block_until_ready(out)
    compile_s = time.perf_counter() - t0
    state = out[1]
    calls, start = 0, time.perf_counter()
    while calls < min_calls or time.perf_counter() - start < seconds:
        key, ka, ks = jax.random.split(key, 3)
        actions = {agent: jax.random.randint(ka, (n,), 0, env.sampler.n_tokens)}
        _, state, reward, done, _ = step(jax.random.split(ks, n), state, actions)
        jax.block_until_ready(reward)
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


def episode_stats(n: int, episodes: int, binary: bool) -> dict:
    """Return distribution and mean length of a uniform random policy.

    Each of the ``n`` envs contributes its first ``ceil(episodes / n)`` episodes, so that the
    sample is not biased towards short episodes (stopping at a fixed number of episodes
    overall would leave out the longest ones, still running).
    """
    env = DFABisimEnv(sampler=RADSampler(), max_steps_in_episode=100, binary_reward=binary)
    agent = env.agents[0]
    step = jax.jit(jax.vmap(env.step))
    per_env = -(-episodes // n)
    key = jax.random.PRNGKey(1)
    key, k = jax.random.split(key)
    _, state = jax.jit(jax.vmap(env.reset))(jax.random.split(k, n))
    ret = np.zeros(n)
    length = np.zeros(n, np.int64)
    count = np.zeros(n, np.int64)
    returns, lengths = [], []
    while (count < per_env).any():
        key, ka, ks = jax.random.split(key, 3)
        actions = {agent: jax.random.randint(ka, (n,), 0, env.sampler.n_tokens)}
        _, state, reward, done, _ = step(jax.random.split(ks, n), state, actions)
        ret += np.asarray(reward[agent])
        length += 1
        d = np.asarray(done["__all__"])
        keep = d & (count < per_env)
        returns.extend(ret[keep].tolist())
        lengths.extend(length[keep].tolist())
        count += d
        ret[d] = 0.0
        length[d] = 0
    values = sorted(set(returns))
    return {
        "binary_reward": binary,
        "episodes": len(returns),
        "p_return": {str(v): returns.count(v) / len(returns) for v in values},
        "mean_length": float(np.mean(lengths)),
        "std_length": float(np.std(lengths)),
        "max_length": int(max(lengths)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[16, 256, 1024])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--min-calls", type=int, default=3)
    parser.add_argument(
        "--episodes", type=int, default=0, help="instead: random-policy statistics of N episodes"
    )
    parser.add_argument("--binary", action="store_true", help="with --episodes: binary reward")
    args = parser.parse_args()
    if args.episodes:
        print(json.dumps(episode_stats(args.sizes[0], args.episodes, args.binary)), flush=True)
        return
    for n in args.sizes:
        print(json.dumps(bench(n, args.seconds, args.min_calls)), flush=True)


if __name__ == "__main__":
    main()
