"""Multi-agent PPO on buttons-and-rooms (IPPO with shared parameters, as ACC-MARL), on torchrl.

``rad-envs train --env rad/Buttons2-v0`` (or any buttons-and-rooms id) runs :func:`train`; what it
measures is the team success rate (every agent's task accepted when the episode ends) on held-out
tasks (an eval env seeded apart from the training env) against training frames (one frame = one
step of one world, all agents acting, as ACC-MARL counts timesteps).

Set-up, following ACC-MARL (``docs/semantics.md``) where a 2-core CPU allows:

- env: :class:`rad_envs.torchrl.ButtonsRoomsTorchEnv` with ACC-MARL's defaults (RAD tasks of 3–5
  states, stutter 0.9, a uniform number of agents given the trivial task), 200-step episodes,
  binary team reward, PBRS shaping with ``gamma`` 0.99 for training (none for evaluation, so
  the final reward *is* the team outcome);
- every agent observes all agents' tasks, own first, as the frozen shipped RAD encoder's
  32-d embeddings (:class:`rad_envs.torchrl.RadEmbedding` on ``("agents", "task")``);
- one network shared by all agents with an agent-id embedding input (ACC-MARL's ActorCritic):
  CNN on the egocentric grid, a task MLP over ``[id, grid features, task embeddings]``, then
  policy and value heads; the value of an agent is computed from its own observation (IPPO);
- collection in one process (:class:`FastRollout`: the batches of torchrl's single-process
  ``Collector`` without its per-step machinery, with a carry a checkpoint can save;
  :class:`~rad_envs.train._update.Rollout` with ``shared_trunk=False``) + torchrl's ``GAE`` +
  ``ClipPPOLoss``'s terms (plain tensor ops, :class:`~rad_envs.train._update.ClipPPO`, on one
  trunk pass per minibatch); the root done/terminated flags are
  copied to every agent before GAE, so an agent whose own task finished early (a helper that
  keeps acting) still bootstraps until the team episode ends.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import platform
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ActorValueOperator, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from rad_envs import DFA
from rad_envs._extras import pyplot, require
from rad_envs.embedding import EmbeddingCache
from rad_envs.engines import ButtonsRoomsEngine
from rad_envs.samplers import ReachSampler
from rad_envs.torchrl import ButtonsRoomsTorchEnv, RadEmbedding
from rad_envs.torchrl.encoder import RadEncoder
from rad_envs.train import checkpoint as ckpt
from rad_envs.train._embed import CachedEmbedding
from rad_envs.train._update import (
    ClipPPO,
    DirectRollout,
    Rollout,
    act,
    adam,
    next_values,
    ppo_update,
    two_heads,
)
from rad_envs.train.config import (  # noqa: F401 (re-exported)
    BUTTONS_TOKEN_LAYOUT,
    ButtonsRoomsPPOConfig,
    Frames,
    PPOConfig,
    token_config,
)

TASK_KEY = ("agents", "task")
EMBED_KEY = ("agents", "task_embedding")
GRID_KEY = ("agents", "grid")
FEATURES_KEY = ("agents", "features")
CURVE_FIELDS = [
    "update",
    "frames",
    "seconds",
    "train_seconds",
    "frames_per_s",
    "team_success",
    "episode_length",
    "train_team_success",
    "success_train",
    "success_heldout",
    "success_heldout_greedy",
    "train_episodes",
    "loss_objective",
    "loss_critic",
    "entropy",
    "cache_hit_rate",
]


# ----------------------------------------------------------------------------------- envs


def reach_tasks(layout: str) -> list[DFA]:
    """One fixed task per agent: reach the token nearest to the agent's start (tests)."""
    info = ButtonsRoomsEngine(1, layout).static_layout()
    tasks = []
    for r, c in np.asarray(info["agents"]).tolist():
        dist = [
            min(abs(tr - r) + abs(tc - c) for tr, tc in cells.tolist()) for cells in info["tokens"]
        ]
        token = int(np.argmin(dist))
        table = np.zeros((2, info["n_tokens"]), np.int64)
        table[0, token] = 1
        table[1, :] = 1
        tasks.append(DFA(table, np.array([False, True])))
    return tasks


#: ``ButtonsRoomsPPOConfig.layout`` of ``RadToken-v0`` (one agent, random maps).
TOKEN = BUTTONS_TOKEN_LAYOUT


def engine_layout(config: ButtonsRoomsPPOConfig) -> str | None:
    """The engine's ``layout`` argument (None: random maps, ``RadToken-v0``)."""
    return None if config.layout == TOKEN else config.layout


