"""Our pretraining learning curve next to the authors' JAX logs (return vs env steps and time).

    python benchmarks/pretrain_curves.py benchmarks/pretrain/learning_curve.csv \
        --out benchmarks/pretrain/vs_anchor.png

The JAX logs are the ``log_<seed>.csv`` files shipped in the ``rad-embeddings`` wheel (ternary
reward, γ 0.9, the same hyperparameters); their ``return_mean`` is the mean return over the
last 8192 episodes, which is what our ``return_mean_last`` column holds. Prints when each run
first reaches a mean return of 0.98, in steps and (for ours) seconds.
"""

from __future__ import annotations

import argparse
import csv
import glob
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read(path: str) -> list[dict[str, float]]:
    """Rows of a CSV table, or of a run log directory of torchrl's CSV logger.

    A run log (``<output>/logs/pretrain`` of ``rad-envs pretrain``) holds one ``step,value``
    file per metric under ``scalars/``; its rows are joined on the step.
    """
    scalars = os.path.join(path, "scalars")
    if os.path.isdir(scalars):
        rows: dict[int, dict[str, float]] = {}
        for name in ("return_mean_last", "seconds"):
            with open(os.path.join(scalars, name + ".csv")) as f:
                for step, value in csv.reader(f):
                    rows.setdefault(int(step), {"steps": float(step)})[name] = float(value)
        return [rows[k] for k in sorted(rows)]
    with open(path) as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def first_reaching(rows, key: str, level: float, x: str) -> float | None:
    return next((r[x] for r in rows if r[key] >= level), None)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "ours",
        nargs="+",
        help="run logs of rad-envs pretrain (<output>/logs/pretrain) or learning_curve.csv files",
    )
    p.add_argument(
        "--anchor",
        default="/root/.cache/rad_envs/venv-anchor/lib/python3.11/site-packages/rad_embeddings/storage",
    )
    p.add_argument("--out", default="vs_anchor.png")
    p.add_argument("--level", type=float, default=0.98)
    args = p.parse_args()
    fig, ax = plt.subplots(figsize=(7, 4))
    print(f"| run | steps to mean return {args.level} | wall time to it | final mean return |")
    print("|---|---:|---:|---:|")
    for path in sorted(glob.glob(os.path.join(args.anchor, "log_[0-9]*.csv"))):
        rows = read(path)
        seed = os.path.basename(path)[4:-4]
        ax.plot(
            [r["timestep"] for r in rows],
            [r["return_mean"] for r in rows],
            color="0.6",
            lw=1,
            label="JAX anchor logs" if seed == "0" else None,
        )
        s = first_reaching(rows, "return_mean", args.level, "timestep")
        print(f"| JAX anchor seed {seed} | {s or '–'} | – | {rows[-1]['return_mean']:.3f} |")
    for path in args.ours:
        rows = read(path)
        ax.plot(
            [r["steps"] for r in rows],
            [r["return_mean_last"] for r in rows],
            lw=2,
            label=f"rad_envs ({os.path.basename(os.path.dirname(path)) or path})",
        )
        s = first_reaching(rows, "return_mean_last", args.level, "steps")
        t = first_reaching(rows, "return_mean_last", args.level, "seconds")
        t_txt = f"{t:.0f} s" if t is not None else "–"
        print(
            f"| rad_envs {path} | {int(s) if s else '–'} | {t_txt} | "
            f"{rows[-1]['return_mean_last']:.3f} |"
        )
    ax.set_xlabel("env steps")
    ax.set_ylabel("mean return (last 8192 episodes)")
    ax.axhline(args.level, color="k", ls=":", lw=0.8)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)
    print(f"\nplot: {args.out}")


if __name__ == "__main__":
    main()
