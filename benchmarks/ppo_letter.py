"""PPO on RadLetter-v0 with four task representations: frozen RAD, end to end, fine-tuned, none.

The claim under test (cDFA, NeurIPS 2024; RAD, NeuS 2025): a policy conditioned on a frozen
pretrained DFA encoder learns faster and better than one that learns the same encoder end to end
from scratch, and one without task information barely learns. Every run is
:func:`rad_envs.train.letter.train` with the same settings except ``encoder``.

    python benchmarks/ppo_letter.py         # 3 conditions × 3 seeds, 500k frames, 10 letters
    python benchmarks/ppo_letter.py --frames 8192 --seeds 0 --conditions frozen --output /tmp/x

The cDFA LetterWorld benchmark (conjunctions of RAD DFAs over 12 letters, the AND-node encoder;
``benchmarks/README.md`` gives the encoder it ran with)::

    python benchmarks/ppo_letter.py --sampler compositional_rad --n-letters 12 \
        --conditions frozen finetune scratch no_task --total-frames 2000896 \
        --eval-every 100000 --pretrained ENCODER.safetensors --output benchmarks/results/cdfa_letter

(2,000,896 frames: 977 whole batches of 2,048, at least 2M). An arm alone, without an AND-node
encoder at hand, also needs ``--encoder`` (the base config the arms replace is validated too):
``--encoder no_task --conditions no_task``.

Each run checkpoints every ``--checkpoint-every`` frames under ``<output>/checkpoints/`` (ignored
by git but for the latest of a run left unfinished, which is committed so that another machine
continues it); the same command, run again, resumes every unfinished run and skips finished
ones.

Runs go to a process pool (``--jobs``, one torch thread each: on 2 cores two independent runs
beat one run on two threads or with two collector processes; see benchmarks/README.md).
Outputs in ``--output``: ``<condition>_seed<k>.csv`` (learning curve) and ``.json`` (summary),
``learning_curves.png`` (mean ± 95% CI over seeds) and ``results.md`` (the table);
``--report-only`` redraws those two from the runs finished so far and trains nothing.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np

from rad_envs.cli import UsageError, parse_command
from rad_envs.train import letter

LABELS = {
    "frozen": "frozen RAD encoder",
    "scratch": "encoder end to end",
    "finetune": "RAD encoder fine-tuned",
    "no_task": "no task information",
}


def run_one(config: letter.LetterPPOConfig, output: str, checkpoint_every: int = 0) -> dict:
    """Trains one run (resumed from its checkpoint, if any) and writes its CSV and JSON;
    returns the JSON summary (a finished run's, read back, without training again).
    """  # noqa: D205
    stem = Path(output) / f"{config.encoder}_seed{config.seed}"
    done = stem.with_suffix(".json")
    if done.is_file():
        meta = json.loads(done.read_text())
        if meta["config"] == json.loads(json.dumps(asdict(config))):
            return meta
    result = letter.train(
        config,
        checkpoint_dir=Path(output) / "checkpoints" / stem.name if checkpoint_every else None,
        checkpoint_every=checkpoint_every,
        resume=checkpoint_every > 0,
    )
    letter.write_curve(result.curve, stem.with_suffix(".csv"))
    meta = letter.run_metadata(result)
    stem.with_suffix(".json").write_text(json.dumps(meta, indent=1))
    return meta


def _read_curve(path: Path) -> list[dict]:
    import csv

    with open(path) as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r["frames"] = float(r["frames"])
    return rows


def _mean_sd(xs: list[float]) -> str:
    xs = [x for x in xs if not math.isnan(x)]
    if not xs:
        return "–"
    if len(xs) == 1:
        return f"{xs[0]:.3f}"
    return f"{np.mean(xs):.3f} ± {np.std(xs, ddof=1):.3f}"


def _frames(xs: list[float]) -> str:
    hit = [x for x in xs if not math.isnan(x)]
    if not hit:
        return f"not reached (0/{len(xs)})"
    return f"{np.mean(hit) / 1e3:.0f}k ({len(hit)}/{len(xs)} seeds)"


def summarize(output: Path, conditions: list[str], seeds: list[int]) -> str:
    """``results.md`` and ``learning_curves.png`` from the runs' files in ``output``: each
    condition over those of ``seeds`` it has finished (a grid still running is drawn so far).
    """  # noqa: D205
    runs = {c: [s for s in seeds if (output / f"{c}_seed{s}.json").is_file()] for c in conditions}
    conditions = [c for c in conditions if runs[c]]
    if not conditions:
        raise FileNotFoundError(f"no finished run in {output}")
    metas = {
        c: [json.loads((output / f"{c}_seed{s}.json").read_text()) for s in runs[c]]
        for c in conditions
    }
    curves = {
        LABELS[c]: [_read_curve(output / f"{c}_seed{s}.csv") for s in runs[c]] for c in conditions
    }
    frames = metas[conditions[0]][0]["frames"]
    letter.plot_curves(
        curves,
        output / "learning_curves.png",
        title=f"PPO on RadLetter-v0 ({metas[conditions[0]][0]['config']['sampler']} tasks), "
        f"{frames / 1e6:.2f}M frames",
    )
    families = list(metas[conditions[0]][0]["ood"])
    lines = [
        "| task representation | seeds | success at budget | discounted return | frames to 50% | "
        "frames to 90% | wall time per run | frames/s (training loop) |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for c in conditions:
        m = metas[c]
        lines.append(
            f"| {LABELS[c]} | {', '.join(map(str, runs[c]))} | "
            f"{_mean_sd([x['final']['success_rate'] for x in m])} | "
            f"{_mean_sd([x['final']['discounted_return'] for x in m])} | "
            f"{_frames([x['frames_to_50'] for x in m])} | "
            f"{_frames([x['frames_to_90'] for x in m])} | "
            f"{np.mean([x['seconds'] for x in m]):.0f} s | "
            f"{np.mean([x['frames_per_s'] for x in m]):.0f} |"
        )
    lines += [
        "",
        "Success rate of the final policy per task family (the training family first; the "
        "others are out of distribution):",
        "",
        "| task representation | " + " | ".join(families) + " |",
        "|---|" + "---:|" * len(families),
    ]
    for c in conditions:
        cells = [_mean_sd([x["ood"][f]["success_rate"] for x in metas[c]]) for f in families]
        lines.append(f"| {LABELS[c]} | " + " | ".join(cells) + " |")
    at0 = [_read_curve(output / f"{conditions[0]}_seed{s}.csv")[0] for s in runs[conditions[0]]]
    lines += [
        "",
        f"Untrained policy (frame 0): success {_mean_sd([float(r['success_rate']) for r in at0])}"
        f", discounted return {_mean_sd([float(r['discounted_return']) for r in at0])}.",
        f"Machine: {platform.machine()}, {os.cpu_count()} cpus; load average at the start and "
        "end of each run: "
        + ", ".join(
            "/".join(f"{v:.1f}" for v in x["load_average_start_end"])
            for c in conditions
            for x in metas[c]
        )
        + ".",
    ]
    text = "\n".join(lines) + "\n"
    (output / "results.md").write_text(text)
    return text


@dataclass
class Options:
    """The benchmark's own options (the trainer's follow)."""

    conditions: tuple[Literal["frozen", "scratch", "finetune", "no_task"], ...] = (
        "frozen",
        "scratch",
        "finetune",
    )
    """Task representations to compare."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """Seeds per condition."""
    jobs: int = min(2, os.cpu_count() or 1)
    """Runs in parallel."""
    output: Path = Path("benchmarks/results/ppo_letter")
    """Where runs and the table go."""
    checkpoint_every: int = 200_000
    """Frames between a run's checkpoints (0: none, and no resuming)."""
    report_only: bool = False
    """Train nothing: redraw the table and the plot from the runs finished in ``output``."""


