"""TorchRL loggers beside ``metrics.csv``: one config key, ``logger: none | csv | tensorboard | wandb | mlflow``.

Every trainer writes its metrics rows to ``metrics.csv`` through :class:`fuzzyrl.runs.MetricsWriter`;
that file stays the source of truth (it is what the plots, ``fuzzyrl sweep`` and the resume logic
read). With ``logger`` other than ``none``, the writer also mirrors each row to a TorchRL logger
(:func:`torchrl.record.loggers.get_logger`), built lazily at the first row, under ``<run>/logs/``
(``exp_name`` is the trainer's name)::

    logs/<exp_name>/scalars/<name>.csv     logger=csv: "step,value" lines, one file per column
    logs/<exp_name>/events.out.tfevents.*  logger=tensorboard
    logs/wandb/...                         logger=wandb: W&B's run files (W&B project "fuzzyrl", run
                                           name <exp_name>; set WANDB_MODE=offline to keep it local)
    logs/...                               logger=mlflow: an MLflow file store at ``file://<run>/logs``

What is mirrored (:meth:`MetricsLogger.scalars`): every column of the row whose text in
``metrics.csv`` reads as a finite number (``True`` / ``False`` read as 1 / 0), except the step
column and the ``skip`` columns; NaN and inf cells are left out. The step is the row's step column
(``step`` by default; a trainer may name another column or give a function of the row). With a
``group`` column (a text column such as P0's ``phase``) a scalar is named ``<group value>/<column>``.
Since both the live rows and the rows re-read from ``metrics.csv`` go through the same rule, the
scalars can always be rebuilt from ``metrics.csv``.

Resume: a resumed run cuts ``metrics.csv`` to its checkpoint (:meth:`fuzzyrl.runs.MetricsWriter.truncate`)
or starts it afresh (:meth:`~fuzzyrl.runs.MetricsWriter.reset`). TorchRL's loggers only append, so:

* ``csv``: the scalar files are rewritten from the rows ``metrics.csv`` keeps (atomically), so a
  resumed run's ``logs/`` holds no duplicated rows and ends byte-identical to an uninterrupted
  run's; a fresh start removes ``logs/<exp_name>/``;
* ``tensorboard``: a fresh start removes ``logs/<exp_name>/``; on a resume the events the killed run
  wrote after its checkpoint stay in its event file, and the resumed run writes those steps again
  in a new one (TorchRL's ``TensorboardLogger`` does not pass SummaryWriter's ``purge_step``);
* ``wandb`` and ``mlflow``: nothing is removed or rewritten; a resume starts a new W&B / MLflow run
  (TorchRL's resume of a W&B run needs the logger's own saved state, which the checkpoints do not
  hold), and rows after the checkpoint appear twice across the two. (Neither package is installed
  on the development box; these two paths are TorchRL's, untried here.)

So ``csv`` is the one TorchRL logger whose files are exact under kill and resume; the five
learning trainers default to ``none`` (their run directories are byte-identical to those made
without any TorchRL logger), PPO to ``csv``.

``check_logger`` is the config check: a value not in :data:`LOGGERS`, or one whose package is not
installed (``tensorboard``, ``wandb``, ``mlflow``), is a :class:`~fuzzyrl.config.ConfigError` naming
the key, before any run directory is made.

>>> import tempfile
>>> from pathlib import Path
>>> from fuzzyrl.runs import MetricsWriter
>>> d = Path(tempfile.mkdtemp())
>>> m = MetricsWriter(d / "metrics.csv", logger=MetricsLogger("csv", d / "logs", "demo"))
>>> m.write({"step": 10, "loss": 0.5, "phase": "a"}); m.write({"step": 20, "loss": 0.25, "phase": "a"})
>>> (d / "logs/demo/scalars/loss.csv").read_text()
'10,0.5\\n20,0.25\\n'
>>> m.truncate(lambda row: int(row["step"]) <= 10)
>>> (d / "logs/demo/scalars/loss.csv").read_text()
'10,0.5\\n'
>>> import shutil; shutil.rmtree(d)
"""

from __future__ import annotations

import importlib.util
import math
import shutil
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["LOGGERS", "PACKAGES", "check_logger", "make_logger", "MetricsLogger"]

LOGGERS = ("none", "csv", "tensorboard", "wandb", "mlflow")
"""values of a trainer's ``logger`` key"""
PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb", "mlflow": "mlflow"}
"""the package each TorchRL logger needs beyond torchrl (csv needs none)"""


def check_logger(key: str, value: Any) -> None:
    """Raise :class:`~fuzzyrl.config.ConfigError` unless ``value`` is one of :data:`LOGGERS` and
    the package it needs is installed (the message names ``key``, the value and what to do)."""
    from fuzzyrl.config import ConfigError, check_choice

    check_choice(key, value, LOGGERS)
    package = PACKAGES.get(value)
    if package and importlib.util.find_spec(package) is None:
        raise ConfigError(f"{key}: {value!r} needs the {package!r} package, which is not installed "
                          f"(pip install {package}); or use {key}=csv or {key}=none")


