"""RAD pretraining: PPO on the automata bisimulation game with torchrl (paper §3.2).

The policy plays the game ``RadBisim-v0`` (:class:`~rad_envs.torchrl.bisim.BisimTorchEnv`);
both DFAs of a pair go through one :class:`~rad_envs.torchrl.encoder.RadEncoder` pass, the
value is the distance between their normalised embeddings (eq. 2, no value parameters) and the
policy a linear head on their difference, as in the authors' JAX ``ActorCritic``. The loop is
torchrl's: a ``Collector`` over the native env, ``GAE`` and ``ClipPPOLoss``, with the anchor's
hyperparameters (:class:`PretrainConfig`).

Two exact shortcuts keep it fast without changing what is computed:

- while the parameters are fixed (collection and the advantage pass), embeddings are cached
  by canonical DFA bytes, so each distinct DFA of a rollout is embedded once;
- in the loss, identical DFAs of a minibatch are embedded once (``embed_batch`` deduplicates),
  and the critic reuses the embeddings the actor has just computed in the same loss call.

Run ``rad-envs pretrain --help`` (or ``python -m rad_envs.train.pretrain``).
"""

from __future__ import annotations

import contextlib
import math
import os
import platform
import time
import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn

with warnings.catch_warnings():
    # torchrl 0.15 warns, while importing its collectors, about one of its own classes
    warnings.filterwarnings("ignore", r"Creating \w+ which inherits from WeightUpdaterBase")
    from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from rad_envs import CDFABatch
from rad_envs._extras import pyplot
from rad_envs.batch import DFABatch
from rad_envs.embedding import EmbeddingCache
from rad_envs.embedding.encoder import CONJUNCTION_KEYS, conjunction_arrays, is_conjunction
from rad_envs.torchrl.bisim import BisimTorchEnv
from rad_envs.torchrl.encoder import (
    NODE_FEATURES,
    SYMMETRIC_HEAD_WEIGHT,
    RadEncoder,
    stays,
    task_arrays,
)
from rad_envs.train._update import ppo_update
from rad_envs.train.config import PRETRAIN_SAMPLERS as SAMPLERS  # noqa: F401 (re-exported)
from rad_envs.train.config import PretrainConfig, parse_distribution  # noqa: F401 (re-exported)

# ------------------------------------------------------------------------------ the modules


