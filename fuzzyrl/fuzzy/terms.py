r"""Every fuzzylite term type as one batched membership function with kind codes.

The general engine (:mod:`fuzzyrl.fuzzy.engine`) stores the sets of ``V`` variables as

* ``params [..., V, M, K]`` -- each set's parameters in fuzzylite's order (table below), padded
  with zeros; ``K`` is the widest set of the engine (at least 4: a Discrete set of ``n`` points
  needs ``2 n``, a Linear set ``I + 1``);
* ``kind [V, M]`` long -- the code of each set (``KINDS.index(name)``), ``-1`` for padding;
* ``height [..., V, M]`` -- fuzzylite's optional last parameter (1 when absent).

==================== ================================ =====================================
kind                 parameters                        membership (times the height)
==================== ================================ =====================================
Triangle             a b c                             0 outside [a, c], 1 at b, linear sides
Trapezoid            a b c d                           0 outside [a, d], 1 on [b, c]
Ramp                 start end                         linear from 0 at start to 1 at end
Gaussian             mean sd                           exp(-(x - m)^2 / 2 sd^2)
Bell                 center width slope                1 / (1 + |(x - c) / w|^(2 s))
Sigmoid              inflection slope                  1 / (1 + exp(-s (x - i)))
ZShape / SShape      start end                         quadratic spline from 1 to 0 / 0 to 1
PiShape              bl tl tr br                       SShape(bl, tl) * ZShape(tr, br)
SigmoidDifference    left rising falling right         |sig(r (x - l)) - sig(f (x - r))|
SigmoidProduct       left rising falling right         sig(r (x - l)) * sig(f (x - r))
Cosine               center width                      (1 + cos(2 pi (x - c) / w)) / 2 on c +- w/2
Spike                center width                      exp(-|10 (x - c) / w|)
Concave              inflection end                    (e - i) / (2e - i - x) below e, else 1
Arc                  start end                         quarter circle from start to end
Binary               start direction                   1 from start towards direction
Rectangle            start end                         1 on [start, end]
SemiEllipse          start end                         half ellipse on [start, end]
GaussianProduct      mean_a sd_a mean_b sd_b           left gaussian a, plateau, right gaussian b
Discrete             x1 y1 ... xn yn                   linear interpolation (np.interp)
Constant             value                             the value, whatever x
Linear               c1 ... cI k                       sum_i c_i x_i + k over the engine inputs
Function             (a formula, not a tensor)         :mod:`fuzzyrl.fuzzy.function`
==================== ================================ =====================================

Edge behaviour is fuzzylite's (pyfuzzylite 8): a NaN input gives NaN; a Ramp with start = end
is NaN; a Triangle/Trapezoid foot at ``-inf``/``inf`` is an open shoulder; a Rectangle or
SemiEllipse with start > end is swapped. Every branch fuzzylite does not take is computed with a
safe denominator, so gradients are finite: every continuous parameter of every kind gets a
gradient (Binary and Rectangle only move a step: their gradient is zero almost everywhere).

>>> import torch
>>> x = torch.tensor([[0.5]], dtype=torch.float64)                       # [N=1, V=1]
>>> p = torch.tensor([[[0.5, 0.25, 3.0, 0.0]]], dtype=torch.float64)     # [V, M, K]: Bell
>>> evaluate(x, p, torch.tensor([[KINDS.index("Bell")]]), torch.ones(1, 1, dtype=torch.float64))
tensor([[[1.]]], dtype=torch.float64)
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = [
    "KINDS",
    "ARITY",
    "MONOTONIC",
    "MAMDANI",
    "evaluate",
    "evaluate_broadcast",
    "tsukamoto",
    "kind_code",
]

KINDS = (
    "Triangle", "Trapezoid", "Ramp", "Gaussian", "Bell", "Sigmoid", "ZShape", "SShape",
    "PiShape", "SigmoidDifference", "SigmoidProduct", "Cosine", "Spike", "Concave", "Arc",
    "Binary", "Rectangle", "SemiEllipse", "GaussianProduct", "Discrete", "Constant", "Linear",
    "Function",
)  # fmt: skip
"""Kind names; a set's kind code is its index here."""

