"""The authors' shipped JAX encoder on the pairs of ``rad-envs evaluate-encoder --export``.

Runs ONLY under the anchor virtualenv (benchmarks/README.md#the-authors-jax-stack):

    rad-envs evaluate-encoder --export pairs.npz          # the project's venv: our numbers
    /root/.cache/rad_envs/venv-anchor/bin/python benchmarks/anchor/evaluate_jax_encoder.py \
        pairs.npz                                          # the same figures for the JAX encoder

Everything here is the anchor's own code: the pairs become ``dfax.DFAx``; the game steps them
with ``advance(a).minimize()`` and ``reward()`` exactly as ``dfa_gym.DFABisimEnv.step`` does
(ternary reward, done when either side's reward is nonzero); the policy is the shipped
``ActorCritic`` (seed 42, ternary, γ 0.9) with ``deterministic=True`` (greedy), counted as the
authors' ``test.py`` counts (final reward > 0 accepted, < 0 rejected, else undecided, at most
``max_steps`` steps). The encoder runs ``EncoderModule(max_size=S)``: n rounds for an n-state DFA,
as ``Encoder(max_size=None)`` in ``test.py``. The bisimilar copies are minimised by dfax before
embedding; distances are eq. 2 without the outer ``eps`` (so that 0 is reachable).
Prints markdown rows like ``rad-envs evaluate-encoder``.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np
from dfax import DFAx, batch2graph
from jax_encoder import load_params
from rad_embeddings import EncoderModule
from rad_embeddings.encoder import ActorCritic

CHUNK = 256


def make_fns(S: int, n_tokens: int, masked: bool = False):
    module = EncoderModule(max_size=S)
    ac = ActorCritic(action_dim=n_tokens, encoder=module, deterministic=not masked)

    def create(t, a, s):
        return DFAx.create(start=s, transitions=t, labels=a)

    @jax.jit
    def policy(ac_params, tl, al, sl, tr, ar, sr):
        gl = jax.vmap(lambda t, a, s: create(t, a, s).to_graph())(tl, al, sl)
        gr = jax.vmap(lambda t, a, s: create(t, a, s).to_graph())(tr, ar, sr)
        out, _ = ac.apply(ac_params, {"graph_l": gl, "graph_r": gr})
        if not masked:
            return out  # the argmax action (deterministic=True)
        # the argmax among the tokens that change at least one DFA (canonical start 0)
        noop = (tl[:, 0, :] == 0) & (tr[:, 0, :] == 0)
        return jnp.argmax(jnp.where(noop, -1e9, out.logits), axis=-1)

    @jax.jit
    def embed(enc_params, t, a, s):
        g = jax.vmap(lambda t, a, s: create(t, a, s).to_graph())(t, a, s)
        return module.apply(enc_params, batch2graph(g))

    @jax.jit
    def step(t, a, s, tok):
        def one(t, a, s, tok):
            d = create(t, a, s).advance(tok).minimize()
            return d.transitions, d.labels, d.start, d.reward(binary=False)

        return jax.vmap(one)(t, a, s, tok)

    @jax.jit
    def minimize(t, a, s):
        def one(t, a, s):
            d = create(t, a, s).minimize()
            return d.transitions, d.labels, d.start

        return jax.vmap(one)(t, a, s)

    return policy, embed, step, minimize


def chunked(fn, *arrays, out_dims=1):
    """Applies a jitted fn on fixed-size chunks (padded with the first row) to avoid recompiles."""
    n = len(arrays[0])
    outs = []
    for i in range(0, n, CHUNK):
        part = [x[i : i + CHUNK] for x in arrays]
        m = len(part[0])
        if m < CHUNK:
            part = [np.concatenate([p, np.repeat(p[:1], CHUNK - m, 0)]) for p in part]
        res = fn(*[jnp.asarray(p) for p in part])
        res = res if isinstance(res, tuple) else (res,)
        outs.append(tuple(np.asarray(r)[:m] for r in res))
    return tuple(np.concatenate([o[j] for o in outs]) for j in range(len(outs[0])))


def distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    eps = np.finfo(np.float32).eps
    na = a / np.sqrt((a * a).sum(-1, keepdims=True) + eps)
    nb = b / np.sqrt((b * b).sum(-1, keepdims=True) + eps)
    return np.sqrt(((na - nb) ** 2).sum(-1))


def evaluate(data, name: str, ac_params, enc_params, limit: int | None, masked: bool = False):
    g = lambda k: data[f"{name}/{k}"]  # noqa: E731
    tl, al = g("left_transitions").astype(np.int32), g("left_accepting")
    tr, ar = g("right_transitions").astype(np.int32), g("right_accepting")
    n, S, K = tl.shape
    max_steps = int(g("max_steps")) if limit is None else limit
    policy, embed, step, minimize = make_fns(S, K, masked)
    zeros = np.zeros(n, np.int32)
    t0 = time.perf_counter()
    zl = chunked(lambda t, a, s: embed(enc_params, t, a, s), tl, al, zeros)[0]
    zr = chunked(lambda t, a, s: embed(enc_params, t, a, s), tr, ar, zeros)[0]
    d = distance(zl, zr)
    # bisimilar copies: minimised by dfax, then embedded
    ct, ca, cs = g("copy_transitions").astype(np.int32), g("copy_accepting"), g("copy_start")
    mt, ma, ms = chunked(minimize, ct, ca, cs.astype(np.int32))
    # dfax keeps the padded table size; the minimal DFA fits in the first S states
    zc = chunked(lambda t, a, s: embed(enc_params, t, a, s), mt[:, :S], ma[:, :S], ms)[0]
    dc = distance(zl, zc)
    # the game
    sl, sr = zeros.copy(), zeros.copy()
    final = np.zeros(n, np.float32)
    active = np.ones(n, bool)
    for t in range(max_steps):
        idx = np.flatnonzero(active)
        if not len(idx):
            break
        act = chunked(
            lambda *x: policy(ac_params, *x), tl[idx], al[idx], sl[idx], tr[idx], ar[idx], sr[idx]
        )[0]
        ntl, nal, nsl, rl = chunked(step, tl[idx], al[idx], sl[idx], act)
        ntr, nar, nsr, rr = chunked(step, tr[idx], ar[idx], sr[idx], act)
        tl[idx], al[idx], sl[idx] = ntl, nal, nsl
        tr[idx], ar[idx], sr[idx] = ntr, nar, nsr
        reward = rl - rr
        done = (rl != 0) | (rr != 0) | (t + 1 >= max_steps)
        ended = idx[done]
        final[ended] = reward[done]
        active[ended] = False
    seconds = time.perf_counter() - t0
    return {
        "task_class": name,
        "pairs": n,
        "max_steps": max_steps,
        "accepted": float((final > 0).mean()),
        "rejected": float((final < 0).mean()),
        "undecided": float((final == 0).mean()),
        "bisimilar_zero": int((dc == 0).sum()),
        "bisimilar_max_distance": float(dc.max()),
        "collisions": int((d < 1e-6).sum()),
        "min_distance": float(d.min()),
        "seconds": seconds,
    }


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("pairs", help="the .npz written by rad-envs evaluate-encoder --export")
    p.add_argument("--classes", nargs="*", default=None)
    p.add_argument("--limit", type=int, default=None, help="pairs per class (default: all)")
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--json", default=None)
    p.add_argument(
        "--masked",
        action="store_true",
        help="the argmax among the tokens that change a DFA (rad-envs evaluate-encoder "
        "--policy masked) instead of the plain argmax",
    )
    args = p.parse_args()
    data = dict(np.load(args.pairs))
    names = list(dict.fromkeys(k.split("/")[0] for k in data))
    names = args.classes or names
    if args.limit:
        data = {k: (v[: args.limit] if v.ndim else v) for k, v in data.items()}
    ac_params, enc_params = load_params(10)
    print(
        "| task class | pairs | max steps | accepted | rejected | undecided | bisimilar copies at"
        " distance 0 | collisions (d < 1e-6) | min distance |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    results = []
    tag = "JAX, masked" if args.masked else "JAX"
    for name in names:
        r = evaluate(data, name, ac_params, enc_params, args.max_steps, args.masked)
        results.append(r)
        print(
            f"| {name} ({tag}) | {r['pairs']} | {r['max_steps']} | {r['accepted']:.2%} | "
            f"{r['rejected']:.2%} | {r['undecided']:.2%} | {r['bisimilar_zero']}/{r['pairs']} | "
            f"{r['collisions'] / r['pairs']:.2%} ({r['collisions']}) | {r['min_distance']:.3g} |",
            flush=True,
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
