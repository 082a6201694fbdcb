"""The automata bisimulation game (paper §3.2) as Gymnasium environments: ``RadBisim-v0``.

:class:`BisimEnv` is one game, :class:`BisimVectorEnv` ``N`` games stepped in one Rust call
(a native Gymnasium ``VectorEnv``). Both are faces of :class:`rad_envs.engines.BisimEngine`; the
native torchrl env is :class:`rad_envs.torchrl.bisim.BisimTorchEnv`.
"""

from __future__ import annotations

from collections.abc import Sequence

from gymnasium.vector import AutoresetMode

from rad_envs import DFA
from rad_envs.engines.bisim import DEFAULT_MAX_EPISODE_STEPS, BisimEngine
from rad_envs.envs._adapter import EngineEnv, EngineVectorEnv
from rad_envs.samplers import Sampler


class BisimEnv(EngineEnv):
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
    rejection does not end the episode). Truncated after ``max_episode_steps`` steps, also when
    that step terminates: 100 for ``RadBisim-v0`` (``gym.make``'s ``TimeLimit``; the class
    itself has no limit unless given one, as Gymnasium's own envs).

    ## Info
    ``label`` (the token played), ``task_changed`` (either DFA changed) and ``success`` (the
    episode ended with a positive reward) on every step and at reset. Episode returns and lengths
    come from Gymnasium's ``RecordEpisodeStatistics``.

    ## Registered ids
    ``RadBisim-v0``: RAD pairs over 10 tokens with up to 10 states, ternary reward, 100 steps.
    ``gym.make_vec("RadBisim-v0", num_envs=N)`` builds :class:`BisimVectorEnv`.

    Args:
        sampler: Source of both DFAs (default ``RADSampler()``).
        pairs: Instead of a sampler, a list of non-bisimilar ``(DFA, DFA)`` pairs.
        binary_reward: Binary instead of ternary reward.
        max_episode_steps: Truncation length (None: none).
        max_states: State capacity of the observed DFAs (default: the largest drawn).
        render_mode: ``"ansi"`` or None.
        env_index: Seed stream index (this env replays game ``env_index`` of a vector env).
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(
        self,
        sampler: Sampler | None = None,
        pairs: Sequence[tuple[DFA, DFA]] | None = None,
        binary_reward: bool = False,
        max_episode_steps: int | None = None,
        max_states: int | None = None,
        render_mode: str | None = None,
        env_index: int = 0,
    ) -> None:
        engine = BisimEngine(
            1, sampler, pairs, binary_reward, max_episode_steps, max_states, first_index=env_index
        )
        super().__init__(engine, render_mode)

    @property
    def n_tokens(self) -> int:
        """Size of the alphabet (the number of actions)."""
        return self.engine.n_tokens

    @property
    def max_states(self) -> int:
        """State capacity of the observed DFAs."""
        return self.engine.max_states

    @property
    def binary_reward(self) -> bool:
        """Whether rewards are binary."""
        return self.engine.binary_reward

    @property
    def left(self) -> DFA:
        """The current left DFA ``A``."""
        return self.engine.left(0)

    @property
    def right(self) -> DFA:
        """The current right DFA ``A′``."""
        return self.engine.right(0)

    def render(self) -> str | None:
        """The ``ansi`` text of the game (None without a render mode)."""
        return self.engine.render_ansi(0) if self.render_mode == "ansi" else None


class BisimVectorEnv(EngineVectorEnv):
    """``num_envs`` bisimulation games (:class:`BisimEnv`) stepped together in Rust.

    A native Gymnasium ``VectorEnv`` (no Python loop over envs). Observations are the batched
    :class:`BisimEnv` observation: ``{"left": {...}, "right": {...}}`` with a leading
    ``num_envs`` dimension; rewards are float32.

    Autoreset modes, infos and buffers follow :class:`~rad_envs.envs.EngineVectorEnv`; seeding
    follows :class:`~rad_envs.engines.Engine`: ``reset(seed=s)`` gives game ``i`` stream ``i`` of
    ``s``, so that ``BisimEnv(env_index=i).reset(seed=s)`` replays it.

    Args:
        num_envs: Number of games.
        sampler: Source of both DFAs (default ``RADSampler()``).
        pairs: Instead of a sampler, a list of non-bisimilar ``(DFA, DFA)`` pairs.
        binary_reward: Binary instead of ternary reward.
        max_episode_steps: Truncation length (``gym.make_vec`` passes the registered 100).
        max_states: State capacity of the observed DFAs.
        render_mode: ``"ansi"`` or None.
        autoreset_mode: ``NEXT_STEP`` (default), ``SAME_STEP`` or ``DISABLED``.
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
        max_episode_steps: int | None = DEFAULT_MAX_EPISODE_STEPS,
        max_states: int | None = None,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
    ) -> None:
        engine = BisimEngine(num_envs, sampler, pairs, binary_reward, max_episode_steps, max_states)
        super().__init__(engine, autoreset_mode, render_mode)

    @property
    def n_tokens(self) -> int:
        """Size of the alphabet (the number of actions)."""
        return self.engine.n_tokens

    @property
    def max_states(self) -> int:
        """State capacity of the observed DFAs."""
        return self.engine.max_states

    @property
    def binary_reward(self) -> bool:
        """Whether rewards are binary."""
        return self.engine.binary_reward

    def left(self, i: int) -> DFA:
        """The current left DFA of game ``i``."""
        return self.engine.left(i)

    def right(self, i: int) -> DFA:
        """The current right DFA of game ``i``."""
        return self.engine.right(i)

    def render(self) -> tuple[str, ...] | None:
        """The ``ansi`` text of every game (None without a render mode)."""
        if self.render_mode != "ansi":
            return None
        return tuple(self.engine.render_ansi(i) for i in range(self.num_envs))