class PairEmbedding(TensorDictModuleBase):
    """Embeds ``"left"`` and ``"right"`` (task sub-tensordicts) in one encoder pass.

    Writes ``"emb_left"``/``"emb_right"``. Inside :meth:`sharing` (the trainer wraps each loss
    call in it), a second call on the tensordict it has just written reuses those embeddings:
    the critic then uses the actor's, computed with gradients in the same loss call. With
    gradients off and :attr:`cache` set, embeddings come from an exact cache (valid while the
    parameters do not change; the trainer clears it after each update).
    """

    def __init__(self, encoder: RadEncoder) -> None:
        super().__init__()
        self.encoder = encoder
        self.in_keys = ["left", "right"]
        self.out_keys = ["emb_left", "emb_right"]
        self.cache: EmbeddingCache | None = None
        self._share = False
        self._last: torch.Tensor | None = None

    @contextlib.contextmanager
    def sharing(self):
        """Within this context, embeddings written by this module are reused."""
        self._share, self._last = True, None
        try:
            yield
        finally:
            self._share, self._last = False, None

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Adds the embeddings of both sides to ``tensordict``."""
        if self._share and self._last is not None:
            if tensordict.get("emb_left", None) is self._last:
                return tensordict
        K = self.encoder.n_tokens
        left, right = tensordict.get("left"), tensordict.get("right")
        batch: DFABatch | CDFABatch
        if is_conjunction(left):
            # Conjunction games: both sides share the capacities [C, S, K], so one batch.
            bl, lead = conjunction_arrays(left, K)
            br, _ = conjunction_arrays(right, K)
            batch = CDFABatch.from_arrays(
                *(np.concatenate([getattr(bl, k), getattr(br, k)]) for k in CONJUNCTION_KEYS)
            )
            B = len(bl)
        else:
            tl, al, nl, lead = task_arrays(left, K)
            tr, ar, nr, _ = task_arrays(right, K)
            batch = DFABatch(
                np.concatenate([tl, tr]), np.concatenate([al, ar]), np.concatenate([nl, nr])
            )
            B = len(tl)
        if self.cache is not None and not torch.is_grad_enabled():
            z = torch.from_numpy(self.cache(batch)).to(self.encoder.linear_h.weight.device)
        else:
            z = self.encoder.embed_batch(batch)
        z = z.to(tensordict.device or "cpu")
        tensordict.set("emb_left", z[:B].reshape(*lead, -1))
        tensordict.set("emb_right", z[B:].reshape(*lead, -1))
        if self._share:
            self._last = tensordict.get("emb_left")
        return tensordict


class _PolicyHead(nn.Module):
    def __init__(self, encoder: RadEncoder, conjunctions: bool = False) -> None:
        super().__init__()
        self.encoder = encoder
        self.conjunctions = conjunctions  # observations [.., C, S, K]: mask over conjuncts

    def forward(
        self,
        left: torch.Tensor,
        right: torch.Tensor,
        left_t: torch.Tensor | None = None,
        right_t: torch.Tensor | None = None,
    ) -> torch.Tensor:
        if left_t is None:
            return self.encoder.logits(left, right)
        noop = stays(left_t, self.conjunctions) & stays(right_t, self.conjunctions)
        return self.encoder.logits(left, right, noop)


class _ValueHead(nn.Module):
    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        return RadEncoder.value(left, right).unsqueeze(-1)


def make_modules(
    encoder: RadEncoder, noop_mask: bool = False, conjunctions: bool = False
) -> tuple[PairEmbedding, ProbabilisticActor, TensorDictSequential]:
    """The shared embedding module, the actor and the critic of the game.

    With ``noop_mask``, the policy never plays a token that changes neither task
    (:func:`~rad_envs.torchrl.encoder.noop_tokens`); ``conjunctions`` says that the game's
    tasks are conjunctions (observations ``[.., C, S, K]``).
    """
    embed = PairEmbedding(encoder)
    keys = ["emb_left", "emb_right"]
    if noop_mask:
        keys += [("left", "transitions"), ("right", "transitions")]
    head = TensorDictModule(_PolicyHead(encoder, conjunctions), in_keys=keys, out_keys=["logits"])
    actor = ProbabilisticActor(
        TensorDictSequential(embed, head),
        in_keys=["logits"],
        distribution_class=torch.distributions.Categorical,
        distribution_kwargs={"validate_args": False},  # logits are finite by construction
        return_log_prob=True,
    )
    value = TensorDictModule(
        _ValueHead(), in_keys=["emb_left", "emb_right"], out_keys=["state_value"]
    )
    critic = TensorDictSequential(embed, value)
    return embed, actor, critic


# ---------------------------------------------------------------------------------- training


@dataclass
class PretrainResult:
    """What :func:`pretrain` returns."""

    encoder: RadEncoder
    config: PretrainConfig
    curve: list[dict[str, float]] = field(default_factory=list)
    seconds: float = 0.0
    profile: dict[str, float] = field(default_factory=dict)
    load_average: tuple[float, float] = (math.nan, math.nan)  # at the start and the end


CURVE_FIELDS = [
    "update",
    "steps",
    "seconds",
    "steps_per_s",
    "episodes",
    "return_mean",
    "return_mean_last",
    "ep_len_mean",
    "truncated",
    "loss_objective",
    "loss_critic",
    "entropy",
    "cache_hit_rate",
]


def pretrain(
    config: PretrainConfig,
    on_update: Callable[[dict[str, float]], None] | None = None,
) -> PretrainResult:
    """Trains a :class:`RadEncoder` on the bisimulation game; seeded and reproducible.

    Args:
        config: the run's settings.
        on_update: called after each PPO update with that update's row of the learning curve.

    Returns:
        The trained encoder (in eval mode), the learning curve and a time profile.

    The same config gives the same weights (single-threaded torch: ``config.threads``; float
    summation order depends on the thread count).
    """
    config.validate()
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    np.random.seed(config.seed % 2**32)
    sampler = config.make_sampler()
    env = BisimTorchEnv(
        config.num_envs,
        sampler=sampler,
        binary_reward=config.binary_reward,
        max_episode_steps=config.max_episode_steps,
        seed=config.seed,
    )
    if config.init is not None:
        encoder = RadEncoder.load(config.init)
        if encoder.n_tokens > config.n_tokens:
            raise ValueError(
                f"init: the encoder reads {encoder.n_tokens} tokens, more than n_tokens = "
                f"{config.n_tokens}"
            )
        if encoder.n_tokens < config.n_tokens:
            encoder = widen_tokens(encoder, config.n_tokens, config.seed)
        if config.and_node and encoder.and_node is None:
            encoder = encoder.with_and_node(torch.Generator().manual_seed(config.seed))
        if config.symmetric_head and encoder.policy_head_sym is None:
            encoder = encoder.with_symmetric_head()
        encoder.requires_grad_(True).train()
        if config.freeze_encoder:
            # frozen weights: every embedding comes from the Rust kernel, without autograd
            for p in encoder.encoder_parameters():
                p.requires_grad_(False)
    else:
        encoder = RadEncoder(
            config.n_tokens,
            config.encoder_dim,
            config.n_heads,
            and_node=config.and_node,
            symmetric_head=config.symmetric_head,
        )
    embed, actor, critic = make_modules(
        encoder, config.noop_mask, conjunctions=config.max_conjuncts is not None
    )
    loss = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=config.clip_epsilon,
        entropy_bonus=config.entropy_coef > 0,
        entropy_coeff=config.entropy_coef if config.entropy_coef > 0 else None,
        critic_coeff=config.value_coef / 2,
        loss_critic_type="l2",
        normalize_advantage=True,
        clip_value=config.clip_epsilon,
    )
    gae = GAE(gamma=config.gamma, lmbda=config.gae_lambda, value_network=None)
    params = [p for p in encoder.parameters() if p.requires_grad]
    optim = torch.optim.Adam(params, lr=config.lr, eps=config.adam_eps)
    fpb = config.frames_per_batch
    mb_size = fpb // config.minibatches
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(fpb),
        sampler=SamplerWithoutReplacement(),
        batch_size=mb_size,
    )
    embed.cache = EmbeddingCache(encoder)
    collector = Collector(
        env,
        actor,
        frames_per_batch=fpb,
        total_frames=config.updates * fpb,
        device="cpu",
        auto_register_policy_transforms=False,  # the policy is not recurrent
    )
    result = PretrainResult(encoder=encoder, config=config)
    load_start = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    prof = {"collect": 0.0, "advantage": 0.0, "loss_forward": 0.0, "backward_step": 0.0}
    returns: deque[float] = deque(maxlen=fpb)  # the anchor logs a window of this many
    start = time.perf_counter()
    t_mark = start
    steps = 0
    for update, data in enumerate(collector):
        t0 = time.perf_counter()
        prof["collect"] += t0 - t_mark
        steps += data.numel()
        data = data.exclude("emb_left", "emb_right")  # recomputed with gradients in the loss
        with torch.no_grad():
            critic(data)
            critic(data["next"])
            data = data.exclude("emb_left", "emb_right")
            data["next"] = data["next"].exclude("emb_left", "emb_right")
            if not config.bootstrap_truncated:
                data["next", "terminated"] = data["next", "done"].clone()
            gae(data)
        hit_rate = embed.cache.hit_rate
        embed.cache.clear()
        embed.cache.reset_stats()
        t1 = time.perf_counter()
        prof["advantage"] += t1 - t0
        done = data["next", "done"].squeeze(-1)
        ep_returns = data["next", "episode_return"].squeeze(-1)[done]
        ep_lengths = data["next", "episode_length"].squeeze(-1)[done].float()
        returns.extend(ep_returns.tolist())
        buffer.empty()
        buffer.extend(data.reshape(-1))
        minibatches = (buffer.sample() for _ in range(config.epochs * config.minibatches))
        logs = ppo_update(
            loss,
            minibatches,
            optim,
            params,
            config.max_grad_norm,
            context=embed.sharing,
            prof=prof,
        )
        collector.update_policy_weights_()
        t_mark = time.perf_counter()
        elapsed = t_mark - start
        row = {
            "update": update + 1,
            "steps": steps,
            "seconds": round(elapsed, 3),
            "steps_per_s": steps / elapsed,
            "episodes": int(done.sum()),
            "return_mean": float(ep_returns.mean()) if len(ep_returns) else math.nan,
            "return_mean_last": float(np.mean(returns)) if returns else math.nan,
            "ep_len_mean": float(ep_lengths.mean()) if len(ep_lengths) else math.nan,
            # the share of this update's ended episodes that ran into max_episode_steps
            "truncated": float(data["next", "truncated"].squeeze(-1)[done].float().mean())
            if len(ep_lengths)
            else math.nan,
            "loss_objective": logs["loss_objective"],
            "loss_critic": logs["loss_critic"],
            "entropy": logs["entropy"] if config.entropy_coef > 0 else _entropy(data),
            "cache_hit_rate": hit_rate,
        }
        result.curve.append(row)
        if on_update is not None:
            on_update(row)
    collector.shutdown()
    prof["other"] = (time.perf_counter() - start) - sum(prof.values())
    result.seconds = time.perf_counter() - start
    result.profile = prof
    load_end = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    result.load_average = (load_start, load_end)
    encoder.eval()
    return result


def widen_tokens(encoder: RadEncoder, n_tokens: int, seed: int) -> RadEncoder:
    """A copy of ``encoder`` for a larger alphabet, to start training on it from.

    Every sampler treats tokens symmetrically (each step shuffles them), so a learned token's
    input column of ``linear_e`` and its row of the policy head are a fitting start for a new
    token: new token ``j`` copies old token ``j mod K`` plus a little noise (1% of that
    column's scale) that breaks the tie between the copies.
    """
    c = encoder.config
    k, g = c.n_tokens, torch.Generator().manual_seed(seed)
    out = RadEncoder(**asdict(replace(c, n_tokens=n_tokens)))
    state = {key: v.detach().clone() for key, v in encoder.state_dict().items()}
    nf = NODE_FEATURES
    w = state["linear_e.weight"]  # [hidden, nf + K + nf]: [h_src, tokens, h_tgt]
    src = [j % k for j in range(n_tokens)]
    tok = w[:, nf : nf + k][:, src]
    tok[:, k:] += 0.01 * tok[:, k:].std() * torch.randn(tok[:, k:].shape, generator=g)
    state["linear_e.weight"] = torch.cat([w[:, :nf], tok, w[:, nf + k :]], dim=1)
    for name in ("policy_head.weight", SYMMETRIC_HEAD_WEIGHT):  # a row per token
        if name in state:
            rows = state[name][src]
            rows[k:] += 0.01 * rows[k:].std() * torch.randn(rows[k:].shape, generator=g)
            state[name] = rows
    state["policy_head.bias"] = state["policy_head.bias"][src]
    out.load_state_dict(state)
    return out


def _entropy(data: TensorDictBase) -> float:
    # Entropy of the behaviour policy on the collected batch (logits stored by the actor).
    logits = data.get("logits", None)
    if logits is None:
        return math.nan
    return float(torch.distributions.Categorical(logits=logits).entropy().mean())


# ---------------------------------------------------------------------------------- outputs


def save_run(result: PretrainResult, output: str | os.PathLike, command: str) -> dict[str, Path]:
    """Writes the encoder (safetensors + JSON) and the learning curve's plot (PNG).

    The curve's numbers go to the run log (:class:`rad_envs.train.loggers.RunLog`).
    """
    out = Path(output)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "weights": out / "rad_encoder.safetensors",
        "config": out / "rad_encoder.json",
        "plot": out / "learning_curve.png",
    }
    last = result.curve[-1] if result.curve else {}
    metadata = {
        "trained_by": command,
        "pretrain_config": asdict(result.config),
        "steps": last.get("steps"),
        "seconds": round(result.seconds, 1),
        "final_return_mean": last.get("return_mean_last"),
        "profile_seconds": {k: round(v, 1) for k, v in result.profile.items()},
        "torch": torch.__version__,
        "machine": f"{platform.machine()}, {os.cpu_count()} cpus",
        "load_average_start_end": [round(x, 2) for x in result.load_average],
    }
    result.encoder.save(paths["weights"], metadata=metadata)
    plot_curve(result.curve, paths["plot"], title=f"RAD pretraining ({result.config.sampler})")
    return paths


def plot_curve(curve: list[dict[str, float]], path: str | os.PathLike, title: str = "") -> None:
    """A PNG of the mean return (window of the last episodes) and the losses against steps."""
    plt = pyplot("torchrl", "plot_curve")

    steps = [r["steps"] for r in curve]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    axes[0].plot(steps, [r["return_mean_last"] for r in curve], label="mean return")
    axes[0].plot(steps, [r["ep_len_mean"] / 10 for r in curve], label="episode length / 10")
    axes[0].set_xlabel("env steps")
    axes[0].legend()
    axes[0].grid(alpha=0.3)
    axes[1].plot(steps, [r["loss_objective"] for r in curve], label="policy loss")
    axes[1].plot(steps, [r["loss_critic"] for r in curve], label="value loss")
    axes[1].set_xlabel("env steps")
    axes[1].legend()
    axes[1].grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


__all__ = [
    "PretrainResult",
    "make_modules",
    "pretrain",
    "save_run",
]