def env_options(config: ButtonsRoomsPPOConfig, shaping: bool) -> dict[str, Any]:
    """The ``ButtonsRoomsEngine`` options of a run's train (``shaping``) or eval env."""
    opts: dict[str, Any] = {
        "max_episode_steps": config.max_episode_steps,
        "binary_reward": config.binary_reward,
    }
    opts["gamma"] = config.gamma if shaping else None
    if config.layout == TOKEN:
        opts["n_agents"] = 1
        opts["fixed_map_seed"] = config.seed if config.fixed_map else None
    if config.tasks == "reach" and config.layout == TOKEN:
        # "eventually token k", k uniform (random maps: no fixed token to reach)
        opts["sampler"] = ReachSampler(n_tokens=10, min_size=2, max_size=2, prob_stutter=1.0)
    elif config.tasks == "reach":
        opts["tasks"] = reach_tasks(engine_layout(config))
    return opts


def make_env(
    config: ButtonsRoomsPPOConfig,
    num_envs: int,
    seed: int,
    shaping: bool,
    cache: EmbeddingCache | None,
) -> TransformedEnv | ButtonsRoomsTorchEnv:
    """The batched torchrl env; with a frozen encoder, with the RAD embedding (``cache``) of
    every agent's view of all tasks.
    """  # noqa: D205
    opts = env_options(config, shaping)
    base = ButtonsRoomsTorchEnv(num_envs, engine_layout(config), seed=seed, **opts)
    if config.encoder == "scratch":
        return base
    return TransformedEnv(base, RadEmbedding([TASK_KEY], [EMBED_KEY], cache=cache))


# -------------------------------------------------------------------------------- networks


def _orthogonal(m: nn.Module, gain: float = math.sqrt(2)) -> nn.Module:
    if isinstance(m, nn.Linear | nn.Conv2d):
        nn.init.orthogonal_(m.weight, gain)
        nn.init.zeros_(m.bias)
    return m


class Trunk(nn.Module):
    """ACC-MARL's shared features: agent id, grid CNN and a task MLP over all tasks.

    ``forward(grid uint8 [*B, A, C, H, W], tasks float32 [*B, A, A, D])`` →
    ``float32 [*B, A, out_dim]``; agent ``i`` of the ``A`` axis gets id ``i``.
    """

    def __init__(
        self,
        channels: int,
        height: int,
        width: int,
        n_agents: int,
        dim: int,
        hidden: int,
        conv: tuple[int, ...] = (16, 32, 64),
        agent_id: bool = True,
        task_mlp: bool = True,
    ) -> None:
        super().__init__()
        self.n_agents = n_agents
        self.ids = nn.Embedding(n_agents, 32) if agent_id else None
        # 2x2 VALID convolutions (ACC-MARL: 16, 32, 64); no square-grid assumption.
        layers: list[nn.Module] = []
        for c_in, c_out in zip((channels, *conv[:-1]), conv, strict=True):
            layers += [nn.Conv2d(c_in, c_out, 2), nn.ReLU()]
        self.cnn = nn.Sequential(*layers, nn.Flatten())
        self.cnn.apply(_orthogonal)
        grid_dim = conv[-1] * (height - len(conv)) * (width - len(conv))
        id_dim = 32 if agent_id else 0
        self.task_mlp: nn.Module | None = None
        if task_mlp:
            self.task_mlp = nn.Sequential(
                nn.Linear(id_dim + grid_dim + n_agents * dim, hidden),
                nn.Tanh(),
                nn.Linear(hidden, hidden),
                nn.Tanh(),
                nn.Linear(hidden, 32),
            )
            self.task_mlp.apply(_orthogonal)
        self.out_dim = id_dim + grid_dim + (32 if task_mlp else n_agents * dim)

    def forward(self, grid: torch.Tensor, tasks: torch.Tensor) -> torch.Tensor:
        """See the class docstring."""
        lead = grid.shape[:-3]
        a = lead[-1]
        g = self.cnn(grid.reshape(-1, *grid.shape[-3:]).float()).reshape(*lead, -1)
        t = tasks.reshape(*lead, -1)
        ids = []
        if self.ids is not None:
            ids = [self.ids(torch.arange(a, device=grid.device)).expand(*lead, -1)]
        if self.task_mlp is None:
            return torch.cat([*ids, g, t], -1)
        task = self.task_mlp(torch.cat([*ids, g, t], -1))
        return torch.cat([*ids, g, task], -1)


def _head(d: int, out: int, layers: int, gain: float, act: type[nn.Module]) -> nn.Module:
    mods: list[nn.Module] = []
    for _ in range(layers):
        mods += [_orthogonal(nn.Linear(d, 64)), act()]
        d = 64
    mods.append(_orthogonal(nn.Linear(d, out), gain))
    return nn.Sequential(*mods)


