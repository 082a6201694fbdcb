"""The automata bisimulation game (paper §3.2) as Gymnasium environments: ``RadBisim-v0``.

:class:`BisimEnv` is one game, :class:`BisimVectorEnv` ``N`` games stepped in one Rust call
(a native Gymnasium ``VectorEnv``). Both wrap ``rad_envs._core.BisimVec``; the native torchrl env
is :class:`rad_envs.torchrl.bisim.BisimTorchEnv`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from rad_envs import _core
from rad_envs._core import DFA
from rad_envs.samplers import Sampler
from rad_envs.spaces import task_space

DEFAULT_MAX_EPISODE_STEPS = 100

_MODE_NAMES = {
    "next_step": AutoresetMode.NEXT_STEP,
    "same_step": AutoresetMode.SAME_STEP,
    "disabled": AutoresetMode.DISABLED,
}


def make_core(
    num_envs: int,
    sampler: Sampler | None = None,
    pairs: Sequence[tuple[DFA, DFA]] | None = None,
    binary_reward: bool = False,
    max_episode_steps: int = DEFAULT_MAX_EPISODE_STEPS,
    max_states: int | None = None,
) -> _core.BisimVec:
    """The Rust batch behind every bisimulation env, after checking the Python-side types.

    Args:
        num_envs: Number of games.
        sampler: Where both DFAs of a pair are drawn from (default :class:`RADSampler`).
        pairs: Instead of a sampler, a list of non-bisimilar ``(DFA, DFA)`` pairs drawn uniformly.
        binary_reward: Rejection gives 0 and does not end the episode (the JAX env's option).
        max_episode_steps: Episodes are truncated after this many steps.
        max_states: State capacity of the observation (default: the largest DFA drawn).

    Raises:
        TypeError: A source of the wrong type, or a non-bool ``binary_reward``.
        ValueError: Bad sizes, both sources given, bisimilar pairs, or a sampler that cannot
            produce two different DFAs.
    """
    if sampler is not None and not isinstance(sampler, Sampler):
        raise TypeError(f"sampler: expected a rad_envs Sampler, got {type(sampler).__name__}")
    if not isinstance(binary_reward, bool | np.bool_):
        raise TypeError(f"binary_reward: expected a bool, got {type(binary_reward).__name__}")
    for name, value in (("num_envs", num_envs), ("max_episode_steps", max_episode_steps)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise TypeError(f"{name}: expected an int, got {type(value).__name__}")
    if max_states is not None and (
        isinstance(max_states, bool) or not isinstance(max_states, int | np.integer)
    ):
        raise TypeError(f"max_states: expected an int or None, got {type(max_states).__name__}")
    if pairs is not None:
        pairs = [tuple(p) for p in pairs]
    return _core.BisimVec(
        int(num_envs),
        sampler=None if sampler is None else sampler._core,
        pairs=pairs,
        max_states=None if max_states is None else int(max_states),
        binary_reward=bool(binary_reward),
        max_episode_steps=int(max_episode_steps),
    )


def pair_space(max_states: int, n_tokens: int, lead: tuple[int, ...] = ()) -> spaces.Dict:
    """The observation space of a game: ``{"left": task_space, "right": task_space}``."""
    return spaces.Dict(
        {
            "left": task_space(max_states, n_tokens, lead),
            "right": task_space(max_states, n_tokens, lead),
        }
    )


def autoreset_mode_of(mode: AutoresetMode | str) -> AutoresetMode:
    """Parses an ``AutoresetMode`` or its name (``"next_step"``, ``"NextStep"``, …)."""
    if isinstance(mode, AutoresetMode):
        return mode
    if isinstance(mode, str):
        if mode.lower() in _MODE_NAMES:
            return _MODE_NAMES[mode.lower()]
        try:
            return AutoresetMode(mode)
        except ValueError:
            pass
    raise ValueError(
        f"autoreset_mode: expected an AutoresetMode or one of 'next_step', 'same_step', "
        f"'disabled', got {mode!r}"
    )


def describe(dfa: DFA) -> list[str]:
    """One line per state of a canonical DFA: its moves, grouped by target (self-loops left out)."""
    table = dfa.transitions
    accepting = dfa.accepting
    lines = []
    for q in range(dfa.n_states):
        row = table[q]
        if accepting[q]:
            lines.append(f"  {q}: accepting")
            continue
        if (row == q).all():
            lines.append(f"  {q}: rejecting sink")
            continue
        moves = []
        for target in sorted(set(row.tolist()) - {q}):
            tokens = ",".join(str(a) for a in np.flatnonzero(row == target))
            moves.append(f"{tokens}->{target}")
        lines.append(f"  {q}: " + "  ".join(moves))
    return lines


def render_pair(left: DFA, right: DFA, elapsed: int, max_steps: int, binary: bool) -> str:
    """The ``ansi`` text of one game: the step count and both DFAs, state by state."""
    reward = "binary" if binary else "ternary"
    out = [f"bisimulation game: step {elapsed}/{max_steps}, {reward} reward"]
    for name, d in (("left", left), ("right", right)):
        out.append(f"{name} ({d.n_states} states, start 0; other tokens stay):")
        out.extend(describe(d))
    return "\n".join(out) + "\n"


def _check_actions(actions: Any, n: int) -> np.ndarray:
    a = np.asarray(actions)
    if a.dtype.kind not in "iu":
        raise TypeError(f"actions: expected integer tokens, got an array of dtype {a.dtype}")
    if a.shape != (n,):
        raise ValueError(f"actions: expected shape ({n},), got {a.shape}")
    return np.ascontiguousarray(a, dtype=np.int64)


class BisimEnv(gym.Env):
    """The automata bisimulation game of the RAD paper (§3.2): tell two DFAs apart.

    ## Description
    Each episode draws a pair of DFAs ``(A, A′)`` that are not bisimilar (from a sampler, RAD by
    default, redrawing bisimilar pairs; or from a fixed list of pairs). At every step the agent
    plays a token ``σ`` and both DFAs progress: ``A ← A/σ``, ``A′ ← A′/σ`` (kept in canonical
    minimal form). A good policy plays a word that one DFA accepts (or rejects) and the other does
    not. This is the game on which the RAD encoder is pretrained; it follows the authors' JAX
    ``DFABisimEnv`` (dfa-gym).

    ## Action Space
    ``Discrete(n_tokens)``: the token played, ``0..n_tokens-1`` (10 for the default sampler).

    ## Observation
    ``Dict({"left": task, "right": task})`` where each ``task`` is
    :func:`rad_envs.spaces.task_space` — the canonical DFA padded to ``max_states`` states:
    ``transitions uint8 [S, K]``, ``accepting bool [S]``, ``n_states int64 []``. State 0 is the
    current state; padding states are non-accepting self-loops.

    ## Rewards
    ``r(A/σ) − r(A′/σ)`` where ``r`` is +1 if the DFA became A⊤ (accepts everything), −1 if it
    became A⊥ (rejects everything), 0 otherwise: the reward lies in ``{−2, −1, 0, 1, 2}``. With
    ``binary_reward=True``, A⊥ gives 0 instead of −1 (the reward lies in ``{−1, 0, 1}``).

    ## Termination
    Terminated as soon as either side's ``r`` is nonzero (binary: as soon as either DFA accepts;
    rejection does not end the episode). Truncated after ``max_episode_steps`` steps (100), also
    when that step terminates, as Gymnasium's ``TimeLimit`` does. When an episode ends,
    ``info["episode"] = {"r": return, "l": length}``.

    ## Registered ids
    ``RadBisim-v0``: RAD pairs over 10 tokens with up to 10 states, ternary reward, 100 steps.
    ``gym.make_vec("RadBisim-v0", num_envs=N)`` builds :class:`BisimVectorEnv`.

    Args:
        sampler: Source of both DFAs (default ``RADSampler()``).
        pairs: Instead of a sampler, a list of non-bisimilar ``(DFA, DFA)`` pairs.
        binary_reward: Binary instead of ternary reward.
        max_episode_steps: Truncation length.
        max_states: State capacity of the observed DFAs (default: the largest drawn).
        render_mode: ``"ansi"`` or None.
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(
        self,
        sampler: Sampler | None = None,
        pairs: Sequence[tuple[DFA, DFA]] | None = None,
        binary_reward: bool = False,
        max_episode_steps: int = DEFAULT_MAX_EPISODE_STEPS,
        max_states: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: expected None or 'ansi', got {render_mode!r}")
        self._core = make_core(1, sampler, pairs, binary_reward, max_episode_steps, max_states)
        self.render_mode = render_mode
        self.max_states = self._core.max_states
        self.n_tokens = self._core.n_tokens
        self.binary_reward = bool(binary_reward)
        self.max_episode_steps = int(max_episode_steps)
        self.observation_space = pair_space(self.max_states, self.n_tokens)
        self.action_space = spaces.Discrete(self.n_tokens)
        self._state = "fresh"  # fresh | running | ended

    @staticmethod
    def _single(obs: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, np.ndarray]]:
        # Row 0 of each fresh batch array; `[0, ...]` keeps n_states a 0-d array.
        return {side: {k: v[0, ...] for k, v in task.items()} for side, task in obs.items()}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, Any]]:
        """Draws a new pair; ``seed`` fixes the sequence of pairs of the following episodes."""
        super().reset(seed=seed)
        if options:
            raise ValueError(f"options: BisimEnv takes no reset options, got {sorted(options)}")
        if seed is None and self._state == "fresh":
            seed = int(self.np_random.integers(2**63))
        obs = self._core.reset(seed=seed)
        self._state = "running"
        return self._single(obs), {}

    def step(
        self, action: int | np.integer
    ) -> tuple[dict[str, dict[str, np.ndarray]], float, bool, bool, dict[str, Any]]:
        """Plays one token in both DFAs."""
        if self._state != "running":
            raise ResetNeeded(
                "step: call reset() before step()"
                if self._state == "fresh"
                else "step: the episode has ended; call reset() before stepping again"
            )
        a = np.asarray(action)
        if a.dtype.kind not in "iu" or a.size != 1:
            raise TypeError(f"action: expected one integer token, got {action!r}")
        obs, reward, term, trunc, ep_ret, ep_len, _ = self._core.step(
            a.reshape(1).astype(np.int64), "disabled"
        )
        terminated, truncated = bool(term[0]), bool(trunc[0])
        info: dict[str, Any] = {}
        if terminated or truncated:
            self._state = "ended"
            info["episode"] = {"r": float(ep_ret[0]), "l": int(ep_len[0])}
        return self._single(obs), float(reward[0]), terminated, truncated, info

    @property
    def left(self) -> DFA:
        """The current left DFA ``A``."""
        return self._core.left(0)

    @property
    def right(self) -> DFA:
        """The current right DFA ``A′``."""
        return self._core.right(0)

    def render(self) -> str | None:
        """The ``ansi`` text of the game (None without a render mode)."""
        if self.render_mode is None:
            return None
        if self._state == "fresh":
            raise ResetNeeded("render: call reset() first")
        return render_pair(
            self.left,
            self.right,
            self._core.elapsed(0),
            self.max_episode_steps,
            self.binary_reward,
        )


