"""``rad-envs demo``: the main job. PPO on RadLetter-v0 with the shipped RAD encoder, then proof.

It trains a LetterWorld policy that observes its task as the frozen pretrained embedding
(:mod:`rad_envs.train.letter`, ``encoder="frozen"``) for a few minutes on the CPU, evaluates it on
fresh tasks of every family, and writes, in ``--output``:

- ``learning_curve.png``: success rate and discounted return on held-out tasks (the numbers:
  ``logs/demo/``, torchrl's CSV logger);
- ``policy.safetensors`` (+ ``.json``: the config and results);
- ``episodes.rrd``: evaluation episodes of the trained policy for the rerun viewer.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from rad_envs.train import letter
from rad_envs.train.config import DEMO_DEFAULTS as DEFAULTS


def run(opts: Any, config: letter.LetterPPOConfig) -> int:
    """Train, evaluate, plot, save, record; print where everything is.

    ``opts``: :class:`rad_envs.cli.DemoOptions` (output, logger, progress, episodes).
    """
    from rad_envs.train.loggers import run_logged, show

    out = Path(opts.output)
    out.mkdir(parents=True, exist_ok=True)
    print(
        f"Training PPO on RadLetter-v0 (7×7, {config.n_letters} letters, RAD tasks up to "
        f"{config.max_size} states) with the shipped frozen RAD encoder for "
        f"{config.updates * config.frames_per_batch:,} frames.",
        flush=True,
    )
    postfix = show(success="success_rate")
    result, log = run_logged(letter.train, config, opts, "demo", postfix=postfix)
    letter.plot_curves(
        {"frozen RAD encoder": [result.curve]},
        out / "learning_curve.png",
        title="rad-envs demo: PPO on RadLetter-v0, held-out RAD tasks",
    )
    meta = letter.run_metadata(result)
    agent = result.agent
    letter.save_agent(agent, config, out / "policy.safetensors")
    (out / "policy.json").write_text(json.dumps(meta, indent=1))  # config and results
    first, last = result.curve[0], result.curve[-1]
    print(
        f"\n{last['frames']:,} frames in {result.train_seconds:.0f} s of training "
        f"({meta['frames_per_s']:.0f} frames/s) plus {result.profile['evaluate']:.0f} s of "
        "evaluation."
    )
    print(
        f"Success on {config.eval_episodes} held-out RAD tasks: {first['success_rate']:.1%} "
        f"untrained → {last['success_rate']:.1%} trained (discounted return "
        f"{first['discounted_return']:.3f} → {last['discounted_return']:.3f})."
    )
    print("Final policy, other task families (out of distribution):")
    for family, r in result.ood.items():
        length = r["episode_length"]
        print(f"  {family:24s} success {r['success_rate']:.1%}, mean length {length:.0f}")
    rrd = _record(agent, config, opts.episodes, out / "episodes.rrd")
    print(f"\nlearning curve: {out / 'learning_curve.png'}")
    if log.path is not None:
        print(f"run log:        {log.path} (torchrl {log.kind} logger)")
    print(f"policy weights: {out / 'policy.safetensors'} (config and results: .json beside it)")
    if rrd is not None:
        print(f"recording:      {rrd} — open it with: rerun {rrd}")
    return 0


def _record(
    agent: letter.LetterAgent, config: letter.LetterPPOConfig, episodes: int, path: Path
) -> Path | None:
    """Evaluation episodes of the trained policy as an .rrd file (None without rerun)."""
    try:
        from rad_envs.rerun import record
    except ImportError as e:
        print(f"no recording: {e}", file=sys.stderr)
        return None
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    env_kwargs = letter.gym_env_kwargs(config)
    with set_exploration_type(ExplorationType.RANDOM):
        summaries = record(
            "RadLetter-v0",
            letter.observation_policy(agent, config=config),
            episodes,
            path,
            seed=config.seed,
            env_kwargs=env_kwargs,
        )
    won = sum("accepted" in s.outcomes.values() for s in summaries)
    print(f"recorded {len(summaries)} evaluation episodes ({won} accepted)")
    return path


__all__ = ["DEFAULTS", "run"]
