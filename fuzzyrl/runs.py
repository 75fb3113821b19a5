"""Run directories, atomic writes and resumable checkpoints.

A training run owns one directory ``runs/<name>-<YYYYmmdd-HHMMSS>/``::

    config.yaml        the resolved config (every field, after preset and overrides)
    metrics.csv        one row per logged step (header fixed by the first row)
    checkpoints/       last.pt (and any named ones), loaded with ``weights_only=True``
    plots/             PNG figures
    policy/            exported policies (TorchScript, torch.export, FLL)
    logs/              a TorchRL logger's files, with a trainer's ``logger`` key other than none
                       (``logs/<trainer>/scalars/<column>.csv`` for csv; :mod:`fuzzyrl.loggers`)

Every file is written atomically: to a temporary name in the same directory, flushed, then
``os.replace``d over the target, so a crash mid-write never destroys what was already on disk.
A temporary is named ``.<name>.<random>.tmp`` (hidden, and no reader globs ``*.tmp``); one left
by a killed process is removed when the run directory is next opened (:meth:`RunDir.open`).
New files get the mode ordinary ``open`` would give them (0644 under the usual umask 022), like
``metrics.csv``.

Resume: a trainer that finds a checkpoint truncates ``metrics.csv`` to the checkpoint's step
(:meth:`MetricsWriter.truncate`); one that finds none starts it afresh (:meth:`MetricsWriter.reset`),
so rows a killed run wrote after its last checkpoint are never duplicated; a TorchRL ``csv``
logger's scalar files are rebuilt from the rows kept (:mod:`fuzzyrl.loggers`).
"""

from __future__ import annotations

import csv
import io
import os
import pickle
import sys
import tempfile
import time
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

__all__ = [
    "RunDir",
    "atomic_write_bytes",
    "atomic_write_text",
    "save_checkpoint",
    "load_checkpoint",
    "CheckpointError",
    "MetricsWriter",
]


def _file_mode() -> int:
    old = os.umask(0o022)  # read the umask (and put it back)
    os.umask(old)
    return 0o666 & ~old


_MODE = _file_mode()
TMP_SUFFIX = ".tmp"
"""suffix of the temporaries of :func:`atomic_write_bytes` (their names also start with a dot)"""


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TMP_SUFFIX, dir=path.parent)
    try:
        os.fchmod(fd, _MODE)  # mkstemp makes 0600; the file gets the mode open() would give it
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def _canonical(x: Any) -> Any:
    """``x`` with fresh containers and interned strings: pickle's memo follows object identity,
    so equal states built differently (a resumed run's loaded strings next to new ones) would
    otherwise give different bytes."""
    if isinstance(x, str):
        return sys.intern(x)
    if isinstance(x, Mapping):
        return {_canonical(k): _canonical(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_canonical(v) for v in x]
    if isinstance(x, tuple) and not hasattr(x, "_fields"):
        return tuple(_canonical(v) for v in x)
    return x


def save_checkpoint(path: str | Path, state: Mapping[str, Any]) -> Path:
    """Save a checkpoint atomically.

    ``state`` may hold tensors, numbers, strings, lists, tuples and dicts of those: exactly what
    ``torch.load(weights_only=True)`` reads back, so loading a checkpoint can never run code.
    Equal states give equal bytes (containers and strings are canonicalised first), so a resumed
    run's checkpoints are byte-identical to an uninterrupted run's.
    """
    buffer = io.BytesIO()
    torch.save(_canonical(dict(state)), buffer)
    return atomic_write_bytes(path, buffer.getvalue())


class CheckpointError(ValueError):
    """A file that is not a checkpoint :func:`load_checkpoint` may load (nothing in it ran)."""


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint written by :func:`save_checkpoint` (``weights_only=True``: tensors and
    plain data only; a file holding anything else is refused with :class:`CheckpointError`, and
    nothing from it runs)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, zipfile.BadZipFile) as err:
        text = str(err)
        why = text.split("WeightsUnpickler error:", 1)[-1] if "WeightsUnpickler error:" in text else text
        why = " ".join(why.split())[:200] or type(err).__name__
        raise CheckpointError(f"{path}: refused: not a checkpoint of tensors and plain data (nothing from it ran; "
                              f"torch.load with weights_only=True says: {why})") from None


