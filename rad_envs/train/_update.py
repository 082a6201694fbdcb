"""The PPO update shared by every trainer here: clipped-loss steps over a stream of minibatches."""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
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


@dataclass(frozen=True)
class ClipPPO:
    """torchrl's ``ClipPPOLoss`` (0.15) maths on plain tensors.

    For one categorical action, the l2 critic loss and mean reduction
    (docs/benchmarks.md, the faster loop).

    The same terms as the torchrl module the trainers configure (their losses and gradients are
    checked against it by the tests) without its tensordict machinery and logging terms, which
    cost more than the maths on these small networks:

    - ``loss_objective``: ``-mean(min(r·A, clip(r, 1-ε, 1+ε)·A))`` with ``r = π(a)/π_old(a)``
      (the clip is applied to ``log r``, as torchrl does);
    - ``loss_entropy``: ``-entropy_coef · mean(H(π))`` (only with ``entropy_bonus``);
    - ``loss_critic``: ``value_coef · mean((V - V_target)²)``, with ``clip_value`` the larger
      of that error and the error of ``V_old + clip(V - V_old, ±ε)``.

    With ``normalize_advantage``, the minibatch's advantages are standardised first (mean, and
    the unbiased standard deviation floored at float32's resolution, as torchrl).
    """

    clip_epsilon: float
    entropy_coef: float
    value_coef: float
    entropy_bonus: bool = True
    normalize_advantage: bool = False
    clip_value: bool = False

    def __call__(
        self,
        logits: torch.Tensor,
        value: torch.Tensor,
        action: torch.Tensor,
        old_log_prob: torch.Tensor,
        advantage: torch.Tensor,
        value_target: torch.Tensor,
        old_value: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """The loss terms (scalars) and the detached mean ``entropy``.

        Shapes: ``logits [*B, n]``, ``action`` and ``old_log_prob`` ``[*B]``, ``value``,
        ``advantage``, ``value_target`` and ``old_value`` ``[*B, 1]``.
        """
        if self.normalize_advantage and advantage.numel() > 1:
            eps = torch.finfo(torch.float).resolution
            advantage = (advantage - advantage.mean()) / advantage.std().clamp_min(eps)
        log_pmf = logits - logits.logsumexp(-1, keepdim=True)  # Categorical(logits).logits
        log_prob = log_pmf.gather(-1, action.long().unsqueeze(-1))
        log_weight = log_prob - old_log_prob.unsqueeze(-1)
        gain1 = log_weight.exp() * advantage
        lo, hi = math.log1p(-self.clip_epsilon), math.log1p(self.clip_epsilon)
        gain2 = log_weight.clamp(lo, hi).exp() * advantage
        gain = torch.stack([gain1, gain2], -1).min(dim=-1).values
        out = {"loss_objective": -gain.mean()}
        if self.entropy_bonus:
            probs = log_pmf.softmax(-1)
            floor = torch.finfo(log_pmf.dtype).min
            entropy = -(log_pmf.clamp(min=floor) * probs).sum(-1)
            out["entropy"] = entropy.detach().mean()
            out["loss_entropy"] = -self.entropy_coef * entropy.mean()
        err = (value_target - value).pow(2)
        if self.clip_value:
            if old_value is None:
                raise ValueError("old_value: clip_value needs the batch's values")
            step = (value - old_value).clamp(-self.clip_epsilon, self.clip_epsilon)
            err = torch.maximum(err, (value_target - (old_value + step)).pow(2))
        out["loss_critic"] = self.value_coef * err.mean()
        return out


def two_heads(
    x: torch.Tensor, a: torch.nn.Sequential, b: torch.nn.Sequential
) -> tuple[torch.Tensor, torch.Tensor]:
    """``a(x), b(x)`` for two MLP heads that start with a ``Linear`` on the same features.

    Both first layers run as one matmul (their weights stacked), so the features are read once
    and their gradient comes out of one matmul instead of two summed: the same maths as
    calling the heads one by one (equal to float rounding), cheaper on the wide features of
    the trainers' trunks.
    """
    first_a, first_b = a[0], b[0]
    weight = torch.cat([first_a.weight, first_b.weight])
    bias = torch.cat([first_a.bias, first_b.bias])
    h_a, h_b = torch.nn.functional.linear(x, weight, bias).split(
        [first_a.out_features, first_b.out_features], -1
    )
    return a[1:](h_a), b[1:](h_b)


def next_values(
    values: torch.Tensor, done: torch.Tensor, value_of: Callable[[torch.Tensor], torch.Tensor]
) -> torch.Tensor:
    """The values of a batch's next observations from those of its observations.

    ``values`` ``[N, T, ...]`` are of the observations each step acted on; ``done`` ``[N, T,
    1]`` the steps that ended an episode. Within a batch the next observation of a step that
    did not end an episode is the one the next step acted on, so its value is that step's;
    ``value_of(mask)`` (``mask`` ``bool [N, T]``) computes the others, the ended steps' final
    observations and the last step's, in the order of ``values[mask]``. The same values as
    the critic over every next observation (to float rounding: other batch sizes), for a
    fraction of the passes.
    """
    out = torch.empty_like(values)
    out[:, :-1] = values[:, 1:]
    need = done.reshape(done.shape[:2]).clone()
    need[:, -1] = True
    out[need] = value_of(need)
    return out


def minibatch_indices(n: int, size: int, epochs: int) -> Iterator[torch.Tensor]:
    """``epochs`` shuffles of ``range(n)`` (``torch.randperm``, torch's global RNG), each cut
    into ``n // size`` slices of ``size``: what torchrl's ``SamplerWithoutReplacement`` gives
    over a buffer of ``n`` emptied and refilled every batch, with the same random draws (it
    draws the next permutation as soon as one is used up, so one more than it uses).
    """  # noqa: D205
    perm = torch.randperm(n)
    for _ in range(epochs):
        for k in range(n // size):
            yield perm[k * size : (k + 1) * size]
        perm = torch.randperm(n)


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


class DirectRollout:
    """What the trainers' fast rollouts share (``letter.FastRollout``,
    ``buttons_rooms.FastRollout``): they step an env's Rust engine and run the actor's
    networks directly, and carry the observation the next batch starts from.
    """  # noqa: D205

    def __init__(
        self,
        env: Any,
        agent: Any,
        steps: int,
        device: torch.device | str = "cpu",
        cache: Any = None,
    ) -> None:
        self.env, self.agent, self.steps = env, agent, steps
        self.device = torch.device(device)
        #: The frozen encoder's embedding cache (None: the policy embeds the raw tasks).
        self.cache = cache
        #: The observation the next step acts on (None: reset the env first), as Rollout's.
        self.carry: TensorDictBase | None = None

    def _task(self, task: dict[str, Any], shape: list[int]) -> Any:
        # the observation's tasks (numpy arrays of batch ``shape``) as the actor reads them:
        # the frozen embeddings, or the arrays as a tensordict
        if self.cache is not None:
            return torch.from_numpy(self.cache(task))
        from tensordict import TensorDict

        return TensorDict({k: torch.from_numpy(v) for k, v in task.items()}, shape)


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
