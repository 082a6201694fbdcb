"""LetterWorld (``RadLetter-v0``): the LTL2Action / cDFA grid world with a DFA task.

:class:`LetterEnv` is the single Gymnasium env; :class:`~rad_envs.envs.LetterVectorEnv` steps
``N`` of them in one Rust call. Both are faces of :class:`rad_envs.engines.LetterEngine`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rad_envs import CDFA, DFA
from rad_envs.engines.letter import ACTIONS, LetterEngine
from rad_envs.envs._adapter import EngineEnv


class LetterEnv(EngineEnv):
    """LetterWorld with a DFA task: the cDFA paper's ``Letter-7x7-v3`` (LTL2Action's grid).

    ## Description
    A 7×7 torus holds the letters a–l, each on two cells. The agent starts every episode at
    the top-left cell (0, 0), which holds no letter; walking off an edge brings it back on the
    opposite one. Every map is drawn so that each cell can be reached from the start by a path
    that crosses no letter (LTL2Action's validity check), and the map is kept for every episode
    of a seed (``fixed_map=True``, as in the paper) or redrawn at every reset
    (``fixed_map=False``). A task DFA over the letters is drawn at each reset (RAD by default);
    after every move the letter under the agent, if any, progresses it (canonical form).

    This is the LTL2Action / cDFA LetterWorld, not dfa-gym's ``TokenEnv`` (agent at a random
    start, agent-at-origin view, five actions) nor the older token-env.

    ## Action Space
    ``Discrete(4)`` (LTL2Action's order):

    | Num | Name  | Action        |
    |-----|-------|---------------|
    | 0   | up    | row − 1       |
    | 1   | down  | row + 1       |
    | 2   | left  | column − 1    |
    | 3   | right | column + 1    |

    ## Observation
    A ``Dict``:

    - ``"grid"``: ``uint8 [C, G, G]`` one-hot, channel-first (ready for ``torch.nn.Conv2d``),
      ``C = n_letters + 1``: channel ``l`` marks the cells of letter ``l`` (a = 0), the last
      channel the agent. The view is agent-centred: the agent is always at the centre
      ``(G // 2, G // 2)`` and view cell ``(i, j)`` shows world cell
      ``((row + i − G//2) mod G, (col + j − G//2) mod G)``.
    - ``"task"``: the current task as its canonical DFA padded to ``max_states``
      (:func:`rad_envs.spaces.task_space`): ``transitions uint8 [S, n_letters]``,
      ``accepting bool [S]``, ``n_states int64 []``. With a compositional sampler the task is a
      conjunction padded as :class:`rad_envs.CDFABatch` pads it
      (:func:`rad_envs.spaces.conjunction_space`): ``transitions uint8 [C, S, n_letters]``,
      ``accepting bool [C, S]``, ``n_states int64 [C]``, ``n_conjuncts int64 []``.

    ## Rewards
    +1 when the task becomes accepting, −1 when it becomes rejecting (no accepted word
    remains), 0 otherwise; only a change of the task can be rewarded. A conjunction accepts
    when every conjunct does and rejects when a conjunct or their product has an empty
    language (:meth:`rad_envs.CDFA.reward`).

    ## Termination
    ``terminated`` when the task becomes accepting or rejecting. ``truncated`` on step
    ``max_episode_steps``, also if the task ended on that step: 75 for ``RadLetter-v0``
    (``gym.make(..., max_episode_steps=200)`` and ``gym.make_vec(..., max_episode_steps=200)``
    change it). LTL2Action ends after ``timeout + 1 = 76`` steps (``time > timeout``); we read
    75 as Gymnasium does, so an episode has at most 75 steps (pass 76 for the original count).
    As with Gymnasium's own envs, the class itself has no time limit unless given one:
    ``gym.make`` adds a ``TimeLimit`` wrapper.

    ## Info
    ``label`` (the letter under the agent after the move, −1 for none), ``task_changed`` and
    ``success`` (the episode ended with the task accepted) on every step and at reset.

    ## Seeding
    ``reset(seed=s)`` seeds the env from ``rad_envs`` stream ``env_index`` of ``s`` (see
    :class:`~rad_envs.engines.Engine`); with ``env_index=i`` this env replays env ``i`` of a
    vector env reset with the same seed. The fixed map depends on ``s`` alone. The first reset
    without a seed draws one from the operating system's entropy.

    ## Arguments
    ``grid_size`` (odd, 7), ``n_letters`` (12), ``repeats`` (2), ``fixed_map`` (True),
    ``max_episode_steps`` (None), ``sampler`` (see :func:`resolve_sampler`; RAD; a
    :class:`~rad_envs.CompositionalSampler` for conjunction tasks), ``max_states`` (the task
    capacity; default: the sampler's largest DFA, 10 for RAD), ``max_conjuncts`` (the conjunct
    capacity of conjunction tasks; default: the sampler's largest draw), ``render_mode``
    (``"rgb_array"`` or ``"ansi"``), ``env_index`` (0).

    ## Registered ids
    ``RadLetter-v0``: the defaults above (``gym.make`` and ``gym.make_vec``).
    """

    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}
    action_names = ACTIONS

    def __init__(
        self,
        *,
        grid_size: int = 7,
        n_letters: int = 12,
        repeats: int = 2,
        fixed_map: bool = True,
        max_episode_steps: int | None = None,
        sampler: Any = None,
        max_states: int | None = None,
        max_conjuncts: int | None = None,
        render_mode: str | None = None,
        env_index: int = 0,
    ) -> None:
        engine = LetterEngine(
            1,
            grid_size=grid_size,
            n_letters=n_letters,
            repeats=repeats,
            fixed_map=fixed_map,
            max_episode_steps=max_episode_steps,
            sampler=sampler,
            max_states=max_states,
            max_conjuncts=max_conjuncts,
            first_index=env_index,
        )
        super().__init__(engine, render_mode)

    def letter_map(self) -> np.ndarray:
        """The current map: ``int8 [G, G]``, the letter on each cell or −1."""
        return self.engine.cells()[0]

    @property
    def agent_pos(self) -> tuple[int, int]:
        """The agent's cell ``(row, col)`` in world coordinates."""
        r, c = self.engine.agents()[0]
        return int(r), int(c)

    @property
    def task(self) -> DFA | CDFA:
        """The current task (a :class:`~rad_envs.CDFA` for conjunction tasks)."""
        return self.engine.task(0)

    def render(self) -> np.ndarray | str | None:
        """The world map (``rgb_array``: an image, ``ansi``: text), or None without a mode."""
        if self.render_mode == "rgb_array":
            return self.engine.render_rgb(0)
        if self.render_mode == "ansi":
            return self.engine.render_ansi(0)
        return None