def main(argv: list[str] | None = None) -> int:
    """Runs the grid of conditions × seeds, then writes the table and the plot."""
    # 10 letters, not the trainer's 12: the setting of the committed results (benchmarks/README.md)
    default = letter.LetterPPOConfig(total_frames=500_000, eval_every=25_000, n_letters=10)
    try:
        args, base = parse_command(
            sys.argv[1:] if argv is None else argv,
            "ppo_letter.py",
            Options,
            default,
            __doc__.split("\n\n")[0],
        )
    except UsageError as e:
        sys.exit(f"ppo_letter.py: error: {e}")
    out = Path(args.output)
    if args.report_only:
        print(summarize(out, list(args.conditions), list(args.seeds)))
        return 0
    out.mkdir(parents=True, exist_ok=True)
    configs = [replace(base, encoder=c, seed=s) for c in args.conditions for s in args.seeds]
    for c in configs:
        c.validate()
    start = time.perf_counter()
    if args.jobs == 1:
        results = ((c, run_one(c, str(out), args.checkpoint_every)) for c in configs)
    else:
        # "spawn": runs may start collector processes of their own; fork after torch is unsafe.
        ctx = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(max_workers=args.jobs, mp_context=ctx)
        futures = {pool.submit(run_one, c, str(out), args.checkpoint_every): c for c in configs}
        results = ((c, fut.result()) for fut, c in futures.items())
    for c, meta in results:
        print(
            f"{c.encoder} seed {c.seed}: success {meta['final']['success_rate']:.3f}, "
            f"{meta['frames']} frames in {meta['seconds']:.0f} s "
            f"({meta['frames_per_s']:.0f} frames/s)",
            flush=True,
        )
    if args.jobs > 1:
        pool.shutdown()
    print(f"all runs: {time.perf_counter() - start:.0f} s with {args.jobs} jobs\n")
    print(summarize(out, list(args.conditions), list(args.seeds)))
    print(f"wrote {out}/results.md, {out}/learning_curves.png and one CSV + JSON per run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
