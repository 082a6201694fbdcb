"""The bisimulation game as a native batched torchrl ``EnvBase`` (for RAD pretraining)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from rad_envs import DFA
from rad_envs.engines.bisim import DEFAULT_MAX_EPISODE_STEPS, BisimEngine
from rad_envs.samplers import Sampler
from rad_envs.torchrl._specs import actions_of, spec_from_space


class BisimTorchEnv(EnvBase):
    """``num_envs`` automata bisimulation games as one torchrl env with batch size ``[num_envs]``.

    The game is :class:`rad_envs.envs.bisim.BisimEnv`'s, stepped in Rust without autoreset;
    torchrl resets ended games through the ``"_reset"`` mask (collectors and
    ``rollout(break_when_any_done=False)`` do this), and each partial reset redraws only the
    masked games.

    Keys (all with leading batch dim ``N = num_envs``):

    - observation: ``("left", "transitions")`` uint8 ``[N, S, K]``, ``("left", "accepting")``
      bool ``[N, S]``, ``("left", "n_states")`` int64 ``[N]``, and the same under ``"right"``
      (the canonical padded DFAs, as :func:`rad_envs.spaces.task_space`); ``"episode_return"``
      float32 ``[N, 1]`` and ``"episode_length"`` int64 ``[N, 1]``: the return and step count
      of the episode so far, so at ``("next", "done")`` they are the episode's final figures.
    - action: ``"action"``, ``Categorical(n_tokens)``, int64 ``[N]``.
    - reward: ``"reward"`` float32 ``[N, 1]``; ``"done"``, ``"terminated"``, ``"truncated"``
      bool ``[N, 1]``.

    Seeding: ``set_seed(s)`` (or the ``seed`` argument) makes game ``i`` draw its pairs from
    stream ``i`` of ``s``; without a seed, one is drawn from the OS.

    Args:
        num_envs: Number of games.
        sampler: Source of both DFAs (default ``RADSampler()``).
        pairs: Instead of a sampler, a list of non-bisimilar ``(DFA, DFA)`` pairs.
        binary_reward: Binary instead of ternary reward.
        max_episode_steps: Truncation length.
        max_states: State capacity of the observed DFAs.
        seed: Initial seed (None: random).
        device: Where the output tensors live (stepping is on the CPU).
    """

    def __init__(
        self,
        num_envs: int = 16,
        *,
        sampler: Sampler | None = None,
        pairs: Sequence[tuple[DFA, DFA]] | None = None,
        binary_reward: bool = False,
        max_episode_steps: int = DEFAULT_MAX_EPISODE_STEPS,
        max_states: int | None = None,
        seed: int | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        engine = BisimEngine(num_envs, sampler, pairs, binary_reward, max_episode_steps, max_states)
        n = engine.num_envs
        super().__init__(device=device, batch_size=torch.Size([n]))
        self.engine = engine
        self._on_cpu = self.device.type == "cpu"
        self.num_envs = n
        self.max_states = engine.max_states
        self.n_tokens = engine.n_tokens
        self.binary_reward = engine.binary_reward
        self.max_episode_steps = engine.max_episode_steps
        obs = spec_from_space(engine.observation_space, (n,), self.device)
        obs["episode_return"] = Unbounded(shape=(n, 1), dtype=torch.float32, device=self.device)
        obs["episode_length"] = Unbounded(shape=(n, 1), dtype=torch.int64, device=self.device)
        self.observation_spec = obs
        self.action_spec = Categorical(self.n_tokens, shape=(n,), device=self.device)
        self.reward_spec = Unbounded(shape=(n, 1), dtype=torch.float32, device=self.device)
        flag = Categorical(2, shape=(n, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            done=flag.clone(),
            terminated=flag.clone(),
            truncated=flag.clone(),
            shape=(n,),
            device=self.device,
        )
        self._pending_seed = seed

    def _set_seed(self, seed: int | None) -> None:
        # The next reset seeds every game (game i: stream i of the seed).
        self._pending_seed = None if seed is None else int(seed) % 2**63

    def _tensor(self, a: np.ndarray) -> torch.Tensor:
        t = torch.from_numpy(a)  # zero-copy: the core returned a fresh array
        return t if self._on_cpu else t.to(self.device, non_blocking=True)

    def _obs(self, out: dict[str, np.ndarray], ep_ret: np.ndarray, ep_len: np.ndarray) -> dict:
        obs = self.engine.observation(out)
        data: dict = {
            side: {k: self._tensor(v) for k, v in task.items()} for side, task in obs.items()
        }
        data["episode_return"] = self._tensor(ep_ret.reshape(-1, 1))
        data["episode_length"] = self._tensor(ep_len.reshape(-1, 1))
        return data

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.num_envs).cpu().numpy()
        seed, self._pending_seed = self._pending_seed, None
        out = self.engine.reset(seed=seed, reset_mask=mask)
        data = self._obs(out, *self.engine.episode_stats())
        flag = torch.zeros((self.num_envs, 1), dtype=torch.bool, device=self.device)
        data.update(done=flag, terminated=flag.clone(), truncated=flag.clone())
        return TensorDict(data, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = actions_of(tensordict, "action", (self.num_envs,))
        out = self.engine.step(actions, "disabled")
        data = self._obs(out, out["episode_return"], out["episode_length"])
        terminated = self._tensor(out["terminated"].reshape(-1, 1))
        truncated = self._tensor(out["truncated"].reshape(-1, 1))
        data.update(
            reward=self._tensor(out["reward"].reshape(-1, 1)),
            terminated=terminated,
            truncated=truncated,
            done=terminated | truncated,
        )
        return TensorDict(data, batch_size=self.batch_size, device=self.device)

    def left(self, i: int) -> DFA:
        """The current left DFA of game ``i``."""
        return self.engine.left(i)

    def right(self, i: int) -> DFA:
        """The current right DFA of game ``i``."""
        return self.engine.right(i)


__all__ = ["BisimTorchEnv"]