ARITY = {
    "Triangle": 3, "Trapezoid": 4, "Ramp": 2, "Gaussian": 2, "Bell": 3, "Sigmoid": 2,
    "ZShape": 2, "SShape": 2, "PiShape": 4, "SigmoidDifference": 4, "SigmoidProduct": 4,
    "Cosine": 2, "Spike": 2, "Concave": 2, "Arc": 2, "Binary": 2, "Rectangle": 2,
    "SemiEllipse": 2, "GaussianProduct": 4, "Constant": 1,
}  # fmt: skip
"""Parameters each fixed-arity kind takes (one more is its height)."""

MONOTONIC = ("Ramp", "Sigmoid", "ZShape", "SShape", "Concave", "Arc")
"""Kinds with an inverse (:func:`tsukamoto`), as fuzzylite's ``is_monotonic``."""

MAMDANI = tuple(k for k in KINDS if k not in ("Constant", "Linear", "Function"))
"""Kinds whose membership depends on ``x`` only (usable on any variable)."""


def kind_code(name: str) -> int:
    return KINDS.index(name)


def _safe(den: Tensor) -> Tensor:
    """A denominator that is never 0 (the branch using it is not taken where it would be)."""
    return torch.where(den == 0, 1.0, den)


def _sqrt0(v: Tensor) -> Tensor:
    """sqrt(v) for v >= 0 with a finite gradient at 0 (0 there)."""
    pos = v > 0
    return torch.where(pos, torch.sqrt(torch.where(pos, v, 1.0)), 0.0)


def _pow0(t: Tensor, p: Tensor) -> Tensor:
    """t ** p for t >= 0 and p > 0, with finite gradients at t = 0 (value 0)."""
    pos = t > 0
    return torch.where(pos, torch.exp(p * torch.log(torch.where(pos, t, 1.0))), 0.0)


def _gauss(x: Tensor, m: Tensor, sd: Tensor) -> Tensor:
    return torch.exp(-torch.square(x - m) / (2.0 * sd * sd))


def _zshape(x: Tensor, s: Tensor, e: Tensor) -> Tensor:
    w = _safe(e - s)
    return torch.where(
        x <= s, torch.ones_like(x),
        torch.where(x < 0.5 * (s + e), 1.0 - 2.0 * torch.square((x - s) / w),
                    torch.where(x < e, 2.0 * torch.square((x - e) / w), torch.zeros_like(x))),
    )  # fmt: skip


def _sshape(x: Tensor, s: Tensor, e: Tensor) -> Tensor:
    w = _safe(e - s)
    return torch.where(
        x <= s, torch.zeros_like(x),
        torch.where(x <= 0.5 * (s + e), 2.0 * torch.square((x - s) / w),
                    torch.where(x < e, 1.0 - 2.0 * torch.square((x - e) / w), torch.ones_like(x))),
    )  # fmt: skip