@dataclass
class Agent:
    """The shared-parameter actor-critic of a run."""

    actor: Any  # ProbabilisticTensorDictSequential: trunk + policy head + Categorical
    critic: Any  # TensorDictSequential: trunk + value head
    trunk: Trunk
    policy_head: nn.Module  # features -> logits
    modules: nn.ModuleList = field(repr=False)
    cache: EmbeddingCache | None = None  # the run's embedding cache, set by train()
    embed: CachedEmbedding | None = None  # the trained encoder's (scratch mode)
    features: SharedFeatures | None = None  # the trunk's module in actor and critic
    value_head: nn.Module | None = None  # features -> value


class SharedFeatures(TensorDictModule):
    """The trunk as a ``TensorDictModule``; inside :meth:`sharing`, a second call on the
    tensordict it has just written returns it unchanged, so the critic of a loss call uses the
    actor's features (and their gradients) instead of a second trunk pass.
    """  # noqa: D205

    def __init__(self, module: nn.Module, in_keys: list, out_keys: list) -> None:
        super().__init__(module, in_keys=in_keys, out_keys=out_keys)
        self._share = False
        self._last: torch.Tensor | None = None

    @contextlib.contextmanager
    def sharing(self) -> Iterator[None]:
        """Within this context, features written by this module are reused."""
        self._share, self._last = True, None
        try:
            yield
        finally:
            self._share, self._last = False, None

    def forward(self, tensordict: TensorDictBase, *args: Any, **kwargs: Any) -> TensorDictBase:
        """Writes ``FEATURES_KEY`` (unless it is this context's last output already)."""
        key = self.out_keys[0]
        if self._share and self._last is not None and tensordict.get(key, None) is self._last:
            return tensordict
        out = super().forward(tensordict, *args, **kwargs)
        if self._share:
            self._last = out.get(key)
        return out


class _EncodedTrunk(nn.Module):
    # The trunk over a trainable encoder's embeddings of the raw tasks (scratch mode).
    def __init__(self, trunk: Trunk, embed: CachedEmbedding) -> None:
        super().__init__()
        self.trunk, self.encoder, self.embed = trunk, embed.encoder, embed

    def forward(self, grid: torch.Tensor, task: Any) -> torch.Tensor:
        return self.trunk(grid, self.embed(task).to(grid.device))


def make_agent(
    env: TransformedEnv,
    hidden: int,
    conv: tuple[int, ...],
    agent_id: bool = True,
    task_mlp: bool = True,
    encoder: RadEncoder | None = None,
) -> Agent:
    """ACC-MARL's ActorCritic as a torchrl ``ActorValueOperator`` (without ``agent_id`` and
    ``task_mlp``: AC-RL's); with ``encoder``, it embeds the raw tasks with it (trained with the
    rest), else it reads the env's frozen embeddings.
    """  # noqa: D205
    grid = env.observation_spec[GRID_KEY]
    c, h, w = grid.shape[-3:]
    n_agents = grid.shape[-4]
    dim = env.observation_spec[EMBED_KEY].shape[-1] if encoder is None else encoder.encoder_dim
    trunk = Trunk(c, h, w, n_agents, dim, hidden, tuple(conv), agent_id, task_mlp)
    embed = None
    if encoder is None:
        common = SharedFeatures(trunk, in_keys=[GRID_KEY, EMBED_KEY], out_keys=[FEATURES_KEY])
    else:
        encoder.train().requires_grad_(True)
        embed = CachedEmbedding(encoder)
        both = _EncodedTrunk(trunk, embed)
        common = SharedFeatures(both, in_keys=[GRID_KEY, TASK_KEY], out_keys=[FEATURES_KEY])
    pi = _head(trunk.out_dim, 5, 3, 0.01, nn.ReLU)
    v = _head(trunk.out_dim, 1, 2, 1.0, nn.ReLU)
    policy = ProbabilisticActor(
        TensorDictModule(pi, in_keys=[FEATURES_KEY], out_keys=[("agents", "logits")]),
        in_keys={"logits": ("agents", "logits")},
        out_keys=[env.action_key],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
    )
    value = ValueOperator(v, in_keys=[FEATURES_KEY], out_keys=[("agents", "state_value")])
    op = ActorValueOperator(common, policy, value)
    return Agent(
        actor=op.get_policy_operator(),
        critic=op.get_value_operator(),
        trunk=trunk,
        policy_head=pi,
        modules=nn.ModuleList([trunk, pi, v] + ([] if encoder is None else [encoder])),
        embed=embed,
        features=common,
        value_head=v,
    )


