r"""Fuzzy inference as pure batched functions: firing strengths and defuzzification.

Shapes use the house letters: ``R`` rules, ``I`` inputs, ``M`` sets per input, ``O`` outputs,
``K`` sets per output, and free leading dims ``...`` (population and batch).

* :func:`firing_strength` -- rule truth values with the min (Mamdani, P0) or product (P1) t-norm.
* :func:`weighted_average` -- height / TSK-0 / centre of area over per-rule singletons,
  :math:`y = \sum_r w_r y_r / \sum_r w_r` (P0 eq 2, P1 eq 1).
* :func:`singleton_coa` -- Mamdani with singleton output sets: per-set height
  :math:`h_k = \max_{r \to k} w_r`, then :math:`y = \sum_k h_k z_k / \sum_k h_k`.
* :func:`centroid` -- Mamdani max-min: each output set clipped at its height, max-aggregated,
  centroid of the envelope over the output universe. Exact and differentiable for
  piecewise-linear sets (:func:`centroid_plan` + :func:`centroid_exact`), or on a grid for any
  shape (:func:`centroid_grid`).

When no rule fires (all strengths 0) every defuzzifier returns the given ``default`` -- never
NaN, in values or gradients -- and a boolean ``fired`` mask says where that happened.

Exact centroid, the idea. Sort, once per controller, every point where some output set's
membership can bend: each set's ``a, b, c, d``, the universe ends, and every crossing of two
sets' edges. Between two consecutive points each set is a straight line and no two lines cross,
so their order is fixed. On such an interval, with lines sorted high to low
:math:`\mu_{(1)} \ge \dots \ge \mu_{(m)}` and running maxima of their clip heights
:math:`M_r = \max_{s \le r} h_{(s)}`, the envelope exceeds a level ``t`` exactly where the
first line with :math:`M_r > t` does. So

.. math:: \int E\,du = \sum_r \int_{M_{r-1}}^{M_r} |\{u: \mu_{(r)}(u) > t\}|\,dt,

a closed form per (interval, rank) -- and the same for the first moment. No per-sample sort,
no grid, exact to rounding, and smooth in both the heights and the set parameters.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor

from . import membership as mf

__all__ = [
    "finite_samples",
    "firing_strength",
    "weighted_average",
    "grid_weighted_average",
    "rules_by_term",
    "term_heights",
    "singleton_coa",
    "CentroidPlan",
    "centroid_plan",
    "centroid_exact",
    "centroid_grid",
    "TNORMS",
]

TNORMS = ("min", "product")


def finite_samples(x: Tensor) -> tuple[Tensor, Tensor]:
    """``x: [..., I]`` -> (``x`` with non-finite entries replaced by 0, ``finite [..., 1]`` bool).

    The caller evaluates the sanitised ``x`` (so nothing non-finite reaches the membership maths
    or its backward pass) and masks each sample whose ``finite`` is False with ``torch.where``
    (zero gradient there). No host sync. Few ops for small batches (the batch-1 control call is
    op-bound); for large ones, ``0 * x`` is 0 for a finite entry and NaN for NaN or +-inf, so one
    matrix-vector product with ones flags a sample: 4-8x faster on CPU than
    ``isfinite(x).all(-1)``, a reduction over a short last dim (0.2 vs 0.8 ms at N = 1e5, I = 2;
    0.4 vs 3.3 ms at I = 7). The branch is on the shape, never on values, and is not taken while
    tracing (``torch.export`` with a dynamic batch would otherwise guard on the size).
    """
    tracing = torch.compiler.is_compiling() or torch.compiler.is_exporting()
    if not tracing and x.numel() >= 8192:
        flat = x.detach().reshape(-1, x.shape[-1])
        finite = torch.mv(flat * 0, flat.new_ones(flat.shape[-1])).eq(0).reshape(*x.shape[:-1], 1)
    else:
        finite = torch.isfinite(x).all(-1, keepdim=True)
    return torch.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0), finite


def firing_strength(
    mu: Tensor, antecedents: Tensor, weights: Tensor | None = None, tnorm: str = "product"
) -> Tensor:
    """Rule firing strengths.

    Args:
        mu: ``[..., I, M]`` membership degrees.
        antecedents: ``[R, I]`` long set index per input, -1 for "any".
        weights: ``[R]`` rule weights (multiply the strength), or None.
        tnorm: ``"min"`` or ``"product"``.

    Returns:
        ``[..., R]`` strengths in [0, 1].
    """
    n_in, n_sets = mu.shape[-2], mu.shape[-1]
    n_rules = antecedents.shape[0]
    # "any" points at an extra column of ones; one flat index_select gathers [..., R, I].
    ones = torch.ones_like(mu[..., :1, 0])
    flat = torch.cat([mu.flatten(-2), ones], dim=-1)
    rows = torch.arange(n_in, device=mu.device) * n_sets
    idx = torch.where(antecedents < 0, n_in * n_sets, antecedents + rows).reshape(-1)
    picked = flat.index_select(-1, idx).unflatten(-1, (n_rules, n_in))
    if tnorm == "product":
        w = picked.prod(-1)
    elif tnorm == "min":
        w = picked.amin(-1)
    else:
        raise ValueError(f"tnorm: {tnorm!r} is not one of {', '.join(map(repr, TNORMS))}")
    if weights is not None:
        w = w * weights
    return w


def _safe_ratio(num: Tensor, den: Tensor, default: Tensor | float) -> tuple[Tensor, Tensor]:
    """num / den where den > 0, else default; NaN-free gradients. den: [...], num: [..., O]."""
    fired = den > 0
    safe = torch.where(fired, den, torch.ones_like(den))
    out = num / safe.unsqueeze(-1)
    default = torch.as_tensor(default, dtype=out.dtype, device=out.device)
    return torch.where(fired.unsqueeze(-1), out, default.expand_as(out)), fired


def weighted_average(
    w: Tensor, y: Tensor, default: Tensor | float = 0.0
) -> tuple[Tensor, Tensor]:
    """Height defuzzification / TSK-0: ``sum_r w_r y_r / sum_r w_r``.

    Args:
        w: ``[..., R]`` firing strengths.
        y: ``[R, O]`` or ``[..., R, O]`` per-rule crisp consequents (broadcast against ``w``).
        default: value(s) ``[O]`` where nothing fires.

    Returns:
        ``(out [..., O], fired [...])``.
    """
    per_sample = y.dim() == w.dim() + 1
    num = (w.unsqueeze(-2) @ y).squeeze(-2) if per_sample else w @ y
    return _safe_ratio(num, w.sum(-1), default)


def grid_weighted_average(
    mu: Tensor, sizes: list[int], y: Tensor, default: Tensor | float = 0.0, population: bool = False
) -> tuple[Tensor, Tensor]:
    """Weighted average for a *full-grid* rule base with the product t-norm, without forming the
    ``R = prod(sizes)`` rule strengths: strength is separable, so

    ``num = einsum(mu_1, ..., mu_I, Y)`` and ``den = prod_i sum_m mu_im``.

    Args:
        mu: ``[..., N, I, M]`` memberships; sizes: sets per input (rules in :func:`~fuzzyrl.fuzzy.rules.full_grid`
            order); y: ``[R, O]`` shared or ``[..., R, O]`` per population member (``population``).

    Returns:
        ``(out [..., N, O], fired [..., N])``, equal to :func:`firing_strength` + :func:`weighted_average`.
    """
    letters = "abcdefghijklm"[: len(sizes)]
    parts = [mu[..., i, : sizes[i]] for i in range(len(sizes))]
    table = y.reshape(*y.shape[:-2], *sizes, y.shape[-1])
    if population:
        eq = ",".join(f"...n{c}" for c in letters) + f",...{letters}o->...no"
    else:
        eq = ",".join(f"...{c}" for c in letters) + f",{letters}o->...o"
    num = torch.einsum(eq, *parts, table)
    den = parts[0].sum(-1)
    for part in parts[1:]:
        den = den * part.sum(-1)
    return _safe_ratio(num, den, default)


def rules_by_term(consequents: Tensor, num_terms: int) -> Tensor:
    """For each output set, the rules concluding in it, padded with ``R`` (a rule that never fires).

    Args:
        consequents: ``[*P, R, O]`` long set indices.

    Returns:
        ``[*P, O, K, L]`` long, ``L`` = most rules concluding in one set.
    """
    n_rules = consequents.shape[-2]
    hit = F.one_hot(consequents, num_terms).transpose(-3, -1).transpose(-3, -2).bool()  # [*P, O, K, R]
    width = max(int(hit.sum(-1).max()), 1)
    table = torch.argsort((~hit).to(torch.int8), dim=-1, stable=True)[..., :width]
    return torch.where(torch.gather(hit, -1, table), table, n_rules)


def term_heights(w: Tensor, table: Tensor) -> Tensor:
    """Height of each output set: the max strength of the rules concluding in it.

    Args:
        w: ``[..., R]`` firing strengths (>= 0).
        table: ``[O, K, L]`` or ``[*P, 1, O, K, L]`` from :func:`rules_by_term` (``*P`` leading
            dims of ``w`` followed by a broadcast dim for the batch).

    Returns:
        ``[..., O, K]`` heights in [0, 1].
    """
    w = torch.cat([w, torch.zeros_like(w[..., :1])], dim=-1)
    if table.dim() == 3:
        picked = w.index_select(-1, table.reshape(-1)).unflatten(-1, table.shape)
    else:
        flat = table.flatten(-3)
        picked = torch.gather(w, -1, flat.expand(*w.shape[:-1], flat.shape[-1])).unflatten(-1, table.shape[-3:])
    return picked.amax(-1)


def singleton_coa(
    w: Tensor, table: Tensor, values: Tensor, default: Tensor | float = 0.0
) -> tuple[Tensor, Tensor]:
    """Centre of area over singleton output sets with max aggregation.

    Args:
        w: ``[..., R]`` firing strengths; table: from :func:`rules_by_term` (see
        :func:`term_heights`); values: ``[..., O, K]`` the singletons' positions;
        default: ``[O]`` or scalar.

    Returns:
        ``(out [..., O], fired [...])``.
    """
    h = term_heights(w, table)
    den = h.sum(-1)  # [..., O]
    fired = den > 0
    safe = torch.where(fired, den, torch.ones_like(den))
    out = (h * values).sum(-1) / safe
    default = torch.as_tensor(default, dtype=out.dtype, device=out.device)
    return torch.where(fired, out, default.expand_as(out)), w.sum(-1) > 0


# --------------------------------------------------------------------------------------------
# Exact Mamdani centroid for piecewise-linear output sets.
# --------------------------------------------------------------------------------------------


class CentroidPlan(NamedTuple):
    """Per-controller precomputation for :func:`centroid_exact` (independent of the inputs).

    All ``[..., O, J, L]``: ``J`` elementary intervals that some output set covers, ``L`` lines
    (sets) active on the busiest interval, ranked high to low; padding is all zeros. For a line
    with lower/upper end values ``lo, hi`` on ``[u0, u1]`` (width ``du``) and a clip level ``t``,
    with ``f = clamp((t - lo) / (hi - lo), 0, 1)`` and ``below = min(t, lo)``::

        area(t)   = du * below + f * (a1 + a2 * f)
        moment(t) = m0 * below + f * (c1 + f * (c2 + c3 * f))
    """

    order: Tensor
    """long: output set index of each rank."""
    lo: Tensor
    """lower end value of the line on the interval."""
    inv_span: Tensor
    """1 / (hi - lo), 0 for a flat line."""
    du: Tensor
    """interval width."""
    a1: Tensor
    a2: Tensor
    m0: Tensor
    """first moment of the whole interval, (u1^2 - u0^2) / 2."""
    c1: Tensor
    c2: Tensor
    c3: Tensor


def _edge_lines(params: Tensor, kind: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Rising and falling edges as lines y = s (u - x0): slopes [.., K, 2], zeros [.., K, 2], ok."""
    a, b, c, d = params.unbind(-1)
    rise_ok = (b > a) & (kind != mf.LEFT_SHOULDER)
    fall_ok = (d > c) & (kind != mf.RIGHT_SHOULDER)
    one = torch.ones_like(a)
    s_rise = torch.where(rise_ok, 1.0 / torch.where(rise_ok, b - a, one), torch.zeros_like(a))
    s_fall = torch.where(fall_ok, -1.0 / torch.where(fall_ok, d - c, one), torch.zeros_like(a))
    slopes = torch.stack([s_rise, s_fall], -1)
    zeros = torch.stack([a, d], -1)
    return slopes, zeros, torch.stack([rise_ok, fall_ok], -1)


