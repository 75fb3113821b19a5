"""Non-finite values in the controllers: inputs are masked (no output, no gradient), constants refused."""

import math

import pytest
import torch
from fuzzy_cases import two_rule

from fuzzyrl import FuzzyController, Variable, singleton, triangle
from fuzzyrl.algorithms.online_fcs import p1_hflc

NAN, INF = float("nan"), float("inf")
VARIANTS = [
    dict(tnorm="product", defuzz="weighted_average"),
    dict(tnorm="min", defuzz="weighted_average"),
    dict(tnorm="min", defuzz="singleton_coa"),
    dict(tnorm="min", defuzz="centroid"),
    dict(tnorm="product", defuzz="centroid", centroid="grid", resolution=64),
]


def _batch():
    x = torch.tensor([[1.0, 3.0], [4.0, 6.0], [7.0, 9.0], [3.0, 5.0]])
    bad = torch.tensor([[NAN, 3.0], [4.0, INF], [-INF, 9.0]])
    return x, bad


@pytest.mark.parametrize("kw", VARIANTS, ids=lambda kw: f"{kw['tnorm']}-{kw['defuzz']}-{kw.get('centroid', '')}")
def test_nonfinite_sample_gives_default_and_no_gradient(kw):
    """The rows with NaN / +-inf give the default, fired=False, firing 0; the finite rows are
    unchanged, and the gradient of the whole batch equals the gradient of the finite rows alone."""
    x, bad = _batch()
    flc = two_rule(**kw, default=0.5, learn_mf=True, learn_output_mf=kw["defuzz"] != "weighted_average")
    both = torch.cat([x, bad])
    res = flc.infer(both)
    assert res.output[len(x):].tolist() == [[0.5]] * len(bad)
    assert not res.fired[len(x):].any() and (res.firing[len(x):] == 0).all()
    assert torch.equal(res.output[: len(x)], flc.infer(x).output)
    assert torch.equal(flc(both)[len(x):], torch.full((len(bad), 1), 0.5))  # forward (grid fast path)

    def grads(inp):
        flc.zero_grad()
        (flc(inp) - 3.0).pow(2).sum().backward()
        return [p.grad.clone() for p in flc.parameters()]

    g_all, g_finite = grads(both), grads(x)
    assert all(torch.isfinite(g).all() for g in g_all)
    assert any(g.abs().sum() > 0 for g in g_all)  # the finite rows do train
    for a, b in zip(g_all, g_finite):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_one_nan_sample_cannot_poison_an_optimiser_step():
    """Issue 16: one NaN row in a learn_mf batch turned every parameter NaN after one step."""
    x = torch.rand(256, 2) * 10
    x[17, 0] = NAN
    x[200, 1] = INF
    target = torch.sin(x.nan_to_num(0, 0, 0)[:, :1])
    flc = two_rule(learn_mf=True, learn_consequents=True)
    before = [p.detach().clone() for p in flc.parameters()]
    opt = torch.optim.Adam(flc.parameters(), lr=0.05)
    for _ in range(3):
        opt.zero_grad()
        loss = (flc(x) - target).pow(2).mean()
        assert torch.isfinite(loss)
        loss.backward()
        opt.step()
    after = list(flc.parameters())
    assert all(torch.isfinite(p).all() for p in after)
    assert any(not torch.equal(a, b) for a, b in zip(after, before))  # it did learn


def test_population_masks_per_member():
    pop = two_rule(batch_shape=(3,), learn_mf=True)
    x = torch.tensor([[[1.0, 3.0]], [[NAN, 3.0]], [[1.0, 3.0]]])  # [P=3, B=1, I=2]
    out = pop.infer(x)
    assert out.fired.tolist() == [[True], [False], [True]]
    assert out.output[1].tolist() == [[0.0]] and out.output[0].tolist() == out.output[2].tolist()
    pop(x).sum().backward()
    assert torch.isfinite(pop.input_sets.raw.grad).all() and (pop.input_sets.raw.grad[1] == 0).all()


def test_hierarchy_nonfinite_sensor_gives_default():
    h = p1_hflc(dtype=torch.float64)
    x = torch.full((3, 8), 3.0, dtype=torch.float64)
    x[1, 2] = NAN  # a front sonar
    x[2, 7] = INF  # the bearing
    out = h.infer(x)
    assert torch.isfinite(out.output).all() and torch.isfinite(out.contribution).all()
    assert out.output[1:].tolist() == [h.default.tolist()] * 2 and (out.behaviour_weights[1:] == 0).all()
    assert torch.equal(out.output[0], h.infer(x[:1]).output[0])
    assert torch.equal(h(x), out.output)


@pytest.mark.parametrize("default", [NAN, INF, [0.0, -INF]])
def test_default_must_be_finite(default):
    u = Variable("u", [triangle("lo", 0, 0, 1)], (0, 1))
    v = Variable("v", [triangle("lo", 0, 0, 1)], (0, 1))
    x = Variable("x", [triangle("a", 0, 0, 1)], (0, 1))
    with pytest.raises(ValueError, match=r"default: \[.*\] is not finite in torch.float32; .* must be a finite"):
        FuzzyController([x], [u, v], "IF x IS a THEN u IS lo AND v IS lo", default=default)


@pytest.mark.parametrize("value, dtype", [("1e999", torch.float64), ("1e300", torch.float32), ("-1e39", torch.float32)])
def test_numeric_consequent_must_be_finite_in_dtype(value, dtype):
    x = Variable("x", [triangle("a", 0, 0, 1)], (0, 1))
    u = Variable("u", [], (0, 1))
    with pytest.raises(ValueError, match=rf"rule 1, output 'u': consequent -?(inf|1e\+?[0-9]+) is not finite in {dtype}"):
        FuzzyController([x], [u], f"IF x IS a THEN u IS 0.5\nIF x IS a THEN u IS {value}", dtype=dtype)
    FuzzyController([x], [u], "IF x IS a THEN u IS 1e300", dtype=torch.float64)  # finite in float64


