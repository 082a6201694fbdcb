"""One encoder for several alphabets? A K-token encoder restricted to k < K tokens, measured.

    python benchmarks/encoder_alphabets.py big.safetensors --tokens 10 --pairs 2000 \
        --json restricted.json

A DFA over ``k`` tokens is fed to an encoder built for ``K > k`` tokens as if tokens
``k..K-1`` did not exist: their columns of the edge features are zero, which is the same as
dropping those input columns of ``linear_e`` (and the policy head's rows for them). Bisimilar
DFAs still get identical embeddings (the map is a function of the canonical DFA), so only the
solve rate can suffer. This script builds that restricted encoder and runs
``rad-envs evaluate-encoder``'s evaluation on it, for comparison with an encoder trained on
``k`` tokens directly (``encoder_table.py``).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict

import torch

from rad_envs.torchrl.encoder import NODE_FEATURES, RadEncoder
from rad_envs.train.evaluate import HEADER, evaluate


def restrict(enc: RadEncoder, k: int) -> RadEncoder:
    """The encoder ``enc`` reading DFAs over its first ``k`` tokens."""
    c = enc.config
    if not 1 <= k <= c.n_tokens:
        raise ValueError(f"k: expected 1..{c.n_tokens}, got {k}")
    out = RadEncoder(k, c.encoder_dim, c.n_heads, c.max_rounds)
    state = dict(enc.state_dict())
    w = state["linear_e.weight"]  # [hidden, 4 + K + 4]: [h_src, tokens, h_tgt]
    keep = list(range(NODE_FEATURES + k)) + list(
        range(NODE_FEATURES + c.n_tokens, 2 * NODE_FEATURES + c.n_tokens)
    )
    state["linear_e.weight"] = w[:, keep].clone()
    state["policy_head.weight"] = state["policy_head.weight"][:k].clone()
    state["policy_head.bias"] = state["policy_head.bias"][:k].clone()
    out.load_state_dict(state)
    return out.requires_grad_(False).eval()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("encoder", help="a .safetensors checkpoint over K tokens")
    p.add_argument("--tokens", type=int, default=10)
    p.add_argument("--pairs", type=int, default=2000)
    p.add_argument("--seed", type=int, default=1_000_003)
    p.add_argument("--json", default=None)
    p.add_argument("--policy", default="masked", choices=["head", "masked", "lookahead"])
    args = p.parse_args()
    torch.set_num_threads(1)
    enc = restrict(RadEncoder.load(args.encoder), args.tokens)
    print(HEADER)
    results = evaluate(enc, None, args.pairs, args.seed, policy=args.policy)
    for r in results:
        print(r.row())
    if args.json:
        with open(args.json, "w") as f:
            json.dump([asdict(r) for r in results], f, indent=2)


if __name__ == "__main__":
    main()
