"""The Python examples of the docs pages run against the code they document.

Every ```python block of a page runs, in order, in one namespace per page (later blocks use
earlier ones' names), except a block right after a ``<!-- not run: why -->`` comment.
"""

import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
BLOCK = re.compile(r"(<!-- not run:[^>]*-->\s*)?```python\n(.*?)```", re.S)
PAGES = sorted(p.name for p in DOCS.glob("*.md") if "```python" in p.read_text())


def test_pages_with_examples_are_found():
    assert {"index.md", "letterworld.md", "bisim.md"} <= set(PAGES)


@pytest.mark.parametrize("page", PAGES)
def test_examples_run(page, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # anything an example writes lands here
    blocks = [code for skip, code in BLOCK.findall((DOCS / page).read_text()) if not skip]
    assert blocks, f"{page}: every example is marked not run"
    namespace: dict = {}
    for code in blocks:
        exec(compile(code, f"docs/{page}", "exec"), namespace)


def test_a_docs_build_without_the_extension_says_what_to_run(tmp_path):
    """``python -m sphinx docs out`` in a checkout with no built extension names the command."""
    import shutil
    import subprocess
    import sys

    root = DOCS.parent
    ignore = shutil.ignore_patterns("*.so", "__pycache__", "data")
    shutil.copytree(root / "rad_envs", tmp_path / "rad_envs", ignore=ignore)
    (tmp_path / "docs").mkdir()
    shutil.copy(DOCS / "conf.py", tmp_path / "docs")
    (tmp_path / "docs" / "index.md").write_text("# rad_envs\n")
    out = subprocess.run(
        [sys.executable, "-m", "sphinx", "-q", "docs", "out"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert out.returncode != 0
    first = out.stderr.strip().splitlines()[0]  # before Sphinx's own report
    assert first.startswith("docs/conf.py: the docs import rad_envs from"), out.stderr
    assert "`make build-inplace`" in first and "`make docs`" in first
