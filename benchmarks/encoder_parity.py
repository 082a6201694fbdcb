"""Parity of RadEncoder with the authors' JAX encoder, loaded from their published weights.

    python benchmarks/encoder_parity.py [--per-class 40]

Loads the shipped ``rad-embeddings`` msgpack (seed 42, ternary reward, γ 0.9) into
``RadEncoder.from_jax_msgpack`` (numpy only, no JAX), embeds DFAs of every task class with both
encoders (the JAX one under the anchor venv, benchmarks/anchor/jax_encoder.py) and prints the
largest absolute difference per class. Target: ≤ 1e-4 on ≥ 100 DFAs.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
from pathlib import Path

import _anchor
import numpy as np
import torch

from rad_envs import (
    DFABatch,
    ParitySampler,
    RADSampler,
    ReachAvoidRedemptionSampler,
    ReachAvoidSampler,
    ReachSampler,
)
from rad_envs.torchrl.encoder import RadEncoder

CLASSES = {
    "RAD": RADSampler(),
    "Reach": ReachSampler(),
    "ReachAvoid": ReachAvoidSampler(),
    "Parity": ParitySampler(),
    "ReachAvoidRedemption": ReachAvoidRedemptionSampler(),
    "RAD 11-20": RADSampler(min_size=11, max_size=20, p=None),
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--per-class", type=int, default=40)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    names, dfas = [], []
    for i, (name, sampler) in enumerate(CLASSES.items()):
        batch = sampler.sample_batch(args.per_class, seed=args.seed + 1000 * i)
        dfas += batch.to_dfas()
        names += [name] * args.per_class
    batch = DFABatch.from_dfas(dfas, max_states=20)
    ckpt = _anchor.run("jax_encoder.py", "checkpoint").strip()
    with tempfile.TemporaryDirectory() as tmp:
        inp, out = Path(tmp) / "dfas.npz", Path(tmp) / "emb.npz"
        np.savez(
            inp, transitions=batch.transitions, accepting=batch.accepting, n_states=batch.n_states
        )
        _anchor.run("jax_encoder.py", "embed", "--input", str(inp), "--output", str(out))
        z_jax = np.load(out)["embeddings"]
    enc = RadEncoder.from_jax_msgpack(ckpt).eval()
    with torch.inference_mode():
        z = enc(batch).numpy()  # the Rust inference kernel
        enc.backend = "torch"
        z_torch = enc(batch).numpy()  # plain torch
        enc.backend = "auto"
    z_train = enc(batch).detach().numpy()  # with autograd: the Rust training path
    names = np.array(names)
    print(f"checkpoint: {Path(ckpt).name}")
    print(f"machine: {platform.processor() or platform.machine()}, torch {torch.__version__}\n")
    print("| task class | DFAs | states | max abs diff: Rust kernel | torch | training path |")
    print("|---|---|---|---|---|---|")
    worst = 0.0
    for name in [*CLASSES, "all"]:
        m = names == name if name != "all" else np.ones(len(names), bool)
        n = batch.n_states[m]
        d = [np.abs(x[m] - z_jax[m]).max() for x in (z, z_torch, z_train)]
        worst = max(worst, *d)
        print(
            f"| {name} | {m.sum()} | {n.min()}–{n.max()} | "
            + " | ".join(f"{x:.2e}" for x in d)
            + " |"
        )
    print(f"\nlargest |embedding| {np.abs(z_jax).max():.2f}")
    ok = worst <= 1e-4 and len(names) >= 100
    print(f"parity {'OK' if ok else 'FAILED'}: max |Δ| = {worst:.2e} on {len(names)} DFAs")
    if not ok:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
