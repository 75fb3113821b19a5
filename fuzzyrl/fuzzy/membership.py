r"""Membership functions: triangles, trapezoids, shoulders and gaussians, batched.

Every set is stored as a quadruple ``(a, b, c, d)`` plus a kind code:

=================  =====================================  ==========================
kind               shape                                  quadruple
=================  =====================================  ==========================
``TRAPEZOID``      0 below a, rises to 1 at b, 1 to c,    a <= b <= c <= d
                   falls to 0 at d
``TRIANGLE``       a trapezoid with a single peak         a <= b = c <= d
``LEFT_SHOULDER``  1 up to c, falls to 0 at d              (c, c, c, d)
``RIGHT_SHOULDER`` 0 up to a, rises to 1 at b, then 1      (a, b, b, b)
``GAUSSIAN``       :math:`\exp(-(x-m)^2 / 2\sigma^2)`      (m, sigma, 0, 0)
=================  =====================================  ==========================

Parameters are ``[..., I, M, 4]`` (free leading batch dims, ``I`` variables, ``M`` sets per
variable, padded where a variable has fewer sets; padded sets have membership 0). Degenerate sets
are exact and NaN-free: a zero-width side is a step (``a = b`` gives 1 from ``x = a`` on), and
``a = b = c = d`` is a crisp singleton.

Learnable sets use a constrained parametrisation (:func:`params_from_raw`): the start ``a`` plus
softplus increments, so any raw value -- after a gradient step or a GA mutation -- is a valid set.
Sets built from explicit numbers are validated (:func:`validate`) with an error that names the
variable, the set and the offending values.

>>> import torch
>>> x = torch.tensor([[0.25]])                     # [B=1, I=1]
>>> p = torch.tensor([[[0.0, 0.5, 0.5, 1.0]]])     # [I=1, M=1, 4]: triangle (0, .5, 1)
>>> evaluate(x, p, torch.tensor([[TRIANGLE]]))
tensor([[[0.5000]]])
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = [
    "TRAPEZOID",
    "TRIANGLE",
    "LEFT_SHOULDER",
    "RIGHT_SHOULDER",
    "GAUSSIAN",
    "KIND_NAMES",
    "Term",
    "Variable",
    "triangle",
    "trapezoid",
    "left_shoulder",
    "right_shoulder",
    "gaussian",
    "singleton",
    "evaluate",
    "edge_coefficients",
    "evaluate_edges",
    "EdgeCoefficients",
    "peaks",
    "validate",
    "params_from_raw",
    "raw_from_params",
    "stack_terms",
    "tie",
    "MembershipFunctions",
    "MembershipError",
]

TRAPEZOID, TRIANGLE, LEFT_SHOULDER, RIGHT_SHOULDER, GAUSSIAN = 0, 1, 2, 3, 4
KIND_NAMES = ("trapezoid", "triangle", "left_shoulder", "right_shoulder", "gaussian")
PIECEWISE_LINEAR = (TRAPEZOID, TRIANGLE, LEFT_SHOULDER, RIGHT_SHOULDER)

# Which of the three increments (b-a, c-b, d-c) are free for each kind; the others are tied to 0.
_FREE_INCREMENTS = torch.tensor(
    [[1.0, 1.0, 1.0], [1.0, 0.0, 1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
)
_MIN_WIDTH = 1e-6  # increments below this are stored as this when inverting softplus


class MembershipError(ValueError):
    """A membership function's parameters are invalid (the message names variable and set)."""


# --------------------------------------------------------------------------------------------
# Terms and variables: the readable, construction-time description of sets.
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Term:
    """One named fuzzy set: a kind code and its canonical quadruple ``(a, b, c, d)``."""

    name: str
    kind: int
    params: tuple[float, float, float, float]

    @property
    def peak(self) -> float:
        """The set's representative value: mid-plateau, shoulder corner, or gaussian mean."""
        a, b, c, d = self.params
        if self.kind == GAUSSIAN:
            return a
        if self.kind == LEFT_SHOULDER:
            return c
        if self.kind == RIGHT_SHOULDER:
            return b
        return 0.5 * (b + c)


