"""Writing episodes to a rerun recording: :class:`Recording`.

A :class:`Recording` owns one rerun ``RecordingStream`` that saves to an ``.rrd`` file (or
writes to a stream you give it). Recorders feed it :class:`~rad_envs.rerun.adapters.Frame`
objects: :meth:`~Recording.begin` after a reset, :meth:`~Recording.step` after each step. A
step is only buffered (list appends, a few microseconds); finished episodes go to rerun
together, one columnar ``send_columns`` call per entity for every ``flush_steps`` frames,
which is what keeps recording cheap in a training loop (``rr.log`` costs about 75 µs a call,
and even one ``send_columns`` per entity per episode costs about 1 ms an episode).

# Layout of a recording

Every frame (a reset, or the state after a step) has a time on two timelines: ``step``, which
counts frames over the whole recording (episode after episode), and ``episode``, the episode's
index. The entities are shared by all episodes; the ``episode`` column tells them apart.

- ``grid/map``, ``SegmentationImage``: the map as class ids in world coordinates
  (``x`` = column, ``y`` = row). A row at each reset frame and wherever it changes (a door).
- ``grid/agents``, ``Points2D``: one point per agent at ``(col + ½, row + ½)``,
  class-coloured, labelled with the label read. Every frame.
- ``grid/paths``, ``LineStrips2D``: each agent's path in its episode so far, broken where it
  wraps round the torus. Every frame.
- ``task`` (one task) or ``task/{name}`` (several), ``GraphNodes`` + ``GraphEdges``: the task
  DFA's states, and one small node per edge carrying its tokens (self-loops left out). Node
  ids, labels, positions and the edges at each reset frame; node colours and radii every frame:
  the current state large (orange while undecided), accepting states green, rejecting red.
- Conjunction tasks (``Adapter.max_conjuncts`` = ``C``): ``task/conjunct_{j}`` (or
  ``task/{name}/conjunct_{j}``), one graph per conjunct slot ``j < C``, drawn as above and
  stacked in the task's view. Slot ``j`` holds the episode-start conjunction's ``j``-th conjunct
  (canonical order); slots past its conjuncts are empty (no nodes), as are all of them for the
  empty conjunction, which accepts everything. A conjunct's current state is drawn green once
  it is satisfied (every word is accepted from it: the env drops it), red once it rejects.
- ``reward``, ``return``, ``Scalars``: one series per reward stream (agent). Every step frame
  (not the resets).
- ``state``, ``AnyValues``: ``t`` (the step in the episode), ``label`` (``{agent}_label``),
  ``{task}_state`` (the current DFA state; for conjunctions ``{task}_conjunct_{j}_state``, −1
  for an empty slot) and the action (−1 at a reset). Every frame.
- ``events``, ``TextLog``: start, label read, task progressed, accepted, rejected, collision,
  door opened/closed, end. One row per event. For conjunctions each conjunct has its
  progressed / satisfied / rejected lines (``task conjunct 1: satisfied``), and the task its
  own: ``task: accepted`` once every conjunct is satisfied, ``task: rejected`` once
  ``CDFA.reward`` is −1 (a conjunct rejects, or the conjuncts can no longer all accept
  together: an empty product, decided exactly by the core).
- ``word``, ``TextDocument``: the word played so far (the bisimulation game). Every frame.
- ``summary/return``, ``summary/length`` (``Scalars``) and ``summary/events`` (``TextLog``,
  how each episode ended): on the ``episode`` timeline only, one row per episode.

Envs without a map (the bisimulation game) have no ``grid/*`` and no ``label``. Static: the
root's ``AnnotationContext`` (class id → name and colour: letters, tokens, walls, doors
open/closed, buttons, agents), ``about`` (``TextDocument``), the map's image format, the
graphs' edge type and the series names. The file carries a default blueprint: the map next to
the task graphs, reward and return, and the events; a summary tab; the time panel on ``step``.

DFA states are those of the task as it was at the start of the episode (its canonical DFA): the
current state moves along its edges with each token, which is how the env's observed
(progressed, re-canonicalised) task evolves. The recorder checks this at every step against the
observed number of states and redraws the graph from the observation if it ever differs. For a
conjunction it checks the observed conjuncts' state counts against those its conjuncts' states
predict (satisfied conjuncts dropped, equal ones merged, a rejecting one leaving the one
conjunct A⊥) and redraws every conjunct from the observation if they differ.
"""

from __future__ import annotations

import math
import os
import uuid
from collections import defaultdict, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from rad_envs import CDFA, DFA
from rad_envs.rerun.adapters import Adapter, Frame, Task

_GREY = (190, 190, 190)
_GREEN = (60, 170, 60)
_RED = (210, 60, 60)
_ORANGE = (255, 150, 0)
_EDGE_NODE = (110, 110, 110)
_R_STATE, _R_CURRENT, _R_EDGE = 12.0, 18.0, 3.0
_PALETTE = np.array([_GREY, _GREEN, _RED, _EDGE_NODE], np.uint8)  # node kinds 0..3
_STRIPS_TYPE = rr.components.LineStrip2DBatch._ARROW_DATATYPE


def _word_text(tokens: list[int], names: tuple[str, ...]) -> str:
    return " ".join(names[t] for t in tokens) if tokens else "ε"


def _tokens_text(tokens: list[int], names: tuple[str, ...]) -> str:
    """The tokens of one edge; ``all but …`` when they are most of the alphabet."""
    k = len(names)
    if k // 2 + 1 < len(tokens) < k:
        rest = sorted(set(range(k)) - set(tokens))
        return "all but " + ",".join(names[t] for t in rest)
    return ",".join(names[t] for t in tokens)


def task_paths(adapter: Adapter) -> list[str]:
    """The entity path of each task graph: ``task``, or ``task/{name}`` for several."""
    names = adapter.task_names
    return ["task"] if len(names) == 1 else [f"task/{n}" for n in names]


