"""Instructions per env step of the Python vector APIs, in two source trees (callgrind A/B).

    python benchmarks/callgrind_ab.py OTHER_TREE [letter bisim buttons]

Runs ``valgrind --tool=callgrind`` on a short rollout of each family (256 envs, random actions,
one thread) at 10 and at 110 steps, in this tree and in ``OTHER_TREE`` (a worktree of another
commit with its extension built into it), and prints (count at 110 − count at 10) / (100 × 256)
for both: a before/after figure that the other load on a shared machine does not disturb.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

N = 256
ROLLOUT = """
import sys, numpy as np, gymnasium as gym
import rad_envs
fam, n, t = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
rng = np.random.default_rng(1)
if fam in ("letter", "bisim"):
    env = gym.make_vec("RadLetter-v0" if fam == "letter" else "RadBisim-v0", num_envs=n)
    env.reset(seed=0)
    for a in rng.integers(0, 4 if fam == "letter" else 10, (t, n)):
        env.step(a)
else:
    try:
        from rad_envs.engines import ButtonsRoomsEngine
    except ImportError:  # before the engine facades
        from rad_envs.envs.buttons_rooms import ButtonsRooms
        env = ButtonsRooms(n, "2buttons_2agents", seed=0); env.reset()
        for _ in range(t):
            obs, _, _, _, info = env.step(rng.integers(0, 5, (n, 2)))
            done = info["env_terminated"] | info["env_truncated"]
            if done.any():
                env.reset_into(obs, done)
    else:
        env = ButtonsRoomsEngine(n, "2buttons_2agents"); env.reset(seed=0)
        for _ in range(t):
            env.step(rng.integers(0, 5, (n, 2)), "next_step")
"""


def instructions(tree: Path, family: str, steps: int) -> int:
    """Instructions callgrind counts for a rollout of ``steps`` steps in ``tree``."""
    out = Path(f"/tmp/callgrind_ab.{os.getpid()}.out")
    env = {**os.environ, "PYTHONPATH": str(tree), "RAYON_NUM_THREADS": "1"}
    cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable]
    cmd += ["-c", ROLLOUT, family, str(N), str(steps)]
    subprocess.run(cmd, cwd=tree, env=env, capture_output=True, check=True)
    text = out.read_text()
    out.unlink()
    return int(re.search(r"^summary: (\d+)", text, re.M).group(1))


def main() -> None:
    """Prints one line per family."""
    other = Path(sys.argv[1]).resolve()
    here = Path(__file__).resolve().parents[1]
    for family in sys.argv[2:] or ["letter", "bisim", "buttons"]:
        a, b = ((instructions(t, family, 110) - instructions(t, family, 10)) / (100 * N)
                for t in (other, here))  # fmt: skip
        print(f"{family}: {other.name} {a:.0f}, this tree {b:.0f}, ratio {b / a:.3f}", flush=True)


if __name__ == "__main__":
    main()
