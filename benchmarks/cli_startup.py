"""How long ``rad-envs`` takes to print a trainer's ``--help`` or a usage error.

Run from the repository root (``make build-inplace`` first):

    python benchmarks/cli_startup.py              # every case, 5 runs each, about 40 s
    python benchmarks/cli_startup.py --repeats 10

Each case is a fresh ``python -m rad_envs ...`` process (the wall time a user waits, imports
included); the median of the runs is reported with the spread and whether the process ended
with the expected exit status (0 for ``--help``, 2 for a usage error). The target is under
1.5 s for every case: none of them may import torch (``tests/test_cli.py`` checks that). The
load average is printed with the table, since a busy machine slows every import.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

#: (arguments, expected exit status).
CASES = [
    (["train", "--help"], 0),
    (["train", "--env", "rad/Rooms2-v0", "--help"], 0),
    (["pretrain", "--help"], 0),
    (["demo", "--help"], 0),
    (["train", "--num-envs", "0"], 2),
    (["pretrain", "--max-size", "300"], 2),
    (["demo", "--episodes", "-1"], 2),
    (["explain", "--help"], 0),
]


def time_case(args: list[str], status: int, repeats: int) -> tuple[float, float, float, bool]:
    """Median, min and max wall seconds of ``repeats`` runs, and whether each exited ``status``."""
    times, ok = [], True
    for _ in range(repeats):
        start = time.perf_counter()
        run = subprocess.run(
            [sys.executable, "-m", "rad_envs", *args], capture_output=True, text=True, check=False
        )
        times.append(time.perf_counter() - start)
        ok &= run.returncode == status and "Traceback" not in run.stderr
    return statistics.median(times), min(times), max(times), ok


def main() -> None:
    """Times every case and prints the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    print(f"{'command':<48} {'median s':>9} {'min':>6} {'max':>6}  exit as expected")
    for argv, status in CASES:
        med, lo, hi, ok = time_case(argv, status, args.repeats)
        print(f"{'rad-envs ' + ' '.join(argv):<48} {med:>9.2f} {lo:>6.2f} {hi:>6.2f}  {ok}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