def _agent(config: ButtonsRoomsPPOConfig, env: Any) -> Agent:
    """The untrained agent of ``config`` on ``env`` (draws its weights from torch's RNG)."""
    encoder = None
    if config.encoder == "scratch":
        n_tokens = env.observation_spec[TASK_KEY]["transitions"].shape[-1]
        encoder = RadEncoder(n_tokens)
    return make_agent(env, config.hidden, config.conv, config.agent_id, config.task_mlp, encoder)


def _params(agent: Agent) -> list[nn.Parameter]:
    """What the optimiser trains (not the unused head of a trainable encoder)."""
    params = [p for m in list(agent.modules)[:3] for p in m.parameters()]
    if agent.embed is not None:
        params += agent.embed.encoder.encoder_parameters()
    return params


# ------------------------------------------------------------------------------ collection


class FastRollout(DirectRollout):
    """:class:`~rad_envs.train._update.Rollout` of the faster loop for buttons-and-rooms: the
    same batches (equal key by key, bit for bit) and a ``carry`` of the observation only
    (Rollout's also holds the last step's outputs, which the next step overwrites), so a
    checkpoint of either resumes with the other.

    It steps the env's Rust engine (same-step autoreset, as the torchrl adapter does) and runs
    the trunk, policy head and ``Categorical`` of the actor directly, instead of torchrl's step
    machinery, transform and tensordict modules around every step: the same calls in the same
    order (the engine's step, the embedding cache on the step's observation and, when a world
    ended, on every world's observation after the resets, as torchrl's ``maybe_reset`` calls
    the transform; one sample from torch's global RNG), collected in lists stacked once per
    batch. What torchrl's reset merge gives, it gives too: the acted-on observation of a world
    that ended is its new episode's, with every done flag cleared; in the other worlds the
    agents' flags carry over from the step (an agent whose task finished stays done).
    """  # noqa: D205

    @torch.no_grad()
    def __call__(self) -> TensorDictBase:
        """One batch of ``steps`` steps of every env."""
        trunk, head = self.agent.features.module, self.agent.policy_head
        task_name = self.agent.features.in_keys[1][-1]
        # read at each call: restoring a checkpoint replaces the env's engine
        base = getattr(self.env, "base_env", self.env)
        engine = base.engine
        td = self.env.reset() if self.carry is None else self.carry
        n, a = td.get(GRID_KEY).shape[:2]
        grid, task = td.get(GRID_KEY), td.get(("agents", task_name))
        flags = tuple(td.get(("agents", k)) for k in _FLAGS)
        obs_keys = ("grid", task_name, "features", "logits", "action", "action_log_prob", *_FLAGS)
        obs: dict[str, list] = {k: [] for k in obs_keys}
        nxt: dict[str, list] = {k: [] for k in ("grid", task_name, "reward", *_FLAGS)}
        env_flags: dict[str, list] = {"terminated": [], "truncated": []}
        for _ in range(self.steps):
            x = trunk(grid.to(self.device), task.to(self.device))
            logits = head(x)
            dist = torch.distributions.Categorical(logits=logits)
            action = dist.sample()
            log_prob = dist.log_prob(action)
            out = engine.step(action.cpu().numpy(), "same_step")
            final = engine.observation(out, "final_")  # the step's own observation
            next_grid = torch.from_numpy(final["grid"])
            next_task = self._task(final["task"], [n, a])
            for k, v in zip(obs, (grid, task, x, logits, action, log_prob, *flags), strict=True):
                obs[k].append(v.cpu())
            term = torch.from_numpy(out["terminated"]).unsqueeze(-1)
            trunc = torch.from_numpy(out["truncated"]).unsqueeze(-1)
            step_flags = (term | trunc, term, trunc)
            reward = torch.from_numpy(out["reward"]).unsqueeze(-1)
            for k, v in zip(nxt, (next_grid, next_task, reward, *step_flags), strict=True):
                nxt[k].append(v)
            for k in env_flags:
                env_flags[k].append(torch.from_numpy(out["env_" + k]).unsqueeze(-1))
            ended = out["env_terminated"] | out["env_truncated"]
            after = engine.observation(out)  # with the ended worlds' new episodes
            base._after_reset = after  # the adapter's view of the engine, kept current
            if ended.any():
                # torchrl's maybe_reset resets (and transforms) every world when one ended
                grid, task = torch.from_numpy(after["grid"]), self._task(after["task"], [n, a])
            else:
                grid, task = next_grid, next_task
            keep = torch.from_numpy(~ended).view(n, 1, 1)
            flags = tuple(f & keep for f in step_flags)
        steps = self.steps
        col = {k: torch.stack(v, 1) for k, v in obs.items()}
        col_next = {k: torch.stack(v, 1) for k, v in nxt.items()}
        env_term, env_trunc = (torch.stack(env_flags[k], 1) for k in ("terminated", "truncated"))
        # the acted-on observations' root flags: the carry's first, then a live episode's
        root = {k: torch.zeros((n, steps, 1), dtype=torch.bool) for k in _FLAGS}
        for k in _FLAGS:
            root[k][:, 0] = td.get(k)
        data = TensorDict(
            {
                "agents": TensorDict(col, [n, steps, a]),
                **root,
                "next": TensorDict(
                    {
                        "agents": TensorDict(col_next, [n, steps, a]),
                        "done": env_term | env_trunc,
                        "terminated": env_term,
                        "truncated": env_trunc,
                    },
                    [n, steps],
                ),
            },
            batch_size=[n, steps],
            device="cpu",
        )
        no = torch.zeros((n, 1), dtype=torch.bool)
        carry_agents = {"grid": grid, task_name: task, **dict(zip(_FLAGS, flags, strict=True))}
        self.carry = TensorDict(
            {"agents": TensorDict(carry_agents, [n, a]), **{k: no.clone() for k in _FLAGS}},
            batch_size=[n],
            device="cpu",
        )
        return data


