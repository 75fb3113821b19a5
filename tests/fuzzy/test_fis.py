"""MATLAB ``.fis`` import and export (fuzzyrl.fuzzy.fis).

Oracle: pyfuzzylite 8 has no FIS importer, so each ``.fis`` file under ``tests/data/fis/`` is
also written by hand in FLL here (MATLAB's parameter orders translated on paper: gaussmf
``[sigma c]`` -> Gaussian ``c sigma``, gbellmf ``[a b c]`` -> Bell ``c a b``, sigmf ``[a c]`` ->
Sigmoid ``c a``, ...) and run through pyfuzzylite; ``load_fis`` must give its outputs to 1e-9
relative (float64, same midpoint rule). Round trips must be exact (identical outputs, NaN in the
same places, and the same text on the second dump).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from fuzzyrl.fuzzy.controller import FuzzyController
from fuzzyrl.fuzzy.engine import FuzzyEngine
from fuzzyrl.fuzzy.fis import FisError, dump_fis, fis_to_fll, load_fis
from fuzzyrl.fuzzy.fll import dump_fll, load_fll

fl = pytest.importorskip("fuzzylite")
F64 = torch.float64
DATA = Path(__file__).resolve().parents[1] / "data" / "fis"

TIPPER_FLL = """\
Engine: tipper
InputVariable: service
  range: 0.0 10.0
  term: poor Gaussian 0.0 1.5
  term: good Gaussian 5.0 1.5
  term: excellent Gaussian 10.0 1.5
InputVariable: food
  range: 0.0 10.0
  term: rancid Trapezoid 0.0 0.0 1.0 3.0
  term: delicious Trapezoid 7.0 9.0 10.0 10.0
OutputVariable: tip
  range: 0.0 30.0
  aggregation: Maximum
  defuzzifier: Centroid 1000
  default: nan
  term: cheap Triangle 0.0 5.0 10.0
  term: average Triangle 10.0 15.0 20.0
  term: generous Triangle 20.0 25.0 30.0
RuleBlock: rules
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  activation: General
  rule: if service is poor or food is rancid then tip is cheap
  rule: if service is good then tip is average
  rule: if service is excellent or food is delicious then tip is generous
"""

SUGENO_FLL = """\
Engine: sugeno_linear
InputVariable: a
  range: 0.0 1.0
  term: lo Bell 0.0 0.3 2.0
  term: hi Sigmoid 0.6 12.0
  term: band SigmoidDifference 0.3 20.0 20.0 0.7
  term: bump SigmoidProduct 0.2 20.0 -20.0 0.8
  term: wide GaussianProduct 0.4 0.1 0.6 0.15
  term: pi PiShape 0.1 0.3 0.6 0.9
InputVariable: b
  range: 0.0 1.0
  term: lo ZShape 0.1 0.9
  term: hi SShape 0.1 0.9
  term: mid Triangle 0.0 0.5 1.0
OutputVariable: y
  range: -5.0 5.0
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  term: f1 Linear 1.0 -2.0 0.5
  term: f2 Linear -0.5 3.0 0.0
  term: c Constant 0.25
OutputVariable: z
  range: -5.0 5.0
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  term: g1 Linear 2.0 1.0 -1.0
  term: g2 Constant -1.5
RuleBlock: rules
  conjunction: AlgebraicProduct
  disjunction: AlgebraicSum
  implication: none
  activation: General
  rule: if a is lo and b is lo then y is f1 and z is g1
  rule: if a is hi and b is hi then y is f2 with 0.5
  rule: if a is not lo and b is mid then y is c and z is g2
  rule: if a is band or b is not hi then y is f1 and z is g2 with 0.8
  rule: if a is bump then y is f2 and z is g1
  rule: if a is wide or b is lo then y is c and z is g2
  rule: if a is pi and b is mid then y is f1 and z is g1
"""

# every MF type on a mamdani system that the FuzzyController takes (trimf/trapmf/gaussmf, AND)
SMALL_FIS = """\
[System]
Name='small'
Type='mamdani'
NumInputs=1
NumOutputs=1
NumRules=2
AndMethod='min'
OrMethod='max'
ImpMethod='min'
AggMethod='max'
DefuzzMethod='centroid'

[Input1]
Name='e'
Range=[-1 1]
NumMFs=2
MF1='neg':'trapmf',[-Inf -Inf -0.5 0.5]
MF2='pos':'trapmf',[-0.5 0.5 Inf Inf]

