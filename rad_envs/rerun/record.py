"""``record(env, policy, episodes, path)``: run a policy and write its episodes to a file."""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from rad_envs.rerun.adapters import Adapter
from rad_envs.rerun.log import EpisodeSummary
from rad_envs.rerun.wrappers import RerunParallelRecorder, RerunRecorder


def _is_parallel(env: Any) -> bool:
    return hasattr(env, "possible_agents") and not isinstance(env, gym.Env)


def make_env(env_id: str, **kwargs: Any) -> Any:
    """Builds an env from a Gymnasium id (``RadLetter-v0``, ...) or a PettingZoo id
    (``rad/ButtonsRooms-v0``, ...; a parallel env).

    Raises:
        ValueError: For an id neither registry knows (the message lists the rad_envs ids).
    """  # noqa: D205
    import rad_envs  # noqa: F401  (registers the Gymnasium ids)

    if env_id in gym.registry:
        return gym.make(env_id, **kwargs)
    parallel: dict = {}
    if importlib.util.find_spec("pettingzoo") is not None:
        try:
            import rad_envs.pettingzoo  # noqa: F401  (registers the PettingZoo ids)
        except ImportError:  # a rad_envs without PettingZoo envs
            pass
        import pettingzoo

        parallel = getattr(pettingzoo, "parallel_registry", {})
        if env_id in parallel:
            return pettingzoo.make("parallel", env_id, **kwargs)
    known = sorted(k for k in gym.registry if k.startswith("Rad")) + sorted(
        k for k in parallel if k.startswith("rad/")
    )
    raise ValueError(f"env: unknown id {env_id!r}; rad_envs ids: {', '.join(known)}")


def _load(spec: str) -> Any:
    """``module:attribute`` or ``path/to/file.py:attribute`` (dotted attributes too) → the
    object.
    """  # noqa: D205
    module, sep, attr = spec.rpartition(":")
    if not sep or not module or not attr:
        raise ValueError(f"policy: expected 'module:callable' or 'file.py:callable', got {spec!r}")
    try:
        if module.endswith(".py"):
            if not os.path.isfile(module):
                raise ImportError(f"no file {module}")
            name = f"_rad_envs_policy_{abs(hash(os.path.abspath(module)))}"
            loader = importlib.util.spec_from_file_location(name, module)
            obj = importlib.util.module_from_spec(loader)
            loader.loader.exec_module(obj)
        else:
            obj = importlib.import_module(module)
    except ImportError as e:
        raise ValueError(f"policy: cannot import {module!r} ({e})") from e
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ValueError(f"policy: {module!r} has no attribute {attr!r}") from None
    return obj


def _torch_tree(obs: Any, torch: Any) -> Any:
    if isinstance(obs, dict):
        return {k: _torch_tree(v, torch) for k, v in obs.items()}
    return torch.as_tensor(np.asarray(obs)).unsqueeze(0)


class _TorchPolicy:
    """A torchrl actor (a ``TensorDictModule``) as a callable observation → action.

    The observation becomes a ``TensorDict`` with the keys of the rad_envs torchrl envs and a
    batch of one (``"grid"``, ``"task"``, ...; multi-agent: under ``"agents"``, batch
    ``[1, n_agents]``); the action is read from ``action_key`` (one-hot actions are argmaxed).
    """

    def __init__(self, module: Any, agents: list[str] | None, action_key: Any = None) -> None:
        self.module = module
        self.agents = agents
        if action_key is None:
            action_key = ("agents", "action") if agents else "action"
        self.action_key = action_key
        self._last: dict[str, Any] = {}

    @staticmethod
    def _action(a: Any) -> int:
        a = a.detach().cpu()
        if a.numel() > 1:  # one-hot
            return int(a.float().argmax(-1))
        return int(a.reshape(()))

    def __call__(self, obs: Any) -> Any:
        import torch
        from tensordict import TensorDict

        if self.agents is None:
            td = TensorDict(_torch_tree(obs, torch), batch_size=[1])
        else:
            self._last.update(obs)  # agents that left keep their last observation
            rows = [self._last[a] for a in self.agents]
            stacked = {k: np.stack([r[k] for r in rows]) for k in ("grid",)}
            stacked["task"] = {k: np.stack([r["task"][k] for r in rows]) for k in rows[0]["task"]}
            td = TensorDict({"agents": _torch_tree(stacked, torch)}, batch_size=[1])
            td["agents"].batch_size = [1, len(self.agents)]
        with torch.no_grad():
            out = self.module(td)
        action = out.get(self.action_key)[0]
        if self.agents is None:
            return self._action(action)
        return {a: self._action(action[j]) for j, a in enumerate(self.agents) if a in obs}


def _is_torch_module(policy: Any) -> bool:
    nn = sys.modules.get("tensordict.nn")
    return nn is not None and isinstance(policy, nn.TensorDictModuleBase)


