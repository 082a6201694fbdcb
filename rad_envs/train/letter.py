"""PPO on LetterWorld conditioned on a RAD task embedding (torchrl), the papers' policy side.

A policy sees the agent-centred grid and its task DFA and must make the DFA accept. The task
reaches the policy in one of four ways (``LetterPPOConfig.encoder``), everything else equal:

- ``"frozen"``: the pretrained encoder, frozen, through the
  :class:`~rad_envs.torchrl.embedding.RadEmbedding` transform (embeddings cached by canonical
  bytes, so the policy only ever sees 32-d vectors);
- ``"scratch"``: the same GATv2 encoder, randomly initialised and trained end to end with PPO;
- ``"finetune"``: the pretrained encoder, trained further end to end;
- ``"no_task"``: no task information at all (the grid only), the floor of the comparison.

With a ``compositional_*`` task class the tasks are conjunctions of DFAs
(:class:`~rad_envs.CDFA`), embedded at the encoder's AND node (``docs/compositional.md``): the
frozen and fine-tuned encoders must have one, and the scratch encoder gets one.

The network follows LTL2Action / cDFA: a 2×2 CNN 16-32-64 over the grid,
concatenated with the 32-d task embedding, an actor MLP 64-64-64 and a critic 64-64 (tanh). PPO
is a one-process rollout (:class:`FastRollout`, the same batches as torchrl's ``Collector``
without its per-step machinery, with a carry that checkpoints save; torchrl's multi-process
collectors with ``collectors > 1``) + torchrl's ``GAE`` + ``ClipPPOLoss``'s terms (computed as
plain tensor ops by :class:`~rad_envs.train._update.ClipPPO`) with the cDFA LetterWorld settings
(16 envs × 128 steps, 4 epochs, minibatch 256, lr 3e-4, γ 0.94, λ 0.95, clip
0.2, entropy 0.01; both in ``docs/semantics.md#training-hyperparameters``). Tasks are RAD DFAs
over the world's 12 letters (``gym.make("RadLetter-v0")``'s world and task sampler; the
default shipped encoder, rad-12, reads 12 tokens) with at most 10 states.

Evaluation runs the stochastic policy for one episode in each of ``eval_episodes`` envs on the
training map with tasks from streams the training envs never use; success means the task DFA
accepted before the time limit.
"""

from __future__ import annotations

import contextlib
import csv
import functools
import json
import math
import os
import platform
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn

with warnings.catch_warnings():
    # torchrl 0.15 warns, while importing its collectors, about one of its own classes
    warnings.filterwarnings("ignore", r"Creating \w+ which inherits from WeightUpdaterBase")
    from torchrl.collectors import Collector, MultiSyncCollector
    from torchrl.collectors.distributed import DistributedCollector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE
from torchrl.weight_update import SharedMemWeightSyncScheme

from rad_envs._extras import pyplot, require
from rad_envs.embedding import EmbeddingCache, Encoder
from rad_envs.embedding.encoder import SHIPPED
from rad_envs.torchrl.embedding import RadEmbedding
from rad_envs.torchrl.encoder import RadEncoder
from rad_envs.torchrl.letter import LetterTorchEnv
from rad_envs.train import checkpoint as ckpt
from rad_envs.train._embed import CachedEmbedding
from rad_envs.train._update import (
    ClipPPO,
    DirectRollout,
    Rollout,
    act,
    adam,
    minibatch_indices,
    next_values,
    ppo_update,
)
from rad_envs.train.config import (  # noqa: F401 (re-exported)
    ENCODER_MODES,
    LETTER_SAMPLERS,
    LetterPPOConfig,
    PPOConfig,
    pretrained_path,
)

#: Task families: training uses ``LetterPPOConfig.sampler``; the rest are out of distribution.
SAMPLERS = LETTER_SAMPLERS


def ood_families(config: LetterPPOConfig) -> list[str]:
    """The task classes a finished run is evaluated on: every single-DFA class, and with
    conjunction training every compositional class too (a policy trained on single DFAs has
    an encoder without AND node, which embeds no conjunction).
    """  # noqa: D205
    return [f for f in SAMPLERS if config.conjunctions or not f.startswith("compositional_")]


#: Evaluation envs draw tasks from streams ``seed, EVAL_STREAM + i``; training envs use ``i``.
EVAL_STREAM = 1 << 40


# ------------------------------------------------------------------------------ the modules