def triangle(name: str, a: float, b: float, c: float) -> Term:
    """Triangle: 0 at ``a``, 1 at ``b``, 0 at ``c`` (``a <= b <= c``)."""
    return Term(name, TRIANGLE, (float(a), float(b), float(b), float(c)))


def trapezoid(name: str, a: float, b: float, c: float, d: float) -> Term:
    """Trapezoid: rises on ``[a, b]``, 1 on ``[b, c]``, falls on ``[c, d]``."""
    return Term(name, TRAPEZOID, (float(a), float(b), float(c), float(d)))


def left_shoulder(name: str, c: float, d: float) -> Term:
    """Left shoulder: 1 for ``x <= c``, falls to 0 at ``d`` (fuzzylite: ``Ramp d c``)."""
    return Term(name, LEFT_SHOULDER, (float(c), float(c), float(c), float(d)))


def right_shoulder(name: str, a: float, b: float) -> Term:
    """Right shoulder: 0 for ``x <= a``, rises to 1 at ``b`` and stays (fuzzylite: ``Ramp a b``)."""
    return Term(name, RIGHT_SHOULDER, (float(a), float(b), float(b), float(b)))


def gaussian(name: str, mean: float, sigma: float) -> Term:
    """Gaussian bell with centre ``mean`` and width ``sigma > 0``."""
    return Term(name, GAUSSIAN, (float(mean), float(sigma), 0.0, 0.0))


def singleton(name: str, value: float) -> Term:
    """A crisp value as a degenerate triangle ``(v, v, v)`` (membership 1 at ``v`` only)."""
    return triangle(name, value, value, value)


@dataclass(frozen=True)
class Variable:
    """A linguistic variable: a name, its sets, and the universe ``range`` (lo, hi) it lives on."""

    name: str
    terms: tuple[Term, ...] = ()
    range: tuple[float, float] | None = None

    def __post_init__(self):
        object.__setattr__(self, "terms", tuple(self.terms))
        if self.range is not None:
            lo, hi = (float(v) for v in self.range)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise MembershipError(
                    f"variable '{self.name}': range must be finite with lo < hi, got {self.range}"
                )
            object.__setattr__(self, "range", (lo, hi))
        names = [t.name.lower() for t in self.terms]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise MembershipError(f"variable '{self.name}': duplicate set names {sorted(dup)}")

    @property
    def term_names(self) -> list[str]:
        return [t.name for t in self.terms]

    def term_index(self, name: str) -> int:
        """Index of the set called ``name`` (case-insensitive); clear error if there is none."""
        for k, t in enumerate(self.terms):
            if t.name.lower() == name.lower():
                return k
        allowed = ", ".join(self.term_names) or "(no sets)"
        raise KeyError(f"variable '{self.name}' has no set '{name}' (allowed: {allowed})")


def stack_terms(variables: Sequence[Variable]) -> tuple[Tensor, Tensor, Tensor]:
    """Pack variables' sets into tensors.

    Returns:
        params: ``[I, M, 4]`` float64 quadruples (M = most sets of any variable; padding zeros),
        kind: ``[I, M]`` long kind codes (padding ``TRAPEZOID``),
        valid: ``[I, M]`` bool, False on padding.
    """
    m = max((len(v.terms) for v in variables), default=0)
    params = torch.zeros(len(variables), max(m, 1), 4, dtype=torch.float64)
    kind = torch.zeros(len(variables), max(m, 1), dtype=torch.long)
    valid = torch.zeros(len(variables), max(m, 1), dtype=torch.bool)
    for i, v in enumerate(variables):
        for k, t in enumerate(v.terms):
            params[i, k] = torch.tensor(t.params, dtype=torch.float64)
            kind[i, k] = t.kind
            valid[i, k] = True
    return params, kind, valid


# --------------------------------------------------------------------------------------------
# Pure batched functions.
# --------------------------------------------------------------------------------------------


