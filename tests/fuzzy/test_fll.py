"""FLL import/export (fuzzyrl.fuzzy.fll): fuzzylite's own examples, the reference controller, round
trips, and one clear error per unsupported or malformed piece of FLL.

Tolerances: weighted average / singleton COA against pyfuzzylite 1e-12 (same closed form);
centroid against pyfuzzylite's N-midpoint rule ``w / N`` (w = output range width); fuzzyrl
against the exact reference outputs 1e-9 (float64; measured ~1e-16); round trips exact.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from fuzzyrl import (
    FuzzyController,
    Variable,
    gaussian,
    left_shoulder,
    right_shoulder,
    singleton,
    trapezoid,
    triangle,
)
from fuzzyrl.fuzzy.fll import FllError, dump_fll, load_fll

fl = pytest.importorskip("fuzzylite")

F64 = torch.float64
DATA = Path(__file__).resolve().parents[1] / "data" / "fuzzy_reference_outputs.json"


def run_fuzzylite(text, x):
    engine = fl.FllImporter().from_string(text)
    engine.input_values = np.asarray(x, dtype=np.float64)
    engine.process()
    return np.asarray(engine.output_values, dtype=np.float64).reshape(len(x), -1)


def grid_inputs(flc, n=41, margin=0.0):
    """A grid over the input ranges: [n ** I, I] float64."""
    axes = []
    for v in flc.inputs:
        lo, hi = v.range
        pad = margin * (hi - lo)
        axes.append(torch.linspace(lo - pad, hi + pad, n, dtype=F64))
    return torch.cartesian_prod(*axes).reshape(-1, len(axes))


# --------------------------------------------------------------------------------------------
# fuzzylite's own examples (verbatim from pyfuzzylite 8.0.6 fuzzylite/examples/).
# --------------------------------------------------------------------------------------------

OBSTACLE_AVOIDANCE_MAMDANI = """\
Engine: ObstacleAvoidance
InputVariable: obstacle
  enabled: true
  range: 0.000 1.000
  lock-range: false
  term: left Ramp 1.000 0.000
  term: right Ramp 0.000 1.000
OutputVariable: mSteer
  enabled: true
  range: 0.000 1.000
  lock-range: false
  aggregation: Maximum
  defuzzifier: Centroid
  default: nan
  lock-previous: false
  term: left Ramp 1.000 0.000
  term: right Ramp 0.000 1.000
RuleBlock: mamdani
  enabled: true
  conjunction: none
  disjunction: none
  implication: AlgebraicProduct
  activation: General
  rule: if obstacle is left then mSteer is right
  rule: if obstacle is right then mSteer is left
"""

OBSTACLE_AVOIDANCE_TSK = """\
Engine: ObstacleAvoidance
InputVariable: obstacle
  enabled: true
  range: 0.000 1.000
  lock-range: false
  term: left Ramp 1.000 0.000
  term: right Ramp 0.000 1.000
OutputVariable: tsSteer
  enabled: true
  range: 0.000 1.000
  lock-range: false
  aggregation: Maximum
  defuzzifier: WeightedAverage
  default: nan
  lock-previous: false
  term: left Constant 0.333
  term: right Constant 0.666
RuleBlock: takagiSugeno
  enabled: true
  conjunction: none
  disjunction: none
  implication: none
  activation: General
  rule: if obstacle is left then tsSteer is right
  rule: if obstacle is right then tsSteer is left
"""

SIMPLE_DIMMER = """\
Engine: SimpleDimmer
InputVariable: Ambient
  enabled: true
  range: 0.000 1.000
  lock-range: false
  term: DARK Triangle 0.000 0.250 0.500
  term: MEDIUM Triangle 0.250 0.500 0.750
  term: BRIGHT Triangle 0.500 0.750 1.000
OutputVariable: Power
  enabled: true
  range: 0.000 1.000
  lock-range: false
  aggregation: Maximum
  defuzzifier: Centroid
  default: nan
  lock-previous: false
  term: LOW Triangle 0.000 0.250 0.500
  term: MEDIUM Triangle 0.250 0.500 0.750
  term: HIGH Triangle 0.500 0.750 1.000
RuleBlock:
  enabled: true
  conjunction: none
  disjunction: none
  implication: Minimum
  activation: General
  rule: if Ambient is DARK then Power is HIGH
  rule: if Ambient is MEDIUM then Power is MEDIUM
  rule: if Ambient is BRIGHT then Power is LOW
"""

SIMPLE_DIMMER_TSK = """\
Engine: SimpleDimmer
InputVariable: Ambient
  enabled: true
  range: 0.000 1.000
  lock-range: false
  term: DARK Triangle 0.000 0.250 0.500
  term: MEDIUM Triangle 0.250 0.500 0.750
  term: BRIGHT Triangle 0.500 0.750 1.000
OutputVariable: Power
  enabled: true
  range: 0.000 1.000
  lock-range: false
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  lock-previous: false
  term: LOW Constant 0.250
  term: MEDIUM Constant 0.500
  term: HIGH Constant 0.750