class Trunk(TensorDictModuleBase):
    """The shared part of actor and critic: ``"features"`` from ``"grid"`` and the task.

    The task is ``"task_embedding"`` (frozen mode: written by the env's transform) or the
    ``"task"`` sub-tensordict, embedded by a trainable :class:`RadEncoder`. Without gradients
    those embeddings come from an exact cache, emptied whenever the weights change
    (:meth:`RadEncoder.fingerprint`), so collection and evaluation embed each distinct DFA
    once per update. Inside :meth:`sharing` (each loss call), a second call on the tensordict
    it has just written reuses the features: the critic uses the actor's, with their
    gradients, as LTL2Action's shared-body actor-critic does.
    """

    def __init__(
        self,
        channels: int,
        grid_size: int,
        encoder: RadEncoder | None,
        use_task: bool = True,
    ) -> None:
        super().__init__()
        self.cnn = GridFeatures(channels, grid_size)
        self.encoder = encoder
        #: False: the task is read (so every mode's batches hold the same keys) but not used.
        self.use_task = use_task
        frozen = encoder is None and use_task
        self.in_keys = ["grid", "task_embedding" if frozen else "task"]
        self.out_keys = ["features"]
        task_dim = 0 if not use_task else 32 if encoder is None else encoder.encoder_dim
        self.out_dim = self.cnn.out_dim + task_dim
        self._embed = None if encoder is None else CachedEmbedding(encoder)
        self.cache = None if self._embed is None else self._embed.cache
        self._share = False
        self._last: torch.Tensor | None = None

    @contextlib.contextmanager
    def sharing(self):
        """Within this context, features written by this module are reused."""
        self._share, self._last = True, None
        try:
            yield
        finally:
            self._share, self._last = False, None

    def embed(self, task: Any) -> torch.Tensor:
        """Embeddings ``float32 [*batch, dim]`` of a ``"task"`` sub-tensordict."""
        return self._embed(task)

    def features(self, grid: torch.Tensor, task: Any) -> torch.Tensor:
        """``float32 [*batch, out_dim]`` from a grid and the task (an embedding in frozen
        mode, else a ``"task"`` sub-tensordict).
        """  # noqa: D205
        if not self.use_task:
            return self.cnn(grid)
        z = task if self.encoder is None else self.embed(task).to(grid.device)
        return torch.cat([self.cnn(grid), z], -1)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Adds ``"features"`` (``float32 [*batch, out_dim]``)."""
        if self._share and self._last is not None:
            if tensordict.get("features", None) is self._last:
                return tensordict
        x = self.features(tensordict.get("grid"), tensordict.get(self.in_keys[1]))
        tensordict.set("features", x)
        if self._share:
            self._last = x
        return tensordict


def _init_linear(m: nn.Module) -> None:
    # LTL2Action's init: normal rows scaled to unit norm, zero bias.
    if isinstance(m, nn.Linear):
        with torch.no_grad():
            m.weight.normal_(0, 1)
            m.weight.mul_(1 / m.weight.pow(2).sum(1, keepdim=True).sqrt())
            if m.bias is not None:
                m.bias.zero_()


class GridFeatures(nn.Module):
    """LTL2Action's LetterWorld CNN: three 2×2 convolutions (16, 32, 64 channels), flattened."""

    def __init__(self, channels: int, grid_size: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(channels, 16, 2),
            nn.ReLU(),
            nn.Conv2d(16, 32, 2),
            nn.ReLU(),
            nn.Conv2d(32, 64, 2),
            nn.ReLU(),
            nn.Flatten(),
        )
        self.out_dim = 64 * (grid_size - 3) ** 2

    def forward(self, grid: torch.Tensor) -> torch.Tensor:
        """``uint8 [*B, C, G, G]`` → ``float32 [*B, out_dim]``."""
        lead = grid.shape[:-3]
        x = self.net(grid.reshape(-1, *grid.shape[-3:]).float())
        return x.reshape(*lead, -1)


def _actor_head(d: int, n_actions: int) -> nn.Module:
    net = nn.Sequential(
        nn.Linear(d, 64),
        nn.ReLU(),
        nn.Linear(64, 64),
        nn.ReLU(),
        nn.Linear(64, 64),
        nn.ReLU(),
        nn.Linear(64, n_actions),
    )
    net.apply(_init_linear)
    return net


def _critic_head(d: int) -> nn.Module:
    net = nn.Sequential(nn.Linear(d, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, 1))
    net.apply(_init_linear)
    return net


@dataclass
class LetterAgent:
    """The policy and value networks of a run, sharing one :class:`Trunk`."""

    actor: ProbabilisticActor
    critic: TensorDictSequential
    trunk: Trunk
    params: list[nn.Parameter]
    #: Every trained module once (``trunk``, ``policy``, ``value``): its ``state_dict`` is the
    #: agent's weights, as :func:`save_agent` writes them.
    network: nn.ModuleDict