_STEP = 1e30  # slope standing in for a vertical edge (a zero-width side)


class EdgeCoefficients(NamedTuple):
    """Per-set line coefficients: ``mu = clamp(min((x - a) sr + cr, (d - x) sf + cf), 0, 1)``.

    All ``[..., I, M]``. A normal side has slope ``1 / width`` and offset 0; a vertical side
    (zero width) slope ``1e30`` and offset 1, so it is a step that includes its corner; a
    shoulder's missing side has slope 0 and offset 1; padding sets have ``cf = -1`` (always 0).
    Gradients reach the parameters through normal sides only (a step has zero derivative almost
    everywhere), so they stay finite.
    """

    a: Tensor
    sr: Tensor
    cr: Tensor
    d: Tensor
    sf: Tensor
    cf: Tensor


def tie(params: Tensor, kind: Tensor) -> Tensor:
    """Enforce each kind's tied entries: ``c = b`` (triangle), ``a = b = c`` (left shoulder),
    ``c = d = b`` (right shoulder). The identity on valid values; it routes gradients to the
    free entries only (a tied entry gets zero gradient instead of a share of its partner's)."""
    a, b, c, d = params.unbind(-1)
    tri, left, right = kind == TRIANGLE, kind == LEFT_SHOULDER, kind == RIGHT_SHOULDER
    c_new = torch.where(tri | right, b, c)
    a_new = torch.where(left, c, a)
    b_new = torch.where(left, c, b)
    d_new = torch.where(right, b, d)
    return torch.stack([a_new, b_new, c_new, d_new], -1)


def edge_coefficients(params: Tensor, kind: Tensor, valid: Tensor | None = None) -> EdgeCoefficients:
    """Line coefficients of piecewise-linear sets, computed once per parameter update.

    Args:
        params: ``[..., I, M, 4]`` quadruples; kind, valid: ``[I, M]``.
    """
    a, b, c, d = tie(params, kind).unbind(-1)
    zero, one = torch.zeros_like(a), torch.ones_like(a)
    w_r, w_f = b - a, d - c
    vert_r, vert_f = w_r <= 0, w_f <= 0
    sr = torch.where(vert_r, torch.full_like(a, _STEP), 1.0 / torch.where(vert_r, one, w_r))
    sf = torch.where(vert_f, torch.full_like(a, _STEP), 1.0 / torch.where(vert_f, one, w_f))
    a = torch.where(vert_r, a.detach(), a)
    d = torch.where(vert_f, d.detach(), d)
    cr = vert_r.to(a.dtype)
    cf = vert_f.to(a.dtype)
    left, right = kind == LEFT_SHOULDER, kind == RIGHT_SHOULDER
    sr, cr = torch.where(left, zero, sr), torch.where(left, one, cr)
    sf, cf = torch.where(right, zero, sf), torch.where(right, one, cf)
    if valid is not None:
        sf, cf = torch.where(valid, sf, zero), torch.where(valid, cf, -one)
    return EdgeCoefficients(a, sr, cr, d, sf, cf)


def evaluate_edges(x: Tensor, coef: EdgeCoefficients) -> Tensor:
    """``x: [..., I]`` against :func:`edge_coefficients` ``[..., I, M]`` -> ``[..., I, M]``."""
    xe = x.unsqueeze(-1)
    rise = torch.addcmul(coef.cr, xe - coef.a, coef.sr)
    fall = torch.addcmul(coef.cf, coef.d - xe, coef.sf)
    return torch.minimum(rise, fall).clamp_(0.0, 1.0)


def _gaussian(x: Tensor, params: Tensor) -> Tensor:
    mean, sigma = params[..., 0], params[..., 1]
    xe = x.unsqueeze(-1)
    pos = sigma > 0
    safe = torch.where(pos, sigma, torch.ones_like(sigma))
    return torch.where(pos, torch.exp(-0.5 * ((xe - mean) / safe) ** 2), (xe == mean).to(x.dtype))


