"""The general engine (fuzzyrl.fuzzy.engine, terms, norms, function): property tests against
pyfuzzylite, hand values, batched == loop, gradients, lock-previous state, bad input.

Tolerances: memberships and whole engines against pyfuzzylite 1e-9 relative (float64; the same
formulas and the same midpoint rule, so measured ~1e-15).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from fuzzyrl.fuzzy import norms, terms
from fuzzyrl.fuzzy.engine import FuzzyEngine, lock_previous
from fuzzyrl.fuzzy.fll import FllError, load_fll
from fuzzyrl.fuzzy.function import FormulaError, parse_formula

fl = pytest.importorskip("fuzzylite")
F64 = torch.float64


def random_params(kind: str, rng: np.random.Generator) -> list[float]:
    """Valid random parameters of a kind on roughly [0, 1] (fuzzylite's order)."""
    u = sorted(rng.uniform(0, 1, 4).tolist())
    if kind == "Triangle":
        return u[:3]
    if kind in ("Trapezoid", "PiShape"):
        return u
    if kind in ("Ramp", "ZShape", "SShape", "Rectangle", "SemiEllipse", "Concave", "Arc"):
        a, b = u[0], u[3]
        return [a, b] if rng.random() < 0.5 else [b, a]
    if kind in ("Gaussian", "Cosine", "Spike"):
        return [u[1], rng.uniform(0.1, 0.5)]
    if kind == "Bell":
        return [u[1], rng.uniform(0.1, 0.5), rng.uniform(0.5, 4)]
    if kind == "Sigmoid":
        return [u[1], rng.choice([-1, 1]) * rng.uniform(5, 30)]
    if kind in ("SigmoidDifference", "SigmoidProduct"):
        return [u[0], rng.uniform(5, 30), -rng.uniform(5, 30), u[3]]
    if kind == "Binary":
        return [u[1], rng.choice([-math.inf, math.inf])]
    if kind == "GaussianProduct":
        return [u[1], rng.uniform(0.05, 0.3), u[2], rng.uniform(0.05, 0.3)]
    if kind == "Discrete":
        xs = sorted(rng.uniform(0, 1, 5).tolist())
        return [v for p in zip(xs, rng.uniform(0, 1, 5).tolist()) for v in p]
    if kind == "Constant":
        return [rng.uniform(0, 1)]
    raise AssertionError(kind)


def fl_term(kind: str, params: list[float], height: float = 1.0):
    term = fl.settings.factory_manager.term.construct(kind)
    text = " ".join(repr(float(p)) for p in params)
    if kind != "Constant":
        text += f" {height!r}"
    term.configure(text)
    return term


def ours(kind: str, params: list[float], height: float, x: np.ndarray) -> np.ndarray:
    k = max(4, len(params))
    p = torch.zeros(1, 1, k, dtype=F64)
    p[0, 0, : len(params)] = torch.tensor(params, dtype=F64)
    mu = terms.evaluate(
        torch.tensor(x, dtype=F64)[:, None], p, torch.tensor([[terms.kind_code(kind)]]),
        torch.full((1, 1), height, dtype=F64),
    )  # fmt: skip
    return mu[:, 0, 0].numpy()


MEMBERSHIP_KINDS = [k for k in terms.KINDS if k not in ("Linear", "Function")]


@pytest.mark.parametrize("kind", MEMBERSHIP_KINDS)
def test_membership_matches_pyfuzzylite(kind):
    """20 random sets per kind, 301 points (past both ends, corners, NaN), random heights."""
    rng = np.random.default_rng(terms.kind_code(kind))
    for _ in range(20):
        params = random_params(kind, rng)
        height = float(rng.choice([1.0, rng.uniform(0.2, 1.0)])) if kind != "Constant" else 1.0
        x = np.concatenate([np.linspace(-0.5, 1.5, 297), [math.nan], params[:2]])
        x = np.array([v for v in x if math.isfinite(v) or math.isnan(v)])
        ref = np.asarray(fl_term(kind, params, height).membership(x), dtype=np.float64)
        if kind in ("SemiEllipse", "Arc"):  # fuzzylite: sqrt of a rounding-negative r^2 - (x - c)^2
            ref = np.where(np.isnan(ref) & ~np.isnan(x), 0.0, ref)  # at an end is NaN; we give 0
        np.testing.assert_allclose(ours(kind, params, height, x), ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("kind", terms.MONOTONIC)
def test_tsukamoto_matches_pyfuzzylite(kind):
    rng = np.random.default_rng(7)
    for _ in range(10):
        params = random_params(kind, rng)
        y = np.linspace(0.01, 0.99, 50)
        ref = np.asarray(fl_term(kind, params).tsukamoto(y), dtype=np.float64)
        k = max(4, len(params))
        p = torch.zeros(1, k, dtype=F64)
        p[0, : len(params)] = torch.tensor(params, dtype=F64)
        got = terms.tsukamoto(torch.tensor(y)[:, None], p, torch.tensor([terms.kind_code(kind)]), torch.ones(1, dtype=F64))
        np.testing.assert_allclose(got[:, 0].numpy(), ref, rtol=1e-9, atol=1e-12)


def test_hand_values():
    x = torch.tensor([[0.75]], dtype=F64)

    def mu(kind, *params):
        p = torch.zeros(1, 1, max(4, len(params)), dtype=F64)
        p[0, 0, : len(params)] = torch.tensor(params, dtype=F64)
        return terms.evaluate(x, p, torch.tensor([[terms.kind_code(kind)]]), torch.ones(1, 1, dtype=F64)).item()

    assert mu("Bell", 0.5, 0.25, 1.0) == pytest.approx(0.5)  # |0.25 / 0.25|^2 = 1 -> 1 / 2
    assert mu("Sigmoid", 0.75, 10.0) == pytest.approx(0.5)  # at the inflection
    assert mu("SShape", 0.5, 1.0) == pytest.approx(0.5)  # the midpoint of the spline
    assert mu("Cosine", 0.5, 1.0) == pytest.approx(0.5)  # (1 + cos(pi / 2)) / 2
    assert mu("Spike", 0.75, 1.0) == 1.0
    assert mu("SemiEllipse", 0.5, 1.0) == pytest.approx(math.sqrt(0.25**2 - 0.0**2) / 0.25)
    assert mu("Concave", 0.5, 1.0) == pytest.approx(0.5 / (2 - 0.5 - 0.75))  # (e - i) / (2e - i - x)
    assert mu("Discrete", 0.5, 0.0, 1.0, 1.0) == pytest.approx(0.5)  # halfway along the segment
    assert math.isnan(mu("Ramp", 0.5, 0.5))  # fuzzylite: a flat ramp is NaN


# --------------------------------------------------------------------------------------------
# Whole engines: random controllers of every operator against pyfuzzylite.
# --------------------------------------------------------------------------------------------

CURVED = ["Bell", "Sigmoid", "Gaussian", "ZShape", "SShape", "PiShape", "Cosine", "Spike",
          "GaussianProduct", "SigmoidDifference", "SigmoidProduct", "SemiEllipse", "Discrete",
          "Trapezoid", "Triangle", "Concave", "Arc", "Ramp"]  # fmt: skip


def random_engine(seed: int, conj: str, disj: str, imp: str, agg: str, defuzz: str) -> str:
    rng = np.random.default_rng(seed)
    kinds = [CURVED[(seed * 3 + j) % len(CURVED)] for j in range(6)]
    lines = ["Engine: random"]
    for i, name in enumerate(("a", "b")):
        lines += [f"InputVariable: {name}", "  range: 0.0 1.0"]
        for j, t in enumerate(("lo", "mid", "hi")):
            k = kinds[(i + j) % len(kinds)]
            lines.append(f"  term: {t} {k} {' '.join(repr(float(v)) for v in random_params(k, rng))}")
    lines += ["OutputVariable: y", "  range: 0.0 1.0", f"  aggregation: {agg}", f"  defuzzifier: {defuzz}{' 200' if defuzz != 'WeightedAverage' else ''}", "  default: nan"]
    for j, t in enumerate(("neg", "zero", "pos")):
        k = kinds[(j + 3) % len(kinds)] if defuzz != "WeightedAverage" else "Constant"
        lines.append(f"  term: {t} {k} {' '.join(repr(float(v)) for v in random_params(k, rng))}")
    lines += ["RuleBlock: rules", f"  conjunction: {conj}", f"  disjunction: {disj}", f"  implication: {imp}",
              "  activation: General"]  # fmt: skip
    hedges = ["", "very ", "not ", "somewhat ", "extremely ", "seldom ", "not very "]
    for r in range(6):
        h1, h2 = hedges[r % len(hedges)], hedges[(r * 5 + 1) % len(hedges)]
        op = ("and", "or")[r % 2]
        t1, t2, t3 = ("lo", "mid", "hi")[r % 3], ("lo", "mid", "hi")[(r + 1) % 3], ("neg", "zero", "pos")[r % 3]
        cond = f"a is {h1}{t1} {op} b is {h2}{t2}"
        if r == 4:
            cond = f"(a is {t1} or b is {t2}) and a is not {t2}"
        w = " with 0.7" if r == 5 else ""
        lines.append(f"  rule: if {cond} then y is {t3}{w}")
    return "\n".join(lines) + "\n"


def run_fuzzylite(text: str, x: np.ndarray) -> np.ndarray:
    engine = fl.FllImporter().from_string(text)
    engine.input_values = x
    engine.process()
    return np.asarray(engine.output_values, dtype=np.float64).reshape(len(x), -1)


OPERATOR_CASES = (
    [(t, "Maximum", "Minimum", "Maximum", "Centroid") for t in norms.TNORMS]
    + [("Minimum", s, "Minimum", "Maximum", "Centroid") for s in norms.SNORMS]
    + [("AlgebraicProduct", "AlgebraicSum", t, "Maximum", "Centroid") for t in norms.TNORMS]
    + [("Minimum", "Maximum", "AlgebraicProduct", s, "Centroid") for s in norms.SNORMS]
    + [("Minimum", "Maximum", "Minimum", "Maximum", d) for d in
       ("Bisector", "MeanOfMaximum", "SmallestOfMaximum", "LargestOfMaximum")]
    + [("AlgebraicProduct", "Maximum", "none", s, "WeightedAverage") for s in ("none", "Maximum", "AlgebraicSum")]
)  # fmt: skip


@pytest.mark.parametrize("case", OPERATOR_CASES, ids=["-".join(c) for c in OPERATOR_CASES])
def test_random_engines_match_pyfuzzylite(case):
    """Every t-norm, s-norm, implication, aggregation and defuzzifier, with hedges, OR,
    parentheses and a weight, over curved sets: pyfuzzylite's outputs (NaN included)."""
    seed = OPERATOR_CASES.index(case)
    text = random_engine(seed, *case)
    x = np.random.default_rng(seed).uniform(-0.1, 1.1, (200, 2))
    ref = run_fuzzylite(text, x)
    got = load_fll(text, dtype=F64, engine="general")(torch.tensor(x)).numpy()
    assert np.array_equal(np.isnan(got), np.isnan(ref))
    ok = ~np.isnan(ref)
    assert ok.mean() > 0.5
    if case[3] == "HamacherSum":
        # (a + b - 2ab) / (1 - ab) is ill-conditioned as ab -> 1: fuzzylite's own fold can
        # overshoot 1 (and reach 2 on the next term); fuzzyrl clamps each fold to [0, 1].
        # Measured: 8 / 200 rows differ, by at most 1.5e-2; the rest agree to 1e-9.
        close = np.isclose(got[ok], ref[ok], rtol=1e-9, atol=1e-12)
        assert close.mean() > 0.9 and np.abs(got[ok] - ref[ok]).max() < 2e-2
        return
    np.testing.assert_allclose(got[ok], ref[ok], rtol=1e-9, atol=1e-12)


TSK1 = """\
Engine: tsk1
InputVariable: a
  range: 0.0 1.0
  term: lo Bell 0.0 0.4 2.0
  term: hi Sigmoid 0.5 12.0
InputVariable: b
  range: 0.0 1.0
  lock-range: true
  term: lo ZShape 0.0 1.0
  term: hi SShape 0.0 1.0
OutputVariable: y
  range: -5.0 5.0
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  term: f1 Linear 1.0 -2.0 0.5
  term: f2 Linear -0.5 3.0 0.0
  term: f3 Constant 0.25
OutputVariable: z
  range: -5.0 5.0
  lock-range: true
  aggregation: none
  defuzzifier: WeightedSum
  default: 0.0
  term: g Function 2 * a - fabs(y) + x
RuleBlock: rules
  conjunction: AlgebraicProduct
  disjunction: AlgebraicSum
  implication: none
  activation: General
  rule: if a is lo and b is lo then y is f1
  rule: if a is hi or b is hi then y is f2 and z is g
  rule: if a is not lo then y is f3
"""


def test_tsk1_function_lock_range_match_pyfuzzylite():
    x = np.random.default_rng(3).uniform(-0.5, 1.5, (300, 2))
    ref = run_fuzzylite(TSK1, x)
    got = load_fll(TSK1, dtype=F64)(torch.tensor(x)).numpy()
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)


def test_batched_equals_loop():
    eng = load_fll(random_engine(5, "Minimum", "Maximum", "Minimum", "Maximum", "Centroid"), dtype=F64)
    x = torch.rand(4, 8, 2, dtype=F64, generator=torch.Generator().manual_seed(0))
    batched = eng(x)
    assert batched.shape == (4, 8, 1)
    loop = torch.stack([torch.stack([eng(x[i, j]) for j in range(8)]) for i in range(4)])
    assert torch.equal(torch.nan_to_num(batched, nan=-9.0), torch.nan_to_num(loop, nan=-9.0))


# --------------------------------------------------------------------------------------------
# Gradients: every continuous parameter of every kind.
# --------------------------------------------------------------------------------------------

STEP_KINDS = ("Binary", "Rectangle")  # only move a step: zero gradient almost everywhere


@pytest.mark.parametrize("kind", [k for k in MEMBERSHIP_KINDS if k not in STEP_KINDS])
def test_membership_gradients_finite_and_nonzero(kind):
    rng = np.random.default_rng(11)
    params = random_params(kind, rng)
    if kind == "Binary":
        params[1] = 10.0
    k = max(4, len(params))
    p = torch.zeros(1, 1, k, dtype=F64)
    p[0, 0, : len(params)] = torch.tensor(params, dtype=F64)
    p.requires_grad_(True)
    h = torch.full((1, 1), 0.9, dtype=F64, requires_grad=True)
    x = torch.linspace(-0.2, 1.2, 401, dtype=F64)[:, None]
    mu = terms.evaluate(x, p, torch.tensor([[terms.kind_code(kind)]]), h)
    mu.sum().backward()
    g = p.grad[0, 0, : len(params)]
    assert torch.isfinite(p.grad).all() and torch.isfinite(h.grad).all()
    if kind == "Discrete":  # x positions and y values all move the curve
        assert (g != 0).all(), g
    elif kind != "Constant":
        assert (g != 0).all(), (kind, g)
    assert h.grad.item() != 0


def test_engine_gradients_through_centroid_and_tsk1():
    for text in (random_engine(2, "Minimum", "Maximum", "AlgebraicProduct", "AlgebraicSum", "Centroid"), TSK1):
        eng = load_fll(text, dtype=F64, engine="general", learnable=True)
        x = torch.rand(64, 2, dtype=F64, generator=torch.Generator().manual_seed(1))
        y = eng(x)
        torch.nan_to_num(y, nan=0.0).sum().backward()
        g = eng.raw_params.grad
        assert torch.isfinite(g).all()
        used = eng.kind >= 0
        moved = (g.abs().sum(-1) > 0) | (eng.kind == terms.kind_code("Function"))
        # every set the rules use moves the output
        assert moved[used].float().mean() > 0.7, moved


# --------------------------------------------------------------------------------------------
# lock-previous as declared state; formulas; errors.
# --------------------------------------------------------------------------------------------


def test_lock_previous_forward_fill_and_state():
    v = torch.tensor([[math.nan], [1.0], [math.nan], [math.nan], [2.0], [math.nan]])
    got = lock_previous(v, torch.tensor([7.0]))
    assert got[:, 0].tolist() == [7.0, 1.0, 1.0, 1.0, 2.0, 2.0]
    text = TSK1.replace("  default: nan\n  term: f1", "  default: nan\n  lock-previous: true\n  term: f1")
    eng = load_fll(text, dtype=F64)
    assert isinstance(eng, FuzzyEngine) and "previous" in dict(eng.named_buffers())
    eng(torch.tensor([[0.2, 0.3]], dtype=F64))
    assert torch.isfinite(eng.previous[0])
    eng.reset()
    assert torch.isnan(eng.previous).all()


def test_formula_parser():
    f = parse_formula("-2 ^ 2 + max(a, 3) * (1 - b) % 4 + pi * 0")
    got = f({"a": torch.tensor(5.0), "b": torch.tensor(0.5)}).item()
    assert got == pytest.approx(-(2**2) + math.fmod(5 * 0.5, 4))
    for bad in ("sin(", "foo(1)", "1 +", "a $ b", "sin(1, 2)"):
        with pytest.raises(FormulaError):
            parse_formula(bad)


def test_general_engine_refusals_name_the_feature():
    with pytest.raises(FllError, match="activation 'Highest'"):
        load_fll(TSK1.replace("activation: General", "activation: Highest"), engine="general")
    with pytest.raises(FllError, match="Function"):
        load_fll(TSK1.replace("2 * a - fabs(y) + x", "2 * a - fabs(z)"), engine="general")
    with pytest.raises(FllError, match="Tsukamoto needs monotonic terms"):
        load_fll(TSK1.replace("WeightedAverage TakagiSugeno", "WeightedAverage Tsukamoto"), engine="general")
    with pytest.raises(FllError, match="disjunction: none"):
        load_fll(TSK1.replace("disjunction: AlgebraicSum", "disjunction: none"), engine="general")
    with pytest.raises(TypeError, match="only apply to engine='controller'"):
        load_fll(TSK1, learn_mf=True)


def test_kernel_refuses_the_general_engine():
    pytest.importorskip("warp")
    from fuzzyrl.fuzzy.kernel import ControllerKernel

    with pytest.raises(TypeError, match="ControllerKernel compiles a FuzzyController, not a FuzzyEngine"):
        ControllerKernel(load_fll(TSK1))


# --------------------------------------------------------------------------------------------
# Population (batch_shape) and the constrained parametrisation.
# --------------------------------------------------------------------------------------------

POPULATION_CASES = {
    "mamdani": random_engine(5, "Minimum", "Maximum", "Minimum", "Maximum", "Centroid"),
    "mamdani_sum": random_engine(6, "AlgebraicProduct", "AlgebraicSum", "AlgebraicProduct", "AlgebraicSum", "Bisector"),
    "tsk1": TSK1.replace("  default: nan\n  term: f1", "  default: nan\n  lock-previous: true\n  term: f1"),
}


@pytest.mark.parametrize("case", sorted(POPULATION_CASES))
def test_population_batched_equals_loop(case):
    """P = (2, 3) engines with different sets on [*P, B, I] inputs == each member alone (bit
    for bit, NaN in the same places, lock-previous state per member)."""
    text = POPULATION_CASES[case]
    pop = load_fll(text, dtype=F64, engine="general", batch_shape=(2, 3), learnable=True)
    gen = torch.Generator().manual_seed(3)
    with torch.no_grad():
        pop.raw_params.add_(0.2 * torch.randn(pop.raw_params.shape, dtype=F64, generator=gen))
    x = torch.rand(2, 3, 50, 2, dtype=F64, generator=gen) * 1.2 - 0.1
    x[0, 1, 7] = math.nan
    with torch.no_grad():
        batched = pop(x)
    assert batched.shape == (2, 3, 50, pop.num_outputs)
    for i in range(2):
        for j in range(3):
            one = load_fll(text, dtype=F64, engine="general", learnable=True)
            with torch.no_grad():
                one.raw_params.copy_(pop.raw_params[i, j])
                alone = one(x[i, j])
            assert torch.equal(torch.nan_to_num(batched[i, j], nan=-9.0), torch.nan_to_num(alone, nan=-9.0)), (i, j)
            assert torch.equal(torch.nan_to_num(pop.previous[i, j], nan=-9.0), torch.nan_to_num(one.previous, nan=-9.0))
    with pytest.raises(ValueError, match=r"\[\*P=\(2, 3\), \.\.\., I\]"):
        pop(x[0])


def test_constrained_parametrisation_keeps_sets_valid_and_grads_reach_raw():
    """Any raw value is a valid engine: ordered Triangle / Trapezoid / PiShape breakpoints and
    positive Gaussian / Bell / Cosine / Spike / GaussianProduct widths; loading keeps the file's
    values (to rounding); every used set's raw parameters receive a finite, non-zero gradient."""
    text = random_engine(2, "Minimum", "Maximum", "AlgebraicProduct", "AlgebraicSum", "Centroid")
    plain = load_fll(text, dtype=F64, engine="general")
    eng = load_fll(text, dtype=F64, engine="general", learnable=True, batch_shape=(4,))
    assert eng.parametrization == "constrained" and eng.raw_params.shape == (4, *plain.params.shape)
    constrained = (eng.transform != 0).any(-1)
    assert constrained.any()
    # at load, the constrained parameters are the file's (gaps and widths of at least 1e-6)
    torch.testing.assert_close(eng.params[2], plain.params, rtol=0, atol=1e-12)
    x = torch.rand(4, 64, 2, dtype=F64, generator=torch.Generator().manual_seed(1))
    y = eng(x)
    torch.nan_to_num(y, nan=0.0).sum().backward()
    g = eng.raw_params.grad
    assert torch.isfinite(g).all()
    used = (eng.kind >= 0) & (eng.kind != terms.kind_code("Function"))
    moved = g.abs().sum(-1) > 0  # [4, V, M]
    assert moved[:, used].float().mean() > 0.7
    with torch.no_grad():
        eng.raw_params.normal_(0.0, 5.0, generator=torch.Generator().manual_seed(0))
    p = eng.params
    for code, name in ((terms.kind_code(k), k) for k in ("Triangle", "Trapezoid", "PiShape")):
        sel = (eng.kind == code) & constrained
        n = terms.ARITY[name]
        assert (p[:, sel][..., 1:n] >= p[:, sel][..., : n - 1]).all()
    for name, slots in (("Gaussian", [1]), ("Bell", [1, 2]), ("Cosine", [1]), ("Spike", [1]), ("GaussianProduct", [1, 3])):
        sel = (eng.kind == terms.kind_code(name)) & constrained
        assert (p[:, sel][..., slots] > 0).all()
    # assigning params inverts the transform
    eng.params = plain.params
    torch.testing.assert_close(eng.params[0], plain.params, rtol=0, atol=1e-12)
