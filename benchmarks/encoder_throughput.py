"""RAD encoder throughput: rad_envs (Rust kernel, torch, cache) vs the authors' JAX encoder.

    python benchmarks/encoder_throughput.py [--dfas 5120] [--repeats 5]

Embeds the same RAD DFAs (10 states, 10 tokens) with

- ``RadEncoder`` under ``torch.inference_mode`` (the Rust kernel ``rad_envs._core.Encoder``), one
  rayon thread and the default pool, at batch 1 / 256 / 1024;
- the torch path of the same module (``backend="torch"``, one torch thread), batch 256;
- ``EmbeddingCache`` lookups of DFAs already cached (the ``RadEmbedding`` transform's hot path);
- the JAX ``EncoderModule`` (jitted, compile excluded, ``block_until_ready``) under the anchor
  venv (benchmarks/anchor/jax_encoder.py), batch 1 / 256 / 1024.

Rates are medians of ``--repeats`` passes over all DFAs; ratios are to JAX at the same batch.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _anchor
import numpy as np
import torch

from rad_envs import DFABatch, RADSampler
from rad_envs.embedding import EmbeddingCache
from rad_envs.torchrl.encoder import RadEncoder


def rate(fn, items: int, repeats: int) -> float:
    fn()
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        rates.append(items / (time.perf_counter() - t0))
    return float(np.median(rates))


def batches(b: DFABatch, size: int) -> list[DFABatch]:
    n = len(b) // size * size
    return [
        DFABatch(b.transitions[i : i + size], b.accepting[i : i + size], b.n_states[i : i + size])
        for i in range(0, n, size)
    ]


def ours_rate(enc: RadEncoder, b: DFABatch, size: int, repeats: int, threads: int | None) -> float:
    """Runs in a subprocess so that RAYON_NUM_THREADS takes effect."""
    env = dict(os.environ)
    if threads:
        env["RAYON_NUM_THREADS"] = str(threads)
    code = (
        "import sys, numpy as np, torch; sys.path.insert(0, 'benchmarks');"
        "from encoder_throughput import _child; _child()"
    )
    with tempfile.TemporaryDirectory() as tmp:
        np.savez(Path(tmp) / "d.npz", t=b.transitions, a=b.accepting, n=b.n_states)
        enc.save(Path(tmp) / "e.safetensors")
        out = subprocess.run(
            [sys.executable, "-c", code, tmp, str(size), str(repeats)],
            env=env,
            check=True,
            capture_output=True,
            text=True,
        )
    return float(out.stdout.strip().splitlines()[-1])


def _child() -> None:
    tmp, size, repeats = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    d = np.load(Path(tmp) / "d.npz")
    enc = RadEncoder.load(Path(tmp) / "e.safetensors").requires_grad_(False).eval()
    bs = batches(DFABatch(d["t"], d["a"], d["n"]), size)

    def run():
        with torch.inference_mode():
            for x in bs:
                enc.embed_batch(x)

    print(rate(run, len(bs) * size, repeats))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dfas", type=int, default=5120)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--encoder", default=None, help="default: the shipped encoder")
    args = p.parse_args()
    torch.set_num_threads(1)
    enc = RadEncoder.pretrained() if args.encoder is None else RadEncoder.load(args.encoder)
    enc.requires_grad_(False).eval()
    b = RADSampler().sample_batch(args.dfas, seed=7)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        inp = Path(tmp) / "dfas.npz"
        np.savez(inp, transitions=b.transitions, accepting=b.accepting, n_states=b.n_states)
        jax = {}
        for size in (1, 256, 1024):
            n = min(args.dfas, 256) if size == 1 else args.dfas
            sub = Path(tmp) / f"dfas_{size}.npz"
            np.savez(
                sub,
                transitions=b.transitions[:n],
                accepting=b.accepting[:n],
                n_states=b.n_states[:n],
            )
            r = _anchor.run_json(
                "jax_encoder.py",
                "throughput",
                "--input",
                str(sub),
                "--batch",
                str(size),
                "--repeats",
                str(args.repeats),
            )
            jax[size] = r["embeddings_per_s"]
    for size in (1, 256, 1024):
        sub = b if size > 1 else DFABatch(b.transitions[:256], b.accepting[:256], b.n_states[:256])
        one = ours_rate(enc, sub, size, args.repeats, 1)
        pool = ours_rate(enc, sub, size, args.repeats, None)
        rows.append((f"RadEncoder (Rust kernel), batch {size}, 1 thread", one, jax[size]))
        rows.append((f"RadEncoder (Rust kernel), batch {size}, 2 threads", pool, jax[size]))
    enc.backend = "torch"
    bs = batches(b, 256)

    def torch_run():
        with torch.inference_mode():
            for x in bs:
                enc.embed_batch(x)

    rows.append(
        (
            "RadEncoder (torch path), batch 256, 1 thread",
            rate(torch_run, len(bs) * 256, args.repeats),
            jax[256],
        )
    )
    enc.backend = "auto"
    cache = EmbeddingCache(enc)
    obs = [
        {"transitions": x.transitions, "accepting": x.accepting, "n_states": x.n_states}
        for x in batches(b, 1024)
    ]
    for o in obs:
        cache(o)

    def cached():
        for o in obs:
            cache(o)

    rows.append(
        ("EmbeddingCache hits, batch 1024", rate(cached, len(obs) * 1024, args.repeats), None)
    )
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cpus, torch {torch.__version__}, "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    print(
        f"JAX EncoderModule (jitted): batch 1 {jax[1]:,.0f}/s, batch 256 {jax[256]:,.0f}/s, "
        f"batch 1024 {jax[1024]:,.0f}/s\n"
    )
    print("| operation | embeddings/s | JAX same batch (/s) | ratio |")
    print("|---|---:|---:|---:|")
    for name, r, base in rows:
        ratio = f"{r / base:,.0f}×" if base else f"{r / jax[256]:,.0f}× JAX batch 256"
        print(
            f"| {name} | {r:,.0f} | {base:,.0f} | {ratio} |"
            if base
            else f"| {name} | {r:,.0f} | – | {ratio} |"
        )


if __name__ == "__main__":
    main()
