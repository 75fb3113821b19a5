"""FLL sections -> :class:`~fuzzyrl.fuzzy.engine.FuzzyEngine` (the general engine).

Reads everything fuzzylite's examples use: all term types with heights, Linear and Function
consequents, ``and`` / ``or`` / parentheses / hedges in conditions, hedges in conclusions,
weights, every t-norm and s-norm, the integral and weighted defuzzifiers, lock-range,
lock-previous, chained outputs and inputs without terms. What stays out -- activation methods
other than General, disabled variables -- is an :class:`FllError` that names the keyword.
"""

from __future__ import annotations

import math
import re

import torch

from . import norms, terms
from .engine import (
    INTEGRAL,
    WEIGHTED,
    BlockSpec,
    EngineError,
    FuzzyEngine,
    InputSpec,
    OutputSpec,
    Proposition,
    RuleSpec,
    TermSpec,
)
from .fll_syntax import FllError, _boolean, _Entry, _finite_in, _float, _name, _resolution, _Section
from .function import FormulaError, parse_formula

__all__ = ["engine_from_sections"]

_HEDGES = norms.HEDGES
_WORD = re.compile(r"\(|\)|[^\s()]+")


def _term_spec(entry: _Entry, n_inputs: int, dtype: torch.dtype = torch.float64) -> TermSpec:
    parts = entry.value.split()
    if len(parts) < 2:
        raise FllError("expected 'term: name Type parameters'", entry.line, None, entry.text)
    name, typ, args = parts[0], parts[1], parts[2:]
    _name(name, entry, "term")
    if typ not in terms.KINDS:
        raise FllError(
            f"term type '{typ}' is not a fuzzylite term (known: {', '.join(terms.KINDS)})",
            entry.line, typ, entry.text,
        )  # fmt: skip
    if typ == "Function":
        formula = entry.value.split(None, 2)[2] if len(parts) > 2 else ""
        try:
            parse_formula(formula)
        except FormulaError as err:
            raise FllError(f"term '{name}' (Function): {err}", entry.line, "Function", entry.text) from None
        return TermSpec(name, typ, (), 1.0, formula)
    values = [_finite_in(_float(a, entry, f"term '{name}'"), dtype, entry, f"term '{name}': parameter") for a in args]
    height = 1.0
    if typ == "Linear":
        return TermSpec(name, typ, tuple(values))
    if typ == "Discrete":
        if len(values) % 2:
            height, values = values[-1], values[:-1]
        if len(values) < 2:
            raise FllError(f"term '{name}' (Discrete) needs at least one x y pair", entry.line, typ, entry.text)
        xs = values[0::2]
        if any(b < a for a, b in zip(xs, xs[1:])):
            raise FllError(f"term '{name}' (Discrete): x values must be ascending", entry.line, typ, entry.text)
        return TermSpec(name, typ, tuple(values), height)
    n = terms.ARITY[typ]
    if typ != "Constant" and len(values) == n + 1:
        height, values = values[-1], values[:-1]
    if len(values) != n:
        raise FllError(f"term '{name}': {typ} takes {n} parameters (+ height), got {len(args)}",
                       entry.line, typ, entry.text)  # fmt: skip
    if any(math.isnan(v) for v in values):
        raise FllError(f"term '{name}': nan parameter", entry.line, "nan", entry.text)
    return TermSpec(name, typ, tuple(values), height)


def _range(s: _Section) -> tuple[float, float]:
    entry = s.keys.get("range")
    if entry is None:
        return (-math.inf, math.inf)
    parts = entry.value.split()
    if len(parts) != 2:
        raise FllError("'range' takes two numbers", entry.line, "range", entry.text)
    lo, hi = (_float(p, entry, "range") for p in parts)
    if not lo <= hi:  # also False for NaN; infinite ends are fuzzylite's unbounded ranges, and
        # fuzzylite's own examples give TSK outputs an empty range (juggler.fll: 0 0)
        raise FllError(f"range must have min <= max (no nan), got {entry.value}", entry.line, "range", entry.text)
    return lo, hi


def _norm(b: _Section, key: str, allowed: tuple[str, ...], what: str) -> str | None:
    value = b.get(key, "none")
    if value in ("none", ""):
        return None
    if value not in allowed:
        b.fail(key, f"{key} '{value}' is not a fuzzylite {what} (known: {', '.join(allowed)})", value)
    return value


