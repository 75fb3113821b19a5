"""The Mamdani centroid's compact export (fuzzyrl.export_compact.CompactCentroid), exact and grid:
equal to the controller on random controllers (triangles, trapezoids, shoulders, vertical edges, several
outputs, min and product t-norms, rule weights), exact in float64, NaN/inf inputs give the default,
and the exported files run in a process without fuzzyrl."""

import json
import os
import subprocess
import sys
import warnings

import pytest
import torch

from fuzzyrl.export import compact, snapshot, to_exported, to_torchscript
from fuzzyrl.export_compact import CompactCentroid
from fuzzyrl.fuzzy import FuzzyController
from fuzzyrl.fuzzy.membership import (
    Variable,
    gaussian,
    left_shoulder,
    right_shoulder,
    trapezoid,
    triangle,
)
from fuzzyrl.fuzzy.rules import RuleBase


def _sets(g: torch.Generator, lo: float, hi: float, n: int, prefix: str) -> list:
    """``n`` random sets on [lo, hi]: triangles, trapezoids, shoulders, trapezoids with a vertical rise."""
    out = []
    for m in range(n):
        kind = int(torch.randint(0, 5, (1,), generator=g))
        p = sorted((lo + (hi - lo) * torch.rand(4, generator=g)).tolist())
        name = f"{prefix}{m}"
        if kind == 0:
            out.append(triangle(name, p[0], p[1], p[3]))
        elif kind == 1:
            out.append(trapezoid(name, *p))
        elif kind == 2:
            out.append(left_shoulder(name, p[1], p[3]))
        elif kind == 3:
            out.append(right_shoulder(name, p[0], p[2]))
        else:
            out.append(trapezoid(name, p[0], p[0], p[2], p[3]))  # vertical rising edge
    return out


def random_centroid(seed: int, tnorm: str, weights: bool, centroid: str = "exact") -> FuzzyController:
    """1-3 inputs on [-1, 1] with 2-5 sets, 1-3 outputs on random universes, 3-15 random rules
    (``any`` antecedents included), exact (or grid) centroid; with a grid, output 0 gets a gaussian."""
    g = torch.Generator().manual_seed(seed)
    n_in, n_out = (int(torch.randint(1, 4, (1,), generator=g)) for _ in range(2))
    ins = [Variable(f"x{i}", _sets(g, -1.0, 1.0, int(torch.randint(2, 6, (1,), generator=g)), f"a{i}_"), (-1, 1))
           for i in range(n_in)]
    outs = []
    for o in range(n_out):
        lo = float(torch.randn(1, generator=g)) * 2
        hi = lo + 0.5 + 3 * float(torch.rand(1, generator=g))
        terms = _sets(g, lo, hi, int(torch.randint(2, 6, (1,), generator=g)), f"b{o}_")
        if centroid == "grid" and o == 0:
            terms.append(gaussian("bell", 0.6 * lo + 0.4 * hi, 0.1 * (hi - lo)))
        outs.append(Variable(f"y{o}", terms, (lo, hi)))
    r = int(torch.randint(3, 16, (1,), generator=g))
    ante = torch.stack([torch.randint(-1, len(v.terms), (r,), generator=g) for v in ins], 1)
    cons = torch.stack([torch.randint(0, len(v.terms), (r,), generator=g) for v in outs], 1)
    w = torch.rand(r, generator=g) if weights else None
    return FuzzyController(ins, outs, RuleBase(ante, cons, weights=w), tnorm=tnorm, defuzz="centroid",
                           centroid=centroid, default=torch.randn(n_out, generator=g).tolist())


