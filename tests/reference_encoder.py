"""A slow, obviously-correct numpy transliteration of the authors' JAX encoder (float64).

Follows ``rad_embeddings.encoder.EncoderModule`` and ``dfax.DFAx.to_graph`` line by line, one
DFA at a time: a dense graph over all ``N²`` ordered state pairs (padding states included),
softmax grouped by source with masked edges at −inf, ``max_size`` iterations that only update
while ``i < n_states``, and the initial state's features as the readout. Used only by the tests.
"""

from __future__ import annotations

import numpy as np


def to_graph(transitions: np.ndarray, accepting: np.ndarray, n_states: int) -> dict:
    """dfax ``to_graph`` of a canonical DFA padded to ``len(transitions)`` states."""
    N, K = transitions.shape
    reach = np.arange(N) < n_states  # canonical rows: states 0..n-1 are reachable
    is_init = reach & (np.arange(N) == 0)
    is_accept = reach & accepting
    is_reject = reach & np.all((transitions == np.arange(N)[:, None]) & ~accepting[:, None], 1)
    is_other = reach & ~is_accept & ~is_reject
    nf = np.stack([is_init, is_accept, is_reject, is_other], 1).astype(np.float64)
    src = np.repeat(np.arange(N), N)
    tgt = np.tile(np.arange(N), N)
    tok = (reach[src, None] & (transitions[src] == tgt[:, None])).astype(np.float64)
    m = tok.any(1, keepdims=True)
    ef = np.concatenate([nf[src] * m, tok, nf[tgt] * m], 1)
    return {"node_features": nf, "edge_features": ef, "src": src, "tgt": tgt, "n": n_states}


def encode(params: dict, graph: dict, n_heads: int = 4, max_size: int | None = None) -> np.ndarray:
    """The embedding of one graph. ``params`` holds JAX-layout kernels ``[in, out]``."""
    return initial_state(params, graph, n_heads, max_size) @ params["g_embed"]


def initial_state(
    params: dict, graph: dict, n_heads: int = 4, max_size: int | None = None
) -> np.ndarray:
    """The initial state's node state after the rounds (before the readout)."""
    nf, ef, src, tgt = graph["node_features"], graph["edge_features"], graph["src"], graph["tgt"]
    N = len(nf)
    h0 = nf @ params["linear_h"]
    e = ef @ params["linear_e"]
    mask = np.any(ef != 0, axis=-1)
    hid = h0.shape[1]
    h = h0
    n_iters = graph["n"] if max_size is None else max_size
    for i in range(n_iters):
        x = np.concatenate([h, h0], 1)
        h_a = (np.concatenate([x[src], e, x[tgt]], 1) @ params["W_a"]).reshape(-1, n_heads, hid)
        h_m = (np.concatenate([e, x[tgt]], 1) @ params["W_m"]).reshape(-1, n_heads, hid)
        lrelu = np.where(h_a > 0, h_a, 0.2 * h_a)
        logits = (lrelu @ params["a"])[..., 0]  # [E, H]
        logits = np.where(mask[:, None], logits, -np.inf)
        # edges are all (src, tgt) pairs, src-major: grouping by src is a [src, tgt] grid
        logits = logits.reshape(N, N, n_heads)
        dead = np.all(np.isneginf(logits), axis=1, keepdims=True)
        logits = np.where(dead, 0.0, logits)  # dead node: uniform, as the JAX code does
        w = np.exp(logits - logits.max(1, keepdims=True))
        w = w / w.sum(1, keepdims=True)
        out = (w[..., None] * h_m.reshape(N, N, n_heads, hid)).sum(1)  # [N, H, hid]
        _h = np.tanh(out.sum(1))
        h = _h if i < graph["n"] else h
    return h[0]


def encode_conjunction(params: dict, graphs: list[dict], n_heads: int = 4) -> np.ndarray:
    """The embedding of a conjunction of the DFAs of ``graphs`` at its AND node.

    Each conjunct's rounds, then one GATv2 round at the AND node: its state is ``h0 =
    params["and_h0"]``, its edge to each conjunct's initial state has features
    ``[AND, no token, that state's features]``, i.e. ``e = params["and_edge"] + nf_tgt @
    linear_e[tgt rows]``; the attention and messages are the shared layer's.
    """
    K = params["linear_e"].shape[0] - 8
    h0a = params["and_h0"]
    x_and = np.concatenate([h0a, h0a])
    logits, msgs = [], []
    for g in graphs:
        h = initial_state(params, g, n_heads)
        nf = g["node_features"][0]
        x = np.concatenate([h, nf @ params["linear_h"]])
        e = params["and_edge"] + nf @ params["linear_e"][4 + K :]
        hid = len(h)
        pre = (np.concatenate([x_and, e, x]) @ params["W_a"]).reshape(n_heads, hid)
        logits.append((np.where(pre > 0, pre, 0.2 * pre) @ params["a"])[:, 0])
        msgs.append((np.concatenate([e, x]) @ params["W_m"]).reshape(n_heads, hid))
    logits = np.array(logits)  # [k, H]
    w = np.exp(logits - logits.max(0))
    w = w / w.sum(0)
    out = (w[..., None] * np.array(msgs)).sum((0, 1))
    return np.tanh(out) @ params["g_embed"]


def params_of(encoder) -> dict:
    """JAX-layout float64 kernels of a ``RadEncoder``."""

    def k(m):
        return m.weight.detach().double().numpy().T

    node = {}
    if encoder.and_node is not None:
        node = {
            "and_h0": encoder.and_node.h0.detach().double().numpy(),
            "and_edge": encoder.and_node.edge.detach().double().numpy(),
        }
    return {
        **node,
        "linear_h": k(encoder.linear_h),
        "linear_e": k(encoder.linear_e),
        "W_a": k(encoder.gatv2.W_a),
        "W_m": k(encoder.gatv2.W_m),
        "a": k(encoder.gatv2.a),
        "g_embed": k(encoder.g_embed),
    }