def _proposition_tokens(tokens, k, names, hedge_ok_any, entry, part):
    """Parse ``var is [hedge]* term`` from tokens[k]; -> (variable name, hedges, term, next k)."""
    if k >= len(tokens):
        raise FllError(f"expected a variable in the {part}", entry.line, None, entry.text)
    var = tokens[k]
    if var not in names:
        raise FllError(f"unknown variable '{var}' in the {part} (variables: {', '.join(names)})",
                       entry.line, var, entry.text)  # fmt: skip
    if k + 1 >= len(tokens) or tokens[k + 1] != "is":
        found = tokens[k + 1] if k + 1 < len(tokens) else "end of rule"
        raise FllError(f"expected 'is' after '{var}', found '{found}'", entry.line, found, entry.text)
    k += 2
    hedges: list[str] = []
    while k < len(tokens) and tokens[k] in _HEDGES:
        hedges.append(tokens[k])
        k += 1
        if hedges[-1] == "any":
            if not hedge_ok_any:
                raise FllError(f"'any' in the {part}", entry.line, "any", entry.text)
            return var, tuple(hedges), None, k
    if k >= len(tokens) or tokens[k] in ("and", "or", "with", ")", "("):
        raise FllError(f"expected a term after '{var} is'", entry.line, None, entry.text)
    return var, tuple(hedges), tokens[k], k + 1


def _parse_rule(entry: _Entry, inputs, outputs):
    """-> RuleSpec. Precedence: parentheses, 'and', then 'or' (fuzzylite's)."""
    text = entry.value
    tokens = _WORD.findall(text)
    if not tokens or tokens[0] != "if":
        raise FllError(f"a rule starts with 'if', found '{tokens[0] if tokens else 'nothing'}'",
                       entry.line, tokens[0] if tokens else None, entry.text)  # fmt: skip
    if "then" not in tokens:
        raise FllError("expected 'then' in the rule", entry.line, None, entry.text)
    t = tokens.index("then")
    ante, tail = tokens[1:t], tokens[t + 1 :]
    weight = 1.0
    if "with" in tail:
        w = tail.index("with")
        if w != len(tail) - 2:
            raise FllError("'with' must be followed by one weight at the end", entry.line, "with", entry.text)
        weight = _float(tail[-1], entry, "rule weight")
        if not 0.0 <= weight <= 1.0:
            raise FllError(f"rule weight {tail[-1]} is not in [0, 1]", entry.line, tail[-1], entry.text)
        tail = tail[:w]
    variables = [*inputs, *outputs]
    index = {v.name: q for q, v in enumerate(variables)}
    pos = 0

    def term_of(q: int, name: str) -> int:
        # fuzzylite resolves a name through {t.name: t}: the last term of that name wins
        for j in reversed(range(len(variables[q].terms))):
            if variables[q].terms[j].name == name:
                return j
        known = ", ".join(tt.name for tt in variables[q].terms) or "(none)"
        raise FllError(f"variable '{variables[q].name}' has no term '{name}' (terms: {known})",
                       entry.line, name, entry.text)  # fmt: skip

    def primary():
        nonlocal pos
        if pos < len(ante) and ante[pos] == "(":
            pos += 1
            node = disjunction()
            if pos >= len(ante) or ante[pos] != ")":
                raise FllError("unbalanced parentheses", entry.line, "(", entry.text)
            pos += 1
            return node
        var, hedges, term, pos = _proposition_tokens(ante, pos, index, True, entry, "antecedent")
        q = index[var]
        return Proposition(q, None if term is None else term_of(q, term), hedges)

    def conjunction():
        nonlocal pos
        node = primary()
        while pos < len(ante) and ante[pos] == "and":
            pos += 1
            node = ("and", node, primary())
        return node

    def disjunction():
        nonlocal pos
        node = conjunction()
        while pos < len(ante) and ante[pos] == "or":
            pos += 1
            node = ("or", node, conjunction())
        return node

    antecedent = disjunction()
    if pos != len(ante):
        raise FllError(f"unexpected '{ante[pos]}' in the antecedent", entry.line, ante[pos], entry.text)
    out_index = {v.name: o for o, v in enumerate(outputs)}
    conclusions = []
    k = 0
    carried: tuple[str, ...] = ()
    while True:
        var, hedges, term, k = _proposition_tokens(tail, k, index, False, entry, "consequent")
        # fuzzylite hedges the rule's degree in place, so a conclusion's hedges also apply to
        # every conclusion after it in the same rule: keep them, outermost last
        hedges = hedges + carried
        carried = hedges
        if var not in out_index:
            raise FllError(f"input '{var}' in a conclusion", entry.line, var, entry.text)
        o = out_index[var]
        conclusions.append((o, term_of(len(inputs) + o, term), hedges))
        if k == len(tail):
            break
        if tail[k] != "and":
            raise FllError(f"unexpected '{tail[k]}' in the consequent", entry.line, tail[k], entry.text)
        k += 1
    return RuleSpec(antecedent, tuple(conclusions), weight)