class BisimVectorEnv(VectorEnv):
    """``num_envs`` bisimulation games (:class:`BisimEnv`) stepped together in Rust.

    A native Gymnasium ``VectorEnv`` (no Python loop over envs). Observations are the batched
    :class:`BisimEnv` observation: ``{"left": {...}, "right": {...}}`` with a leading
    ``num_envs`` dimension; rewards are float32.

    Autoreset follows ``autoreset_mode`` (an ``AutoresetMode`` or its name), also set as the
    attribute ``autoreset_mode`` and in ``metadata``:

    - ``NEXT_STEP`` (default): the step after an episode ends resets that env (its action is
      ignored) with reward 0 and both flags False.
    - ``SAME_STEP``: the ending step resets; ``infos["final_obs"]`` (an object array of single
      observations) and ``infos["final_info"]`` hold the last observation and info.
    - ``DISABLED``: reset ended envs with ``reset(options={"reset_mask": mask})``; stepping an
      ended env raises ``ValueError``. This is the mode torchrl's ``GymWrapper`` prefers.

    Seeding: ``reset(seed=s)`` gives env ``i`` stream ``i`` of ``s``; ``reset(seed=[s_0, …])``
    gives env ``i`` exactly what ``BisimEnv().reset(seed=s_i)`` gives, so the vector env equals
    ``SyncVectorEnv`` over single envs seeded that way.

    When episodes end, ``infos["episode"] = {"r": returns, "l": lengths}`` with masks
    ``infos["_episode"]`` (inside ``final_info`` under ``SAME_STEP``), as ``SyncVectorEnv`` over
    single envs gives.

    Args:
        num_envs: Number of games.
        sampler: Source of both DFAs (default ``RADSampler()``).
        pairs: Instead of a sampler, a list of non-bisimilar ``(DFA, DFA)`` pairs.
        binary_reward: Binary instead of ternary reward.
        max_episode_steps: Truncation length (``gym.make_vec`` passes the registered 100).
        max_states: State capacity of the observed DFAs.
        render_mode: ``"ansi"`` or None.
        autoreset_mode: See above.
    """

    metadata = {
        "render_modes": ["ansi"],
        "render_fps": 4,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        sampler: Sampler | None = None,
        pairs: Sequence[tuple[DFA, DFA]] | None = None,
        binary_reward: bool = False,
        max_episode_steps: int = DEFAULT_MAX_EPISODE_STEPS,
        max_states: int | None = None,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: expected None or 'ansi', got {render_mode!r}")
        self.autoreset_mode = autoreset_mode_of(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self._core = make_core(
            num_envs, sampler, pairs, binary_reward, max_episode_steps, max_states
        )
        self._mode = self.autoreset_mode.value
        self.num_envs = self._core.num_envs
        self.render_mode = render_mode
        self.max_states = self._core.max_states
        self.n_tokens = self._core.n_tokens
        self.binary_reward = bool(binary_reward)
        self.max_episode_steps = int(max_episode_steps)
        self.single_observation_space = pair_space(self.max_states, self.n_tokens)
        self.single_action_space = spaces.Discrete(self.n_tokens)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._started = False

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, Any]]:
        """Resets every env, or those of ``options["reset_mask"]`` (a bool array ``[num_envs]``).

        Envs outside the mask keep their episode and show their current observation.
        """
        super().reset(seed=seed if isinstance(seed, int | np.integer) else None)
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"options: unknown reset options {sorted(options)}")
        if mask is not None:
            if not isinstance(mask, np.ndarray):
                raise TypeError(f"options['reset_mask']: expected a numpy array, got {type(mask)}")
            if mask.shape != (self.num_envs,):
                raise ValueError(
                    f"options['reset_mask']: expected shape ({self.num_envs},), got {mask.shape}"
                )
            if mask.dtype != np.bool_:
                raise TypeError(f"options['reset_mask']: expected dtype bool, got {mask.dtype}")
            if not mask.any():
                raise ValueError("options['reset_mask']: must contain at least one True value")
            mask = np.ascontiguousarray(mask)
        if isinstance(seed, Sequence) and not isinstance(seed, str):
            seed = list(seed)
            if len(seed) != self.num_envs:
                raise ValueError(
                    f"seed: a list of seeds needs one per env ({self.num_envs}), got {len(seed)}"
                )
        elif seed is None and not self._started:
            seed = int(self.np_random.integers(2**63))
        obs = self._core.reset(seed=seed, mask=mask)
        self._started = True
        return obs, {}

    def step(
        self, actions: np.ndarray | Sequence[int]
    ) -> tuple[
        dict[str, dict[str, np.ndarray]], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]
    ]:
        """Plays ``actions[i]`` in game ``i``."""
        if not self._started:
            raise ResetNeeded("step: call reset() before step()")
        a = _check_actions(actions, self.num_envs)
        obs, reward, term, trunc, ep_ret, ep_len, final = self._core.step(a, self._mode)
        infos: dict[str, Any] = {}
        done = term | trunc
        if done.any():
            episode = {
                "r": np.where(done, ep_ret, 0.0),
                "_r": done,
                "l": np.where(done, ep_len, 0),
                "_l": done,
            }
            if self.autoreset_mode == AutoresetMode.SAME_STEP:
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(done):
                    final_obs[i] = {
                        side: {k: v[i, ...] for k, v in task.items()}
                        for side, task in final.items()
                    }
                infos = {
                    "final_obs": final_obs,
                    "_final_obs": done,
                    "final_info": {"episode": episode, "_episode": done},
                    "_final_info": done,
                }
            else:
                infos = {"episode": episode, "_episode": done}
        return obs, reward, term, trunc, infos

    def left(self, i: int) -> DFA:
        """The current left DFA of game ``i``."""
        return self._core.left(i)

    def right(self, i: int) -> DFA:
        """The current right DFA of game ``i``."""
        return self._core.right(i)

    def render(self) -> tuple[str, ...] | None:
        """The ``ansi`` text of every game (None without a render mode)."""
        if self.render_mode is None:
            return None
        if not self._started:
            raise ResetNeeded("render: call reset() first")
        return tuple(
            render_pair(
                self._core.left(i),
                self._core.right(i),
                self._core.elapsed(i),
                self.max_episode_steps,
                self.binary_reward,
            )
            for i in range(self.num_envs)
        )