def make_agent(
    config: LetterPPOConfig,
    channels: int,
    encoder: RadEncoder | None = None,
) -> LetterAgent:
    """The actor and critic for ``config`` (an env with ``channels`` grid planes).

    In ``"frozen"`` mode they read ``"task_embedding"``, written by the env's
    :class:`RadEmbedding` transform; in ``"no_task"`` mode only the grid; otherwise the trunk
    embeds ``"task"`` with ``encoder`` (default: ``config.pretrained`` for ``"finetune"``, a
    fresh one drawn from torch's global RNG for ``"scratch"``, with an AND node for
    conjunction tasks), trained with the rest.
    """
    if encoder is None and config.encoder in ("finetune", "scratch"):
        if config.encoder == "finetune":
            encoder = pretrained_encoder(RadEncoder, config)
        else:
            encoder = RadEncoder(config.n_letters, and_node=config.conjunctions)
    if encoder is not None:
        encoder.train().requires_grad_(True)
    trunk = Trunk(channels, config.grid_size, encoder, use_task=config.encoder != "no_task")
    head = TensorDictModule(
        _actor_head(trunk.out_dim, 4), in_keys=["features"], out_keys=["logits"]
    )
    value = TensorDictModule(
        _critic_head(trunk.out_dim), in_keys=["features"], out_keys=["state_value"]
    )
    params = list(trunk.cnn.parameters()) + list(head.parameters()) + list(value.parameters())
    if encoder is not None:
        params += encoder.encoder_parameters()
    actor = ProbabilisticActor(
        TensorDictSequential(trunk, head),
        in_keys=["logits"],
        distribution_class=torch.distributions.Categorical,
        distribution_kwargs={"validate_args": False},  # logits are finite by construction
        return_log_prob=True,
    )
    network = nn.ModuleDict({"trunk": trunk, "policy": head.module, "value": value.module})
    return LetterAgent(actor, TensorDictSequential(trunk, value), trunk, params, network)


def pretrained_encoder(cls: Any, config: LetterPPOConfig) -> Any:
    """``config.pretrained`` (shipped or a file) over ``config.n_letters`` tokens, as ``cls``
    (:class:`~rad_envs.embedding.Encoder` or :class:`RadEncoder`).
    """  # noqa: D205
    if config.pretrained in SHIPPED:
        return cls.pretrained(config.pretrained, n_tokens=config.n_letters)
    enc = cls.load(pretrained_path(config.pretrained))
    if enc.n_tokens > config.n_letters:
        meta = getattr(enc, "metadata", None)
        enc = enc.restricted(config.n_letters)
        if meta is not None:
            enc.metadata = meta
    if isinstance(enc, RadEncoder):
        enc.requires_grad_(False).eval()
    return enc


def save_agent(agent: LetterAgent, config: LetterPPOConfig, path: str | os.PathLike) -> None:
    """Writes the agent's weights (safetensors) and its config (JSON beside it)."""
    save_file = require("safetensors.torch", "torchrl", "save_agent").save_file
    path = Path(path)
    state = {k: v.detach().contiguous() for k, v in agent.network.state_dict().items()}
    save_file(state, str(path))
    path.with_suffix(".json").write_text(json.dumps({"config": asdict(config)}, indent=1))


def load_agent(path: str | os.PathLike) -> tuple[LetterAgent, LetterPPOConfig]:
    """The agent and config :func:`save_agent` wrote (frozen mode: ``config.pretrained``)."""
    load_file = require("safetensors.torch", "torchrl", "load_agent").load_file
    path = Path(path)
    for p in (path, path.with_suffix(".json")):
        if not p.is_file():
            raise FileNotFoundError(
                f"path: no such file {p} (load_agent needs the weights and the JSON)"
            )
    meta = json.loads(path.with_suffix(".json").read_text())
    config = LetterPPOConfig(**meta["config"])
    channels = load_file(str(path))["trunk.cnn.net.0.weight"].shape[1]
    encoder = None
    if config.encoder in ("finetune", "scratch"):
        has_and = any(k.startswith("trunk.encoder.and_node.") for k in load_file(str(path)))
        encoder = RadEncoder(config.n_letters, and_node=has_and)
    agent = make_agent(config, channels, encoder)
    agent.network.load_state_dict(load_file(str(path)))
    return agent, config


