"""A slow, obviously-correct pure-Python buttons-and-rooms, for alignment tests only.

It transcribes dfa-gym's ``TokenEnv.parse`` / ``step_env`` / ``get_obs`` / ``label_f`` and
``DFAWrapper.step_env`` (docs/semantics.md#buttons-and-rooms) literally, with positions as
``(row, col)`` tuples, token and button repeats padded with ``(-1, -1)`` as dfa-gym pads them,
and the egocentric shift done by modular arithmetic on every entry, plus the documented
rad_envs choices (finished agents, shaping after finishing, phantom padding off by default).
Tasks are ``rad_envs.DFA`` objects progressed with ``DFA.advance``, or ``rad_envs.CDFA``
conjunctions progressed with ``CDFA.advance`` and judged by ``CDFA.reward`` (the DFA and CDFA
engines have their own tests).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from rad_envs import CDFA, DFA, CDFABatch, DFABatch

# A product bound far above what the tests' conjunctions can need (the env checks its own).
BOUND = 1 << 20

DELTAS = [(1, 0), (0, 1), (-1, 0), (0, -1), (0, 0)]  # DOWN, RIGHT, UP, LEFT, NOOP


@dataclass
class RefLayout:
    height: int
    width: int
    agents: list[tuple[int, int]]
    walls: list[tuple[int, int]]
    tokens: list[list[tuple[int, int]]]  # per id, in row-major order
    buttons: list[list[tuple[int, int]]]  # per id, doors included, row-major


def parse(text: str) -> RefLayout:
    """dfa-gym's parse, with rad_envs' stricter checks raising ValueError."""
    rows = []
    for line in text.splitlines():
        line = line.strip()
        cells, i = [], 0
        while i < len(line):
            if line[i] == "[":
                j = line.find("]", i + 1)
                if j == -1:
                    raise ValueError(f"row {len(rows)}: missing ']'")
                cells.append(line[i + 1 : j].strip())
                i = j + 1
            else:
                i += 1
        if cells:
            rows.append(cells)
    if not rows:
        raise ValueError("empty layout")
    h, w = len(rows), len(rows[0])
    if any(len(r) != w for r in rows):
        raise ValueError("ragged rows")
    agents: dict[int, tuple[int, int]] = {}
    walls, tokens, buttons = [], {}, {}
    for r in range(h):
        for c in range(w):
            kinds = Counter()
            for part in rows[r][c].split(","):
                part = part.strip()
                if not part:
                    continue
                if part == "#":
                    walls.append((r, c))
                    kinds["wall"] += 1
                elif len(part) == 1 and "A" <= part <= "Z":
                    a = ord(part) - ord("A")
                    if a in agents:
                        raise ValueError("duplicate agent")
                    agents[a] = (r, c)
                    kinds["agent"] += 1
                elif len(part) == 1 and "a" <= part <= "z":
                    buttons.setdefault(ord(part) - ord("a"), []).append((r, c))
                    kinds["button"] += 1
                elif part.isascii() and part.isdigit():
                    tokens.setdefault(int(part), []).append((r, c))
                    kinds["token"] += 1
                else:
                    raise ValueError(f"unknown content {part!r}")
            if max(kinds.values(), default=0) > 1:
                raise ValueError("two of a kind")
            for x, y in (("wall", "agent"), ("wall", "token"), ("token", "button")):
                if kinds[x] and kinds[y]:
                    raise ValueError(f"{x} and {y}")
    n_agents = max(agents) + 1 if agents else 0
    if n_agents == 0 or sorted(agents) != list(range(n_agents)):
        raise ValueError("agents missing")
    n_tokens = max(tokens) + 1 if tokens else 0
    n_buttons = max(buttons) + 1 if buttons else 0
    return RefLayout(
        h,
        w,
        [agents[a] for a in range(n_agents)],
        walls,
        [tokens.get(k, []) for k in range(n_tokens)],
        [buttons.get(b, []) for b in range(n_buttons)],
    )


def padded(lists: list[list[tuple[int, int]]]) -> list[list[tuple[int, int]]]:
    """Pads each list with (-1, -1) to the longest one, as dfa-gym does."""
    rep = max((len(x) for x in lists), default=0)
    return [x + [(-1, -1)] * (rep - len(x)) for x in lists]


def outcome(d: DFA | CDFA) -> int:
    """+1 accepted, -1 rejected, 0 undecided."""
    if isinstance(d, CDFA):
        return d.reward(max_states=BOUND)
    if d.n_states == 1:
        return 1 if d.accepting[0] else -1
    return 0


def reward(d: DFA | CDFA, binary: bool) -> int:
    r = outcome(d)
    return 0 if binary and r < 0 else r


@dataclass
class RefEnv:
    """One copy. ``tokens`` are the episode's token cells (padded like dfa-gym's state)."""

    layout: RefLayout
    pos: list[tuple[int, int]]
    tokens: list[list[tuple[int, int]]]
    tasks: list[DFA | CDFA]
    wall_channels: bool
    max_steps: int = 100
    binary: bool = True
    gamma: float | None = None
    finished_mode: str = "act"
    phantom: bool = False
    max_states: int = 5
    max_conjuncts: int | None = None
    time: int = 0
    done: list[bool] = field(default_factory=list)
    disabled: dict[tuple[int, int], bool] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.buttons = padded(self.layout.buttons)
        self.done = [outcome(t) != 0 for t in self.tasks]
        self.disabled = self.compute_disabled(self.pos)

    @property
    def n(self) -> int:
        return len(self.pos)

    def compute_disabled(self, pos: list[tuple[int, int]]) -> dict[tuple[int, int], bool]:
        on = [any(p in cells for p in pos) for cells in self.buttons]
        return {
            w: any(on[b] and w in cells for b, cells in enumerate(self.buttons))
            for w in self.layout.walls
        }

    def labels(self) -> list[int]:
        out = []
        for p in self.pos:
            hits = [k for k, cells in enumerate(self.tokens) if p in cells]
            out.append(hits[0] if hits else -1)
        return out

    def step(self, actions: list[int]) -> dict:
        h, w = self.layout.height, self.layout.width
        pos = self.pos
        moving = [not (self.finished_mode == "stop" and d) for d in self.done]
        new = [
            ((r + DELTAS[a][0]) % h, (c + DELTAS[a][1]) % w) if m else (r, c)
            for (r, c), a, m in zip(pos, actions, moving, strict=True)
        ]
        new = [
            pos[i] if new[i] in self.disabled and not self.disabled[new[i]] else new[i]
            for i in range(self.n)
        ]

        def collisions(mask):
            at = [pos[i] if mask[i] else new[i] for i in range(self.n)]
            counts = Counter(at)
            return [counts[at[i]] > 1 for i in range(self.n)]

        mask = [False] * self.n
        while any(collisions(mask)):
            grown = [m or c for m, c in zip(mask, collisions(mask), strict=True)]
            assert grown != mask, "dfa-gym's while loop would never end"
            mask = grown
        new = [pos[i] if mask[i] else new[i] for i in range(self.n)]
        swaps = [
            any(j != i and new[i] == pos[j] and new[j] == pos[i] for j in range(self.n))
            for i in range(self.n)
        ]
        new = [pos[i] if swaps[i] else new[i] for i in range(self.n)]
        self.pos = new
        self.disabled = self.compute_disabled(new)
        self.time += 1

        labels = self.labels()
        before = list(self.done)
        for i, lab in enumerate(labels):
            if not before[i]:
                if lab >= 0:
                    self.tasks[i] = self.tasks[i].advance([lab])
                self.done[i] = outcome(self.tasks[i]) != 0
        all_done = all(self.done)
        time_up = self.time >= self.max_steps
        team = min(reward(t, self.binary) for t in self.tasks) if (all_done or time_up) else 0
        rewards = []
        for i in range(self.n):
            r = float(team)
            if self.gamma is not None and not before[i]:
                r += self.gamma * reward(self.tasks[i], self.binary) - 0.0
            rewards.append(r)
        return {
            "rewards": np.array(rewards, np.float32),
            "terminated": np.array(self.done),
            "truncated": np.array([time_up and not d for d in self.done]),
            "env_terminated": all_done,
            "env_truncated": time_up and not all_done,
            "labels": np.array(labels, np.int64),
        }

    def channels(self) -> int:
        return (
            1
            + 2 * self.wall_channels
            + len(self.tokens)
            + (self.n - 1)
            + 3 * len(self.layout.buttons)
        )

    def grid_obs(self, i: int) -> np.ndarray:
        """dfa-gym's ``get_obs`` for agent ``i``: planes shifted by ``-pos_i`` modulo (H, W)."""
        h, w = self.layout.height, self.layout.width
        obs = np.zeros((self.channels(), h, w), np.uint8)
        orow, ocol = self.pos[i]

        def put(ch: int, cell: tuple[int, int], value: int = 1) -> None:
            if cell == (-1, -1) and not self.phantom:
                return  # rad_envs masks dfa-gym's padding unless asked for the artefact
            if value:  # planes start at 0; only ones are drawn (no write order to depend on)
                obs[ch, (cell[0] - orow) % h, (cell[1] - ocol) % w] = 1

        put(0, self.pos[i])
        ch = 1
        if self.wall_channels:
            for wall in self.layout.walls:
                put(ch, wall)
                put(ch + 1, wall, int(not self.disabled[wall]))
            ch += 2
        for k, cells in enumerate(padded(self.tokens)):
            for cell in cells:
                put(ch + k, cell)
        ch += len(self.tokens)
        others = [j for j in range(self.n) if j != i]
        for slot, j in enumerate(others):
            put(ch + slot, self.pos[j])
        ch += len(others)
        for b, cells in enumerate(self.buttons):
            for cell in cells:
                door = cell in self.layout.walls
                put(ch + 3 * b, cell)
                put(ch + 3 * b + 1, cell, int(not door))
                put(ch + 3 * b + 2, cell, int(door))
        return obs

    def task_obs(self, i: int, n_tokens: int) -> dict[str, np.ndarray]:
        order = [i] + [j for j in range(self.n) if j != i]
        if self.max_conjuncts is not None:
            b = CDFABatch.from_cdfas(
                [self.tasks[j] for j in order], self.max_conjuncts, self.max_states
            )
            return {
                "transitions": b.transitions,
                "accepting": b.accepting,
                "n_states": b.n_states,
                "n_conjuncts": b.n_conjuncts,
            }
        batch = DFABatch.from_dfas(
            [self.tasks[j] for j in order], max_states=self.max_states, n_tokens=n_tokens
        )
        return {
            "transitions": batch.transitions,
            "accepting": batch.accepting,
            "n_states": batch.n_states,
        }
