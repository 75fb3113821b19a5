"""FuzzyController: populations (batched == loop), gradients, an ANFIS-style fit, rules text."""

import math

import pytest
import torch
from fuzzy_cases import reference_controller, two_rule

from fuzzyrl import (
    FuzzyController,
    Variable,
    format_rules,
    full_grid,
    gaussian,
    parse_rules,
    triangle,
)
from fuzzyrl.fuzzy.rules import RuleBase

DEFUZZ = [
    dict(tnorm="min", defuzz="centroid"),
    dict(tnorm="min", defuzz="centroid", centroid="grid", resolution=201),
    dict(tnorm="product", defuzz="weighted_average"),
    dict(tnorm="min", defuzz="singleton_coa"),
]


def _perturbed_population(kw, p=5):
    """A population whose members differ in input sets, output sets and consequents."""
    pop = reference_controller("mamdani_centroid", batch_shape=(p,), dtype=torch.float64, **kw)
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():
        noise = 0.05 * torch.randn(pop.input_sets.raw.shape, generator=gen, dtype=torch.float64)
        params = pop.input_sets.params + noise
        params = torch.sort(params, dim=-1).values  # keep a <= b <= c <= d
        params[..., 2] = params[..., 1]  # triangles
        pop.input_sets.set_params(params)
        out = pop.output_sets.params + 0.05 * torch.randn(pop.output_sets.raw.shape, generator=gen, dtype=torch.float64)
        out = torch.sort(out, dim=-1).values
        out[..., 2] = out[..., 1]
        pop.output_sets.set_params(out)
        pop.consequents.copy_(torch.randint(0, 5, pop.consequents.shape, generator=gen))
    return pop


def _member(pop, i, kw):
    one = reference_controller("mamdani_centroid", dtype=torch.float64, **kw)
    with torch.no_grad():
        one.input_sets.set_params(pop.input_sets.params[i])
        one.output_sets.set_params(pop.output_sets.params[i])
        one.consequents.copy_(pop.consequents[i])
    return one


@pytest.mark.parametrize("kw", DEFUZZ)
def test_batched_equals_loop(kw):
    pop = _perturbed_population(kw)
    x = torch.rand(5, 3, 7, 2, dtype=torch.float64)
    x[..., 1] = 2 * x[..., 1] - 1
    res = pop.infer(x)
    for i in range(5):
        one = _member(pop, i, kw).infer(x[i])
        assert torch.allclose(res.output[i], one.output, atol=1e-12)
        assert torch.equal(res.fired[i], one.fired)
        assert torch.allclose(res.firing[i], one.firing, atol=1e-12)


def test_free_batch_dims_without_population():
    flc = two_rule(tnorm="min")
    x = torch.rand(4, 6, 2) * 10
    assert torch.allclose(flc(x), flc(x.reshape(24, 2)).reshape(4, 6, 1))


def _free_mask(mfs):
    """Raw entries that change the sets (the kind's tied increments are not free)."""
    from fuzzyrl.fuzzy.membership import _FREE_INCREMENTS, GAUSSIAN

    inc = _FREE_INCREMENTS[mfs.kind].bool()
    free = torch.cat([torch.ones_like(inc[..., :1]), inc], -1)
    free[mfs.kind == GAUSSIAN] = torch.tensor([True, True, False, False])
    return free & mfs.valid.unsqueeze(-1)


@pytest.mark.parametrize("kw", [dict(tnorm="product", defuzz="weighted_average", learn_consequents=True),
                                dict(tnorm="min", defuzz="centroid", learn_output_mf=True)])
def test_every_learnable_parameter_gets_a_finite_nonzero_gradient(kw):
    x = Variable("x", [triangle("a", -1, 0, 1), triangle("b", 0, 1, 2), triangle("c", 1, 2, 3)], (0, 2))
    y = Variable("y", [gaussian("lo", 0, 0.6), gaussian("hi", 2, 0.6)], (0, 2))
    u = Variable("u", [triangle("n", -1, 0, 1), triangle("z", 0, 1, 2), triangle("p", 1, 2, 3)], (0, 2))
    rules = RuleBase(full_grid([3, 2]), consequents=torch.tensor([[0], [1], [1], [2], [2], [0]]))
    flc = FuzzyController([x, y], [u], rules, learn_mf=True, dtype=torch.float64, **kw)
    pts = torch.rand(512, 2, dtype=torch.float64) * 2
    pts[:, 0] = pts[:, 0] * 2 - 1  # x covers every side of its sets: [-1, 3]
    (flc(pts) ** 2).sum().backward()
    named = dict(flc.named_parameters())
    assert named, "no learnable parameters"
    for name, p in named.items():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        if name.endswith("raw"):
            sets = flc.input_sets if name.startswith("input") else flc.output_sets
            assert (p.grad[_free_mask(sets)] != 0).all(), name
        else:
            assert (p.grad != 0).all(), name


