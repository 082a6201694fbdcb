"""Running the authors' JAX stack (a separate virtualenv) from the benchmarks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ANCHOR_PYTHON = str(
    Path(os.environ.get("RAD_ANCHOR_VENV", "/root/.cache/rad_envs/venv-anchor")) / "bin/python"
)


def available() -> bool:
    return Path(ANCHOR_PYTHON).exists()


def run(script: str, *args: str) -> str:
    """Runs ``benchmarks/anchor/<script>`` under the anchor venv; returns its stdout."""
    if not available():
        sys.exit(
            f"the anchor venv is missing ({ANCHOR_PYTHON}): "
            "see benchmarks/README.md#the-authors-jax-stack"
        )
    out = subprocess.run(
        [ANCHOR_PYTHON, str(HERE / "anchor" / script), *args],
        check=True,
        capture_output=True,
        text=True,
        env={**os.environ, "JAX_PLATFORMS": "cpu", "WANDB_MODE": "disabled"},
    )
    return out.stdout


def run_json(script: str, *args: str) -> dict:
    return json.loads(run(script, *args).strip().splitlines()[-1])
