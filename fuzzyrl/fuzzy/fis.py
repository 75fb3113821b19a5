r"""MATLAB Fuzzy Logic Toolbox ``.fis`` files: :func:`load_fis` and :func:`dump_fis`.

A ``.fis`` file is an INI-like text: a ``[System]`` section, one ``[InputN]`` / ``[OutputN]``
section per variable and a ``[Rules]`` section::

    [System]
    Name='tipper'
    Type='mamdani'
    NumInputs=2
    NumOutputs=1
    NumRules=3
    AndMethod='min'
    OrMethod='max'
    ImpMethod='min'
    AggMethod='max'
    DefuzzMethod='centroid'

    [Input1]
    Name='service'
    Range=[0 10]
    NumMFs=3
    MF1='poor':'gaussmf',[1.5 0]
    ...

    [Rules]
    1 1, 1 (1) : 2

A rule line is ``<one index per input>, <one index per output> (<weight>) : <1 = and, 2 = or>``;
an input index 0 is "don't care" (the input is left out), a negative one is NOT (fuzzylite's
``not`` hedge, ``1 - mu``); an output index 0 leaves that output out of the rule.

:func:`load_fis` translates the file into the FLL engine it describes (:func:`fis_to_fll`)
and loads that with :func:`~fuzzyrl.fuzzy.fll.load_fll`, so a ``.fis`` controller computes
exactly what the same controller written in FLL computes in pyfuzzylite (and ``engine="auto"``
gives the fast :class:`~fuzzyrl.fuzzy.controller.FuzzyController` where it fits). The mapping:

=========================  ==================================  ===============================
FIS                        FLL / fuzzyrl                        note
=========================  ==================================  ===============================
``trimf [a b c]``          ``Triangle a b c``
``trapmf [a b c d]``       ``Trapezoid a b c d``                ``-Inf`` / ``Inf`` feet: shoulders
                                                                (a Ramp is written so)
``gaussmf [s c]``          ``Gaussian c s``                     (order swapped)
``gauss2mf [s1 c1 s2 c2]`` ``GaussianProduct c1 s1 c2 s2``
``gbellmf [a b c]``        ``Bell c a b``
``sigmf [a c]``            ``Sigmoid c a``
``dsigmf [a1 c1 a2 c2]``   ``SigmoidDifference c1 a1 a2 c2``
``psigmf [a1 c1 a2 c2]``   ``SigmoidProduct c1 a1 a2 c2``
``zmf [a b]``, ``smf``     ``ZShape a b``, ``SShape a b``
``pimf [a b c d]``         ``PiShape a b c d``
``constant [c]``           ``Constant c``                       sugeno outputs
``linear [c1 .. cI k]``    ``Linear c1 .. cI k``                sugeno outputs (TSK-1)
``AndMethod min / prod``   ``conjunction: Minimum / AlgebraicProduct``
``OrMethod max / probor``  ``disjunction: Maximum / AlgebraicSum``
``ImpMethod min / prod``   ``implication: Minimum / AlgebraicProduct``  (sugeno: ``none``)
``AggMethod max / sum /    ``aggregation: Maximum / UnboundedSum / AlgebraicSum`` (sugeno:
probor``                                                         ``none``, i.e. MATLAB's sum)
``centroid bisector mom    ``Centroid Bisector MeanOfMaximum LargestOfMaximum
lom som``                  SmallestOfMaximum`` (``resolution`` midpoints, default 1000)
``wtaver / wtsum``         ``WeightedAverage / WeightedSum TakagiSugeno``
=========================  ==================================  ===============================

Two numerical differences from MATLAB's own ``evalfis`` are fuzzylite's, and stated: integral
defuzzifiers use fuzzylite's midpoint rule on ``resolution`` points (MATLAB sums 101 points
including the ends, so centroids differ by O(range / 100)); where no rule fires the output is
NaN (fuzzylite's ``default: nan``; MATLAB returns the middle of the range), or 0 for a
:class:`FuzzyController` (which reports it in ``fired``).

Anything else -- other MF types (custom functions, type-2 sets), other methods, a negative
output index (MATLAB's complemented consequent, which fuzzylite has no equivalent of), a
malformed line, counts that disagree with the sections -- is a :class:`FisError` that names the
line and the keyword.

:func:`dump_fis` writes a :class:`FuzzyController` or :class:`FuzzyEngine` (its current
parameters) back; ``load_fis(dump_fis(m))`` computes what ``m`` computes (a controller with the
exact centroid reads back as a general engine's midpoint rule unless loaded as a controller).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import torch

from .fll_syntax import _HEDGES, _RULE_WORDS, FllError

__all__ = ["FisError", "load_fis", "dump_fis", "fis_to_fll", "MF_TYPES"]


MAX_COUNT = 10_000
"""largest NumInputs / NumOutputs / NumMFs / NumRules a file may declare (more would only hang)"""


class FisError(ValueError):
    """A ``.fis`` file outside what fuzzyrl reads, or malformed.

    Attributes: ``line`` (1-based, or None), ``keyword`` (the offending word, or None).
    """

    def __init__(self, message: str, line: int | None = None, keyword: str | None = None, text: str = ""):
        self.line, self.keyword = line, keyword
        where = f"FIS line {line}: " if line is not None else "FIS: "
        shown = f"\n    {text.strip()}" if text.strip() else ""
        super().__init__(f"{where}{message}{shown}")


# MATLAB MF type -> (fuzzylite kind, number of parameters, FIS order -> fuzzylite order)
MF_TYPES: dict[str, tuple[str, int | None, tuple[int, ...] | None]] = {
    "trimf": ("Triangle", 3, (0, 1, 2)),
    "trapmf": ("Trapezoid", 4, (0, 1, 2, 3)),
    "gaussmf": ("Gaussian", 2, (1, 0)),
    "gauss2mf": ("GaussianProduct", 4, (1, 0, 3, 2)),
    "gbellmf": ("Bell", 3, (2, 0, 1)),
    "sigmf": ("Sigmoid", 2, (1, 0)),
    "dsigmf": ("SigmoidDifference", 4, (1, 0, 2, 3)),
    "psigmf": ("SigmoidProduct", 4, (1, 0, 2, 3)),
    "zmf": ("ZShape", 2, (0, 1)),
    "smf": ("SShape", 2, (0, 1)),
    "pimf": ("PiShape", 4, (0, 1, 2, 3)),
    "constant": ("Constant", 1, (0,)),
    "linear": ("Linear", None, None),
}
"""MATLAB MF type -> (fuzzylite kind, parameter count, permutation into fuzzylite's order)."""
_KIND_TO_MF = {kind: (mf, perm) for mf, (kind, _, perm) in MF_TYPES.items()}
_AND = {"min": "Minimum", "prod": "AlgebraicProduct"}
_OR = {"max": "Maximum", "probor": "AlgebraicSum"}
_IMP = {"min": "Minimum", "prod": "AlgebraicProduct"}
_AGG = {"max": "Maximum", "sum": "UnboundedSum", "probor": "AlgebraicSum"}
_DEFUZZ = {
    "centroid": "Centroid", "bisector": "Bisector", "mom": "MeanOfMaximum",
    "lom": "LargestOfMaximum", "som": "SmallestOfMaximum",
    "wtaver": "WeightedAverage", "wtsum": "WeightedSum",
}  # fmt: skip
_SYSTEM_KEYS = ("Name", "Type", "Version", "NumInputs", "NumOutputs", "NumRules", "AndMethod",
                "OrMethod", "ImpMethod", "AggMethod", "DefuzzMethod")  # fmt: skip
_VARIABLE_KEYS = ("Name", "Range", "NumMFs")
_SECTION = re.compile(r"\[(System|Input(\d+)|Output(\d+)|Rules)\]\Z")
_MF = re.compile(r"MF(\d+)\s*=\s*'([^']*)'\s*:\s*'([^']*)'\s*,\s*\[([^\]]*)\]\Z")
_RULE = re.compile(r"([^,]*),([^(]*)\(([^)]*)\)\s*:\s*(\S+)\Z")


@dataclass
class _Line:
    text: str
    line: int
    raw: str


@dataclass
class _Sec:
    kind: str
    index: int
    line: int
    raw: str
    keys: dict[str, _Line] = field(default_factory=dict)
    mfs: dict[int, _Line] = field(default_factory=dict)
    rules: list[_Line] = field(default_factory=list)

    def need(self, key: str) -> _Line:
        if key not in self.keys:
            raise FisError(f"[{self.title}] has no {key}", self.line, key, self.raw)
        return self.keys[key]

    @property
    def title(self) -> str:
        return self.kind if self.kind in ("System", "Rules") else f"{self.kind}{self.index}"


def _read(source: str | os.PathLike) -> str:
    """FIS text from text or a path; files must be UTF-8 (a byte-order mark is skipped)."""
    from .fll_syntax import FllError, _read_file

    if isinstance(source, str):
        source = source.removeprefix("\ufeff")
    if not isinstance(source, os.PathLike) and ("\n" in source or source.lstrip().startswith("[")):
        return source
    if isinstance(source, os.PathLike) or Path(source).is_file():
        try:
            return _read_file(Path(source))
        except FllError as err:
            raise FisError(str(err).removeprefix("FLL: ")) from None
    raise FileNotFoundError(f"load_fis: no such file {source!r} (pass FIS text or a path)")


def _sections(text: str) -> list[_Sec]:
    out: list[_Sec] = []
    cur: _Sec | None = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line[0] in "%#":
            continue
        m = _SECTION.match(line)
        if m:
            kind = "Input" if m.group(2) else "Output" if m.group(3) else m.group(1)
            cur = _Sec(kind, int(m.group(2) or m.group(3) or 0), lineno, raw)
            out.append(cur)
            continue
        if line.startswith("["):
            raise FisError(f"unknown section {line} (known: [System], [InputN], [OutputN], [Rules])",
                           lineno, line, raw)  # fmt: skip
        if cur is None:
            raise FisError("text before the [System] section", lineno, line.split("=")[0].strip(), raw)
        if cur.kind == "Rules":
            cur.rules.append(_Line(line, lineno, raw))
            continue
        if line.startswith("MF") and cur.kind != "System":
            m = _MF.match(line)
            if not m:
                raise FisError("expected MFk='name':'type',[parameters]", lineno, line.split("=")[0].strip(), raw)
            k = int(m.group(1))
            if k in cur.mfs:
                raise FisError(f"MF{k} given twice in [{cur.title}]", lineno, f"MF{k}", raw)
            cur.mfs[k] = _Line(line, lineno, raw)
            continue
        key, sep, value = line.partition("=")
        key = key.strip()
        if not sep:
            raise FisError("expected Key=value", lineno, key, raw)
        allowed = _SYSTEM_KEYS if cur.kind == "System" else _VARIABLE_KEYS
        if key not in allowed:
            raise FisError(f"'{key}' is not supported in [{cur.title}] (supported: {', '.join(allowed)})",
                           lineno, key, raw)  # fmt: skip
        if key in cur.keys:
            raise FisError(f"'{key}' given twice in [{cur.title}]", lineno, key, raw)
        cur.keys[key] = _Line(value.strip(), lineno, raw)
    return out


def _string(entry: _Line, key: str) -> str:
    v = entry.text
    if len(v) < 2 or v[0] != "'" or v[-1] != "'":
        raise FisError(f"{key} must be a quoted string, got {v}", entry.line, key, entry.raw)
    return v[1:-1]


def _int(entry: _Line, key: str) -> int:
    try:
        n = int(entry.text)
    except ValueError:
        raise FisError(f"{key} must be a whole number, got {entry.text}", entry.line, key, entry.raw) from None
    if not 0 <= n <= MAX_COUNT:
        shown = entry.text if len(entry.text) <= 40 else entry.text[:40] + "..."
        raise FisError(f"{key} must be a whole number in [0, {MAX_COUNT}], got {shown}", entry.line, key,
                       entry.raw[:200])
    return n


def _numbers(text: str, entry: _Line, key: str) -> list[float]:
    out = []
    for tok in text.replace(",", " ").split():
        try:
            out.append(float(tok))
        except ValueError:
            raise FisError(f"{key}: {tok!r} is not a number", entry.line, tok, entry.raw) from None
    return out


def _ident(name: str) -> str:
    """A FIS name as an FLL identifier (FIS rules use indices, so only the text changes)."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", name.strip()) or "_"
    if not re.match(r"[A-Za-z_]", s):
        s = "_" + s
    if s in _RULE_WORDS or s in _HEDGES:
        s += "_"
    return s


def _method(sys_: _Sec, key: str, table: dict[str, str]) -> str:
    entry = sys_.need(key)
    v = _string(entry, key)
    if v not in table:
        raise FisError(f"{key} '{v}' is not supported (supported: {', '.join(table)})", entry.line, v, entry.raw)
    return v


def _num(x: float) -> str:
    x = float(x)
    if math.isinf(x):
        return "Inf" if x > 0 else "-Inf"
    if x == int(x) and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def fis_to_fll(source: str | os.PathLike, *, resolution: int = 1000) -> str:
    """The FLL engine a ``.fis`` file describes (module doc's table); FisError on bad input.

    Args:
        source: FIS text or a path.
        resolution: the midpoints of each integral defuzzifier (fuzzylite's; FIS has none).
    """
    secs = _sections(_read(source))
    systems = [s for s in secs if s.kind == "System"]
    if len(systems) != 1:
        line = systems[1].line if len(systems) > 1 else None
        raise FisError("expected exactly one [System] section", line, "System")
    sys_ = systems[0]
    name = _ident(_string(sys_.keys["Name"], "Name")) if "Name" in sys_.keys else "fis"
    type_entry = sys_.need("Type")
    typ = _string(type_entry, "Type")
    if typ not in ("mamdani", "sugeno"):
        raise FisError(f"Type '{typ}' is not supported (mamdani, sugeno)", type_entry.line, typ, type_entry.raw)
    n_in, n_out = _int(sys_.need("NumInputs"), "NumInputs"), _int(sys_.need("NumOutputs"), "NumOutputs")
    n_rules = _int(sys_.need("NumRules"), "NumRules")
    and_m, or_m = _method(sys_, "AndMethod", _AND), _method(sys_, "OrMethod", _OR)
    imp_m, agg_m = _method(sys_, "ImpMethod", _IMP), _method(sys_, "AggMethod", _AGG)
    dz_m = _method(sys_, "DefuzzMethod", _DEFUZZ)
    sugeno = typ == "sugeno"
    dz_entry = sys_.keys["DefuzzMethod"]
    if sugeno and dz_m not in ("wtaver", "wtsum"):
        raise FisError(f"a sugeno system defuzzifies with wtaver or wtsum, not '{dz_m}'", dz_entry.line, dz_m, dz_entry.raw)
    if not sugeno and dz_m in ("wtaver", "wtsum"):
        raise FisError(f"'{dz_m}' is a sugeno defuzzifier; this system is mamdani", dz_entry.line, dz_m, dz_entry.raw)
    if sugeno and agg_m != "sum":
        e = sys_.keys["AggMethod"]
        raise FisError(f"a sugeno system aggregates with 'sum', not '{agg_m}'", e.line, agg_m, e.raw)

    def variables(kind: str, count: int) -> list[_Sec]:
        found = {s.index: s for s in secs if s.kind == kind}
        for s in secs:
            if s.kind == kind and found[s.index] is not s:
                raise FisError(f"[{s.title}] given twice", s.line, s.title, s.raw)
        for s in found.values():
            if not 1 <= s.index <= count:
                raise FisError(f"[{s.title}] but Num{kind}s={count}", s.line, s.title, s.raw)
        missing = [k for k in range(1, count + 1) if k not in found]
        if missing:
            raise FisError(f"Num{kind}s={count} but there is no [{kind}{missing[0]}]", sys_.keys[f"Num{kind}s"].line,
                           f"{kind}{missing[0]}", sys_.keys[f"Num{kind}s"].raw)  # fmt: skip
        return [found[k] for k in range(1, count + 1)]

    ins, outs = variables("Input", n_in), variables("Output", n_out)
    if n_in == 0 or n_out == 0:
        raise FisError("a system needs at least one input and one output", sys_.line, "NumInputs", sys_.raw)
    lines = [f"Engine: {name}"]
    seen_names: set[str] = set()

    def var_lines(s: _Sec, output: bool) -> tuple[list[str], str, list[str]]:
        vname = _ident(_string(s.need("Name"), "Name"))
        if vname in seen_names:
            e = s.keys["Name"]
            raise FisError(f"variable name '{vname}' used twice", e.line, vname, e.raw)
        seen_names.add(vname)
        re_ = s.need("Range")
        if not (re_.text.startswith("[") and re_.text.endswith("]")):
            raise FisError(f"Range must be [min max], got {re_.text}", re_.line, "Range", re_.raw)
        rng = _numbers(re_.text[1:-1], re_, "Range")
        if len(rng) != 2 or not rng[0] < rng[1]:
            raise FisError(f"Range must be [min max] with min < max, got {re_.text}", re_.line, "Range", re_.raw)
        n_mfs = _int(s.need("NumMFs"), "NumMFs")
        if sorted(s.mfs) != list(range(1, n_mfs + 1)):
            e = s.keys["NumMFs"]
            raise FisError(f"NumMFs={n_mfs} but [{s.title}] has MF {sorted(s.mfs)}", e.line, "NumMFs", e.raw)
        out = [f"{'Output' if output else 'Input'}Variable: {vname}", "  enabled: true",
               f"  range: {rng[0]!r} {rng[1]!r}", "  lock-range: false"]  # fmt: skip
        if output:
            agg = "none" if sugeno else _AGG[agg_m]
            dz = _DEFUZZ[dz_m] + (" TakagiSugeno" if sugeno else f" {int(resolution)}")
            out += [f"  aggregation: {agg}", f"  defuzzifier: {dz}", "  default: nan", "  lock-previous: false"]
        term_names: list[str] = []
        for k in range(1, n_mfs + 1):
            e = s.mfs[k]
            m = _MF.match(e.text)
            tname, mf, args = _ident(m.group(2)), m.group(3), m.group(4)
            if tname in term_names:
                raise FisError(f"MF name '{tname}' used twice in [{s.title}]", e.line, tname, e.raw)
            term_names.append(tname)
            if mf not in MF_TYPES:
                raise FisError(f"MF type '{mf}' is not supported (supported: {', '.join(MF_TYPES)})", e.line, mf, e.raw)
            kind, arity, perm = MF_TYPES[mf]
            values = _numbers(args, e, f"MF{k}")
            if kind == "Linear":
                arity = n_in + 1
                perm = tuple(range(arity))
            if len(values) != arity:
                raise FisError(f"{mf} takes {arity} parameters, got {len(values)}", e.line, mf, e.raw)
            if any(math.isnan(v) for v in values):
                raise FisError(f"{mf}: NaN parameter", e.line, "NaN", e.raw)
            if kind in ("Constant", "Linear"):
                if not output or not sugeno:
                    raise FisError(f"'{mf}' MFs are sugeno outputs only", e.line, mf, e.raw)
            elif output and sugeno:
                raise FisError(f"a sugeno output takes 'constant' or 'linear' MFs, not '{mf}'", e.line, mf, e.raw)
            out.append(f"  term: {tname} {kind} " + " ".join(repr(values[p]) for p in perm))
        return out, vname, term_names

    in_names, in_terms, out_names, out_terms = [], [], [], []
    for s in ins:
        ls, vname, tnames = var_lines(s, False)
        lines += ls
        in_names.append(vname)
        in_terms.append(tnames)
    for s in outs:
        ls, vname, tnames = var_lines(s, True)
        lines += ls
        out_names.append(vname)
        out_terms.append(tnames)
    n_mfs_in, n_mfs_out = [len(t) for t in in_terms], [len(t) for t in out_terms]

    rules_secs = [s for s in secs if s.kind == "Rules"]
    if len(rules_secs) > 1:
        raise FisError("[Rules] given twice", rules_secs[1].line, "Rules", rules_secs[1].raw)
    rule_lines = rules_secs[0].rules if rules_secs else []
    if len(rule_lines) != n_rules:
        e = sys_.keys["NumRules"]
        raise FisError(f"NumRules={n_rules} but [Rules] has {len(rule_lines)} rule(s)", e.line, "NumRules", e.raw)
    if n_rules == 0:
        raise FisError("no rules", sys_.keys["NumRules"].line, "NumRules", sys_.keys["NumRules"].raw)
    imp = "none" if sugeno else _IMP[imp_m]
    lines += ["RuleBlock: rules", "  enabled: true", f"  conjunction: {_AND[and_m]}",
              f"  disjunction: {_OR[or_m]}", f"  implication: {imp}", "  activation: General"]  # fmt: skip
    for e in rule_lines:
        m = _RULE.match(e.text)
        if not m:
            missing = next((c for c in ",():" if c not in e.text), e.text.split()[0])
            raise FisError(f"expected a rule 'i1 .. iI, o1 .. oO (weight) : connection' (no '{missing}')",
                           e.line, missing, e.raw)  # fmt: skip
        ante = _numbers(m.group(1), e, "rule antecedent")
        cons = _numbers(m.group(2), e, "rule consequent")
        weight = _numbers(m.group(3), e, "rule weight")
        conn = m.group(4)
        if len(ante) != n_in:
            raise FisError(f"the rule has {len(ante)} antecedent index(es), NumInputs={n_in}", e.line, ",", e.raw)
        if len(cons) != n_out:
            raise FisError(f"the rule has {len(cons)} consequent index(es), NumOutputs={n_out}", e.line, ",", e.raw)
        if len(weight) != 1 or not 0.0 <= weight[0] <= 1.0:
            raise FisError(f"the rule weight must be one number in [0, 1], got ({m.group(3)})", e.line, "(", e.raw)
        if conn not in ("1", "2"):
            raise FisError(f"the connection must be 1 (and) or 2 (or), got '{conn}'", e.line, conn, e.raw)
        props = []
        for i, v in enumerate(ante):
            if v != int(v) or abs(v) > n_mfs_in[i]:
                raise FisError(f"input {i + 1} has {n_mfs_in[i]} MFs, the rule names {_num(v)}", e.line, _num(v), e.raw)
            if v:
                props.append(f"{in_names[i]} is {'not ' if v < 0 else ''}{in_terms[i][abs(int(v)) - 1]}")
        if not props:
            raise FisError("the rule has no condition (every input index is 0)", e.line, "0", e.raw)
        concl = []
        for o, v in enumerate(cons):
            if v != int(v) or abs(v) > n_mfs_out[o]:
                raise FisError(f"output {o + 1} has {n_mfs_out[o]} MFs, the rule names {_num(v)}", e.line, _num(v), e.raw)
            if v < 0:
                raise FisError(f"a negative output index ({_num(v)}: MATLAB's complemented consequent) is not supported",
                               e.line, _num(v), e.raw)  # fmt: skip
            if v:
                concl.append(f"{out_names[o]} is {out_terms[o][int(v) - 1]}")
        if not concl:
            raise FisError("the rule concludes nothing (every output index is 0)", e.line, "0", e.raw)
        joiner = " and " if conn == "1" else " or "
        text = f"  rule: if {joiner.join(props)} then {' and '.join(concl)}"
        if weight[0] != 1.0:
            text += f" with {weight[0]!r}"
        lines.append(text)
    return "\n".join(lines) + "\n"


def load_fis(
    source: str | os.PathLike,
    *,
    dtype: torch.dtype = torch.float32,
    engine: str = "auto",
    resolution: int = 1000,
    **options,
):
    """Load a MATLAB ``.fis`` file (text or path) as a controller or a general engine.

    Args:
        source: FIS text, or a path (``str`` without a newline, or ``os.PathLike``).
        dtype: parameter dtype (``torch.float64`` matches pyfuzzylite to rounding).
        engine: ``"auto"`` | ``"controller"`` | ``"general"``, as :func:`load_fll`.
        resolution: midpoints of each integral defuzzifier in the general engine.
        **options: passed to :func:`load_fll` (``learnable``, ``batch_shape``, ...).

    Returns:
        A :class:`FuzzyController` or :class:`FuzzyEngine` (``forward(x: [..., I]) -> [..., O]``).

    Raises:
        FisError: an unsupported or malformed file (the message names line and keyword).
    """
    from .fll import load_fll

    text = fis_to_fll(source, resolution=resolution)
    try:
        return load_fll(text, dtype=dtype, engine=engine, **options)
    except FllError as err:  # the translation is valid FLL, so this is an engine-level refusal
        raise FisError(str(err).split(": ", 1)[-1]) from None


# --------------------------------------------------------------------------------------------
# Export.
# --------------------------------------------------------------------------------------------


def _fis_name(name: str) -> str:
    if "'" in name:
        raise ValueError(f"dump_fis: name {name!r} contains a quote")
    return name


def dump_fis(model, member: int = 0, *, name: str = "fuzzyrl") -> str:
    """Write a :class:`FuzzyController` or :class:`FuzzyEngine` as MATLAB ``.fis`` text.

    The current parameters are written (learned ones included; ``member`` picks one of a
    population). A controller is first written as FLL and read as a general engine, so both go
    through one writer. FIS has one method of each kind per system, so the engine must have:
    all outputs mamdani (integral defuzzifier) or all sugeno (WeightedAverage / WeightedSum of
    Constant / Linear terms, ``aggregation: none``), one defuzzifier, one aggregation, one
    conjunction / disjunction / implication (blocks merged when they agree), each rule a flat
    ``and`` or ``or`` of conditions on distinct inputs with at most a ``not`` hedge, conclusions
    without hedges, terms of the kinds in the module table with height 1, finite ranges, and no
    lock-range / lock-previous / chained outputs. Anything else is a ``ValueError`` that names
    it. Not written, because FIS has no field for it: the centroid resolution (``load_fis``'s
    ``resolution=`` gives it back) and the output default.
    """
    from . import terms as term_kinds
    from .controller import FuzzyController
    from .engine import Proposition
    from .fll import dump_fll, load_fll
    from .fll_dump import _engine_member

    if isinstance(model, FuzzyController):
        model = load_fll(dump_fll(model, member), dtype=torch.float64, engine="general")
        member = 0
    params, height = _engine_member(model, member)
    kinds = model.kind.tolist()
    n_in, n_out = model.num_inputs, model.num_outputs

    def fail(msg: str):
        raise ValueError(f"dump_fis: {msg}")

    outs = model.outputs
    sugeno = outs[0].defuzzifier in ("WeightedAverage", "WeightedSum")
    dz = {v: k for k, v in _DEFUZZ.items()}
    if len({o.defuzzifier for o in outs}) > 1:
        fail(f"outputs use different defuzzifiers ({sorted({o.defuzzifier for o in outs})}); FIS has one")
    if len({o.aggregation for o in outs}) > 1:
        fail("outputs use different aggregations; FIS has one")
    agg = outs[0].aggregation
    if sugeno:
        if agg is not None:
            fail(f"a sugeno output aggregates per rule ('aggregation: none'), not {agg}")
        if any(o.weighted_type == "Tsukamoto" for o in outs):
            fail("Tsukamoto outputs have no FIS form")
        agg_m, imp_m = "sum", "prod"
    else:
        inv = {v: k for k, v in _AGG.items()}
        if agg not in inv:
            fail(f"aggregation {agg} has no FIS method (Maximum, UnboundedSum, AlgebraicSum)")
        agg_m = inv[agg]
    blocks = model.blocks
    conj = {b.conjunction for b in blocks if b.conjunction} or {"Minimum"}
    disj = {b.disjunction for b in blocks if b.disjunction} or {"Maximum"}
    imps = {b.implication for b in blocks if b.implication} or {"Minimum"}
    for what, found, table in (("conjunction", conj, _AND), ("disjunction", disj, _OR)):
        inv = {v: k for k, v in table.items()}
        if len(found) > 1 or next(iter(found)) not in inv:
            fail(f"{what} {sorted(found)} has no single FIS method ({', '.join(table.values())})")
    and_m = {v: k for k, v in _AND.items()}[conj.pop()]
    or_m = {v: k for k, v in _OR.items()}[disj.pop()]
    if not sugeno:
        inv = {v: k for k, v in _IMP.items()}
        if len(imps) > 1 or next(iter(imps)) not in inv:
            fail(f"implication {sorted(imps)} has no single FIS method (Minimum, AlgebraicProduct)")
        imp_m = inv[imps.pop()]
    rules = [r for b in blocks for r in b.rules]
    lines = ["[System]", f"Name='{_fis_name(name)}'", f"Type='{'sugeno' if sugeno else 'mamdani'}'",
             "Version=2.0", f"NumInputs={n_in}", f"NumOutputs={n_out}", f"NumRules={len(rules)}",
             f"AndMethod='{and_m}'", f"OrMethod='{or_m}'", f"ImpMethod='{imp_m}'", f"AggMethod='{agg_m}'",
             f"DefuzzMethod='{dz[outs[0].defuzzifier]}'"]  # fmt: skip
    variables = [*model.inputs, *model.outputs]
    for v, var in enumerate(variables):
        output = v >= n_in
        if var.lock_range:
            fail(f"variable '{var.name}' has lock-range, which FIS has no field for")
        if output and var.lock_previous:
            fail(f"output '{var.name}' has lock-previous, which FIS has no field for")
        lo, hi = var.range
        if not (math.isfinite(lo) and math.isfinite(hi)):
            fail(f"variable '{var.name}' needs a finite range")
        title = f"Output{v - n_in + 1}" if output else f"Input{v + 1}"
        lines += ["", f"[{title}]", f"Name='{_fis_name(var.name)}'", f"Range=[{_num(lo)} {_num(hi)}]",
                  f"NumMFs={len(var.terms)}"]  # fmt: skip
        for j, t in enumerate(var.terms):
            kind = term_kinds.KINDS[kinds[v][j]]
            p = params[v][j].tolist()
            if kind == "Ramp":  # fuzzylite's Ramp is a Trapezoid with an infinite shoulder
                s_, e_ = p[:2]
                if s_ == e_:
                    fail(f"term '{t.name}' of '{var.name}' is a Ramp with start = end (NaN in fuzzylite)")
                kind, p = "Trapezoid", ([s_, e_, math.inf, math.inf] if s_ < e_ else [-math.inf, -math.inf, e_, s_])
            if kind not in _KIND_TO_MF:
                fail(f"term '{t.name}' of '{var.name}' is a {kind}, which has no FIS MF type")
            if kind not in ("Constant", "Linear") and height[v][j] != 1.0:
                fail(f"term '{t.name}' of '{var.name}' has height {height[v][j]}; FIS MFs have none")
            mf, perm = _KIND_TO_MF[kind]
            if kind == "Linear":
                values = p[: n_in + 1]
            else:
                fis = [0.0] * len(perm)  # fuzzylite's i-th parameter is FIS's perm[i]-th
                for i, src in enumerate(perm):
                    fis[src] = p[i]
                values = fis
            if output and sugeno and kind not in ("Constant", "Linear"):
                fail(f"term '{t.name}' of sugeno output '{var.name}' is a {kind} (constant or linear only)")
            if kind in ("Constant", "Linear") and not (output and sugeno):
                fail(f"term '{t.name}' of '{var.name}' is a {kind}: FIS has those on sugeno outputs only")
            lines.append(f"MF{j + 1}='{_fis_name(t.name)}':'{mf}',[{' '.join(_num(x) for x in values)}]")
    lines += ["", "[Rules]"]
    for r in rules:
        node, ops = r.antecedent, set()
        props: list[Proposition] = []
        stack = [node]
        while stack:
            n = stack.pop()
            if isinstance(n, tuple):
                ops.add(n[0])
                stack += [n[2], n[1]]
            else:
                props.append(n)
        if len(ops) > 1:
            fail("a rule mixes 'and' and 'or'; FIS rules are one or the other")
        ante = [0] * n_in
        for p in props:
            if p.variable >= n_in:
                fail("a condition on an output (chained engine) has no FIS form")
            if p.term is None:
                fail("'any' in a condition has no FIS form (leave the input out)")
            if p.hedges not in ((), ("not",)):
                fail(f"hedges {p.hedges} have no FIS form (only 'not')")
            if ante[p.variable]:
                fail(f"input '{variables[p.variable].name}' appears twice in a rule")
            ante[p.variable] = -(p.term + 1) if p.hedges else p.term + 1
        cons = [0] * n_out
        for o, t, hs in r.conclusions:
            if hs:
                fail(f"hedges in a conclusion ({hs}) have no FIS form")
            if cons[o]:
                fail(f"output '{outs[o].name}' concluded twice in a rule")
            cons[o] = t + 1
        conn = 2 if ops == {"or"} else 1
        lines.append(f"{' '.join(map(str, ante))}, {' '.join(map(str, cons))} ({_num(r.weight)}) : {conn}")
    return "\n".join(lines) + "\n"