RuleBlock:
  enabled: true
  conjunction: none
  disjunction: none
  implication: none
  activation: General
  rule: if Ambient is DARK then Power is HIGH
  rule: if Ambient is MEDIUM then Power is MEDIUM
  rule: if Ambient is BRIGHT then Power is LOW
"""

SHOWER = """\
Engine: shower
InputVariable: temp
  enabled: true
  range: -20.000 20.000
  lock-range: false
  term: cold Trapezoid -30.000 -30.000 -15.000 0.000
  term: good Triangle -10.000 0.000 10.000
  term: hot Trapezoid 0.000 15.000 30.000 30.000
InputVariable: flow
  enabled: true
  range: -1.000 1.000
  lock-range: false
  term: soft Trapezoid -3.000 -3.000 -0.800 0.000
  term: good Triangle -0.400 0.000 0.400
  term: hard Trapezoid 0.000 0.800 3.000 3.000
OutputVariable: cold
  enabled: true
  range: -1.000 1.000
  lock-range: false
  aggregation: Maximum
  defuzzifier: Centroid
  default: nan
  lock-previous: false
  term: closeFast Triangle -1.000 -0.600 -0.300
  term: closeSlow Triangle -0.600 -0.300 0.000
  term: steady Triangle -0.300 0.000 0.300
  term: openSlow Triangle 0.000 0.300 0.600
  term: openFast Triangle 0.300 0.600 1.000
OutputVariable: hot
  enabled: true
  range: -1.000 1.000
  lock-range: false
  aggregation: Maximum
  defuzzifier: Centroid
  default: nan
  lock-previous: false
  term: closeFast Triangle -1.000 -0.600 -0.300
  term: closeSlow Triangle -0.600 -0.300 0.000
  term: steady Triangle -0.300 0.000 0.300
  term: openSlow Triangle 0.000 0.300 0.600
  term: openFast Triangle 0.300 0.600 1.000
RuleBlock:
  enabled: true
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  activation: General
  rule: if temp is cold and flow is soft then cold is openSlow and hot is openFast
  rule: if temp is cold and flow is good then cold is closeSlow and hot is openSlow
  rule: if temp is cold and flow is hard then cold is closeFast and hot is closeSlow
  rule: if temp is good and flow is soft then cold is openSlow and hot is openSlow
  rule: if temp is good and flow is good then cold is steady and hot is steady
  rule: if temp is good and flow is hard then cold is closeSlow and hot is closeSlow
  rule: if temp is hot and flow is soft then cold is openFast and hot is openSlow
  rule: if temp is hot and flow is good then cold is openSlow and hot is closeSlow
  rule: if temp is hot and flow is hard then cold is closeSlow and hot is closeFast
"""

TANKSG = """\
Engine: tanksg
InputVariable: level
  enabled: true
  range: -1.000 1.000
  lock-range: false
  term: high Gaussian -1.000 0.300
  term: okay Gaussian 0.004 0.300
  term: low Gaussian 1.000 0.300
InputVariable: rate
  enabled: true
  range: -0.100 0.100
  lock-range: false
  term: negative Gaussian -0.100 0.030
  term: none Gaussian 0.000 0.030
  term: positive Gaussian 0.100 0.030
OutputVariable: valve
  enabled: true
  range: -1.000 1.000
  lock-range: false
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  lock-previous: false
  term: close_fast Constant -0.900
  term: close_slow Constant -0.500
  term: no_change Constant 0.000
  term: open_slow Constant 0.300
  term: open_fast Constant 0.900
RuleBlock:
  enabled: true
  conjunction: AlgebraicProduct
  disjunction: none
  implication: none
  activation: General
  rule: if level is okay then valve is no_change
  rule: if level is low then valve is open_fast
  rule: if level is high then valve is close_fast
  rule: if level is okay and rate is positive then valve is close_slow
  rule: if level is okay and rate is negative then valve is open_slow
