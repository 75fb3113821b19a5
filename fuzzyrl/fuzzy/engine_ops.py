"""The general engine's batched pieces: hedges, the midpoint-rule defuzzifiers, lock-previous,
the max-fold of implied sets, and the constrained parametrisation of the sets.

Pure functions over tensors; :class:`~fuzzyrl.fuzzy.engine.FuzzyEngine` calls them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

from . import norms
from .engine_spec import INTEGRAL

__all__ = ["integral_defuzzify", "lock_previous", "params_from_raw", "raw_from_params"]


def _apply_hedges(hedges: Sequence[str], x: Tensor) -> Tensor:
    for h in reversed(hedges):
        x = norms.hedge(h, x)
    return x


def integral_defuzzify(name: str, y: Tensor, grid: Tensor) -> Tensor:
    """fuzzylite's integral defuzzifiers on the midpoint grid.

    Args:
        name: one of :data:`INTEGRAL`.
        y: ``[..., G]`` aggregated membership at the grid points; grid: ``[G]``.

    Returns:
        ``[...]``; NaN where the set is empty (as fuzzylite).
    """
    nan = torch.full_like(y[..., 0], math.nan)
    if name == "Centroid":  # (not a matrix-vector product: its sum order depends on the rows)
        area = y.sum(-1)
        ok = area != 0
        return torch.where(ok, (y * grid).sum(-1) / torch.where(ok, area, torch.ones_like(area)), nan)
    if name == "Bisector":
        cum = torch.nan_to_num(y, nan=0.0).cumsum(-1)
        total = cum[..., -1:]
        ok = total[..., 0] != 0
        dist = torch.abs(cum / torch.where(total != 0, total, torch.ones_like(total)) - 0.5)
        hit = dist == dist.amin(-1, keepdim=True)
        z = (hit * grid).sum(-1) / hit.sum(-1)
        return torch.where(ok, z, nan)
    ymax = y.amax(-1, keepdim=True)
    hit = (y > 0) & (y == ymax)
    any_hit = hit.any(-1)
    if name == "MeanOfMaximum":
        z = (hit * grid).sum(-1) / hit.sum(-1).clamp_min(1)
    elif name == "SmallestOfMaximum":
        z = torch.where(hit, grid, torch.full_like(y, math.inf)).amin(-1)
    elif name == "LargestOfMaximum":
        z = torch.where(hit, grid, torch.full_like(y, -math.inf)).amax(-1)
    else:
        raise ValueError(f"integral defuzzifier {name!r} is not one of {', '.join(INTEGRAL)}")
    return torch.where(any_hit, z, nan)


def lock_previous(values: Tensor, previous: Tensor) -> Tensor:
    """fuzzylite's lock-previous: each NaN takes the last non-NaN value before it.

    Args:
        values: ``[..., N, O]`` outputs in row order; previous: ``[..., O]`` the value before
            row 0 (leading dims: independent population members).

    Returns:
        ``[..., N, O]`` (rows before the first non-NaN take ``previous``).
    """
    n = values.shape[-2]
    idx = torch.arange(n, device=values.device).unsqueeze(-1).expand_as(values)
    idx = torch.where(torch.isnan(values), torch.full_like(idx, -1), idx)
    last = torch.cummax(idx, dim=-2).values
    filled = torch.gather(values, -2, last.clamp_min(0))
    return torch.where(last >= 0, filled, previous.to(values.dtype).unsqueeze(-2).expand_as(values))


def _fold_max_tnorm(imp: str, h: Tensor, sets: Tensor) -> Tensor:
    """``max_k T(h[k], sets[:, k])``: ``h [K', P', N]``, ``sets [P', K', G]`` -> ``[P', N, G]``.

    Folded term by term into one ``[P', N, G]`` buffer instead of materialising ``[K', P', N,
    G]`` (the aggregation's memory traffic is the cost of a Mamdani engine); in place when
    nothing needs a gradient, for Minimum / AlgebraicProduct (the implications with an
    ``out=``).
    """
    inplace = not (torch.is_grad_enabled() and (h.requires_grad or sets.requires_grad))
    op = {"Minimum": torch.minimum, "AlgebraicProduct": torch.mul}.get(imp) if inplace else None
    y = tmp = None
    for k in range(h.shape[0]):
        hk, sk = h[k, :, :, None], sets[:, None, k]
        if op is None:
            t = norms.tnorm(imp, hk, sk)
            y = t if y is None else torch.maximum(y, t)
        elif y is None:
            y = op(hk, sk)
        else:
            tmp = torch.empty_like(y) if tmp is None else tmp
            op(hk, sk, out=tmp)
            torch.maximum(y, tmp, out=y)
    return y


# --------------------------------------------------------------------------------------------
# Constrained parametrisation of the set parameters.
# --------------------------------------------------------------------------------------------

_IDENTITY, _POSITIVE, _START, _INCREMENT = 0, 1, 2, 3
_TRANSFORMS = {
    "Triangle": (_START, _INCREMENT, _INCREMENT),
    "Trapezoid": (_START, _INCREMENT, _INCREMENT, _INCREMENT),
    "PiShape": (_START, _INCREMENT, _INCREMENT, _INCREMENT),
    "Gaussian": (_IDENTITY, _POSITIVE),
    "Bell": (_IDENTITY, _POSITIVE, _POSITIVE),
    "Cosine": (_IDENTITY, _POSITIVE),
    "Spike": (_IDENTITY, _POSITIVE),
    "GaussianProduct": (_IDENTITY, _POSITIVE, _IDENTITY, _POSITIVE),
}
"""Per-slot transform of each kind (others, and sets with an infinite or unordered parameter,
are stored as they are): ordered breakpoints as the start plus softplus increments, widths,
standard deviations and Bell slopes through a softplus."""
_MIN_WIDTH = 1e-6  # increments and widths below this are stored as this


def _softplus_inverse(y: Tensor) -> Tensor:
    y = y.clamp_min(_MIN_WIDTH)
    return y + torch.log(-torch.expm1(-y))


def params_from_raw(raw: Tensor, transform: Tensor) -> Tensor:
    """``raw [..., V, M, K]`` -> set parameters, always valid where ``transform [V, M, K]`` says.

    Chains (``_START`` then ``_INCREMENT`` slots) begin at slot 0, so one cumulative sum gives
    ``a, a + sp(r1), a + sp(r1) + sp(r2), ...``; ``_POSITIVE`` slots are ``softplus(raw)``.
    """
    sp = torch.nn.functional.softplus(raw)
    chain = torch.where(transform == _START, raw, torch.where(transform == _INCREMENT, sp, torch.zeros_like(raw)))
    ordered = torch.cumsum(chain, -1)
    return torch.where(transform >= _START, ordered, torch.where(transform == _POSITIVE, sp, raw))


def raw_from_params(params: Tensor, transform: Tensor) -> Tensor:
    """Inverse of :func:`params_from_raw` (gaps and widths below 1e-6 are stored as 1e-6)."""
    gaps = torch.diff(params, dim=-1, prepend=torch.zeros_like(params[..., :1]))
    inc = _softplus_inverse(gaps)
    pos = _softplus_inverse(params)
    return torch.where(transform == _INCREMENT, inc, torch.where(transform == _POSITIVE, pos, params))
