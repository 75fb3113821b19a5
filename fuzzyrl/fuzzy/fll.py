"""FLL (the fuzzylite language) import and export for the subset fuzzyrl computes.

:func:`load_fll` reads an FLL engine (text or a path) into a :class:`FuzzyController`
(or, outside the subset below, a :class:`FuzzyEngine`); :func:`dump_fll` writes a controller or
an engine (one member of a population) as FLL text that fuzzylite and pyfuzzylite load and
evaluate to the same outputs. ``load_fll(dump_fll(c))`` gives ``c``'s outputs (exactly, for an
engine: measured on all 61 pyfuzzylite examples).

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

import torch

from . import membership as mf
from .controller import FuzzyController
from .engine import FuzzyEngine
from .fll_dump import dump_fll
from .fll_engine import engine_from_sections
from .fll_syntax import (
    _SNORMS,
    _TNORMS,
    _WEIGHTED_IMPLICATIONS,
    FllError,
    _boolean,
    _Entry,
    _finite_in,
    _float,
    _name,
    _parse_rule,
    _parse_sections,
    _range,
    _read,
    _resolution,
    _Section,
    _term,
    _term_index,
    _variable,
)
from .membership import Variable
from .rules import ANY, RuleBase

__all__ = ["FllError", "load_fll", "dump_fll"]


def load_fll(
    source: str | os.PathLike,
    *,
    dtype: torch.dtype = torch.float32,
    centroid: str | None = None,
    resolution: int | None = None,
    engine: str = "auto",
    **options,
) -> FuzzyController | FuzzyEngine:
    """Build a :class:`FuzzyController` from FLL text or an ``.fll`` file (subset: module doc).

    Args:
        source: FLL text, or a path (``str`` without a newline, or ``os.PathLike``).
        dtype: parameter dtype (use ``torch.float64`` to match fuzzylite to rounding).
        centroid: override the centroid method (default ``"exact"``, or ``"grid"`` when an
            output has gaussian sets).
        resolution: grid points for ``centroid="grid"`` (default: the FLL ``Centroid N`` + 1).
        engine: ``"controller"`` -- a :class:`FuzzyController` (the fast, learnable subset in
            the table above; anything else is an :class:`FllError`); ``"general"`` -- a
            :class:`~fuzzyrl.fuzzy.engine.FuzzyEngine` (everything fuzzylite's examples use:
            :mod:`fuzzyrl.fuzzy.fll_engine`); ``"auto"`` (default) -- the controller when the
            engine fits it, else the general engine.
        **options: passed to :class:`FuzzyController` (``batch_shape``, ``learn_mf``,
            ``learn_output_mf``, ``learn_consequents``); ``tnorm``, ``defuzz`` and ``default``
            come from the file. The general engine takes ``learnable``, ``batch_shape`` and
            ``parametrization`` (:class:`~fuzzyrl.fuzzy.engine.FuzzyEngine`).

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
    if engine not in ("auto", "controller", "general"):
        raise ValueError(f"load_fll: engine {engine!r} is not one of 'auto', 'controller', 'general'")
    sections = _parse_sections(_read(source))
    if engine == "general":
        return _general(sections, dtype, options, centroid, resolution)
    if engine == "auto":
        try:
            return _controller(sections, dtype, centroid, resolution, options)
        except FllError as first:
            try:
                return _general(sections, dtype, options, centroid, resolution)
            except FllError as err:
                raise err from first
    return _controller(sections, dtype, centroid, resolution, options)


def _general(sections, dtype, options, centroid, resolution) -> FuzzyEngine:
    """The general engine; the controller-only options are an error."""
    bad = sorted(set(options) - {"learnable", "batch_shape", "parametrization"})
    if centroid is not None or resolution is not None:
        bad += [k for k, v in (("centroid", centroid), ("resolution", resolution)) if v is not None]
    if bad:
        raise TypeError(f"load_fll: {', '.join(bad)} only apply to engine='controller' (the general "
                        "engine takes learnable=, batch_shape=, parametrization=, and each output's "
                        "resolution from the file)")  # fmt: skip
    return engine_from_sections(sections, dtype=dtype, **options)


def _controller(sections, dtype, centroid, resolution, options) -> FuzzyController:
    """The :class:`FuzzyController` subset (module doc)."""
    if "learnable" in options:
        raise TypeError("load_fll: learnable= is for the general engine (use learn_mf= here)")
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

    inputs = [_input_variable(s) for s in ins]
    outputs, defaults, defuzz, grid_points = _output_variables(outs, dtype)
    antecedents, consequents, weights, tnorm = _rules(blocks, inputs, outputs, defuzz)

    # the controller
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
    try:
        flc = FuzzyController(
            inputs, outputs, rules, tnorm=tnorm, defuzz=defuzz, centroid=centroid,
            resolution=resolution, default=defaults, dtype=dtype, **options,
        )  # fmt: skip
    except mf.MembershipError:
        raise
    except ValueError as err:  # e.g. names that differ only in case (FLL names are case-sensitive)
        raise FllError(f"not a FuzzyController: {err}") from None
    return flc


def _input_variable(s: _Section) -> Variable:
    """An ``InputVariable`` section as a :class:`Variable`."""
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
    return _variable(s, [_term(t, None)[0] for t in s.terms], _range(s))


def _output_variables(outs: list[_Section], dtype: torch.dtype) -> tuple[list[Variable], list[float], str, list[int]]:
    """The ``OutputVariable`` sections: variables, defaults, the one defuzzifier of them all, and
    the grid points each Centroid asks for."""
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
            n = _resolution(dz_args[0], s.keys["defuzzifier"], "Centroid resolution") if dz_args else 1000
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
        _finite_in(default, dtype, s.keys.get("default", _Entry("", s.line, s.text)), "default")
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
    return outputs, defaults, modes[0], grid_points


def _rules(blocks: list[_Section], inputs: list[Variable], outputs: list[Variable], defuzz: str):
    """The enabled ``RuleBlock`` sections as rule rows: antecedent term indices ``[R][I]``
    (``ANY`` for absent inputs), consequent indices ``[R][O]``, weights ``[R]`` and the t-norm."""
    mode = "centroid" if defuzz == "centroid" else "weighted"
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
    return antecedents, consequents, weights, tnorm