def test_anfis_style_fit_reaches_stated_error():
    """Learn MF parameters and TSK-0 consequents of a 2-input, 5x5-rule controller to fit
    f(x, y) = sin(x) cos(y) on [-pi/2, pi/2]^2. With the sets fixed, the best consequents give
    an RMSE of about 0.017 (piecewise-bilinear interpolation); learning the sets too must beat
    that: test RMSE below 0.013 after 300 Adam steps."""
    torch.manual_seed(0)
    pk = torch.linspace(-math.pi / 2, math.pi / 2, 5).tolist()
    step = pk[1] - pk[0]

    def var(name):
        return Variable(name, [triangle(f"s{k}", v - step, v, v + step) for k, v in enumerate(pk)], (-2, 2))

    out = Variable("f", [triangle("z", -1, 0, 1)], (-1, 1))
    rules = RuleBase(full_grid([5, 5]), consequents=torch.zeros(25, 1, dtype=torch.long))
    flc = FuzzyController([var("x"), var("y")], [out], rules, tnorm="product", learn_mf=True, learn_consequents=True)
    opt = torch.optim.Adam([{"params": [flc.consequent_values], "lr": 0.05}, {"params": [flc.input_sets.raw], "lr": 0.003}])
    xs = (torch.rand(2048, 2) * 2 - 1) * math.pi / 2
    target = torch.sin(xs[:, :1]) * torch.cos(xs[:, 1:])
    for _ in range(300):
        opt.zero_grad()
        loss = ((flc(xs) - target) ** 2).mean()
        loss.backward()
        opt.step()
    test = (torch.rand(1024, 2) * 2 - 1) * math.pi / 2
    rmse = ((flc(test) - torch.sin(test[:, :1]) * torch.cos(test[:, 1:])) ** 2).mean().sqrt().item()
    assert rmse < 0.013, rmse


def test_rules_text_round_trip():
    d1 = Variable("d1", [triangle("LOW", 0, 0, 1), triangle("HIGH", 0, 1, 1)])
    d2 = Variable("d2", [triangle("LOW", 0, 0, 1), triangle("HIGH", 0, 1, 1)])
    left = Variable("left", [triangle("VL", 0, 0, 1), triangle("H", 0, 1, 1)])
    right = Variable("right", [triangle("VL", 0, 0, 1), triangle("H", 0, 1, 1)])
    text = "IF d1 IS LOW AND d2 IS HIGH THEN left IS VL AND right IS H\nif D2 is low then LEFT is h and right is vl with 0.5\n"
    rb = parse_rules(text, [d1, d2], [left, right])
    assert rb.antecedents.tolist() == [[0, 1], [-1, 0]]
    assert rb.consequents.tolist() == [[0, 1], [1, 0]]
    assert rb.weights.tolist() == [1.0, 0.5]
    back = format_rules(rb, [d1, d2], [left, right])
    assert back.splitlines()[1] == "IF d2 IS LOW THEN left IS H AND right IS VL WITH 0.5"
    rb2 = parse_rules(back, [d1, d2], [left, right])
    assert torch.equal(rb2.antecedents, rb.antecedents) and torch.equal(rb2.consequents, rb.consequents)


def test_numeric_consequents_and_full_grid():
    x = Variable("x", [triangle("a", -1, 0, 1), triangle("b", 0, 1, 2)])
    u = Variable("u")
    flc = FuzzyController([x], [u], "IF x IS a THEN u IS -2.5\nIF x IS b THEN u IS 4")
    assert flc(torch.tensor([[0.25]])).item() == pytest.approx(0.75 * -2.5 + 0.25 * 4)
    grid = full_grid([3, 3, 3])
    assert grid.shape == (27, 3) and grid[0].tolist() == [0, 0, 0] and grid[-1].tolist() == [2, 2, 2]
    assert grid[1].tolist() == [0, 0, 1]  # first input slowest


def test_consequent_edit_takes_effect_without_rebuild():
    flc = two_rule(tnorm="min", defuzz="singleton_coa", dtype=torch.float64)
    x = torch.tensor([[3.0, 7.0]], dtype=torch.float64)
    before = flc(x).item()
    flc.consequents[1, 0] = 0  # both rules now conclude LO (in-place GA-style edit)
    assert before != pytest.approx(2.0) and flc(x).item() == pytest.approx(2.0)


def test_separable_full_grid_path_equals_rule_by_rule():
    """Product t-norm + full grid + weighted average: forward() contracts the grid (never forming
    the R strengths); it must equal infer()'s rule-by-rule result, population included."""
    pop = reference_controller("ts0_prod", batch_shape=(3,), dtype=torch.float64)
    assert pop._grid_sizes == [5, 5]
    with torch.no_grad():
        pop.consequents.copy_(torch.randint(0, 5, pop.consequents.shape))
    x = torch.rand(3, 40, 2, dtype=torch.float64)
    x[..., 1] = 2 * x[..., 1] - 1
    x[0, 0] = torch.tensor([5.0, 5.0])  # nothing fires: the default
    assert torch.allclose(pop(x), pop.infer(x).output, atol=1e-12)
    one = reference_controller("ts0_prod", dtype=torch.float64)
    assert torch.allclose(one(x[1]), one.infer(x[1]).output, atol=1e-12)
    assert reference_controller("ts0_min")._grid_sizes is None  # min t-norm: not separable