def evaluate(
    x: Tensor,
    params: Tensor,
    kind: Tensor,
    valid: Tensor | None = None,
    *,
    has_gaussian: bool | None = None,
) -> Tensor:
    """Membership degrees of each input in each of its sets.

    Args:
        x: ``[..., I]`` crisp inputs (any unit, the sets' unit).
        params: ``[..., I, M, 4]`` quadruples, broadcastable against ``x``'s leading dims.
        kind: ``[I, M]`` kind codes.
        valid: ``[I, M]`` bool, False for padding sets (membership forced to 0); None = all valid.
        has_gaussian: skip the gaussian branch when False (a static speed hint; None = check).

    Returns:
        ``[..., I, M]`` membership degrees in [0, 1].
    """
    mu = evaluate_edges(x, edge_coefficients(params, kind, valid))
    if has_gaussian is None:
        has_gaussian = bool((kind == GAUSSIAN).any())
    if has_gaussian:
        bell = _gaussian(x, params)
        if valid is not None:
            bell = bell * valid.to(bell.dtype)
        mu = torch.where(kind == GAUSSIAN, bell, mu)
    return mu


def peaks(params: Tensor, kind: Tensor) -> Tensor:
    """Representative value of each set (see :attr:`Term.peak`): ``[..., M, 4] -> [..., M]``."""
    a, b, c, d = params.unbind(-1)
    mid = 0.5 * (b + c)
    out = torch.where(kind == LEFT_SHOULDER, c, mid)
    out = torch.where(kind == RIGHT_SHOULDER, b, out)
    return torch.where(kind == GAUSSIAN, a, out)


def params_from_raw(raw: Tensor, kind: Tensor) -> Tensor:
    """Constrained parametrisation: ``raw [..., M, 4] -> params [..., M, 4]``, always valid.

    ``a = raw[0]``; ``b, c, d`` are ``a`` plus cumulative softplus increments of ``raw[1:]``
    (increments tied to zero where the kind fixes them, e.g. ``c = b`` for a triangle). For a
    gaussian, ``(mean, sigma) = (raw[0], softplus(raw[1]))``.
    """
    free = _FREE_INCREMENTS.to(raw.device, raw.dtype)[kind]  # [..., M, 3]
    inc = F.softplus(raw[..., 1:]) * free
    start = raw[..., :1]
    quad = torch.cat([start, start + torch.cumsum(inc, dim=-1)], dim=-1)
    gauss = torch.cat([start, inc[..., :1], torch.zeros_like(inc[..., 1:])], dim=-1)
    return torch.where((kind == GAUSSIAN).unsqueeze(-1), gauss, quad)


def _softplus_inverse(y: Tensor) -> Tensor:
    y = y.clamp_min(_MIN_WIDTH)
    return y + torch.log(-torch.expm1(-y))


def raw_from_params(params: Tensor, kind: Tensor) -> Tensor:
    """Inverse of :func:`params_from_raw` (increments below 1e-6 are stored as 1e-6)."""
    free = _FREE_INCREMENTS.to(params.device, params.dtype)[kind]
    inc = torch.diff(params, dim=-1)
    gauss = (kind == GAUSSIAN).unsqueeze(-1)
    sigma = torch.cat([params[..., 1:2], torch.zeros_like(inc[..., 1:])], dim=-1)
    inc = torch.where(gauss, sigma, inc)
    raw_inc = torch.where(free > 0, _softplus_inverse(inc), torch.zeros_like(inc))
    return torch.cat([params[..., :1], raw_inc], dim=-1)


