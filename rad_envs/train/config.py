"""The trainers' configs: the shared PPO base and each trainer's fields, importable without torch.

Each trainer's config (:class:`LetterPPOConfig`, :class:`ButtonsRoomsPPOConfig`,
:class:`PretrainConfig`; re-exported by :mod:`~rad_envs.train.letter`,
:mod:`~rad_envs.train.buttons_rooms` and :mod:`~rad_envs.train.pretrain`) extends
:class:`PPOConfig` with its env's and network's fields and its own defaults; ``rad-envs
train``/``pretrain``/``demo`` build their options from these dataclasses (one option per field,
named like it, with its docstring as help). They live here, apart from the trainers, so that
``--help`` and a usage error never import torch.

``validate()`` checks every bound a run relies on (types, ranges, the world the env builds, the
encoder's alphabet) before any work, raising ``ValueError``/``TypeError`` that names the field
(``docs/cli.md#errors``).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import tyro

from rad_envs import compositional as _compositional
from rad_envs import samplers as _samplers
from rad_envs.compositional import DEFAULT_SAMPLER_PRODUCT_STATES, CompositionalSampler
from rad_envs.embedding.encoder import SHIPPED

#: The largest seed (seeds are unsigned 64-bit in the core).
MAX_SEED = 2**64 - 1
#: The most envs stepped together, also the most episodes of one evaluation (one env each).
MAX_ENVS = 4096
#: The most env steps in one PPO batch (``num_envs × steps_per_env``), all held in memory.
MAX_BATCH_FRAMES = 2**20
#: The largest budget of env steps (torchrl counts frames in int64).
MAX_FRAMES = 2**62
#: The largest time limit (the core's limit is a u32 with one value meaning "none").
MAX_EPISODE_STEPS = 2**32 - 2
#: The largest step size, clip, epsilon or loss coefficient.
MAX_COEF = 1e6
#: The most torch threads, epochs of one batch, and network width.
MAX_THREADS, MAX_EPOCHS, MAX_WIDTH = 1024, 10_000, 4096
#: The most conjuncts of a conjunction game's task (the compositional samplers' bound).
MAX_CONJUNCTS = 64
#: The largest bound on the product states of a conjunction game's emptiness search.
MAX_PRODUCT_STATES = 2**40

#: ``total_frames`` on the command line: ``--total-frames``, ``--frames`` or ``--steps``.
Frames = Annotated[int, tyro.conf.arg(aliases=("--frames", "--steps"))]


@dataclass
class PPOConfig:
    """The fields every PPO run of rad_envs has (defaults: the LetterWorld trainer's)."""

    total_frames: Frames = 1_000_000
    """Env steps to train for (one step of one env of the batch)."""
    num_envs: int = 16
    """Envs stepped together (the batch)."""
    steps_per_env: int = 128
    """Steps of each env per PPO update."""
    epochs: int = 4
    """Passes over each batch."""
    lr: float = 3e-4
    """Adam step size."""
    adam_eps: float = 1e-8
    """Adam epsilon."""
    gamma: float = 0.94
    """Discount."""
    gae_lambda: float = 0.95
    """GAE lambda (0: one-step advantages)."""
    clip_epsilon: float = 0.2
    """PPO ratio clip."""
    value_coef: float = 0.5
    """Weight of the value loss."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus."""
    max_grad_norm: float = 0.5
    """Gradient norm clip."""
    max_episode_steps: int = 75
    """Time limit of an episode."""
    seed: int = 0
    """Seeds torch, the envs and the tasks: same seed, same run."""
    threads: int = 1
    """torch threads."""

    @property
    def frames_per_batch(self) -> int:
        """Env steps per PPO update (``num_envs × steps_per_env``)."""
        return self.num_envs * self.steps_per_env

    @property
    def updates(self) -> int:
        """Number of PPO updates (the budget rounded down to whole batches, at least one)."""
        return max(1, self.total_frames // self.frames_per_batch)

    def validate(self) -> None:
        """Raises ``TypeError``/``ValueError`` naming the first bad field (types, then ranges)."""
        check_types(self)
        check_int("total_frames", self.total_frames, 1, MAX_FRAMES)
        check_int("num_envs", self.num_envs, 1, MAX_ENVS)
        check_int("steps_per_env", self.steps_per_env, 1, MAX_BATCH_FRAMES)
        if self.frames_per_batch > MAX_BATCH_FRAMES:
            raise ValueError(
                f"num_envs, steps_per_env: num_envs × steps_per_env must be at most "
                f"{MAX_BATCH_FRAMES}, got {self.frames_per_batch}"
            )
        check_int("epochs", self.epochs, 1, MAX_EPOCHS)
        check_int("max_episode_steps", self.max_episode_steps, 1, MAX_EPISODE_STEPS)
        check_int("threads", self.threads, 1, MAX_THREADS)
        check_int("seed", self.seed, 0, MAX_SEED)
        for name in ("gamma", "gae_lambda"):
            check_float(name, getattr(self, name), 0.0, 1.0)
        # Generous upper bounds: torch takes these as C doubles (a huge int overflows there).
        for name in ("lr", "adam_eps", "clip_epsilon", "max_grad_norm"):
            check_float(name, getattr(self, name), 0.0, MAX_COEF, open_low=True)
        for name in ("value_coef", "entropy_coef"):
            check_float(name, getattr(self, name), 0.0, MAX_COEF)


def check_int(name: str, v: int, lo: int, hi: int) -> None:
    """Raises ``ValueError`` naming ``name`` unless ``lo <= v <= hi``."""
    if not lo <= v <= hi:
        raise ValueError(f"{name}: must be in {_num(lo)}..{_num(hi)}, got {v!r}")


def _num(v: int) -> str:
    """``v`` as written in messages: a large bound near a power of two as ``2**n-k``."""
    for k in (0, 1, 2):
        n = (v + k).bit_length() - 1
        if n >= 32 and v + k == 2**n:
            return f"2**{n}" + (f"-{k}" if k else "")
    return str(v)


def check_float(name: str, v: float, lo: float, hi: float, open_low: bool = False) -> None:
    """Raises ``ValueError`` naming ``name`` unless ``v`` is finite and in ``[lo, hi]``
    (``(lo, hi]`` with ``open_low``).
    """  # noqa: D205
    low_ok = v > lo if open_low else v >= lo
    if not (math.isfinite(v) and low_ok and v <= hi):
        if math.isinf(hi):
            span = f"> {lo:g}" if open_low else f">= {lo:g}"
        else:
            span = f"in ({lo:g}, {hi:g}]" if open_low else f"in [{lo:g}, {hi:g}]"
        raise ValueError(f"{name}: must be a finite number {span}, got {v!r}")


def check_types(config: Any) -> None:
    """Raises ``TypeError`` naming the first field of the dataclass ``config`` whose value is
    not of its annotated type (a bool is no int; an int stands for a float), ``ValueError``
    for a value of the right type that is not one of a ``Literal``'s choices.
    """  # noqa: D205
    hints = typing.get_type_hints(type(config), include_extras=True)
    for f in dataclasses.fields(config):
        v, hint = getattr(config, f.name), hints[f.name]
        if not _is_instance(v, hint):
            # A value of the right type outside a Literal's choices is a bad value, not type.
            choices = typing.get_args(hint) if typing.get_origin(hint) is Literal else ()
            err = ValueError if any(type(v) is type(c) for c in choices) else TypeError
            raise err(f"{f.name}: expected {_type_name(hint)}, got {v!r}")


def _is_instance(v: Any, hint: Any) -> bool:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is Annotated:
        return _is_instance(v, args[0])
    if origin is Literal:
        return any(v == a and type(v) is type(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        return any(_is_instance(v, a) for a in args)
    if origin is tuple:
        return isinstance(v, tuple) and all(_is_instance(x, args[0]) for x in v)
    if hint is type(None):
        return v is None
    if hint is float:
        return isinstance(v, int | float) and not isinstance(v, bool)
    if hint is int:
        return isinstance(v, int) and not isinstance(v, bool)
    return isinstance(v, hint)


def _type_name(hint: Any) -> str:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is Annotated:
        return _type_name(args[0])
    if origin is Literal:
        return "one of " + ", ".join(map(repr, args))
    if origin is tuple:
        return f"a tuple of {_type_name(args[0])}"
    if args:
        return " or ".join(_type_name(a) for a in args)
    return "None" if hint is type(None) else hint.__name__


# ------------------------------------------------------------------------------ LetterWorld


#: How the task reaches the policy (see the module docstring).
ENCODER_MODES = ("frozen", "scratch", "finetune", "no_task")
#: LetterWorld task families: training uses ``LetterPPOConfig.sampler``; the rest are out of
#: distribution (the ``compositional_*`` ones: conjunction tasks, docs/compositional.md).
LETTER_SAMPLERS: dict[str, Any] = _compositional.TASK_CLASSES


@dataclass
class LetterPPOConfig(PPOConfig):
    """Everything a LetterWorld PPO run depends on (defaults: cDFA's LetterWorld PPO)."""

    encoder: Literal["frozen", "scratch", "finetune", "no_task"] = "frozen"
    """How the task is seen: frozen (the pretrained RAD embedding), finetune, scratch, or
    no_task (the policy sees the grid only)."""
    minibatch_size: int = 256
    """Env steps per minibatch."""
    pretrained: str = "rad-12"
    """The encoder of the frozen and finetune modes: a shipped one (rad-12, the default;
    rad-paper) or the path of an encoder's .safetensors (as rad-envs pretrain writes it)."""
    n_letters: int = 12
    """Letters of the world (the tasks' alphabet; 12, as gym.make("RadLetter-v0"))."""
    grid_size: int = 7
    """Side of the square world (odd, 5 to 63)."""
    sampler: str = "rad"
    """Task class of training."""
    min_size: int | None = None
    """Smallest task (the sampler's default if unset)."""
    max_size: int = 10
    """Largest task (states)."""
    eval_every: int = 100_000
    """Frames between evaluations on held-out tasks."""
    eval_episodes: int = 256
    """Episodes per evaluation."""
    ood_episodes: int = 512
    """Episodes per out-of-distribution task class after training."""
    device: str = "cpu"
    """Where the policy and the update run (cpu, cuda, ...; one collector process); the envs
    step in Rust on the CPU."""
    shared_trunk: bool = True
    """Values before GAE from the features the policy acted on (same weights, so the same
    values) instead of a second trunk pass (False, the old path, kept to compare)."""
    collectors: int = 1
    """Collector worker processes."""
    distributed: str | None = None
    """None: ``collectors`` local processes (torchrl's MultiSyncCollector); a launcher name
    (mp, submitit, submitit_delayed): ``collectors`` nodes of torchrl's DistributedCollector."""

    def make_sampler(self, family: str | None = None) -> Any:
        """The training sampler, or ``family``'s sampler over the same letters (its defaults):
        a :class:`~rad_envs.Sampler`, or a :class:`~rad_envs.CompositionalSampler` for the
        ``compositional_*`` classes (conjunction tasks).
        """  # noqa: D205
        if family is not None and family != self.sampler:
            return _compositional.named_sampler(family, self.n_letters)
        return _compositional.named_sampler(
            self.sampler, self.n_letters, self.min_size, self.max_size
        )

    def validate(self) -> None:
        """Raises ``TypeError``/``ValueError`` naming the first bad field.

        Beyond the ranges, it builds what the run builds first, so that a run that validates
        starts: the task sampler, a one-env world of the run's size and seed (the map must
        fit), and in frozen and finetune modes the shipped encoder, whose alphabet must cover
        the letters.
        """
        super().validate()
        pretrained_path(self.pretrained)
        # The samplers need two tokens (one to accept, one to avoid); the world's glyphs are
        # the letters a..z.
        check_int("n_letters", self.n_letters, 2, 26)
        # The policy's three 2x2 convolutions shrink the grid by 3 (the world's side is odd).
        check_int("grid_size", self.grid_size, 5, 63)
        check_int("minibatch_size", self.minibatch_size, 1, self.frames_per_batch)
        if self.frames_per_batch % self.minibatch_size:
            raise ValueError(
                f"minibatch_size: must divide num_envs × steps_per_env = {self.frames_per_batch}"
            )
        check_int("eval_every", self.eval_every, 1, MAX_FRAMES)
        check_int("eval_episodes", self.eval_episodes, 1, MAX_ENVS)
        check_int("ood_episodes", self.ood_episodes, 1, MAX_ENVS)
        check_int("collectors", self.collectors, 1, self.num_envs)
        if self.num_envs % self.collectors:
            raise ValueError(
                f"collectors: must divide num_envs = {self.num_envs}, got {self.collectors}"
            )
        if self.distributed not in (None, "mp", "submitit", "submitit_delayed"):
            raise ValueError(
                "distributed: expected None, 'mp', 'submitit' or 'submitit_delayed', got "
                f"{self.distributed!r}"
            )
        check_device(self.device)
        if self.device != "cpu" and (self.collectors != 1 or self.distributed is not None):
            raise ValueError("device: a device other than cpu needs collectors=1")
        if self.min_size is not None:
            check_int("min_size", self.min_size, 1, self.max_size)
        check_int("max_size", self.max_size, 1, 255)
        sampler = _named("sampler, n_letters, min_size, max_size", self.make_sampler)
        from rad_envs.engines import LetterEngine

        world = _named(
            "grid_size, n_letters",
            LetterEngine,
            1,
            grid_size=self.grid_size,
            n_letters=self.n_letters,
            max_episode_steps=self.max_episode_steps,
            sampler=sampler,
        )
        _named("grid_size, n_letters, seed (the map)", world.reset, seed=self.seed)
        if self.encoder in ("frozen", "finetune"):
            from rad_envs.embedding.encoder import Encoder

            enc = Encoder.load(pretrained_path(self.pretrained))  # unrestricted
            if self.n_letters > enc.n_tokens:
                raise ValueError(
                    f"n_letters: the {self.encoder} encoder {self.pretrained} reads "
                    f"{enc.n_tokens} tokens, got {self.n_letters} letters (--encoder scratch "
                    "trains one for any)"
                )
            if self.conjunctions and not enc.and_node:
                raise ValueError(
                    f"pretrained: the {self.encoder} encoder {self.pretrained} has no AND node, "
                    f"and the {self.sampler} tasks are conjunctions of up to "
                    f"{sampler.max_conjuncts} DFAs (use an encoder pretrained with --and-node)"
                )

    @property
    def conjunctions(self) -> bool:
        """Whether the training tasks are conjunctions of several DFAs (a compositional
        sampler that can draw more than one conjunct).
        """  # noqa: D205
        return self.sampler in LETTER_SAMPLERS and self.sampler.startswith("compositional_")


def pretrained_path(name: str) -> Any:
    """The ``.safetensors`` file of ``name``: a shipped encoder or an existing file.

    Raises:
        ValueError: neither (the message lists the shipped names).
    """
    from pathlib import Path

    from rad_envs.embedding.encoder import shipped_path

    if name in SHIPPED:
        return shipped_path(name)
    path = Path(name)
    if path.suffix == ".safetensors" and path.is_file() and path.with_suffix(".json").is_file():
        return path
    raise ValueError(
        f"pretrained: expected one of {sorted(SHIPPED)} or the path of an encoder's "
        f".safetensors file with its .json beside it, got {name!r}"
    )


def check_device(device: str) -> None:
    """Raises ``ValueError`` unless ``device`` names a torch device this machine has (torch is
    imported only for a device other than the CPU, so that usage errors stay fast).
    """  # noqa: D205
    if device == "cpu":
        return
    from rad_envs.train._update import check_device as check

    check(device)


def _named(fields: str, build: Any, *args: Any, **kwargs: Any) -> Any:
    """``build(*args, **kwargs)``, its ``ValueError`` prefixed by the config ``fields`` behind
    it (the core names its own arguments, which need not be the config's).
    """  # noqa: D205
    try:
        return build(*args, **kwargs)
    except ValueError as e:
        raise ValueError(f"{fields}: {e}") from None


#: ``rad-envs demo``'s config: the LetterWorld defaults with a budget of a few CPU minutes.
DEMO_DEFAULTS = LetterPPOConfig(
    encoder="frozen", total_frames=300_000, eval_every=30_000, ood_episodes=256
)

# ------------------------------------------------------------------------ buttons-and-rooms

#: ``ButtonsRoomsPPOConfig.layout`` of ``RadToken-v0`` (one agent, random maps).
BUTTONS_TOKEN_LAYOUT = "token"


@dataclass
class ButtonsRoomsPPOConfig(PPOConfig):
    """One run. Defaults: ACC-MARL's PPO settings, with a smaller batch for a 2-core CPU."""

    total_frames: Frames = 600_000
    num_envs: int = 32
    """Worlds stepped together (ACC-MARL: 64)."""
    steps_per_env: int = 128
    """Steps of each world per update (ACC-MARL: 1024)."""
    epochs: int = 4
    """Passes over each batch (ACC-MARL: 8)."""
    adam_eps: float = 1e-5
    gamma: float = 0.99
    entropy_coef: float = 0.02
    max_episode_steps: int = 200
    layout: str = "2buttons_2agents"
    """An ACC-MARL layout (rad_envs.engines.ButtonsRoomsEngine), or token: RadToken-v0, AC-RL's
    single agent on a random 7x7 token map."""
    minibatches: int = 4
    """Minibatches per epoch (ACC-MARL: 8)."""
    shaping: bool = True
    """ACC-MARL's potential-based shaping (gamma) in training; evaluation never shapes."""
    hidden: int = 256
    """Width of the task MLP (ACC-MARL: 256)."""
    conv: tuple[int, ...] = (16, 32, 64)
    """Channels of the CNN (ACC-MARL: 16, 32, 64)."""
    tasks: str = "rad"
    """rad (ACC-MARL's sampler) or reach (one-token tasks, for tests: fixed per agent in the
    layouts, uniform on token)."""
    binary_reward: bool = True
    """Team reward 1/0 (ACC-MARL); False: -1 when a task is rejected (AC-RL)."""
    fixed_map: bool = True
    """token: one map per run, from its seed (AC-RL's fixed_map_seed); False: one per episode."""
    agent_id: bool = True
    """The agent-id embedding input (ACC-MARL); AC-RL has none."""
    task_mlp: bool = True
    """ACC-MARL's task MLP over [id, grid features, task embeddings]; False: the features are
    [grid features, task embeddings] (AC-RL)."""
    encoder: Literal["frozen", "scratch"] = "frozen"
    """How tasks are seen: frozen (the shipped RAD encoder's embeddings; ACC-MARL's and AC-RL's
    rad arm) or scratch (a RAD encoder trained end to end with the policy: their no-rad arm)."""
    device: str = "cpu"
    """Where the policy and the update run (cpu, cuda, cuda:1, ...); the envs step in Rust on
    the CPU and observations and actions cross once per step."""
    shared_trunk: bool = True
    """One trunk pass per minibatch for actor and critic (the critic reuses the actor's
    features, with their gradients) and the collection's features for the values before GAE:
    the same losses and gradients as separate passes (False, kept to compare), in fewer FLOPs."""
    clip_value: bool = False
    """Clip the value loss (max of the clipped and unclipped errors, clip_epsilon), as ACC-MARL
    and AC-RL do."""
    eval_every: int = 50_000
    """Frames between evaluations on held-out tasks."""
    eval_episodes: int = 200
    """Episodes per evaluation."""
    eval_seed: int = 10_000
    """The held-out tasks: the eval env's seed is seed + eval_seed."""

    @property
    def updates(self) -> int:
        """Updates of the run (the budget rounded up to whole batches)."""
        return max(1, math.ceil(self.total_frames / self.frames_per_batch))

    def validate(self) -> None:
        """Raises ``TypeError``/``ValueError`` naming the first bad field; builds a one-world
        engine of the layout (it must parse and fit) and checks that the CNN fits its grid.
        """  # noqa: D205
        super().validate()
        if self.tasks not in ("rad", "reach"):
            raise ValueError(f"tasks: expected 'rad' or 'reach', got {self.tasks!r}")
        check_int("minibatches", self.minibatches, 1, self.frames_per_batch)
        if self.frames_per_batch % self.minibatches:
            raise ValueError(
                f"minibatches: must divide num_envs × steps_per_env = {self.frames_per_batch}"
            )
        check_int("hidden", self.hidden, 1, MAX_WIDTH)
        check_int("eval_every", self.eval_every, 1, MAX_FRAMES)
        check_int("eval_episodes", self.eval_episodes, 1, MAX_ENVS)
        check_int("eval_seed", self.eval_seed, 0, MAX_SEED - self.seed)
        if not self.conv or not all(1 <= c <= MAX_WIDTH for c in self.conv):
            raise ValueError(f"conv: expected channel counts in 1..{MAX_WIDTH}, got {self.conv}")
        check_device(self.device)
        from rad_envs.engines.buttons_rooms import ButtonsRoomsEngine

        # The token layout is RadToken-v0: one agent on random maps (engine layout None).
        token = self.layout == BUTTONS_TOKEN_LAYOUT
        world = _named(
            "layout",
            ButtonsRoomsEngine,
            1,
            None if token else self.layout,
            max_episode_steps=self.max_episode_steps,
            **({"n_agents": 1} if token else {}),
        )
        height, width = world.grid_shape
        if len(self.conv) >= min(height, width):
            raise ValueError(
                f"conv: each 2x2 layer shrinks the grid by one; {len(self.conv)} layers do not "
                f"fit the {height}x{width} layout {self.layout}"
            )


def token_config(**values: Any) -> ButtonsRoomsPPOConfig:
    """Our settings for ``RadToken-v0``: AC-RL's own (the ``ac-rl`` preset: its env as AC-RL
    trains on it, its network, batch shape and PPO settings) with a learning rate of 1e-3 and a
    500k-frame budget; ``values`` override them.

    Chosen by measurement (``benchmarks/README.md#reproducing-the-authors-training-runs``):
    the buttons-and-rooms defaults (4 epochs x 4 minibatches, ACC-MARL's task MLP) learned far
    slower on this env, and lr 1e-3 learned faster than AC-RL's 3e-4 over the first 200k frames.
    """  # noqa: D205
    from rad_envs.train import presets

    base: dict[str, Any] = {
        "layout": BUTTONS_TOKEN_LAYOUT,
        **presets.values("ac-rl", BUTTONS_TOKEN_LAYOUT),
        "total_frames": 500_000,
        "lr": 1e-3,
        "eval_every": 25_000,
    }
    return ButtonsRoomsPPOConfig(**{**base, **values})


# ------------------------------------------------------------------------------ pretraining


#: Sampler names accepted by :class:`PretrainConfig` and the CLI (``rad_uniform``: RAD with a
#: uniform chain size, ``p=None``, as the evaluation's "RAD 11-20" class).
PRETRAIN_SAMPLERS = {
    "rad": _samplers.RADSampler,
    "rad_uniform": lambda **kw: _samplers.RADSampler(p=None, **kw),
    "reach": _samplers.ReachSampler,
    "reach_avoid": _samplers.ReachAvoidSampler,
    "parity": _samplers.ParitySampler,
    "reach_avoid_redemption": _samplers.ReachAvoidRedemptionSampler,
}


def parse_distribution(
    spec: str, n_tokens: int, min_size: int | None = None, max_size: int = 10
) -> _samplers.Sampler:
    """The training distribution named by ``spec``: one sampler, or a mixture of several.

    ``spec`` is a comma-separated list of components ``name[:lo-hi][*weight]``: a name of
    :data:`PRETRAIN_SAMPLERS`, an optional size range (default ``min_size``/``max_size``;
    ``min_size`` ``None`` is the sampler's own), and an optional weight (default 1). Examples:
    ``"rad"`` (the paper's), ``"rad,reach,parity:3-19*0.5"``.

    Raises:
        ValueError: an unknown name or a malformed component.
    """
    parts = [c.strip() for c in spec.split(",") if c.strip()]
    if not parts:
        raise ValueError(f"sampler: empty distribution {spec!r}")
    samplers, weights = [], []
    for part in parts:
        body, _, weight = part.partition("*")
        name, _, sizes = body.partition(":")
        if name not in PRETRAIN_SAMPLERS:
            raise ValueError(
                f"sampler: expected names among {sorted(PRETRAIN_SAMPLERS)}, got {name!r}"
            )
        kw: dict[str, Any] = {"n_tokens": n_tokens, "max_size": max_size}
        if min_size is not None:
            kw["min_size"] = min_size
        if sizes:
            lo, sep, hi = sizes.partition("-")
            if not sep or not lo.isdigit() or not hi.isdigit():
                raise ValueError(f"sampler: expected a size range lo-hi in {part!r}")
            kw["min_size"], kw["max_size"] = int(lo), int(hi)
        try:
            w = float(weight) if weight else 1.0
        except ValueError:
            raise ValueError(f"sampler: expected a number after '*' in {part!r}") from None
        samplers.append(PRETRAIN_SAMPLERS[name](**kw))
        weights.append(w)
    if len(samplers) == 1:
        return samplers[0]
    return _samplers.MixtureSampler(samplers, weights)


@dataclass
class PretrainConfig(PPOConfig):
    """Everything a pretraining run depends on; defaults are the JAX anchor's.

    The anchor's settings are listed in ``docs/semantics.md#training-hyperparameters``.

    ``value_coef`` weighs ``½·max(MSE, clipped MSE)`` as in the anchor's PureJaxRL loss
    (torchrl's ``l2`` critic loss has no ½, so ``critic_coeff = value_coef / 2``). Advantages
    are normalised per minibatch, as the anchor does.

    ``sampler`` is a distribution spec (:func:`parse_distribution`): one family or a weighted
    mixture of families and size ranges. ``bootstrap_truncated=False`` treats a truncated
    episode's last step as terminal, as PureJaxRL's GAE does with ``done``; ``True``
    (torchrl's GAE) bootstraps from the value of the next state. ``init`` starts from the
    weights of a saved encoder (a curriculum's next stage) instead of random ones.
    ``noop_mask`` keeps the policy from playing tokens that change neither DFA (the
    ``masked`` player of :mod:`rad_envs.train.evaluate`).
    """

    total_frames: Frames = 1_000_000
    steps_per_env: int = 512
    epochs: int = 2
    lr: float = 1e-3
    adam_eps: float = 1e-5
    gamma: float = 0.9
    gae_lambda: float = 0.0
    clip_epsilon: float = 0.1
    value_coef: float = 1.0
    entropy_coef: float = 0.0
    max_episode_steps: int = 100
    minibatches: int = 8
    """Minibatches per epoch."""
    binary_reward: bool = False
    """Reward 1/0 (instead of the ternary +1/0/-1) when a game ends."""
    sampler: str = "rad"
    """Training distribution: comma-separated ``name[:lo-hi][*weight]`` components."""
    n_tokens: int = 10
    """Alphabet of the tasks (and of the encoder)."""
    min_size: int | None = None
    """Smallest task (the sampler's default if unset)."""
    max_size: int = 10
    """Largest task (states)."""
    encoder_dim: int = 32
    """Embedding size."""
    n_heads: int = 4
    """Attention heads."""
    bootstrap_truncated: bool = True
    """Bootstrap truncated episodes in GAE (False: treat truncation as terminal, as PureJaxRL)."""
    noop_mask: bool = False
    """Never play a token that changes neither DFA (masked logits)."""
    init: str | None = None
    """Start from this saved encoder (one over fewer tokens is widened)."""
    and_node: bool = False
    """Give the encoder an AND node (added to an ``init`` encoder that has none)."""
    symmetric_head: bool = False
    """Give the game head a term in ``left + right`` (added, zero, to an ``init`` encoder
    that has none); it changes the game's policy, never the embeddings."""
    freeze_encoder: bool = False
    """Train the game head only: the ``init`` encoder's embeddings stay as they are."""
    max_conjuncts: int | None = None
    """Play conjunction games: both tasks conjunctions of min_conjuncts..max_conjuncts DFAs,
    each drawn from sampler (needs and_node; None: single-DFA games)."""
    min_conjuncts: int = 1
    """The fewest conjuncts of a conjunction game's task (1: single DFAs are in the mixture)."""
    p_conjuncts: float | None = 0.5
    """Ratio of the law of the number of conjuncts k, P(k) ∝ p_conjuncts^k (None: uniform)."""

    def make_sampler(self) -> _samplers.Sampler | CompositionalSampler:
        """The task sampler both tasks of a game are drawn from.

        With ``max_conjuncts``, a :class:`~rad_envs.CompositionalSampler` whose conjuncts come
        from the ``sampler`` distribution (independently: a conjunction may mix classes); its
        conjunctions of one are the single-DFA games of that distribution. Its bound on the
        product states of an emptiness search is the worst case, ``max_states^max_conjuncts``
        (the game must decide every progressed conjunction exactly).
        """
        base = parse_distribution(self.sampler, self.n_tokens, self.min_size, self.max_size)
        if self.max_conjuncts is None:
            return base
        worst = min(base.max_states**self.max_conjuncts, MAX_PRODUCT_STATES)
        return CompositionalSampler(
            base,
            self.min_conjuncts,
            self.max_conjuncts,
            self.p_conjuncts,
            max(worst, DEFAULT_SAMPLER_PRODUCT_STATES),
        )

    def validate(self) -> None:
        """Raises ``TypeError``/``ValueError`` naming the first bad field; builds the sampler,
        a one-game env of the run's seed and, with ``init``, reads that encoder's config.
        """  # noqa: D205
        super().validate()
        check_int("minibatches", self.minibatches, 1, self.frames_per_batch)
        if self.frames_per_batch % self.minibatches:
            raise ValueError(
                f"minibatches: must divide num_envs × steps_per_env = {self.frames_per_batch}"
            )
        check_int("n_tokens", self.n_tokens, 2, 64)
        check_int("encoder_dim", self.encoder_dim, 1, 1024)
        check_int("n_heads", self.n_heads, 1, 64)
        if self.min_size is not None:
            check_int("min_size", self.min_size, 1, self.max_size)
        check_int("max_size", self.max_size, 1, 255)
        if self.max_conjuncts is not None:
            check_int("max_conjuncts", self.max_conjuncts, 1, MAX_CONJUNCTS)
            check_int("min_conjuncts", self.min_conjuncts, 1, self.max_conjuncts)
            if self.p_conjuncts is not None:
                check_float("p_conjuncts", self.p_conjuncts, 0.0, MAX_COEF, open_low=True)
            if not self.and_node:
                raise ValueError(
                    "max_conjuncts: conjunction games need an encoder with an AND node (--and-node)"
                )
        if self.freeze_encoder and self.init is None:
            raise ValueError("freeze_encoder: needs init (the encoder whose head is trained)")
        sampler = _named(
            "sampler, n_tokens, min_size, max_size, min_conjuncts, max_conjuncts, p_conjuncts",
            self.make_sampler,
        )
        from rad_envs.envs.bisim import BisimVectorEnv

        env = _named(
            "sampler, max_size, max_episode_steps"
            + (", max_conjuncts" if self.max_conjuncts is not None else ""),
            BisimVectorEnv,
            1,
            sampler=sampler,
            binary_reward=self.binary_reward,
            max_episode_steps=self.max_episode_steps,
        )
        _named("seed", env.reset, seed=self.seed)
        if self.init is not None:
            from rad_envs.embedding import Encoder

            try:
                k = Encoder.load(self.init).n_tokens
            except (OSError, ValueError, KeyError) as e:
                raise ValueError(f"init: cannot load the encoder {self.init}: {e}") from None
            if k > self.n_tokens:
                raise ValueError(
                    f"init: the encoder reads {k} tokens, more than n_tokens = {self.n_tokens}"
                )


__all__ = [
    "DEMO_DEFAULTS",
    "ENCODER_MODES",
    "MAX_ENVS",
    "MAX_SEED",
    "LETTER_SAMPLERS",
    "PRETRAIN_SAMPLERS",
    "ButtonsRoomsPPOConfig",
    "Frames",
    "LetterPPOConfig",
    "PPOConfig",
    "PretrainConfig",
    "check_types",
    "parse_distribution",
    "pretrained_path",
]
