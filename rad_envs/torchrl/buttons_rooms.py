"""Buttons-and-rooms (ACC-MARL) as a native batched multi-agent torchrl ``EnvBase``."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium.error import ResetNeeded
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from rad_envs.engines.buttons_rooms import ACTIONS, ButtonsRoomsEngine
from rad_envs.torchrl._specs import actions_of, spec_from_space


class ButtonsRoomsTorchEnv(EnvBase):
    """``num_envs`` buttons-and-rooms worlds as one torchrl env with batch size ``[num_envs]``.

    ## Description
    The ACC-MARL worlds of :class:`rad_envs.engines.ButtonsRoomsEngine` (every keyword option
    is passed on), stepped in Rust. Keys follow torchrl's multi-agent convention (VMAS,
    the MAPPO/IPPO tutorials): one group ``"agents"`` with batch ``[num_envs, n_agents]``.

    ## Action Space
    ``("agents", "action")``: ``Categorical(5)`` of shape ``[N, A]`` (0 down, 1 right, 2 up,
    3 left, 4 noop); ``env.action_key`` names it.

    ## Observation
    ``("agents", "grid")``: ``uint8 [N, A, C, H, W]`` egocentric planes; ``("agents", "task")``:
    every agent's canonical DFA, own first (``transitions uint8 [N, A, A, S, K]``,
    ``accepting bool [N, A, A, S]``, ``n_states int64 [N, A, A]``).

    ## Rewards
    ``("agents", "reward")`` ``float32 [N, A, 1]``: the team reward when an episode ends (1 if
    every task is accepted, else 0, or −1 with ``binary_reward=False``) plus the optional
    ACC-MARL shaping (``gamma``).

    ## Termination
    ``("agents", "terminated")`` ``[N, A, 1]`` is true from the step an agent's task is
    accepted or rejected; ``("agents", "truncated")`` at the time limit for unfinished agents.
    The root ``"done"``/``"terminated"``/``"truncated"`` ``[N, 1]`` end the episode of a world
    (every task finished, or the time limit); torchrl resets worlds through the root
    ``"_reset"`` mask. With ``finished="act"`` (default) finished agents keep acting until their
    world's episode ends, as ACC-MARL's helper agents do.

    Per-agent done keys make ``env.rollout`` stop at the first finished task unless it is given
    ``break_when_any_done=False``; collectors reset worlds only on the root ``"done"``.

    Examples:
        >>> env = ButtonsRoomsTorchEnv(num_envs=4, layout="2rooms_2agents", seed=0)
        >>> td = env.rollout(3, break_when_any_done=False)
        >>> td["next", "agents", "grid"].shape
        torch.Size([4, 3, 2, 17, 9, 9])
    """

    def __init__(
        self,
        num_envs: int = 1,
        layout: str | None = "2buttons_2agents",
        *,
        device: torch.device | str = "cpu",
        seed: int | None = None,
        **kwargs: Any,
    ) -> None:
        """Builds ``num_envs`` worlds; ``kwargs`` are the options of ``ButtonsRoomsEngine``."""
        self._engine = ButtonsRoomsEngine(num_envs, layout, **kwargs)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        n, a = num_envs, self._engine.n_agents
        self.n_agents = a
        group = (n, a)
        self.full_observation_spec = Composite(
            agents=spec_from_space(self._engine.observation_space, group, self.device),
            shape=(n,),
            device=self.device,
        )
        self.full_action_spec = Composite(
            agents=Composite(
                action=Categorical(
                    len(ACTIONS), shape=group, dtype=torch.int64, device=self.device
                ),
                shape=group,
                device=self.device,
            ),
            shape=(n,),
            device=self.device,
        )
        self.full_reward_spec = Composite(
            agents=Composite(
                reward=Unbounded(shape=(*group, 1), dtype=torch.float32, device=self.device),
                shape=group,
                device=self.device,
            ),
            shape=(n,),
            device=self.device,
        )

        def flags(shape: tuple[int, ...]) -> dict[str, Categorical]:
            return {
                k: Categorical(2, shape=(*shape, 1), dtype=torch.bool, device=self.device)
                for k in ("done", "terminated", "truncated")
            }

        self.full_done_spec = Composite(
            **flags((n,)),
            agents=Composite(**flags(group), shape=group, device=self.device),
            shape=(n,),
            device=self.device,
        )

        self._pending_seed = seed
        # Worlds that ended on the last step (already reset in the core) and every world's
        # observation after that reset.
        self._pending = np.zeros(n, np.bool_)
        self._after_reset: dict[str, Any] = {}

    @property
    def engine(self) -> ButtonsRoomsEngine:
        """The numpy engine (for state inspection and rendering)."""
        return self._engine

    def _td(
        self, obs: dict[str, Any], agents: dict[str, torch.Tensor], root: dict[str, torch.Tensor]
    ) -> TensorDict:
        n, a, dev = self.batch_size[0], self.n_agents, self.device
        # A device on every level is cheaper than one at the root (no recursive move/check).
        task = {k: torch.from_numpy(v) for k, v in obs["task"].items()}
        task = TensorDict(task, batch_size=(n, a), device=dev)
        grid = torch.from_numpy(obs["grid"])
        group = TensorDict({"grid": grid, "task": task, **agents}, batch_size=(n, a), device=dev)
        return TensorDict({"agents": group, **root}, batch_size=(n,), device=dev)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._pending.any():
            raise ResetNeeded(
                f"worlds {np.flatnonzero(self._pending).tolist()} ended; reset them first "
                "(env.reset with a '_reset' mask, or step_and_maybe_reset)"
            )
        actions = actions_of(tensordict, ("agents", "action"), (self.batch_size[0], self.n_agents))
        # One call per step: the core resets the worlds that ended in place (same-step
        # autoreset) and reports every world's observation before the reset in ``final_*``.
        # That is the step's observation; the new episodes' one waits in ``_after_reset`` for
        # the reset torchrl asks for next.
        out = self._engine.step(actions, "same_step")
        obs = self._engine.observation(out, "final_")
        env_term = torch.from_numpy(out["env_terminated"]).unsqueeze(-1)
        env_trunc = torch.from_numpy(out["env_truncated"]).unsqueeze(-1)
        self._pending = out["env_terminated"] | out["env_truncated"]
        self._after_reset = self._engine.observation(out)
        term_t = torch.from_numpy(out["terminated"]).unsqueeze(-1)
        trunc_t = torch.from_numpy(out["truncated"]).unsqueeze(-1)
        agents = {
            "reward": torch.from_numpy(out["reward"]).unsqueeze(-1),
            "done": term_t | trunc_t,
            "terminated": term_t,
            "truncated": trunc_t,
        }
        root = {"done": env_term | env_trunc, "terminated": env_term, "truncated": env_trunc}
        return self._td(obs, agents, root)

    def _reset_worlds(self, mask: np.ndarray | None, seed: int | None) -> dict[str, Any]:
        """Resets the worlds of ``mask`` (all if None); returns every world's observation.

        The worlds that ended on the last step were reset by the core already; only the
        others of the mask (or every world of it, to reseed) go through the engine.
        """
        if seed is not None or mask is None:
            obs = self._engine.observation(self._engine.reset(seed=seed, reset_mask=mask))
            self._pending = np.zeros_like(self._pending) if mask is None else self._pending & ~mask
            return obs
        others = mask & ~self._pending
        self._pending = self._pending & ~mask
        if others.any():
            return self._engine.observation(self._engine.reset(reset_mask=others))
        # Every world's current observation (the core's state, whatever the pending rows).
        return self._after_reset

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        n, a = self.batch_size[0], self.n_agents
        root = None if tensordict is None else tensordict.get("_reset", None)
        nested = None if tensordict is None else tensordict.get(("agents", "_reset"), None)
        seed, self._pending_seed = self._pending_seed, None
        if root is not None:
            # Every row is a valid observation (the worlds not reset report their current one):
            # torchrl keeps the other rows of its input, but transforms see all of them.
            mask = root.reshape(n).cpu().numpy()
        elif nested is not None:
            # Per-agent done flags alone reset nothing (a world resets as a whole).
            mask = np.zeros(n, np.bool_)
        else:
            mask = None
        obs = self._reset_worlds(mask, seed)
        flags = ("done", "terminated", "truncated")
        agents = {k: torch.zeros((n, a, 1), dtype=torch.bool) for k in flags}
        return self._td(obs, agents, {k: torch.zeros((n, 1), dtype=torch.bool) for k in flags})

    def maybe_reset(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Resets the worlds whose root ``"done"`` is set, as ``EnvBase.maybe_reset`` does.

        Same result as the generic path (``_reset`` then a masked merge with ``torch.where``
        over every observation), without the merge and without a second call into the
        core: the step has reset those worlds already and kept every world's observation.
        """
        done = tensordict.get("done", None)
        agents = tensordict.get("agents", None)
        if done is None or agents is None or agents.get("grid", None) is None:
            return super().maybe_reset(tensordict)
        if not done.any():
            return tensordict
        n = self.batch_size[0]
        mask = done.reshape(n).cpu().numpy()
        obs = self._reset_worlds(mask, None)
        keep = torch.from_numpy(~mask).to(self.device)
        # New containers throughout: the input's tensors may be referenced by stored rollouts.
        out = tensordict.apply(lambda x: x)
        out.set(("agents", "grid"), torch.from_numpy(obs["grid"]).to(self.device))
        for k, v in obs["task"].items():
            out.set(("agents", "task", k), torch.from_numpy(v).to(self.device))
        for k in ("done", "terminated", "truncated"):
            out.set(k, torch.zeros_like(tensordict.get(k)))
            flag = agents.get(k, None)
            if flag is not None:
                out.set(("agents", k), flag & keep.view(n, 1, 1))
        return out

    def _set_seed(self, seed: int | None) -> None:
        # The next reset seeds every world (world i: stream i of the seed).
        self._pending_seed = None if seed is None else int(seed) % 2**63
