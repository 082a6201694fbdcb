"""The PPO update shared by every trainer here: clipped-loss steps over a stream of minibatches."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterable
from typing import Any

import torch
from tensordict import TensorDictBase

#: Loss terms added up, in this order, when the loss returns them.
LOSS_TERMS = ("loss_objective", "loss_critic", "loss_entropy")


def ppo_update(
    loss: Callable[[TensorDictBase], TensorDictBase],
    minibatches: Iterable[TensorDictBase],
    optim: torch.optim.Optimizer,
    params: list[torch.nn.Parameter],
    max_grad_norm: float,
    *,
    context: Callable[[], Any] = contextlib.nullcontext,
    prof: dict[str, float] | None = None,
) -> dict[str, float]:
    """One gradient step per minibatch (summed loss terms, global-norm clipping).

    Args:
        loss: a torchrl PPO loss module.
        minibatches: the minibatches, in order (epochs × minibatches of them).
        optim: the optimiser over ``params``.
        params: the parameters whose global gradient norm is clipped.
        max_grad_norm: the bound of that norm.
        context: entered around each loss call (e.g. a trunk's sharing context).
        prof: if given, its ``"loss_forward"`` and ``"backward_step"`` accumulate seconds.

    Returns:
        The mean ``loss_objective``, ``loss_critic`` and ``entropy`` over the minibatches (an
        entry the loss does not report stays 0).
    """
    logs = {"loss_objective": 0.0, "loss_critic": 0.0, "entropy": 0.0}
    n = 0
    for mb in minibatches:
        t0 = time.perf_counter()
        with context():
            out = loss(mb)
        keys = out.keys()
        total = out["loss_objective"]
        for k in LOSS_TERMS[1:]:
            if k in keys:
                total = total + out[k]
        t1 = time.perf_counter()
        optim.zero_grad(set_to_none=True)
        total.backward()
        torch.nn.utils.clip_grad_norm_(params, max_grad_norm)
        optim.step()
        if prof is not None:
            prof["loss_forward"] += t1 - t0
            prof["backward_step"] += time.perf_counter() - t1
        for k in logs:
            if k in keys:
                logs[k] += float(out[k].detach())
        n += 1
    return {k: v / max(n, 1) for k, v in logs.items()}


def adam(
    params: list[torch.nn.Parameter], lr: float, eps: float, *, fused: bool = True
) -> torch.optim.Adam:
    """The trainers' Adam, by default torch's fused kernel (one pass over every parameter).

    The same update rule as the per-tensor loop (``fused=False``, the old path), equal within
    float rounding, and several times faster per step at these networks' sizes
    (docs/benchmarks.md).
    """
    return torch.optim.Adam(params, lr=lr, eps=eps, fused=fused)


class Rollout:
    """``steps`` steps of a batched torchrl env under a policy per call, carrying the last
    observation over (what torchrl's single-process ``Collector`` does, without its
    bookkeeping), so that a checkpoint can save and restore the carry exactly.

    Each call returns a tensordict of batch ``[*env.batch_size, steps]`` (time last, as the
    collector's), actions sampled (``ExplorationType.RANDOM``), without gradients; ended envs
    are reset by ``env.step_and_maybe_reset``. The env steps on the CPU, the policy on
    ``device`` (see :func:`act`).
    """  # noqa: D205

    def __init__(
        self,
        env: Any,
        policy: Callable[[TensorDictBase], Any],
        steps: int,
        device: torch.device | str = "cpu",
    ) -> None:
        self.env, self.policy, self.steps = env, policy, steps
        self.device = torch.device(device)
        #: The observation the next step acts on (None: reset the env first).
        self.carry: TensorDictBase | None = None

    @torch.no_grad()
    def __call__(self) -> TensorDictBase:
        """One batch of ``steps`` steps of every env."""
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        td = self.env.reset() if self.carry is None else self.carry
        out = []
        with set_exploration_type(ExplorationType.RANDOM):
            for _ in range(self.steps):
                td = act(self.policy, td, self.device)
                stepped, td = self.env.step_and_maybe_reset(td)
                out.append(stepped)
        self.carry = td
        return torch.stack(out, dim=len(self.env.batch_size))


def act(
    policy: Callable[[TensorDictBase], Any], td: TensorDictBase, device: torch.device
) -> TensorDictBase:
    """``policy`` on ``td`` (an env's CPU observation) on ``device``, the result on the CPU.

    On the CPU both moves are no-ops and the policy writes into ``td``; the code path is the
    same on every device.
    """
    return policy(td.to(device)).to("cpu")


def check_device(device: str) -> None:
    """Raises ``ValueError`` unless ``device`` names a torch device this machine has."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"device: not a torch device: {device!r}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device: {device!r}, but torch sees no CUDA device here")
