"""The base of the engine facades: one Rust batch of ``N`` envs, and the rules every family shares.

An engine owns its ``_core`` object and is the only code that talks to it. Every family follows
the same contract (the Rust ``rad_core::env`` docs):

- ``reset(seed, reset_mask)`` and ``step(actions, autoreset_mode)`` return a **flat dict** of
  fresh numpy arrays keyed by the buffer names the Rust core declares (:meth:`Engine.layout`);
  ``reset_into``/``step_into`` write into caller-owned arrays from :meth:`Engine.make_buffers`.
- Seeds: an int (env ``i`` gets stream ``first_index + i`` of it), one int or ``None`` per env,
  or ``None`` (keep). The first reset without a seed draws one from the operating system's
  entropy (:func:`entropy_seed`), so unseeded runs differ.
- An env must be reset before its first step, and without autoreset after its episode ended;
  stepping it otherwise raises :class:`gymnasium.error.ResetNeeded` with nothing changed.
- Arguments are validated once, in the Rust binding, with errors naming the argument; the
  facades only make sure a value reaches it whole (``rad_envs._checks``).

Engines pickle and deep-copy: the copy continues bit-identically (the constructor arguments
and every env's state, random generators included, are saved; a tampered state is refused with a
``ValueError``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.error import ResetNeeded

from rad_envs import _core


def arguments(frame_locals: dict[str, Any]) -> dict[str, Any]:
    """A constructor's arguments from its ``locals()`` (called first thing), for pickling."""
    return {k: v for k, v in frame_locals.items() if k not in ("self", "__class__")}


def entropy_seed() -> int:
    """A fresh seed in ``0..2**63`` from the operating system's entropy."""
    return int(np.random.SeedSequence().entropy % (1 << 63))


class Engine:
    """``num_envs`` envs of one family stepped in one Rust call (the shared part).

    Thread safety: an engine is not safe to share between threads; each call runs with the GIL
    released, and a second thread calling into the same engine meanwhile gets a
    ``RuntimeError`` (the object is borrowed).
    """

    def __init__(self, core: Any, init: dict[str, Any]) -> None:
        self._core = core
        self._init = init
        self._seeded = False
        self._layout: dict[str, tuple[str, tuple[int, ...], str]] = {
            name: (dtype, tuple(shape), group)
            for name, (dtype, shape, group) in core.buffers().items()
        }

    def __getstate__(self) -> dict[str, Any]:
        return {"init": self._init, "state": self._core.save_state(), "seeded": self._seeded}

    def __setstate__(self, saved: dict[str, Any]) -> None:
        type(self).__init__(self, **saved["init"])
        self._core.load_state(saved["state"])
        self._seeded = saved["seeded"]

    @property
    def num_envs(self) -> int:
        """The number of envs ``N``."""
        return self._core.num_envs

    def layout(self) -> dict[str, tuple[str, tuple[int, ...], str]]:
        """Every buffer: ``{name: (dtype, shape, group)}``, group ``"obs"``, ``"step"`` or
        ``"final"`` (same-step autoreset's final observations, named ``final_<obs name>``).
        """  # noqa: D205
        return dict(self._layout)

    def make_buffers(self, final: bool = True) -> dict[str, np.ndarray]:
        """Zeroed arrays for every output (``final``: with the final observations), for
        :meth:`step_into` and :meth:`reset_into`.
        """  # noqa: D205
        return {
            name: np.zeros(shape, dtype)
            for name, (dtype, shape, group) in self._layout.items()
            if final or group != "final"
        }

    def _seed(self, seed: Any) -> Any:
        if seed is None and not self._seeded:
            seed = entropy_seed()
        self._seeded = True
        return seed

    def reset(self, seed: Any = None, reset_mask: Any = None) -> dict[str, np.ndarray]:
        """Resets the envs of ``reset_mask`` (all if None); returns every env's observation.

        Envs outside the mask report their current observation. The first reset must include
        every env.
        """
        with _reset_needed():
            return self._core.reset(self._seed(seed), reset_mask)

    def reset_into(
        self, buffers: dict[str, np.ndarray], seed: Any = None, reset_mask: Any = None
    ) -> None:
        """Like :meth:`reset`, writing the observation into ``buffers``."""
        with _reset_needed():
            self._core.reset_into(buffers, self._seed(seed), reset_mask)

    def step(self, actions: Any, autoreset_mode: str = "disabled") -> dict[str, np.ndarray]:
        """Steps every env under ``autoreset_mode`` (``"next_step"``, ``"same_step"`` or
        ``"disabled"``); returns every output as fresh arrays.
        """  # noqa: D205
        with _reset_needed():
            return self._core.step(actions, autoreset_mode)

    def step_into(
        self, actions: Any, buffers: dict[str, np.ndarray], autoreset_mode: str = "disabled"
    ) -> None:
        """Like :meth:`step`, writing into ``buffers`` (from :meth:`make_buffers`)."""
        with _reset_needed():
            self._core.step_into(actions, buffers, autoreset_mode)

    def bench(self, actions: np.ndarray, autoreset_mode: str = "next_step") -> float:
        """Seconds to step once per row of ``actions`` (``int64 [T, N, ...]``) in Rust, into
        buffers allocated once (the engine's speed without Python in the loop).
        """  # noqa: D205
        with _reset_needed():
            return self._core.bench(np.ascontiguousarray(actions, np.int64), autoreset_mode)


class _reset_needed:
    """Turns the core's ``ResetNeeded`` into Gymnasium's."""

    def __enter__(self) -> None:
        return None

    def __exit__(self, kind: Any, value: Any, tb: Any) -> bool:
        if kind is not None and issubclass(kind, _core.ResetNeeded):
            raise ResetNeeded(str(value)) from None
        return False
