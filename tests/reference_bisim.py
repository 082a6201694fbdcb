"""A slow, obviously-correct pure-Python model of the bisimulation game, for alignment tests.

DFAs are ``(table, accepting)`` with start state 0: ``table[q][a]`` is the successor of ``q`` on
token ``a``. Nothing here uses rad_envs.
"""

from __future__ import annotations

from collections import deque

Dfa = tuple[list[list[int]], list[bool]]


def reachable(table: list[list[int]], start: int) -> list[int]:
    """States reachable from ``start``, in breadth-first order (tokens visited in order)."""
    seen = {start}
    order = [start]
    queue = deque([start])
    while queue:
        q = queue.popleft()
        for t in table[q]:
            if t not in seen:
                seen.add(t)
                order.append(t)
                queue.append(t)
    return order


def minimize(table: list[list[int]], accepting: list[bool], start: int = 0) -> Dfa:
    """The canonical minimal DFA of the states reachable from ``start``.

    Moore's refinement (split blocks by the blocks of the successors until nothing changes),
    then states numbered by a breadth-first search from the start visiting tokens in order.
    """
    states = reachable(table, start)
    block = {q: int(accepting[q]) for q in states}
    while True:
        signatures: dict[tuple, int] = {}
        new = {}
        for q in states:
            sig = (block[q], *(block[t] for t in table[q]))
            new[q] = signatures.setdefault(sig, len(signatures))
        if len(signatures) == len(set(block.values())):
            break
        block = new
    # One representative per block; number blocks by BFS over the quotient.
    rep = {}
    for q in states:
        rep.setdefault(block[q], q)
    number = {block[start]: 0}
    order = [block[start]]
    i = 0
    while i < len(order):
        b = order[i]
        i += 1
        for t in table[rep[b]]:
            if block[t] not in number:
                number[block[t]] = len(order)
                order.append(block[t])
    new_table = [[number[block[t]] for t in table[rep[b]]] for b in order]
    new_accepting = [accepting[rep[b]] for b in order]
    return new_table, new_accepting


def advance(dfa: Dfa, token: int) -> Dfa:
    """``A/σ`` in canonical form: minimise the DFA restarted at the successor of its start."""
    table, accepting = dfa
    return minimize(table, accepting, table[0][token])


def reward(dfa: Dfa, binary: bool) -> int:
    """+1 if every reachable state accepts (A⊤), −1 if none does (A⊥; 0 if binary), else 0."""
    table, accepting = dfa
    acc = [accepting[q] for q in reachable(table, 0)]
    if all(acc):
        return 1
    if not any(acc) and not binary:
        return -1
    return 0


def bisimilar(a: Dfa, b: Dfa) -> bool:
    """Language equivalence by a search of the product for a pair that disagrees on acceptance."""
    (ta, aa), (tb, ab) = a, b
    seen = {(0, 0)}
    queue = deque([(0, 0)])
    while queue:
        p, q = queue.popleft()
        if aa[p] != ab[q]:
            return False
        for x, y in zip(ta[p], tb[q], strict=True):
            if (x, y) not in seen:
                seen.add((x, y))
                queue.append((x, y))
    return True


def step(left: Dfa, right: Dfa, token: int, elapsed: int, binary: bool, max_steps: int):
    """One game step: ``(left, right, reward, terminated, truncated)`` after playing ``token``."""
    left, right = advance(left, token), advance(right, token)
    rl, rr = reward(left, binary), reward(right, binary)
    return left, right, rl - rr, rl != 0 or rr != 0, elapsed + 1 >= max_steps


def pad(dfa: Dfa, max_states: int) -> tuple[list[list[int]], list[bool], int]:
    """The padded arrays of a canonical DFA: padding states are non-accepting self-loops."""
    table, accepting = dfa
    n, k = len(table), len(table[0])
    rows = [list(r) for r in table] + [[q] * k for q in range(n, max_states)]
    return rows, list(accepting) + [False] * (max_states - n), n
