"""AND-node encoder throughput: conjunctions vs single DFAs of the same total size.

    python benchmarks/encoder_conjunctions.py [--batches 8] [--repeats 5]

Embeds, at batch 256 with the Rust kernel (``rad_envs.embedding.Encoder``, no deduplication,
the default rayon pool), with ``rad-12``'s layer and an AND node (``with_and_node``; the
weights' values do not change the work):

- ``conjunctions``: ``CompositionalRADSampler()`` draws (1..5 conjuncts);
- ``single DFAs, same size``: for each conjunction, one RAD DFA whose state count is the
  conjunction's total (``RADSampler(min_size=N, max_size=N)``, then minimised);
- ``single DFAs, AND node`` / ``single DFAs, rad-12``: the conjunctions' first conjuncts with
  and without the AND node (the cost of the AND node's round).

Prints embeddings/s (median of ``--repeats`` passes) and the mean total states of each set.
"""

from __future__ import annotations

import argparse
import os

import torch
from encoder_throughput import rate

from rad_envs import CDFABatch, CompositionalRADSampler, DFABatch, RADSampler
from rad_envs.embedding import Encoder
from rad_envs.torchrl.encoder import RadEncoder

BATCH = 256


def main() -> None:  # noqa: D103
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    n = args.batches * BATCH
    conj = CompositionalRADSampler().sample_batch(n, seed=0)
    cdfas = [conj.get(i) for i in range(n)]
    totals = conj.n_states.sum(1) * (conj.n_conjuncts > 0) + (conj.n_conjuncts == 0)
    same = [
        RADSampler(min_size=int(max(t, 3)), max_size=int(max(t, 3)), p=None).sample(i)
        for i, t in enumerate(totals)
    ]
    singles = DFABatch.from_dfas(same)
    firsts = DFABatch.from_dfas([c.conjuncts[0] for c in cdfas if c.n_conjuncts])
    torch_enc = RadEncoder.pretrained().with_and_node(torch.Generator().manual_seed(0))
    enc = Encoder(torch_enc.config, torch_enc.state_dict())
    legacy = Encoder.pretrained()

    def cut(b, i):
        if isinstance(b, CDFABatch):
            return CDFABatch.from_cdfas(cdfas[i : i + BATCH])
        return DFABatch(
            b.transitions[i : i + BATCH], b.accepting[i : i + BATCH], b.n_states[i : i + BATCH]
        )

    cases = [
        ("conjunctions", enc, conj, float(totals.mean())),
        ("single DFAs, same size", enc, singles, float(singles.n_states.mean())),
        ("single DFAs, AND node", enc, firsts, float(firsts.n_states.mean())),
        ("single DFAs, rad-12", legacy, firsts, float(firsts.n_states.mean())),
    ]
    print(
        f"batch {BATCH}, {n} tasks per pass, "
        f"RAYON_NUM_THREADS={os.environ.get('RAYON_NUM_THREADS')}"
    )
    print(f"load average: {open('/proc/loadavg').read().split()[:3]}")
    for name, e, b, size in cases:
        parts = [cut(b, i) for i in range(0, len(b) // BATCH * BATCH, BATCH)]
        r = rate(
            lambda e=e, parts=parts: [e.embed_batch(p, dedup=False) for p in parts],
            len(parts) * BATCH,
            args.repeats,
        )
        print(f"{name:28s} mean states {size:6.2f}  {r:12,.0f} embeddings/s")


if __name__ == "__main__":
    main()