def test_set_parameters_checked_in_storage_dtype():
    from fuzzyrl.fuzzy.membership import MembershipError

    wide = Variable("x", [triangle("a", 0, 1, 1e39)])
    FuzzyController([wide], [Variable("u", [], (0, 1))], "IF x IS a THEN u IS 0", dtype=torch.float64)
    with pytest.raises(MembershipError, match=r"variable 'x', set 'a' .*expected finite values"):
        FuzzyController([wide], [Variable("u", [], (0, 1))], "IF x IS a THEN u IS 0")


def test_zero_width_output_set_refused_under_centroid():
    x = Variable("x", [triangle("a", 0, 0, 1)], (0, 1))
    u = Variable("u", [singleton("z", 0.5), triangle("t", 0, 0.5, 1)], (0, 1))
    with pytest.raises(ValueError, match=r"output 'u', set 'z' \(0.5, 0.5, 0.5, 0.5\): no area inside the range"):
        FuzzyController([x], [u], "IF x IS a THEN u IS z", defuzz="centroid")
    outside = Variable("u", [triangle("far", 2, 3, 4)], (0, 1))
    with pytest.raises(ValueError, match=r"set 'far' .*no area inside the range \(0.0, 1.0\)"):
        FuzzyController([x], [outside], "IF x IS a THEN u IS far", defuzz="centroid")
    # the same sets are fine where a singleton has a meaning
    flc = FuzzyController([x], [u], "IF x IS a THEN u IS z", defuzz="singleton_coa")
    assert flc(torch.tensor([[0.2]])).item() == pytest.approx(0.5)


def test_collapsed_learnt_output_set_reports_not_fired():
    """A learnt output set squeezed to zero width after construction: default with fired=False."""
    flc = two_rule(tnorm="min", defuzz="centroid")
    p = flc.output_sets.params.clone()
    p[0, 0] = torch.tensor([2.0, 2.0, 2.0, 2.0])  # LO collapses to a point
    flc.output_sets.set_params(p)
    res = flc.infer(torch.tensor([[1.0, 3.0]]))  # only rule 1 (-> LO) fires
    assert res.firing[0, 0] > 0 and res.firing[0, 1] == 0
    assert res.output.tolist() == [[0.0]] and res.fired.tolist() == [False]


def test_input_names_differing_only_in_case_refused():
    a = Variable("x", [triangle("lo", 0, 0, 1)], (0, 1))
    b = Variable("X", [triangle("lo", 0, 0, 1)], (0, 1))
    u = Variable("u", [triangle("lo", 0, 0, 1)], (0, 1))
    with pytest.raises(ValueError, match=r"duplicate input names \['X', 'x'\]: names are case-insensitive"):
        FuzzyController([a, b], [u], "IF x IS lo THEN u IS lo")
    with pytest.raises(ValueError, match=r"duplicate output names \['U', 'u'\]"):
        FuzzyController([a], [u, Variable("U", u.terms, (0, 1))], "IF x IS lo THEN u IS lo AND U IS lo")
    assert not math.isnan(FuzzyController([a], [u], "IF X IS lo THEN U IS lo")(torch.tensor([[0.5]])).item())


_GENERAL = """Engine: e
InputVariable: x
  range: 0 1
  term: LOW Ramp 1 0
  term: HIGH Bell 0.8 0.3 2
OutputVariable: y
  range: 0 1
  default: 0.25
  aggregation: Maximum
  defuzzifier: Centroid 200
  term: A Triangle 0 0.2 0.6
  term: B Triangle 0.4 0.8 1
RuleBlock: r
  conjunction: Minimum
  implication: Minimum
  activation: General
  rule: if x is LOW then y is A
  rule: if x is HIGH then y is B
"""


def test_general_engine_nonfinite_row_gives_default_and_no_gradient():
    from fuzzyrl.fuzzy.fll import load_fll

    eng = load_fll(_GENERAL, engine="general", learnable=True)
    x = torch.tensor([[0.1], [0.7], [0.4]])
    both = torch.cat([x, torch.tensor([[NAN], [INF]])])
    out = eng(both)
    assert out[3:].tolist() == [[0.25], [0.25]] and torch.equal(out[:3], eng(x))

    def grads(inp):
        eng.zero_grad()
        (eng(inp) - 0.5).pow(2).sum().backward()
        return [p.grad.clone() for p in eng.parameters() if p.grad is not None]

    g_all, g_x = grads(both), grads(x)
    assert g_all and all(torch.isfinite(g).all() for g in g_all) and any(g.abs().sum() > 0 for g in g_all)
    for a, b in zip(g_all, g_x):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_large_batch_flags_the_same_rows():
    """finite_samples has a second path for large batches (a matrix-vector product): same rows."""
    from fuzzyrl.fuzzy.inference import finite_samples

    x = torch.rand(6000, 3)
    x[[5, 17, 4000], [0, 2, 1]] = torch.tensor([NAN, INF, -INF])
    x[99, 1] = 3e38  # finite and huge: 0 * x is 0, so the row stays
    for inp in (x, x[:100]):
        safe, finite = finite_samples(inp)
        assert torch.equal(finite[..., 0], torch.isfinite(inp).all(-1)) and torch.isfinite(safe).all()
    flc = two_rule(learn_mf=True)
    out = flc(x[:, :2] * 10)
    assert out[[5, 4000]].tolist() == [[0.0], [0.0]] and out[17] != 0 and torch.isfinite(out).all()
    out.sum().backward()
    assert torch.isfinite(flc.input_sets.raw.grad).all()