def make_logger(kind: str, log_dir: str | Path, exp_name: str):
    """TorchRL's logger of ``kind`` (one of :data:`LOGGERS`) writing under ``log_dir``, or None
    for ``none`` (:func:`torchrl.record.loggers.get_logger`; csv in ``log_dir/exp_name/``)."""
    check_logger("logger", kind)
    if kind == "none":
        return None
    from torchrl.record.loggers import get_logger

    Path(log_dir).mkdir(parents=True, exist_ok=True)
    if kind == "wandb":  # W&B's files go to log_dir/wandb/
        return get_logger(kind, str(log_dir), exp_name, wandb_kwargs={"project": "fuzzyrl"})
    return get_logger(kind, str(log_dir), exp_name)


def _number(text: str) -> float | None:
    """The finite number a ``metrics.csv`` cell reads as, else None."""
    if text in ("True", "False"):
        return float(text == "True")
    try:
        x = float(text)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _step(text: Any) -> int:
    try:
        return int(text)
    except (TypeError, ValueError):
        x = float(text)
        if not x.is_integer():
            raise ValueError(f"metrics step {text!r} is not an integer") from None
        return int(x)


class MetricsLogger:
    """Mirrors ``metrics.csv`` rows to a TorchRL logger (built at the first row).

    ``kind``: ``csv``, ``tensorboard``, ``wandb`` or ``mlflow``; ``log_dir``: the run's ``logs/``;
    ``exp_name``: the experiment's folder under it (the trainer's name); ``step``: the column holding
    the row's step, or a function ``row -> step`` of the row as ``metrics.csv`` text; ``group``: a
    column whose value prefixes the scalar names; ``skip``: columns never mirrored.
    """

    def __init__(self, kind: str, log_dir: str | Path, exp_name: str, *, step: str | Callable[[Mapping[str, str]], Any] = "step",
                 group: str | None = None, skip: Iterable[str] = ()):
        check_logger("logger", kind)
        if kind == "none":
            raise ValueError("MetricsLogger('none'): give no logger to MetricsWriter instead")
        self.kind, self.log_dir, self.exp_name = kind, Path(log_dir), exp_name
        self.step, self.group = step, group
        self.skip = set(skip) | ({step} if isinstance(step, str) else set()) | ({group} if group else set())
        self._logger = None

    @property
    def logger(self):
        """The TorchRL logger (made on first use)."""
        if self._logger is None:
            self._logger = make_logger(self.kind, self.log_dir, self.exp_name)
        return self._logger

    @property
    def exp_dir(self) -> Path:
        return self.log_dir / self.exp_name

    def scalars(self, row: Mapping[str, str]) -> tuple[int, list[tuple[str, float]]]:
        """``(step, [(name, value), ...])`` of one row as ``metrics.csv`` text (see the module doc)."""
        step = _step(self.step(row) if callable(self.step) else row[self.step])
        prefix = f"{row[self.group]}/" if self.group else ""
        out = []
        for k, text in row.items():
            if k in self.skip:
                continue
            x = _number(text)
            if x is not None:
                out.append((prefix + k, x))
        return step, out

    def log_row(self, row: Mapping[str, str]) -> None:
        """Log every scalar of one row (as written to ``metrics.csv``)."""
        step, values = self.scalars(row)
        logger = self.logger
        for name, x in values:
            logger.log_scalar(name, x, step=step)

    def close(self) -> None:
        """Close the logger's open files (a later row makes a new logger)."""
        if self._logger is None:
            return
        exp = getattr(self._logger, "experiment", None)
        files = getattr(exp, "files", None)
        if isinstance(files, dict):  # CSVExperiment keeps every scalar file open in append mode
            for fh in files.values():
                fh.close()
            files.clear()
        elif self.kind == "tensorboard" and callable(getattr(exp, "close", None)):
            exp.close()  # SummaryWriter: flush and close the event file
        self._logger = None

    def rewrite(self, rows: Sequence[Mapping[str, str]]) -> None:
        """After ``metrics.csv`` was cut to ``rows``: the csv scalar files rebuilt from them
        (byte-identical to logging those rows live); other loggers keep what they wrote."""
        self.close()
        if self.kind != "csv":
            return
        from fuzzyrl.runs import atomic_write_text

        lines: dict[str, list[str]] = {}
        for row in rows:
            step, values = self.scalars(row)
            for name, x in values:
                lines.setdefault(name, []).append(f"{step},{x}\n")  # CSVExperiment.add_scalar's format
        scalars = self.exp_dir / "scalars"
        keep = {scalars / f"{name}.csv" for name in lines}
        if scalars.is_dir():
            for f in scalars.rglob("*.csv"):
                if f not in keep:
                    f.unlink()
        for name, text in lines.items():
            atomic_write_text(scalars / f"{name}.csv", "".join(text))

    def clear(self) -> None:
        """A fresh start: remove what the logger wrote (``logs/<exp_name>/`` for csv and tensorboard)."""
        self.close()
        if self.kind in ("csv", "tensorboard") and self.exp_dir.is_dir():
            shutil.rmtree(self.exp_dir)