class _EmbedTask(TensorDictModuleBase):
    # The frozen-mode transform as a module, for observations straight from the env.
    def __init__(self, cache: EmbeddingCache) -> None:
        super().__init__()
        self.cache = cache
        self.in_keys = ["task"]
        self.out_keys = ["task_embedding"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set("task_embedding", torch.from_numpy(self.cache(tensordict.get("task"))))
        return tensordict


def observation_policy(
    agent: LetterAgent,
    cache: EmbeddingCache | None = None,
    config: LetterPPOConfig | None = None,
):
    """The actor as a module reading raw observations (``"grid"``, ``"task"``).

    In frozen mode it embeds the task first (``cache``: default a new one for the run's
    encoder, ``config.pretrained`` over ``config.n_letters`` letters; without ``config``, the
    defaults); use it where no :class:`RadEmbedding` transform sits in front, e.g. with
    :func:`rad_envs.rerun.record`.
    """
    if agent.trunk.encoder is not None or not agent.trunk.use_task:
        return agent.actor
    if cache is None:
        c = config if config is not None else LetterPPOConfig()
        cache = EmbeddingCache(pretrained_encoder(Encoder, c))
    embed = _EmbedTask(cache)
    return TensorDictSequential(embed, agent.actor)


# ------------------------------------------------------------------------------------- envs


def make_env(
    config: LetterPPOConfig,
    num_envs: int,
    *,
    first_index: int = 0,
    family: str | None = None,
    cache: EmbeddingCache | None = None,
) -> LetterTorchEnv | TransformedEnv:
    """A LetterWorld batch for ``config``: the run's map (its seed) and tasks from streams
    ``first_index..first_index + num_envs`` of that seed; in frozen mode with the embedding
    transform (``cache``: share one :class:`EmbeddingCache`; default a new one of
    ``config.pretrained``).
    """  # noqa: D205
    env = LetterTorchEnv(
        num_envs,
        n_letters=config.n_letters,
        grid_size=config.grid_size,
        max_episode_steps=config.max_episode_steps,
        sampler=config.make_sampler(family),
        first_index=first_index,
    )
    env.set_seed(config.seed)
    if config.encoder == "frozen":
        if cache is None:  # the run's encoder (RadEmbedding's default is the default one)
            cache = EmbeddingCache(pretrained_encoder(Encoder, config))
        return TransformedEnv(env, RadEmbedding(["task"], ["task_embedding"], cache=cache))
    return env


def gym_env_kwargs(config: LetterPPOConfig) -> dict[str, Any]:
    """Options of ``gym.make("RadLetter-v0")`` for an agent trained with ``config``: its world,
    its task sampler and the evaluation task streams (reset it with ``config.seed`` to get the
    training map), e.g. for :func:`rad_envs.rerun.record`.
    """  # noqa: D205
    return {
        "n_letters": config.n_letters,
        "grid_size": config.grid_size,
        "max_episode_steps": config.max_episode_steps,
        "sampler": config.make_sampler(),
        "env_index": EVAL_STREAM,
    }


def _worker_env(config: LetterPPOConfig, num_envs: int, first_index: int):
    # Top level, so that a multi-process collector can pickle it.
    return make_env(config, num_envs, first_index=first_index)


def make_collector(
    config: LetterPPOConfig, agent: LetterAgent, cache: EmbeddingCache | None = None
) -> Collector | MultiSyncCollector:
    """The collector of a run: torchrl's ``Collector`` (one process), ``MultiSyncCollector``
    (``config.collectors`` worker processes, each stepping ``num_envs / collectors`` envs of the
    same map) or, with ``config.distributed``, :func:`make_distributed_collector`.
    """  # noqa: D205
    fpb = config.frames_per_batch
    total = config.updates * fpb
    if config.collectors == 1 and config.distributed is None:
        return Collector(
            make_env(config, config.num_envs, cache=cache),
            agent.actor,
            frames_per_batch=fpb,
            total_frames=total,
            device="cpu",
            auto_register_policy_transforms=False,  # the policy is not recurrent
        )
    if config.distributed is not None:
        return make_distributed_collector(
            config, agent, config.collectors, launcher=config.distributed
        )
    per = config.num_envs // config.collectors
    fns = [functools.partial(_worker_env, config, per, w * per) for w in range(config.collectors)]
    return MultiSyncCollector(
        fns,
        agent.actor,
        frames_per_batch=fpb,
        total_frames=total,
        device="cpu",
        cat_results="stack",
        # workers keep their own copy of the weights and take new ones at each update
        weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)},
    )


def make_distributed_collector(
    config: LetterPPOConfig,
    agent: LetterAgent,
    num_workers: int,
    *,
    launcher: str = "mp",
    tcp_port: int | None = None,
    backend: str = "gloo",
    slurm_kwargs: dict | None = None,
) -> DistributedCollector:
    """A torchrl ``DistributedCollector`` over ``num_workers`` nodes, each stepping
    ``num_envs / num_workers`` envs of the run's map with tasks from its own streams (node
    ``w``: streams ``w * per ..``).

    Synchronous: every batch stacks one sub-batch per node, all collected with the weights sent
    by the last ``update_policy_weights_()``, as PPO needs (``DistributedSyncCollector`` does
    not wait for them). ``launcher``: ``"mp"`` (nodes are processes on this machine),
    ``"submitit"`` (SLURM jobs; needs ``submitit``) or ``"submitit_delayed"`` (nodes started on
    other machines, see benchmarks/README.md). ``tcp_port``: the rendezvous port (default: env
    ``TCP_PORT`` or 10003); the collector also uses ``tcp_port + 1`` and ``tcp_port + 2``.
    Action sampling on the nodes is not reproducible (torchrl 0.15's ``set_seed`` is broken
    for this collector); the envs are, through the config's seed.
    """  # noqa: D205
    if config.num_envs % num_workers:
        raise ValueError(f"num_workers: must divide num_envs = {config.num_envs}")
    per = config.num_envs // num_workers
    fpb = config.frames_per_batch
    fns = [functools.partial(_worker_env, config, per, w * per) for w in range(num_workers)]
    return DistributedCollector(
        fns,
        agent.actor,
        frames_per_batch=fpb,  # split evenly: each node collects fpb / num_workers frames
        total_frames=config.updates * fpb,
        device="cpu",
        sync=True,
        collector_class=Collector,
        collector_kwargs={"auto_register_policy_transforms": False},  # else a FutureWarning
        launcher=launcher,
        backend=backend,
        tcp_port=tcp_port,
        slurm_kwargs=slurm_kwargs,
    )


# ------------------------------------------------------------------------------- evaluation