def probe(m: FuzzyController, n: int, seed: int) -> torch.Tensor:
    """Inputs over and beyond the input sets (nothing fires there), the first 9 rows non-finite."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, m.num_inputs, generator=g) * 2.6 - 1.3
    x[:3] = float("nan")
    x[3:6, 0] = float("inf")
    x[6:9, -1] = -float("inf")
    return x


CASES = [(seed, tnorm, weights) for seed in (0, 1, 2, 3) for tnorm, weights in (("min", False), ("min", True), ("product", False))]


@pytest.mark.parametrize("seed,tnorm,weights", CASES)
def test_compact_centroid_equals_the_controller(seed, tnorm, weights):
    m = random_centroid(seed, tnorm, weights)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # compact must not fall back to the original
        c = compact(snapshot(m))
    assert isinstance(c, CompactCentroid) and c.fused == (tnorm == "min" and not weights)
    x = probe(m, 2000, seed)
    m64 = snapshot(m).double()
    with torch.no_grad():
        want, got, exact = m(x), c(x), m64(x.double())
        got64 = compact(snapshot(m64))(x.double())
    assert torch.equal(got[:9], want[:9]) and torch.equal(want[:9], m.default.expand(9, -1))  # non-finite -> default
    fired = m.infer(x).fired
    assert 0.2 < float(fired.float().mean()) < 1.0  # both cases are exercised
    # float64: the same closed form, to rounding
    torch.testing.assert_close(got64, exact, rtol=0, atol=1e-10)
    # float32: within 1e-6 (relative, 1 where |y| < 1) of the controller, and no farther from the
    # exact (float64) centroid than 4e-7 of the output's universe (the controller's own float32
    # error is up to ~2e-6 of it: the compact form sums in float64)
    assert float(((got - want).abs() / want.abs().clamp_min(1.0)).max()) <= 1e-6
    width = (m.universe[:, 1] - m.universe[:, 0]).double()
    assert float(((got.double() - exact).abs() / width).max()) <= 4e-7


@pytest.mark.parametrize("seed,tnorm", [(0, "min"), (1, "min"), (2, "product")])
def test_compact_grid_centroid_equals_the_controller(seed, tnorm):
    """centroid="grid" (1001 points; gaussian output sets allowed): the same envelope on the same
    grid, max/min exact in float32, the trapezoid sums in float64."""
    m = random_centroid(seed, tnorm, False, centroid="grid")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c = compact(snapshot(m))
    assert isinstance(c, CompactCentroid) and c.grid
    x = probe(m, 2000, seed)
    with torch.no_grad():
        want, got = m(x), c(x)
    assert torch.equal(got[:9], want[:9]) and 0.2 < float(m.infer(x).fired.float().mean()) < 1.0
    assert float(((got - want).abs() / want.abs().clamp_min(1.0)).max()) <= 1e-6


def test_compact_centroid_program_is_small_and_keeps_any_rank():
    m = random_centroid(1, "min", False)
    assert m.num_outputs > 1
    prog = to_torchscript(m, example=probe(m, 2, 0)[-2:])
    ops = [n for n in prog.graph.nodes() if n.kind().startswith("aten::")]
    assert len(ops) <= 30, len(ops)  # the plain trace of the exact centroid has about 100
    x = probe(m, 60, 5)
    with torch.no_grad():
        want = m(x)
        torch.testing.assert_close(prog(x.view(3, 4, 5, -1)), want.view(3, 4, 5, -1), rtol=0, atol=1e-6)
        assert prog(x[20]).shape == (m.num_outputs,)
    with pytest.raises(Exception, match=rf"last dim = the {m.num_inputs} inputs"):
        prog(torch.rand(3, m.num_inputs + 1))


def test_centroid_that_never_fires_gives_the_default():
    a = Variable("a", [triangle("lo", 0, 0.5, 1)], (0, 1))
    u = Variable("u", [triangle("n", -1, -0.5, 0), trapezoid("p", 0, 0.2, 0.6, 1)], (-1, 1))
    flc = FuzzyController([a], [u], RuleBase(torch.tensor([[0]]), torch.tensor([[1]]), weights=torch.zeros(1)),
                          tnorm="min", defuzz="centroid", default=0.3)
    c = compact(snapshot(flc))
    x = torch.linspace(-1, 2, 31).unsqueeze(-1)
    with torch.no_grad():
        assert isinstance(c, CompactCentroid) and torch.equal(c(x), flc(x)) and bool((c(x) == 0.3).all())


RUNNER = r"""
import json, sys, torch
files, inputs, out = sys.argv[1], sys.argv[2], sys.argv[3]
x = torch.load(inputs, weights_only=True)
result = {}
for name, path in json.load(open(files)).items():
    if path.endswith(".pt2"):
        result[name] = torch.export.load(path).module()(x[name]).detach()
    else:
        result[name] = torch.jit.load(path)(x[name]).detach()
assert not any(m == "fuzzyrl" or m.startswith("fuzzyrl.") for m in sys.modules)
torch.save(result, out)
"""


def test_exported_centroids_run_without_fuzzyrl(tmp_path):
    controllers = {f"c{seed}_{tnorm}": random_centroid(seed, tnorm, tnorm == "product") for seed, tnorm in
                   ((4, "min"), (5, "min"), (6, "product"))}
    controllers["grid"] = random_centroid(7, "min", False, centroid="grid")
    xs, files, want = {}, {}, {}
    for name, m in controllers.items():
        x = probe(m, 200, 1)
        for ext in ("pt", "pt2"):
            key = f"{name}_{ext}"
            files[key] = str(tmp_path / f"{key}.{ext}")
            (to_torchscript if ext == "pt" else to_exported)(m, files[key], example=x[-2:])
            xs[key] = x
            with torch.no_grad():
                want[key] = m(x)
    (tmp_path / "files.json").write_text(json.dumps(files))
    torch.save(xs, tmp_path / "inputs.pt")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    subprocess.run([sys.executable, "-c", RUNNER, str(tmp_path / "files.json"), str(tmp_path / "inputs.pt"),
                    str(tmp_path / "out.pt")], check=True, cwd=tmp_path, env=env, timeout=600)
    got = torch.load(tmp_path / "out.pt", weights_only=True)
    for key in files:
        assert torch.equal(got[key][:9], want[key][:9]), key  # NaN / inf rows: the default
        err = float(((got[key] - want[key]).abs() / want[key].abs().clamp_min(1.0)).max())
        assert err <= 1e-6, (key, err)
