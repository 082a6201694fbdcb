"""Compare the reproduction runs with the authors' logs: tables, targets and curves.

Reads the authors' curves extracted by ``benchmarks/reproduction_anchors.py`` and our runs,
``benchmarks/results/reproduction/<experiment>/<setting>_<arm>_seed<k>.csv`` (columns
``frames``, ``success_train``, optionally ``success_heldout``, ``seconds`` or ``frames_per_s``),
prints Markdown tables (the authors' measure at the frame counts the authors' tables use, frames
and wall clock to the authors' final mean, the share of the authors' logged frame counts at which
our mean is at or above theirs) and draws one figure per experiment (mean and 95 % t-band over
seeds) into ``benchmarks/results/reproduction/<experiment>.png``:

    python benchmarks/reproduction_report.py [--experiments ac-rl 2buttons_2agents ...]

A value "at N frames" is the last logged update at or before N frames (a step function), the
reading of the authors' own tables.

The authors' measure (``prob_success`` in their ``ppo.py``) is not one update's success: each
update appends the last reward of every agent-episode that ended in its rollouts to a deque of
``NUM_ENVS * NUM_STEPS`` entries and logs the share of positive ones, i.e. the success share
of the last 65,536 agent-episodes in ACC-MARL (32,768 team episodes with 2 agents, 16,384 with
4; all agents of a team end together with the team's reward) and of the last 2,048 episodes in
AC-RL, cumulative from the start until the deque is full (a logged value times 65,536 is a
whole number from about 4M frames on). The window spans many updates (about 100 in ACC-MARL at
first), so their curve lags the policy. Our runs log each update's share and episode count
(``success_train``, ``train_episodes``); the report computes the same statistic from them
(:func:`authors_measure`: the last ``AUTHORS_WINDOW`` episodes, the oldest update counted in
part), so both curves are the same quantity.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent / "results" / "reproduction"
EXPERIMENTS = ("ac-rl", "2buttons_2agents", "2rooms_2agents", "4buttons_4agents", "4rooms_4agents")
CHECKPOINTS = {
    "ac-rl": (100_000, 250_000, 500_000),
    **{e: (400_000, 1_000_000, 3_000_000, 10_000_000) for e in EXPERIMENTS[1:]},
}
# The arm whose final mean our runs must reach, per experiment (the anchors).
MAIN_ARM = {"ac-rl": "rad", **{e: "rad_pbrs" for e in EXPERIMENTS[1:]}}
#: Episodes (of the whole team) behind each of the authors' logged values: their deque of
#: NUM_ENVS * NUM_STEPS agent-episodes over the number of agents.
AUTHORS_WINDOW = {
    "ac-rl": 16 * 128,
    "2buttons_2agents": 64 * 1024 // 2,
    "2rooms_2agents": 64 * 1024 // 2,
    "4buttons_4agents": 64 * 1024 // 4,
    "4rooms_4agents": 64 * 1024 // 4,
}
NAME = re.compile(r"(?P<setting>[a-z0-9.-]+)_(?P<arm>[a-z_]+)_seed(?P<seed>\d+)\.csv")

Curve = tuple[np.ndarray, np.ndarray, np.ndarray]  # frames, success_train, seconds (NaN if unknown)


def read_curve(path: Path, key: str = "success_train", window: int = 0) -> Curve:
    """One run's curve; with ``window``, ``key`` read as the authors' measure over the last
    ``window`` episodes (:func:`authors_measure`; needs the ``train_episodes`` column).
    """  # noqa: D205
    frames, values, seconds, episodes = [], [], [], []
    elapsed = 0.0
    prev = 0
    with open(path) as f:
        for row in csv.DictReader(f):
            if row.get(key, "") in ("", None):
                continue
            n = int(float(row["frames"]))
            if row.get("seconds"):
                elapsed = float(row["seconds"])
            elif row.get("frames_per_s"):
                elapsed += (n - prev) / max(float(row["frames_per_s"]), 1e-9)
            else:
                elapsed = math.nan
            prev = n
            frames.append(n)
            values.append(float(row[key]))
            seconds.append(elapsed)
            episodes.append(float(row.get("train_episodes") or "nan"))
    values_a = np.array(values)
    if window:
        values_a = authors_measure(values_a, np.array(episodes), window)
    return np.array(frames), values_a, np.array(seconds)


def authors_measure(share: np.ndarray, episodes: np.ndarray, window: int) -> np.ndarray:
    """The success share of the last ``window`` episodes after each update.

    ``share[i]`` and ``episodes[i]`` are update ``i``'s success share and number of ended
    episodes. The oldest update in the window counts for the part of its episodes that fits
    (their order inside an update is not logged); before ``window`` episodes have ended, the
    share of all so far, as the authors' deque gives.
    """
    if np.isnan(episodes).any():
        raise ValueError("the authors' measure needs train_episodes on every row")
    wins = np.rint(np.nan_to_num(share) * episodes)
    cum_n = np.concatenate([[0.0], np.cumsum(episodes)])
    cum_s = np.concatenate([[0.0], np.cumsum(wins)])
    out = np.empty(len(share))
    for j in range(len(share)):
        start = cum_n[j + 1] - window  # the window covers episodes (start, cum_n[j + 1]]
        if start <= 0:
            out[j] = cum_s[j + 1] / cum_n[j + 1] if cum_n[j + 1] > 0 else math.nan
            continue
        k = np.searchsorted(cum_n, start, side="right") - 1  # update k holds episode `start`
        part = (cum_n[k + 1] - start) / episodes[k]  # the share of update k inside
        out[j] = (cum_s[j + 1] - cum_s[k + 1] + part * wins[k]) / window
    return out


def runs(experiment: str, trials: bool = False) -> dict[tuple[str, str], list[Curve]]:
    """(setting, arm) -> curves of its seeds; the authors' runs have setting ``authors``; with
    ``trials``, also the trial runs of other settings (``trials/<experiment>/``, named after
    what they change).
    """  # noqa: D205
    out: dict[tuple[str, str], list[Curve]] = defaultdict(list)
    folders = [(ROOT / "anchors" / experiment, 0), (ROOT / experiment, AUTHORS_WINDOW[experiment])]
    if trials:
        folders.append((ROOT / "trials" / experiment, AUTHORS_WINDOW[experiment]))
    for folder, window in folders:
        for path in sorted(folder.glob("*.csv")) if folder.exists() else ():
            m = NAME.fullmatch(path.name)
            if m:
                out[(m["setting"], m["arm"])].append(read_curve(path, window=window))
    return dict(out)


def heldout_table(experiment: str, trials: bool = False) -> str:
    """Our runs' held-out success (sampled / greedy actions) at the authors' frame counts."""
    points = CHECKPOINTS[experiment]
    groups: dict[tuple[str, str], list[tuple[Curve, Curve]]] = defaultdict(list)
    folders = [ROOT / experiment] + ([ROOT / "trials" / experiment] if trials else [])
    paths = [p for f in folders if f.exists() for p in sorted(f.glob("*.csv"))]
    for path in paths:
        m = NAME.fullmatch(path.name)
        if m:
            pair = (read_curve(path, "success_heldout"), read_curve(path, "success_heldout_greedy"))
            groups[(m["setting"], m["arm"])].append(pair)
    head = ["setting", "arm", "seeds", *(frames_fmt(p) for p in points)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * 3 + "---:|" * len(points)]
    for (setting, arm), pairs in sorted(groups.items()):
        cells = []
        for p in points:
            sampled = [v for c, _ in pairs if not math.isnan(v := at(c, p))]
            greedy = [v for _, c in pairs if not math.isnan(v := at(c, p))]
            cells.append(f"{np.mean(sampled):.2f} / {np.mean(greedy):.2f}" if sampled else "–")
        lines.append("| " + " | ".join([setting, arm, str(len(pairs)), *cells]) + " |")
    return "\n".join(lines)


def at(curve: Curve, n: int) -> float:
    """The value of the last update logged at or before ``n`` frames (NaN before the first)."""
    frames, values, _ = curve
    i = np.searchsorted(frames, n, side="right") - 1
    return float(values[i]) if i >= 0 and frames[-1] >= n * 0.98 else math.nan


def first_reaching(curve: Curve, level: float) -> tuple[float, float]:
    frames, values, seconds = curve
    hit = np.nonzero(values >= level)[0]
    return (float(frames[hit[0]]), float(seconds[hit[0]])) if len(hit) else (math.nan, math.nan)


def fmt(x: float, digits: int = 2) -> str:
    return "–" if math.isnan(x) else f"{x:.{digits}f}"


def frames_fmt(x: float) -> str:
    return "–" if math.isnan(x) else (f"{x / 1e6:.1f}M" if x >= 1e6 else f"{x / 1e3:.0f}k")


def table(experiment: str, all_runs: dict[tuple[str, str], list[Curve]]) -> str:
    points = CHECKPOINTS[experiment]
    authors_final = np.mean([c[1][-1] for c in all_runs.get(("authors", MAIN_ARM[experiment]), [])])
    head = ["setting", "arm", "seeds", *(frames_fmt(p) for p in points)]
    head += [f"frames to {authors_final:.2f}", "wall clock to it", "≥ authors' mean"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * 3 + "---:|" * (len(head) - 3)]
    authors = {arm: cs for (s, arm), cs in all_runs.items() if s == "authors"}
    for (setting, arm), curves in sorted(all_runs.items(), key=lambda kv: kv[0] != ("authors",)):
        cells = []
        for p in points:
            vals = [at(c, p) for c in curves]
            vals = [v for v in vals if not math.isnan(v)]
            if not vals:
                cells.append("–")
            elif len(vals) == 1:
                cells.append(fmt(vals[0]))
            else:
                cells.append(f"{min(vals):.2f}–{max(vals):.2f} ({np.mean(vals):.2f})")
        reach = [first_reaching(c, authors_final) for c in curves]
        f_hit = [f for f, _ in reach if not math.isnan(f)]
        s_hit = [s for _, s in reach if not math.isnan(s)]
        cells.append(f"{frames_fmt(np.mean(f_hit))} ({len(f_hit)}/{len(curves)})" if f_hit else "–")
        cells.append(f"{np.mean(s_hit) / 60:.0f} min" if s_hit else "–")
        cells.append(above_share(curves, authors.get(arm, [])) if setting != "authors" else "")
        lines.append("| " + " | ".join([setting, arm, str(len(curves)), *cells]) + " |")
    return "\n".join(lines)


def above_share(ours: list[Curve], theirs: list[Curve]) -> str:
    """Share of the authors' logged frame counts (within our budget) where our mean ≥ theirs."""
    if not theirs:
        return "–"
    grid = theirs[0][0]
    grid = grid[grid <= min(c[0][-1] for c in ours)]
    if len(grid) == 0:
        return "–"
    ok = [
        np.nanmean([at(c, n) for c in ours]) >= np.nanmean([at(c, n) for c in theirs]) for n in grid
    ]
    return f"{np.mean(ok):.0%} of {len(grid)}"