def graph_paths(adapter: Adapter) -> list[str]:
    """The entity path of every graph: the tasks' paths, or ``{task path}/conjunct_{j}`` for
    each conjunct slot ``j < C`` of conjunction tasks.
    """  # noqa: D205
    c = adapter.max_conjuncts
    if c is None:
        return task_paths(adapter)
    return [f"{p}/conjunct_{j}" for p in task_paths(adapter) for j in range(c)]


class _Graph:
    """One DFA drawn as a graph: node ids, labels, fixed positions, edges, state kinds.

    Node ``q`` (``q < n_states``) is state ``q``; the nodes after the states carry the tokens of
    one edge each. A graph depends on the DFA alone, so recordings reuse it across episodes.
    """

    def __init__(self, task: Task, names: tuple[str, ...], conjunct: bool = False) -> None:
        table = np.asarray(task.transitions)
        trans = table.tolist()
        acc = [bool(x) for x in task.accepting]
        n = len(acc)
        self.table, self.accepting_mask = table, np.asarray(task.accepting, bool)
        self.transitions, self.accepting, self.n_states = trans, acc, n
        targets = [sorted(set(row) - {q}) for q, row in enumerate(trans)]  # self-loops aside
        # States that can still reach an accepting one (backwards from them); the others
        # reject every word.
        preds: list[list[int]] = [[] for _ in range(n)]
        for q, ts in enumerate(targets):
            for t in ts:
                preds[t].append(q)
        live = acc[:]
        stack = [q for q in range(n) if acc[q]]
        while stack:
            for q in preds[stack.pop()]:
                if not live[q]:
                    live[q] = True
                    stack.append(q)
        self.rejecting = [not x for x in live]
        self._reach: dict[int, int] = {}
        self._signatures: dict[int, tuple] = {}
        # A conjunct is satisfied in a state whose every successor accepts (its residual
        # accepts everything: the conjunction drops it), not merely in an accepting state.
        self.satisfied = [all(acc[t] for t in self._reachable(q)) for q in range(n)]
        # Layout: breadth-first layers from the start state, left to right.
        depth = [-1] * n
        depth[0] = 0
        queue = deque([0])
        while queue:
            q = queue.popleft()
            for t in targets[q]:
                if depth[t] < 0:
                    depth[t] = depth[q] + 1
                    queue.append(t)
        layers: dict[int, list[int]] = defaultdict(list)
        for q in range(n):
            layers[depth[q] if depth[q] >= 0 else n].append(q)
        pos = [(0.0, 0.0)] * n
        for d, qs in layers.items():
            for i, q in enumerate(qs):
                pos[q] = (140.0 * d, 100.0 * (i - (len(qs) - 1) / 2))
        ids = [f"q{q}" for q in range(n)]
        labels = [
            f"{q} accept" if acc[q] else (f"{q} reject" if self.rejecting[q] else str(q))
            for q in range(n)
        ]
        kinds = [1 if acc[q] else (2 if self.rejecting[q] else 0) for q in range(n)]
        firsts: list[str] = []
        seconds: list[str] = []
        points = [x for p in pos for x in p]  # flat: numpy converts it much faster
        for q, ts in enumerate(targets):
            row = trans[q]
            x0, y0 = pos[q]
            for t in ts:
                x1, y1 = pos[t]
                dx, dy = x1 - x0, y1 - y0
                norm = (dx * dx + dy * dy) ** 0.5 or 1.0
                # The label node sits beside the midpoint, so opposite edges stay apart.
                points += ((x0 + x1) / 2 - 14.0 * dy / norm, (y0 + y1) / 2 + 14.0 * dx / norm)
                eid = f"e{q}_{t}"
                ids.append(eid)
                labels.append(_tokens_text([a for a, x in enumerate(row) if x == t], names))
                firsts += (ids[q], eid)
                seconds += (eid, ids[t])
        m = len(ids)
        self.node_ids, self.node_labels = ids, labels
        self.edges = (firsts, seconds)
        self.n_edges = len(firsts)
        self.positions = np.array(points, np.float32).reshape(-1, 2)
        self.colours = _PALETTE[kinds + [3] * (m - n)]
        self.radii = np.full(m, _R_EDGE, np.float32)
        self.radii[:n] = _R_STATE
        # Per node: a state that is accepted or rejected (not drawn orange when current); for a
        # conjunct, accepted means satisfied.
        self.decided = np.zeros(m, bool)
        done = self.satisfied if conjunct else acc
        self.decided[:n] = [x or y for x, y in zip(done, self.rejecting, strict=True)]

    def _reachable(self, q: int) -> list[int]:
        """The states reachable from ``q``, breadth first, successors in token order."""
        seen, order = {q}, [q]
        for s in order:
            for t in self.transitions[s]:
                if t not in seen:
                    seen.add(t)
                    order.append(t)
        return order

    def reach(self, q: int) -> int:
        """Number of states reachable from ``q``: the observed progressed DFA's size."""
        r = self._reach.get(q)
        if r is None:
            r = self._reach[q] = len(self._reachable(q))
        return r

    def signature(self, q: int) -> tuple:
        """The DFA started at ``q`` up to state names: equal for two states of minimal DFAs
        iff they accept the same words (the breadth-first numbering of a minimal DFA).
        """  # noqa: D205
        sig = self._signatures.get(q)
        if sig is None:
            order = self._reachable(q)
            num = {s: i for i, s in enumerate(order)}
            rows = tuple(tuple(num[t] for t in self.transitions[s]) for s in order)
            sig = self._signatures[q] = (rows, tuple(self.accepting[s] for s in order))
        return sig

    def shortest_accepted(self, q: int) -> list[int] | None:
        """A shortest word leading from ``q`` to an accepting state (None: there is none)."""
        prev: dict[int, tuple[int, int] | None] = {q: None}
        queue = deque([q])
        while queue:
            s = queue.popleft()
            if self.accepting[s]:
                word = []
                while prev[s] is not None:
                    s, a = prev[s]
                    word.append(a)
                return word[::-1]
            for a, t in enumerate(self.transitions[s]):
                if t not in prev:
                    prev[t] = (s, a)
                    queue.append(t)
        return None


