"""Parity of fuzzyrl with pyfuzzylite and scikit-fuzzy on random controllers.

Each random controller has 2-3 inputs with 2-5 sets (triangles, trapezoids, shoulders,
gaussians), 1-2 outputs, 3-25 rules (random subsets of the full grid, some inputs "any", some
rule weights < 1) and is evaluated on random inputs, all in float64. fuzzyrl's controller is
built directly from :class:`Variable`/:class:`RuleBase`; the peer gets the same controller as
FLL text (pyfuzzylite) or as ``skfuzzy.control`` objects (scikit-fuzzy).

Tolerances, and why (``w`` = output range width, ``N`` = the peer's resolution):

=====================================  ===========================  ==============================
variant / peer                         tolerance                    reason
=====================================  ===========================  ==============================
TSK-0 weighted average, pyfuzzylite    1e-12 abs                    same closed form, rounding only
singleton COA (Constant terms,         1e-12 abs                    same closed form
``aggregation: Maximum``), pyfuzzylite
Mamdani centroid, pyfuzzylite          ``w / N`` abs, N = 1000      midpoint rule on N cells: O(1/N)
                                                                    with vertical edges, O(1/N^2)
                                                                    for continuous envelopes
Mamdani centroid, scikit-fuzzy         ``10 h^2`` abs, h = w/(n-1)  sampled universe with clip
control, n = 1001 universe points      (O(h^2))                     levels inserted; only kinks
                                                                    where two clipped sets cross
                                                                    inside a cell are missed
Mamdani centroid, scikit-fuzzy         ``1e-12 w`` (envelope        exact: every kink of the
``defuzz`` on the envelope's own       height >= 1e-4)              envelope is a sample point, so
breakpoints                                                         skfuzzy's piecewise-linear
                                                                    centroid is the true one
the same centroid in exact rational    ``1e-14 w``, all heights     exact arithmetic: rounding only
arithmetic
gaussian output sets, grid centroid    ``w / N`` abs                two quadratures (N + 1 point
vs pyfuzzylite Centroid N                                           trapezoid vs N midpoints)
=====================================  ===========================  ==============================

Where no rule fires, fuzzylite returns its ``default`` (NaN for ``default: nan``) and fuzzyrl
returns its default; the FLL importer maps ``nan`` to 0, which the tests use.
"""

from __future__ import annotations

import itertools
import math
import warnings
from fractions import Fraction

import numpy as np
import pytest
import torch

fl = pytest.importorskip("fuzzylite")
skfuzzy = pytest.importorskip("skfuzzy")
from skfuzzy import control as skctrl  # noqa: E402

from fuzzyrl import FuzzyController, RuleBase, Variable  # noqa: E402
from fuzzyrl.fuzzy import membership as mf  # noqa: E402
from fuzzyrl.fuzzy.fll import dump_fll, load_fll  # noqa: E402

F64 = torch.float64
INPUT_KINDS = ("triangle", "trapezoid", "left", "right", "gaussian")
OUTPUT_KINDS = ("triangle", "trapezoid", "left", "right")


# --------------------------------------------------------------------------------------------
# Random controllers: a plain-Python spec, turned into fuzzyrl objects, FLL text, skfuzzy.
# --------------------------------------------------------------------------------------------


def _snap(v, lo, h):
    return v if h is None else lo + round((v - lo) / h) * h


def _random_set(rng, lo, hi, centre, kinds, h=None):
    """(kind, params) of one set near ``centre`` on [lo, hi]; corners on the grid of step h."""
    width = hi - lo
    spread = width * rng.uniform(0.15, 0.5)
    kind = kinds[rng.integers(len(kinds))]
    u = lambda: rng.uniform(0.3, 1.0)  # noqa: E731
    if kind == "gaussian":
        return kind, (centre, spread * u() / 2)
    if kind == "triangle":
        p = [centre - spread * u(), centre, centre + spread * u()]
    elif kind == "trapezoid":
        b, c = centre - 0.2 * spread * u(), centre + 0.2 * spread * u()
        p = [b - spread * u(), b, c, c + spread * u()]
    elif kind == "left":  # 1 up to c, 0 from d
        p = [centre, centre + spread * u()]
    else:  # right: 0 up to a, 1 from b
        p = [centre - spread * u(), centre]
    p = [_snap(v, lo, h) for v in p]
    step = h if h is not None else 1e-3 * width
    for k in range(1, len(p)):  # keep corners strictly increasing after snapping
        if p[k] <= p[k - 1]:
            p[k] = p[k - 1] + step
    return kind, tuple(float(v) for v in p)