def plot(experiment: str, all_runs: dict[tuple[str, str], list[Curve]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import stats

    fig, ax = plt.subplots(figsize=(7, 4))
    for (setting, arm), curves in sorted(all_runs.items()):
        end = min(c[0][-1] for c in curves)
        grid = np.linspace(curves[0][0][0], end, 200)
        y = np.array([[at(c, int(n)) for n in grid] for c in curves])
        mean = np.nanmean(y, axis=0)
        style = "--" if setting == "authors" else "-"
        (line,) = ax.plot(grid, mean, style, label=f"{setting} {arm} ({len(curves)})")
        if len(curves) > 1:
            lo, hi = stats.t.interval(0.95, len(curves) - 1, mean, stats.sem(y, axis=0))
            ax.fill_between(grid, lo, hi, color=line.get_color(), alpha=0.15)
    ax.set_xlabel("frames")
    ax.set_ylabel("success, training episodes (the authors' measure)")
    ax.set_title(experiment)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--experiments", nargs="+", default=list(EXPERIMENTS), choices=EXPERIMENTS)
    p.add_argument("--no-plot", action="store_true")
    p.add_argument("--trials", action="store_true", help="add the trial runs to the tables")
    args = p.parse_args()
    for experiment in args.experiments:
        all_runs = runs(experiment, trials=args.trials)
        print(f"\n### {experiment}\n\n{table(experiment, all_runs)}")
        heldout = heldout_table(experiment, trials=args.trials)
        print(f"\nHeld-out success, sampled / greedy (mean over seeds):\n\n{heldout}")
        if not args.no_plot:
            plot(experiment, all_runs, ROOT / f"{experiment}.png")


if __name__ == "__main__":
    main()