def _shape(name: str, x: Tensor, p: Tensor) -> Tensor:
    """Membership of kind ``name`` without height: ``x [..., V, 1]``, ``p [..., V, M, K]``."""
    q = p.unbind(-1)
    one, zero = torch.ones_like(x), torch.zeros_like(x)
    inf = math.inf
    if name == "Triangle":
        a, b, c = q[:3]
        return torch.where(
            (x < a) | (x > c), zero,
            torch.where((x == b) | ((a == -inf) & (x < b)) | ((c == inf) & (x > b)), one,
                        torch.where(x < b, (x - a) / _safe(b - a), (c - x) / _safe(c - b))),
        )  # fmt: skip
    if name == "Trapezoid":
        a, b, c, d = q[:4]
        return torch.where(
            (x < a) | (x > d), zero,
            torch.where(((b <= x) & (x <= c)) | ((a == -inf) & (x < b)) | ((d == inf) & (x > c)), one,
                        torch.where(x < b, (x - a) / _safe(b - a), (d - x) / _safe(d - c))),
        )  # fmt: skip
    if name == "Ramp":
        s, e = q[:2]
        inc, dec = s < e, s > e
        y = torch.where(
            inc & (e > x) & (x > s), (x - s) / _safe(e - s),
            torch.where(dec & (e < x) & (x < s), (s - x) / _safe(s - e),
                        ((inc & (x >= e)) | (dec & (x <= e))).to(x.dtype)),
        )  # fmt: skip
        return torch.where(inc == dec, torch.full_like(y, math.nan), y)
    if name == "Gaussian":
        return _gauss(x, q[0], q[1])
    if name == "Bell":
        c, w, s = q[:3]
        return 1.0 / (1.0 + _pow0(torch.abs((x - c) / w), 2.0 * s))
    if name == "Sigmoid":
        return torch.sigmoid(q[1] * (x - q[0]))
    if name == "ZShape":
        return _zshape(x, q[0], q[1])
    if name == "SShape":
        return _sshape(x, q[0], q[1])
    if name == "PiShape":
        return _sshape(x, q[0], q[1]) * _zshape(x, q[2], q[3])
    if name in ("SigmoidDifference", "SigmoidProduct"):
        left, rising, falling, right = q[:4]
        a = torch.sigmoid(rising * (x - left))
        b = torch.sigmoid(falling * (x - right))
        return torch.abs(a - b) if name == "SigmoidDifference" else a * b
    if name == "Cosine":
        c, w = q[:2]
        within = (x >= c - 0.5 * w) & (x <= c + 0.5 * w) & torch.isfinite(x)
        return torch.where(within, 0.5 * (1.0 + torch.cos(2.0 / w * math.pi * (x - c))), zero)
    if name == "Spike":
        c, w = q[:2]
        return torch.exp(-torch.abs(10.0 / w * (x - c)))
    if name == "Concave":
        i, e = q[:2]
        inc, dec = (i <= e) & (x < e), (i >= e) & (x > e)
        return torch.where(
            inc, (e - i) / _safe(2.0 * e - i - x),
            torch.where(dec, (i - e) / _safe(i - 2.0 * e + x), one),
        )  # fmt: skip
    if name == "Arc":
        s, e = q[:2]
        r = e - s
        c = s + r
        left, right = s > e, s < e
        inside = (left & (c <= x) & (x <= s)) | (right & (s <= x) & (x <= c))
        outside = ((left & (x < e)) | (right & (x > e))).to(x.dtype)
        return torch.where(inside, _sqrt0(r * r - torch.square(x - c)) / _safe(torch.abs(r)), outside)
    if name == "Binary":
        s, d = q[:2]
        return (((d > s) & (x >= s)) | ((d < s) & (x <= s))).to(x.dtype)
    if name == "Rectangle":
        s, e = torch.minimum(q[0], q[1]), torch.maximum(q[0], q[1])
        return ((s <= x) & (x <= e)).to(x.dtype)
    if name == "SemiEllipse":
        s, e = torch.minimum(q[0], q[1]), torch.maximum(q[0], q[1])
        r = (e - s) / 2
        c = s + r
        inside = (x >= s) & (x <= e)
        return torch.where(inside, _sqrt0(r * r - torch.square(x - c)) / _safe(r), zero)
    if name == "GaussianProduct":
        ma, sa, mb, sb = q[:4]
        a = torch.where(x < ma, _gauss(x, ma, sa), one)
        b = torch.where(x > mb, _gauss(x, mb, sb), one)
        return a * b
    if name == "Discrete":
        # np.interp as a sum of clamped segments (pairs padded by repeating the last point):
        # y(x) = y1 + sum_j clamp((x - x_j) / (x_{j+1} - x_j), 0, 1) (y_{j+1} - y_j).
        xs, ys = p[..., 0::2], p[..., 1::2]
        x0, x1 = xs[..., :-1], xs[..., 1:]
        dy = ys[..., 1:] - ys[..., :-1]
        xe = x.unsqueeze(-1)
        width = x1 - x0
        frac = torch.where(width > 0, ((xe - x0) / _safe(width)).clamp(0.0, 1.0), (xe >= x0).to(x.dtype))
        return ys[..., 0] + (frac * dy).sum(-1)
    if name == "Constant":
        return q[0].expand(torch.broadcast_shapes(q[0].shape, x.shape))
    raise ValueError(f"term kind {name!r} has no membership over x (Linear and Function are consequents)")


