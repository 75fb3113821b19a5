"""Hand-computed inference paths, the reference controller, and the exact centroid."""

import math

import pytest
import torch
from fuzzy_cases import reference_controller, reference_data, reference_points, two_rule

from fuzzyrl.fuzzy import inference
from fuzzyrl.fuzzy import membership as mf

# Two-rule controller at (x, y) = (3, 7), worked by hand:
#   mu_A(3) = (6-3)/(6-2) = 0.75     mu_B(3) = (3-2)/(6-2) = 0.25
#   mu_C(7) = (10-7)/(10-5) = 0.6    mu_D(7) = (7-5)/(8-5) = 2/3
#   min:     w1 = 0.6,  w2 = 0.25          product: w1 = 0.45, w2 = 1/6
#   peaks LO = 2, HI = 8
X = torch.tensor([[3.0, 7.0]], dtype=torch.float64)


def test_weighted_average_min_by_hand():
    flc = two_rule(tnorm="min", defuzz="weighted_average", dtype=torch.float64)
    res = flc.infer(X)
    assert torch.allclose(res.firing, torch.tensor([[0.6, 0.25]], dtype=torch.float64))
    # (0.6*2 + 0.25*8) / 0.85
    assert res.output.item() == pytest.approx(3.2 / 0.85, abs=1e-12)


def test_weighted_average_product_by_hand():
    flc = two_rule(tnorm="product", dtype=torch.float64)
    res = flc.infer(X)
    assert torch.allclose(res.firing, torch.tensor([[0.45, 1 / 6]], dtype=torch.float64))
    assert res.output.item() == pytest.approx((0.45 * 2 + 8 / 6) / (0.45 + 1 / 6), abs=1e-12)


def test_singleton_coa_by_hand():
    # one rule per set: heights 0.6 (LO) and 0.25 (HI)
    flc = two_rule(tnorm="min", defuzz="singleton_coa", dtype=torch.float64)
    assert flc(X).item() == pytest.approx(3.2 / 0.85, abs=1e-12)


def test_singleton_coa_max_aggregates_per_set():
    # two rules into the same set: its height is the max, not the sum
    w = torch.tensor([[0.2, 0.7, 0.4]], dtype=torch.float64)
    cons = torch.tensor([[0], [0], [1]])
    table = inference.rules_by_term(cons, 2)
    out, fired = inference.singleton_coa(w, table, torch.tensor([[1.0, 5.0]], dtype=torch.float64))
    # heights (0.7, 0.4): (0.7*1 + 0.4*5) / 1.1
    assert out.item() == pytest.approx(2.7 / 1.1, abs=1e-12)
    assert bool(fired.all())


def test_mamdani_centroid_by_hand():
    # LO = tri(0,2,4) clipped at 0.6: area 0.6*(4 + 1.6)/2 = 1.68, centroid 2 (symmetric).
    # HI = tri(4,8,10) clipped at 0.25: corners 4, 5, 9.5, 10; area 0.25*(6 + 4.5)/2 = 1.3125,
    #   moment = int_4^5 u(u-4)/4 + 0.25*(9.5^2-5^2)/2 + int_9.5^10 u(10-u)/2
    #          = 7/12 + 8.15625 + 29/48 = 9.34375.
    # The two touch only at u = 4, so the envelope is their sum.
    flc = two_rule(tnorm="min", defuzz="centroid", dtype=torch.float64)
    expected = (1.68 * 2 + 9.34375) / (1.68 + 1.3125)
    assert flc(X).item() == pytest.approx(expected, abs=1e-12)
    grid = two_rule(tnorm="min", defuzz="centroid", centroid="grid", resolution=20001, dtype=torch.float64)
    assert grid(X).item() == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize("variant", ["mamdani_centroid", "ts0_prod", "ts0_min", "singleton_coa"])
