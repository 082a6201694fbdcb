"""``CDFABatch.from_arrays`` on conjunction observations: rows kept as they are vs rebuilt.

    python benchmarks/bench_cdfa_from_arrays.py [--envs 256] [--steps 16] [--seconds 1.0]

Collects the conjunction task observations of ``RadLetter-v0`` with compositional RAD tasks
(``envs`` × ``steps`` conjunctions, already canonical as every observation is) and times
``CDFABatch.from_arrays`` on them, then on the same conjunctions with their conjuncts in reverse
order (not canonical: every conjunction is rebuilt and re-minimised, the work the call did on
every input before it recognised canonical rows). One core (RAYON_NUM_THREADS=1). Prints
conjunctions/s of both and their ratio.
"""

import argparse
import os
import time

os.environ.setdefault("RAYON_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import rad_envs  # noqa: E402, F401  (registers the ids)
from rad_envs import CDFABatch, CompositionalRADSampler  # noqa: E402


def observations(envs: int, steps: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    """``(transitions, accepting, n_states, n_conjuncts)`` of ``envs * steps`` observations."""
    venv = gym.make_vec(
        "RadLetter-v0", envs, vectorization_mode="vector_entry_point",
        sampler=CompositionalRADSampler(n_tokens=12),
    )  # fmt: skip
    obs, _ = venv.reset(seed=seed)
    rng = np.random.default_rng(seed)
    cols: list[list[np.ndarray]] = [[], [], [], []]
    for _ in range(steps):
        task = obs["task"]
        keys = ("transitions", "accepting", "n_states", "n_conjuncts")
        for col, key in zip(cols, keys, strict=True):
            col.append(np.array(task[key]))
        obs, *_ = venv.step(rng.integers(4, size=envs))
    venv.close()
    t, a, n, nc = (np.ascontiguousarray(np.concatenate(c)) for c in cols)
    return t, a, n, nc.reshape(-1)


def parts(batch: CDFABatch) -> tuple[np.ndarray, ...]:
    """The four arrays of ``batch``."""
    return batch.transitions, batch.accepting, batch.n_states, batch.n_conjuncts


def reversed_conjuncts(arrays: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """The same conjunctions with their used conjuncts in reverse order."""
    t, a, n, nc = (x.copy() for x in arrays)
    for b, m in enumerate(nc):
        rows = np.arange(m)[::-1]
        t[b, :m], a[b, :m], n[b, :m] = t[b, rows], a[b, rows], n[b, rows]
    return t, a, n, nc


def rate(arrays: tuple[np.ndarray, ...], seconds: float) -> float:
    """Conjunctions per second of ``CDFABatch.from_arrays(*arrays)``."""
    CDFABatch.from_arrays(*arrays)
    calls, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds or calls < 3:
        CDFABatch.from_arrays(*arrays)
        calls += 1
    return calls * len(arrays[3]) / elapsed


def main() -> None:
    """Prints the two rates."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--steps", type=int, default=16)
    p.add_argument("--seconds", type=float, default=1.0)
    args = p.parse_args()
    canonical = observations(args.envs, args.steps)
    shuffled = reversed_conjuncts(canonical)
    for arrays in (canonical, shuffled):  # both give the observations back
        got = parts(CDFABatch.from_arrays(*arrays))
        assert all(np.array_equal(x, y) for x, y in zip(got, canonical, strict=True))
    multi = float(np.mean(canonical[3] > 1))
    print(f"{len(canonical[3])} conjunctions ({multi:.0%} of 2+ conjuncts), load {os.getloadavg()}")
    fast, slow = rate(canonical, args.seconds), rate(shuffled, args.seconds)
    print(f"canonical rows (kept):      {fast:12,.0f} conjunctions/s")
    print(f"conjuncts reversed (built): {slow:12,.0f} conjunctions/s")
    print(f"ratio: {fast / slow:.1f}x")


if __name__ == "__main__":
    main()