def centroid_plan(params: Tensor, kind: Tensor, valid: Tensor, universe: Tensor) -> CentroidPlan:
    """Elementary intervals and line orders for the exact centroid.

    Args:
        params: ``[..., O, K, 4]`` output-set quadruples (piecewise-linear kinds only).
        kind, valid: ``[O, K]``.
        universe: ``[O, 2]`` (lo, hi) of each output; sets are truncated to it.

    Returns:
        a :class:`CentroidPlan`; differentiable w.r.t. ``params``.
    """
    if bool((valid & (kind == mf.GAUSSIAN)).any()):
        raise ValueError("exact centroid needs piecewise-linear output sets; use method='grid'")
    *lead, n_out, n_terms, _ = params.shape
    dtype = params.dtype
    params = mf.tie(params, kind)
    universe = universe.to(dtype)
    lo = universe[:, 0].expand(*lead, n_out)
    hi = universe[:, 1].expand(*lead, n_out)
    # Candidate breakpoints: set corners and pairwise crossings of edge lines.
    slopes, zeros, ok = _edge_lines(params, kind)
    ok = ok & valid.unsqueeze(-1)
    s = slopes.reshape(*lead, n_out, 2 * n_terms)
    x0 = zeros.reshape(*lead, n_out, 2 * n_terms)
    okf = ok.reshape(*lead, n_out, 2 * n_terms)
    s1, s2 = s.unsqueeze(-1), s.unsqueeze(-2)
    denom = s1 - s2
    cross_ok = okf.unsqueeze(-1) & okf.unsqueeze(-2) & (denom.abs() > 1e-12)
    iu = torch.triu_indices(2 * n_terms, 2 * n_terms, offset=1, device=params.device)
    num = s1 * x0.unsqueeze(-1) - s2 * x0.unsqueeze(-2)
    cross = num / torch.where(cross_ok, denom, torch.ones_like(denom))
    cross = torch.where(cross_ok, cross, lo[..., None, None].expand_as(cross))
    cross = cross[..., iu[0], iu[1]]
    corners = torch.where(valid.unsqueeze(-1), params, lo[..., None, None].expand_as(params))
    pts = torch.cat(
        [lo.unsqueeze(-1), hi.unsqueeze(-1), corners.reshape(*lead, n_out, -1), cross], dim=-1
    )
    pts = torch.minimum(torch.maximum(pts, lo.unsqueeze(-1)), hi.unsqueeze(-1))
    pts, _ = torch.sort(pts, dim=-1)
    u0, u1 = pts[..., :-1], pts[..., 1:]  # [..., O, J]
    # Line of each set on each interval, from two interior points (exact one-sided limits, so
    # vertical edges at an interval end are handled).
    width = u1 - u0
    q1 = u0 + 0.25 * width  # [..., O, J], evaluated against sets [..., O, 1, K]
    q3 = u0 + 0.75 * width
    p = params.unsqueeze(-3)  # [..., O, 1, K, 4]
    m1 = mf.evaluate(q1, p, kind.unsqueeze(-2), valid.unsqueeze(-2), has_gaussian=False)
    m3 = mf.evaluate(q3, p, kind.unsqueeze(-2), valid.unsqueeze(-2), has_gaussian=False)
    v0 = (1.5 * m1 - 0.5 * m3).clamp(0.0, 1.0)  # [..., O, J, K]
    v1 = (1.5 * m3 - 0.5 * m1).clamp(0.0, 1.0)
    active = (v0 + v1 > 0) & (width > 0).unsqueeze(-1)
    # Keep intervals where something is active, and per interval the active lines high to low.
    mid = torch.where(active, 0.5 * (v0 + v1), torch.full_like(v0, -1.0))
    order = torch.argsort(mid.detach(), dim=-1, descending=True)
    n_lines = int(active.sum(-1).max()) if active.numel() else 0
    n_lines = max(n_lines, 1)
    order = order[..., :n_lines]
    keep = active.any(-1)  # [..., O, J]
    n_int = max(int(keep.sum(-1).max()) if keep.numel() else 0, 1)
    jorder = torch.argsort((~keep).to(torch.int8), dim=-1, stable=True)[..., :n_int]

    def pick_j(t):  # keep the selected intervals of a [..., O, J] or [..., O, J, K] tensor
        if t.dim() == jorder.dim():
            return torch.gather(t, -1, jorder)
        return torch.gather(t, -2, jorder.unsqueeze(-1).expand(*jorder.shape, t.shape[-1]))

    keep_j = pick_j(keep)
    u0, u1 = pick_j(u0), pick_j(u1)
    u1 = torch.where(keep_j, u1, u0)  # dropped padding intervals get zero width
    order = pick_j(order)
    act = torch.gather(pick_j(active), -1, order)
    l0 = torch.gather(pick_j(v0), -1, order) * act
    l1 = torch.gather(pick_j(v1), -1, order) * act
    lo, hi = torch.minimum(l0, l1), torch.maximum(l0, l1)
    span = hi - lo
    inv_span = torch.where(span > 0, 1.0 / torch.where(span > 0, span, torch.ones_like(span)), torch.zeros_like(span))
    u0, u1 = u0.unsqueeze(-1), u1.unsqueeze(-1)
    du = u1 - u0
    # Moment of the superlevel set {u: line(u) > t}: [lo + f*span crosses at p]; rising lines
    # keep [p, u1] with p = u0 + du f, falling ones [u0, p] with p = u1 - du f.
    rising = l1 > l0
    q2 = torch.where(rising, -u0 * du, -u1 * du)
    q3 = torch.where(rising, -du * du / 3.0, du * du / 3.0)
    half = 0.5 * span
    return CentroidPlan(
        order=order,
        lo=lo,
        inv_span=inv_span,
        du=du.expand_as(lo).contiguous(),
        a1=du * span,
        a2=-0.5 * du * span,
        m0=(0.5 * (u1 * u1 - u0 * u0)).expand_as(lo).contiguous(),
        c1=half * (u1 * u1 - u0 * u0),
        c2=half * q2,
        c3=half * q3,
    )


