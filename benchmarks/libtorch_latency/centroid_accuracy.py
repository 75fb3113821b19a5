"""Accuracy of the compact exact centroid (fuzzyrl.export_compact.CompactCentroid) on random controllers.

    python benchmarks/libtorch_latency/centroid_accuracy.py [N=60]

For N random controllers (1-3 inputs with 2-5 random triangles, trapezoids, shoulders and
vertical-edge trapezoids; 1-3 outputs on random universes; 3-15 random rules with ``any``
antecedents; min or product t-norm, 30 % with rule weights), 3000 inputs each (beyond the sets
too, 15 of them NaN or +-inf), prints: the largest |compact - controller| (float32) relative to
``max(1, |y|)`` and to the output's universe width, each one's distance from the exact centroid
(the controller in float64), and the float64 compact form's distance from it.
"""

from __future__ import annotations

import sys
import warnings

import torch

from fuzzyrl.export import compact, snapshot
from fuzzyrl.export_compact import CompactCentroid
from fuzzyrl.fuzzy import FuzzyController
from fuzzyrl.fuzzy.membership import Variable, left_shoulder, right_shoulder, trapezoid, triangle
from fuzzyrl.fuzzy.rules import RuleBase


def _sets(g, lo, hi, n, prefix):
    out = []
    for m in range(n):
        kind = int(torch.randint(0, 5, (1,), generator=g))
        p = sorted((lo + (hi - lo) * torch.rand(4, generator=g)).tolist())
        if kind == 4:  # a vertical rising edge
            p[1] = p[0]
        name = f"{prefix}{m}"
        if kind == 0:
            out.append(triangle(name, p[0], p[1], p[3]))
        elif kind in (1, 4):
            out.append(trapezoid(name, *p))
        elif kind == 2:
            out.append(left_shoulder(name, p[1], p[3]))
        else:
            out.append(right_shoulder(name, p[0], p[2]))
    return out


def random_centroid(seed: int) -> FuzzyController:
    g = torch.Generator().manual_seed(seed)
    n_in, n_out = (int(torch.randint(1, 4, (1,), generator=g)) for _ in range(2))
    ins = [Variable(f"x{i}", _sets(g, -1.0, 1.0, int(torch.randint(2, 6, (1,), generator=g)), f"a{i}_"), (-1, 1))
           for i in range(n_in)]
    outs = []
    for o in range(n_out):
        lo = float(torch.randn(1, generator=g)) * 2
        hi = lo + 0.5 + 3 * float(torch.rand(1, generator=g))
        outs.append(Variable(f"y{o}", _sets(g, lo, hi, int(torch.randint(2, 6, (1,), generator=g)), f"b{o}_"), (lo, hi)))
    r = int(torch.randint(3, 16, (1,), generator=g))
    ante = torch.stack([torch.randint(-1, len(v.terms), (r,), generator=g) for v in ins], 1)
    cons = torch.stack([torch.randint(0, len(v.terms), (r,), generator=g) for v in outs], 1)
    w = torch.rand(r, generator=g) if torch.rand(1, generator=g) < 0.3 else None
    tnorm = "min" if torch.rand(1, generator=g) < 0.6 else "product"
    return FuzzyController(ins, outs, RuleBase(ante, cons, weights=w), tnorm=tnorm, defuzz="centroid",
                           default=torch.randn(n_out, generator=g).tolist())


def main(n: int) -> None:
    rel = uni = c_exact = e_exact = f64 = 0.0
    worse = 0
    for seed in range(n):
        m = random_centroid(seed)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            c = compact(snapshot(m))
        assert isinstance(c, CompactCentroid), seed
        g = torch.Generator().manual_seed(seed)
        x = torch.rand(3000, m.num_inputs, generator=g) * 2.6 - 1.3
        x[:5] = float("nan")
        x[5:10, 0] = float("inf")
        x[10:15, -1] = -float("inf")
        m64 = snapshot(m).double()
        with torch.no_grad():
            want, got, exact = m(x), c(x), m64(x.double())
            got64 = compact(snapshot(m64))(x.double())
        assert torch.equal(got[:15], want[:15]), seed  # non-finite inputs: the default
        width = (m.universe[:, 1] - m.universe[:, 0]).double()
        d = (got - want).abs().double()
        rel = max(rel, float((d / want.abs().double().clamp_min(1.0)).max()))
        uni = max(uni, float((d / width).max()))
        ce = float(((got.double() - exact).abs() / width).max())
        ee = float(((want.double() - exact).abs() / width).max())
        c_exact, e_exact, worse = max(c_exact, ce), max(e_exact, ee), worse + (ce > ee)
        f64 = max(f64, float((got64 - exact).abs().max()))
    print(f"{n} controllers, 3000 inputs each")
    print(f"|compact - controller| (float32): max {rel:.3g} of max(1, |y|), {uni:.3g} of the universe")
    print(f"distance from the exact centroid (float64), of the universe: compact {c_exact:.3g}, controller {e_exact:.3g}; "
          f"compact farther than the controller in {worse} of {n}")
    print(f"float64 compact vs float64 controller: max {f64:.3g}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 60)
