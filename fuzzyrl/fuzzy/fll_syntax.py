"""Reading FLL text: sections, entries, terms and rules, with errors that name the line.

The pieces :func:`fuzzyrl.fuzzy.fll.load_fll` builds a controller from; the supported subset is
listed in :mod:`fuzzyrl.fuzzy.fll`.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import torch

from . import membership as mf
from .membership import Term, Variable

_SUPPORTED_TERMS = ("Triangle", "Trapezoid", "Gaussian", "Ramp", "Constant")
_HEDGES = ("any", "not", "very", "somewhat", "seldom", "extremely")
_RULE_WORDS = ("if", "then", "and", "or", "is", "with")
_SNORMS = (
    "Maximum", "AlgebraicSum", "BoundedSum", "DrasticSum", "EinsteinSum", "HamacherSum",
    "NilpotentMaximum", "NormalizedSum", "UnboundedSum",
)  # fmt: skip
_TNORMS = {"Minimum": "min", "AlgebraicProduct": "product"}
_WEIGHTED_IMPLICATIONS = ("none", "Minimum", "AlgebraicProduct")
_SECTION_KEYS = {
    "Engine": ("description",),
    "InputVariable": ("description", "enabled", "range", "lock-range", "term"),
    "OutputVariable": (
        "description", "enabled", "range", "lock-range", "term", "aggregation", "defuzzifier",
        "default", "lock-previous",
    ),
    "RuleBlock": (
        "description", "enabled", "conjunction", "disjunction", "implication", "activation", "rule",
    ),
}  # fmt: skip
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_SECTION_START = re.compile(r"\s*(Engine|InputVariable|OutputVariable|RuleBlock)\s*:")


class FllError(ValueError):
    """FLL text outside the supported subset, or malformed.

    Attributes: ``line`` (1-based, or None), ``keyword`` (the offending word, or None).
    """

    def __init__(
        self, message: str, line: int | None = None, keyword: str | None = None, text: str = ""
    ):
        self.line, self.keyword = line, keyword
        where = f"FLL line {line}: " if line is not None else "FLL: "
        shown = f"\n    {text.strip()}" if text.strip() else ""
        super().__init__(f"{where}{message}{shown}")


# --------------------------------------------------------------------------------------------
# Parsed (still textual) engine.
# --------------------------------------------------------------------------------------------


@dataclass
class _Entry:
    value: str
    line: int
    text: str


@dataclass
class _Section:
    kind: str  # "Engine", "InputVariable", "OutputVariable", "RuleBlock"
    name: str
    line: int
    text: str
    keys: dict[str, _Entry] = field(default_factory=dict)
    terms: list[_Entry] = field(default_factory=list)
    rules: list[_Entry] = field(default_factory=list)

    def get(self, key: str, default: str | None = None) -> str | None:
        entry = self.keys.get(key)
        return entry.value if entry is not None else default

    def fail(self, key: str, message: str, keyword: str | None = None):
        entry = self.keys.get(key)
        if entry is None:
            raise FllError(message, self.line, keyword, self.text)
        raise FllError(message, entry.line, keyword, entry.text)


def _parse_sections(text: str) -> list[_Section]:
    sections: list[_Section] = []
    current: _Section | None = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        key, sep, value = line.partition(":")
        key, value = key.strip(), value.strip()
        if not sep or not key:
            raise FllError("expected 'key: value'", lineno, None, raw)
        if key in _SECTION_KEYS:
            current = _Section(key, value, lineno, raw)
            sections.append(current)
            continue
        if current is None:
            raise FllError(
                f"'{key}' before any Engine/InputVariable/OutputVariable/RuleBlock",
                lineno,
                key,
                raw,
            )
        allowed = _SECTION_KEYS[current.kind]
        if key not in allowed:
            raise FllError(
                f"'{key}' is not supported in {current.kind} (supported: {', '.join(allowed)})",
                lineno, key, raw,
            )  # fmt: skip
        entry = _Entry(value, lineno, raw)
        if key == "term":
            current.terms.append(entry)
        elif key == "rule":
            current.rules.append(entry)
        else:
            if key in current.keys:
                raise FllError(
                    f"'{key}' given twice in {current.kind} '{current.name}'", lineno, key, raw
                )
            current.keys[key] = entry
    return sections


def _float(token: str, entry: _Entry, what: str) -> float:
    try:
        return float(token)
    except ValueError:
        raise FllError(
            f"{what}: {token!r} is not a number", entry.line, token, entry.text
        ) from None


MAX_RESOLUTION = 1_000_000
"""largest integral-defuzzifier resolution a file may ask for (each is a grid of that many points
per row)"""


def _resolution(token: str, entry: _Entry, what: str) -> int:
    """A defuzzifier resolution: a whole number in [1, MAX_RESOLUTION] (not nan, inf, 1e400)."""
    value = _float(token, entry, what)
    if not (math.isfinite(value) and value == int(value) and 1 <= value <= MAX_RESOLUTION):
        raise FllError(
            f"{what} must be a whole number in [1, {MAX_RESOLUTION}], got {token[:40]!r}",
            entry.line, token[:40], entry.text[:200],
        )  # fmt: skip
    return int(value)


def _finite_in(value: float, dtype: torch.dtype, entry: _Entry, what: str) -> float:
    """Refuse a finite number that the parameter dtype cannot hold (``1e308`` is inf in float32)."""
    if math.isfinite(value) and abs(value) > torch.finfo(dtype).max:
        raise FllError(f"{what} {value!r} is not finite in {dtype}", entry.line, what, entry.text[:200])
    return value


def _boolean(section: _Section, key: str, default: bool) -> bool:
    value = section.get(key)
    if value is None:
        return default
    if value not in ("true", "false"):
        section.fail(key, f"'{key}' must be true or false, got {value!r}", value)
    return value == "true"


def _name(name: str, entry: _Entry, what: str) -> str:
    if not _IDENTIFIER.match(name):
        raise FllError(f"{what} name {name!r} is not an identifier", entry.line, name, entry.text)
    return name


# --------------------------------------------------------------------------------------------
# Terms.
# --------------------------------------------------------------------------------------------


def _term(entry: _Entry, output_mode: str | None) -> tuple[Term, str]:
    """One ``term:`` line -> (fuzzyrl Term, FLL type name). ``output_mode`` None for inputs."""
    parts = entry.value.split()
    if len(parts) < 2:
        raise FllError("expected 'term: name Type parameters'", entry.line, None, entry.text)
    name, typ, args = parts[0], parts[1], parts[2:]
    _name(name, entry, "term")
    if typ not in _SUPPORTED_TERMS:
        raise FllError(
            f"term type '{typ}' is not supported (supported: {', '.join(_SUPPORTED_TERMS)})",
            entry.line, typ, entry.text,
        )  # fmt: skip
    n_args = {"Triangle": 3, "Trapezoid": 4, "Gaussian": 2, "Ramp": 2, "Constant": 1}[typ]
    values = [_float(a, entry, f"term '{name}'") for a in args]
    if typ != "Constant" and len(values) == n_args + 1:  # optional height
        if values[-1] != 1.0:
            raise FllError(
                f"term '{name}': height {args[-1]} is not supported (only 1)",
                entry.line,
                args[-1],
                entry.text,
            )
        values = values[:-1]
    if len(values) != n_args:
        raise FllError(
            f"term '{name}': {typ} takes {n_args} parameters, got {len(args)}",
            entry.line,
            typ,
            entry.text,
        )
    if any(math.isnan(v) for v in values):
        raise FllError(f"term '{name}': nan parameter", entry.line, "nan", entry.text)

    def bad(msg):
        raise FllError(
            f"term '{name}' ({typ}): {msg}, got {' '.join(args)}", entry.line, typ, entry.text
        )

    if typ == "Constant":
        if output_mode != "weighted":
            where = "an input" if output_mode is None else "a Centroid output"
            bad(
                f"Constant terms are only supported on WeightedAverage (TSK-0) outputs, not on {where}"
            )
        if not math.isfinite(values[0]):
            bad("the constant must be finite")
        return mf.singleton(name, values[0]), typ
    if output_mode == "weighted":
        raise FllError(
            f"term '{name}' ({typ}): WeightedAverage outputs need Constant terms (TSK-0); "
            "use Centroid for Mamdani sets",
            entry.line, typ, entry.text,
        )  # fmt: skip
    if typ == "Gaussian":
        m, s = values
        if not (math.isfinite(m) and math.isfinite(s) and s > 0):
            bad("needs a finite mean and a standard deviation > 0")
        return mf.gaussian(name, m, s), typ
    if typ == "Ramp":
        s, e = values
        if not (math.isfinite(s) and math.isfinite(e)) or s == e:
            bad("needs finite start != end")
        return (mf.right_shoulder(name, s, e) if s < e else mf.left_shoulder(name, e, s)), typ
    if typ == "Triangle":
        a, b, c = values
        quad = (a, b, b, c)
    else:
        quad = tuple(values)
    a, b, c, d = quad
    if not (a <= b <= c <= d):
        bad("parameters must be in non-decreasing order")
    if a == -math.inf and d == math.inf:
        bad("both feet infinite (a constant 1) is not supported")
    if a == -math.inf:  # fuzzylite: 1 for x < b, so 1 up to the plateau's right end
        if not (math.isfinite(c) and math.isfinite(d)):
            bad("a left shoulder needs finite right corners")
        return mf.left_shoulder(name, c, d), typ
    if d == math.inf:
        if not (math.isfinite(a) and math.isfinite(b)):
            bad("a right shoulder needs finite left corners")
        return mf.right_shoulder(name, a, b), typ
    if not all(math.isfinite(v) for v in quad):
        bad("parameters must be finite")
    if typ == "Triangle":
        return mf.triangle(name, a, b, d), typ
    return mf.trapezoid(name, a, b, c, d), typ


# --------------------------------------------------------------------------------------------
# Rules.
# --------------------------------------------------------------------------------------------


def _propositions(tokens: list[str], entry: _Entry, part: str) -> list[tuple[str, str | None]]:
    """``A is x and B is any`` -> [("A", "x"), ("B", None)]."""
    out: list[tuple[str, str | None]] = []
    i = 0
    while True:
        if i >= len(tokens):
            raise FllError(f"expected a variable in the {part}", entry.line, None, entry.text)
        var = tokens[i]
        if var in _RULE_WORDS or var in _HEDGES:
            raise FllError(
                f"expected a variable in the {part}, found '{var}'", entry.line, var, entry.text
            )
        if i + 1 >= len(tokens) or tokens[i + 1] != "is":
            found = tokens[i + 1] if i + 1 < len(tokens) else "end of rule"
            raise FllError(
                f"expected 'is' after '{var}', found '{found}'", entry.line, found, entry.text
            )
        j = i + 2
        term: str | None
        if (
            j < len(tokens)
            and tokens[j] == "any"
            and part == "antecedent"
            and (j + 1 == len(tokens) or tokens[j + 1] in ("and", "or"))
        ):
            term, j = None, j + 1
        else:
            if j < len(tokens) and tokens[j] in _HEDGES:
                raise FllError(
                    f"hedge '{tokens[j]}' is not supported (fuzzyrl has no hedges; 'any' only as "
                    "'X is any' in a condition)",
                    entry.line, tokens[j], entry.text,
                )  # fmt: skip
            if j >= len(tokens) or tokens[j] in _RULE_WORDS:
                raise FllError(f"expected a term after '{var} is'", entry.line, None, entry.text)
            term, j = tokens[j], j + 1
        out.append((var, term))
        if j == len(tokens):
            return out
        if tokens[j] == "and":
            i = j + 1
            continue
        if tokens[j] == "or":
            raise FllError(
                "'or' is not supported (fuzzyrl rules are conjunctions)",
                entry.line,
                "or",
                entry.text,
            )
        raise FllError(f"unexpected '{tokens[j]}' in the {part}", entry.line, tokens[j], entry.text)


def _parse_rule(entry: _Entry):
    """-> (antecedent propositions, consequent propositions, weight)."""
    tokens = entry.value.split()
    for t in tokens:
        if "(" in t or ")" in t:
            kw = "(" if "(" in t else ")"
            raise FllError("parentheses are not supported in rules", entry.line, kw, entry.text)
    if not tokens or tokens[0] != "if":
        found = tokens[0] if tokens else "nothing"
        raise FllError(f"a rule starts with 'if', found '{found}'", entry.line, found, entry.text)
    if "then" not in tokens:
        raise FllError("expected 'then' in the rule", entry.line, None, entry.text)
    k = tokens.index("then")
    weight = 1.0
    tail = tokens[k + 1 :]
    if "with" in tail:
        w = tail.index("with")
        if w != len(tail) - 2:
            raise FllError(
                "'with' must be followed by one weight at the end", entry.line, "with", entry.text
            )
        weight = _float(tail[-1], entry, "rule weight")
        if not 0.0 <= weight <= 1.0:
            raise FllError(
                f"rule weight {tail[-1]} is not in [0, 1]", entry.line, tail[-1], entry.text
            )
        tail = tail[:w]
    return (
        _propositions(tokens[1:k], entry, "antecedent"),
        _propositions(tail, entry, "consequent"),
        weight,
    )


# --------------------------------------------------------------------------------------------
# Import.
# --------------------------------------------------------------------------------------------


def _read_file(path: Path) -> str:
    """UTF-8 text of an FLL or FIS file (a byte-order mark is skipped); anything else an FllError."""
    data = path.read_bytes()
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise FllError(f"{path}: the file is UTF-16; save it as UTF-8")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise FllError(
            f"{path}: not UTF-8 text (byte 0x{data[err.start]:02x} at offset {err.start}); save it as UTF-8"
        ) from None


def _read(source: str | os.PathLike) -> str:
    """FLL text from text or a path (a ``str`` without a newline that names a file, or PathLike).

    A leading byte-order mark is dropped (text editors on Windows write one)."""
    if isinstance(source, os.PathLike):
        return _read_file(Path(source))
    source = source.removeprefix("\ufeff")
    if "\n" in source or _SECTION_START.match(source):
        return source
    if Path(source).is_file():
        return _read_file(Path(source))
    raise FileNotFoundError(f"load_fll: no such file {source!r} (pass FLL text or a path)")


def _range(section: _Section) -> tuple[float, float] | None:
    entry = section.keys.get("range")
    if entry is None:
        return None
    parts = entry.value.split()
    if len(parts) != 2:
        raise FllError("'range' takes two numbers", entry.line, "range", entry.text)
    lo, hi = (_float(p, entry, "range") for p in parts)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise FllError(
            f"range must be finite with min < max, got {entry.value}",
            entry.line,
            "range",
            entry.text,
        )
    return lo, hi


def _variable(section: _Section, terms: list[Term], rng) -> Variable:
    try:
        return Variable(section.name, terms, rng)
    except mf.MembershipError as err:
        raise FllError(str(err), section.line, section.name, section.text) from None


def _term_index(var: Variable, term: str, entry: _Entry) -> int:
    for k, t in enumerate(var.terms):
        if t.name == term:
            return k
    raise FllError(
        f"variable '{var.name}' has no term '{term}' (terms: {', '.join(var.term_names)})",
        entry.line, term, entry.text,
    )  # fmt: skip