def _level_integrals(t: Tensor, plan: CentroidPlan) -> tuple[Tensor, Tensor]:
    """Area and moment of {(u, tau): tau < t, line(u) > tau} per (interval, rank): [..., O, J, L]."""
    f = ((t - plan.lo) * plan.inv_span).clamp_(0.0, 1.0)
    below = torch.minimum(t, plan.lo)
    area = torch.addcmul(plan.du * below, f, torch.addcmul(plan.a1, plan.a2, f))
    inner = torch.addcmul(plan.c2, plan.c3, f)
    moment = torch.addcmul(plan.m0 * below, f, torch.addcmul(plan.c1, f, inner))
    return area, moment


def centroid_exact(
    h: Tensor, plan: CentroidPlan, default: Tensor | float = 0.0
) -> tuple[Tensor, Tensor]:
    """Exact centroid of the max-aggregated, height-clipped output sets.

    Args:
        h: ``[..., O, K]`` set heights (:func:`term_heights`).
        plan: from :func:`centroid_plan`, broadcastable to ``h``'s leading dims.
        default: ``[O]`` or scalar, where the envelope is empty.

    Returns:
        ``(out [..., O], nonempty [..., O])``.
    """
    n_int, n_lines = plan.order.shape[-2:]
    lead = torch.broadcast_shapes(h.shape[:-1], plan.order.shape[:-2])
    order = plan.order.expand(*lead, n_int, n_lines).flatten(-2)
    hs = torch.gather(h.expand(*lead, h.shape[-1]), -1, order).unflatten(-1, (n_int, n_lines))
    # running max of the clip heights down the ranks (L is small: unrolled)
    ranks = list(hs.unbind(-1))
    for r in range(1, n_lines):
        ranks[r] = torch.maximum(ranks[r], ranks[r - 1])
    m_hi = torch.stack(ranks, -1)
    m_lo = torch.stack([torch.zeros_like(ranks[0])] + ranks[:-1], -1)
    a_hi, b_hi = _level_integrals(m_hi, plan)
    a_lo, b_lo = _level_integrals(m_lo, plan)
    area = (a_hi - a_lo).sum((-1, -2))
    moment = (b_hi - b_lo).sum((-1, -2))
    nonempty = area > 0
    safe = torch.where(nonempty, area, torch.ones_like(area))
    default = torch.as_tensor(default, dtype=h.dtype, device=h.device)
    return torch.where(nonempty, moment / safe, default.expand_as(area)), nonempty