class _Graphs:
    """The graphs of the DFAs seen so far, by DFA (bounded; tasks often repeat)."""

    def __init__(self, names: tuple[str, ...], size: int = 4096) -> None:
        self.names, self.size = names, size
        self._cache: dict[tuple, _Graph] = {}

    def __call__(self, task: Task, conjunct: bool = False) -> _Graph:
        trans, acc = np.asarray(task.transitions), np.asarray(task.accepting)
        key = (conjunct, trans.shape, trans.tobytes(), acc.tobytes())
        g = self._cache.get(key)
        if g is None:
            if len(self._cache) >= self.size:
                self._cache.clear()
            g = self._cache[key] = _Graph(task, self.names, conjunct)
        return g


class _NoGraph:
    """The graph of an empty conjunct slot: no nodes, no edges."""

    node_ids: list[str] = []
    node_labels: list[str] = []
    edges: tuple[list[str], list[str]] = ([], [])
    n_edges = 0
    positions = np.zeros((0, 2), np.float32)
    colours = np.zeros((0, 3), np.uint8)
    radii = np.zeros(0, np.float32)
    decided = np.zeros(0, bool)


_NO_GRAPH = _NoGraph()


class _Track:
    """The current state of one task in its episode-start DFA, frame by frame.

    Also the one graph slot of its task (:class:`_Conjunction` has one per conjunct): what
    ``_emit`` draws at ``path``, its state logged as ``value``.
    """

    offset = 0.0  # the graph's vertical offset in its view

    def __init__(self, name: str, path: str, graphs: _Graphs, task: Task) -> None:
        self.name, self.path, self._graphs = name, path, graphs
        self.value = f"{name}_state"
        self.graph = graphs(task)
        self.graphs: list[tuple[int, _Graph]] = [(0, self.graph)]  # (t, graph) as drawn
        self.gi: list[int] = [0]  # per frame: index into `graphs`
        self.qs: list[int] = [0]  # per frame: the current state
        self.state = 0

    @property
    def slots(self) -> list[Any]:
        """The graphs drawn for this task: itself."""
        return [self]

    def start_lines(self, names: tuple[str, ...]) -> list[str]:
        """The episode's first event lines about this task."""
        word = self.graph.shortest_accepted(0)
        plan = _word_text(word, names) if word is not None else "none"
        return [f"{self.name}: {self.graph.n_states} states, shortest accepted word: {plan}"]

    def advance(self, t: int, token: int, seen: Task | None, events: list) -> None:
        g, q = self.graph, self.state
        if token >= 0 and not g.decided[q]:
            q = g.transitions[q][token]
        if seen is not None and seen.n_states != g.reach(q):
            # The env changed the task some other way: draw what it shows from now on.
            g = self._graphs(seen)
            self.graphs.append((t, g))
            self.graph, q = g, 0
            events.append(("WARN", f"{self.name}: task redrawn from the observation"))
        elif q != self.state:
            if g.accepting[q]:
                events.append(("INFO", f"{self.name}: accepted"))
            elif g.rejecting[q]:
                events.append(("WARN", f"{self.name}: rejected"))
            else:
                left = g.reach(q)
                events.append(
                    ("INFO", f"{self.name}: progressed {self.state} -> {q} ({left} states left)")
                )
        self.state = q
        self.gi.append(len(self.graphs) - 1)
        self.qs.append(q)

    @property
    def outcome(self) -> str:
        """``accepted``, ``rejected`` or ``open``."""
        g, q = self.graph, self.state
        return "accepted" if g.accepting[q] else ("rejected" if g.rejecting[q] else "open")


class _Slot:
    """One conjunct of a conjunction's episode-start form, frame by frame (graph None: the
    conjunction had fewer conjuncts; state −1).
    """  # noqa: D205

    def __init__(self, path: str, value: str, offset: float) -> None:
        self.path, self.value, self.offset = path, value, offset
        self.graphs: list[tuple[int, _Graph | None]] = []  # (t, graph) as drawn
        self.gi: list[int] = []
        self.qs: list[int] = []
        self.graph: _Graph | None = None
        self.state = -1

    def draw(self, t: int, graph: _Graph | None) -> None:
        self.graph, self.state = graph, -1 if graph is None else 0
        self.graphs.append((t, graph))

    def mark(self) -> None:
        self.gi.append(len(self.graphs) - 1)
        self.qs.append(self.state)