@torch.no_grad()
def evaluate(
    config: LetterPPOConfig,
    agent: LetterAgent,
    episodes: int,
    *,
    family: str | None = None,
    cache: EmbeddingCache | None = None,
    greedy: bool = False,
) -> dict[str, float]:
    """One episode in each of ``episodes`` envs: success rate, discounted return, length.

    Tasks come from ``family`` (default: the training sampler) on the training map, drawn from
    the streams ``EVAL_STREAM + i`` of the run's seed, which training never uses; actions are
    sampled from the policy (``greedy``: its most likely action).
    """
    env = make_env(config, episodes, first_index=EVAL_STREAM, family=family, cache=cache)
    td = env.reset()
    finished = torch.zeros(episodes, dtype=torch.bool)
    success = torch.zeros(episodes, dtype=torch.bool)
    disc = torch.zeros(episodes, dtype=torch.float64)
    length = torch.zeros(episodes, dtype=torch.int64)
    mode = ExplorationType.DETERMINISTIC if greedy else ExplorationType.RANDOM
    with set_exploration_type(mode):
        for t in range(config.max_episode_steps):
            td = act(agent.actor, td, torch.device(config.device))
            # Ended envs are reset (their later episodes are not counted): an env is never
            # stepped past the end of its episode.
            td, next_td = env.step_and_maybe_reset(td)
            r = td["next", "reward"].reshape(-1).double()
            done = td["next", "done"].reshape(-1)
            live = ~finished
            disc += torch.where(live, r * config.gamma**t, 0.0)
            length += live.long()
            success |= live & done & (r > 0)
            finished |= done
            if bool(finished.all()):
                break
            td = next_td
    env.close()
    return {
        "success_rate": float(success.double().mean()),
        "discounted_return": float(disc.mean()),
        "episode_length": float(length.double().mean()),
    }


# ---------------------------------------------------------------------------------- training


class FastRollout(DirectRollout):
    """:class:`~rad_envs.train._update.Rollout` of the faster loop for LetterWorld: the same
    batches (equal key by key) and a ``carry`` of the observation only (Rollout's also holds
    the last step's outputs, which the next step overwrites), so a checkpoint of either
    resumes with the other.

    It steps the env's Rust engine and runs the trunk, head and ``Categorical`` of the actor
    directly, instead of torchrl's step machinery and tensordict modules around a 16-env batch
    (most of a step's time before): the same calls in the same order (the engine's step, a
    masked reset when an episode ended, the embedding cache on each new observation, one
    sample from torch's global RNG), collected in lists stacked once per batch.
    """  # noqa: D205

    @torch.no_grad()
    def __call__(self) -> TensorDictBase:
        """One batch of ``steps`` steps of every env."""
        trunk, head = self.agent.trunk, self.agent.network["policy"]
        key = trunk.in_keys[1]
        # read at each call: restoring a checkpoint replaces the env's engine
        engine = getattr(self.env, "base_env", self.env).engine
        td = self.env.reset() if self.carry is None else self.carry
        grid, task = td.get("grid"), td.get(key)
        n = self.env.batch_size[0]
        cols: dict[str, list] = {k: [] for k in _STEP_KEYS}
        for _ in range(self.steps):
            x = trunk.features(grid.to(self.device), task.to(self.device))
            logits = head(x)
            dist = torch.distributions.Categorical(logits=logits, validate_args=False)
            action = dist.sample()
            log_prob = dist.log_prob(action)
            out = engine.step(action.cpu().numpy(), "disabled")
            obs = engine.observation(out)
            next_grid, next_task = torch.from_numpy(obs["grid"]), self._task(obs["task"], [n])
            term, trunc = out["terminated"], out["truncated"]
            done = term | trunc
            for k, v in zip(
                _STEP_KEYS[:8],
                (grid, task, x, logits, action, log_prob, next_grid, next_task),
                strict=True,
            ):
                cols[k].append(v.cpu())
            cols["reward"].append(torch.from_numpy(out["reward"]))
            cols["terminated"].append(torch.from_numpy(term))
            cols["truncated"].append(torch.from_numpy(trunc))
            if done.any():
                obs = engine.observation(engine.reset(reset_mask=done))
                grid, task = torch.from_numpy(obs["grid"]), self._task(obs["task"], [n])
            else:
                grid, task = next_grid, next_task
        col = {k: torch.stack(v, 1) for k, v in cols.items()}
        term = col["terminated"].unsqueeze(-1)
        trunc = col["truncated"].unsqueeze(-1)
        # the observations acted on: the carry's flags first, then those of a fresh or a
        # continuing episode, never ended
        flags = {
            k: torch.cat([td.get(k).unsqueeze(1), torch.zeros_like(term[:, 1:])], 1)
            for k in ("done", "terminated", "truncated")
        }
        data = TensorDict(
            {
                "grid": col["grid"],
                key: col["task"],
                "features": col["features"],
                "logits": col["logits"],
                "action": col["action"],
                "action_log_prob": col["action_log_prob"],
                **flags,
                "next": {
                    "grid": col["next_grid"],
                    key: col["next_task"],
                    "reward": col["reward"].unsqueeze(-1),
                    "done": term | trunc,
                    "terminated": term,
                    "truncated": trunc,
                },
            },
            batch_size=[n, self.steps],
            device="cpu",
        )
        no = torch.zeros((n, 1), dtype=torch.bool)
        self.carry = TensorDict(
            {
                "grid": grid,
                key: task,
                "done": no,
                "terminated": no.clone(),
                "truncated": no.clone(),
            },
            batch_size=[n],
            device="cpu",
        )
        return data


