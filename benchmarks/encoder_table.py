"""Solve rates of encoders side by side, as a share of the best possible (ablation tables).

    rad-envs evaluate-encoder --encoder A.safetensors --pairs 2000 --json a.json
    python benchmarks/game_bound.py --pairs 2000 --json bound.json
    python benchmarks/encoder_table.py a.json b.json --bound bound.json --names A B

Each JSON is what ``rad-envs evaluate-encoder --json`` writes (one entry per task class, the
same pairs for every encoder when seed and pair count agree); ``bound.json`` is
``game_bound.py --json`` on the same pairs. Prints one markdown row per encoder: the greedy
solve rate of each class and, in brackets, that rate over the best possible.
"""

from __future__ import annotations

import argparse
import json


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", nargs="+")
    p.add_argument("--bound", required=True)
    p.add_argument("--names", nargs="*", default=None)
    args = p.parse_args()
    with open(args.bound) as f:
        bound = json.load(f)["solvable"]
    names = args.names or args.results
    classes = list(bound)
    print("| encoder | " + " | ".join(classes) + " | collisions | bisimilar at 0 |")
    print("|---|" + "---:|" * len(classes) + "---:|---:|")
    for name, path in zip(names, args.results, strict=True):
        with open(path) as f:
            # "RAD (masked)" is the RAD class played by another policy
            rows = {r["task_class"].split(" (")[0]: r for r in json.load(f)}
        cells = []
        for c in classes:
            r = rows.get(c)
            cells.append(
                "–" if r is None else f"{r['accepted']:.2%} ({r['accepted'] / bound[c]:.1%})"
            )
        coll = sum(r["collisions"] for r in rows.values())
        zero = all(r["bisimilar_zero"] == r["pairs"] for r in rows.values())
        print(f"| {name} | " + " | ".join(cells) + f" | {coll} | {'yes' if zero else 'no'} |")


if __name__ == "__main__":
    main()
