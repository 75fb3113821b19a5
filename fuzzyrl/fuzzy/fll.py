"""FLL (the fuzzylite language) import and export for the subset fuzzyrl computes.

:func:`load_fll` reads an FLL engine (text or a path) into a :class:`FuzzyController`;
:func:`dump_fll` writes a controller (one member of a population) as FLL text that fuzzylite and
pyfuzzylite load and evaluate to the same outputs. ``load_fll(dump_fll(c))`` gives ``c``'s outputs.

The subset, and what each piece becomes in fuzzyrl:

==========================================  ===================================================
FLL                                         fuzzyrl
==========================================  ===================================================
``InputVariable`` / ``OutputVariable``      :class:`Variable` (``range`` -> ``Variable.range``)
``Triangle a b c``                          :func:`triangle`
``Trapezoid a b c d``                       :func:`trapezoid`
``Gaussian mean sd``                        :func:`gaussian`
``Ramp s e`` (rises if s < e)               :func:`right_shoulder` ``(s, e)``
``Ramp s e`` (falls if s > e)               :func:`left_shoulder` ``(e, s)``
``Triangle/Trapezoid`` with a ``-inf`` /    left / right shoulder (fuzzylite's open-ended
``inf`` foot                                sets; :func:`dump_fll` writes degenerate shoulders so)
``Constant v`` (weighted outputs only)      :func:`singleton` ``(v)``
``defuzzifier: Centroid [N]``               ``defuzz="centroid"``: exact for piecewise-linear
                                            output sets (``N`` ignored), a grid of ``N + 1``
                                            points for gaussian output sets
``WeightedAverage`` + ``aggregation: none`` ``defuzz="weighted_average"`` (TSK-0: pyfuzzylite
                                            sums repeated activations of a term, so this is
                                            :math:`\\sum_r w_r z_r / \\sum_r w_r`)
``WeightedAverage`` + ``aggregation:        ``defuzz="singleton_coa"`` (pyfuzzylite >= 8 takes
Maximum``                                   the max activation per term first)
``conjunction: Minimum / AlgebraicProduct`` ``tnorm="min" / "product"``
``implication: Minimum`` (Centroid)         max-min clipping (weighted outputs ignore it:
                                            ``none``, ``Minimum`` or ``AlgebraicProduct``)
``activation: General`` (or absent)         every rule fires
``rule: if A is x and B is any then Z is w  antecedent indices (``any`` -> :data:`ANY`),
with 0.5``                                  consequent indices, rule weight
``default: nan`` / ``default: v``           ``default=0`` / ``default=v`` (fuzzyrl never
                                            returns NaN; where no rule fires it returns the
                                            default, so ``nan`` maps to 0)
==========================================  ===================================================

Tolerated because they change nothing fuzzyrl computes: ``enabled: true``, ``lock-range: false``,
``lock-previous: false``, ``lock-range: true`` on an output whose value cannot leave its range
(centroid; weighted outputs whose constants lie in the range; a default outside the range is
clipped into it, as fuzzylite does), ``disjunction`` (any S-norm or ``none``: rules have no
``or``), ``description``, comments (``#``), a disabled ``RuleBlock`` (skipped, as fuzzylite does)
and several rule blocks (merged when their operators agree).

Everything else is an :class:`FllError` naming the unsupported keyword and the line: other
terms (Bell, Sigmoid, Discrete, Linear, Function, ...), term heights other than 1, ``or`` and
parentheses in rules, hedges (``very``, ``somewhat``, ``not``, ``seldom``, ``extremely``), other
defuzzifiers, aggregations, implications and activations, ``lock-previous: true``,
``lock-range: true`` on an input (fuzzylite clamps the input; fuzzyrl does not), disabled
variables, chained variables (an output in a condition), mixing centroid and weighted outputs
in one engine (fuzzyrl has one defuzzifier per controller), and rules that do not conclude every
output (fuzzyrl rules conclude all outputs).

>>> text = '''
... InputVariable: obstacle
...   range: 0.000 1.000
...   term: left Ramp 1.000 0.000
...   term: right Ramp 0.000 1.000
... OutputVariable: tsSteer
...   range: 0.000 1.000
...   aggregation: none
...   defuzzifier: WeightedAverage TakagiSugeno
...   default: nan
...   term: left Constant 0.333
...   term: right Constant 0.666
... RuleBlock: takagiSugeno
...   activation: General
...   rule: if obstacle is left then tsSteer is right
...   rule: if obstacle is right then tsSteer is left
... '''
>>> flc = load_fll(text, dtype=torch.float64)
>>> flc(torch.tensor([[0.25]]))
tensor([[0.5828]], dtype=torch.float64)
>>> load_fll(dump_fll(flc), dtype=torch.float64)(torch.tensor([[0.25]]))
tensor([[0.5828]], dtype=torch.float64)
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import torch

from . import membership as mf
from .controller import FuzzyController
from .membership import Term, Variable
from .rules import ANY, RuleBase

__all__ = ["FllError", "load_fll", "dump_fll"]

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


def _read(source: str | os.PathLike) -> str:
    """FLL text from text or a path (a ``str`` without a newline that names a file, or PathLike)."""
    if isinstance(source, os.PathLike):
        return Path(source).read_text()
    if "\n" in source or _SECTION_START.match(source):
        return source
    if Path(source).is_file():
        return Path(source).read_text()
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


def load_fll(
    source: str | os.PathLike,
    *,
    dtype: torch.dtype = torch.float32,
    centroid: str | None = None,
    resolution: int | None = None,
    **options,
) -> FuzzyController:
    """Build a :class:`FuzzyController` from FLL text or an ``.fll`` file (subset: module doc).

    Args:
        source: FLL text, or a path (``str`` without a newline, or ``os.PathLike``).
        dtype: parameter dtype (use ``torch.float64`` to match fuzzylite to rounding).
        centroid: override the centroid method (default ``"exact"``, or ``"grid"`` when an
            output has gaussian sets).
        resolution: grid points for ``centroid="grid"`` (default: the FLL ``Centroid N`` + 1).
        **options: passed to :class:`FuzzyController` (``batch_shape``, ``learn_mf``,
            ``learn_output_mf``, ``learn_consequents``); ``tnorm``, ``defuzz`` and ``default``
            come from the file.

    ``default: nan`` (fuzzylite's "no output") becomes ``default=0``: fuzzyrl never returns
    NaN. Where no rule fires fuzzylite returns NaN and fuzzyrl returns 0 (and
    :meth:`FuzzyController.infer` reports it in ``fired``); give ``default: v`` in the file to
    have both return ``v``.

    Raises:
        FllError: with the line and the unsupported or malformed keyword.
        FileNotFoundError: a path that does not exist.
    """
    for key in ("tnorm", "defuzz", "default"):
        if key in options:
            raise TypeError(f"load_fll: {key!r} comes from the FLL file and cannot be passed")
    sections = _parse_sections(_read(source))
    ins = [s for s in sections if s.kind == "InputVariable"]
    outs = [s for s in sections if s.kind == "OutputVariable"]
    blocks = [s for s in sections if s.kind == "RuleBlock"]
    if not ins or not outs:
        raise FllError("an engine needs at least one InputVariable and one OutputVariable")
    seen: dict[str, _Section] = {}
    for s in ins + outs:
        entry = _Entry(s.name, s.line, s.text)
        _name(s.name, entry, "variable")
        if s.name in seen:
            raise FllError(f"variable '{s.name}' defined twice", s.line, s.name, s.text)
        seen[s.name] = s

    # ---- inputs
    inputs: list[Variable] = []
    for s in ins:
        if not _boolean(s, "enabled", True):
            s.fail(
                "enabled",
                f"input '{s.name}' is disabled ('enabled: false' is not supported)",
                "enabled",
            )
        if _boolean(s, "lock-range", False):
            s.fail(
                "lock-range",
                f"input '{s.name}': 'lock-range: true' clamps inputs to the range, which fuzzyrl "
                "does not do; use 'lock-range: false' and clamp the inputs yourself",
                "lock-range",
            )
        if not s.terms:
            raise FllError(f"input '{s.name}' has no terms", s.line, s.name, s.text)
        inputs.append(_variable(s, [_term(t, None)[0] for t in s.terms], _range(s)))

    # ---- outputs: one defuzzification mode for all
    modes: list[str] = []
    outputs: list[Variable] = []
    defaults: list[float] = []
    grid_points: list[int] = []
    for s in outs:
        if not _boolean(s, "enabled", True):
            s.fail(
                "enabled",
                f"output '{s.name}' is disabled ('enabled: false' is not supported)",
                "enabled",
            )
        if _boolean(s, "lock-previous", False):
            s.fail(
                "lock-previous",
                f"output '{s.name}': 'lock-previous: true' (hold the last value) is not supported: "
                "fuzzyrl controllers are stateless",
                "lock-previous",
            )
        dz = s.get("defuzzifier")
        if dz is None:
            raise FllError(f"output '{s.name}' has no defuzzifier", s.line, "defuzzifier", s.text)
        dz_name, *dz_args = dz.split()
        agg = s.get("aggregation", "none")
        if dz_name == "Centroid":
            if len(dz_args) > 1:
                s.fail("defuzzifier", "Centroid takes one resolution", "Centroid")
            n = (
                int(_float(dz_args[0], s.keys["defuzzifier"], "Centroid resolution"))
                if dz_args
                else 1000
            )
            if n < 1:
                s.fail("defuzzifier", "Centroid resolution must be positive", dz_args[0])
            grid_points.append(n + 1)
            if agg != "Maximum":
                s.fail(
                    "aggregation",
                    f"aggregation '{agg}' is not supported with Centroid (only Maximum)",
                    agg,
                )
            mode, defuzz = "centroid", "centroid"
        elif dz_name == "WeightedAverage":
            if dz_args not in ([], ["Automatic"], ["TakagiSugeno"]):
                s.fail(
                    "defuzzifier", f"WeightedAverage type '{' '.join(dz_args)}' is not supported "
                    "(only TakagiSugeno with Constant terms)", dz_args[0],
                )  # fmt: skip
            if agg == "none":
                defuzz = "weighted_average"
            elif agg == "Maximum":
                defuzz = "singleton_coa"
            else:
                s.fail("aggregation", f"aggregation '{agg}' is not supported with WeightedAverage "
                       "(none: TSK-0 weighted average; Maximum: singleton centre of area)", agg)  # fmt: skip
            mode = "weighted"
        else:
            s.fail(
                "defuzzifier",
                f"defuzzifier '{dz_name}' is not supported (supported: Centroid, WeightedAverage)",
                dz_name,
            )
        if modes and defuzz != modes[0]:
            s.fail(
                "defuzzifier",
                f"output '{s.name}' uses {dz_name} with aggregation {agg} but an earlier output does "
                f"not: fuzzyrl has one defuzzifier per controller ({modes[0]} vs {defuzz})",
                dz_name,
            )
        modes.append(defuzz)
        if not s.terms:
            raise FllError(f"output '{s.name}' has no terms", s.line, s.name, s.text)
        terms = [_term(t, mode)[0] for t in s.terms]
        rng = _range(s)
        if mode == "centroid" and rng is None:
            raise FllError(
                f"output '{s.name}' needs a range for the Centroid", s.line, "range", s.text
            )
        default_text = s.get("default", "nan")
        default = _float(default_text, s.keys.get("default", _Entry("", s.line, s.text)), "default")
        if math.isinf(default):
            s.fail("default", "default must be finite or nan", default_text)
        if math.isnan(default):
            default = 0.0
        if _boolean(s, "lock-range", False):
            if rng is None:
                s.fail("lock-range", f"output '{s.name}': lock-range needs a range", "lock-range")
            if mode == "weighted" and any(not rng[0] <= t.params[0] <= rng[1] for t in terms):
                s.fail(
                    "lock-range",
                    f"output '{s.name}': 'lock-range: true' with constants outside the range clips "
                    "the output, which fuzzyrl does not do",
                    "lock-range",
                )
            default = min(max(default, rng[0]), rng[1])
        defaults.append(default)
        outputs.append(_variable(s, terms, rng))
    defuzz = modes[0]
    mode = "centroid" if defuzz == "centroid" else "weighted"

    # ---- rule blocks
    blocks = [b for b in blocks if _boolean(b, "enabled", True)]
    in_index = {v.name: i for i, v in enumerate(inputs)}
    out_index = {v.name: o for o, v in enumerate(outputs)}
    antecedents: list[list[int]] = []
    consequents: list[list[int]] = []
    weights: list[float] = []
    tnorms: dict[str, _Section] = {}
    for b in blocks:
        act = b.get("activation", "General")
        if act != "General":
            b.fail("activation", f"activation '{act}' is not supported (only General)", act)
        conj = b.get("conjunction", "none")
        if conj != "none" and conj not in _TNORMS:
            b.fail(
                "conjunction",
                f"conjunction '{conj}' is not supported (Minimum, AlgebraicProduct)",
                conj,
            )
        disj = b.get("disjunction", "none")
        if disj != "none" and disj not in _SNORMS:
            b.fail("disjunction", f"disjunction '{disj}' is not an S-norm fuzzylite knows", disj)
        imp = b.get("implication", "none")
        if mode == "centroid" and imp != "Minimum":
            b.fail(
                "implication",
                f"implication '{imp}' is not supported with Centroid (only Minimum: max-min clipping)",
                imp,
            )
        if mode == "weighted" and imp not in _WEIGHTED_IMPLICATIONS:
            b.fail("implication", f"implication '{imp}' is not supported", imp)
        for entry in b.rules:
            ante, cons, weight = _parse_rule(entry)
            row = [ANY] * len(inputs)
            used: set[str] = set()
            for var, term in ante:
                if var in out_index:
                    raise FllError(
                        f"output '{var}' used in a condition (chained engines are not supported)",
                        entry.line, var, entry.text,
                    )  # fmt: skip
                if var not in in_index:
                    raise FllError(
                        f"unknown input '{var}' (inputs: {', '.join(in_index)})",
                        entry.line,
                        var,
                        entry.text,
                    )
                i = in_index[var]
                if var in used:
                    raise FllError(
                        f"input '{var}' appears twice in the rule", entry.line, var, entry.text
                    )
                used.add(var)
                if term is not None:
                    row[i] = _term_index(inputs[i], term, entry)
            if sum(t is not None for _, t in ante) > 1:
                if conj == "none":
                    b.fail("conjunction", "a rule joins conditions with 'and' but the block has "
                           "'conjunction: none'", "conjunction")  # fmt: skip
                tnorms.setdefault(_TNORMS[conj], b)
            col = [-1] * len(outputs)
            for var, term in cons:
                if var in in_index and var not in out_index:
                    raise FllError(f"input '{var}' in a conclusion", entry.line, var, entry.text)
                if var not in out_index:
                    raise FllError(
                        f"unknown output '{var}' (outputs: {', '.join(out_index)})",
                        entry.line,
                        var,
                        entry.text,
                    )
                o = out_index[var]
                if col[o] != -1:
                    raise FllError(
                        f"output '{var}' concluded twice in the rule", entry.line, var, entry.text
                    )
                col[o] = _term_index(outputs[o], term, entry)
            missing = [outputs[o].name for o, c in enumerate(col) if c == -1]
            if missing:
                raise FllError(
                    f"the rule does not conclude output(s) {', '.join(missing)}: fuzzyrl rules "
                    "conclude every output",
                    entry.line, missing[0], entry.text,
                )  # fmt: skip
            antecedents.append(row)
            consequents.append(col)
            weights.append(weight)
    if not antecedents:
        raise FllError("no rules (in enabled rule blocks)")
    if len(tnorms) > 1:
        b = tnorms["product"]
        b.fail("conjunction", "rule blocks disagree on the conjunction (Minimum vs AlgebraicProduct)",
               b.get("conjunction"))  # fmt: skip
    if tnorms:
        tnorm = next(iter(tnorms))
    else:  # no rule has two conditions: min and product agree; keep what the file says
        named = [
            _TNORMS[b.get("conjunction")] for b in blocks if b.get("conjunction", "none") in _TNORMS
        ]
        tnorm = named[0] if named else "min"

    # ---- controller
    has_gauss = any(t.kind == mf.GAUSSIAN for v in outputs for t in v.terms)
    if centroid is None:
        centroid = "grid" if (defuzz == "centroid" and has_gauss) else "exact"
    if resolution is None:
        resolution = max(grid_points) if grid_points else 1001
    rules = RuleBase(
        torch.tensor(antecedents, dtype=torch.long),
        consequents=torch.tensor(consequents, dtype=torch.long),
        weights=torch.tensor(weights, dtype=torch.float64),
    )
    flc = FuzzyController(
        inputs, outputs, rules, tnorm=tnorm, defuzz=defuzz, centroid=centroid,
        resolution=resolution, default=defaults, dtype=dtype, **options,
    )  # fmt: skip
    return flc


def _term_index(var: Variable, term: str, entry: _Entry) -> int:
    for k, t in enumerate(var.terms):
        if t.name == term:
            return k
    raise FllError(
        f"variable '{var.name}' has no term '{term}' (terms: {', '.join(var.term_names)})",
        entry.line, term, entry.text,
    )  # fmt: skip


# --------------------------------------------------------------------------------------------
# Export.
# --------------------------------------------------------------------------------------------


def _num(x: float) -> str:
    """Shortest text that reads back to the same float64 (``repr``), ``inf``/``-inf`` as FLL has them."""
    x = float(x)
    if x == 0.0:
        return "0.0"
    return repr(x)


def _check_name(name: str, what: str) -> str:
    if not _IDENTIFIER.match(name) or name in _RULE_WORDS or name in _HEDGES:
        raise ValueError(
            f"dump_fll: {what} name {name!r} is not a valid FLL identifier "
            "(letters, digits, '_'; not a rule keyword or hedge)"
        )
    return name


def _term_text(name: str, kind: int, p: list[float]) -> str:
    a, b, c, d = p
    if kind == mf.TRIANGLE:
        return f"{name} Triangle {_num(a)} {_num(b)} {_num(d)}"
    if kind == mf.TRAPEZOID:
        return f"{name} Trapezoid {_num(a)} {_num(b)} {_num(c)} {_num(d)}"
    if kind == mf.LEFT_SHOULDER:  # 1 up to c, 0 from d
        if d > c:
            return f"{name} Ramp {_num(d)} {_num(c)}"
        return f"{name} Trapezoid -inf -inf {_num(c)} {_num(d)}"  # a step: fuzzylite's Ramp is NaN there
    if kind == mf.RIGHT_SHOULDER:
        if b > a:
            return f"{name} Ramp {_num(a)} {_num(b)}"
        return f"{name} Trapezoid {_num(a)} {_num(b)} inf inf"
    if kind == mf.GAUSSIAN:
        return f"{name} Gaussian {_num(a)} {_num(b)}"
    raise ValueError(f"dump_fll: unknown set kind {kind}")


def _span(values: list[float]) -> tuple[float, float]:
    lo, hi = min(values), max(values)
    if lo == hi:
        lo, hi = lo - 1.0, hi + 1.0
    return lo, hi


def dump_fll(
    controller: FuzzyController,
    member: int = 0,
    *,
    name: str = "fuzzyrl",
    resolution: int | None = None,
) -> str:
    """Write a controller as FLL text (the current parameters, learned ones included).

    Args:
        controller: the controller; for a population (``batch_shape``) ``member`` picks one
            (index into the flattened population).
        member: which population member to write.
        name: the engine's name.
        resolution: the ``Centroid N`` written for centroid controllers (default: fuzzylite's
            1000 for the exact centroid -- fuzzylite integrates on N midpoints, so its output
            differs from fuzzyrl's exact one by O(1/N); ``controller.resolution - 1`` for
            ``centroid="grid"``).

    What is written: input and output sets as Triangle / Trapezoid / Ramp (shoulders; a
    degenerate shoulder as a Trapezoid with an infinite foot) / Gaussian; for
    ``weighted_average`` and ``singleton_coa`` each output set becomes ``Constant <peak>`` (what
    fuzzyrl uses), and learned or numeric consequents become one ``Constant`` term per distinct
    value (``c0``, ``c1``, ...); ``default`` is the controller's (a number, never ``nan``); an
    input without a range gets the span of its sets' corners (gaussians: mean +- 3 sd). Inputs
    left "any" are omitted from a rule (a rule with no condition is written ``X is any``).

    Raises:
        ValueError: ``member`` out of range, or a name that is not an FLL identifier.
    """
    P = controller.batch_shape
    count = math.prod(P) if len(P) else 1
    if not 0 <= member < count:
        raise ValueError(f"dump_fll: member {member} is not in 0 .. {count - 1}")

    def pick(t: torch.Tensor, tail: int) -> torch.Tensor:  # one member of [*P, ...tail dims]
        t = t.detach().double().cpu() if t.is_floating_point() else t.detach().cpu()
        return t.reshape(-1, *t.shape[t.dim() - tail :])[member] if len(P) else t

    _check_name(name, "engine")
    lines = [f"Engine: {name}"]
    in_params = pick(controller.input_sets.params, 3).tolist()
    in_kind = controller.input_sets.kind.tolist()
    for i, var in enumerate(controller.inputs):
        _check_name(var.name, "variable")
        terms = []
        corners: list[float] = []
        for k, t in enumerate(var.terms):
            p = in_params[i][k]
            terms.append(_term_text(_check_name(t.name, "term"), in_kind[i][k], p))
            if in_kind[i][k] == mf.GAUSSIAN:
                corners += [p[0] - 3 * p[1], p[0] + 3 * p[1]]
            else:
                corners += p
        lo, hi = var.range if var.range is not None else _span(corners)
        lines += [f"InputVariable: {var.name}", "  enabled: true", f"  range: {_num(lo)} {_num(hi)}",
                  "  lock-range: false"] + [f"  term: {t}" for t in terms]  # fmt: skip

    defuzz = controller.defuzz
    default = controller.default.detach().double().tolist()
    universe = controller.universe.detach().double().tolist()
    if controller.consequents is not None:
        cons = pick(controller.consequents, 2).tolist()  # [R, O]
    values = None
    if defuzz == "weighted_average" and controller.consequent_values is not None:
        values = pick(controller.rule_outputs(), 2).tolist()
    out_params = (
        pick(controller.output_sets.params, 3).tolist()
        if controller.output_sets is not None
        else None
    )
    out_kind = controller.output_sets.kind.tolist() if controller.output_sets is not None else None
    if defuzz != "centroid" and controller.output_sets is not None:
        peaks = pick(controller.output_sets.peaks(), 2).tolist()
    conclusions: list[list[str]] = [[] for _ in range(controller.num_rules)]
    for o, var in enumerate(controller.outputs):
        _check_name(var.name, "variable")
        if values is not None:  # numeric / learned consequents: one Constant per distinct value
            distinct = sorted(set(row[o] for row in values))
            terms = [f"c{k} Constant {_num(v)}" for k, v in enumerate(distinct)]
            for r, row in enumerate(values):
                conclusions[r].append(f"{var.name} is c{distinct.index(row[o])}")
            span = distinct
        else:
            names = [_check_name(t.name, "term") for t in var.terms]
            if defuzz == "centroid":
                terms = [
                    _term_text(n, out_kind[o][k], out_params[o][k]) for k, n in enumerate(names)
                ]
            else:
                terms = [f"{n} Constant {_num(peaks[o][k])}" for k, n in enumerate(names)]
            for r in range(controller.num_rules):
                conclusions[r].append(f"{var.name} is {names[cons[r][o]]}")
            span = [peaks[o][k] for k in range(len(names))] if defuzz != "centroid" else []
        if defuzz == "centroid":
            lo, hi = universe[o]
            n = resolution or (controller.resolution - 1 if controller.centroid == "grid" else None)
            dz, agg = ("Centroid" + (f" {int(n)}" if n else "")), "Maximum"
        else:
            lo, hi = var.range if var.range is not None else _span(span)
            dz, agg = "WeightedAverage", ("none" if defuzz == "weighted_average" else "Maximum")
        lines += [
            f"OutputVariable: {var.name}", "  enabled: true", f"  range: {_num(lo)} {_num(hi)}",
            "  lock-range: false", f"  aggregation: {agg}", f"  defuzzifier: {dz}",
            f"  default: {_num(default[o])}", "  lock-previous: false",
        ] + [f"  term: {t}" for t in terms]  # fmt: skip

    conj = {"min": "Minimum", "product": "AlgebraicProduct"}[controller.tnorm]
    imp = "Minimum" if defuzz == "centroid" else "none"
    lines += ["RuleBlock: rules", "  enabled: true", f"  conjunction: {conj}", "  disjunction: none",
              f"  implication: {imp}", "  activation: General"]  # fmt: skip
    ants = controller.antecedents.tolist()
    rule_weights = controller.rule_weights.detach().double().tolist()
    for r, row in enumerate(ants):
        conds = [
            f"{var.name} is {var.terms[j].name}"
            for var, j in zip(controller.inputs, row)
            if j != ANY
        ] or [f"{controller.inputs[0].name} is any"]
        text = f"if {' and '.join(conds)} then {' and '.join(conclusions[r])}"
        if rule_weights[r] != 1.0:
            text += f" with {_num(rule_weights[r])}"
        lines.append(f"  rule: {text}")
    return "\n".join(lines) + "\n"
