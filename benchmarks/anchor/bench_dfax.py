"""The authors' JAX dfax, timed on the operations of benchmarks/bench_dfa.py.

Runs under the anchor venv (see benchmarks/README.md), never the project's own:
    /root/.cache/rad_envs/venv-anchor/bin/python benchmarks/anchor/bench_dfax.py --json
Compile time is excluded (one warm-up call); every call ends with block_until_ready().
"""

import argparse
import json
import time

import jax
import jax.numpy as jnp
from dfax.samplers import RADSampler


def rate(fn, items_per_call, min_seconds=2.0):
    fn().block_until_ready() if hasattr(fn(), "block_until_ready") else None
    calls, start = 0, time.perf_counter()
    while True:
        out = fn()
        jax.tree_util.tree_map(lambda x: x.block_until_ready(), out)
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds and calls >= 3:
            return calls * items_per_call / elapsed


def advance_minimize(d, a):
    return d.advance(jnp.array([a])).minimize()


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--sizes", type=int, nargs="*", default=[1024, 4096])
    args = parser.parse_args()
    sampler = RADSampler()
    sample = jax.jit(sampler.sample)
    key = jax.random.PRNGKey(0)
    results = {"sample_single": rate(lambda: sample(key), 1)}

    batch_sample = jax.jit(jax.vmap(sampler.sample))
    step = jax.jit(jax.vmap(advance_minimize))
    minimize = jax.jit(jax.vmap(lambda d: d.minimize()))
    graph = jax.jit(jax.vmap(lambda d: d.to_graph()))
    for n in args.sizes:
        keys = jax.random.split(key, n)
        results[f"sample_batch_{n}"] = rate(lambda keys=keys: batch_sample(keys), n)
        dfas = batch_sample(keys)
        tokens = jnp.arange(n) % sampler.n_tokens
        results[f"advance_minimize_{n}"] = rate(lambda d=dfas, t=tokens: step(d, t), n)
        results[f"minimize_{n}"] = rate(lambda d=dfas: minimize(d), n)
        results[f"featurize_{n}"] = rate(lambda d=dfas: graph(d), n)
    one = sample(key)
    single_step = jax.jit(advance_minimize)
    results["advance_minimize_single"] = rate(lambda: single_step(one, 1), 1)
    print(json.dumps(results) if args.json else results)


if __name__ == "__main__":
    main()
