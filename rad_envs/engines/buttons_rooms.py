"""Buttons-and-rooms' engine (ACC-MARL): multi-agent DFA-task grid worlds, batched in Rust.

:class:`ButtonsRoomsEngine` is the numpy face of ``rad_envs._core.ButtonsVec``: ``N`` copies of
a world stepped in one call. The PettingZoo env (:mod:`rad_envs.pettingzoo.buttons_rooms`), the
torchrl env (:mod:`rad_envs.torchrl.buttons_rooms`), the single-agent Gymnasium ``RadToken-v0``
(:mod:`rad_envs.envs.token`) and the rerun recorder are adapters over it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from rad_envs import _core
from rad_envs._checks import integer, real
from rad_envs._core import CDFA, DFA
from rad_envs.compositional import CompositionalSampler
from rad_envs.engines._engine import Engine, arguments
from rad_envs.samplers import Sampler
from rad_envs.spaces import conjunction_space, task_space

#: The built-in layouts: the four of ACC-MARL, then every other layout of dfa-gym.
LAYOUTS: tuple[str, ...] = tuple(_core.layout_names())

#: Action names in index order (dfa-gym's ``Action``).
ACTIONS: tuple[str, ...] = ("down", "right", "up", "left", "noop")

#: Paper names (ACC-MARL ``table.py``) of the four ACC-MARL layouts.
PAPER_NAMES: dict[str, str] = {
    "Buttons-2": "2buttons_2agents",
    "Rooms-2": "2rooms_2agents",
    "Buttons-4": "4buttons_4agents",
    "Rooms-4": "4rooms_4agents",
}


def layout_text(name: str) -> str:
    """The verbatim text of a built-in layout (see :data:`LAYOUTS`)."""
    return _core.layout_text(name)


def parse_layout(layout: str) -> dict[str, Any]:
    """Parses a layout (a name of :data:`LAYOUTS` or bracket-cell text) into its parts.

    Returns a dict with ``height``, ``width``, ``n_agents``, ``agents`` (``int64 [A, 2]`` start
    cells), ``n_tokens``, ``token_repeat``, ``tokens`` (per token id, ``int64 [n, 2]``),
    ``n_buttons``, ``button_repeat``, ``buttons`` and ``doors`` (per button id), ``walls``
    (``bool [H, W]``, doors included) and ``n_walls``.

    Raises:
        ValueError: for a malformed layout, naming the row and column (0-based).

    Examples:
        >>> info = parse_layout("2buttons_2agents")
        >>> info["height"], info["width"], info["n_agents"], info["n_buttons"]
        (9, 9, 2, 2)
    """
    if not isinstance(layout, str):
        raise TypeError(f"layout: expected a str, got {type(layout).__name__}")
    return _core.parse_layout(layout)


class ButtonsRoomsEngine(Engine):
    """``num_envs`` batched copies of a buttons-and-rooms world, in Rust, with a numpy API.

    ## Description
    Grid worlds of dfa-gym's ``TokenEnv`` as used by ACC-MARL: agents, numbered tokens (the
    propositions of the tasks), walls, buttons and doors (``[#,a]`` is a door open while some
    agent stands on a cell of button ``a``, door cells included, so an agent in an open door
    holds it open). Every agent has a DFA task, progressed by the token under it after each
    move. The map is a named layout (:data:`LAYOUTS`), a user layout string, or a random map per
    episode (``layout=None``: ``n_agents``, ``grid_shape``, ``n_tokens`` × ``n_token_repeat``;
    ``fixed_map_seed`` keeps one map). With a layout, those four come from the layout.

    Movement (exactly dfa-gym's order): all agents move at once on a torus (also in layouts);
    a move into a wall, or a door closed *before* this step, is cancelled; agents that would
    share a cell are sent back, repeatedly until no cell is shared; swapping pairs are sent
    back; then the doors are recomputed.

    ## Action Space
    ``Discrete(5)`` per agent:

    | Num | Name  | Action        |
    |-----|-------|---------------|
    | 0   | down  | row + 1       |
    | 1   | right | column + 1    |
    | 2   | up    | row − 1       |
    | 3   | left  | column − 1    |
    | 4   | noop  | stay          |

    ## Observation
    Per agent, a ``Dict``: ``grid`` ``uint8 [C, H, W]`` 0/1 planes, egocentric (the agent at
    ``(0, 0)``, the torus shifted): self; walls and blocking walls (layouts); one plane per token
    id; the other agents in increasing index; per button its cells, its pressable cells, its
    doors. ``task``: every agent's DFA, own first, then the others in increasing index, as
    canonical padded arrays ``transitions uint8 [A, S, K]``, ``accepting bool [A, S]``,
    ``n_states int64 [A]`` (:func:`rad_envs.spaces.task_space`). Batched arrays add ``[N, A]``
    in front. dfa-gym's phantom tokens (padding drawn at ``(H−1, W−1)``) appear only with
    ``phantom_padding=True``.

    ## Tasks
    By default ACC-MARL's assignment: a uniform number ``0..A−1`` of agents (chosen uniformly) get
    the trivially accepting task, the others RAD DFAs of up to 5 states (uniform size, stutter
    0.9) over the map's tokens. Or any ``sampler`` (``trivial_tasks`` says whether to mix in
    trivial tasks), or ``tasks``: one fixed DFA per agent.

    A :class:`~rad_envs.CompositionalSampler` makes every agent's task a conjunction of DFAs
    (:class:`~rad_envs.CDFA`; a trivial task is the empty conjunction). The task observation is
    then every agent's conjunction padded as :class:`~rad_envs.CDFABatch` pads it, own first:
    ``transitions uint8 [A, C, S, K]``, ``accepting bool [A, C, S]``, ``n_states int64 [A, C]``
    and ``n_conjuncts int64 [A]`` (:func:`rad_envs.spaces.conjunction_space`), ``C`` being
    ``max_conjuncts`` (default: the sampler's largest draw). An agent's task is accepted when
    every conjunct accepts and rejected when a conjunct's or the product's language is empty
    (``CDFA.reward``); the team rule below is unchanged.

    ## Rewards
    When the episode ends every agent gets the team reward ``min_j R(task_j)``: 1 if every task
    is accepted, else 0 (``binary_reward=False``: −1 if some task is rejected). With ``gamma``,
    ACC-MARL's potential-based shaping ``gamma R(new) − R(old)`` is added for an agent in the
    step its task finishes; finished agents get no shaping afterwards (dfa-gym charges them
    ``gamma − 1`` per step).

    ## Termination
    An agent terminates when its task is accepted or rejected (its DFA has one state);
    ``finished="act"`` (default) lets finished agents keep acting until the episode ends (they
    can still press buttons and hold doors, as ACC-MARL's helper agents do), ``"stop"`` freezes
    them in place. The episode ends when every agent has terminated, or is truncated after
    ``max_episode_steps`` (100) steps.

    ## Outputs
    Flat dicts (:meth:`layout`): the observation ``grid``, ``transitions``, ``accepting``,
    ``n_states`` (``[N, A, ...]``); per agent ``reward``, ``terminated``, ``truncated``,
    ``label`` (the token under the agent), ``task_changed``, ``episode_return`` (``[N, A]``);
    per copy ``env_terminated``, ``env_truncated``, ``stepped``, ``success`` (every task
    accepted), ``episode_length`` (``[N]``); ``final_*`` for same-step autoreset. A copy's
    episode ends with ``env_terminated`` or ``env_truncated``; autoreset modes act on copies.

    dfa-gym's ``collision_reward`` option is not offered: its authors mark that path unfinished
    (colliding agents die and keep overlapping cells); collisions here always just block.

    ## Registered ids
    Gymnasium ``RadToken-v0`` (single agent, random maps); PettingZoo ``rad/ButtonsRooms-v0``
    and the paper names ``rad/Buttons2-v0``, ``rad/Rooms2-v0``, ``rad/Buttons4-v0``,
    ``rad/Rooms4-v0`` (after ``import rad_envs.pettingzoo``).

    Seeding follows :class:`~rad_envs.engines.Engine`: copy ``i`` draws from stream
    ``first_index + i`` of the seed (``reset(seed=s)``), and keeps drawing from it in later
    episodes, so rollouts do not depend on ``num_envs``.

    Thread safety: not safe to share between threads (see :class:`~rad_envs.engines.Engine`).
    """

    def __init__(
        self,
        num_envs: int = 1,
        layout: str | None = "2buttons_2agents",
        *,
        n_agents: int = 3,
        grid_shape: tuple[int, int] = (7, 7),
        n_tokens: int = 10,
        n_token_repeat: int = 2,
        fixed_map_seed: int | None = None,
        max_episode_steps: int | None = 100,
        sampler: Any = None,
        tasks: Sequence[DFA] | None = None,
        trivial_tasks: bool = True,
        max_states: int | None = None,
        binary_reward: bool = True,
        gamma: float | None = None,
        finished: str = "act",
        phantom_padding: bool = False,
        wall_channels: bool | None = None,
        max_conjuncts: int | None = None,
        first_index: int = 0,
    ) -> None:
        """Builds the engine; every argument is described in the class docstring."""
        init = arguments(locals())
        for name, value in (
            ("num_envs", num_envs),
            ("n_agents", n_agents),
            ("n_tokens", n_tokens),
            ("n_token_repeat", n_token_repeat),
        ):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
                raise ValueError(f"{name}: expected a non-negative int, got {value!r}")
        if layout is not None and not isinstance(layout, str):
            raise TypeError(f"layout: expected a layout name or text, got {type(layout).__name__}")
        if sampler is not None and not isinstance(sampler, Sampler | CompositionalSampler):
            raise TypeError(
                "sampler: expected a rad_envs Sampler or CompositionalSampler, got "
                f"{type(sampler).__name__}"
            )
        if isinstance(layout, str) and layout in PAPER_NAMES:
            layout = PAPER_NAMES[layout]
        gshape = tuple(grid_shape)
        if len(gshape) != 2 or any(not isinstance(x, int | np.integer) or x < 1 for x in gshape):
            raise ValueError(f"grid_shape: expected (height, width) >= 1, got {grid_shape!r}")
        if fixed_map_seed is not None:
            if layout is not None:
                raise ValueError("fixed_map_seed: only for random maps (layout=None)")
            if (
                isinstance(fixed_map_seed, bool)
                or not isinstance(fixed_map_seed, int | np.integer)
                or fixed_map_seed < 0
            ):
                raise ValueError(
                    f"fixed_map_seed: expected a non-negative int, got {fixed_map_seed!r}"
                )
        super().__init__(
            init=init,
            core=_core.ButtonsVec(
                int(num_envs),
                layout,
                n_agents=int(n_agents),
                grid_shape=(int(gshape[0]), int(gshape[1])),
                n_tokens=int(n_tokens),
                n_token_repeat=int(n_token_repeat),
                fixed_map_seed=None if fixed_map_seed is None else int(fixed_map_seed),
                max_episode_steps=None
                if max_episode_steps is None
                else integer("max_episode_steps", max_episode_steps),
                sampler=None if sampler is None else sampler.native,
                tasks=None if tasks is None else list(tasks),
                trivial_tasks=bool(trivial_tasks),
                max_states=None if max_states is None else integer("max_states", max_states, 0),
                binary_reward=bool(binary_reward),
                gamma=None if gamma is None else real("gamma", gamma),
                finished=finished,
                phantom_padding=bool(phantom_padding),
                wall_channels=wall_channels,
                max_conjuncts=None
                if max_conjuncts is None
                else integer("max_conjuncts", max_conjuncts),
                first_index=integer("first_index", first_index),
            ),
        )
        self.layout_name: str | None = layout

    # -- properties ---------------------------------------------------------------------------

    @property
    def n_agents(self) -> int:
        """Agents per copy ``A``."""
        return self._core.n_agents

    @property
    def n_channels(self) -> int:
        """Grid planes per agent."""
        return self._core.n_channels

    @property
    def channels(self) -> dict[str, int | None]:
        """Plane offsets: ``walls`` (or None; the blocking plane follows), ``tokens``,
        ``others``, ``buttons``, ``total``.
        """  # noqa: D205
        return self._core.channels

    @property
    def grid_shape(self) -> tuple[int, int]:
        """``(H, W)``."""
        return self._core.grid_shape

    @property
    def n_tokens(self) -> int:
        """Number of token ids (the task alphabet)."""
        return self._core.n_tokens

    @property
    def n_buttons(self) -> int:
        """Number of buttons."""
        return self._core.n_buttons

    @property
    def max_states(self) -> int:
        """State capacity ``S`` of the task arrays."""
        return self._core.max_states

    @property
    def max_conjuncts(self) -> int | None:
        """Conjunct capacity ``C`` of conjunction tasks (None: single-DFA tasks)."""
        return self._core.max_conjuncts

    @property
    def max_episode_steps(self) -> int | None:
        """The time limit (None: none)."""
        return self._core.max_episode_steps

    @property
    def finished(self) -> str:
        """``"act"`` or ``"stop"``: what finished agents do."""
        return self._core.finished

    @property
    def random_map(self) -> bool:
        """Whether maps are drawn afresh every episode."""
        return self._core.random_map

    @property
    def first_index(self) -> int:
        """The stream index of copy 0."""
        return self._core.first_index

    @property
    def observation_space(self) -> spaces.Dict:
        """One agent's observation: ``grid`` and every agent's ``task``, own first."""
        h, w = self.grid_shape
        lead = (self.n_agents,)
        c = self.max_conjuncts
        return spaces.Dict(
            {
                "grid": spaces.Box(0, 1, (self.n_channels, h, w), dtype=np.uint8),
                "task": task_space(self.max_states, self.n_tokens, lead)
                if c is None
                else conjunction_space(c, self.max_states, self.n_tokens, lead),
            }
        )

    @property
    def action_space(self) -> spaces.Discrete:
        """One agent's actions (:data:`ACTIONS`)."""
        return spaces.Discrete(len(ACTIONS))

    @staticmethod
    def observation(out: dict[str, np.ndarray], prefix: str = "") -> dict[str, Any]:
        """The nested observation (``grid``, ``task``; ``[N, A, ...]``) in a flat output dict."""
        keys = ("transitions", "accepting", "n_states", "n_conjuncts")
        return {
            "grid": out[prefix + "grid"],
            "task": {k: out[prefix + k] for k in keys if prefix + k in out},
        }

    # -- inspection and rendering -------------------------------------------------------------

    def ended(self) -> np.ndarray:
        """``bool [N]``: whether each copy's last step ended its episode (not reset since)."""
        return self._core.ended()

    def state(self, i: int = 0) -> dict[str, Any]:
        """Copy ``i``'s state: ``positions int64 [A, 2]``, ``pressed bool [B]``, ``finished bool
        [A]``, ``time``, ``ended``, ``blocking bool [H, W]`` and ``tokens`` (cells per id).
        """  # noqa: D205
        return self._core.state(i)

    def task(self, i: int, agent: int) -> DFA | CDFA:
        """The current task of ``agent`` in copy ``i`` (a CDFA for conjunction tasks)."""
        return self._core.task(integer("i", i, 0), integer("agent", agent, 0))

    def static_layout(self) -> dict[str, Any]:
        """The static map as :func:`parse_layout` returns it (random maps: no walls, no tokens)."""
        return self._core.layout()

    def render_ansi(self, i: int = 0) -> str:
        """Copy ``i`` as text: one ``[...]`` cell per position in the layout grammar, with open
        doors written ``_a`` instead of ``#,a``, then one line per agent's task.
        """  # noqa: D205
        return _ansi(self, i)

    def render_rgb(self, i: int = 0, cell: int = 16) -> np.ndarray:
        """Copy ``i`` as an ``uint8 [H*cell, W*cell, 3]`` image."""
        return _rgb(self, i, cell)

    def __repr__(self) -> str:
        return (
            f"ButtonsRoomsEngine(num_envs={self.num_envs}, layout={self.layout_name!r}, "
            f"n_agents={self.n_agents})"
        )


def agent_letter(i: int) -> str:
    """``A``, ``B``, … for agents 0..25, then ``A26``, ``A27``, … (random maps may have more)."""
    return chr(ord("A") + i) if i < 26 else f"A{i}"


def _cells(env: ButtonsRoomsEngine, i: int) -> list[list[list[str]]]:
    st = env.state(i)
    lay = env.static_layout()
    h, w = env.grid_shape
    cells: list[list[list[str]]] = [[[] for _ in range(w)] for _ in range(h)]
    door_of = {}
    for b, doors in enumerate(lay["doors"]):
        for r, c in doors.tolist():
            door_of[(r, c)] = b
    for r, c in zip(*np.nonzero(lay["walls"]), strict=True):
        b = door_of.get((int(r), int(c)))
        if b is None:
            cells[r][c].append("#")
        else:
            letter = chr(ord("a") + b)
            cells[r][c].append(f"#,{letter}" if st["blocking"][r, c] else f"_{letter}")
    for b, buttons in enumerate(lay["buttons"]):
        for r, c in buttons.tolist():
            if (r, c) not in door_of:
                cells[r][c].append(chr(ord("a") + b))
    for k, toks in enumerate(st["tokens"]):
        for r, c in toks.tolist():
            cells[r][c].append(str(k))
    for j, (r, c) in enumerate(st["positions"].tolist()):
        cells[r][c].insert(0, agent_letter(j))
    return cells


def _ansi(env: ButtonsRoomsEngine, i: int) -> str:
    cells = _cells(env, i)
    texts = [[",".join(c) for c in row] for row in cells]
    width = max(3, *(len(t) for row in texts for t in row))
    lines = ["".join(f"[{t:^{width}}]" for t in row) for row in texts]
    st = env.state(i)
    limit = "" if env.max_episode_steps is None else f"/{env.max_episode_steps}"
    lines.append(f"t = {st['time']}{limit}")
    for j, done in enumerate(st["finished"]):
        d = env.task(i, j)
        accepted = d.accepts([]) if done else False
        status = "accepted" if accepted else "rejected" if done else ""
        size = f"{d.n_states} states" if isinstance(d, DFA) else f"{d.n_conjuncts} conjuncts"
        lines.append(f"{agent_letter(j)}: task of {size} {status}".rstrip())
    return "\n".join(lines) + "\n"


_TOKEN_COLOURS = np.array(
    [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
        [188, 189, 34],
        [23, 190, 207],
    ],
    np.uint8,
)


def _rgb(env: ButtonsRoomsEngine, i: int, cell: int) -> np.ndarray:
    st = env.state(i)
    lay = env.static_layout()
    h, w = env.grid_shape
    img = np.full((h * cell, w * cell, 3), 255, np.uint8)
    q = max(1, cell // 4)

    def fill(r: int, c: int, colour: Any, inset: int = 0) -> None:
        img[
            r * cell + inset : (r + 1) * cell - inset, c * cell + inset : (c + 1) * cell - inset
        ] = colour

    door_cells = {(r, c) for doors in lay["doors"] for r, c in doors.tolist()}
    for r, c in zip(*np.nonzero(lay["walls"]), strict=True):
        if (int(r), int(c)) in door_cells:
            fill(r, c, (139, 90, 43) if st["blocking"][r, c] else (222, 196, 160))
        else:
            fill(r, c, (64, 64, 64))
    for b, buttons in enumerate(lay["buttons"]):
        colour = _TOKEN_COLOURS[(b + 5) % len(_TOKEN_COLOURS)]
        for r, c in buttons.tolist():
            if (r, c) not in door_cells:
                fill(r, c, colour, inset=q)
            else:
                fill(r, c, colour, inset=cell // 2 - 1)
    for k, toks in enumerate(st["tokens"]):
        for r, c in toks.tolist():
            fill(r, c, _TOKEN_COLOURS[k % len(_TOKEN_COLOURS)], inset=q)
    for r, c in st["positions"].tolist():
        fill(r, c, (0, 0, 0), inset=max(1, cell // 6))
        fill(r, c, (250, 250, 60), inset=max(2, cell // 3))
    return img
