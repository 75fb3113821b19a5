"""fuzzylite's t-norms, s-norms and hedges as batched torch functions.

``a, b`` are tensors of degrees in [0, 1] (broadcast); every function is elementwise. The
formulas are pyfuzzylite 8's, including its edge cases (Hamacher at 0 or 1, drastic at 1).
:func:`snorm_reduce` folds an s-norm over a dimension in closed form where one exists
(Maximum, AlgebraicSum ``1 - prod(1 - v)``, EinsteinSum ``tanh(sum atanh v)``, Bounded and
Unbounded sums) and with a loop over that dimension otherwise; 0 is every s-norm's identity,
so padding with 0 is free.

>>> import torch
>>> a, b = torch.tensor([0.5]), torch.tensor([0.5])
>>> tnorm("EinsteinProduct", a, b), snorm("AlgebraicSum", a, b), hedge("extremely", a)
(tensor([0.2000]), tensor([0.7500]), tensor([0.5000]))
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["TNORMS", "SNORMS", "HEDGES", "tnorm", "snorm", "snorm_reduce", "hedge"]

TNORMS = (
    "Minimum", "AlgebraicProduct", "BoundedDifference", "DrasticProduct", "EinsteinProduct",
    "HamacherProduct", "NilpotentMinimum",
)  # fmt: skip
SNORMS = (
    "Maximum", "AlgebraicSum", "BoundedSum", "DrasticSum", "EinsteinSum", "HamacherSum",
    "NilpotentMaximum", "NormalizedSum", "UnboundedSum",
)  # fmt: skip
HEDGES = ("any", "not", "very", "somewhat", "seldom", "extremely")


def _safe(den: Tensor) -> Tensor:
    return torch.where(den == 0, torch.ones_like(den), den)


def _sqrt0(v: Tensor) -> Tensor:
    """sqrt with a finite (zero) gradient at 0, where the true one is infinite."""
    pos = v > 0
    return torch.where(pos, torch.sqrt(torch.where(pos, v, torch.ones_like(v))), torch.where(v == 0, v, torch.full_like(v, math.nan).detach()))


def tnorm(name: str, a: Tensor, b: Tensor) -> Tensor:
    """The t-norm ``name`` (one of :data:`TNORMS`) of ``a`` and ``b``."""
    if name == "Minimum":
        return torch.minimum(a, b)
    if name == "AlgebraicProduct":
        return a * b
    if name == "BoundedDifference":
        return torch.clamp_min(a + b - 1.0, 0.0)
    if name == "DrasticProduct":
        return torch.where(torch.maximum(a, b) == 1.0, torch.minimum(a, b), torch.zeros_like(a * b))
    if name == "EinsteinProduct":
        return (a * b) / (2.0 - (a + b - a * b))
    if name == "HamacherProduct":
        s = a + b
        return torch.where(s != 0.0, (a * b) / _safe(s - a * b), torch.zeros_like(s))
    if name == "NilpotentMinimum":
        return torch.where(a + b > 1.0, torch.minimum(a, b), torch.zeros_like(a * b))
    raise ValueError(f"t-norm {name!r} is not one of {', '.join(TNORMS)}")


def snorm(name: str, a: Tensor, b: Tensor) -> Tensor:
    """The s-norm ``name`` (one of :data:`SNORMS`) of ``a`` and ``b``."""
    if name == "Maximum":
        return torch.maximum(a, b)
    if name == "AlgebraicSum":
        return a + b - a * b
    if name == "BoundedSum":
        return torch.clamp_max(a + b, 1.0)
    if name == "DrasticSum":
        return torch.where(torch.minimum(a, b) == 0.0, torch.maximum(a, b), torch.ones_like(a * b))
    if name == "EinsteinSum":
        return (a + b) / (1.0 + a * b)
    if name == "HamacherSum":
        p = a * b
        # ill-conditioned as ab -> 1: rounding can overshoot 1 (then 2 on the next fold); clamp
        s = ((a + b - 2.0 * p) / _safe(1.0 - p)).clamp(0.0, 1.0)
        return torch.where(p != 1.0, s, torch.ones_like(p))
    if name == "NilpotentMaximum":
        return torch.where(a + b < 1.0, torch.maximum(a, b), torch.ones_like(a * b))
    if name == "NormalizedSum":
        return (a + b) / torch.clamp_min(a + b, 1.0)
    if name == "UnboundedSum":
        return a + b
    raise ValueError(f"s-norm {name!r} is not one of {', '.join(SNORMS)}")


def snorm_reduce(name: str, v: Tensor, dim: int = -1) -> Tensor:
    """Fold the s-norm ``name`` over ``dim`` (starting from 0, as fuzzylite's aggregation)."""
    if v.shape[dim] == 0:
        return torch.zeros_like(v.sum(dim))
    if name == "Maximum":
        return v.amax(dim)
    if name == "AlgebraicSum":
        return 1.0 - torch.prod(1.0 - v, dim)
    if name == "UnboundedSum":
        return v.sum(dim)
    if name == "BoundedSum":
        return torch.clamp_max(v.sum(dim), 1.0)
    if name == "EinsteinSum":  # (a + b) / (1 + ab) is tanh addition
        return torch.tanh(torch.atanh(v).sum(dim))
    out = None
    for part in v.unbind(dim):
        out = part if out is None else snorm(name, out, part)
    return out


def hedge(name: str, x: Tensor) -> Tensor:
    """The hedge ``name`` (one of :data:`HEDGES`) applied to degrees ``x``."""
    if name == "any":
        return torch.ones_like(x)
    if name == "not":
        return 1.0 - x
    if name == "very":
        return x * x
    if name == "somewhat":
        return _sqrt0(x)
    if name == "extremely":
        return torch.where(x <= 0.5, 2 * x * x, 1 - 2 * (1 - x) * (1 - x))
    if name == "seldom":
        return torch.where(x <= 0.5, _sqrt0(0.5 * x), 1 - _sqrt0(0.5 * (1 - x)))
    raise ValueError(f"hedge {name!r} is not one of {', '.join(HEDGES)}")
