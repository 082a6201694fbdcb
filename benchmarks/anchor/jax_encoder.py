"""The authors' JAX encoder (``rad-embeddings``) on DFAs exported by rad_envs: embeddings and speed.

Runs ONLY under the anchor venv (benchmarks/README.md#the-authors-jax-stack), never the project's:

    /root/.cache/rad_envs/venv-anchor/bin/python benchmarks/anchor/jax_encoder.py embed \
        --input dfas.npz --output emb.npz
    /root/.cache/rad_envs/venv-anchor/bin/python benchmarks/anchor/jax_encoder.py throughput \
        --input dfas.npz --batch 256
    /root/.cache/rad_envs/venv-anchor/bin/python benchmarks/anchor/jax_encoder.py checkpoint

``dfas.npz`` holds ``transitions uint8 [B,S,K]``, ``accepting bool [B,S]``, ``n_states int64 [B]``
(canonical rows, start 0, padding rows self-loops), as ``rad_envs.DFABatch`` stores them. Each
DFA becomes a ``dfax.DFAx`` and is featurised by ``DFAx.to_graph``; the encoder is
``EncoderModule(max_size=S)`` jitted with the shipped parameters: with ``S`` no smaller than any
DFA, every DFA gets ``n_states`` rounds, as ``Encoder(max_size=None)`` in the authors' test.py.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np
from dfax import DFAx, batch2graph
from rad_embeddings import Encoder, EncoderModule


def default_checkpoint() -> str:
    import rad_embeddings

    return os.path.join(
        os.path.dirname(rad_embeddings.__file__),
        "storage",
        "encoder_params_max_size_10_n_tokens_10_seed_42_binary_reward_False_gamma_0.9.msgpack",
    )


def load_params(n_tokens: int):
    """The shipped encoder (seed 42, ternary, γ 0.9), loaded the way the authors' Encoder does."""
    enc = Encoder(max_size=10, n_tokens=n_tokens, seed=42, binary_reward=False, gamma=0.9)
    return enc.encoder_ac_params, enc.encoder_params


def make_graph_fn():
    def one(t, a):
        return DFAx.create(start=0, transitions=t, labels=a).to_graph()

    return jax.jit(lambda t, a: batch2graph(jax.vmap(one)(t, a)))


def make_embed_fn(max_size: int):
    module = EncoderModule(max_size=max_size)
    graph_fn = make_graph_fn()

    @jax.jit
    def embed(params, t, a):
        return module.apply(params, graph_fn(t, a))

    return embed


def embed_all(params, transitions, accepting, batch: int) -> np.ndarray:
    S = transitions.shape[1]
    fn = make_embed_fn(S)
    out = []
    for i in range(0, len(transitions), batch):
        t = jnp.asarray(transitions[i : i + batch].astype(np.int32))
        a = jnp.asarray(accepting[i : i + batch])
        out.append(np.asarray(fn(params, t, a)))
    return np.concatenate(out) if out else np.zeros((0, 32), np.float32)


def main() -> None:
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("embed")
    e.add_argument("--input", required=True)
    e.add_argument("--output", required=True)
    e.add_argument("--batch", type=int, default=256)
    t = sub.add_parser("throughput")
    t.add_argument("--input", required=True)
    t.add_argument("--batch", type=int, default=256)
    t.add_argument("--repeats", type=int, default=5)
    sub.add_parser("checkpoint", help="print the path of the shipped msgpack weights")
    args = p.parse_args()
    if args.cmd == "checkpoint":
        print(default_checkpoint())
        return
    data = np.load(args.input)
    transitions, accepting = data["transitions"], data["accepting"]
    _, params = load_params(transitions.shape[2])
    if args.cmd == "embed":
        z = embed_all(params, transitions, accepting, args.batch)
        np.savez(args.output, embeddings=z)
        return
    # throughput: jitted batches of `batch` DFAs, compile excluded, blocking on results
    S = transitions.shape[1]
    fn = make_embed_fn(S)
    B = args.batch
    n_batches = len(transitions) // B
    ts = [jnp.asarray(transitions[i * B : (i + 1) * B].astype(np.int32)) for i in range(n_batches)]
    As = [jnp.asarray(accepting[i * B : (i + 1) * B]) for i in range(n_batches)]
    fn(params, ts[0], As[0]).block_until_ready()  # compile
    rates = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        for t_, a_ in zip(ts, As, strict=True):
            fn(params, t_, a_).block_until_ready()
        rates.append(n_batches * B / (time.perf_counter() - t0))
    print(json.dumps({"batch": B, "embeddings_per_s": float(np.median(rates)), "rates": rates}))


if __name__ == "__main__":
    main()