class _Conjunction:
    """The current state of every conjunct of one conjunction task, frame by frame.

    Conjunct ``j`` of the episode-start conjunction (its ``j``-th in canonical order) is drawn
    at ``{path}/conjunct_{j}`` with its state ``{name}_conjunct_{j}_state``; the other slots up
    to the capacity ``C`` are empty. Each conjunct's state moves along its own edges with each
    token; the env's observed conjunction drops the conjuncts that accept everything and
    merges equal ones, which the per-step check follows.
    """

    def __init__(self, name: str, path: str, graphs: _Graphs, task: Task, capacity: int) -> None:
        self.name, self.path, self._graphs = name, path, graphs
        gap = 100.0 * (task.max_states + 1)  # taller than any conjunct's layout
        self.slots = [
            _Slot(f"{path}/conjunct_{j}", f"{name}_conjunct_{j}_state", gap * j)
            for j in range(capacity)
        ]
        self._results: dict[tuple, int] = {}
        self._draw(0, task)
        for sl in self.slots:
            sl.mark()

    def _draw(self, t: int, task: Task) -> None:
        k = task.n_conjuncts
        for j, sl in enumerate(self.slots):
            sl.draw(t, self._graphs(task.conjunct(j), True) if j < k else None)
        self.result = self._reward()

    def _live(self) -> list[tuple[_Graph, int]]:
        return [(sl.graph, sl.state) for sl in self.slots if sl.graph is not None]

    def expected_sizes(self) -> list[int]:
        """The sorted state counts of the conjuncts the env shows now."""
        live = self._live()
        if any(g.rejecting[q] for g, q in live):
            return [1]  # a conjunct rejects everything: the whole is the one conjunct A⊥
        left = {g.signature(q): g.reach(q) for g, q in live if not g.satisfied[q]}
        return sorted(left.values())

    def _reward(self) -> int:
        """``CDFA.reward`` of the conjunction now: +1 every conjunct satisfied, −1 its
        language empty (a conjunct's, or the product's), else 0.
        """  # noqa: D205
        live = [(g, q) for g, q in self._live() if not g.satisfied[q]]
        if not live:
            return 1
        if any(g.rejecting[q] for g, q in live):
            return -1
        key = tuple((id(g), q) for g, q in live)
        r = self._results.get(key)
        if r is None:
            # The product's emptiness, decided exactly by the core (bounded by its size).
            dfas = [DFA(g.table, g.accepting_mask, start=q) for g, q in live]
            bound = math.prod(g.reach(q) for g, q in live)
            r = self._results[key] = CDFA(dfas).reward(max_states=max(bound, 1))
        return r

    def advance(self, t: int, token: int, seen: Task | None, events: list) -> None:
        moved = []
        # A decided conjunction is no longer progressed (an agent that finished keeps walking).
        if token >= 0 and self.result == 0:
            for j, sl in enumerate(self.slots):
                g = sl.graph
                if g is not None:
                    q = g.transitions[sl.state][token]
                    if q != sl.state:
                        moved.append((j, g, sl.state, q))
                        sl.state = q
        if seen is not None and sorted(seen.sizes) != self.expected_sizes():
            # The env changed the task some other way: draw what it shows from now on.
            self._draw(t, seen)
            events.append(("WARN", f"{self.name}: task redrawn from the observation"))
        elif moved:
            for j, g, a, b in moved:
                who = f"{self.name} conjunct {j}"
                if g.satisfied[b]:
                    events.append(("INFO", f"{who}: satisfied"))
                elif g.rejecting[b]:
                    events.append(("WARN", f"{who}: rejected"))
                else:
                    events.append(
                        ("INFO", f"{who}: progressed {a} -> {b} ({g.reach(b)} states left)")
                    )
            r = self._reward()
            if r != self.result:
                if r == 1:
                    events.append(("INFO", f"{self.name}: accepted"))
                elif r == -1:
                    events.append(("WARN", f"{self.name}: rejected"))
                self.result = r
        for sl in self.slots:
            sl.mark()

    def start_lines(self, names: tuple[str, ...]) -> list[str]:
        """The episode's first event lines about this task."""
        live = [(j, sl.graph) for j, sl in enumerate(self.slots) if sl.graph is not None]
        if not live:
            return [f"{self.name}: the empty conjunction (accepts everything)"]
        lines = [f"{self.name}: {len(live)} conjunct" + ("s" if len(live) > 1 else "")]
        for j, g in live:
            word = g.shortest_accepted(0)
            plan = _word_text(word, names) if word is not None else "none"
            lines.append(
                f"{self.name} conjunct {j}: {g.n_states} states, shortest accepted word: {plan}"
            )
        return lines

    @property
    def outcome(self) -> str:
        """``accepted``, ``rejected`` or ``open``."""
        return {1: "accepted", -1: "rejected"}.get(self.result, "open")


@dataclass
class EpisodeSummary:
    """One recorded episode: index, length, return per reward stream, how it ended, tasks.

    ``first_step`` is the ``step`` time of its reset frame in the recording.
    """

    index: int
    length: int
    returns: dict[str, float]
    terminated: bool
    truncated: bool
    outcomes: dict[str, str] = field(default_factory=dict)
    first_step: int = 0


_EDGES_TYPE = rr.components.GraphEdgeBatch._ARROW_DATATYPE


class _Rows:
    """Rows of one entity and archetype, gathered over episodes and sent in one call."""

    def __init__(self, path: str, archetype: Any, timelines: tuple[str, ...]) -> None:
        self.path, self.archetype, self.timelines = path, archetype, timelines
        self.clear()

    def clear(self) -> None:
        self.index: list[tuple[np.ndarray, ...]] = []
        self.lengths: list[np.ndarray] = []
        self.fields: dict[str, list] = defaultdict(list)

    def add(self, index: tuple, lengths: Any = None, **fields: Any) -> None:
        """One block of rows: ``index`` one array per timeline, ``lengths`` instances per row."""
        self.index.append(tuple(np.asarray(i, np.int64) for i in index))
        if lengths is not None:
            self.lengths.append(np.asarray(lengths, np.int64))
        for k, v in fields.items():
            self.fields[k].append(v)

    def send(self, rec: rr.RecordingStream) -> None:
        if not self.index:
            return
        cols = {}
        for k, parts in self.fields.items():
            if k == "strips":
                cols[k] = _strips_array(parts)
            elif k == "edges":  # (firsts, seconds) blocks; rerun's own conversion is slow
                cols[k] = pa.StructArray.from_arrays(
                    [
                        pa.array([x for f, _ in parts for x in f], pa.utf8()),
                        pa.array([x for _, s in parts for x in s], pa.utf8()),
                    ],
                    fields=list(_EDGES_TYPE),
                )
            elif isinstance(parts[0], list):
                cols[k] = [x for p in parts for x in p]
            elif self.archetype is rr.AnyValues:  # an arrow array skips a per-row Python list
                cols[k] = pa.array(np.concatenate(parts))
            else:
                cols[k] = np.concatenate(parts)
        columns = self.archetype.columns(**cols)
        if self.lengths:
            columns = columns.partition(np.concatenate(self.lengths))
        indexes = [
            rr.TimeColumn(name, sequence=np.concatenate([i[j] for i in self.index]))
            for j, name in enumerate(self.timelines)
        ]
        rec.send_columns(self.path, indexes=indexes, columns=columns)
        self.clear()


