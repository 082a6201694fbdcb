"""Sphinx configuration of the rad_envs documentation (``make docs`` builds it)."""

import sys
from pathlib import Path

# Document the tree being built (a worktree's in-place extension), not whatever is installed.
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from sphinx.errors import ConfigError  # noqa: E402

try:
    import rad_envs  # noqa: E402
except ModuleNotFoundError as e:
    if e.name != "rad_envs._core":
        raise
    # Said first, on its own: Sphinx follows any configuration error with a crash report.
    message = (
        f"docs/conf.py: the docs import rad_envs from {ROOT}, whose Rust extension "
        "(rad_envs/_core*.so) is not built. Run `make docs` (builds it, then the docs), or "
        "`make build-inplace` once and then `python -m sphinx docs out`."
    )
    print(message, file=sys.stderr)
    raise ConfigError(message) from None

# The env pages show the envs' own renders, drawn from the code being documented at every build
# (a second, seeded and cheap): nothing binary is committed, and the pictures cannot go stale.
sys.path.insert(0, str(Path(__file__).resolve().parent))
import make_figures  # noqa: E402

make_figures.main(Path(__file__).resolve().parent / "_static")

project = "rad_envs"
author = "the rad_envs authors"
copyright = "the rad_envs authors"
release = rad_envs.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
exclude_patterns = ["_build"]
templates_path = ["_templates"]

# Markdown pages (MyST): stable header anchors so comments can cite docs/semantics.md#letterworld.
myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3

# API reference: autosummary writes one page per module listed in docs/api.md.
autosummary_generate = True
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
napoleon_google_docstring = True
napoleon_numpy_docstring = False

html_theme = "furo"
html_title = f"rad_envs {release}"
html_static_path = ["_static"]


def _markdown_to_rst(app, what, name, obj, options, lines):
    """Turns the Markdown parts of env docstrings into reST, in place.

    Env docstrings use Minigrid's fixed Markdown sections (``## Action Space``) and pipe tables,
    which read well in ``help()``; autodoc parses docstrings as reST, so headings become rubrics
    and pipe tables list-tables.
    """
    out, i = [], 0
    while i < len(lines):
        line = lines[i]
        stripped = line.lstrip()
        indent = line[: len(line) - len(stripped)]
        if stripped.startswith("## "):
            out += [f"{indent}.. rubric:: {stripped[3:].strip()}", ""]
            i += 1
            continue
        if stripped.startswith("|") and stripped.rstrip().endswith("|"):
            rows = []
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                cells = [c.strip() for c in lines[i].strip().strip("|").split("|")]
                if not all(set(c) <= set("-: ") for c in cells):  # the header separator
                    rows.append(cells)
                i += 1
            out += [f"{indent}.. list-table::", f"{indent}   :header-rows: 1", ""]
            for row in rows:
                out += [f"{indent}   * - {row[0]}"] + [f"{indent}     - {c}" for c in row[1:]]
            out.append("")
            continue
        out.append(line)
        i += 1
    lines[:] = out


def setup(app):
    """Registers the docstring hook ahead of napoleon."""
    app.connect("autodoc-process-docstring", _markdown_to_rst, priority=400)