def resolve_policy(policy: Any, env: Any, seed: int | None = None) -> Callable[[Any], Any]:
    """The callable observation → action for ``policy``.

    Args:
        policy: None (uniformly random actions, seeded by ``seed``), ``"module:callable"``
            (imported), a torchrl actor (a ``tensordict.nn.TensorDictModule`` reading the
            observation keys of the rad_envs torchrl env and writing ``"action"``, or
            ``("agents", "action")`` for multi-agent envs), or any callable. For PettingZoo envs
            a callable receives the live agents' observations (a dict) and returns a dict of
            actions.
        env: The env the policy acts in.
        seed: Seeds the random policy's action spaces.

    Raises:
        ValueError: For a ``module:callable`` that cannot be loaded.
        TypeError: For anything else that is not callable.
    """
    parallel = _is_parallel(env)
    if policy is None:
        if parallel:
            for j, a in enumerate(env.possible_agents):
                env.action_space(a).seed(None if seed is None else seed + j)
            return lambda obs: {a: env.action_space(a).sample() for a in obs}
        env.action_space.seed(seed)
        return lambda obs: env.action_space.sample()
    if isinstance(policy, str):
        policy = _load(policy)
    if _is_torch_module(policy):
        return _TorchPolicy(policy, list(env.possible_agents) if parallel else None)
    if not callable(policy):
        raise TypeError(
            f"policy: expected a callable or a torchrl actor, got {type(policy).__name__}"
        )
    return policy


def record(
    env: Any,
    policy: Any = None,
    episodes: int = 1,
    path: str | os.PathLike = "episodes.rrd",
    *,
    seed: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    max_steps: int | None = None,
    adapter: Adapter | None = None,
    **options: Any,
) -> list[EpisodeSummary]:
    """Runs ``policy`` for ``episodes`` episodes of ``env`` and writes them to ``path``.

    Args:
        env: A Gymnasium id (``"RadLetter-v0"``, ``"RadToken-v0"``, ``"RadBisim-v0"``), a
            PettingZoo id (``"rad/ButtonsRooms-v0"``, ...), or an env (a ``gym.Env`` or a
            PettingZoo ``ParallelEnv``; it is not closed).
        policy: See :func:`resolve_policy` (default: random).
        episodes: How many episodes.
        path: The ``.rrd`` file; its directory must exist. It appears only once every episode
            is written (nothing is left behind on an error).
        seed: Seeds the first reset (later episodes continue the env's random stream) and the
            random policy.
        env_kwargs: Options for the env when ``env`` is an id.
        max_steps: Stop an episode after this many steps (the envs have time limits anyway).
        adapter: How to draw the env (default: :func:`rad_envs.rerun.adapter_for`).
        **options: Options of :class:`~rad_envs.rerun.Recording`.

    Returns:
        One :class:`~rad_envs.rerun.EpisodeSummary` per episode.

    Raises:
        FileNotFoundError, NotADirectoryError, IsADirectoryError, OSError: ``path`` cannot be
            written.
        TypeError: A vector env (use :class:`~rad_envs.rerun.RerunVectorRecorder`), an env no
            adapter knows, or a policy that is not callable.
        ValueError: Bad ``episodes``, ``max_steps``, ids or policy names.

    Examples:
        >>> from rad_envs.rerun import record
        >>> out = record("RadLetter-v0", episodes=3, path="ep.rrd", seed=0)  # doctest: +SKIP
    """
    for name, value in (("episodes", episodes), ("max_steps", max_steps)):
        if value is None and name == "max_steps":
            continue
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
            raise ValueError(f"{name}: expected an int >= 0, got {value!r}")
    made = isinstance(env, str)
    env_name = env if made else type(getattr(env, "unwrapped", env)).__name__
    if made:
        env = make_env(env, **(env_kwargs or {}))
    elif env_kwargs:
        raise ValueError("env_kwargs: only for an env given by its id")
    try:
        if isinstance(env, gym.vector.VectorEnv):
            raise TypeError(
                "env: record() runs single envs; wrap a vector env in "
                "rad_envs.rerun.RerunVectorRecorder to record one env of the batch"
            )
        parallel = _is_parallel(env)
        act = resolve_policy(policy, env, seed)
        what = policy if isinstance(policy, str) else getattr(policy, "__name__", None)
        what = what or ("random" if policy is None else type(policy).__name__)
        note = f"env: {env_name}; policy: {what}; seed: {seed}; episodes: {episodes}"
        options.setdefault("description", note)
        wrapper_cls = RerunParallelRecorder if parallel else RerunRecorder
        wrapper = wrapper_cls(env, path, adapter=adapter, **options)
    except BaseException:
        if made:
            env.close()
        raise
    rec = wrapper.recording
    try:
        for k in range(int(episodes)):
            obs, _ = wrapper.reset(seed=seed if k == 0 else None)
            steps = 0
            while max_steps is None or steps < max_steps:
                if parallel:
                    if not wrapper.agents:
                        break
                    live = {a: obs[a] for a in wrapper.agents}
                    obs, *_ = wrapper.step(act(live))
                else:
                    obs, _, term, trunc, _ = wrapper.step(act(obs))
                    if term or trunc:
                        break
                steps += 1
            if rec.recording:  # stopped by max_steps
                rec.end(False, False, outcome=f"stopped after max_steps={max_steps}")
        summaries = list(rec.summaries)
        rec.close()
    except BaseException:
        rec.abort()
        raise
    finally:
        if made:
            env.close()
    return summaries