def _strips_array(parts: list[tuple[np.ndarray, np.ndarray]]) -> pa.Array:
    """``(points [P, 2], offsets [S + 1])`` blocks → one arrow array of line strips.

    rerun converts a list of numpy strips one strip at a time (20x slower than this).
    """
    points = np.ascontiguousarray(np.concatenate([p for p, _ in parts]), np.float32)
    offsets, base = [np.zeros(1, np.int64)], 0
    for p, o in parts:
        offsets.append(o[1:] + base)
        base += len(p)
    inner = pa.FixedSizeListArray.from_arrays(
        pa.array(points.reshape(-1)), type=_STRIPS_TYPE.value_type
    )
    return pa.ListArray.from_arrays(
        pa.array(np.concatenate(offsets), pa.int32()), inner, type=_STRIPS_TYPE
    )


class _Texts:
    """Lookup tables of the strings repeated at every frame (built once per recording)."""

    def __init__(self, adapter: Adapter) -> None:
        names, tokens = adapter.agents, adapter.token_names
        # reads[j, token]: the event line; points[j, label + 1]: agent j's point label.
        self.reads = np.array([[f"{a} read {t}" for t in tokens] for a in names], object).reshape(
            len(names), len(tokens)
        )
        self.points = np.array(
            [[a] + [f"{a}: {t}" for t in tokens] for a in names], object
        ).reshape(len(names), len(tokens) + 1)


class _Episode:
    """One episode's frames, buffered until the recording sends it."""

    def __init__(
        self, k: int, s0: int, adapter: Adapter, graphs: _Graphs, frame: Frame, about: str
    ) -> None:
        self.k, self.s0, self.adapter = k, s0, adapter
        if any(t is None for t in frame.tasks):
            raise ValueError("begin: every task must be observed at a reset")
        c = adapter.max_conjuncts
        named = zip(adapter.task_names, task_paths(adapter), frame.tasks, strict=True)
        self.tracks: list[_Track | _Conjunction] = [
            _Track(n, p, graphs, t) if c is None else _Conjunction(n, p, graphs, t, c)
            for n, p, t in named
        ]
        self.t = 0
        self.events: list[tuple[int, str, str]] = [(0, "INFO", about)]
        for tr in self.tracks:
            self.events += [(0, "INFO", x) for x in tr.start_lines(adapter.token_names)]
        self.grids: list[tuple[int, np.ndarray]] = []
        if frame.grid is not None:
            self.grids.append((0, frame.grid))
        self.positions: list[Any] = []
        self.labels: list[Any] = []
        if adapter.agents:
            self.positions.append(frame.positions)
            self.labels.append(frame.labels)
        self.step_events: list[tuple[int, str, str]] = []
        self.rewards: list[Any] = []
        self.values: list[dict[str, int]] = [{}]
        self.word: list[int] = []
        self.summary: EpisodeSummary | None = None
        self.end_text = ""

    def step(self, frame: Frame) -> None:
        # The hot path of a recorded env: appends only (texts and arrays are built at send).
        self.t += 1
        t, a = self.t, self.adapter
        if a.agents:
            self.positions.append(frame.positions)
            self.labels.append(frame.labels)
        ev = list(frame.events)
        for tr, token, seen in zip(self.tracks, frame.tokens, frame.tasks, strict=True):
            tr.advance(t, token, seen, ev)
        if ev:
            self.step_events.extend((t, lvl, txt) for lvl, txt in ev)
        if frame.grid is not None:
            self.grids.append((t, frame.grid))
        self.rewards.append(frame.rewards)
        self.values.append(frame.values)
        if a.plays_word:
            self.word.append(int(frame.tokens[0]))

    @property
    def total(self) -> np.ndarray:
        """The return so far, per reward stream."""
        if not self.rewards:
            return np.zeros(len(self.adapter.reward_names))
        return np.sum(np.reshape(self.rewards, (len(self.rewards), -1)), axis=0)

    def finish(self, terminated: bool, truncated: bool, outcome: str) -> None:
        a, total = self.adapter, self.total
        self.end_text = f"episode {self.k} {outcome} after {self.t} steps; return " + ", ".join(
            f"{x} {v:g}" for x, v in zip(a.reward_names, total, strict=True)
        )
        self.summary = EpisodeSummary(
            index=self.k,
            length=self.t,
            returns={n: float(v) for n, v in zip(a.reward_names, total, strict=True)},
            terminated=terminated,
            truncated=truncated,
            outcomes={tr.name: tr.outcome for tr in self.tracks},
            first_step=self.s0,
        )

    @property
    def frames(self) -> int:
        return self.t + 1


def _emit_graph(rows: Any, slots: list[Any], eps: list[_Episode], at: tuple) -> np.ndarray:
    """Adds the graph rows of one graph slot (a task, or one conjunct of it) over ``eps``,
    its slot in each; returns its state at every frame (−1: an empty conjunct slot).
    """  # noqa: D205
    ns = np.array([ep.t + 1 for ep in eps])
    first = np.cumsum(ns) - ns
    n_rows = int(ns.sum())
    graphs: list[Any] = []
    when_t, when_e = [], []
    g_row = np.empty(n_rows, np.int64)
    q_row = np.empty(n_rows, np.int64)
    for e, (ep, sl) in enumerate(zip(eps, slots, strict=True)):
        g_row[first[e] : first[e] + ns[e]] = len(graphs) + np.array(sl.gi)
        q_row[first[e] : first[e] + ns[e]] = sl.qs
        for t, g in sl.graphs:
            graphs.append(_NO_GRAPH if g is None else g)
            when_t.append(ep.s0 + t)
            when_e.append(ep.k)
    path = slots[-1].path
    m = np.array([len(g.node_ids) for g in graphs])
    o = np.cumsum(m) - m
    when = (when_t, when_e)
    positions = np.concatenate([g.positions for g in graphs])
    if slots[-1].offset:
        positions = positions + np.array([0.0, slots[-1].offset], np.float32)
    rows(path, rr.GraphNodes, "structure").add(
        when,
        m,
        node_ids=[x for g in graphs for x in g.node_ids],
        labels=[x for g in graphs for x in g.node_labels],
        positions=positions,
    )
    # Every frame: its graph's colours and radii, the current state enlarged (and orange while
    # undecided). Gathered from the graphs' tables with one index array.
    lens = m[g_row]
    ends = np.cumsum(lens)
    starts = ends - lens
    idx = np.arange(ends[-1]) - np.repeat(starts, lens) + np.repeat(o[g_row], lens)
    colours = np.concatenate([g.colours for g in graphs])[idx]
    radii = np.concatenate([g.radii for g in graphs])[idx]
    drawn = q_row >= 0
    cur = (starts + q_row)[drawn]
    undecided = ~np.concatenate([g.decided for g in graphs])[(o[g_row] + q_row)[drawn]]
    colours[cur[undecided]] = _ORANGE
    radii[cur] = _R_CURRENT
    rows(path, rr.GraphNodes, "state").add(at, lens, colors=colours, radii=radii)
    rows(path, rr.GraphEdges).add(
        when,
        [g.n_edges for g in graphs],
        edges=(
            [x for g in graphs for x in g.edges[0]],
            [x for g in graphs for x in g.edges[1]],
        ),
    )
    return q_row


