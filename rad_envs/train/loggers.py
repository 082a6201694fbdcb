"""Run logs through torchrl's loggers, and progress bars that third-party log lines leave intact.

Every trainer's per-update row (a dict of numbers) goes to a ``torchrl.record.loggers`` logger:
``csv`` (default: one ``<name>.csv`` of ``step,value`` lines per metric under
``<output>/logs/<run>/scalars/``), ``tensorboard`` (needs the ``tensorboard`` package) or
``none``. The run's config is logged as hyperparameters. A resumed run's CSV log is cut back
to its checkpoint (rows logged after it, which the resumed run logs again, are dropped), so that
it ends as a straight run's does.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import sys
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any, Literal

#: The ``--logger`` choices.
LoggerKind = Literal["csv", "tensorboard", "none"]


class RunLog:
    """One run's logger.

    Args:
        kind: ``"csv"``, ``"tensorboard"`` or ``"none"``.
        output: the run's output directory; logs go to ``output/logs/<name>``.
        name: the run's name (its folder under ``logs``).
    """

    def __init__(self, kind: LoggerKind, output: str | Path, name: str) -> None:
        self.kind = kind
        self.dir = Path(output) / "logs"
        self.name = name
        if kind == "none":
            self.logger = None
        elif kind == "csv":
            from torchrl.record.loggers.csv import CSVLogger

            self.logger = CSVLogger(exp_name=name, log_dir=str(self.dir))
        elif kind == "tensorboard":
            try:
                from torchrl.record.loggers.tensorboard import TensorboardLogger

                self.logger = TensorboardLogger(exp_name=name, log_dir=str(self.dir))
            except ImportError as e:
                raise ValueError(
                    f"logger: 'tensorboard' needs the tensorboard package (pip install "
                    f"tensorboard): {e}"
                ) from None
        else:
            raise ValueError(f"logger: expected 'csv', 'tensorboard' or 'none', got {kind!r}")

    @property
    def path(self) -> Path | None:
        """Where this run's logs are (None with ``kind="none"``)."""
        return None if self.logger is None else self.dir / self.name

    def log(self, row: Mapping[str, Any], step: int) -> None:
        """Logs every finite number of ``row`` at ``step`` (frames so far)."""
        if self.logger is None:
            return
        for key, value in row.items():
            if isinstance(value, bool) or not isinstance(value, int | float):
                continue
            if math.isfinite(value):
                self.logger.log_scalar(key, float(value), step=int(step))

    def restart(self, rows: Iterable[Mapping[str, Any]], step: str) -> None:
        """A CSV log rewritten to hold ``rows`` only, each logged at ``row[step]``.

        For a resumed run: ``rows`` are its checkpoint's curve, which the trainer does not
        report again; what the interrupted run logged after its checkpoint is dropped, and a row
        it did not log (stopped between writing the checkpoint and logging) is put back.
        Other kinds are left as they are.
        """
        if self.kind != "csv" or self.path is None:
            return
        for old in (self.path / "scalars").glob("*.csv"):
            old.unlink()  # before the logger opens it: files are opened at their first row
        for row in rows:
            self.log(row, int(row[step]))

    def hparams(self, config: Mapping[str, Any]) -> None:
        """Logs the run's config."""
        if self.logger is not None:
            self.logger.log_hparams({k: str(v) for k, v in config.items()})


@contextlib.contextmanager
def progress(total: int, unit: str, disable: bool = False) -> Iterator[Any]:
    """A tqdm bar on stderr; torchrl's INFO lines are held back and its warnings printed above it.

    torchrl logs ``INFO`` lines (e.g. "Initialized LazyTensorStorage") through its own stream
    handler, which would write into the middle of the bar; tqdm's ``logging_redirect_tqdm``
    routes them through ``tqdm.write`` instead.
    """
    from tqdm import tqdm
    from tqdm.contrib.logging import logging_redirect_tqdm

    torchrl_log = logging.getLogger("torchrl")
    level = torchrl_log.level
    torchrl_log.setLevel(max(level, logging.WARNING))
    try:
        with logging_redirect_tqdm(loggers=[torchrl_log]):
            bar = tqdm(total=total, unit=unit, unit_scale=True, disable=disable, file=sys.stderr)
            try:
                yield bar
            finally:
                bar.close()
    finally:
        torchrl_log.setLevel(level)


def run_logged(
    train: Callable[..., Any],
    config: Any,
    opts: Any,
    name: str,
    *,
    step: str = "frames",
    unit: str = "frame",
    postfix: Callable[[Mapping[str, Any]], dict[str, str]] | None = None,
    **train_kwargs: Any,
) -> tuple[Any, RunLog]:
    """``train(config, on_update=..., **train_kwargs)`` with a progress bar and a :class:`RunLog`.

    ``opts`` gives ``output``, ``logger`` and ``progress`` (a run-options dataclass); every row
    the trainer reports is logged at ``row[step]`` (with ``resume``, after the log is cut back
    to the checkpoint in ``checkpoint_dir``: :meth:`RunLog.restart`); a row with ``update`` 0
    (the untrained policy's evaluation) does not advance the bar; ``postfix(row)`` is shown
    beside it.
    """
    log = RunLog(opts.logger, opts.output, name)
    if train_kwargs.get("resume") and train_kwargs.get("checkpoint_dir") is not None:
        from rad_envs.train import checkpoint

        log.restart(checkpoint.saved_curve(train_kwargs["checkpoint_dir"]), step)
    log.hparams(dataclasses.asdict(config))
    fpb = config.frames_per_batch
    with progress(config.updates * fpb, unit, disable=not opts.progress) as bar:

        def on_update(row: dict[str, Any]) -> None:
            if step == "frames":  # a resumed run's first row jumps to its frames
                bar.update(int(row["frames"]) - bar.n)
            else:
                bar.update(fpb if row.get("update", 1) else 0)
            log.log(row, int(row[step]))
            shown = postfix(row) if postfix is not None else None
            if shown:
                bar.set_postfix(shown)

        result = train(config, on_update=on_update, **train_kwargs)
    return result, log


def show(**keys: str) -> Callable[[Mapping[str, Any]], dict[str, str]]:
    """A ``postfix`` for :func:`run_logged`: ``label=row[key]`` for the keys a row has."""
    return lambda row: {label: f"{row[k]:.2f}" for label, k in keys.items() if k in row}


__all__ = ["LoggerKind", "RunLog", "progress", "run_logged", "show"]