#: The done flags of a world (root) and of each agent.
_FLAGS = ("done", "terminated", "truncated")


# ------------------------------------------------------------------------------ evaluation


def evaluate(
    config: ButtonsRoomsPPOConfig,
    agent: Agent,
    cache: EmbeddingCache | None,
    episodes: int | None = None,
    *,
    greedy: bool = False,
) -> dict[str, float]:
    """Team success rate and mean episode length on the held-out tasks.

    Actions are sampled (``greedy``: each agent's most likely action).
    One episode per world of an eval env seeded ``seed + eval_seed``, unshaped, so the final
    reward is the team outcome; the same tasks at every call, and a forked, seeded RNG, so
    evaluation neither varies between checkpoints nor moves the training RNG.
    """
    n = episodes or config.eval_episodes
    env = make_env(config, n, config.seed + config.eval_seed, False, cache)
    success = np.zeros(n, bool)
    length = np.zeros(n, np.int64)
    over = np.zeros(n, bool)
    with (
        torch.random.fork_rng(),
        torch.no_grad(),
        set_exploration_type(ExplorationType.DETERMINISTIC if greedy else ExplorationType.RANDOM),
    ):
        torch.manual_seed(config.seed + config.eval_seed)
        td = env.reset()
        for t in range(config.max_episode_steps):
            td = act(agent.actor, td, torch.device(config.device))
            td, td_next = env.step_and_maybe_reset(td)
            nxt = td["next"]
            done = nxt["done"].reshape(n).numpy()
            new = done & ~over
            won = nxt["agents", "reward"][:, 0, 0].numpy() > 0.5
            success[new] = won[new]
            length[new] = t + 1
            over |= done
            if over.all():
                break
            td = td_next
    env.close()
    return {"team_success": float(success.mean()), "episode_length": float(length.mean())}


# -------------------------------------------------------------------------------- training


@dataclass
class Result:
    """A finished run: its curve (one row per update, evaluations where made) and timings."""

    config: ButtonsRoomsPPOConfig
    agent: Agent
    curve: list[dict[str, float]] = field(default_factory=list)
    seconds: float = 0.0
    train_seconds: float = 0.0
    load_average: tuple[float, ...] = ()
    profile: dict[str, float] = field(default_factory=dict)


def _loadavg() -> tuple[float, float, float]:
    return os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3


def _minibatches(flat: TensorDictBase, config: ButtonsRoomsPPOConfig) -> Iterator[TensorDictBase]:
    """Epochs of shuffled minibatches, advantages normalised per minibatch (over agents too)."""
    fpb = flat.shape[0]
    mb_size = fpb // config.minibatches
    for _ in range(config.epochs):
        perm = torch.randperm(fpb)
        for k in range(config.minibatches):
            mb = flat[perm[k * mb_size : (k + 1) * mb_size]]  # a copy (gathered)
            adv = mb["agents", "advantage"]
            mb.set(("agents", "advantage"), (adv - adv.mean()) / (adv.std() + 1e-8))
            yield mb


