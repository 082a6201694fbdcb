"""Extract the authors' published training logs into benchmarks/results/reproduction/anchors/.

The anchors of the reproduction runs are the authors' own logs (MIT licence, copyright 2025
RAD-Embeddings): ``rad-dfa/ac-rl`` ``ac_rl/storage/log_seed_42_RAD_5_10_{rad,no_rad}.csv`` and
``rad-dfa/acc-marl`` ``acc_marl/storage/<layout>/log_<arm>_<seed>.csv``. Their column
``prob_success`` is the success share of the last ``NUM_ENVS * NUM_STEPS`` agent-episodes
(training tasks, sampled actions), a window over many updates (docs/semantics.md, "The authors'
success measure"); ``timestep`` counts frames (world steps). This script keeps
those two columns and ``fps``, one file per run, so the comparison needs no copy of their code:

    python benchmarks/reproduction_anchors.py --ac-rl PATH/TO/ac-rl --acc-marl PATH/TO/acc-marl

Each path is a checkout of the repository (or a bare git directory, read at ``HEAD``).
"""

from __future__ import annotations

import argparse
import csv
import io
import subprocess
from pathlib import Path

OUT = Path(__file__).resolve().parent / "results" / "reproduction" / "anchors"
LAYOUTS = ("2buttons_2agents", "2rooms_2agents", "4buttons_4agents", "4rooms_4agents")
MARL_ARMS = ("rad_pbrs", "rad_no_pbrs", "no_rad_pbrs")
COLUMNS = ("timestep", "prob_success", "fps")


def read(repo: Path, path: str) -> str:
    if (repo / path).exists():
        return (repo / path).read_text()
    return subprocess.run(
        ["git", "--git-dir", str(repo), "show", f"HEAD:{path}"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout


def extract(text: str, dest: Path) -> int:
    rows = list(csv.DictReader(io.StringIO(text)))
    dest.parent.mkdir(parents=True, exist_ok=True)
    with open(dest, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(("frames", "success_train", "frames_per_s"))
        for r in rows:
            w.writerow((int(float(r["timestep"])), r["prob_success"], f"{float(r['fps']):.0f}"))
    return len(rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ac-rl", type=Path, required=True)
    p.add_argument("--acc-marl", type=Path, required=True)
    args = p.parse_args()
    for arm in ("rad", "no_rad"):
        src = f"ac_rl/storage/log_seed_42_RAD_5_10_{arm}.csv"
        n = extract(read(args.ac_rl, src), OUT / "ac-rl" / f"authors_{arm}_seed42.csv")
        print(f"ac-rl {arm}: {n} rows")
    for layout in LAYOUTS:
        for arm in MARL_ARMS:
            for seed in range(5):
                src = f"acc_marl/storage/{layout}/log_{arm}_{seed}.csv"
                dest = OUT / layout / f"authors_{arm}_seed{seed}.csv"
                n = extract(read(args.acc_marl, src), dest)
                print(f"{layout} {arm} {seed}: {n} rows")


if __name__ == "__main__":
    main()
