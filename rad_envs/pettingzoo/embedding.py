"""Observing ``Ψ(task)`` instead of the DFAs, in PettingZoo: the RAD embedding as a wrapper.

- :class:`RadEmbeddingParallelWrapper` over a ``ParallelEnv``;
- :class:`RadEmbeddingAECWrapper` over an ``AECEnv``.

Each replaces every agent's task entries (in buttons-and-rooms, ``task``: every agent's DFA, own
first, ``[A, S, K]``) with their embeddings ``float32 [A, encoder_dim]``, exactly as
:class:`rad_envs.embedding.RadEmbeddingWrapper` does for one Gymnasium env. One
:class:`~rad_envs.embedding.EmbeddingCache` serves every agent, so the agents' views of the same
DFA are embedded once. No torch is needed: numpy, PettingZoo and ``safetensors`` (the
``pettingzoo`` and ``embedding`` extras). :meth:`state` is the wrapped env's, DFA tables
included (a centralised critic sees the world unchanged).

Examples:
    >>> from rad_envs.pettingzoo import buttons_rooms_v0
    >>> par = RadEmbeddingParallelWrapper(buttons_rooms_v0.parallel_env())
    >>> obs, _ = par.reset(seed=0)
    >>> obs["agent_0"]["task"].shape, obs["agent_0"]["task"].dtype
    ((2, 32), dtype('float32'))
    >>> aec = RadEmbeddingAECWrapper(buttons_rooms_v0.env())
    >>> aec.reset(seed=0)
    >>> aec.observe("agent_1")["task"].shape
    (2, 32)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper, BaseWrapper

from rad_envs.embedding import Embedder, EmbeddingCache, TaskEmbedding

__all__ = ["RadEmbeddingAECWrapper", "RadEmbeddingParallelWrapper"]


class _Embedded:
    """What both wrappers share: one :class:`TaskEmbedding` per agent over one cache."""

    env: Any

    def _embed_agents(
        self,
        encoder: Embedder | None,
        keys: Sequence[str] | None,
        cache: EmbeddingCache | None,
    ) -> None:
        self.embeddings: dict[str, TaskEmbedding] = {}
        for agent in self.env.possible_agents:
            e = TaskEmbedding(self.env.observation_space(agent), encoder, keys, cache)
            self.embeddings[agent], cache = e, e.cache
        self.cache = cache
        self.observation_spaces = {a: e.observation_space for a, e in self.embeddings.items()}

    def observation_space(self, agent: str) -> spaces.Space:
        """The embedded observation space of ``agent`` (the same object on every call)."""
        return self.observation_spaces[agent]


class RadEmbeddingParallelWrapper(_Embedded, BaseParallelWrapper):
    """Replaces every agent's task entries of a PettingZoo ``ParallelEnv`` with embeddings.

    Args:
        env: a ``ParallelEnv`` whose observations are task ``Dict`` s or ``Dict`` s holding them.
        encoder: a frozen encoder (default: the shipped default for the env's alphabet).
        keys: which entries to replace (default: every task entry).
        cache: an :class:`~rad_envs.embedding.EmbeddingCache` to share between envs (overrides
            ``encoder``).
    """

    def __init__(
        self,
        env: ParallelEnv,
        encoder: Embedder | None = None,
        keys: Sequence[str] | None = None,
        cache: EmbeddingCache | None = None,
    ) -> None:
        if not isinstance(env, ParallelEnv):
            raise TypeError(f"env: expected a pettingzoo ParallelEnv, got {type(env).__name__}")
        super().__init__(env)
        self._embed_agents(encoder, keys, cache)

    def _embed(self, observations: dict[str, Any]) -> dict[str, Any]:
        return {a: self.embeddings[a](obs) for a, obs in observations.items()}

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, Any], dict[str, dict]]:
        """The wrapped env's reset, observations embedded."""
        observations, infos = self.env.reset(seed=seed, options=options)
        return self._embed(observations), infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """The wrapped env's step, observations embedded."""
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        return self._embed(observations), rewards, terminations, truncations, infos


class RadEmbeddingAECWrapper(_Embedded, BaseWrapper):
    """Replaces every agent's task entries of a PettingZoo ``AECEnv`` with embeddings.

    ``observe(agent)`` (and so ``last()``) returns the embedded observation; the arguments are
    those of :class:`RadEmbeddingParallelWrapper`.
    """

    def __init__(
        self,
        env: AECEnv,
        encoder: Embedder | None = None,
        keys: Sequence[str] | None = None,
        cache: EmbeddingCache | None = None,
    ) -> None:
        if not isinstance(env, AECEnv):
            raise TypeError(f"env: expected a pettingzoo AECEnv, got {type(env).__name__}")
        super().__init__(env)
        self._embed_agents(encoder, keys, cache)

    def observe(self, agent: str) -> Any:
        """The wrapped env's observation of ``agent``, embedded (``None`` stays ``None``)."""
        observation = self.env.observe(agent)
        return None if observation is None else self.embeddings[agent](observation)