def make_loss(config: ButtonsRoomsPPOConfig, agent: Agent, env: Any) -> tuple[ClipPPOLoss, GAE]:
    """The run's torchrl PPO loss and GAE (which reads the values :func:`advantages` writes)."""
    loss = ClipPPOLoss(
        agent.actor,
        agent.critic,
        clip_epsilon=config.clip_epsilon,
        entropy_coeff=config.entropy_coef,
        critic_coeff=config.value_coef,
        loss_critic_type="l2",
        normalize_advantage=False,  # normalised per minibatch below, over agents and time
        clip_value=config.clip_value,
    )
    loss.set_keys(
        reward=env.reward_key,
        action=env.action_key,
        value=("agents", "state_value"),
        advantage=("agents", "advantage"),
        value_target=("agents", "value_target"),
        done=("agents", "done"),
        terminated=("agents", "terminated"),
    )
    # Values computed by the critic module before GAE (no vmap: a trainable encoder embeds in
    # numpy).
    gae = GAE(gamma=config.gamma, lmbda=config.gae_lambda, value_network=None)
    gae.set_keys(
        reward=env.reward_key,
        value=("agents", "state_value"),
        advantage=("agents", "advantage"),
        value_target=("agents", "value_target"),
        done=("agents", "done"),
        terminated=("agents", "terminated"),
    )
    return loss, gae


#: What the faster loop's loss reads of a batch (besides the grid and the task entry).
LOSS_KEYS = [
    ("agents", k) for k in ("action", "action_log_prob", "advantage", "value_target", "state_value")
]


def fast_loss(
    config: ButtonsRoomsPPOConfig, agent: Agent
) -> Callable[[TensorDictBase], dict[str, torch.Tensor]]:
    """The loss of the faster loop: the terms of :func:`make_loss`'s ``ClipPPOLoss``
    (:class:`ClipPPO`) from one trunk pass per minibatch (advantages normalised by
    :func:`_minibatches`).
    """  # noqa: D205
    clip = ClipPPO(
        config.clip_epsilon,
        config.entropy_coef,
        config.value_coef,
        clip_value=config.clip_value,
    )
    grid_key, task_key = agent.features.in_keys
    trunk = agent.features.module

    def loss(mb: TensorDictBase) -> dict[str, torch.Tensor]:
        x = trunk(mb.get(grid_key), mb.get(task_key))
        a = mb.get("agents")
        return clip(
            *two_heads(x, agent.policy_head, agent.value_head),
            a.get("action"),
            a.get("action_log_prob"),
            a.get("advantage"),
            a.get("value_target"),
            a.get("state_value"),
        )

    return loss


@torch.no_grad()
def advantages(config: ButtonsRoomsPPOConfig, agent: Agent, gae: GAE, data: TensorDictBase) -> None:
    """Values, advantages and value targets of a collected batch ``[N, T]``, in place.

    The team episode decides bootstrapping: the root done/terminated flags go to every agent
    (as torchrl's MAPPO tutorial). With ``shared_trunk`` the values of the batch's observations
    come from the features the policy acted on (same weights), so only the next observations
    go through the trunk, and the values of the next observations from those
    (:func:`~rad_envs.train._update.next_values`): the trunk sees only the final observations
    of ended episodes and of the last step.
    """
    nxt = data["next"]
    shape = nxt["agents", "reward"].shape
    nxt.set(("agents", "done"), nxt["done"].unsqueeze(-1).expand(shape))
    nxt.set(("agents", "terminated"), nxt["terminated"].unsqueeze(-1).expand(shape))
    if config.shared_trunk:
        v = agent.value_head(data.get(FEATURES_KEY))
        data.set(("agents", "state_value"), v)
        key = ("agents", "state_value")
        nxt.set(key, next_values(v, nxt["done"], lambda m: agent.critic(nxt[m]).get(key)))
    else:
        agent.critic(data)
        agent.critic(nxt)
    gae(data)