def evaluate(x: Tensor, params: Tensor, kind: Tensor, height: Tensor) -> Tensor:
    """Membership degrees of each variable's value in each of its sets.

    Args:
        x: ``[..., V]`` crisp values.
        params: ``[..., V, M, K]`` parameters (module doc); broadcast against ``x``.
        kind: ``[V, M]`` long kind codes (``-1`` padding: membership 0).
        height: ``[..., V, M]`` heights.

    Returns:
        ``[..., V, M]``; NaN where ``x`` is NaN (as fuzzylite).
    """
    return evaluate_broadcast(x.unsqueeze(-1), params, kind, height)


def evaluate_broadcast(xe: Tensor, params: Tensor, kind: Tensor, height: Tensor) -> Tensor:
    """:func:`evaluate` for any layout: ``xe``, ``params[..., 0]``, ``kind`` and ``height``
    broadcast to the result's shape (the engine evaluates ``[V, M, P, N]`` this way, with the
    variable and set dims first so that picking sets is a copy of whole rows)."""
    shape = torch.broadcast_shapes(xe.shape, params.shape[:-1], kind.shape)
    codes = torch.unique(kind).tolist()
    benign = torch.arange(1, params.shape[-1] + 1, dtype=params.dtype, device=params.device)
    mu = None
    for code in codes:
        if code < 0:
            continue
        name = KINDS[code]
        if name in ("Linear", "Function"):
            continue  # consequent-only: evaluated by the engine
        if len(codes) == 1:  # one kind everywhere: no masking (the common engine)
            mu = _shape(name, xe, params).expand(shape)
            continue
        mine = kind == code
        # other kinds' (and padding) parameters replaced by a benign set, so no branch of
        # this kind's formula sees a zero width: gradients stay finite everywhere
        p = torch.where(mine.unsqueeze(-1), params, benign)
        val = _shape(name, xe, p)
        mu = torch.where(mine, val, torch.zeros_like(val) if mu is None else mu)
    if mu is None:
        mu = torch.zeros(shape, dtype=params.dtype, device=params.device)
    elif len(codes) > 1 or codes[0] < 0:
        mu = torch.where(kind >= 0, mu, torch.zeros_like(mu))  # padding (and Linear/Function) 0
    if height.requires_grad or not bool((height == 1).all()):
        mu = mu * height
    if bool(torch.isnan(xe).any()):
        constant = kind == KINDS.index("Constant")  # fuzzylite: a Constant ignores x, NaN included
        mu = torch.where(torch.isnan(xe) & ~constant, torch.full_like(mu, math.nan), mu)
    return mu.expand(shape)


def tsukamoto(y: Tensor, params: Tensor, kind: Tensor, height: Tensor) -> Tensor:
    """The value ``z`` where a monotonic set reaches the degree ``y`` (fuzzylite's ``tsukamoto``).

    Args:
        y: ``[..., M]`` activation degrees; params ``[..., M, K]``; kind ``[M]``; height ``[..., M]``.

    Returns:
        ``[..., M]``; NaN for kinds without an inverse.
    """
    q = params.unbind(-1)
    h = height
    out = torch.full_like(y, math.nan)
    for code in torch.unique(kind).tolist():
        name = KINDS[code] if code >= 0 else None
        if name == "Ramp":
            s, e = q[:2]
            z = s + (e - s) * y / h
        elif name == "Sigmoid":
            i, s = q[:2]
            z = i + torch.log(h / y - 1.0) / -s
        elif name == "Concave":
            i, e = q[:2]
            z = h * (i - e) / y + 2 * e - i
        elif name == "SShape":
            s, e = q[:2]
            z = torch.where(y <= h / 2.0, s + (e - s) * torch.sqrt(y / (2 * h)),
                            e - (e - s) * torch.sqrt((h - y) / (2 * h)))  # fmt: skip
        elif name == "ZShape":
            s, e = q[:2]
            z = torch.where(y <= h / 2.0, e - (e - s) * torch.sqrt(y / (2 * h)),
                            s + (e - s) * torch.sqrt((h - y) / (2 * h)))  # fmt: skip
        elif name == "Arc":
            s, e = q[:2]
            r = e - s
            c = s + r
            sign = torch.where(s < e, -torch.ones_like(s), torch.ones_like(s))
            z = c + sign * torch.sqrt(r * r - torch.square(y * r / h))
        else:
            continue
        out = torch.where(kind == code, z, out)  # (degrees 0 or 1 give fuzzylite's +-inf / nan)
    return out
