"""A slow, obviously-correct pure-Python DFA, the independent oracle of the DFA tests.

Nothing here shares code with the Rust core: minimisation uses the table-filling algorithm
(mark distinguishable pairs until nothing changes) instead of the core's partition refinement,
and language equality is a breadth-first search over the pair product.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

OPS = {
    "and": lambda x, y: x and y,
    "or": lambda x, y: x or y,
    "xor": lambda x, y: x != y,
    "minus": lambda x, y: x and not y,
}


@dataclass(frozen=True)
class RefDFA:
    transitions: tuple[tuple[int, ...], ...]
    accepting: tuple[bool, ...]
    start: int = 0

    @classmethod
    def of(cls, transitions, accepting, start=0) -> RefDFA:
        return cls(
            tuple(tuple(int(t) for t in row) for row in transitions),
            tuple(bool(a) for a in accepting),
            int(start),
        )

    @property
    def n_states(self) -> int:
        return len(self.accepting)

    @property
    def n_tokens(self) -> int:
        return len(self.transitions[0])

    def run(self, word, state=None) -> int:
        q = self.start if state is None else state
        for a in word:
            q = self.transitions[q][a]
        return q

    def accepts(self, word) -> bool:
        return self.accepting[self.run(word)]

    def reachable(self, start=None) -> list[int]:
        """States reachable from ``start``, in breadth-first order with tokens in order."""
        start = self.start if start is None else start
        order, seen = [start], {start}
        i = 0
        while i < len(order):
            for t in self.transitions[order[i]]:
                if t not in seen:
                    seen.add(t)
                    order.append(t)
            i += 1
        return order

    def minimize(self) -> RefDFA:
        """The canonical minimal DFA: table filling, then breadth-first numbering."""
        states = self.reachable()
        distinct = {
            (p, q) for p in states for q in states if self.accepting[p] != self.accepting[q]
        }
        changed = True
        while changed:
            changed = False
            for p in states:
                for q in states:
                    if (p, q) in distinct:
                        continue
                    for a in range(self.n_tokens):
                        pair = (self.transitions[p][a], self.transitions[q][a])
                        if pair in distinct:
                            distinct.add((p, q))
                            changed = True
                            break
        rep = {q: min(p for p in states if (p, q) not in distinct) for q in states}
        # Number the classes in breadth-first order from the start's class.
        order = [rep[self.start]]
        number = {rep[self.start]: 0}
        i = 0
        while i < len(order):
            for t in self.transitions[order[i]]:
                c = rep[t]
                if c not in number:
                    number[c] = len(order)
                    order.append(c)
            i += 1
        transitions = tuple(tuple(number[rep[t]] for t in self.transitions[c]) for c in order)
        return RefDFA(transitions, tuple(self.accepting[c] for c in order), 0)

    def advance(self, word) -> RefDFA:
        return RefDFA(self.transitions, self.accepting, self.run(word)).minimize()

    def product(self, other: RefDFA, op: str) -> RefDFA:
        combine = OPS[op]
        pairs = [(self.start, other.start)]
        index = {pairs[0]: 0}
        transitions = []
        i = 0
        while i < len(pairs):
            p, q = pairs[i]
            row = []
            for a in range(self.n_tokens):
                nxt = (self.transitions[p][a], other.transitions[q][a])
                if nxt not in index:
                    index[nxt] = len(pairs)
                    pairs.append(nxt)
                row.append(index[nxt])
            transitions.append(tuple(row))
            i += 1
        accepting = tuple(combine(self.accepting[p], other.accepting[q]) for p, q in pairs)
        return RefDFA(tuple(transitions), accepting, 0)

    def complement(self) -> RefDFA:
        return RefDFA(self.transitions, tuple(not a for a in self.accepting), self.start)

    def shortest_distinguishing_word(self, other: RefDFA) -> list[int] | None:
        return _bfs(self, other, lambda p, q: self.accepting[p] != other.accepting[q])

    def same_language(self, other: RefDFA) -> bool:
        return self.shortest_distinguishing_word(other) is None

    def shortest_accepting_word(self) -> list[int] | None:
        return _bfs(self, self, lambda p, _: self.accepting[p])

    def is_accepting(self) -> bool:
        return all(self.accepting[q] for q in self.reachable())

    def is_rejecting(self) -> bool:
        return not any(self.accepting[q] for q in self.reachable())

    def reward(self, binary: bool = False) -> int:
        if self.is_accepting():
            return 1
        if self.is_rejecting() and not binary:
            return -1
        return 0

    def features(self, max_states: int) -> tuple[list, list, list]:
        """Node features, edge tokens and edge mask of a canonical DFA, as nested lists."""
        k = self.n_tokens
        nf = [[0.0] * 4 for _ in range(max_states)]
        et = [[[0.0] * k for _ in range(max_states)] for _ in range(max_states)]
        em = [[False] * max_states for _ in range(max_states)]
        for q in range(self.n_states):
            sink = all(t == q for t in self.transitions[q])
            acc = self.accepting[q]
            rej = sink and not acc
            nf[q] = [float(q == 0), float(acc), float(rej), float(not acc and not rej)]
            for a, t in enumerate(self.transitions[q]):
                et[q][t][a] = 1.0
                em[q][t] = True
        return nf, et, em


def _bfs(left: RefDFA, right: RefDFA, goal) -> list[int] | None:
    start = (left.start, right.start)
    parent = {start: None}
    queue = deque([start])
    while queue:
        p, q = queue.popleft()
        if goal(p, q):
            word = []
            node = (p, q)
            while parent[node] is not None:
                node, a = parent[node]
                word.append(a)
            return word[::-1]
        for a in range(left.n_tokens):
            nxt = (left.transitions[p][a], right.transitions[q][a])
            if nxt not in parent:
                parent[nxt] = ((p, q), a)
                queue.append(nxt)
    return None
