"""Typed experiment configs: a dataclass per trainer, YAML presets, ``key=value`` overrides.

A config is a plain ``@dataclass`` living next to the code it configures, with a one-line
docstring under each field and range checks in ``__post_init__`` (use :func:`check_range`,
:func:`check_choice`, :func:`check_list` and :func:`check_memory`, which raise
:class:`ConfigError` naming the key, the value and what is allowed). OmegaConf structured
configs do the merging: an unknown key, a value of the wrong type or a bad override is an error
that names the full key. Every float anywhere in a loaded config must be finite.

Interpolation is limited to references to other keys (``${fcs.pm}``): a resolver
(``${oc.env:HOME}``, ``${now:}``, any ``${name:...}``) is refused, so a config can neither read
the environment nor run code. YAML errors, interpolation errors and bad overrides are all
one-line :class:`ConfigError` messages.

Sizes: :data:`MEMORY_BUDGET_BYTES` (16 GiB) is the most memory a config may ask for, by the
trainer's own estimate (:func:`check_memory`); a larger run is refused with the estimate and the
cap before anything is allocated. On a machine with more memory (a GPU with 80 GiB), the
environment variable ``FUZZYRL_MEMORY_BUDGET_GIB`` sets another budget (:func:`memory_budget`).

YAML files in ``configs/`` are presets, not a second schema. Each holds a top-level
``trainer:`` key (the module in :mod:`fuzzyrl.trainers` that runs it) and the fields of that
trainer's ``Config``::

    trainer: online_fcs
    seeds: 30
    maze: p1_complex

>>> from dataclasses import dataclass
>>> @dataclass
... class Demo:
...     rate: float = 0.5
...     '''mutation probability, in [0, 1]'''
...     def __post_init__(self):
...         check_range("rate", self.rate, 0.0, 1.0)
>>> load_config(Demo, overrides=["rate=0.25"]).rate
0.25
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, TypeVar

__all__ = [
    "ConfigError",
    "MEMORY_BUDGET_BYTES",
    "MEMORY_BUDGET_ENV",
    "check_range",
    "check_choice",
    "check_list",
    "check_memory",
    "memory_budget",
    "check_finite",
    "check_interpolations",
    "resolve_paths",
    "load_config",
    "read_preset",
    "config_to_yaml",
    "config_to_dict",
]

T = TypeVar("T")


class ConfigError(ValueError):
    """A config key is unknown, or its value is of the wrong type or out of range."""


MEMORY_BUDGET_BYTES = 16 * 2**30
"""the most memory [bytes] one run's config may ask for, by its trainer's estimate (16 GiB), unless
``FUZZYRL_MEMORY_BUDGET_GIB`` says otherwise (:func:`memory_budget`)"""

MEMORY_BUDGET_ENV = "FUZZYRL_MEMORY_BUDGET_GIB"
"""environment variable: the memory budget in GiB (a positive number) for this machine"""

_REFERENCE = re.compile(r"\$\{[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*\}")


def check_range(
    key: str,
    value: float,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> None:
    """Raise :class:`ConfigError` unless ``low <= value <= high`` (open ends if asked).

    The message names ``key`` and the allowed interval, e.g. ``pm: 1.5 is not in [0, 1]``.
    """
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    huge = False
    try:
        ok = ok and math.isfinite(value)
    except OverflowError:  # an int past float's range: out of any interval given here
        ok, huge = False, True
    if not ok and isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**15:
        shown = f"{str(value)[:12]}... ({len(str(abs(value)))} digits)"
    else:
        shown = repr(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high if high_open else value <= high
    if not ok:
        lo = "-inf" if low is None else f"{low:g}"
        hi = "inf" if high is None else f"{high:g}"
        left = "(" if (low_open or low is None) else "["
        right = ")" if (high_open or high is None) else "]"
        what = "is too large; allowed" if huge else "is not in"
        raise ConfigError(f"{key}: {shown} {what} {left}{lo}, {hi}{right}")


def check_choice(key: str, value: Any, choices: Iterable[Any]) -> None:
    """Raise :class:`ConfigError` unless ``value`` is one of ``choices`` (named in the message)."""
    choices = list(choices)
    if value not in choices:
        allowed = ", ".join(repr(c) for c in choices)
        raise ConfigError(f"{key}: {value!r} is not one of {allowed}")


def check_list(
    key: str,
    values: Sequence[Any],
    low: float | None = None,
    high: float | None = None,
    *,
    length: int | None = None,
    min_length: int = 0,
    low_open: bool = False,
    high_open: bool = False,
) -> None:
    """Raise :class:`ConfigError` unless ``values`` has the length asked for and every item is a
    finite number in the interval (as :func:`check_range`; items are named ``key[i]``)."""
    n = len(values)
    if length is not None and n != length:
        raise ConfigError(f"{key}: {list(values)!r} has {n} values, expected {length}")
    if n < min_length:
        raise ConfigError(f"{key}: {list(values)!r} has {n} values, expected at least {min_length}")
    for i, v in enumerate(values):
        check_range(f"{key}[{i}]", v, low, high, low_open=low_open, high_open=high_open)


def _bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} PiB"


def memory_budget() -> float:
    """The memory budget [bytes]: ``FUZZYRL_MEMORY_BUDGET_GIB`` GiB if that variable is set, else
    :data:`MEMORY_BUDGET_BYTES`. A value that is not a positive finite number is a :class:`ConfigError`."""
    raw = os.environ.get(MEMORY_BUDGET_ENV)
    if raw is None or raw.strip() == "":
        return float(MEMORY_BUDGET_BYTES)
    try:
        gib = float(raw)
    except ValueError:
        gib = float("nan")
    if not (math.isfinite(gib) and gib > 0):
        raise ConfigError(f"{MEMORY_BUDGET_ENV}: {raw!r} is not a positive number of GiB")
    return gib * 2**30


def check_memory(key: str, value: int, per_item_bytes: float, *, fixed_bytes: float = 0.0,
                 budget: float | None = None, what: str = "items") -> None:
    """Raise :class:`ConfigError` if ``fixed_bytes + value * per_item_bytes`` exceeds the budget.

    ``per_item_bytes`` is the trainer's estimate of the memory one item (learner, robot, world)
    needs; the message gives the estimate, the budget (:func:`memory_budget` unless ``budget`` is
    given) and the largest ``value`` that fits.
    """
    budget = memory_budget() if budget is None else budget
    need = fixed_bytes + float(value) * per_item_bytes
    if need > budget:
        cap = max(0, int((budget - fixed_bytes) // per_item_bytes))
        raise ConfigError(f"{key}: {value!r} {what} need about {_bytes(need)} (estimate), more than the "
                          f"memory budget of {_bytes(budget)}; at most {cap} (the budget is "
                          f"{MEMORY_BUDGET_ENV} GiB where that is set)")


def check_finite(config: Any, prefix: str = "") -> None:
    """Raise :class:`ConfigError` naming the first non-finite float in a dataclass config
    (nested dataclasses, lists and dicts are walked)."""

    def walk(value: Any, key: str) -> None:
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{key}: {value!r} is not a finite number")
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            for f in dataclasses.fields(value):
                walk(getattr(value, f.name), f"{key}.{f.name}" if key else f.name)
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                walk(v, f"{key}[{i}]")
        elif isinstance(value, dict):
            for k, v in value.items():
                walk(v, f"{key}.{k}" if key else str(k))

    walk(config, prefix)


def check_interpolations(data: Any, where: str = "", *, allow_references: bool = True) -> None:
    """Refuse any ``${...}`` in the strings of ``data`` other than a reference to another key
    (``${fcs.pm}``; none at all if ``allow_references`` is false). Resolvers such as
    ``${oc.env:HOME}`` would read the environment or run code."""

    def walk(value: Any, key: str) -> None:
        if isinstance(value, str) and "${" in value:
            rest = _REFERENCE.sub("", value) if allow_references else value
            if "${" in rest:
                allowed = "only references to other keys, e.g. ${seed}" if allow_references else "no interpolation"
                raise ConfigError(f"{key or where}: {value!r}: interpolation not allowed ({allowed}; "
                                  "resolvers such as ${oc.env:...} are refused)")
        elif isinstance(value, dict):
            for k, v in value.items():
                walk(v, f"{key}.{k}" if key else str(k))
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                walk(v, f"{key}[{i}]")

    walk(data, "")


def resolve_paths(preset: dict[str, Any], keys: Iterable[str], base: str | Path) -> dict[str, Any]:
    """Map file paths in a preset, relative to the preset's folder ``base``, made absolute.

    For each top-level key in ``keys`` (a string or a list of strings), a relative path that
    names an existing file under ``base`` is replaced by its absolute path; anything else (a
    built-in map name, an absolute path, a path relative to the working directory) is kept, so
    ``maps: [maps/p1_right_turn.json]`` in ``configs/x.yaml`` works from any working directory.
    """
    base = Path(base)
    out = dict(preset)

    def one(v: Any) -> Any:
        if isinstance(v, str) and v and not Path(v).is_absolute() and (base / v).is_file():
            return str((base / v).resolve())
        return v

    for k in keys:
        if k in out:
            out[k] = [one(v) for v in out[k]] if isinstance(out[k], list) else one(out[k])
    return out


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


def _omegaconf():
    from omegaconf import OmegaConf  # imported lazily: `import fuzzyrl` stays torch-only

    return OmegaConf


def read_preset(path: str | Path) -> dict[str, Any]:
    """Read a YAML preset into a plain dict (clear error if the file is missing or not a mapping)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    OmegaConf = _omegaconf()
    try:
        node = OmegaConf.load(path)
    except Exception as err:  # yaml.YAMLError, UnicodeDecodeError, OmegaConf's own errors
        raise ConfigError(f"{path}: not valid YAML: {_one_line(err)}") from None
    if not OmegaConf.is_dict(node):
        raise ConfigError(f"{path}: a config file must hold a mapping of keys, got {type(node).__name__}")
    raw = OmegaConf.to_container(node, resolve=False)
    check_interpolations(raw, str(path))
    try:
        data = OmegaConf.to_container(node, resolve=True)
    except Exception as err:  # an interpolation to a missing key, a cycle
        key = getattr(err, "full_key", None)
        raise ConfigError(f"{path}: {key + ': ' if key else ''}{_one_line(err)}") from None
    check_interpolations(data, str(path), allow_references=False)  # "\${...}" resolving to "${...}"
    return data