def _emit(eps: list[_Episode], rows: Any, texts: _Texts, a: Adapter) -> None:
    """Adds the rows of finished episodes to ``rows(path, archetype, ...)``: every entity's
    rows of all of them at once, so that the cost per episode stays small.
    """  # noqa: D205
    ns = np.array([ep.t + 1 for ep in eps])
    n_rows = int(ns.sum())
    first = np.cumsum(ns) - ns  # row of each episode's reset frame
    of = np.repeat(np.arange(len(eps)), ns)  # episode of each row
    t_in = np.arange(n_rows) - first[of]  # the step within its episode
    s0 = np.array([ep.s0 for ep in eps])
    ks = np.array([ep.k for ep in eps])
    at = (s0[of] + t_in, ks[of])
    stepped = t_in > 0

    if a.grid_shape is not None:
        grids = [(ep.s0 + t, ep.k, g) for ep in eps for t, g in ep.grids]
        if grids:
            ts, es, imgs = zip(*grids, strict=True)
            rows("grid/map", rr.SegmentationImage).add(
                (ts, es), buffer=np.stack(imgs).reshape(len(imgs), -1)
            )

    labels = None
    if a.agents:
        n_a = len(a.agents)
        pos = np.array([p for ep in eps for p in ep.positions], np.float32).reshape(n_rows, n_a, 2)
        labels = np.array([x for ep in eps for x in ep.labels], np.int64).reshape(n_rows, n_a)
        xy = pos[..., ::-1] + 0.5
        cls = np.array(a.agent_classes, np.uint16)
        rows("grid/agents", rr.Points2D).add(
            at,
            np.full(n_rows, n_a),
            positions=xy.reshape(-1, 2),
            class_ids=np.tile(cls, n_rows),
            labels=texts.points[np.arange(n_a), labels + 1].reshape(-1).tolist(),
            radii=np.full(n_rows * n_a, 0.35, np.float32),
        )
        # Row r: each agent's points of its episode up to r, split into strips where it wrapped
        # round the torus (a jump of more than one cell). Block (r, j) holds agent j's points.
        lens = np.repeat(t_in + 1, n_a)
        ends = np.cumsum(lens)
        starts = ends - lens
        within = np.arange(ends[-1]) - np.repeat(starts, lens)
        src = np.repeat(np.repeat(first[of], n_a), lens) + within  # row of each point
        agent = np.repeat(np.tile(np.arange(n_a), n_rows), lens)
        jump = np.zeros((n_rows, n_a), bool)
        jump[1:] = np.abs(np.diff(pos, axis=0)).sum(-1) > 1
        jump[first] = False  # an episode's first cell starts its path
        bounds = [np.zeros(1, np.int64), ends]
        for r, j in zip(*np.nonzero(jump), strict=True):
            last = first[of[r]] + ns[of[r]]  # rows r..last-1 hold step r's point
            bounds.append(starts[np.arange(r, last) * n_a + j] + (r - first[of[r]]))
        offsets = np.unique(np.concatenate(bounds))
        row_of = np.repeat(np.arange(n_rows), n_a * (t_in + 1))
        rows("grid/paths", rr.LineStrips2D).add(
            at,
            np.bincount(row_of[offsets[:-1]], minlength=n_rows),
            strips=(xy[src, agent], offsets),
            class_ids=cls[agent[offsets[:-1]]],
            radii=np.full(len(offsets) - 1, 0.06, np.float32),
        )

    states: dict[str, np.ndarray] = {}
    for i, track in enumerate(eps[0].tracks):
        for s, slot in enumerate(track.slots):
            states[slot.value] = _emit_graph(rows, [ep.tracks[i].slots[s] for ep in eps], eps, at)

    n_r = len(a.reward_names)
    if stepped.any():
        rew = np.array([r for ep in eps for r in ep.rewards], np.float64).reshape(-1, n_r)
        done = np.cumsum(rew, axis=0)
        n_steps = ns - 1
        before = np.vstack([np.zeros((1, n_r)), done])[np.cumsum(n_steps) - n_steps]
        ret = done - np.repeat(before, n_steps, axis=0)  # cumulative within each episode
        at_steps = (at[0][stepped], at[1][stepped])
        for entity, data in (("reward", rew), ("return", ret)):
            rows(entity, rr.Scalars).add(
                at_steps, np.full(len(data), n_r), scalars=data.reshape(-1)
            )

    values: dict[str, np.ndarray] = {"t": t_in}
    if labels is not None:
        names = ["label"] if len(a.agents) == 1 else [f"{x}_label" for x in a.agents]
        for j, name in enumerate(names):
            values[name] = labels[:, j]
    values.update(states)
    frames = [v for ep in eps for v in ep.values]
    for key in sorted({key for v in frames for key in v}):
        values[key] = np.array([v.get(key, -1) for v in frames], np.int64)
    rows("state", rr.AnyValues).add(at, **values)
    if a.plays_word:
        words = [_word_text(ep.word[:t], a.token_names) for ep in eps for t in range(ep.t + 1)]
        rows("word", rr.TextDocument).add(at, text=words)

    # Events ordered by step: the episode's start lines, the labels read, the env's and the
    # tasks' events, the end line.
    ev_t, ev_key, ev_level, ev_text = [], [], [], []
    for ep in eps:
        for key, lines in ((0, ep.events), (2, ep.step_events), (3, [(ep.t, "INFO", ep.end_text)])):
            for t, lvl, txt in lines:
                ev_t.append(ep.s0 + t)
                ev_key.append(key)
                ev_level.append(lvl)
                ev_text.append(txt)
    if labels is not None:
        r, j = np.nonzero((labels >= 0) & stepped[:, None])
        ev_t += at[0][r].tolist()
        ev_key += [1] * len(r)
        ev_level += ["INFO"] * len(r)
        ev_text += texts.reads[j, labels[r, j]].tolist()
    order = np.lexsort((np.array(ev_key), np.array(ev_t)))
    ev_e = np.searchsorted(s0, np.array(ev_t), side="right") - 1  # episodes are contiguous
    rows("events", rr.TextLog).add(
        (np.array(ev_t)[order], ks[ev_e[order]]),
        text=[ev_text[x] for x in order],
        level=[ev_level[x] for x in order],
    )

    summary = (ks,)
    totals = np.array([ep.total for ep in eps], np.float64).reshape(-1)
    rows("summary/return", rr.Scalars, timelines=("episode",)).add(
        summary, np.full(len(eps), n_r), scalars=totals
    )
    rows("summary/length", rr.Scalars, timelines=("episode",)).add(
        summary, scalars=(ns - 1).astype(np.float64)
    )
    rows("summary/events", rr.TextLog, timelines=("episode",)).add(
        summary, text=[ep.end_text for ep in eps]
    )