def validate(
    params: Tensor,
    kind: Tensor,
    valid: Tensor | None = None,
    variable_names: Sequence[str] | None = None,
    term_names: Sequence[Sequence[str]] | None = None,
) -> None:
    """Raise :class:`MembershipError` on the first invalid set, naming variable, set and values.

    Checks: finite values; ``a <= b <= c <= d`` for piecewise-linear kinds; the kind's tied
    entries (``b = c`` for a triangle, ``a = b = c`` for a left shoulder, ``b = c = d`` for a
    right shoulder); ``sigma > 0`` for a gaussian; kind codes in range.

    Args:
        params: ``[..., I, M, 4]``; kind, valid: ``[I, M]``.
    """
    if params.shape[-1] != 4 or params.dim() < 3:
        raise MembershipError(f"params must be [..., I, M, 4], got shape {tuple(params.shape)}")
    if kind.shape != params.shape[-3:-1]:
        raise MembershipError(
            f"kind must be [I, M] = {tuple(params.shape[-3:-1])}, got {tuple(kind.shape)}"
        )
    if valid is None:
        valid = torch.ones_like(kind, dtype=torch.bool)
    p = params.detach().reshape(-1, *params.shape[-3:]).double()
    a, b, c, d = p.unbind(-1)
    bad_kind = (kind < 0) | (kind > GAUSSIAN)
    finite = torch.isfinite(p).all(-1)
    ordered = (a <= b) & (b <= c) & (c <= d)
    tied = torch.ones_like(ordered)
    tied = torch.where(kind == TRIANGLE, b == c, tied)
    tied = torch.where(kind == LEFT_SHOULDER, (a == b) & (b == c), tied)
    tied = torch.where(kind == RIGHT_SHOULDER, (b == c) & (c == d), tied)
    ok_pl = ordered & tied
    ok = torch.where(kind == GAUSSIAN, b > 0, ok_pl) & finite & ~bad_kind
    bad = ~ok & valid
    if not bool(bad.any()):
        return
    n, i, m = (int(v) for v in torch.nonzero(bad)[0])
    var = variable_names[i] if variable_names is not None else f"#{i}"
    term = term_names[i][m] if term_names is not None and m < len(term_names[i]) else f"#{m}"
    k = int(kind[i, m])
    values = tuple(round(float(v), 6) for v in p[n, i, m])
    where = f" (population member {n})" if p.shape[0] > 1 else ""
    if k < 0 or k > GAUSSIAN:
        rule = f"kind code in 0..{GAUSSIAN}, got {k}"
    elif not bool(finite[n, i, m]):
        rule = "finite values"
    elif k == GAUSSIAN:
        rule = "sigma > 0"
    elif k == TRIANGLE and bool(ordered[n, i, m]):
        rule = "a triangle to have b == c"
    elif k == LEFT_SHOULDER and bool(ordered[n, i, m]):
        rule = "a left shoulder to be (c, c, c, d)"
    elif k == RIGHT_SHOULDER and bool(ordered[n, i, m]):
        rule = "a right shoulder to be (a, b, b, b)"
    else:
        rule = "a <= b <= c <= d"
    raise MembershipError(
        f"variable '{var}', set '{term}' ({KIND_NAMES[k] if 0 <= k <= GAUSSIAN else '?'})"
        f"{where}: expected {rule}, got (a, b, c, d) = {values}"
    )


# --------------------------------------------------------------------------------------------
# Module: owns the parameters.
# --------------------------------------------------------------------------------------------