def _term(name, kind, p):
    return {
        "triangle": mf.triangle,
        "trapezoid": mf.trapezoid,
        "left": mf.left_shoulder,
        "right": mf.right_shoulder,
        "gaussian": mf.gaussian,
        "constant": mf.singleton,
    }[kind](name, *p)


def random_spec(rng, mode, *, input_kinds=INPUT_KINDS, output_kinds=OUTPUT_KINDS, grid=None):
    """A random controller. ``mode``: "weighted" (Constant outputs) or "centroid".

    ``grid``: (input points, output points) to put every corner on those universe grids.
    """
    n_in = int(rng.integers(2, 4))
    n_out = int(rng.integers(1, 3))
    inputs, outputs = [], []
    for i in range(n_in):
        lo = float(np.round(rng.uniform(-5, 0), 3))
        hi = float(np.round(lo + rng.uniform(1, 10), 3))
        m = int(rng.integers(2, 6))
        h = None if grid is None else (hi - lo) / (grid[0] - 1)
        centres = np.sort(rng.uniform(lo, hi, m))
        sets = [_random_set(rng, lo, hi, c, input_kinds, h) for c in centres]
        inputs.append((f"x{i}", (lo, hi), [(f"A{k}", *s) for k, s in enumerate(sets)]))
    for o in range(n_out):
        lo = float(np.round(rng.uniform(-3, 0), 3))
        hi = float(np.round(lo + rng.uniform(1, 6), 3))
        k_sets = int(rng.integers(2, 6))
        if mode == "weighted":
            sets = [("constant", (float(v),)) for v in rng.uniform(lo, hi, k_sets)]
        else:
            h = None if grid is None else (hi - lo) / (grid[1] - 1)
            centres = np.sort(rng.uniform(lo, hi, k_sets))
            sets = [_random_set(rng, lo, hi, c, output_kinds, h) for c in centres]
        outputs.append((f"y{o}", (lo, hi), [(f"B{k}", *s) for k, s in enumerate(sets)]))
    combos = list(itertools.product(*(range(len(v[2])) for v in inputs)))
    n_rules = int(rng.integers(3, min(25, len(combos)) + 1))
    rules = []
    for idx in rng.choice(len(combos), n_rules, replace=False):
        ante = [j if rng.random() > 0.15 else -1 for j in combos[idx]]
        if all(j == -1 for j in ante):
            ante[0] = combos[idx][0]
        cons = [int(rng.integers(len(v[2]))) for v in outputs]
        weight = 1.0 if rng.random() < 0.7 else float(rng.uniform(0.2, 1.0))
        rules.append((ante, cons, weight))
    return {
        "inputs": inputs,
        "outputs": outputs,
        "rules": rules,
        "tnorm": ("min", "product")[int(rng.integers(2))],
        "mode": mode,
    }


def to_fuzzyrl(spec, defuzz, **kw) -> FuzzyController:
    variables = lambda vs: [Variable(n, [_term(*t) for t in ts], r) for n, r, ts in vs]  # noqa: E731
    rb = RuleBase(
        torch.tensor([r[0] for r in spec["rules"]]),
        consequents=torch.tensor([r[1] for r in spec["rules"]]),
        weights=torch.tensor([r[2] for r in spec["rules"]], dtype=F64),
    )
    flc = FuzzyController(
        variables(spec["inputs"]), variables(spec["outputs"]), rb, tnorm=spec["tnorm"],
        defuzz=defuzz, dtype=F64, **kw,
    )  # fmt: skip
    return flc


