"""Writing a :class:`~fuzzyrl.fuzzy.controller.FuzzyController` as FLL (fuzzylite language)."""

from __future__ import annotations

import math

import torch

from . import membership as mf
from .controller import FuzzyController
from .fll_syntax import _HEDGES, _IDENTIFIER, _RULE_WORDS
from .rules import ANY

__all__ = ["dump_fll", "dump_fll_engine"]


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
    controller,
    member: int = 0,
    *,
    name: str = "fuzzyrl",
    resolution: int | None = None,
) -> str:
    """Write a controller (or a :class:`~fuzzyrl.fuzzy.engine.FuzzyEngine`:
    :func:`dump_fll_engine`) as FLL text (the current parameters, learned ones included).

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
    if not isinstance(controller, FuzzyController):
        if resolution is not None:
            raise TypeError("dump_fll: resolution= is for a FuzzyController (an engine writes its own)")
        return dump_fll_engine(controller, member, name=name)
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


# --------------------------------------------------------------------------------------------
# The general engine.
# --------------------------------------------------------------------------------------------


def _engine_member(engine, member: int):
    """``(params [V, M, K], height [V, M])`` of one population member, float64 on the CPU."""
    P = getattr(engine, "batch_shape", torch.Size())
    count = math.prod(P) if len(P) else 1
    if not 0 <= member < count:
        raise ValueError(f"dump: member {member} is not in 0 .. {count - 1}")
    p = engine.params.detach().double().cpu()
    h = engine.height.detach().double().cpu()
    p = p.reshape(-1, *p.shape[-3:])[member] if p.dim() > 3 else p
    h = h.reshape(-1, *h.shape[-2:])[member] if h.dim() > 2 else h
    return p, h


def _engine_term_text(spec, kind: str, p: list[float], height: float) -> str:
    """One ``term:`` value from the spec (name, kind, formula) and the current parameters."""
    name = spec.name
    if kind == "Function":
        return f"{name} Function {spec.formula}"
    n = len(spec.params)
    values = " ".join(_num(v) for v in p[:n])
    text = f"{name} {kind} {values}".rstrip()
    if kind not in ("Constant", "Linear") and height != 1.0:
        text += f" {_num(height)}"
    return text


def _proposition_text(prop, variables) -> str:
    var = variables[prop.variable]
    words = [var.name, "is", *prop.hedges]
    if prop.term is not None:
        words.append(var.terms[prop.term].name)
    return " ".join(words)


def _antecedent_text(node, variables, top: bool = True) -> str:
    if isinstance(node, tuple):
        op, left, right = node
        text = f"{_antecedent_text(left, variables, False)} {op} {_antecedent_text(right, variables, False)}"
        return text if top else f"({text})"
    return _proposition_text(node, variables)


def dump_fll_engine(engine, member: int = 0, *, name: str = "fuzzyrl") -> str:
    """Write a :class:`~fuzzyrl.fuzzy.engine.FuzzyEngine` as FLL text (current parameters).

    Everything the engine holds is written: every term kind with its height (a Discrete set
    with its own number of points, a Linear set with its coefficients, a Function with its
    formula), ranges (``-inf inf`` where there were none), ``lock-range``, ``lock-previous``,
    ``default``, aggregation, defuzzifier with its resolution or weighted type, each rule
    block's operators, and rules with ``and`` / ``or`` (every inner node parenthesised),
    hedges, ``any`` and weights. ``load_fll(dump_fll(e), engine="general")`` computes what
    ``e`` computes, and pyfuzzylite reads the text to the same outputs.

    Args:
        member: which population member to write (``engine.batch_shape``; index into the
            flattened population).
    """
    params, height = _engine_member(engine, member)
    kinds = engine.kind.tolist()
    params, height = params.tolist(), height.tolist()
    _check_name(name, "engine")
    variables = [*engine.inputs, *engine.outputs]
    lines = [f"Engine: {name}"]
    from . import terms as term_kinds

    def term_lines(v: int):
        out = []
        for j, spec in enumerate(variables[v].terms):
            kind = term_kinds.KINDS[kinds[v][j]]
            out.append(f"  term: {_engine_term_text(spec, kind, params[v][j], height[v][j])}")
        return out

    def bool_(b: bool) -> str:
        return "true" if b else "false"

    n_in = len(engine.inputs)
    for i, var in enumerate(engine.inputs):
        lo, hi = var.range
        lines += [f"InputVariable: {_check_name(var.name, 'variable')}", "  enabled: true",
                  f"  range: {_num(lo)} {_num(hi)}", f"  lock-range: {bool_(var.lock_range)}",
                  *term_lines(i)]  # fmt: skip
    for o, var in enumerate(engine.outputs):
        lo, hi = var.range
        if var.defuzzifier in ("WeightedAverage", "WeightedSum"):
            dz = f"{var.defuzzifier} {var.weighted_type}"
        else:
            dz = f"{var.defuzzifier} {int(var.resolution)}"
        lines += [f"OutputVariable: {_check_name(var.name, 'variable')}", "  enabled: true",
                  f"  range: {_num(lo)} {_num(hi)}", f"  lock-range: {bool_(var.lock_range)}",
                  f"  aggregation: {var.aggregation or 'none'}", f"  defuzzifier: {dz}",
                  f"  default: {_num(var.default) if not math.isnan(var.default) else 'nan'}",
                  f"  lock-previous: {bool_(var.lock_previous)}", *term_lines(n_in + o)]  # fmt: skip
    for b, block in enumerate(engine.blocks):
        lines += [f"RuleBlock: block{b}", "  enabled: true",
                  f"  conjunction: {block.conjunction or 'none'}",
                  f"  disjunction: {block.disjunction or 'none'}",
                  f"  implication: {block.implication or 'none'}", "  activation: General"]  # fmt: skip
        for rule in block.rules:
            conclusions, carried = [], 0
            for o, t, hedges in rule.conclusions:
                # the parser appends the hedges of earlier conclusions (fuzzylite hedges the
                # rule's degree in place): write only this conclusion's own
                own = hedges[: len(hedges) - carried]
                carried = len(hedges)
                var = engine.outputs[o]
                conclusions.append(" ".join([var.name, "is", *own, var.terms[t].name]))
            text = f"if {_antecedent_text(rule.antecedent, variables)} then {' and '.join(conclusions)}"
            if rule.weight != 1.0:
                text += f" with {_num(rule.weight)}"
            lines.append(f"  rule: {text}")
    return "\n".join(lines) + "\n"
