"""A slow, obviously-correct pure-Python LetterWorld, for alignment tests only.

It takes the map and the task of each episode from outside (the Rust env's reset) and
implements everything else itself: movement with wrap-around, the agent-centred one-hot view,
labels, DFA progression, rewards, termination and the time limit.

Progression: the tasks are canonical (minimal, states numbered by a breadth-first search from
the start visiting tokens in order). Reading a token moves the start; the states reachable from
the new start are still pairwise distinguishable (distinguishability depends only on what
follows a state), so the canonical form of the progressed task is that reachable part,
renumbered by the same breadth-first search. No minimisation is needed.
"""

from __future__ import annotations

import numpy as np

MOVES = [(-1, 0), (1, 0), (0, -1), (0, 1)]  # up, down, left, right


def progress(table: list[list[int]], accepting: list[bool], token: int):
    """The canonical task after reading ``token`` (a new table and acceptance list)."""
    start = table[0][token]
    if start == 0:
        return table, accepting
    order, number = [start], {start: 0}
    for q in order:  # the list grows while we walk it: a breadth-first search
        for target in table[q]:
            if target not in number:
                number[target] = len(order)
                order.append(target)
    new_table = [[number[target] for target in table[q]] for q in order]
    return new_table, [accepting[q] for q in order]


def is_valid_map(cells: list[list[int]]) -> bool:
    """Every cell is reached from (0, 0) by a walk that never passes *through* a letter."""
    g = len(cells)
    seen, todo = {(0, 0)}, [(0, 0)]
    while todo:
        r, c = todo.pop()
        if cells[r][c] >= 0:
            continue
        for dr, dc in MOVES:
            nxt = ((r + dr) % g, (c + dc) % g)
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return len(seen) == g * g


class ReferenceLetter:
    """One LetterWorld episode at a time, in plain Python."""

    def __init__(self, n_letters: int, max_states: int, max_episode_steps: int) -> None:
        self.n_letters = n_letters
        self.max_states = max_states
        self.max_episode_steps = max_episode_steps

    def reset(self, cells: np.ndarray, task: dict) -> dict:
        """Starts an episode on ``cells`` (letter or -1 per cell) with the task arrays."""
        self.cells = [[int(x) for x in row] for row in cells]
        self.g = len(self.cells)
        n = int(task["n_states"])
        self.table = [[int(x) for x in task["transitions"][q]] for q in range(n)]
        self.accepting = [bool(x) for x in task["accepting"][:n]]
        self.row = self.col = 0
        self.t = 0
        self.ret = 0.0
        return self.observation()

    def observation(self) -> dict:
        g, h, n_letters = self.g, self.g // 2, self.n_letters
        grid = np.zeros((n_letters + 1, g, g), np.uint8)
        for r in range(g):
            for c in range(g):
                letter = self.cells[r][c]
                if letter >= 0:
                    grid[letter, (r - self.row + h) % g, (c - self.col + h) % g] = 1
        grid[n_letters, h, h] = 1
        s = self.max_states
        transitions = np.array([[q] * n_letters for q in range(s)], np.uint8)
        accepting = np.zeros(s, bool)
        for q, row in enumerate(self.table):
            transitions[q] = row
            accepting[q] = self.accepting[q]
        return {
            "grid": grid,
            "task": {
                "transitions": transitions,
                "accepting": accepting,
                "n_states": np.array(len(self.table), np.int64),
            },
        }

    def step(self, action: int):
        dr, dc = MOVES[action]
        self.row = (self.row + dr) % self.g
        self.col = (self.col + dc) % self.g
        self.t += 1
        label = self.cells[self.row][self.col]
        reward, changed = 0.0, False
        if label >= 0:
            table, accepting = progress(self.table, self.accepting, label)
            changed = (table, accepting) != (self.table, self.accepting)
            self.table, self.accepting = table, accepting
            if changed and len(table) == 1:
                reward = 1.0 if accepting[0] else -1.0
        self.ret += reward
        terminated = reward != 0.0
        limit = self.max_episode_steps
        truncated = limit is not None and self.t >= limit
        info = {"label": label, "task_changed": changed, "success": terminated and reward > 0}
        return self.observation(), reward, terminated, truncated, info