def _fll_term(name, kind, p):
    r = repr
    if kind == "triangle":
        return f"{name} Triangle {r(p[0])} {r(p[1])} {r(p[2])}"
    if kind == "trapezoid":
        return f"{name} Trapezoid {' '.join(map(r, p))}"
    if kind == "left":
        return f"{name} Ramp {r(p[1])} {r(p[0])}"
    if kind == "right":
        return f"{name} Ramp {r(p[0])} {r(p[1])}"
    if kind == "gaussian":
        return f"{name} Gaussian {r(p[0])} {r(p[1])}"
    return f"{name} Constant {r(p[0])}"


def to_fll(spec, *, defuzzifier, aggregation, implication, default="nan") -> str:
    """FLL text for pyfuzzylite, written independently of fuzzyrl.fuzzy.fll.dump_fll."""
    out = ["Engine: random"]
    for name, (lo, hi), terms in spec["inputs"]:
        out += [
            f"InputVariable: {name}",
            "  enabled: true",
            f"  range: {lo!r} {hi!r}",
            "  lock-range: false",
        ]
        out += [f"  term: {_fll_term(*t)}" for t in terms]
    for name, (lo, hi), terms in spec["outputs"]:
        out += [
            f"OutputVariable: {name}", "  enabled: true", f"  range: {lo!r} {hi!r}", "  lock-range: false",
            f"  aggregation: {aggregation}", f"  defuzzifier: {defuzzifier}", f"  default: {default}",
            "  lock-previous: false",
        ]  # fmt: skip
        out += [f"  term: {_fll_term(*t)}" for t in terms]
    conj = {"min": "Minimum", "product": "AlgebraicProduct"}[spec["tnorm"]]
    out += ["RuleBlock: rb", "  enabled: true", f"  conjunction: {conj}", "  disjunction: Maximum",
            f"  implication: {implication}", "  activation: General"]  # fmt: skip
    ins, outs = spec["inputs"], spec["outputs"]
    for ante, cons, w in spec["rules"]:
        conds = " and ".join(
            f"{ins[i][0]} is {ins[i][2][j][0]}" for i, j in enumerate(ante) if j >= 0
        )
        concl = " and ".join(f"{outs[o][0]} is {outs[o][2][k][0]}" for o, k in enumerate(cons))
        out.append(f"  rule: if {conds} then {concl}" + ("" if w == 1.0 else f" with {w!r}"))
    return "\n".join(out) + "\n"


def random_inputs(rng, spec, n, margin=0.1):
    lo = np.array([v[1][0] for v in spec["inputs"]])
    hi = np.array([v[1][1] for v in spec["inputs"]])
    pad = margin * (hi - lo)
    return rng.uniform(lo - pad, hi + pad, (n, len(lo)))


def run_fuzzylite(text, x):
    engine = fl.FllImporter().from_string(text)
    engine.input_values = x
    engine.process()
    return np.asarray(engine.output_values, dtype=np.float64).reshape(len(x), -1)


def _no_fire_as_zero(ref):
    return np.where(np.isnan(ref), 0.0, ref)


# --------------------------------------------------------------------------------------------
# pyfuzzylite.
# --------------------------------------------------------------------------------------------

N_WEIGHTED, N_COA, N_CENTROID, N_GAUSS_OUT, N_SKFUZZY, N_EXACT = 50, 50, 50, 20, 24, 40


def _check(name, got, ref, tol):
    err = float(np.max(np.abs(got - ref))) if got.size else 0.0
    assert err <= tol, f"{name}: max error {err:.3g} > {tol:.3g}"