class MembershipFunctions(nn.Module):
    """The sets of ``I`` variables, for one controller or a population (``batch_shape``).

    Args:
        variables: the variables, each with its sets (``Variable.terms``).
        batch_shape: leading population dims ``P``; parameters are ``[*P, I, M, 4]``.
        learnable: make the parameters an ``nn.Parameter``.
        parametrization: ``"increments"`` stores ``raw`` through :func:`raw_from_params` (any
            value valid; the default when learnable) or ``"raw"`` stores the quadruples
            themselves (exact; validated here and by :meth:`validate`; the default otherwise).
        dtype: parameter dtype.

    ``forward(x: [*P, *B, I]) -> [*P, *B, I, M]`` membership degrees.
    """

    def __init__(
        self,
        variables: Sequence[Variable],
        *,
        batch_shape: Sequence[int] = (),
        learnable: bool = False,
        parametrization: str | None = None,
        dtype: torch.dtype = torch.float32,
    ):
        super().__init__()
        if parametrization is None:
            parametrization = "increments" if learnable else "raw"
        if parametrization not in ("increments", "raw"):
            raise ValueError(
                f"parametrization: {parametrization!r} is not one of 'increments', 'raw'"
            )
        self.variable_names = [v.name for v in variables]
        self.term_names = [v.term_names for v in variables]
        self.batch_shape = torch.Size(batch_shape)
        self.parametrization = parametrization
        params, kind, valid = stack_terms(variables)
        # checked in the storage dtype: 1e39 is finite in float64 but inf in float32
        validate(params.to(dtype), kind, valid, self.variable_names, self.term_names)
        self.register_buffer("kind", kind)
        self.register_buffer("valid", valid)
        self.has_gaussian = bool((kind == GAUSSIAN).any())
        raw = params if parametrization == "raw" else raw_from_params(params, kind)
        raw = raw.to(dtype).expand(*self.batch_shape, *raw.shape).clone()
        if learnable:
            self.raw = nn.Parameter(raw)
        else:
            self.register_buffer("raw", raw)

    @property
    def num_inputs(self) -> int:
        return self.kind.shape[0]

    @property
    def params(self) -> Tensor:
        """``[*P, I, M, 4]`` canonical quadruples (differentiable w.r.t. ``raw``)."""
        if self.parametrization == "raw":
            return self.raw
        return params_from_raw(self.raw, self.kind)

    @torch.no_grad()
    def set_params(self, params: Tensor) -> None:
        """Overwrite the sets from quadruples ``[*P, I, M, 4]`` (validated; broadcast over P)."""
        params = torch.as_tensor(params, dtype=self.raw.dtype, device=self.raw.device)
        validate(params, self.kind, self.valid, self.variable_names, self.term_names)
        raw = params if self.parametrization == "raw" else raw_from_params(params, self.kind)
        self.raw.copy_(raw.expand_as(self.raw))

    def validate(self) -> None:
        """Check the current parameters (useful after raw GA edits)."""
        validate(self.params, self.kind, self.valid, self.variable_names, self.term_names)

    def peaks(self) -> Tensor:
        """``[*P, I, M]`` representative value of each set."""
        return peaks(self.params, self.kind)

    def coefficients(self) -> EdgeCoefficients:
        """Edge coefficients of the current sets, ``[*P, I, M]``; memoised while the parameters
        do not need gradients (recomputed after any in-place edit, e.g. a GA step)."""
        raw = self.raw
        hit = getattr(self, "_coef_cache", None)
        if torch.compiler.is_compiling():  # tracing: use what the warm-up call cached
            return hit[1] if hit is not None else edge_coefficients(self.params, self.kind, self.valid)
        key = (raw.data_ptr(), raw._version, raw.device, raw.dtype)
        if hit is not None and hit[0] == key:
            return hit[1]
        coef = edge_coefficients(self.params, self.kind, self.valid)
        if not raw.requires_grad:
            self._coef_cache = (key, coef)
        return coef

    def _apply(self, fn, recurse=True):  # device/dtype moves invalidate the cache
        self._coef_cache = None
        return super()._apply(fn, recurse)

    def forward(self, x: Tensor) -> Tensor:
        """``x: [*P, *B, I] -> [*P, *B, I, M]``; the parameters broadcast over ``*B``."""
        extra = x.dim() - 1 - len(self.batch_shape)
        if extra < 0:
            raise ValueError(
                f"input must be [*{tuple(self.batch_shape)}, ..., {self.num_inputs}], got {tuple(x.shape)}"
            )
        shape = (*self.batch_shape, *([1] * extra), *self.kind.shape)
        coef = EdgeCoefficients(*(c.reshape(shape) for c in self.coefficients()))
        mu = evaluate_edges(x, coef)
        if self.has_gaussian:
            params = self.params.reshape(*shape, 4)
            bell = _gaussian(x, params) * self.valid.to(x.dtype)
            mu = torch.where(self.kind == GAUSSIAN, bell, mu)
        return mu