def test_reference_controller_exact(variant):
    d = reference_data()
    flc = reference_controller(variant, dtype=torch.float64)
    pts, rnd = reference_points()
    assert torch.allclose(flc(pts)[:, 0], torch.tensor(d["exact"][variant], dtype=torch.float64), atol=1e-12)
    exact = torch.tensor(d["random_check"]["exact"][variant], dtype=torch.float64)
    assert (flc(rnd)[:, 0] - exact).abs().max().item() < 1e-12


def test_reference_controller_float32_close():
    flc = reference_controller("mamdani_centroid")
    _, rnd = reference_points(torch.float32)
    exact = torch.tensor(reference_data()["random_check"]["exact"]["mamdani_centroid"])
    assert (flc(rnd)[:, 0] - exact).abs().max().item() < 1e-6


def test_grid_centroid_converges_at_rate_one_over_n():
    d = reference_data()
    _, rnd = reference_points()
    exact = torch.tensor(d["random_check"]["exact"]["mamdani_centroid"], dtype=torch.float64)
    errs = []
    for n in (101, 1001):
        flc = reference_controller("mamdani_centroid", centroid="grid", resolution=n, dtype=torch.float64)
        errs.append((flc(rnd)[:, 0] - exact).abs().max().item())
    assert errs[0] < 5e-3 and errs[1] < 5e-4 and errs[1] < errs[0] / 5


def _random_sets(gen, k, lo, hi):
    """k random piecewise-linear sets on [lo, hi] (mixed kinds; no vertical sides, which a grid
    cannot integrate accurately -- those are checked by hand below)."""
    terms = []
    for j in range(k):
        p = sorted((torch.rand(4, generator=gen, dtype=torch.float64) * (hi - lo) * 1.2 + lo - 0.1 * (hi - lo)).tolist())
        kind = int(torch.randint(0, 4, (1,), generator=gen))
        if kind == 0:
            terms.append(mf.trapezoid(f"t{j}", *p))
        elif kind == 1:
            terms.append(mf.triangle(f"t{j}", p[0], p[1], p[3]))
        elif kind == 2:
            terms.append(mf.left_shoulder(f"t{j}", p[1], p[3]))
        else:
            terms.append(mf.right_shoulder(f"t{j}", p[0], p[2]))
    return terms


def test_exact_centroid_matches_fine_grid_on_random_sets():
    gen = torch.Generator().manual_seed(3)
    for trial in range(20):
        k = 2 + trial % 5
        var = mf.Variable("u", _random_sets(gen, k, -1.0, 2.0), (-1.0, 2.0))
        params, kind, valid = mf.stack_terms([var])
        universe = torch.tensor([[-1.0, 2.0]], dtype=torch.float64)
        h = torch.rand(64, 1, params.shape[1], generator=gen, dtype=torch.float64)
        h[h < 0.2] = 0.0
        plan = inference.centroid_plan(params, kind, valid, universe)
        exact, _ = inference.centroid_exact(h, plan)
        grid, _ = inference.centroid_grid(h, params, kind, valid, universe, resolution=40001)
        assert (exact - grid).abs().max().item() < 2e-5, trial


def test_exact_centroid_vertical_side_by_hand():
    # trap(0, 0, 1, 2) clipped at 0.5 on [0, 3]: plateau 0..1.5, falls to 0 at 2.
    # area = 0.5 * (2 + 1.5) / 2 = 0.875; moment = 0.5 * 1.5^2 / 2 + int_1.5^2 u (2 - u) du
    #      = 0.5625 + (4 - 8/3) - (2.25 - 1.125) = 0.5625 + 5/24
    var = mf.Variable("u", [mf.trapezoid("v", 0, 0, 1, 2)], (0, 3))
    params, kind, valid = mf.stack_terms([var])
    plan = inference.centroid_plan(params, kind, valid, torch.tensor([[0.0, 3.0]], dtype=torch.float64))
    out, _ = inference.centroid_exact(torch.tensor([[[0.5]]], dtype=torch.float64), plan)
    assert out.item() == pytest.approx((0.5625 + 5 / 24) / 0.875, abs=1e-12)


