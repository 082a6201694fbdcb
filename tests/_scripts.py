"""Loads a benchmark script (``benchmarks/<name>.py``, not a package) as a module for tests."""

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def load_script(name: str):
    """``benchmarks/<name>.py`` as the module ``name`` (registered in ``sys.modules``)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


#: Prepended to a script by :func:`run_without_torch`: any ``import torch`` fails, as in an
#: install without torch.
NO_TORCH = """
import sys
class _NoTorch:
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ModuleNotFoundError(f"No module named {name!r}")
sys.meta_path.insert(0, _NoTorch())
"""


def run_without_torch(script: str) -> None:
    """Runs ``script`` in a fresh interpreter where torch cannot be imported; it must print ok."""
    import subprocess

    out = subprocess.run(
        [
            sys.executable,
            "-c",
            NO_TORCH + script + '\nassert "torch" not in sys.modules\nprint("ok")',
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("ok")
