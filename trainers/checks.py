"""Checks the trainers share before a run starts: maps resolvable, random mazes within a size cap.

Each raises :class:`fuzzyrl.config.ConfigError` naming the key (``maps[1]``), the value and what
is allowed, so ``fuzzyrl train`` refuses a config before it makes the run directory. The
trainers call them from their ``validate(config)``; memory estimates use
:func:`fuzzyrl.config.check_memory`.
"""

from __future__ import annotations

from collections.abc import Sequence

from fuzzyrl.config import ConfigError

__all__ = ["MAZE_CELLS_MAX", "check_wheeled_map", "check_wheeled_maps", "check_readable"]

MAZE_CELLS_MAX = 100 * 100
"""most cells of a ``random_maze:ROWSxCOLS`` map (its depth-first carving is Python; 100 x 100
takes under a second, 3000 x 3000 would take hours)"""


def check_wheeled_map(key: str, name) -> None:
    """Raise :class:`ConfigError` unless ``name`` is a wheeled map :func:`get_map` can load: a
    built-in name, a map file, or a ``random_maze:RxC[:SEED[:CELL]]`` of at most :data:`MAZE_CELLS_MAX`
    cells. The map is loaded (and validated by its parser) here."""
    from fuzzyrl.envs.wheeled.maps import get_map

    if not isinstance(name, str) or not name:
        raise ConfigError(f"{key}: {name!r} is not a map name or file")
    if name.startswith("random_maze"):
        try:
            rows, cols = (int(v) for v in name.split(":")[1].split("x"))
        except (IndexError, ValueError):
            rows = cols = None
        if rows is not None and rows * cols > MAZE_CELLS_MAX:
            raise ConfigError(f"{key}: {name!r} has {rows * cols} cells, more than the {MAZE_CELLS_MAX} allowed "
                              "(random_maze:ROWSxCOLS with ROWS * COLS <= 10000)")
    try:
        get_map(name)
    except (ValueError, OSError, RecursionError) as err:  # MapError, a missing or unreadable file
        raise ConfigError(f"{key}: {' '.join(str(err).split())}") from None


def check_wheeled_maps(key: str, names: Sequence, *, min_count: int = 0) -> None:
    """:func:`check_wheeled_map` for each of ``names`` (named ``key[i]``), at least ``min_count``."""
    if len(names) < min_count:
        raise ConfigError(f"{key}: {list(names)!r} has {len(names)} maps, expected at least {min_count}")
    for i, name in enumerate(names):
        check_wheeled_map(f"{key}[{i}]", name)


def check_readable(key: str, path: str) -> None:
    """Raise :class:`ConfigError` unless ``path`` names a readable file."""
    from pathlib import Path

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{key}: {path!r} is not a file")
    try:
        with p.open("rb") as fh:
            fh.read(1)
    except OSError as err:
        raise ConfigError(f"{key}: {path!r}: {err.strerror}") from None
