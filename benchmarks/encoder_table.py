"""Solve rates of encoders side by side, as a share of the best possible (ablation tables).

    rad-envs evaluate-encoder --encoder A.safetensors --pairs 2000 --json a.json
    python benchmarks/game_bound.py --pairs 2000 --json bound.json
    python benchmarks/encoder_table.py a.json b.json --bound bound.json --names A B

Each JSON is what ``rad-envs evaluate-encoder --json`` writes (one entry per task class, the
same pairs for every encoder when seed and pair count agree); ``bound.json`` is
``game_bound.py --json`` on the same pairs. Prints one markdown row per encoder and player (a
``--policy all`` JSON holds several players, its entries named ``"RAD (masked)"`` and so on):
the solve rate of each class and, in brackets, that rate over the best possible.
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
            entries = json.load(f)
        # "RAD (masked)" is the RAD class played by the masked player; plain "RAD" the head's argmax
        players: dict[str, dict[str, dict]] = {}
        for r in entries:
            c, _, player = r["task_class"].partition(" (")
            players.setdefault(player.rstrip(")"), {})[c] = r
        for player, rows in players.items():
            cells = []
            for c in classes:
                r = rows.get(c)
                cells.append(
                    "–" if r is None else f"{r['accepted']:.2%} ({r['accepted'] / bound[c]:.1%})"
                )
            coll = sum(r["collisions"] for r in rows.values())
            zero = all(r["bisimilar_zero"] == r["pairs"] for r in rows.values())
            label = name if len(players) == 1 else f"{name}, {player or 'greedy'}"
            print(f"| {label} | " + " | ".join(cells) + f" | {coll} | {'yes' if zero else 'no'} |")


if __name__ == "__main__":
    main()