def train(
    config: ButtonsRoomsPPOConfig,
    on_update: Callable[[dict], None] | None = None,
    *,
    checkpoint_dir: str | os.PathLike | None = None,
    checkpoint_every: int = 0,
    resume: bool = False,
) -> Result:
    """Trains one policy; seeded and single-process, so a run is reproducible.

    With ``checkpoint_dir`` and ``checkpoint_every`` frames, a checkpoint
    (:mod:`rad_envs.train.checkpoint`) is written every that many frames and at the end; with
    ``resume``, the run continues from the directory's checkpoint (if any) to
    ``config.total_frames``, ending as the same run straight through would (same curve, same
    weights). ``on_update`` gets only the rows made after the checkpoint.
    """
    config.validate()
    schedule = ckpt.Schedule(checkpoint_dir, checkpoint_every)
    saved = (
        ckpt.load(checkpoint_dir, "buttons_rooms", config) if resume and checkpoint_dir else None
    )
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    np.random.seed(config.seed % 2**32)
    cache = EmbeddingCache() if config.encoder == "frozen" else None
    env = make_env(config, config.num_envs, config.seed, config.shaping, cache)
    agent = _agent(config, env)
    device = torch.device(config.device)
    agent.modules.to(device)
    loss, gae = make_loss(config, agent, env)
    fast = fast_loss(config, agent)
    params = _params(agent)
    optim = adam(params, config.lr, config.adam_eps)
    if config.shared_trunk:
        rollout: Any = FastRollout(env, agent, config.steps_per_env, device, cache)
    else:
        rollout = Rollout(env, agent.actor, config.steps_per_env, device)
    result = Result(config=config, agent=agent)
    load_start = _loadavg()
    prof = {"collect": 0.0, "advantage": 0.0, "loss": 0.0, "evaluate": 0.0}
    frames = 0
    next_eval = 0
    first_update = 0
    elapsed = 0.0
    if saved is not None:
        at, rollout.carry = ckpt.restore(saved, agent.modules, optim, env)
        frames, next_eval, first_update = at.frames, at.next_eval, at.update
        result.curve, elapsed = at.curve, at.seconds
        prof.update(at.profile)
        schedule.last = frames
    start = time.perf_counter() - elapsed

    def _eval() -> dict[str, float]:
        nonlocal next_eval
        t = time.perf_counter()
        out = evaluate(config, agent, cache)
        out["success_heldout"] = out["team_success"]
        greedy = evaluate(config, agent, cache, greedy=True)
        out["success_heldout_greedy"] = greedy["team_success"]
        next_eval += config.eval_every
        prof["evaluate"] += time.perf_counter() - t
        return out

    if saved is None:
        row0 = {"update": 0, "frames": 0, "seconds": 0.0, "train_seconds": 0.0, "seed": config.seed}
        row0.update(_eval())
        result.curve.append(row0)
        if on_update is not None:
            on_update(row0)
    t_mark = time.perf_counter()
    for update in range(first_update, config.updates):
        data = rollout().to(device)
        t0 = time.perf_counter()
        prof["collect"] += t0 - t_mark
        frames += data.numel()
        nxt = data["next"]
        advantages(config, agent, gae, data)
        t1 = time.perf_counter()
        prof["advantage"] += t1 - t0
        done = nxt["done"].squeeze(-1)
        team = nxt["agents", "reward"][..., 0, 0][done]  # shaped: > 0.5 only with the team reward
        if config.shared_trunk:
            flat = data.select(*agent.features.in_keys, *LOSS_KEYS).reshape(-1)
            logs = ppo_update(fast, _minibatches(flat, config), optim, params, config.max_grad_norm)
        else:
            mbs = _minibatches(data.reshape(-1), config)
            logs = ppo_update(loss, mbs, optim, params, config.max_grad_norm)
        t2 = time.perf_counter()
        prof["loss"] += t2 - t1
        success = float((team > 0.5).float().mean()) if len(team) else math.nan
        row: dict[str, float] = {
            "update": update + 1,
            "frames": frames,
            "train_team_success": success,
            "success_train": success,
            "train_episodes": int(done.sum()),
            **logs,
            "cache_hit_rate": round((cache or agent.embed.cache).hit_rate, 4),
        }
        final = update + 1 == config.updates
        if frames >= next_eval or final:
            row.update(_eval())
        t_mark = time.perf_counter()
        row["seconds"] = round(t_mark - start, 3)
        row["train_seconds"] = round(t_mark - start - prof["evaluate"], 3)
        row["frames_per_s"] = round(frames / max(row["train_seconds"], 1e-9), 1)
        result.curve.append(row)
        if schedule.due(frames, final):
            at = ckpt.Progress(
                update + 1, frames, next_eval, time.perf_counter() - start, result.curve, prof
            )
            state = ckpt.snapshot(
                "buttons_rooms", config, at, agent.modules, optim, env, rollout.carry
            )
            schedule.write(frames, state)
        if on_update is not None:
            on_update(row)
    env.close()
    result.seconds = time.perf_counter() - start
    result.train_seconds = result.seconds - prof["evaluate"]
    prof["other"] = result.seconds - sum(prof.values())
    result.profile = prof
    result.load_average = (*load_start, *_loadavg())
    agent.cache = cache  # for the behaviour search
    return result


# --------------------------------------------------------------------------------- outputs