#: The per-step entries :class:`FastRollout` collects (the first eight in this order).
_STEP_KEYS = (
    "grid",
    "task",
    "features",
    "logits",
    "action",
    "action_log_prob",
    "next_grid",
    "next_task",
    "reward",
    "terminated",
    "truncated",
)


@torch.no_grad()
def values(config: LetterPPOConfig, agent: LetterAgent, data: TensorDictBase) -> None:
    """``"state_value"`` of a collected batch's observations and of the next ones, in place.

    With ``shared_trunk`` the batch's values come from the features the policy acted on (the
    same weights), and those of the next observations from them (:func:`next_values`), so
    only the final observations of ended episodes and of the last step go through the trunk.
    """
    nxt = data["next"]
    if config.shared_trunk and "features" in data.keys():
        v = agent.network["value"](data.get("features"))
        data.set("state_value", v)
        nxt.set(
            "state_value",
            next_values(v, nxt["done"], lambda m: agent.critic(nxt[m]).get("state_value")),
        )
    else:
        agent.critic(data.exclude("features"), tensordict_out=data)
        agent.critic(nxt)


def fast_loss(
    config: LetterPPOConfig, agent: LetterAgent
) -> Callable[[TensorDictBase], dict[str, torch.Tensor]]:
    """The loss of the faster loop: the terms of the run's ``ClipPPOLoss`` (:class:`ClipPPO`)
    from one trunk pass per minibatch of the :data:`LOSS_KEYS` entries.
    """  # noqa: D205
    clip = ClipPPO(
        config.clip_epsilon,
        config.entropy_coef,
        config.value_coef,
        entropy_bonus=config.entropy_coef > 0,
        normalize_advantage=True,
    )
    task_key = agent.trunk.in_keys[1]
    policy, value = agent.network["policy"], agent.network["value"]

    def loss(mb: TensorDictBase) -> dict[str, torch.Tensor]:
        x = agent.trunk.features(mb.get("grid"), mb.get(task_key))
        return clip(
            policy(x),
            value(x),
            mb.get("action"),
            mb.get("action_log_prob"),
            mb.get("advantage"),
            mb.get("value_target"),
        )

    return loss


#: What the faster loop's loss reads of a batch (the task entry is the trunk's).
LOSS_KEYS = ("grid", "action", "action_log_prob", "advantage", "value_target")


@dataclass
class LetterPPOResult:
    """What :func:`train` returns."""

    config: LetterPPOConfig
    agent: LetterAgent
    curve: list[dict[str, float]] = field(default_factory=list)
    ood: dict[str, dict[str, float]] = field(default_factory=dict)
    seconds: float = 0.0
    train_seconds: float = 0.0  # without the evaluations
    profile: dict[str, float] = field(default_factory=dict)
    load_average: tuple[float, float] = (math.nan, math.nan)


CURVE_FIELDS = [
    "update",
    "frames",
    "seconds",
    "train_seconds",
    "frames_per_s",
    "train_return",
    "train_episodes",
    "success_train",
    "success_heldout",
    "success_heldout_greedy",
    "success_rate",
    "discounted_return",
    "episode_length",
    "loss_objective",
    "loss_critic",
    "entropy",
    "cache_hit_rate",
]