def test_exact_centroid_gradcheck():
    # generic corners (no two breakpoints coincide: there the integral has a kink in the params)
    var = mf.Variable(
        "u", [mf.triangle("a", 0.1, 1.05, 2.2), mf.trapezoid("b", 0.6, 1.5, 2.05, 3.1), mf.right_shoulder("c", 1.9, 3.0)], (0, 4)
    )
    params, kind, valid = mf.stack_terms([var])
    universe = torch.tensor([[0.0, 4.0]], dtype=torch.float64)
    h = torch.tensor([[[0.3, 0.7, 0.45]]], dtype=torch.float64, requires_grad=True)
    p = params.clone().requires_grad_(True)

    def f(h, p):
        return inference.centroid_exact(h, inference.centroid_plan(p, kind, valid, universe))[0]

    assert torch.autograd.gradcheck(f, (h, p), eps=1e-6, atol=1e-6)


def test_nothing_fires_gives_default_not_nan():
    flc = two_rule(tnorm="min", defuzz="centroid", default=-1.0, dtype=torch.float64)
    x = torch.tensor([[20.0, 20.0], [3.0, 7.0]], dtype=torch.float64, requires_grad=True)
    res = flc.infer(x)
    assert res.output[0].item() == -1.0 and not bool(res.fired[0]) and bool(res.fired[1])
    res.output.sum().backward()
    assert torch.isfinite(x.grad).all()
    for defuzz in ("weighted_average", "singleton_coa"):
        out = two_rule(tnorm="product", defuzz=defuzz, default=5.0)(torch.tensor([[20.0, 20.0]]))
        assert out.item() == 5.0


def test_degenerate_sets_no_nan():
    var = mf.Variable("x", [mf.singleton("s", 1.0), mf.trapezoid("v", 2, 2, 3, 3), mf.triangle("t", 0, 0, 1)])
    params, kind, valid = mf.stack_terms([var])
    x = torch.tensor([[1.0], [2.0], [2.5], [3.0], [0.0], [0.5], [1.5]], dtype=torch.float64)
    mu = mf.evaluate(x, params, kind, valid)[:, 0]
    expected = torch.tensor(
        [[1, 0, 0], [0, 1, 0], [0, 1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0.5], [0, 0, 0]], dtype=torch.float64
    )
    assert torch.equal(mu, expected)
    p = params.clone().requires_grad_(True)
    mf.evaluate(x, p, kind, valid).sum().backward()
    assert torch.isfinite(p.grad).all()


def test_gaussian_membership_values():
    var = mf.Variable("x", [mf.gaussian("g", 1.0, 0.5)])
    params, kind, valid = mf.stack_terms([var])
    x = torch.tensor([[1.0], [1.5], [0.0]], dtype=torch.float64)
    mu = mf.evaluate(x, params, kind, valid)[:, 0, 0]
    assert torch.allclose(mu, torch.tensor([1.0, math.exp(-0.5), math.exp(-2.0)], dtype=torch.float64))


def test_shoulders():
    var = mf.Variable("x", [mf.left_shoulder("lo", 1.0, 3.0), mf.right_shoulder("hi", 1.0, 3.0)])
    params, kind, valid = mf.stack_terms([var])
    x = torch.tensor([[-5.0], [1.0], [2.0], [3.0], [9.0]], dtype=torch.float64)
    mu = mf.evaluate(x, params, kind, valid)[:, 0]
    assert torch.allclose(mu, torch.tensor([[1, 0], [1, 0], [0.5, 0.5], [0, 1], [0, 1]], dtype=torch.float64))


def test_firing_any_and_weights():
    mu = torch.tensor([[[0.5, 0.2], [0.8, 0.1]]])  # [B=1, I=2, M=2]
    ant = torch.tensor([[0, -1], [1, 0], [-1, 1]])
    w = inference.firing_strength(mu, ant, torch.tensor([1.0, 0.5, 1.0]), "product")
    assert torch.allclose(w, torch.tensor([[0.5, 0.2 * 0.8 * 0.5, 0.1]]))
    w = inference.firing_strength(mu, ant, None, "min")
    assert torch.allclose(w, torch.tensor([[0.5, 0.2, 0.1]]))