def write_curve(curve: list[dict[str, float]], path: str | os.PathLike) -> None:
    """The learning curve as CSV (empty cells where a row has no evaluation)."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CURVE_FIELDS)
        w.writeheader()
        for row in curve:
            w.writerow({k: row.get(k, "") for k in CURVE_FIELDS})


def plot_curves(runs: dict[str, list[list[dict]]], path: str | os.PathLike, title: str) -> None:
    """Held-out team success against frames, one line per seed and the seed mean per label."""
    plt = pyplot("torchrl", "plot_curves")

    fig, ax = plt.subplots(figsize=(6, 4))
    for label, curves in runs.items():
        for curve in curves:
            seed = curve[0].get("seed", "?")
            rows = [r for r in curve if r.get("team_success", "") != ""]
            x = [r["frames"] for r in rows]
            y = [r["team_success"] for r in rows]
            ax.plot(x, y, marker="o", ms=3, label=f"{label}, seed {seed}")
    ax.set_xlabel("frames (world steps)")
    ax.set_ylabel("team success (held-out tasks)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def summary(result: Result) -> dict[str, Any]:
    """The JSON summary of a run."""
    last = result.curve[-1]
    first = result.curve[0]
    load = [round(x, 2) for x in result.load_average]
    return {
        "config": asdict(result.config),
        "frames": last["frames"],
        "team_success_frame0": first["team_success"],
        "team_success_final": last["team_success"],
        "episode_length_final": last["episode_length"],
        "seconds": round(result.seconds, 1),
        "train_seconds": round(result.train_seconds, 1),
        "frames_per_s": round(last["frames"] / max(result.train_seconds, 1e-9), 1),
        "profile_seconds": {k: round(v, 1) for k, v in result.profile.items()},
        "torch": torch.__version__,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip()
        + f", {os.cpu_count()} cpus, torch threads {result.config.threads}",
        "load_average_start_1_5_15": load[:3],
        "load_average_end_1_5_15": load[3:],
    }


# ----------------------------------------------------------------------------- saved agents


def save_agent(agent: Agent, config: ButtonsRoomsPPOConfig, path: str | os.PathLike) -> None:
    """Writes the agent's weights (safetensors) with its config in the file's metadata."""
    save_file = require("safetensors.torch", "torchrl", "save_agent").save_file
    state = {k: v.contiguous() for k, v in agent.modules.state_dict().items()}
    cfg = asdict(config)
    save_file(state, str(path), metadata={"kind": "buttons_rooms_ppo", "config": json.dumps(cfg)})


def load_agent(path: str | os.PathLike) -> tuple[Agent, ButtonsRoomsPPOConfig]:
    """An agent written by :func:`save_agent` and its config."""
    safe_open = require("safetensors", "torchrl", "load_agent").safe_open
    load_file = require("safetensors.torch", "torchrl", "load_agent").load_file
    with safe_open(str(path), "pt") as f:
        meta = f.metadata() or {}
    if meta.get("kind") != "buttons_rooms_ppo":
        raise ValueError(f"{path}: not a buttons-and-rooms agent (kind {meta.get('kind')!r})")
    raw = json.loads(meta["config"])
    raw["conv"] = tuple(raw["conv"])
    config = ButtonsRoomsPPOConfig(**raw)
    agent = untrained_agent(config)
    agent.modules.load_state_dict(load_file(str(path)))
    return agent, config


def untrained_agent(config: ButtonsRoomsPPOConfig) -> Agent:
    """The policy a run starts from (same seed, same initialisation as :func:`train`)."""
    torch.manual_seed(config.seed)
    np.random.seed(config.seed % 2**32)
    cache = EmbeddingCache() if config.encoder == "frozen" else None
    env = make_env(config, 1, config.seed, config.shaping, cache)
    agent = _agent(config, env)
    env.close()
    agent.cache = cache
    return agent


class TrainedPolicy:
    """The trained actor as a PettingZoo callable (live agents' observations → actions).

    Actions are sampled with its own seeded generator, so an episode is reproducible.
    """

    def __init__(self, agent: Agent, cache: EmbeddingCache, agents: list[str], seed: int):
        self.agent, self.cache, self.agents = agent, cache, agents
        self.gen = torch.Generator().manual_seed(seed)

    def __call__(self, obs: dict[str, Any]) -> dict[str, int]:
        """Samples one action per agent in ``obs`` (all agents act in ``finished="act"``)."""
        rows = [obs[a] for a in self.agents]
        grid = torch.from_numpy(np.stack([r["grid"] for r in rows]))[None]
        task = {k: np.stack([r["task"][k] for r in rows])[None] for k in rows[0]["task"]}
        with torch.no_grad():
            if self.agent.embed is not None:
                emb = self.agent.embed(task)
            else:
                emb = torch.from_numpy(self.cache(task))
            feats = self.agent.trunk(grid, emb)
            logits = self.agent.policy_head(feats)
            acts = torch.multinomial(logits.softmax(-1)[0], 1, generator=self.gen)[:, 0]
        return {a: int(acts[j]) for j, a in enumerate(self.agents) if a in obs}


__all__ = [
    "Agent",
    "Result",
    "TrainedPolicy",
    "evaluate",
    "load_agent",
    "make_agent",
    "make_env",
    "save_agent",
    "token_config",
    "train",
    "untrained_agent",
]
