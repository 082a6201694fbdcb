"""Slow, obvious reference of the conjunction game bound (``CDFABatch.game_bound``).

A breadth-first search in numpy over the game's states of each pair: both conjunctions of
every state progressed by ``CDFABatch.advance`` on every token and rewarded by
``CDFABatch.rewards`` exactly as the game does, the states of a pair deduplicated by their
canonical bytes (canonical forms of equivalent conjunction states are equal).
"""

from __future__ import annotations

import numpy as np

from rad_envs import CDFABatch
from rad_envs.embedding.encoder import conjunction_key_bytes

#: Pairs searched together (bounds the frontier's memory).
CHUNK = 64


def conjunction_bound(
    left: CDFABatch, right: CDFABatch, max_steps: int, binary: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Per pair: ``(solvable, only_negative)`` within ``max_steps`` tokens (``bool [B]``)."""
    win = np.zeros(len(left), bool)
    lose = np.zeros(len(left), bool)
    for lo in range(0, len(left), CHUNK):
        idx = np.arange(lo, min(lo + CHUNK, len(left)))
        w, l_ = _search(_rows(left, idx), _rows(right, idx), max_steps, binary)
        win[idx], lose[idx] = w, l_
    return win, lose & ~win


def _rows(b: CDFABatch, idx: np.ndarray) -> tuple[np.ndarray, ...]:
    return b.transitions[idx], b.accepting[idx], b.n_states[idx], b.n_conjuncts[idx]


def _search(left: tuple, right: tuple, max_steps: int, binary: bool) -> tuple:
    P = len(left[0])
    K = left[0].shape[-1]
    win, lose = np.zeros(P, bool), np.zeros(P, bool)
    pair = np.arange(P)
    seen: set[bytes] = set()
    for _ in range(max_steps):
        if not len(pair):
            break
        M = len(pair)
        sides = []
        for rows in (left, right):
            succ = CDFABatch.from_arrays(*(np.repeat(x, K, 0) for x in rows))
            succ.advance(np.tile(np.arange(K), M))
            sides.append(succ)
        rl, rr = sides[0].rewards(binary), sides[1].rewards(binary)
        pp = np.repeat(pair, K)
        ended = (rl != 0) | (rr != 0)
        win[pp[ended & (rl > rr)]] = True
        lose[pp[ended & (rl < rr)]] = True
        cont = np.flatnonzero(~ended & ~win[pp])  # a won pair needs no more search
        if not len(cont):
            break
        left, right = (_rows(s, cont) for s in sides)
        kl, kr = conjunction_key_bytes(*left), conjunction_key_bytes(*right)
        fresh = []
        for j in range(len(cont)):
            key = pp[cont[j]].tobytes() + kl[j].tobytes() + kr[j].tobytes()
            if key not in seen:
                seen.add(key)
                fresh.append(j)
        keep = np.asarray(fresh, np.int64)
        pair = pp[cont[keep]]
        left = tuple(x[keep] for x in left)
        right = tuple(x[keep] for x in right)
    return win, lose