"""

EXAMPLES = {
    "mamdani/obstacle_avoidance.fll": OBSTACLE_AVOIDANCE_MAMDANI,
    "takagi_sugeno/obstacle_avoidance.fll": OBSTACLE_AVOIDANCE_TSK,
    "mamdani/simple_dimmer.fll": SIMPLE_DIMMER,
    "takagi_sugeno/simple_dimmer.fll": SIMPLE_DIMMER_TSK,
    "mamdani/matlab/shower.fll": SHOWER,
    "takagi_sugeno/matlab/tanksg.fll": TANKSG,
}
FITTING = {k: v for k, v in EXAMPLES.items() if k != "mamdani/obstacle_avoidance.fll"}


@pytest.mark.parametrize("path", sorted(EXAMPLES))
def test_examples_are_fuzzylites_own(path):
    """The strings above are the files pyfuzzylite ships (checked when the package has them)."""
    shipped = Path(fl.__file__).parent / "examples" / path
    if not shipped.exists():
        pytest.skip("this pyfuzzylite has no bundled examples")
    assert shipped.read_text() == EXAMPLES[path]


@pytest.mark.parametrize("path", sorted(FITTING))
def test_examples_match_pyfuzzylite(path):
    """Each fitting example gives pyfuzzylite's outputs on a grid over (and 10 % past) the ranges."""
    text = FITTING[path]
    flc = load_fll(text, dtype=F64)
    x = grid_inputs(flc, n=101 if flc.num_inputs == 1 else 15, margin=0.1)
    res = flc.infer(x)
    got = res.output.numpy()
    assert res.fired.double().mean() > 0.8
    if flc.defuzz == "centroid":  # the file's Centroid (N = 1000), and a finer one
        width = np.array([v.range[1] - v.range[0] for v in flc.outputs])
        for n in (1000, 20_000):
            ref = run_fuzzylite(
                text.replace("defuzzifier: Centroid", f"defuzzifier: Centroid {n}"), x
            )
            ref = np.where(np.isnan(ref), 0.0, ref)  # nothing fired: default nan -> fuzzyrl's 0
            assert (np.abs(got - ref).max(0) <= width / n).all(), (n, np.abs(got - ref).max(0))
    else:
        ref = np.where(np.isnan(ref := run_fuzzylite(text, x)), 0.0, ref)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


def test_example_modes():
    assert load_fll(OBSTACLE_AVOIDANCE_TSK).defuzz == "singleton_coa"  # WeightedAverage + Maximum
    assert load_fll(SIMPLE_DIMMER_TSK).defuzz == "weighted_average"  # WeightedAverage + none
    assert load_fll(SIMPLE_DIMMER).defuzz == "centroid"
    tank = load_fll(TANKSG)
    assert (tank.tnorm, tank.num_inputs, tank.num_rules) == ("product", 2, 5)
    assert tank.antecedents[0].tolist() == [1, -1]  # 'rate' left out: any
    shower = load_fll(SHOWER)
    assert (shower.tnorm, shower.num_outputs, shower.num_rules) == ("min", 2, 9)


def test_obstacle_avoidance_mamdani():
    """The classic Mamdani example scales by AlgebraicProduct (not in the subset): a clear error;
    with implication Minimum (max-min) it fits and matches pyfuzzylite."""
    with pytest.raises(FllError, match="AlgebraicProduct") as err:
        load_fll(OBSTACLE_AVOIDANCE_MAMDANI, engine="controller")
    assert err.value.line == 22 and err.value.keyword == "AlgebraicProduct"
    text = OBSTACLE_AVOIDANCE_MAMDANI.replace(
        "implication: AlgebraicProduct", "implication: Minimum"
    )
    flc = load_fll(text, dtype=F64)
    x = torch.linspace(-0.1, 1.1, 121, dtype=F64).unsqueeze(-1)
    ref = run_fuzzylite(text.replace("Centroid", "Centroid 100000"), x)
    np.testing.assert_allclose(flc(x).numpy(), ref, rtol=0, atol=1e-5)
    # hand value: obstacle 0.25 -> left 0.75 (steer right: the rising ramp u clipped at 0.75),
    # right 0.25 (steer left: 1 - u clipped at 0.25). Envelope max(min(.75, u), min(.25, 1 - u)):
    # 0.25 on [0, .25], u on [.25, .75], 0.75 on [.75, 1]. Area 1/16 + 1/4 + 3/16 = 1/2;
    # moment 1/128 + 13/96 + 21/128 = 59/192; centroid 59/96.
    y = flc(torch.tensor([[0.25]], dtype=F64)).item()
    assert abs(y - 59 / 96) < 1e-15


# --------------------------------------------------------------------------------------------
# The reference controller (tests/data/fuzzy_reference_outputs.json) as FLL.
# --------------------------------------------------------------------------------------------

VARIANTS = {  # variant -> (output terms, defuzzifier, aggregation, conjunction, implication)
    "mamdani_centroid": ("Triangle", "Centroid", "Maximum", "Minimum", "Minimum"),
    "ts0_prod": ("Constant", "WeightedAverage", "none", "AlgebraicProduct", "none"),
    "ts0_min": ("Constant", "WeightedAverage", "none", "Minimum", "none"),
    "singleton_coa": ("Constant", "WeightedAverage", "Maximum", "Minimum", "none"),
}