[Output1]
Name='u'
Range=[-1 1]
NumMFs=2
MF1='down':'trimf',[-1 -0.5 0]
MF2='up':'trimf',[0 0.5 1]

[Rules]
1, 1 (1) : 1
2, 2 (1) : 1
"""

CASES = [("tipper", TIPPER_FLL, [(0, 10), (0, 10)]), ("sugeno_linear", SUGENO_FLL, [(-0.1, 1.1), (-0.1, 1.1)])]


def _inputs(bounds, n=400, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(lo, hi, n) for lo, hi in bounds], -1)


def _pyfuzzylite(text: str, x: np.ndarray) -> np.ndarray:
    eng = fl.FllImporter().from_string(text)
    eng.input_values = x
    eng.process()
    return np.asarray(eng.output_values, dtype=np.float64).reshape(len(x), -1)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return np.array_equal(a, b, equal_nan=True)


@pytest.mark.parametrize("name,fll,bounds", CASES, ids=[c[0] for c in CASES])
def test_fis_matches_the_same_controller_in_fll_through_pyfuzzylite(name, fll, bounds):
    x = _inputs(bounds)
    model = load_fis(DATA / f"{name}.fis", dtype=F64, engine="general")
    assert isinstance(model, FuzzyEngine)
    got = model(torch.tensor(x)).numpy()
    ref = _pyfuzzylite(fll, x)
    assert np.array_equal(np.isnan(got), np.isnan(ref))
    assert np.isfinite(ref).mean() > 0.9
    ok = ~np.isnan(ref)
    np.testing.assert_allclose(got[ok], ref[ok], rtol=1e-9, atol=1e-12)


def test_tipper_hand_value():
    """service 5, food 5: rule 2 fires fully (gaussmf at its centre); rules 1 and 3 fire
    exp(-25 / (2 * 1.5^2)) = 0.00387 each on cheap (0..10) and generous (20..30), which mirror
    each other about 15, so the centroid of the symmetric midpoint grid is 15."""
    model = load_fis(DATA / "tipper.fis", dtype=F64)
    assert model(torch.tensor([[5.0, 5.0]], dtype=F64)).item() == pytest.approx(15.0, abs=1e-12)


def test_sugeno_hand_value():
    """a = 0, b = 0.5 (mid = 1, lo = hi = 0.5, a lo = 1, a not lo = 0). Only the rules on
    'b lo', 'b not hi', 'a wide or b lo', 'a bump' and 'a band' can fire; computed by hand:
    y = sum w z / sum w over those rules with z = f(a, b)."""
    a, b = 0.0, 0.5
    sig = lambda s, c, v: 1 / (1 + np.exp(-s * (v - c)))  # noqa: E731
    lo_a = 1.0
    band = abs(sig(20, 0.3, a) - sig(20, 0.7, a))
    bump = sig(20, 0.2, a) * sig(-20, 0.8, a)
    wide = np.exp(-((a - 0.4) ** 2) / (2 * 0.1**2))
    lo_b, hi_b, mid_b = 0.5, 0.5, 1.0
    pi_a = 0.0
    f1, f2, c = 1 * a - 2 * b + 0.5, -0.5 * a + 3 * b, 0.25
    w = [lo_a * lo_b, 0.5 * sig(12, 0.6, a) * hi_b, (1 - lo_a) * mid_b,
         0.8 * (band + (1 - hi_b) - band * (1 - hi_b)), bump, wide + lo_b - wide * lo_b, pi_a * mid_b]
    z = [f1, f2, c, f1, f2, c, f1]
    expect = sum(wi * zi for wi, zi in zip(w, z)) / sum(w)
    model = load_fis(DATA / "sugeno_linear.fis", dtype=F64)
    assert model(torch.tensor([[a, b]], dtype=F64))[0, 0].item() == pytest.approx(expect, rel=1e-12)


@pytest.mark.parametrize("name,fll,bounds", CASES, ids=[c[0] for c in CASES])
def test_fis_round_trip_exact(name, fll, bounds):
    x = torch.tensor(_inputs(bounds, seed=1))
    first = load_fis(DATA / f"{name}.fis", dtype=F64)
    text = dump_fis(first, name=name)
    second = load_fis(text, dtype=F64)
    assert _same(second(x).numpy(), first(x).numpy())
    assert dump_fis(second, name=name) == text
    assert load_fis(text, dtype=F64).num_rules == first.num_rules


@pytest.mark.parametrize("name,fll,bounds", CASES, ids=[c[0] for c in CASES])
def test_fll_round_trip_exact(name, fll, bounds):
    """FIS -> engine -> FLL -> engine -> FIS: same outputs, and the FIS text comes back."""
    x = torch.tensor(_inputs(bounds, seed=2))
    first = load_fis(DATA / f"{name}.fis", dtype=F64)
    second = load_fll(dump_fll(first), dtype=F64, engine="general")
    assert _same(second(x).numpy(), first(x).numpy())
    assert dump_fis(second) == dump_fis(first)
    assert dump_fll(second) == dump_fll(first)


def test_controller_where_it_fits_and_controller_export():
    """SMALL_FIS fits the FuzzyController (AND rules, trimf/trapmf, min/max/centroid): auto gives
    one, with the exact centroid; dump_fis of that controller reads back to the same outputs."""
    ctrl = load_fis(SMALL_FIS, dtype=F64)
    assert isinstance(ctrl, FuzzyController)
    general = load_fis(SMALL_FIS, dtype=F64, engine="general")
    x = torch.linspace(-1.2, 1.2, 97, dtype=F64)[:, None]
    # exact centroid vs fuzzylite's 1000-midpoint rule: within range / N
    assert (ctrl(x) - general(x)).abs().max() <= 2 / 1000
    back = load_fis(dump_fis(ctrl), dtype=F64)
    assert isinstance(back, FuzzyController)
    assert torch.equal(back(x), ctrl(x))
    # hand value: e = 0 -> both shoulders 0.5 -> two clipped triangles mirrored about 0
    assert ctrl(torch.tensor([[0.0]], dtype=F64)).item() == pytest.approx(0.0, abs=1e-12)


def test_learned_parameters_are_written():
    eng = load_fis(DATA / "sugeno_linear.fis", dtype=F64, engine="general", learnable=True)
    p = eng.params.detach().clone()
    p[0, 0, 1] += 0.125  # Bell width 0.3 -> 0.425 (assigned through the softplus transform)
    eng.params = p
    text = dump_fis(eng)
    line = next(ln for ln in text.splitlines() if ln.startswith("MF1='lo':'gbellmf'"))
    a, b, c = (float(v) for v in line.split("[")[1].rstrip("]").split())
    assert (a, b, c) == pytest.approx((0.425, 2.0, 0.0), abs=1e-12)  # through softplus and back
    x = torch.tensor(_inputs([(0, 1), (0, 1)], seed=3))
    assert _same(load_fis(text, dtype=F64)(x).numpy(), eng(x).detach().numpy())


def test_fis_to_fll_is_the_hand_written_fll():
    """The translation reads in pyfuzzylite to the same engine as the hand-written FLL."""
    for name, fll, bounds in CASES:
        x = _inputs(bounds, seed=4)
        assert _same(_pyfuzzylite(fis_to_fll(DATA / f"{name}.fis"), x), _pyfuzzylite(fll, x))


# --------------------------------------------------------------------------------------------
# Bad input: each message names the line and the keyword.
# --------------------------------------------------------------------------------------------

TIPPER = (DATA / "tipper.fis").read_text()

BAD = [
    (TIPPER.replace("'gaussmf',[1.5 0]", "'mymf',[1.5 0]"), r"line 18: MF type 'mymf' is not supported"),
    (TIPPER.replace("'trimf',[0 5 10]", "'trimf',[0 5]"), r"line 33: trimf takes 3 parameters, got 2"),
    (TIPPER.replace("AndMethod='min'", "AndMethod='myand'"), r"line 8: AndMethod 'myand' is not supported"),
    (TIPPER.replace("DefuzzMethod='centroid'", "DefuzzMethod='wtaver'"), r"line 12: 'wtaver' is a sugeno defuzzifier"),
    (TIPPER.replace("Type='mamdani'", "Type='type2'"), r"line 3: Type 'type2' is not supported"),
    (TIPPER.replace("NumRules=3", "NumRules=4"), r"line 7: NumRules=4 but \[Rules\] has 3 rule"),
    (TIPPER.replace("NumMFs=2", "NumMFs=3"), r"line 25: NumMFs=3 but \[Input2\] has MF \[1, 2\]"),
    (TIPPER.replace("1 1, 1 (1) : 2", "1 1, 1 (1) : 3"), r"line 38: the connection must be 1 \(and\) or 2 \(or\), got '3'"),
    (TIPPER.replace("1 1, 1 (1) : 2", "1 4, 1 (1) : 2"), r"line 38: input 2 has 2 MFs, the rule names 4"),
    (TIPPER.replace("1 1, 1 (1) : 2", "1 1, -1 (1) : 2"), r"line 38: a negative output index \(-1"),
    (TIPPER.replace("1 1, 1 (1) : 2", "1 1 1 (1) : 2"), r"line 38: expected a rule .* \(no ','\)"),
    (TIPPER.replace("1 1, 1 (1) : 2", "1, 1 (1) : 2"), r"line 38: the rule has 1 antecedent index\(es\), NumInputs=2"),
    (TIPPER.replace("1 1, 1 (1) : 2", "0 0, 1 (1) : 2"), r"line 38: the rule has no condition"),
    (TIPPER.replace("1 1, 1 (1) : 2", "1 1, 1 (1.5) : 2"), r"line 38: the rule weight must be one number in \[0, 1\]"),
    (TIPPER.replace("Range=[0 30]", "Range=[30 0]"), r"line 31: Range must be \[min max\] with min < max"),
    (TIPPER.replace("Range=[0 30]", "Range=[0 x]"), r"line 31: Range: 'x' is not a number"),
    (TIPPER.replace("[Input2]", "[Input3]"), r"line 22: \[Input3\] but NumInputs=2"),
    (TIPPER.replace("[Output1]", "[Output]"), r"line 29: unknown section \[Output\]"),
    (TIPPER.replace("Version=2.0", "TypeReductionMethod='karnikmendel'"), r"line 4: 'TypeReductionMethod' is not supported in \[System\]"),
    (TIPPER.replace("MF1='cheap':'trimf',[0 5 10]", "MF1='cheap':'constant',[5]"), r"line 33: 'constant' MFs are sugeno outputs only"),
    (TIPPER.replace("MF1='poor':'gaussmf',[1.5 0]", "MF1='poor' 'gaussmf' [1.5 0]"), r"line 18: expected MFk='name':'type',\[parameters\]"),
    (TIPPER.replace("Name='tipper'", "Name=tipper"), r"line 2: Name must be a quoted string"),
    (TIPPER.replace("NumInputs=2", "NumInputs=two"), r"line 5: NumInputs must be a whole number"),
    ((DATA / "sugeno_linear.fis").read_text().replace("'linear',[1 -2 0.5]", "'linear',[1 -2]"),
     r"line 38: linear takes 3 parameters, got 2"),
    ((DATA / "sugeno_linear.fis").read_text().replace("AggMethod='sum'", "AggMethod='max'"),
     r"line 12: a sugeno system aggregates with 'sum', not 'max'"),
    ((DATA / "sugeno_linear.fis").read_text().replace("'constant',[0.25]", "'trimf',[0 1 2]"),
     r"line 40: a sugeno output takes 'constant' or 'linear' MFs, not 'trimf'"),
]


@pytest.mark.parametrize("text,message", BAD, ids=[str(k) for k in range(len(BAD))])
def test_bad_fis_names_line_and_keyword(text, message):
    with pytest.raises(FisError, match=message) as info:
        load_fis(text)
    assert info.value.line is not None and info.value.keyword is not None


def test_dump_fis_refuses_what_fis_cannot_say():
    hedged = TIPPER_FLL.replace("if service is good then", "if service is very good then")
    with pytest.raises(ValueError, match=r"hedges \('very',\) have no FIS form"):
        dump_fis(load_fll(hedged, engine="general"))
    mixed = TIPPER_FLL.replace("service is poor or food is rancid", "service is poor or food is rancid and service is good")
    with pytest.raises(ValueError, match="mixes 'and' and 'or'"):
        dump_fis(load_fll(mixed, engine="general"))
    cosine = TIPPER_FLL.replace("rancid Trapezoid 0.0 0.0 1.0 3.0", "rancid Cosine 1.0 3.0")
    with pytest.raises(ValueError, match="is a Cosine, which has no FIS MF type"):
        dump_fis(load_fll(cosine, engine="general"))
    einstein = TIPPER_FLL.replace("disjunction: Maximum", "disjunction: EinsteinSum")
    with pytest.raises(ValueError, match="disjunction \\['EinsteinSum'\\] has no single FIS method"):
        dump_fis(load_fll(einstein, engine="general"))


def test_path_and_missing_file():
    assert isinstance(load_fis(str(DATA / "tipper.fis")), FuzzyEngine)
    with pytest.raises(FileNotFoundError):
        load_fis("no_such_file.fis")