class MetricsWriter:
    """Append rows to ``metrics.csv``; the first row fixes the columns.

    Rows are flushed as they are written; on resume the file is reopened in append mode and the
    header is kept. A row with a key not in the header is an error (columns never shift).

    ``logger``: a :class:`fuzzyrl.loggers.MetricsLogger` that gets every row too (its numeric
    cells as TorchRL scalars at the row's step); ``metrics.csv`` stays the source of truth:
    :meth:`truncate` and :meth:`reset` bring the logger's files in line with it (exactly for
    ``csv``; see :mod:`fuzzyrl.loggers` for the others).
    """

    def __init__(self, path: str | Path, logger: Any = None):
        self.path = Path(path)
        self.logger = logger
        self._fields: list[str] | None = None
        if self.path.is_file() and self.path.stat().st_size > 0:
            with self.path.open(newline="") as fh:
                self._fields = next(csv.reader(fh))

    def write(self, row: Mapping[str, Any]) -> None:
        """Append one row; values are written with ``str`` (tensors via ``.item()``)."""
        row = {k: (v.item() if isinstance(v, torch.Tensor) else v) for k, v in row.items()}
        new = self._fields is None
        if new:
            self._fields = list(row)
        unknown = set(row) - set(self._fields)
        if unknown:
            raise KeyError(f"metrics row has columns not in the header: {sorted(unknown)}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=self._fields)
            if new:
                writer.writeheader()
            writer.writerow(row)
        if self.logger is not None:  # the cells as metrics.csv holds them (what a rebuild reads back)
            self.logger.log_row({k: "" if v is None else str(v) for k, v in row.items()})

    def truncate(self, keep) -> None:
        """Keep only the rows for which ``keep(row)`` is true (atomically; used on resume); the
        logger's csv scalars are rebuilt from the rows kept."""
        rows = [r for r in self.read() if keep(r)]
        if self._fields is not None:
            buf = io.StringIO()
            writer = csv.DictWriter(buf, fieldnames=self._fields)
            writer.writeheader()
            writer.writerows(rows)
            atomic_write_text(self.path, buf.getvalue())
        if self.logger is not None:
            self.logger.rewrite(rows)

    def reset(self) -> None:
        """Remove every row and the header (a resumed run with no checkpoint starts afresh), and
        what the logger wrote."""
        if self.path.is_file():
            self.path.unlink()
        self._fields = None
        if self.logger is not None:
            self.logger.clear()

    def read(self) -> list[dict[str, str]]:
        """All rows written so far, as dicts of strings."""
        if not self.path.is_file():
            return []
        with self.path.open(newline="") as fh:
            return list(csv.DictReader(fh))

    def close(self) -> None:
        """Close the logger's files (``metrics.csv`` is closed after every row)."""
        if self.logger is not None:
            self.logger.close()


class RunDir:
    """The directory of one run: paths for config, metrics, checkpoints, plots and policies."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    @classmethod
    def create(cls, name: str, root: str | Path = "runs") -> RunDir:
        """Make ``root/<name>-<YYYYmmdd-HHMMSS>`` (a numeric suffix if that already exists)."""
        stamp = time.strftime("%Y%m%d-%H%M%S")
        base = Path(root) / f"{name}-{stamp}"
        path, k = base, 1
        while path.exists():
            path, k = Path(f"{base}-{k}"), k + 1
        path.mkdir(parents=True)
        return cls(path)

    @classmethod
    def open(cls, path: str | Path) -> RunDir:
        """An existing run directory (clear error if it is not one)."""
        path = Path(path)
        if not (path / "config.yaml").is_file():
            raise FileNotFoundError(f"{path} is not a run directory (no config.yaml)")
        run = cls(path)
        run.remove_temporaries()
        return run

    def remove_temporaries(self) -> list[Path]:
        """Delete the ``.<name>.<random>.tmp`` files a killed writer left (returns them)."""
        gone = []
        logs = [d for d in self.logs_path.rglob("*") if d.is_dir()] if self.logs_path.is_dir() else []
        for d in (self.path, self.path / "checkpoints", self.path / "policy", self.path / "plots", *logs):
            if d.is_dir():
                for p in d.glob(f".*{TMP_SUFFIX}"):
                    if p.is_file():
                        p.unlink()
                        gone.append(p)
        return gone

    @property
    def config_path(self) -> Path:
        return self.path / "config.yaml"

    @property
    def metrics_path(self) -> Path:
        return self.path / "metrics.csv"

    def checkpoint_path(self, name: str = "last") -> Path:
        return self.path / "checkpoints" / f"{name}.pt"

    def plot_path(self, name: str) -> Path:
        p = self.path / "plots" / name
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def policy_path(self, name: str) -> Path:
        p = self.path / "policy" / name
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    @property
    def logs_path(self) -> Path:
        return self.path / "logs"

    def metrics(self, logger: str = "none", exp_name: str = "metrics", **mirror: Any) -> MetricsWriter:
        """The run's :class:`MetricsWriter`; ``logger`` (a trainer's ``logger`` key, one of
        :data:`fuzzyrl.loggers.LOGGERS`) other than ``none`` mirrors its rows to that TorchRL
        logger under ``logs/<exp_name>/``; ``mirror``: ``step``, ``group``, ``skip`` of
        :class:`fuzzyrl.loggers.MetricsLogger`."""
        if logger == "none":
            return MetricsWriter(self.metrics_path)
        from .loggers import MetricsLogger

        return MetricsWriter(self.metrics_path, logger=MetricsLogger(logger, self.logs_path, exp_name, **mirror))

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"
