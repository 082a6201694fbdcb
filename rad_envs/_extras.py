"""Optional dependencies: a missing one is reported with the extra that brings it."""

from __future__ import annotations

import importlib
from types import ModuleType


def require(module: str, extra: str, what: str) -> ModuleType:
    """``import module``, or an ``ImportError`` saying ``pip install 'rad_envs[extra]'``.

    Args:
        module: the module to import (``"safetensors.numpy"``).
        extra: the extra of ``pyproject.toml`` that installs it.
        what: the feature that needs it, for the message (``"Encoder.load"``).

    Raises:
        ImportError: the package is missing (the message names the extra); an import error
            from inside an installed package is raised as it is.
    """
    top = module.partition(".")[0]
    try:
        return importlib.import_module(module)
    except ImportError as e:
        if e.name is not None and e.name.partition(".")[0] != top:
            raise  # the package is there but something it imports is broken
        raise ImportError(f"{what} needs {top}: pip install 'rad_envs[{extra}]'") from e


def pyplot(extra: str, what: str) -> ModuleType:
    """``matplotlib.pyplot`` drawing to files (the Agg backend), imported by :func:`require`."""
    require("matplotlib", extra, what).use("Agg")
    return require("matplotlib.pyplot", extra, what)