@pytest.mark.parametrize("aggregation", ["none", "Maximum"])
def test_weighted_vs_pyfuzzylite(aggregation):
    """TSK-0 (aggregation none -> weighted_average) and singleton COA (Maximum) to 1e-12."""
    rng = np.random.default_rng(20240 + len(aggregation))
    defuzz = "weighted_average" if aggregation == "none" else "singleton_coa"
    n = N_WEIGHTED if aggregation == "none" else N_COA
    fired_total = 0
    for _ in range(n):
        spec = random_spec(rng, "weighted")
        x = random_inputs(rng, spec, 64)
        default = ("nan", "0.25")[int(rng.integers(2))]
        text = to_fll(spec, defuzzifier="WeightedAverage", aggregation=aggregation,
                      implication="none", default=default)  # fmt: skip
        ref = run_fuzzylite(text, x)
        flc = to_fuzzyrl(spec, defuzz, default=0.0 if default == "nan" else 0.25)
        res = flc.infer(torch.tensor(x))
        fired_total += int(res.fired.sum())
        unfired = ~res.fired.numpy()
        if default == "nan":  # fuzzylite says "no output" exactly where fuzzyrl reports no rule fired
            assert np.array_equal(np.isnan(ref).any(1), unfired)
        else:  # both give the default there
            assert np.array_equal(np.isnan(ref).any(1), np.zeros_like(unfired)) and np.all(ref[unfired] == 0.25)
        _check(f"pyfuzzylite {defuzz}", res.output.numpy(), _no_fire_as_zero(ref), 1e-12)
        # the same text through fuzzyrl's own FLL importer gives the same controller
        loaded = load_fll(text, dtype=F64)
        assert loaded.defuzz == defuzz and loaded.tnorm == spec["tnorm"]
        _check("load_fll vs direct", loaded(torch.tensor(x)).numpy(), res.output.numpy(), 1e-15)
    assert fired_total > 0.8 * n * 64  # the comparison is mostly over fired inputs


@pytest.mark.parametrize("resolution", [1000, 10000])
def test_centroid_vs_pyfuzzylite(resolution):
    """Mamdani max-min centroid: fuzzyrl exact vs fuzzylite's N-midpoint rule, |err| <= w / N."""
    rng = np.random.default_rng(7)
    for _ in range(N_CENTROID):
        spec = random_spec(rng, "centroid")
        x = random_inputs(rng, spec, 48)
        text = to_fll(
            spec, defuzzifier=f"Centroid {resolution}", aggregation="Maximum", implication="Minimum"
        )
        ref = _no_fire_as_zero(run_fuzzylite(text, x))
        flc = to_fuzzyrl(spec, "centroid")
        got = flc(torch.tensor(x)).numpy()
        width = np.array([v[1][1] - v[1][0] for v in spec["outputs"]])
        err = np.abs(got - ref).max(0)
        assert (err <= width / resolution).all(), (err, width / resolution)
        loaded = load_fll(text, dtype=F64)
        _check("load_fll vs direct", loaded(torch.tensor(x)).numpy(), got, 1e-15)


def test_gaussian_output_grid_vs_pyfuzzylite():
    """Gaussian output sets (grid centroid, N + 1 points) vs fuzzylite Centroid N, |err| <= w / N."""
    rng = np.random.default_rng(11)
    n = 1000
    for _ in range(N_GAUSS_OUT):
        spec = random_spec(rng, "centroid", output_kinds=("gaussian", "triangle"))
        x = random_inputs(rng, spec, 32)
        text = to_fll(
            spec, defuzzifier=f"Centroid {n}", aggregation="Maximum", implication="Minimum"
        )
        ref = _no_fire_as_zero(run_fuzzylite(text, x))
        loaded = load_fll(text, dtype=F64)
        has_gauss = any(t[1] == "gaussian" for v in spec["outputs"] for t in v[2])
        assert loaded.centroid == ("grid" if has_gauss else "exact")
        got = loaded(torch.tensor(x)).numpy()
        width = np.array([v[1][1] - v[1][0] for v in spec["outputs"]])
        err = np.abs(got - ref).max(0)
        assert (err <= width / n).all()