def load_config(
    cls: type[T],
    preset: dict[str, Any] | str | Path | None = None,
    overrides: Sequence[str] = (),
) -> T:
    """Build ``cls`` from its defaults, then a preset (dict or YAML path), then ``key=value`` overrides.

    Args:
        cls: a dataclass type; nested dataclass fields may be set as ``group.key=value``.
        preset: a mapping or a YAML file; its ``trainer`` key, if any, is ignored here.
        overrides: command-line style ``key=value`` strings, applied last.

    Returns:
        An instance of ``cls`` (``__post_init__`` checks have run).

    Raises:
        ConfigError: unknown key, wrong type, malformed override or out-of-range value; the
            message names the key.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    OmegaConf = _omegaconf()
    from omegaconf.errors import OmegaConfBaseException

    if isinstance(preset, (str, Path)):
        preset = read_preset(preset)
    preset = dict(preset or {})
    preset.pop("trainer", None)
    check_interpolations(preset, "preset", allow_references=False)
    dots = []
    for item in overrides:
        if "=" not in item or item.startswith("="):
            raise ConfigError(f"override {item!r} is not of the form key=value")
        try:
            dot = OmegaConf.from_dotlist([item])
        except Exception as err:  # yaml.YAMLError of the value, a bad key
            raise ConfigError(f"override {item!r}: not a valid value: {_one_line(err)}") from None
        check_interpolations(OmegaConf.to_container(dot, resolve=False), f"override {item!r}")
        dots.append(dot)
    try:
        merged = OmegaConf.merge(OmegaConf.structured(cls), preset, *dots)
        config = OmegaConf.to_object(merged)
    except OmegaConfBaseException as err:
        key = getattr(err, "full_key", None) or _failing_key(OmegaConf, cls, preset)
        first = str(err).splitlines()[0]
        raise ConfigError(f"{key}: {first}" if key else first) from None
    except ConfigError:
        raise
    except (TypeError, ValueError, OverflowError) as err:
        raise ConfigError(_one_line(err)) from None
    check_finite(config)
    return config


def _failing_key(OmegaConf, cls, preset: dict[str, Any]) -> str | None:
    """The first top-level preset key whose merge fails (OmegaConf's merge errors name none)."""
    for k, v in preset.items():
        try:
            OmegaConf.merge(OmegaConf.structured(cls), {k: v})
        except Exception:  # noqa: BLE001 -- any failure names this key
            return str(k)
    return None


def config_to_dict(config: Any) -> dict[str, Any]:
    """A dataclass config as plain, YAML-safe containers."""
    OmegaConf = _omegaconf()
    return OmegaConf.to_container(OmegaConf.structured(config), resolve=True, enum_to_str=True)


def config_to_yaml(config: Any) -> str:
    """A dataclass config as YAML text (what a run directory records as ``config.yaml``)."""
    OmegaConf = _omegaconf()
    return OmegaConf.to_yaml(OmegaConf.create(config_to_dict(config)))