def _temp_beside(path: Path) -> Path:
    """Checks that ``path`` can be written and creates the hidden file written until close.

    Raises:
        IsADirectoryError: ``path`` is a directory.
        FileNotFoundError: its directory does not exist.
        NotADirectoryError: its "directory" is a file.
        OSError: the directory cannot be written (``PermissionError`` for access rights).
    """
    if path.is_dir():
        raise IsADirectoryError(
            f"path: {path} is a directory; give a file name such as {path / 'episodes.rrd'}"
        )
    parent = path.absolute().parent
    if not parent.exists():
        raise FileNotFoundError(
            f"path: the directory {parent} of {path.name} does not exist; create it first"
        )
    if not parent.is_dir():
        raise NotADirectoryError(f"path: {parent} is not a directory")
    tmp = parent / f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.part"
    try:
        with open(tmp, "xb"):
            pass
    except OSError as e:
        raise OSError(e.errno, f"path: cannot write the recording {path} ({e.strerror})") from None
    return tmp


def blueprint(adapter: Adapter) -> rrb.Blueprint:
    """The default layout: map (or the word played) | task graphs, reward and return, events;
    a summary tab; the time panel on ``step``.
    """  # noqa: D205
    graphs = [
        rrb.GraphView(origin=p, name=n)
        for p, n in zip(task_paths(adapter), adapter.task_names, strict=True)
    ]
    series = rrb.TimeSeriesView(origin="/", contents=["/reward", "/return"], name="reward, return")
    events = rrb.TextLogView(origin="/events", name="events")
    if adapter.grid_shape is not None:
        left = rrb.Spatial2DView(origin="/grid", name="map")
    else:
        left = rrb.TextDocumentView(origin="/word", name="word played")
    right = rrb.Vertical(
        rrb.Horizontal(*graphs) if len(graphs) <= 3 else rrb.Grid(*graphs),
        series,
        events,
        row_shares=[3, 2, 2],
    )
    summary = rrb.Vertical(
        rrb.TimeSeriesView(origin="/summary", name="return and length per episode"),
        rrb.TextLogView(origin="/summary/events", name="episodes"),
        name="summary",
    )
    return rrb.Blueprint(
        rrb.Tabs(rrb.Horizontal(left, right, name="episodes"), summary),
        rrb.TimePanel(timeline="step", fps=4),
        collapse_panels=False,
    )