def test_random_round_trip_and_export_to_pyfuzzylite():
    """dump_fll of random controllers: reload gives identical outputs; pyfuzzylite agrees."""
    rng = np.random.default_rng(5)
    for k in range(30):
        mode = ("weighted", "centroid")[k % 2]
        spec = random_spec(rng, mode)
        defuzz = (
            "centroid" if mode == "centroid" else ("weighted_average", "singleton_coa")[k % 4 // 2]
        )
        flc = to_fuzzyrl(spec, defuzz, default=0.5)
        x = torch.tensor(random_inputs(rng, spec, 32))
        text = dump_fll(flc)
        again = load_fll(text, dtype=F64)
        assert torch.equal(again(x), flc(x)), text
        assert dump_fll(again) == text
        ref = run_fuzzylite(text, x.numpy())
        if defuzz == "centroid":  # fuzzylite's default N = 1000 midpoints
            width = np.array([v[1][1] - v[1][0] for v in spec["outputs"]])
            assert (np.abs(ref - flc(x).numpy()).max(0) <= width / 1000).all()
        else:
            _check(f"pyfuzzylite {defuzz} (exported)", flc(x).numpy(), ref, 1e-12)


# --------------------------------------------------------------------------------------------
# scikit-fuzzy.
# --------------------------------------------------------------------------------------------


def _sk_mf(u, kind, p, lo, hi):
    """The set sampled on ``u`` with scikit-fuzzy's own membership functions."""
    if kind == "triangle":
        return skfuzzy.trimf(u, list(p))
    if kind == "trapezoid":
        return skfuzzy.trapmf(u, list(p))
    if kind == "left":
        return skfuzzy.trapmf(u, [min(lo, p[0]) - 1, min(lo, p[0]) - 1, p[0], p[1]])
    if kind == "right":
        return skfuzzy.trapmf(u, [p[0], p[1], max(hi, p[1]) + 1, max(hi, p[1]) + 1])
    return skfuzzy.gaussmf(u, p[0], p[1])


def _sk_heights(spec, x):
    """Per-sample output-set heights ``[B, O, K]`` computed with numpy + skfuzzy MFs."""
    mus = []
    for i, (_, (lo, hi), terms) in enumerate(spec["inputs"]):
        mus.append(np.stack([_sk_mf(x[:, i], t[1], t[2], lo, hi) for t in terms], -1))
    k_max = max(len(v[2]) for v in spec["outputs"])
    h = np.zeros((len(x), len(spec["outputs"]), k_max))
    for ante, cons, w in spec["rules"]:
        deg = [mus[i][:, j] for i, j in enumerate(ante) if j >= 0]
        fire = (np.minimum.reduce(deg) if spec["tnorm"] == "min" else np.multiply.reduce(deg)) * w
        for o, k in enumerate(cons):
            h[:, o, k] = np.maximum(h[:, o, k], fire)
    return h


def _mu_exact(x: Fraction, kind, p) -> Fraction:
    """A set's membership in exact rational arithmetic."""
    p = [Fraction(v) for v in p]
    if kind == "left":  # 1 up to c, 0 from d
        c, d = p
        return Fraction(1) if x <= c else Fraction(0) if x >= d else (d - x) / (d - c)
    if kind == "right":  # 0 up to a, 1 from b
        a, b = p
        return Fraction(0) if x <= a else Fraction(1) if x >= b else (x - a) / (b - a)
    a, b, c, d = (p[0], p[1], p[1], p[2]) if kind == "triangle" else p
    if x <= a or x >= d:
        return Fraction(0)
    return (x - a) / (b - a) if x < b else Fraction(1) if x <= c else (d - x) / (d - c)


def _exact_envelope(terms, heights, lo, hi):
    """The clipped, max-aggregated envelope at every point where it can bend, in rationals.

    Returns ``(u, env, centroid)``: breakpoints and envelope values rounded to float64 (for
    skfuzzy) and the exact centroid of the piecewise-linear envelope. Independent of fuzzyrl.
    """
    lo, hi = Fraction(lo), Fraction(hi)
    h = [Fraction(float(v)) for v in heights]
    lines, pts = [], [lo, hi]  # (slope, intercept) of every set edge, and every corner
    for _, kind, p in terms:
        p = [Fraction(v) for v in p]
        pts += p
        rises, falls = {"triangle": ([(0, 1)], [(1, 2)]), "trapezoid": ([(0, 1)], [(2, 3)]),
                        "left": ([], [(0, 1)]), "right": ([(0, 1)], [])}[kind]  # fmt: skip
        for i, j in rises:
            s = 1 / (p[j] - p[i])
            lines.append((s, -s * p[i]))
        for i, j in falls:
            s = -1 / (p[j] - p[i])
            lines.append((s, -s * p[j]))
    for (s1, c1), (s2, c2) in itertools.combinations(lines + [(Fraction(0), v) for v in h], 2):
        if s1 != s2:  # crossings of two edges, and of an edge with a clip level
            pts.append((c2 - c1) / (s1 - s2))
    u = sorted({min(max(x, lo), hi) for x in pts})
    env = [max(min(h[k], _mu_exact(x, t[1], t[2])) for k, t in enumerate(terms)) for x in u]
    area = moment = Fraction(0)
    for x1, x2, y1, y2 in zip(u, u[1:], env, env[1:]):
        area += (x2 - x1) * (y1 + y2) / 2
        moment += (x2 - x1) * (x1 * (2 * y1 + y2) + x2 * (y1 + 2 * y2)) / 6
    exact = float(moment / area) if area > 0 else math.nan
    return np.array([float(v) for v in u]), np.array([float(v) for v in env]), exact


def test_centroid_exact_vs_skfuzzy_breakpoints():
    """fuzzyrl's exact centroid vs the envelope's exact kinks: skfuzzy.defuzz and rationals.

    skfuzzy's ``defuzz(u, env, "centroid")`` is exact for a piecewise-linear ``env`` sampled at
    all its kinks: 1e-12 * w where the envelope is >= 1e-4 high (below that skfuzzy's float
    sums lose relative precision; it also floors the area at machine eps). The same centroid in
    exact rational arithmetic: 1e-14 * w for every sample, tiny heights included.
    """
    rng = np.random.default_rng(3)
    for _ in range(N_EXACT):
        spec = random_spec(rng, "centroid")
        x = random_inputs(rng, spec, 8, margin=0.0)
        flc = to_fuzzyrl(spec, "centroid")
        res = flc.infer(torch.tensor(x))
        heights = _sk_heights(spec, x)
        for o, (_, (lo, hi), terms) in enumerate(spec["outputs"]):
            for b in range(len(x)):
                u, env, exact = _exact_envelope(terms, heights[b, o, : len(terms)], lo, hi)
                got = res.output[b, o].numpy() / (hi - lo)
                if math.isnan(exact):  # empty envelope: fuzzyrl returns its default (0)
                    assert res.output[b, o] == 0.0
                    continue
                _check("exact rational centroid (/ w)", got, np.asarray(exact / (hi - lo)), 1e-14)
                if env.max() >= 1e-4:
                    ref = skfuzzy.defuzz(u, env, "centroid")
                    _check(
                        "skfuzzy breakpoint centroid (/ w)", got, np.asarray(ref / (hi - lo)), 1e-12
                    )


def _sk_system(spec, n_in, n_out):
    ants, cons = [], []
    for name, (lo, hi), terms in spec["inputs"]:
        v = skctrl.Antecedent(np.linspace(lo, hi, n_in), name)
        for t in terms:
            v[t[0]] = _sk_mf(v.universe, t[1], t[2], lo, hi)
        ants.append(v)
    for o, (name, (lo, hi), terms) in enumerate(spec["outputs"]):
        v = skctrl.Consequent(np.linspace(lo, hi, n_out), name, defuzzify_method="centroid")
        used = {r[1][o] for r in spec["rules"]}  # skfuzzy's array mode fails on unused terms
        for k, t in enumerate(terms):
            if k in used:
                v[t[0]] = _sk_mf(v.universe, t[1], t[2], lo, hi)
        cons.append(v)
    and_func = np.fmin if spec["tnorm"] == "min" else np.multiply
    rules = []
    for ante, cs, w in spec["rules"]:
        terms = [ants[i][spec["inputs"][i][2][j][0]] for i, j in enumerate(ante) if j >= 0]
        antecedent = terms[0]
        for t in terms[1:]:
            antecedent = antecedent & t
        consequent = [cons[o][spec["outputs"][o][2][k][0]] % w for o, k in enumerate(cs)]
        rules.append(skctrl.Rule(antecedent, consequent, and_func=and_func))
    return skctrl.ControlSystemSimulation(skctrl.ControlSystem(rules), cache=False)


def test_centroid_vs_skfuzzy_control():
    """Mamdani centroid vs skfuzzy.control on a sampled universe (corners on the grid): O(h^2)."""
    rng = np.random.default_rng(13)
    n_in, n_out = 201, 1001
    checked = 0
    for _ in range(N_SKFUZZY):
        spec = random_spec(rng, "centroid", input_kinds=OUTPUT_KINDS, grid=(n_in, n_out))
        flc = to_fuzzyrl(spec, "centroid")
        x = random_inputs(rng, spec, 24, margin=0.0)
        res = flc.infer(torch.tensor(x))
        # skfuzzy raises on an empty output set; keep inputs where every output has area
        heights = _sk_heights(spec, x)
        ok = res.fired.numpy() & (heights.max(-1) > 1e-9).all(-1)
        x = x[ok][:6]
        if len(x) == 0:
            continue
        sim = _sk_system(spec, n_in, n_out)
        for i, v in enumerate(spec["inputs"]):
            sim.input[v[0]] = x[:, i].copy()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sim.compute()
        got = flc(torch.tensor(x)).numpy()
        for o, (name, (lo, hi), _) in enumerate(spec["outputs"]):
            h = (hi - lo) / (n_out - 1)
            err = np.abs(np.asarray(sim.output[name]) - got[:, o]).max()
            assert err <= 10 * h**2, (err, h**2)
        checked += len(x)
    assert checked >= 100


def test_membership_vs_skfuzzy():
    """fuzzyrl's membership functions equal skfuzzy's trimf/trapmf/gaussmf to 1e-15."""
    rng = np.random.default_rng(17)
    u = np.linspace(-6, 6, 2001)
    for kind in INPUT_KINDS:
        for _ in range(20):
            _, p = _random_set(rng, -5.0, 5.0, rng.uniform(-4, 4), (kind,))
            t = _term("s", kind, p)
            params, kinds, valid = mf.stack_terms([Variable("x", [t])])
            ours = mf.evaluate(torch.tensor(u).unsqueeze(-1), params, kinds, valid)[:, 0, 0].numpy()
            _check("skfuzzy membership", ours, _sk_mf(u, kind, p, -6.0, 6.0), 1e-15)


def test_count_random_controllers():
    """The issue asks for >= 200 random controllers against the peers."""
    total = N_WEIGHTED + N_COA + 2 * N_CENTROID + N_GAUSS_OUT + N_SKFUZZY + N_EXACT + 30
    assert total >= 200


# --------------------------------------------------------------------------------------------
# Core precision hook found while writing these tests.
# --------------------------------------------------------------------------------------------


def test_rule_weights_float64():
    """Regression: RuleBase once stored weights in float32 (0.3 became 0.30000001192092896)."""
    a, b = (
        Variable("a", [mf.triangle("lo", 0, 0, 1), mf.triangle("hi", 0, 1, 1)]),
        Variable("u", [mf.singleton("z", 0.0), mf.singleton("o", 1.0)]),
    )
    rb = RuleBase(torch.tensor([[0], [1]]), consequents=torch.tensor([[0], [1]]),
                  weights=torch.tensor([0.3, 1.0], dtype=F64))  # fmt: skip
    flc = FuzzyController([a], [b], rb, dtype=F64)
    assert flc.rule_weights[0].item() == 0.3
