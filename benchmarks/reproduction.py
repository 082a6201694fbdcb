"""The authors' training runs (AC-RL, ACC-MARL) on rad_envs: one run per call, resumable.

Run from the repository root (with the extension built into ``rad_envs/``):

    python benchmarks/reproduction.py ac-rl rad --seed 0                  # 500k frames
    python benchmarks/reproduction.py 2buttons_2agents rad_pbrs --seed 0  # 10M frames
    python benchmarks/reproduction.py 2buttons_2agents rad_pbrs --setting preset --frames 1000000

``EXPERIMENT`` is ``ac-rl`` (``RadToken-v0``, arms ``rad`` and ``no_rad``) or a buttons-and-rooms
layout (arms ``rad_pbrs``, ``rad_no_pbrs``, ``no_rad_pbrs``); ``--setting ours`` (our
settings: the trainer's defaults for that env) or ``preset`` (the authors' settings:
:mod:`rad_envs.train.presets`). The arm changes only the task encoder (``rad``: the frozen
shipped RAD encoder; ``no_rad``: a RAD encoder trained from scratch with the policy) and the
shaping (``pbrs``: ACC-MARL's potential-based shaping in training).

The curve goes to ``benchmarks/results/reproduction/<experiment>/<setting>_<arm>_seed<k>.csv``
(one row per update; held-out evaluations every ``--eval-every`` frames), rewritten as the run
goes, and a JSON summary beside it at the end. A checkpoint every ``--checkpoint-every`` frames
(``.../checkpoints/<setting>_<arm>_seed<k>/``, not committed) makes the same command, run
again, continue the run where it stopped: the finished curve and weights are those of one run
straight through (``tests/test_train_checkpoint.py``). A finished run, run again with a larger
``--frames``, is extended.
"""

from __future__ import annotations

import argparse
import ast
import csv
import dataclasses
import json
import os
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # idle BLAS threads spin on small machines

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from rad_envs.train import buttons_rooms, checkpoint, presets  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "reproduction"
LAYOUTS = ("2buttons_2agents", "2rooms_2agents", "4buttons_4agents", "4rooms_4agents")
EXPERIMENTS = ("ac-rl", *LAYOUTS)
#: Arm -> (encoder, shaping) per experiment kind.
ARMS = {
    "ac-rl": {"rad": ("frozen", False), "no_rad": ("scratch", False)},
    "layout": {
        "rad_pbrs": ("frozen", True),
        "rad_no_pbrs": ("frozen", False),
        "no_rad_pbrs": ("scratch", True),
    },
}
#: The budgets of the authors' logs (frames).
FRAMES = {"ac-rl": 500_000, "layout": 10_000_000}
#: The curve's columns: the issue's four first, then the rest of the trainer's.
FIELDS = [
    "frames",
    "success_train",
    "success_heldout",
    "success_heldout_greedy",
    "frames_per_s",
    *(k for k in buttons_rooms.CURVE_FIELDS if k not in ("frames", "frames_per_s")),
]
FIELDS = list(dict.fromkeys(FIELDS))


def config_for(
    experiment: str, setting: str, arm: str, seed: int, frames: int | None
) -> buttons_rooms.ButtonsRoomsPPOConfig:
    """The trainer config of one run."""
    kind = "ac-rl" if experiment == "ac-rl" else "layout"
    if arm not in ARMS[kind]:
        raise SystemExit(f"arm: expected one of {sorted(ARMS[kind])} for {experiment}, got {arm}")
    encoder, shaping = ARMS[kind][arm]
    if kind == "ac-rl":
        config = buttons_rooms.token_config(seed=seed)
    else:
        config = buttons_rooms.ButtonsRoomsPPOConfig(layout=experiment, seed=seed)
    if setting == "preset":
        config = presets.apply("ac-rl" if kind == "ac-rl" else "acc-marl", config)
    total = frames if frames is not None else FRAMES[kind]
    return replace(config, encoder=encoder, shaping=shaping, total_frames=total)


def overrides(items: list[str]) -> dict[str, Any]:
    """``FIELD=VALUE`` items as config fields (VALUE a Python literal, else a string)."""
    fields = {f.name for f in dataclasses.fields(buttons_rooms.ButtonsRoomsPPOConfig)}
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or name not in fields:
            raise SystemExit(f"--set: expected FIELD=VALUE with a config field, got {item!r}")
        try:
            out[name] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            out[name] = text
    return out


def write_rows(rows: list[dict[str, Any]], path: Path) -> None:
    """The curve as CSV (empty cells where a row has no evaluation)."""
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for row in rows:
            w.writerow({k: row.get(k, "") for k in FIELDS})
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> None:
    """Runs (or continues) one run and writes its curve and summary."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("experiment", choices=EXPERIMENTS)
    p.add_argument("arm")
    p.add_argument("--setting", choices=("ours", "preset"), default="ours")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=None, help="budget (default: the authors')")
    p.add_argument("--checkpoint-every", type=int, default=200_000)
    p.add_argument("--eval-every", type=int, default=None, help="default: the trainer's")
    p.add_argument("--eval-episodes", type=int, default=None, help="default: the trainer's")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a config field (a Python literal; repeatable), e.g. --set lr=1e-3; "
        "the run is then a trial of other settings: give it its own --output",
    )
    p.add_argument("--output", type=Path, default=RESULTS)
    args = p.parse_args(argv)
    config = config_for(args.experiment, args.setting, args.arm, args.seed, args.frames)
    extra: dict[str, Any] = {"threads": args.threads, **overrides(args.set)}
    if args.eval_every is not None:
        extra["eval_every"] = args.eval_every
    if args.eval_episodes is not None:
        extra["eval_episodes"] = args.eval_episodes
    config = replace(config, **extra)
    stem = f"{args.setting}_{args.arm}_seed{args.seed}"
    out = args.output / args.experiment
    out.mkdir(parents=True, exist_ok=True)
    ckpt_dir = out / "checkpoints" / stem
    curve_path = out / f"{stem}.csv"
    rows: list[dict[str, Any]] = []
    if checkpoint.path_in(ckpt_dir).is_file():
        saved = torch.load(checkpoint.path_in(ckpt_dir), weights_only=False)
        rows = list(saved["progress"]["curve"])
        print(f"resuming {stem} at {saved['progress']['frames']:,} frames", flush=True)

    def on_update(row: dict[str, Any]) -> None:
        rows.append(row)
        write_rows(rows, curve_path)
        if row.get("success_heldout", "") != "":
            print(
                f"{row['frames']:>10,} frames  train {row.get('success_train', float('nan')):.3f}"
                f"  held-out {row['success_heldout']:.3f} (greedy "
                f"{row['success_heldout_greedy']:.3f})  {row.get('frames_per_s', 0):.0f} frames/s",
                flush=True,
            )

    result = buttons_rooms.train(
        config,
        on_update,
        checkpoint_dir=ckpt_dir,
        checkpoint_every=args.checkpoint_every,
        resume=True,
    )
    write_rows(result.curve, curve_path)
    meta = buttons_rooms.summary(result)
    meta["command"] = " ".join(["python benchmarks/reproduction.py", *(argv or sys.argv[1:])])
    meta["experiment"], meta["setting"], meta["arm"] = args.experiment, args.setting, args.arm
    (out / f"{stem}.json").write_text(json.dumps(meta, indent=1) + "\n")
    print(f"curve: {curve_path}")


if __name__ == "__main__":
    main()