def train(
    config: LetterPPOConfig,
    on_update: Callable[[dict[str, float]], None] | None = None,
    ood: bool = True,
    *,
    checkpoint_dir: str | os.PathLike | None = None,
    checkpoint_every: int = 0,
    resume: bool = False,
) -> LetterPPOResult:
    """Trains a LetterWorld policy with PPO; seeded (one collector process: reproducible).

    Evaluates at frame 0, every ``config.eval_every`` frames and at the end; with ``ood``, the
    final policy also on every other task family. ``on_update`` gets each row: the untrained
    policy's evaluation (``update`` 0), then each update's.

    With ``checkpoint_dir`` and ``checkpoint_every`` frames (one collector process only), a
    checkpoint (:mod:`rad_envs.train.checkpoint`) is written every that many frames and at the
    end; with ``resume``, the run continues from the directory's checkpoint (if any) to
    ``config.total_frames``, ending as the same run straight through would (same curve, same
    weights). ``on_update`` then gets only the rows made after the checkpoint.
    """
    config.validate()
    schedule = ckpt.Schedule(checkpoint_dir, checkpoint_every)
    one_process = config.collectors == 1 and config.distributed is None
    if schedule.directory is not None and not one_process:
        raise ValueError("checkpoint_every: checkpoints need collectors=1 and no distributed")
    saved = ckpt.load(checkpoint_dir, "letter", config) if resume and checkpoint_dir else None
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    np.random.seed(config.seed % 2**32)
    probe = LetterTorchEnv(1, n_letters=config.n_letters, grid_size=config.grid_size)
    channels = probe.observation_spec["grid"].shape[-3]
    probe.close()
    agent = make_agent(config, channels)
    device = torch.device(config.device)
    agent.network.to(device)
    cache = None
    if config.encoder == "frozen":
        cache = EmbeddingCache(pretrained_encoder(Encoder, config))
    loss = ClipPPOLoss(
        agent.actor,
        agent.critic,
        clip_epsilon=config.clip_epsilon,
        entropy_bonus=config.entropy_coef > 0,
        entropy_coeff=config.entropy_coef if config.entropy_coef > 0 else None,
        critic_coeff=config.value_coef,
        loss_critic_type="l2",
        normalize_advantage=True,
    )
    fast = fast_loss(config, agent)
    gae = GAE(gamma=config.gamma, lmbda=config.gae_lambda, value_network=None)
    optim = adam(agent.params, config.lr, config.adam_eps)
    fpb = config.frames_per_batch
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(fpb, device=device),
        sampler=SamplerWithoutReplacement(),
        batch_size=config.minibatch_size,
    )
    if one_process:
        env = make_env(config, config.num_envs, cache=cache)
        if config.shared_trunk:
            rollout: Any = FastRollout(env, agent, config.steps_per_env, device, cache)
        else:
            rollout = Rollout(env, agent.actor, config.steps_per_env, device)
        batches: Any = (rollout() for _ in range(config.updates))
    else:
        collector = make_collector(config, agent, cache)
        batches = iter(collector)
    result = LetterPPOResult(config=config, agent=agent)
    load_start = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    prof = {"collect": 0.0, "advantage": 0.0, "loss": 0.0, "evaluate": 0.0}
    frames = 0
    next_eval = 0
    first_update = 0
    elapsed = 0.0
    last_eval: dict[str, float] = {}
    if saved is not None:
        at, rollout.carry = ckpt.restore(saved, agent.network, optim, env)
        frames, next_eval, first_update = at.frames, at.next_eval, at.update
        result.curve, elapsed = at.curve, at.seconds
        prof.update(at.profile)
        schedule.last = frames
        batches = (rollout() for _ in range(first_update, config.updates))
    start = time.perf_counter() - elapsed

    def _eval() -> None:
        nonlocal next_eval, last_eval
        t = time.perf_counter()
        last_eval = evaluate(config, agent, config.eval_episodes, cache=cache)
        last_eval["success_heldout"] = last_eval["success_rate"]
        greedy = evaluate(config, agent, config.eval_episodes, cache=cache, greedy=True)
        last_eval["success_heldout_greedy"] = greedy["success_rate"]
        next_eval += config.eval_every
        prof["evaluate"] += time.perf_counter() - t

    if saved is None:
        _eval()
        result.curve.append(
            {"update": 0, "frames": 0, "seconds": 0.0, "train_seconds": 0.0, **last_eval}
        )
        if on_update is not None:
            on_update(result.curve[0])
    t_mark = time.perf_counter()
    if saved is None:
        prof["collect"] -= t_mark - start - prof["evaluate"]  # the set-up is not collection
    for update, data in enumerate(batches, start=first_update):
        t0 = time.perf_counter()
        prof["collect"] += t0 - t_mark
        data = data.reshape(-1, data.shape[-1]) if data.ndim > 2 else data
        data = data.to(device)
        frames += data.numel()
        with torch.no_grad():
            values(config, agent, data)
            data = data.exclude("features")  # recomputed with gradients in the loss
            data["next"] = data["next"].exclude("features")
            gae(data)
        t1 = time.perf_counter()
        prof["advantage"] += t1 - t0
        done = data["next", "done"].squeeze(-1)
        ep_rewards = data["next", "reward"].squeeze(-1)[done]
        if config.shared_trunk:
            # the buffer's sampler draws the same permutations (minibatch_indices)
            flat = data.select(*LOSS_KEYS, agent.trunk.in_keys[1]).reshape(-1)
            mbs = minibatch_indices(fpb, config.minibatch_size, config.epochs)
            logs = ppo_update(
                fast, (flat[i] for i in mbs), optim, agent.params, config.max_grad_norm
            )
        else:
            buffer.empty()
            buffer.extend(data.reshape(-1))
            n_mb = config.epochs * (fpb // config.minibatch_size)
            minibatches = (buffer.sample() for _ in range(n_mb))
            logs = ppo_update(
                loss,
                minibatches,
                optim,
                agent.params,
                config.max_grad_norm,
                context=agent.trunk.sharing,
            )
        if not one_process:
            collector.update_policy_weights_()
        t2 = time.perf_counter()
        prof["loss"] += t2 - t1
        row: dict[str, float] = {
            "update": update + 1,
            "frames": frames,
            "train_return": float(ep_rewards.mean()) if len(ep_rewards) else math.nan,
            # the share of the episodes ended in this batch that succeeded (the authors' windowed
            # measure over many batches is computed from it: docs/semantics.md)
            "success_train": float((ep_rewards > 0).double().mean())
            if len(ep_rewards)
            else math.nan,
            "train_episodes": int(done.sum()),
            **logs,
            "cache_hit_rate": _hit_rate(cache if cache is not None else agent.trunk.cache),
        }
        final = update + 1 == config.updates
        if frames >= next_eval or final:
            _eval()
            row.update(last_eval)
        t_mark = time.perf_counter()
        row["seconds"] = round(t_mark - start, 3)
        row["train_seconds"] = round(t_mark - start - prof["evaluate"], 3)
        row["frames_per_s"] = frames / max(row["train_seconds"], 1e-9)
        result.curve.append(row)
        if schedule.due(frames, final):
            at = ckpt.Progress(
                update + 1, frames, next_eval, time.perf_counter() - start, result.curve, prof
            )
            state = ckpt.snapshot("letter", config, at, agent.network, optim, env, rollout.carry)
            schedule.write(frames, state)
        if on_update is not None:
            on_update(row)
    if one_process:
        env.close()
    else:
        collector.shutdown()
    if ood:
        t = time.perf_counter()
        for family in ood_families(config):
            if family != config.sampler:
                # the run's own encoder (a cache of the default one would embed with another)
                result.ood[family] = evaluate(
                    config, agent, config.ood_episodes, family=family, cache=cache
                )
        result.ood[config.sampler] = evaluate(config, agent, config.ood_episodes, cache=cache)
        prof["evaluate"] += time.perf_counter() - t
    result.seconds = time.perf_counter() - start
    result.train_seconds = result.seconds - prof["evaluate"]
    prof["other"] = result.seconds - sum(prof.values())
    result.profile = prof
    load_end = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    result.load_average = (load_start, load_end)
    return result


def _hit_rate(cache: EmbeddingCache | None) -> float:
    return math.nan if cache is None else cache.hit_rate


# ---------------------------------------------------------------------------------- outputs


def frames_to_reach(curve: list[dict[str, float]], level: float) -> float:
    """Frames at the first evaluation whose success rate reached ``level`` (NaN if none)."""
    for row in curve:
        if row.get("success_rate", -1.0) >= level:
            return float(row["frames"])
    return math.nan


def write_curve(curve: list[dict[str, float]], path: str | os.PathLike) -> None:
    """The learning curve as CSV (empty cells where a row has no evaluation)."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CURVE_FIELDS)
        w.writeheader()
        for row in curve:
            w.writerow({k: row.get(k, "") for k in CURVE_FIELDS})


def plot_curves(
    runs: dict[str, list[list[dict[str, float]]]],
    path: str | os.PathLike,
    title: str = "",
) -> None:
    """Success rate and discounted return against frames, one line per label.

    ``runs`` maps a label to the curves of its seeds; the band is the 95% t-interval of the mean
    over seeds (``scipy.stats``; none for one seed), clipped to the metric's range.
    """
    plt = pyplot("torchrl", "plot_curves")
    stats = require("scipy.stats", "torchrl", "plot_curves")

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for label, curves in runs.items():
        for ax, key in zip(axes, ("success_rate", "discounted_return"), strict=True):
            rows = [[r for r in c if r.get(key, "") != ""] for c in curves]
            n = min(len(r) for r in rows)
            x = np.array([r["frames"] for r in rows[0][:n]], dtype=float)
            y = np.array([[float(r[key]) for r in rs[:n]] for rs in rows])
            mean = y.mean(0)
            seeds = f"{len(curves)} seed" + ("s" if len(curves) > 1 else "")
            (line,) = ax.plot(x, mean, label=f"{label} ({seeds})")
            if len(curves) > 1:
                # t · sem rather than stats.t.interval, which is NaN where the seeds agree;
                # clipped to the metric's range (a few seeds give wide intervals).
                half = stats.t.ppf(0.975, len(curves) - 1) * stats.sem(y, axis=0)
                lo = np.maximum(mean - half, 0.0 if key == "success_rate" else -1.0)
                hi = np.minimum(mean + half, 1.0)
                ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2)
    for ax, name in zip(axes, ("success rate", "discounted return"), strict=True):
        ax.set_xlabel("frames")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run_metadata(result: LetterPPOResult) -> dict[str, Any]:
    """The config, timings and machine of a run, for its JSON summary."""
    last = result.curve[-1]
    return {
        "config": asdict(result.config),
        "frames": last["frames"],
        "seconds": round(result.seconds, 1),
        "train_seconds": round(result.train_seconds, 1),
        "frames_per_s": round(last["frames"] / max(result.train_seconds, 1e-9), 1),
        "final": {k: last[k] for k in ("success_rate", "discounted_return", "episode_length")},
        "frames_to_50": frames_to_reach(result.curve, 0.5),
        "frames_to_90": frames_to_reach(result.curve, 0.9),
        "ood": result.ood,
        "profile_seconds": {k: round(v, 1) for k, v in result.profile.items()},
        "torch": torch.__version__,
        "machine": f"{platform.machine()}, {os.cpu_count()} cpus",
        "load_average_start_end": [round(x, 2) for x in result.load_average],
    }


__all__ = [
    "LetterAgent",
    "LetterPPOResult",
    "Trunk",
    "evaluate",
    "gym_env_kwargs",
    "make_agent",
    "make_collector",
    "make_distributed_collector",
    "load_agent",
    "make_env",
    "observation_policy",
    "save_agent",
    "train",
]