def centroid_grid(
    h: Tensor,
    params: Tensor,
    kind: Tensor,
    valid: Tensor,
    universe: Tensor,
    resolution: int = 1001,
    default: Tensor | float = 0.0,
) -> tuple[Tensor, Tensor]:
    """Centroid on a uniform grid of ``resolution`` points (trapezoid rule); any set shape.

    Args:
        h: ``[..., O, K]`` heights; params: ``[..., O, K, 4]``; kind, valid: ``[O, K]``;
        universe: ``[O, 2]``.

    Returns:
        ``(out [..., O], nonempty [..., O])``. Error is O(1/resolution).
    """
    steps = torch.linspace(0.0, 1.0, resolution, dtype=h.dtype, device=h.device)
    universe = universe.to(h.dtype)
    grid = universe[:, :1] + (universe[:, 1:] - universe[:, :1]) * steps  # [O, G]
    mu = mf.evaluate(grid, params.unsqueeze(-3), kind.unsqueeze(-2), valid.unsqueeze(-2))
    # mu: [..., O, G, K]; clip and aggregate
    env = torch.minimum(mu, h.unsqueeze(-2)).amax(-1)  # [..., O, G]
    wts = torch.ones(resolution, dtype=h.dtype, device=h.device)
    wts[0] = wts[-1] = 0.5
    area = (env * wts).sum(-1)
    moment = (env * grid * wts).sum(-1)
    nonempty = area > 0
    safe = torch.where(nonempty, area, torch.ones_like(area))
    default = torch.as_tensor(default, dtype=h.dtype, device=h.device)
    return torch.where(nonempty, moment / safe, default.expand_as(area)), nonempty