def engine_from_sections(
    sections: list[_Section], *, dtype: torch.dtype, learnable: bool = False, batch_shape=(), parametrization=None
) -> FuzzyEngine:
    """Build the general engine from parsed FLL sections (errors name line and keyword)."""
    ins = [s for s in sections if s.kind == "InputVariable"]
    outs = [s for s in sections if s.kind == "OutputVariable"]
    blocks = [s for s in sections if s.kind == "RuleBlock"]
    if not ins or not outs:
        raise FllError("an engine needs at least one InputVariable and one OutputVariable")
    seen: set[str] = set()
    for s in ins + outs:
        _name(s.name, _Entry(s.name, s.line, s.text), "variable")
        if s.name in seen:
            raise FllError(f"variable '{s.name}' defined twice", s.line, s.name, s.text)
        seen.add(s.name)
        if not _boolean(s, "enabled", True):
            s.fail("enabled", f"variable '{s.name}' is disabled ('enabled: false' is not supported)", "enabled")
    n_in = len(ins)
    inputs = [
        InputSpec(s.name, tuple(_term_spec(t, n_in, dtype) for t in s.terms), _range(s), _boolean(s, "lock-range", False))
        for s in ins
    ]
    outputs = []
    for s in outs:
        dz = s.get("defuzzifier")
        if dz is None:
            raise FllError(f"output '{s.name}' has no defuzzifier", s.line, "defuzzifier", s.text)
        dz_name, *dz_args = dz.split()
        resolution, wtype = 1000, "Automatic"
        if dz_name in INTEGRAL:
            if len(dz_args) > 1:
                s.fail("defuzzifier", f"{dz_name} takes one resolution", dz_name)
            if dz_args:
                resolution = _resolution(dz_args[0], s.keys["defuzzifier"], f"{dz_name} resolution")
        elif dz_name in WEIGHTED:
            if dz_args and dz_args[0] not in ("Automatic", "TakagiSugeno", "Tsukamoto") or len(dz_args) > 1:
                s.fail("defuzzifier", f"{dz_name} type '{' '.join(dz_args)}' is not one of "
                       "Automatic, TakagiSugeno, Tsukamoto", dz_args[0])  # fmt: skip
            wtype = dz_args[0] if dz_args else "Automatic"
        else:
            s.fail("defuzzifier", f"defuzzifier '{dz_name}' is not a fuzzylite defuzzifier "
                   f"(known: {', '.join(INTEGRAL + WEIGHTED)})", dz_name)  # fmt: skip
        agg = _norm(s, "aggregation", norms.SNORMS, "s-norm")
        default_text = s.get("default", "nan")
        default_entry = s.keys.get("default", _Entry("", s.line, s.text))
        default = _finite_in(_float(default_text, default_entry, "default"), dtype, default_entry, "default")
        if math.isinf(default):  # nan is fuzzylite's "no output" (the engine returns NaN there)
            s.fail("default", "default must be finite or nan", default_text)
        outputs.append(OutputSpec(
            s.name, tuple(_term_spec(t, n_in, dtype) for t in s.terms), _range(s), _boolean(s, "lock-range", False),
            agg, dz_name, resolution, wtype, default, _boolean(s, "lock-previous", False),
        ))  # fmt: skip
    specs = []
    for b in blocks:
        if not _boolean(b, "enabled", True):
            continue
        act = b.get("activation", "General")
        if act not in ("General", "none"):
            b.fail("activation", f"activation '{act}' is not supported (only General)", act)
        conj = _norm(b, "conjunction", norms.TNORMS, "t-norm")
        disj = _norm(b, "disjunction", norms.SNORMS, "s-norm")
        imp = _norm(b, "implication", norms.TNORMS, "t-norm")
        rules = tuple(_parse_rule(e, inputs, outputs) for e in b.rules)
        specs.append((b, BlockSpec(rules, conj, disj, imp)))
    try:
        return FuzzyEngine(inputs, outputs, [s for _, s in specs], learnable=bool(learnable), dtype=dtype,
                           batch_shape=batch_shape, parametrization=parametrization)  # fmt: skip
    except EngineError as err:
        raise FllError(str(err)) from None
