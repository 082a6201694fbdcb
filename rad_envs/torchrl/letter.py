"""LetterWorld as a native batched torchrl ``EnvBase`` (no Gymnasium wrapper in between)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from rad_envs.engines import LetterEngine
from rad_envs.torchrl._specs import actions_of, spec_from_space


class LetterTorchEnv(EnvBase):
    """``num_envs`` LetterWorld envs (:class:`rad_envs.envs.LetterEnv`) with batch size ``[N]``.

    Each step moves every env once (no autoreset: torchrl resets ended envs itself, through a
    ``"_reset"`` mask, which resets only the selected envs and returns every env's
    observation). Observation keys: ``"grid"`` (``uint8 [N, C, G, G]``, channel-first) and
    ``"task"`` (``transitions``, ``accepting``, ``n_states``); action ``"action"``
    (``int64 [N]`` in 0..3: up, down, left, right); ``"reward"`` ``float32 [N, 1]``; ``"done"``,
    ``"terminated"``, ``"truncated"`` ``bool [N, 1]``. Specs come from the Gymnasium spaces.

    Seeding follows :class:`rad_envs.engines.Engine`: ``set_seed(s)`` makes the next reset give
    env ``i`` the stream ``rng.stream(s, i)``; an env never seeded draws a random seed at its
    first reset.

    Args:
        num_envs: The batch size ``N``.
        device: Where the tensors live (the envs step on the CPU).
        **options: The options of :class:`rad_envs.engines.LetterEngine` (the time limit
            ``max_episode_steps`` is 75 by default, as ``RadLetter-v0``).
    """

    def __init__(self, num_envs: int = 1, *, device: Any = "cpu", **options: Any) -> None:
        engine = LetterEngine(num_envs, **options)
        super().__init__(device=device, batch_size=torch.Size([engine.num_envs]))
        self.engine = engine
        b = (engine.num_envs,)
        self.observation_spec = spec_from_space(engine.observation_space, b, self.device)
        self.action_spec = Categorical(engine.action_space.n, shape=b, device=self.device)
        self.reward_spec = Unbounded(shape=(*b, 1), dtype=torch.float32, device=self.device)
        flag = Categorical(2, shape=(*b, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            done=flag.clone(),
            terminated=flag.clone(),
            truncated=flag.clone(),
            shape=b,
            device=self.device,
        )
        self._pending_seed: int | None = None

    def _tensor(self, arr: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(arr).to(self.device)

    def _obs(self, out: dict[str, np.ndarray]) -> dict[str, Any]:
        obs = self.engine.observation(out)
        return {
            "grid": self._tensor(obs["grid"]),
            "task": {k: self._tensor(v) for k, v in obs["task"].items()},
        }

    def _reset(self, tensordict: TensorDictBase | None, **kwargs: Any) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.batch_size).cpu().numpy()
        seed, self._pending_seed = self._pending_seed, None
        out = self._obs(self.engine.reset(seed=seed, reset_mask=mask))
        no = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        out.update(done=no, terminated=no.clone(), truncated=no.clone())
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = actions_of(tensordict, "action", tuple(self.batch_size))
        out = self.engine.step(actions, "disabled")
        data = self._obs(out)
        term, trunc = out["terminated"], out["truncated"]
        data["reward"] = self._tensor(out["reward"]).unsqueeze(-1)
        data["terminated"] = self._tensor(term).unsqueeze(-1)
        data["truncated"] = self._tensor(trunc).unsqueeze(-1)
        data["done"] = self._tensor(term | trunc).unsqueeze(-1)
        return TensorDict(data, batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        self._pending_seed = None if seed is None else int(seed) % 2**63