class Recording:
    """Episodes of one env written to an ``.rrd`` file (or to a rerun stream you give).

    The file appears at ``path`` only when :meth:`close` is called (until then it is written to
    a hidden ``.{name}.*.part`` file beside it): a failed or aborted recording leaves nothing
    behind, and an existing file at ``path`` is replaced only by a complete recording.

    Args:
        path: The ``.rrd`` file to write (its directory must exist). Not with ``stream``.
        adapter: How the env is drawn (:func:`rad_envs.rerun.adapter_for`).
        stream: Instead of a file, an existing ``rr.RecordingStream`` (a viewer, a memory
            recording, ...); :meth:`close` then only flushes it.
        application_id: The rerun application id of a new stream.
        recording_id: Its recording id (default: a random one).
        max_episodes: Record at most this many episodes (later ones are ignored).
        every: Record one episode in ``every`` (episodes 0, every, 2 every, ...; the others
            cost the wrapper's bookkeeping only). Episode indices count every episode.
        flush_steps: Send finished episodes to rerun once this many frames are buffered (and
            on :meth:`flush` / :meth:`close`); more means fewer, larger chunks.
        description: Extra text for the recording's ``about`` document (policy, seed, ...).

    Raises:
        ValueError: Neither or both of ``path`` and ``stream``; bad counts.
        FileNotFoundError, NotADirectoryError, IsADirectoryError, OSError: ``path`` cannot be
            written; nothing is created.
    """

    def __init__(
        self,
        path: str | os.PathLike | None,
        adapter: Adapter,
        *,
        stream: rr.RecordingStream | None = None,
        application_id: str = "rad_envs",
        recording_id: str | None = None,
        max_episodes: int | None = None,
        every: int = 1,
        flush_steps: int = 4096,
        description: str = "",
    ) -> None:
        if (path is None) == (stream is None):
            raise ValueError("path, stream: give exactly one of a file path and a rerun stream")
        counts = (
            ("max_episodes", max_episodes, 0),
            ("every", every, 1),
            ("flush_steps", flush_steps, 0),
        )
        for name, value, low in counts:
            if value is None and name == "max_episodes":
                continue
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
                raise ValueError(f"{name}: expected an int >= {low}, got {value!r}")
        self.every = int(every)
        self._seen = 0
        self.adapter = adapter
        self.path = None if path is None else Path(path)
        self.max_episodes = max_episodes
        self.flush_steps = int(flush_steps)
        self._texts = _Texts(adapter)
        self._graphs = _Graphs(adapter.token_names)
        self.summaries: list[EpisodeSummary] = []
        self._episode: _Episode | None = None
        self._pending: list[_Episode] = []
        self._pending_frames = 0
        self._rows: dict[tuple, _Rows] = {}
        self._closed = False
        self._started = 0
        self._frames = 0
        self._tmp: Path | None = None
        bp = blueprint(adapter)
        if stream is None:
            self._tmp = _temp_beside(self.path)
            rec = rr.RecordingStream(application_id, recording_id=recording_id)
            try:
                rec.save(self._tmp, default_blueprint=bp)
            except Exception as e:
                self._tmp.unlink(missing_ok=True)
                raise OSError(f"path: rerun cannot write {self.path}: {e}") from e
            self._own = True
        else:
            rec, self._own = stream, False
            rec.send_blueprint(bp, make_active=False, make_default=True)
        self.stream = rec
        self._log_static(description)

    def _log_static(self, description: str) -> None:
        a, rec = self.adapter, self.stream
        about = f"# {a.env_name}\n\nRecorded by rad_envs.rerun.\n\n{description}".strip()
        rec.log("about", rr.TextDocument(about, media_type="text/markdown"), static=True)
        if a.classes:
            rec.log("/", rr.AnnotationContext(a.classes), static=True)
        if a.grid_shape is not None:
            h, w = a.grid_shape
            fmt = rr.components.ImageFormat(width=w, height=h, channel_datatype="U8")
            rec.log("grid/map", rr.SegmentationImage.from_fields(format=fmt), static=True)
        for path in graph_paths(a):
            rec.log(path, rr.GraphEdges.from_fields(graph_type="directed"), static=True)
        if len(a.reward_names) > 1:  # one series is named by its entity
            for entity in ("reward", "return", "summary/return"):
                names = [f"{entity.split('/')[-1]} {x}" for x in a.reward_names]
                rec.log(entity, rr.SeriesLines(names=names), static=True)

    def _rows_of(self, path: str, archetype: Any, part: str = "", timelines=("step", "episode")):
        key = (path, archetype, part)
        if key not in self._rows:
            self._rows[key] = _Rows(path, archetype, timelines)
        return self._rows[key]

    # -- episodes ----------------------------------------------------------------------------

    @property
    def recording(self) -> bool:
        """Whether an episode is being recorded now."""
        return self._episode is not None

    @property
    def n_episodes(self) -> int:
        """Episodes recorded so far (the one being recorded included)."""
        return self._started

    def begin(self, frame: Frame | Callable[[], Frame], note: str = "") -> bool:
        """Starts the next episode with the frame of its reset (or a function making it, called
        only if the episode is recorded); an episode still open is ended first.

        Returns False (and records nothing) for episodes left out by ``every`` and once
        ``max_episodes`` are recorded.
        """  # noqa: D205
        if self._closed:
            raise RuntimeError("recording: already closed")
        if self._episode is not None:
            self.end(False, False, outcome="cut short by a reset")
        k = self._seen
        self._seen += 1
        if k % self.every or (self.max_episodes is not None and self._started >= self.max_episodes):
            return False
        if callable(frame):
            frame = frame()
        about = f"episode {k}: start" + (f" ({note})" if note else "")
        self._episode = _Episode(k, self._frames, self.adapter, self._graphs, frame, about)
        self._started += 1
        return True

    def step(self, frame: Frame, terminated: bool = False, truncated: bool = False) -> None:
        """Buffers one step of the open episode; ends it when ``terminated or truncated``."""
        if self._episode is None:
            return
        self._episode.step(frame)
        if terminated or truncated:
            self.end(bool(terminated), bool(truncated))

    def end(self, terminated: bool, truncated: bool, outcome: str | None = None) -> None:
        """Ends the open episode (nothing happens without one); sends the finished episodes
        once ``flush_steps`` frames are waiting.
        """  # noqa: D205
        ep = self._episode
        if ep is None:
            return
        self._episode = None
        if outcome is None:
            outcome = "terminated" if terminated else ("truncated" if truncated else "stopped")
        ep.finish(terminated, truncated, outcome)
        self.summaries.append(ep.summary)
        self._frames += ep.frames
        self._pending.append(ep)
        self._pending_frames += ep.frames
        if self._pending_frames >= self.flush_steps:
            self.flush()

    def flush(self) -> None:
        """Sends every finished episode to rerun (the open one stays buffered)."""
        if self._pending:
            _emit(self._pending, self._rows_of, self._texts, self.adapter)
        for rows in self._rows.values():
            rows.send(self.stream)
        self._pending.clear()
        self._pending_frames = 0

    # -- the file ------------------------------------------------------------------------------

    def close(self) -> None:
        """Ends an open episode (as stopped), sends everything and completes the file.

        Idempotent. The ``.rrd`` file appears at ``path`` now.
        """
        if self._closed:
            return
        self.end(False, False, outcome="stopped (recording closed)")
        self.flush()
        self.stream.flush()
        self._closed = True
        if self._own:
            self.stream.disconnect()
            os.replace(self._tmp, self.path)

    def abort(self) -> None:
        """Drops the recording: the partial file is removed and nothing appears at ``path``."""
        if self._closed:
            return
        self._closed = True
        self._episode = None
        self._pending.clear()
        if self._own:
            self.stream.disconnect()
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, kind, value, tb) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()