def reference_fll(d, variant, resolution=None):
    terms, defuzz, agg, conj, imp = VARIANTS[variant]
    lines = ["Engine: reference"]
    for v in d["inputs"]:
        lines += [f"InputVariable: {v['name']}", f"  range: {v['range'][0]!r} {v['range'][1]!r}"]
        lines += [
            f"  term: {t['name']} Triangle {' '.join(map(repr, t['triangle_abc']))}"
            for t in v["terms"]
        ]
    out = d["output"]
    dz = defuzz + (f" {resolution}" if resolution else "")
    lines += [f"OutputVariable: {out['name']}", f"  range: {out['range'][0]!r} {out['range'][1]!r}",
              f"  aggregation: {agg}", f"  defuzzifier: {dz}", "  default: nan"]  # fmt: skip
    for t in out["terms"]:
        if terms == "Triangle":
            lines.append(f"  term: {t['name']} Triangle {' '.join(map(repr, t['triangle_abc']))}")
        else:
            lines.append(f"  term: {t['name']} Constant {d['singleton_consequents'][t['name']]!r}")
    lines += [
        "RuleBlock: rules",
        f"  conjunction: {conj}",
        f"  implication: {imp}",
        "  activation: General",
    ]
    for r in d["rules"]:
        conds = " and ".join(f"{k} is {v}" for k, v in r["if"].items())
        concl = " and ".join(f"{k} is {v}" for k, v in r["then"].items())
        lines.append(f"  rule: if {conds} then {concl}")
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def reference():
    return json.loads(DATA.read_text())


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_reference_outputs(reference, variant):
    """load_fll of the reference controller gives its exact outputs to 1e-9 (float64)."""
    d = reference
    text = reference_fll(d, variant)
    flc = load_fll(text, dtype=F64)
    assert flc.num_rules == 25
    pts = torch.tensor(d["points"] + d["extra_points"], dtype=F64)
    exact = np.array(d["exact"][variant])
    rnd = torch.tensor(d["random_check"]["inputs"], dtype=F64)
    exact_rnd = np.array(d["random_check"]["exact"][variant])
    np.testing.assert_allclose(flc(pts)[:, 0].numpy(), exact, rtol=0, atol=1e-9)
    np.testing.assert_allclose(flc(rnd)[:, 0].numpy(), exact_rnd, rtol=0, atol=1e-9)
    # pyfuzzylite on the same text: the same closed form, or the centroid to w / N
    if variant == "mamdani_centroid":
        n = 10_000
        ref = run_fuzzylite(reference_fll(d, variant, resolution=n), rnd.numpy())[:, 0]
        assert np.abs(ref - exact_rnd).max() <= 2.0 / n
    else:
        ref = run_fuzzylite(text, rnd.numpy())[:, 0]
        np.testing.assert_allclose(ref, exact_rnd, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------------------------
# Round trips: dump -> load -> same outputs (and the same text again).
# --------------------------------------------------------------------------------------------


def _vars_mamdani():
    d1 = Variable("d1", [left_shoulder("near", 0.2, 0.5), triangle("mid", 0.2, 0.5, 0.8),
                         right_shoulder("far", 0.5, 0.8)], (0.0, 1.0))  # fmt: skip
    d2 = Variable("d2", [trapezoid("low", -1.0, -1.0, -0.2, 0.3), gaussian("high", 0.6, 0.25),
                         left_shoulder("step", -0.1, -0.1)], (-1.0, 1.0))  # fmt: skip
    u = Variable("u", [left_shoulder("VL", -0.8, -0.4), triangle("L", -0.8, -0.3, 0.1),
                       trapezoid("M", -0.2, 0.0, 0.1, 0.4), right_shoulder("H", 0.3, 0.9)], (-1.0, 1.0))  # fmt: skip
    v = Variable(
        "v", [triangle("lo", -2.0, -1.0, 0.5), right_shoulder("hi", 0.2, 0.2)], (-2.0, 2.0)
    )
    return d1, d2, u, v


RULES_MAMDANI = """\
IF d1 IS near AND d2 IS low THEN u IS VL AND v IS lo
IF d1 IS near AND d2 IS high THEN u IS L AND v IS hi WITH 0.3
IF d1 IS mid THEN u IS M AND v IS lo
IF d1 IS far AND d2 IS step THEN u IS H AND v IS hi WITH 0.75
IF d2 IS high THEN u IS H AND v IS lo WITH 0.1
"""


def _controllers():
    d1, d2, u, v = _vars_mamdani()
    yield "centroid-min", FuzzyController([d1, d2], [u, v], RULES_MAMDANI, tnorm="min", defuzz="centroid",
                                          default=[0.5, -0.25], dtype=F64)  # fmt: skip
    yield "centroid-product", FuzzyController([d1, d2], [u, v], RULES_MAMDANI, tnorm="product",
                                              defuzz="centroid", dtype=F64)  # fmt: skip
    yield (
        "weighted-named",
        FuzzyController([d1, d2], [u, v], RULES_MAMDANI, tnorm="product", dtype=F64),
    )
    yield "singleton-coa", FuzzyController([d1, d2], [u, v], RULES_MAMDANI, tnorm="min",
                                           defuzz="singleton_coa", default=0.125, dtype=F64)  # fmt: skip
    numeric = "IF d1 IS near THEN u IS 0.25\nIF d1 IS far AND d2 IS low THEN u IS -0.75 WITH 0.5\n"
    numeric += "IF d2 IS high THEN u IS 0.25\n"
    yield "tsk-numeric", FuzzyController([d1, d2], [Variable("u")], numeric, dtype=F64)
    learned = FuzzyController([d1, d2], [u, v], RULES_MAMDANI, learn_consequents=True, dtype=F64)
    with torch.no_grad():
        learned.consequent_values.add_(torch.linspace(-0.3, 0.3, 10, dtype=F64).reshape(5, 2))
    yield "learned-consequents", learned
    g_out = Variable("g", [gaussian("a", -0.5, 0.3), gaussian("b", 0.4, 0.2)], (-1.0, 1.0))
    yield "gaussian-grid", FuzzyController([d1, d2], [g_out], "IF d1 IS near THEN g IS a\nIF d1 IS far THEN g IS b\n",
                                           defuzz="centroid", centroid="grid", resolution=501, dtype=F64)  # fmt: skip


@pytest.mark.parametrize("case", [name for name, _ in _controllers()])
def test_round_trip(case):
    flc = dict(_controllers())[case].requires_grad_(False)
    x = grid_inputs(flc, n=23, margin=0.1)
    text = dump_fll(flc)
    again = load_fll(text, dtype=F64)
    assert torch.equal(again(x), flc(x)), text
    assert again.defuzz == flc.defuzz and again.tnorm == flc.tnorm
    assert dump_fll(again) == text
    # what fuzzylite makes of the exported text
    ref = run_fuzzylite(text, x.numpy())
    if flc.defuzz == "centroid":
        width = np.array([v.range[1] - v.range[0] for v in flc.outputs])
        n = 1000 if flc.centroid == "exact" else flc.resolution - 1
        assert (np.abs(ref - flc(x).numpy()).max(0) <= width / n).all()
    else:
        np.testing.assert_allclose(flc(x).numpy(), ref, rtol=0, atol=1e-12)


def test_round_trip_population_member():
    """dump_fll(member=k) writes population member k (its own sets and consequents)."""
    d1, d2, u, v = _vars_mamdani()
    pop = FuzzyController([d1, d2], [u, v], RULES_MAMDANI, tnorm="min", defuzz="centroid",
                          batch_shape=(2, 3), dtype=F64)  # fmt: skip
    with torch.no_grad():
        params = pop.input_sets.params.clone()
        params[1, 2, 0, 0, 3] += 0.2  # member 5: wider "near"
        pop.input_sets.set_params(params)
        pop.consequents[1, 2, 0, 0] = 3  # member 5: rule 0 concludes u IS H
    x = grid_inputs(pop, n=15)
    ys = pop(x.expand(2, 3, -1, -1))
    for member, (i, j) in ((0, (0, 0)), (5, (1, 2))):
        one = load_fll(dump_fll(pop, member), dtype=F64)
        assert torch.equal(one(x), ys[i, j])
    assert not torch.equal(ys[0, 0], ys[1, 2])
    with pytest.raises(ValueError, match="member 6"):
        dump_fll(pop, 6)


def test_round_trip_float32_and_rule_with_no_condition():
    d1, _, u, _ = _vars_mamdani()
    flc = FuzzyController(
        [d1], [u], "IF d1 IS mid THEN u IS M\nIF d1 IS far THEN u IS H\n", defuzz="centroid"
    )
    with torch.no_grad():
        flc.antecedents[1, 0] = -1  # rule 1 holds everywhere: written as 'd1 is any'
    text = dump_fll(flc)
    assert "rule: if d1 is any then u is H" in text
    x = torch.linspace(-0.2, 1.2, 57).unsqueeze(-1)
    again = load_fll(text)
    assert again.antecedents[1].tolist() == [-1]
    assert torch.equal(again(x), flc(x))
    ref = run_fuzzylite(text, x.double().numpy())
    assert np.abs(ref - flc(x).double().numpy()).max() <= 2.0 / 1000 + 1e-6  # float32


def test_dump_text():
    """The exported text for a small controller, line by line."""
    a = Variable("a", [triangle("lo", 0, 0, 1), right_shoulder("hi", 0.5, 1)], (0, 1))
    y = Variable("y", [singleton("off", 0), singleton("on", 1)])
    flc = FuzzyController(
        [a], [y], "IF a IS lo THEN y IS off\nIF a IS hi THEN y IS on WITH 0.5\n", dtype=F64
    )
    assert dump_fll(flc, name="tiny") == (
        "Engine: tiny\n"
        "InputVariable: a\n  enabled: true\n  range: 0.0 1.0\n  lock-range: false\n"
        "  term: lo Triangle 0.0 0.0 1.0\n  term: hi Ramp 0.5 1.0\n"
        "OutputVariable: y\n  enabled: true\n  range: 0.0 1.0\n  lock-range: false\n"
        "  aggregation: none\n  defuzzifier: WeightedAverage\n  default: 0.0\n  lock-previous: false\n"
        "  term: off Constant 0.0\n  term: on Constant 1.0\n"
        "RuleBlock: rules\n  enabled: true\n  conjunction: AlgebraicProduct\n  disjunction: none\n"
        "  implication: none\n  activation: General\n"
        "  rule: if a is lo then y is off\n  rule: if a is hi then y is on with 0.5\n"
    )


def test_dump_bad_names():
    a = Variable("a-1", [triangle("lo", 0, 0, 1)], (0, 1))
    flc = FuzzyController([a], [Variable("y")], "IF a-1 IS lo THEN y IS 1\n")
    with pytest.raises(ValueError, match="'a-1' is not a valid FLL identifier"):
        dump_fll(flc)
    b = Variable("b", [triangle("very", 0, 0, 1)], (0, 1))
    with pytest.raises(ValueError, match="'very'"):
        dump_fll(FuzzyController([b], [Variable("y")], "IF b IS very THEN y IS 1\n"))


# --------------------------------------------------------------------------------------------
# Import semantics: defaults, shoulders from infinite feet, tolerated keys, sources, options.
# --------------------------------------------------------------------------------------------

BASE = """\
Engine: base
InputVariable: a
  enabled: true
  range: 0.0 1.0
  lock-range: false
  term: lo Triangle 0.0 0.0 0.6
  term: hi Triangle 0.4 1.0 1.0
InputVariable: b
  enabled: true
  range: 0.0 1.0
  lock-range: false
  term: lo Ramp 0.5 0.0
  term: hi Ramp 0.5 1.0
OutputVariable: y
  enabled: true
  range: -1.0 1.0
  lock-range: false
  aggregation: Maximum
  defuzzifier: Centroid
  default: nan
  lock-previous: false
  term: neg Triangle -1.0 -0.5 0.0
  term: pos Triangle 0.0 0.5 1.0
RuleBlock: rb
  enabled: true
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  activation: General
  rule: if a is lo and b is lo then y is neg
  rule: if a is hi and b is hi then y is pos
"""


def test_default_nan_is_zero():
    """Where no rule fires fuzzylite says NaN (default: nan); fuzzyrl says 0 and reports it."""
    flc = load_fll(BASE, dtype=F64)
    x = torch.tensor([[0.1, 0.9], [0.1, 0.1]], dtype=F64)  # (lo, hi): nothing fires
    res = flc.infer(x)
    assert res.fired.tolist() == [False, True]
    assert res.output[0, 0].item() == 0.0
    ref = run_fuzzylite(BASE, x.numpy())
    assert math.isnan(ref[0, 0]) and abs(ref[1, 0] - res.output[1, 0].item()) < 2e-3
    text = BASE.replace("default: nan", "default: 0.7")
    assert load_fll(text)(x.float())[0, 0].item() == pytest.approx(0.7)
    assert run_fuzzylite(text, x.numpy())[0, 0] == pytest.approx(0.7)


def test_infinite_feet_are_shoulders():
    text = BASE.replace("term: lo Triangle 0.0 0.0 0.6", "term: lo Trapezoid -inf -inf 0.2 0.6")
    text = text.replace("term: hi Triangle 0.4 1.0 1.0", "term: hi Triangle 0.4 0.8 inf")
    flc = load_fll(text, dtype=F64)
    kinds = [t.kind for t in flc.inputs[0].terms]
    assert [t.params for t in flc.inputs[0].terms] == [(0.2, 0.2, 0.2, 0.6), (0.4, 0.8, 0.8, 0.8)]
    assert kinds == [2, 3]  # LEFT_SHOULDER, RIGHT_SHOULDER
    x = grid_inputs(flc, 21, margin=0.2)
    ref = run_fuzzylite(text.replace("Centroid", "Centroid 20000"), x.numpy())
    fired = flc.infer(x).fired.numpy()
    np.testing.assert_allclose(flc(x).numpy()[fired], ref[fired], rtol=0, atol=2.0 / 20000)


def test_tolerated_keys_and_blocks():
    """lock-range on a centroid output, disjunction, descriptions, comments, a disabled block and
    a second block are accepted and change nothing fuzzylite computes."""
    text = BASE.replace("  lock-range: false\n  aggregation", "  lock-range: true\n  aggregation")
    text = text.replace("Engine: base", "Engine: base\n  description: a test # comment")
    text = text.replace("  disjunction: Maximum", "  disjunction: AlgebraicSum")
    text += (
        "RuleBlock: off\n  enabled: false\n  conjunction: AlgebraicProduct\n  implication: AlgebraicProduct\n"
        "  rule: if a is lo then y is pos\n"
        "RuleBlock: more\n  conjunction: Minimum\n  implication: Minimum\n  activation: General\n"
        "  rule: if a is hi and b is lo then y is neg with 0.5\n"
    )
    flc = load_fll(text, dtype=F64)
    assert flc.num_rules == 3 and flc.rule_weights.tolist() == [1.0, 1.0, 0.5]
    x = grid_inputs(flc, 21)
    ref = run_fuzzylite(text.replace("Centroid", "Centroid 20000"), x.numpy())
    fired = flc.infer(x).fired.numpy()
    np.testing.assert_allclose(flc(x).numpy()[fired], ref[fired], rtol=0, atol=2.0 / 20000)


def test_rule_weights_exact_in_float64():
    flc = load_fll(BASE.replace("then y is pos", "then y is pos with 0.3"), dtype=F64)
    assert flc.rule_weights[1].item() == 0.3


def test_sources_and_options(tmp_path):
    path = tmp_path / "base.fll"
    path.write_text(BASE)
    x = torch.tensor([[0.3, 0.2]])
    want = load_fll(BASE)(x)
    assert torch.equal(load_fll(path)(x), want)
    assert torch.equal(load_fll(str(path))(x), want)
    pop = load_fll(BASE, batch_shape=(4,), learn_mf=True)
    assert pop(x.expand(4, 1, 2)).shape == (4, 1, 1)
    with pytest.raises(FileNotFoundError, match="no such file"):
        load_fll(str(tmp_path / "missing.fll"))
    with pytest.raises(TypeError, match="'tnorm' comes from the FLL file"):
        load_fll(BASE, tnorm="product")


# --------------------------------------------------------------------------------------------
# Everything outside the subset: a clear error naming the keyword and the line.
# --------------------------------------------------------------------------------------------

R0 = "  rule: if a is lo and b is lo then y is neg"
POS = "  term: pos Triangle 0.0 0.5 1.0"
DEFUZZ = "  defuzzifier: Centroid"
Z_TSK = (
    "OutputVariable: z\n  range: 0.0 1.0\n  defuzzifier: WeightedAverage\n  term: k Constant 1.0"
)
Z_MAMDANI = "OutputVariable: z\n  range: 0.0 1.0\n  aggregation: Maximum\n  defuzzifier: Centroid\n  term: k Triangle 0 0.5 1"
TSK = [
    ("  aggregation: Maximum", "  aggregation: none"),
    (DEFUZZ, "  defuzzifier: WeightedAverage"),
]

# (id, [(old, new), ...], keyword, the line the error points at (its text after the edit))
BAD = [
    ("Bell", [(POS, "  term: pos Bell 0.5 0.25 2.0")], "Bell", "  term: pos Bell"),
    ("Sigmoid", [("  term: hi Ramp 0.5 1.0", "  term: hi Sigmoid 0.5 10.0")], "Sigmoid", "  term: hi Sigmoid"),
    ("Discrete", [(POS, "  term: pos Discrete 0 0 0.5 1 1 0")], "Discrete", "  term: pos Discrete"),
    ("Linear", [(POS, "  term: pos Linear 1 0")], "Linear", "  term: pos Linear"),
    ("height", [(POS, POS + " 0.5")], "0.5", POS),
    ("or", [(R0, R0.replace(" and ", " or "))], "or", "  rule: if a is lo or"),
    ("very", [(R0, R0.replace("a is lo", "a is very lo"))], "very", "  rule: if a is very"),
    ("somewhat", [(R0, R0.replace("b is lo", "b is somewhat lo"))], "somewhat", "  rule: if a is lo and b is somewhat"),
    ("not", [(R0, R0.replace("b is lo", "b is not lo"))], "not", "  rule: if a is lo and b is not"),
    ("any-in-conclusion", [(R0, R0.replace("y is neg", "y is any"))], "any", "  rule: if a is lo and b is lo then y is any"),
    ("parentheses", [(R0, "  rule: if (a is lo and b is lo) then y is neg")], "(", "  rule: if (a"),
    ("Bisector", [(DEFUZZ, "  defuzzifier: Bisector")], "Bisector", "  defuzzifier: Bisector"),
    ("MeanOfMaximum", [(DEFUZZ, "  defuzzifier: MeanOfMaximum")], "MeanOfMaximum", "  defuzzifier: Mean"),
    ("WeightedSum", [(DEFUZZ, "  defuzzifier: WeightedSum")], "WeightedSum", "  defuzzifier: WeightedSum"),
    ("Tsukamoto", [(DEFUZZ, "  defuzzifier: WeightedAverage Tsukamoto")], "Tsukamoto", "  defuzzifier: WeightedAverage T"),
    ("implication", [("  implication: Minimum", "  implication: AlgebraicProduct")], "AlgebraicProduct", "  implication: A"),
    ("aggregation", [("  aggregation: Maximum", "  aggregation: AlgebraicSum")], "AlgebraicSum", "  aggregation: A"),
    ("activation", [("  activation: General", "  activation: Highest 2")], "Highest 2", "  activation: Highest"),
    ("conjunction", [("  conjunction: Minimum", "  conjunction: EinsteinProduct")], "EinsteinProduct", "  conjunction: E"),
    ("conjunction-none", [("  conjunction: Minimum", "  conjunction: none")], "conjunction", "  conjunction: none"),
    ("disjunction", [("  disjunction: Maximum", "  disjunction: Foo")], "Foo", "  disjunction: Foo"),
    ("lock-previous", [("  lock-previous: false", "  lock-previous: true")], "lock-previous", "  lock-previous: true"),
    ("input-lock-range", [("  range: 0.0 1.0\n  lock-range: false", "  range: 0.0 1.0\n  lock-range: true")],
     "lock-range", "  lock-range: true"),
    ("disabled-input", [("InputVariable: b\n  enabled: true", "InputVariable: b\n  enabled: false")], "enabled",
     "  enabled: false"),
    ("unknown-key", [("  lock-previous: false", "  lock-valid: false")], "lock-valid", "  lock-valid"),
    ("unknown-input", [(R0, R0.replace("b is lo", "c is lo"))], "c", R0.replace("b is lo", "c is lo")),
    ("unknown-term", [(R0, R0.replace("a is lo", "a is mid"))], "mid", "  rule: if a is mid"),
    ("weight>1", [(R0, R0 + " with 1.5")], "1.5", R0 + " with"),
    ("no-then", [(R0, R0.replace(" then", ""))], None, "  rule: if a is lo and b is lo y"),
    ("chained", [(R0, "  rule: if y is pos then y is neg")], "y", "  rule: if y is pos"),
    ("twice", [(R0, R0.replace("b is lo", "a is hi"))], "a", "  rule: if a is lo and a is hi"),
    ("Constant-in-Centroid", [(POS, "  term: pos Constant 0.5")], "Constant", "  term: pos Constant"),
    ("Triangle-in-WeightedAverage", TSK, "Triangle", "  term: neg Triangle"),
    ("Constant-input", [("  term: hi Ramp 0.5 1.0", "  term: hi Constant 1.0")], "Constant", "  term: hi Constant"),
    ("Ramp-flat", [("  term: hi Ramp 0.5 1.0", "  term: hi Ramp 0.5 0.5")], "Ramp", "  term: hi Ramp 0.5 0.5"),
    ("Triangle-unordered", [(POS, "  term: pos Triangle 1.0 0.5 0.0")], "Triangle", "  term: pos Triangle 1.0"),
    ("Gaussian-sd", [(POS, "  term: pos Gaussian 0.5 0.0")], "Gaussian", "  term: pos Gaussian"),
    ("mixed-outputs", [(POS, POS + "\n" + Z_TSK)], "WeightedAverage", "  defuzzifier: WeightedAverage"),
    ("not-every-output", [(POS, POS + "\n" + Z_MAMDANI)], "z", R0),
    ("tsk-lock-range", TSK[:1] + [(DEFUZZ, "  defuzzifier: WeightedAverage"),
                                  ("  term: neg Triangle -1.0 -0.5 0.0\n" + POS, "  term: neg Constant -2.0\n  term: pos Constant 0.5"),
                                  ("  lock-range: false\n  aggregation", "  lock-range: true\n  aggregation")],
     "lock-range", "  lock-range: true\n  aggregation"),
    ("no-key-value", [(POS, "  term pos Triangle 0 0.5 1")], None, "  term pos"),
    ("range", [("  range: -1.0 1.0", "  range: 1.0 -1.0")], "range", "  range: 1.0 -1.0"),
]  # fmt: skip


@pytest.mark.parametrize("edits,keyword,where", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_unsupported_is_a_clear_error(edits, keyword, where):
    text = BASE
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    line = text[: text.index(where)].count("\n") + 1
    with pytest.raises(FllError) as err:
        load_fll(text, engine="controller")
    msg = str(err.value)
    assert err.value.line == line, msg
    assert msg.startswith(f"FLL line {line}: "), msg
    if keyword is not None:
        assert err.value.keyword == keyword, msg
        assert f"'{keyword}'" in msg or keyword in msg, msg


def test_error_count():
    assert len(BAD) >= 30


def test_utf8_byte_order_mark_is_accepted(tmp_path):
    """Issue 16: a BOM gave a confusing error; FLL and FIS files with one now load (and equal the plain file)."""
    from fuzzyrl.fuzzy.fis import fis_to_fll, load_fis

    fis = (Path(__file__).parents[1] / "data" / "fis" / "tipper.fis").read_bytes()
    (tmp_path / "bom.fis").write_bytes(b"\xef\xbb\xbf" + fis)
    (tmp_path / "plain.fis").write_bytes(fis)
    x = torch.tensor([[3.0, 8.0], [9.0, 2.0]])
    assert torch.equal(load_fis(tmp_path / "bom.fis")(x), load_fis(tmp_path / "plain.fis")(x))
    fll = fis_to_fll(tmp_path / "plain.fis")
    (tmp_path / "bom.fll").write_bytes(b"\xef\xbb\xbf" + fll.encode())
    assert torch.equal(load_fll(tmp_path / "bom.fll")(x), load_fll(fll)(x))
    assert torch.equal(load_fll("\ufeff" + fll)(x), load_fll(fll)(x))
