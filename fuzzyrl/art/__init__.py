r"""Fuzzy ART: many independent networks learning at once, in preallocated capacity.

A network quantises inputs :math:`a \in [0, 1]^M` into categories. Inputs are complement coded,
:math:`I = (a, 1 - a)` (so :math:`|I| = M`), and category ``j`` keeps a prototype
:math:`w_j \in [0, 1]^{2M}` (a hyperbox: ``w[:M]`` its lower corner, ``1 - w[M:]`` its upper one).
With :math:`\wedge` the element-wise min and :math:`|\cdot|` the L1 norm:

.. math::

    T_j = \frac{|I \wedge w_j|}{\alpha + |w_j|}  \qquad  \text{(choice / activation)}

    m_j = \frac{|I \wedge w_j|}{|I|} \ge \rho  \qquad  \text{(vigilance / match test)}

Two variants, both one input at a time (online):

==============  ==============================================================================
variant         one step
==============  ==============================================================================
``"p4"``        P4 (Quintia et al.): the winner :math:`J = \arg\max_j T_j` only. If it passes
                vigilance it resonates, :math:`w_J \leftarrow \beta I + (1 - \beta) w_J` (P4
                eq 5); otherwise a new category :math:`w = I` is created -- no search through
                the other categories. P4 uses :math:`\alpha = 0`, :math:`\beta = 0`.
``"textbook"``  Carpenter, Grossberg & Rosen (1991), as in artlib's ``FuzzyART``: categories
                are tried in order of decreasing :math:`T_j` (ties: lower index first); one
                that fails vigilance is reset and the next is tried; the first that passes
                resonates, :math:`w_J \leftarrow \beta (I \wedge w_J) + (1 - \beta) w_J`; if
                none passes, a new category :math:`w = I` is created.
==============  ==============================================================================

The textbook search needs no loop: vigilance does not depend on the order of the search, so the
first category that passes is the one with the largest :math:`T_j` *among those that pass*
(lowest index on ties) -- one masked argmax over the ``K`` categories.

Tensors (``DESIGN.md`` §2): ``P`` networks (flattened ``batch_shape``), ``K`` category capacity,
``2M`` complement-coded width, ``B`` inputs per call. A network's state is its prototypes
``weights [P, K, 2M]`` and its ``count [P]``; categories ``k >= count`` are unused (the mask is
``arange(K) < count``). Learning writes into that preallocated capacity and never reallocates.
When a network is full and an input would create a category, ``on_full`` decides:

* ``"error"`` -- raise :class:`ARTCapacityError`, leaving every network as it was before the call;
* ``"winner"`` -- create nothing: the input is assigned to the winner (``"p4"``: the
  :math:`\arg\max T`; ``"textbook"``: the first category of the search, the :math:`\arg\max T`
  over all) *without learning*, since it did not pass vigilance. ``created`` and ``resonated``
  are both False there.

Inputs are a sequence, so learning is a loop over the ``B`` inputs (inherent to online ART); each
step is vectorised over the ``P`` networks and the ``K`` categories. Two backends do that loop:

* ``"native"`` (CPU, float32/float64): a small C kernel, compiled on first use with the system C
  compiler and cached (``$FUZZYRL_CACHE_DIR``, default ``~/.cache/fuzzyrl``), called through
  ``ctypes`` with the networks split over ``torch.get_num_threads()`` threads. It reads a block
  of up to ``block`` inputs ahead and scores the block against all categories in one
  register-tiled SIMD pass (each prototype is read once per block, not once per input); a
  multiply by the cached reciprocal :math:`1 / (\alpha + |w_j|)` screens the categories, and
  the exact quotient is taken only where the screen cannot rule a category out (a proven
  rounding margin). The inputs are then resolved in order, rescoring only the categories
  created or changed within the block. Every step is exact, not an approximation: the result
  does not depend on ``block`` or on the thread count.
* ``"torch"`` (any device, any float dtype): one vectorised step per input.

``"auto"`` picks ``"native"`` where it can and falls back to ``"torch"`` (with one warning) if no
compiler works. The native kernel sums in feature order and divides as artlib does, so its
float64 results are artlib's ``FuzzyART`` results bit for bit; the torch backend's reductions
may round differently in the last bit (on the tests' random data both match artlib exactly).

Note on the parametrisation (``STYLE.md`` P4): vigilance, learning rate and choice parameter are
stored raw (``raw_rho``, ...) and read through a transform, but the transform is a clamp to the
valid range rather than a sigmoid: they enter hard thresholds (no gradient to shape), and exact
values matter -- P4's :math:`\beta = 0` and parity with artlib at a given :math:`\rho`.

>>> net = FuzzyART(2, capacity=8, rho=0.8)                    # one P4 network, M = 2
>>> net.learn(torch.tensor([[0.1, 0.1], [0.12, 0.1], [0.9, 0.9]])).category
tensor([0, 0, 1])
>>> pop = FuzzyART(10, capacity=512, batch_shape=(64,), rho=torch.linspace(0.86, 0.92, 64))
>>> pop.learn(torch.rand(100, 10)).category.shape            # the same 100 inputs for all 64
torch.Size([64, 100])
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import platform
import shutil
import subprocess
import tempfile
import threading
import warnings
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import NamedTuple

import torch
from torch import Tensor, nn

__all__ = [
    "VARIANTS",
    "ON_FULL",
    "BACKENDS",
    "ARTCapacityError",
    "ARTResult",
    "complement_code",
    "category_choice",
    "match_ratio",
    "fuzzy_art_predict",
    "fuzzy_art_learn_",
    "native_available",
    "FuzzyART",
]

VARIANTS = ("p4", "textbook")
ON_FULL = ("error", "winner")
BACKENDS = ("auto", "native", "torch")

_CREATED, _RESONATED = 1, 2  # flag bits of the native kernel's output


class ARTCapacityError(RuntimeError):
    """A network needed a new category but its capacity ``K`` was full (``on_full="error"``)."""


class ARTResult(NamedTuple):
    """What one learning call did, per network and input."""

    category: Tensor
    """``[*P, B]`` long: the category each input was assigned to (-1 for inactive networks)."""
    created: Tensor
    """``[*P, B]`` bool: the input created that category."""
    resonated: Tensor
    """``[*P, B]`` bool: the input passed vigilance with an existing category (and trained it)."""


# --------------------------------------------------------------------------------------------
# Pure functions.
# --------------------------------------------------------------------------------------------


def _check_unit(x: Tensor, name: str) -> None:
    """Raise ValueError unless every entry of ``x`` is finite and in [0, 1] (one host sync)."""
    if x.numel() == 0:
        return
    lo, hi = torch.aminmax(x.detach())
    lo, hi = float(lo), float(hi)
    if not (lo >= 0.0 and hi <= 1.0):  # also False for NaN
        bad = ~((x >= 0) & (x <= 1))
        where = tuple(int(v) for v in torch.nonzero(bad)[0])
        raise ValueError(
            f"{name} must lie in [0, 1] (Fuzzy ART inputs are normalised; scale them first), "
            f"got {float(x[where])} at index {where}"
        )


def complement_code(a: Tensor) -> Tensor:
    """Complement coding: ``a [..., M] in [0, 1] -> I = (a, 1 - a) [..., 2M]`` (``|I| = M``)."""
    return torch.cat([a, 1.0 - a], dim=-1)


def category_choice(inputs: Tensor, weights: Tensor, alpha: Tensor | float = 0.0) -> Tensor:
    r"""Activation :math:`T_j = |I \wedge w_j| / (\alpha + |w_j|)` of every category.

    Args:
        inputs: ``[..., 2M]`` complement-coded inputs.
        weights: ``[..., K, 2M]`` prototypes (broadcast against ``inputs``' leading dims).
        alpha: choice parameter >= 0, a float or ``[...]`` (P4: 0).

    Returns:
        ``[..., K]`` activations in [0, 1]. A prototype with :math:`\alpha + |w_j| = 0` (a box
        covering the whole cube, only possible with :math:`\alpha = 0`) gets 1: every input
        lies in it.
    """
    s = torch.minimum(inputs.unsqueeze(-2), weights).sum(-1)
    alpha = torch.as_tensor(alpha, dtype=s.dtype, device=s.device)
    den = alpha.unsqueeze(-1) + weights.sum(-1) if alpha.dim() else alpha + weights.sum(-1)
    return torch.where(den > 0, s / torch.where(den > 0, den, 1.0), torch.ones_like(s))


def match_ratio(inputs: Tensor, weights: Tensor) -> Tensor:
    r"""Vigilance match :math:`|I \wedge w_j| / |I|` (``|I| = M`` for complement-coded ``I``).

    Args:
        inputs: ``[..., 2M]``; weights: ``[..., K, 2M]``.

    Returns:
        ``[..., K]`` in [0, 1]; category ``j`` passes vigilance where it is ``>= rho``.
    """
    m = inputs.shape[-1] // 2
    return torch.minimum(inputs.unsqueeze(-2), weights).sum(-1) / m


def _as_param(
    v, n: int, dtype, device, name: str, lo: float, hi: float, check: bool = True
) -> Tensor:
    """A per-network parameter as ``[P]`` (broadcast from a float or ``[*P]``), range-checked."""
    if (
        not check
        and isinstance(v, Tensor)
        and v.shape == (n,)
        and v.dtype == dtype
        and v.device == device
    ):
        return v.contiguous()
    t = torch.as_tensor(v, dtype=dtype, device=device)
    if t.dim() > 1:
        t = t.reshape(-1)
    t = t.expand(n) if t.numel() == 1 else t
    if t.shape != (n,):
        raise ValueError(
            f"{name} must be a float or have one value per network ({n}), got {tuple(t.shape)}"
        )
    if not bool(((t >= lo) & (t <= hi)).all()):
        raise ValueError(f"{name} must lie in [{lo}, {hi}], got {t.tolist()[:8]}")
    return t.contiguous()


def _flatten_state(weights: Tensor, count: Tensor) -> tuple[Tensor, Tensor]:
    if weights.dim() < 3:
        raise ValueError(f"weights must be [*P, K, 2M], got shape {tuple(weights.shape)}")
    k, d = weights.shape[-2:]
    if d % 2:
        raise ValueError(f"weights' last dim must be 2M (complement coded), got {d}")
    if count.shape != weights.shape[:-2]:
        raise ValueError(
            f"count must be [*P] = {tuple(weights.shape[:-2])}, got {tuple(count.shape)}"
        )
    if count.dtype != torch.long:
        raise ValueError(f"count must be int64 (torch.long), got {count.dtype}")
    try:
        return weights.view(-1, k, d), count.view(-1)
    except RuntimeError:
        raise ValueError(
            "weights' and count's leading (network) dims must be viewable as one dim"
        ) from None


def _flatten_inputs(inputs: Tensor, batch: torch.Size, d: int, dtype) -> Tensor:
    """``[*P, B, 2M]`` or ``[B, 2M]`` (shared by all networks) -> ``[P, B, 2M]`` or ``[B, 2M]``."""
    if inputs.dim() < 2 or inputs.shape[-1] != d:
        raise ValueError(
            f"inputs must be [*P, B, {d}] or [B, {d}] (complement coded, 2M = {d}), got {tuple(inputs.shape)}"
        )
    inputs = inputs.to(dtype)
    if inputs.dim() == 2:
        return inputs.contiguous()
    lead = inputs.shape[:-2]
    if lead != batch:
        try:
            inputs = inputs.expand(*batch, *inputs.shape[-2:])
        except RuntimeError:
            raise ValueError(
                f"inputs' leading dims {tuple(lead)} do not broadcast to the networks' {tuple(batch)}"
            ) from None
    if all(s == 1 for s in lead) or inputs.stride()[: len(batch)] == (0,) * len(batch):
        return inputs.reshape(-1, *inputs.shape[-2:])[0].contiguous()  # same inputs for all
    return inputs.reshape(-1, *inputs.shape[-2:]).contiguous()


def fuzzy_art_predict(
    weights: Tensor,
    count: Tensor,
    inputs: Tensor,
    rho: Tensor | float,
    alpha: Tensor | float = 0.0,
    *,
    variant: str = "p4",
    chunk: int | None = None,
) -> tuple[Tensor, Tensor]:
    """Classify without learning (a frozen network).

    Args:
        weights: ``[*P, K, 2M]``; count: ``[*P]`` long.
        inputs: ``[*P, B, 2M]`` or ``[B, 2M]`` complement coded.
        rho, alpha: floats or ``[*P]``.
        variant: ``"p4"``: the winner is the argmax of T; ``"textbook"``: the first category of
            the search that passes vigilance, else the argmax of T.
        chunk: inputs scored at once (memory ``P * chunk * K * 2M`` elements); None keeps that
            near 2**24.

    Returns:
        ``category [*P, B]`` long (-1 where a network has no category) and ``resonant [*P, B]``
        bool: the category passes vigilance.
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant: {variant!r} is not one of {VARIANTS}")
    w, n = _flatten_state(weights, count)
    p, k, d = w.shape
    x = _flatten_inputs(inputs, weights.shape[:-2], d, w.dtype)
    rho_ = _as_param(rho, p, w.dtype, w.device, "rho", 0.0, 1.0)[:, None, None]
    alpha_ = _as_param(alpha, p, w.dtype, w.device, "alpha", 0.0, math.inf)[:, None, None]
    valid = (torch.arange(k, device=w.device) < n[:, None])[:, None, :]  # [P, 1, K]
    if chunk is None:
        chunk = max(1, (1 << 24) // max(1, p * k * d))
    cats, res = [], []
    xs = x if x.dim() == 3 else x.unsqueeze(0)
    for b0 in range(0, xs.shape[1], chunk):
        xb = xs[:, b0 : b0 + chunk]  # [P or 1, b, 2M]
        s = torch.minimum(xb.unsqueeze(-2), w.unsqueeze(1)).sum(-1)  # [P, b, K]
        den = alpha_ + w.sum(-1).unsqueeze(1)
        t = torch.where(den > 0, s / torch.where(den > 0, den, 1.0), torch.ones_like(s))
        t = t.masked_fill(~valid, -math.inf)
        ok = (s / (d // 2) >= rho_) & valid
        j = t.argmax(-1)
        if variant == "textbook":
            tp = t.masked_fill(~ok, -math.inf)
            jp = tp.argmax(-1)
            has = tp.amax(-1) > -math.inf
            j = torch.where(has, jp, j)
        r = ok.gather(-1, j.unsqueeze(-1)).squeeze(-1)
        cats.append(torch.where(n[:, None] > 0, j, -1))
        res.append(r)
    cat = torch.cat(cats, 1).reshape(*weights.shape[:-2], -1)
    return cat, torch.cat(res, 1).reshape(*weights.shape[:-2], -1)


def fuzzy_art_learn_(
    weights: Tensor,
    count: Tensor,
    inputs: Tensor,
    rho: Tensor | float,
    beta: Tensor | float,
    alpha: Tensor | float = 0.0,
    *,
    variant: str = "p4",
    on_full: str = "error",
    active: Tensor | None = None,
    backend: str = "auto",
    block: int = 32,
    check: bool = True,
) -> ARTResult:
    r"""Present ``B`` inputs, in order, to each of ``P`` networks; update them **in place**.

    Args:
        weights: ``[*P, K, 2M]`` prototypes (any layout whose ``P`` dims flatten to a view; the
            native kernel wants the ``K`` dim contiguous, as :class:`FuzzyART` stores it, and
            works on a copy otherwise). Rows ``k >= count`` are unused.
        count: ``[*P]`` long, categories in use.
        inputs: ``[*P, B, 2M]`` (one stream per network) or ``[B, 2M]`` (one stream for all),
            complement coded, in [0, 1].
        rho: vigilance in [0, 1]; beta: learning rate in [0, 1]; alpha: choice >= 0 -- floats
            or ``[*P]``.
        variant: ``"p4"`` or ``"textbook"`` (module docstring).
        on_full: ``"error"`` or ``"winner"`` (module docstring).
        active: ``[*P]`` bool or None; inactive networks are left untouched (category -1).
        backend: ``"auto"``, ``"native"`` or ``"torch"``.
        block: inputs the native kernel scores per pass over the prototypes (results do not
            depend on it).
        check: validate that inputs lie in [0, 1] and the parameters in range (host syncs);
            with False, out-of-range values are the caller's responsibility.

    Returns:
        :class:`ARTResult` with ``[*P, B]`` tensors.

    Raises:
        ARTCapacityError: ``on_full="error"`` and a network needed more than ``K`` categories;
            ``weights`` and ``count`` are then restored to their values before the call.
        ValueError: bad shapes, dtypes, parameter ranges or inputs outside [0, 1].

    ``on_full="error"`` costs one host sync per call (``count.max()``, to know whether a
    snapshot for the restore is needed); ``"winner"`` with ``check=False`` costs none on the
    torch backend.
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant: {variant!r} is not one of {VARIANTS}")
    if on_full not in ON_FULL:
        raise ValueError(f"on_full: {on_full!r} is not one of {ON_FULL}")
    if backend not in BACKENDS:
        raise ValueError(f"backend: {backend!r} is not one of {BACKENDS}")
    if not weights.is_floating_point():
        raise ValueError(f"weights must be a floating-point tensor, got {weights.dtype}")
    w, n = _flatten_state(weights, count)
    p, k, d = w.shape
    batch = weights.shape[:-2]
    x = _flatten_inputs(inputs, batch, d, w.dtype)
    if x.device != w.device:
        raise ValueError(f"inputs are on {x.device}, the networks on {w.device}")
    if check:
        _check_unit(x, "inputs")
    b = x.shape[-2]
    rho_ = _as_param(rho, p, w.dtype, w.device, "rho", 0.0, 1.0, check)
    beta_ = _as_param(beta, p, w.dtype, w.device, "beta", 0.0, 1.0, check)
    alpha_ = _as_param(alpha, p, w.dtype, w.device, "alpha", 0.0, math.inf, check)
    act = None
    if active is not None:
        if active.shape != batch:
            raise ValueError(f"active must be [*P] = {tuple(batch)}, got {tuple(active.shape)}")
        act = active.reshape(-1).to(device=w.device, dtype=torch.bool)

    snapshot = None
    if on_full == "error" and p > 0 and b > 0 and int(n.max()) + b > k:
        snapshot = (w.clone(), n.clone())  # only when an overflow is possible at all

    use_native = backend == "native" or (
        backend == "auto" and w.device.type == "cpu" and w.dtype in (torch.float32, torch.float64)
    )
    if use_native and not native_available(warn=backend == "auto"):
        if backend == "native":
            raise RuntimeError(f"the native Fuzzy ART kernel is unavailable: {_NATIVE['error']}")
        use_native = False
    if use_native:
        if w.device.type != "cpu" or w.dtype not in (torch.float32, torch.float64):
            raise ValueError("backend='native' needs CPU float32/float64 tensors")
        cat, created, resonated, err_t = _learn_native_(
            w, n, x, rho_, beta_, alpha_, act, variant, on_full, block
        )
    else:
        cat, created, resonated, err_t = _learn_torch_(
            w, n, x, rho_, beta_, alpha_, act, variant, on_full
        )

    if on_full == "error" and bool((err_t >= 0).any()):
        if snapshot is not None:
            w.copy_(snapshot[0])
            n.copy_(snapshot[1])
        bad = torch.nonzero(err_t >= 0).flatten()
        first = int(bad[0])
        raise ARTCapacityError(
            f"Fuzzy ART capacity K={k} full: {len(bad)} network(s) needed a new category "
            f"(first: network {first} at input {int(err_t[first])} of {b}). Nothing was changed. "
            "Raise the capacity, lower rho, or use on_full='winner'."
        )
    shape = (*batch, b)
    return ARTResult(cat.view(shape), created.view(shape), resonated.view(shape))


def _learn_torch_(w, n, x, rho, beta, alpha, act, variant, on_full):
    """The torch backend: one step per input, vectorised over networks and categories."""
    p, k, d = w.shape
    b = x.shape[-2]
    m = d // 2
    dev = w.device
    ar = torch.arange(p, device=dev)
    kk = torch.arange(k, device=dev)
    cat = torch.full((p, b), -1, dtype=torch.long, device=dev)
    created = torch.zeros(p, b, dtype=torch.bool, device=dev)
    resonated = torch.zeros(p, b, dtype=torch.bool, device=dev)
    err_t = torch.full((p,), -1, dtype=torch.long, device=dev)
    alive = torch.ones(p, dtype=torch.bool, device=dev) if act is None else act.clone()
    textbook = variant == "textbook"
    neg_inf = torch.tensor(-math.inf, dtype=w.dtype, device=dev)
    rho_c, alpha_c, beta_c = rho[:, None], alpha[:, None], beta[:, None]
    for t in range(b):
        xt = x[:, t] if x.dim() == 3 else x[t].expand(p, d)  # [P, 2M]
        # s and |w| through the same reduction, so s == |w| exactly when I contains the box
        s = torch.minimum(xt[:, None, :], w).sum(-1)  # [P, K]
        den = alpha_c + w.sum(-1)
        tj = torch.where(den > 0, s / torch.where(den > 0, den, 1.0), torch.ones_like(s))
        valid = kk < n[:, None]
        t_all = torch.where(valid, tj, neg_inf)
        if textbook:
            key = torch.where(s / m >= rho_c, t_all, neg_inf)
            j = key.argmax(-1)
            res = key[ar, j] > -math.inf
            j_full = t_all.argmax(-1)
        else:
            j = t_all.argmax(-1)
            res = (n > 0) & (s[ar, j] / m >= rho)
            j_full = j
        full = n >= k
        res = res & alive
        create = ~res & ~full & alive
        over = ~res & full & alive & (n > 0)
        w_j = w[ar, j]
        if textbook:
            w_new = beta_c * torch.minimum(xt, w_j) + (1 - beta_c) * w_j
        else:
            w_new = beta_c * xt + (1 - beta_c) * w_j
        idx = torch.where(create, n.clamp(max=k - 1), j)
        row = torch.where(create[:, None], xt, torch.where(res[:, None], w_new, w[ar, idx]))
        w[ar, idx] = row
        if on_full == "winner":
            c = torch.where(create, n, torch.where(res, j, torch.where(over, j_full, -1)))
        else:
            c = torch.where(create, n, torch.where(res, j, -1))
            err_t = torch.where(over & (err_t < 0), t, err_t)
            alive = alive & ~over
        cat[:, t] = c
        created[:, t] = create
        resonated[:, t] = res
        n += create
    return cat, created, resonated, err_t


# --------------------------------------------------------------------------------------------
# Native CPU kernel (C, compiled on first use). One template, instantiated for float and double.
# --------------------------------------------------------------------------------------------

_C_PRELUDE = r"""
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <math.h>
#if defined(__AVX__)
#include <immintrin.h>
#endif
#define ART_ROWS 4   /* inputs per register tile */
#define ART_VECS 2   /* SIMD vectors of categories per register tile */
"""

# @T@ scalar type, @I@ same-width integer, @S@ suffix, @MIN@ / @MSK@ x86 builtins (vector min,
# lane sign mask), @EPS@ the unit roundoff of @T@.
_C_TEMPLATE = r"""
typedef @T@ v_@S@ __attribute__((vector_size(32)));
typedef @T@ vu_@S@ __attribute__((vector_size(32), aligned(sizeof(@T@))));
typedef @I@ vi_@S@ __attribute__((vector_size(32)));
#define VL_@S@ ((int64_t)(32 / sizeof(@T@)))
/* candidates for the exact argmax: within 16 roundoffs of the best exact choice so far */
#define MARGIN_@S@ ((@T@)1 - (@T@)16 * (@T@)@EPS@)

static inline v_@S@ vmin_@S@(v_@S@ a, v_@S@ b) {  /* a < b ? a : b, lane-wise */
#if defined(__AVX__)
    return @MIN@(a, b);
#else
    vi_@S@ m = a < b;
    return (v_@S@)(((vi_@S@)a & m) | ((vi_@S@)b & ~m));
#endif
}
static inline v_@S@ vsplat_@S@(@T@ a) {  /* one broadcast instruction, not VL inserts */
#if defined(__AVX__)
    return (v_@S@)@SET1@(a);
#else
    v_@S@ v; for (int j = 0; j < VL_@S@; j++) v[j] = a; return v;
#endif
}
static inline int vany_@S@(vi_@S@ m) {
#if defined(__AVX__)
    return @MSK@((v_@S@)m) != 0;
#else
    @I@ r = 0; for (int j = 0; j < VL_@S@; j++) r |= m[j]; return r != 0;
#endif
}

/* |x ^ w_k|, summed in feature order (the same order as every vector lane below) */
static inline @T@ smatch_@S@(const @T@ *x, const @T@ *W, int64_t ld, int64_t k, int64_t D) {
    @T@ s = 0;
    for (int64_t i = 0; i < D; i++) { @T@ w = W[i * ld + k]; s += (w < x[i]) ? w : x[i]; }
    return s;
}
static inline @T@ snorm_@S@(const @T@ *W, int64_t ld, int64_t k, int64_t D) {
    @T@ s = 0;
    for (int64_t i = 0; i < D; i++) s += W[i * ld + k];
    return s;
}
static inline @T@ choice_@S@(@T@ s, @T@ nrm, @T@ alpha) {
    @T@ den = alpha + nrm;
    return den > 0 ? s / den : (@T@)1;
}

typedef struct {
    @T@ alpha, smin;   /* smin: the least s with s / M >= rho (vigilance as one compare) */
    int textbook;
    @T@ *N;            /* |w_k|, refreshed by every scoring pass */
} ctx_@S@;

/* ranking key: T, or -inf where the textbook search would reset (fails vigilance) */
static inline @T@ key_@S@(const ctx_@S@ *c, @T@ s, int64_t k) {
    if (c->textbook && !(s >= c->smin)) return -INFINITY;
    return choice_@S@(s, c->N[k], c->alpha);
}
static inline void fold1_@S@(const ctx_@S@ *c, @T@ s, int64_t k, @T@ *qb, int64_t *kb) {
    @T@ q = key_@S@(c, s, k);
    if (q > *qb || (q == *qb && k < *kb)) { *qb = q; *kb = k; }
}

/* Fold VL categories k0.. with match sums s into the running best (qb, kb) of one input.
   a = s * rc (rc = 1 / (alpha + |w|)) is within 3 roundoffs of the exact T = s / (alpha + |w|),
   so lanes with a < MARGIN * qb cannot reach qb: only the rest get the exact division. Lanes
   with alpha + |w| == 0 (T = 1 by definition) are always scored exactly. */
static inline void fold_@S@(const ctx_@S@ *c, v_@S@ s, v_@S@ rc, vi_@S@ zero, int64_t k0,
                            @T@ *qb, int64_t *kb) {
    vi_@S@ m = (s * rc) >= vsplat_@S@(*qb * MARGIN_@S@);
    if (c->textbook) m &= (s >= vsplat_@S@(c->smin));
    m |= zero;
    if (!vany_@S@(m)) return;
    for (int j = 0; j < VL_@S@; j++)
        if (m[j]) fold1_@S@(c, s[j], k0 + j, qb, kb);
}

/* match sums of ROWS inputs against one tile of ART_VECS * VL categories, folded into their
   running bests; ROWS is a literal at every call, so each variant is compiled separately */
static inline __attribute__((always_inline)) void tile_@S@(
        const ctx_@S@ *c, const @T@ *W, int64_t ld, int64_t D, int64_t k0, const @T@ *X, int ROWS,
        const v_@S@ *rc, const vi_@S@ *zero, @T@ *qb, int64_t *kb) {
    v_@S@ acc[ART_ROWS][ART_VECS];
    for (int r = 0; r < ROWS; r++) for (int v = 0; v < ART_VECS; v++) acc[r][v] = (v_@S@){0};
    for (int64_t i = 0; i < D; i++) {
        v_@S@ w[ART_VECS];
        for (int v = 0; v < ART_VECS; v++) w[v] = *(const vu_@S@ *)(W + i * ld + k0 + v * VL_@S@);
        for (int r = 0; r < ROWS; r++) {
            v_@S@ x = vsplat_@S@(X[r * D + i]);
            for (int v = 0; v < ART_VECS; v++) acc[r][v] += vmin_@S@(w[v], x);
        }
    }
    for (int r = 0; r < ROWS; r++)
        for (int v = 0; v < ART_VECS; v++) fold_@S@(c, acc[r][v], rc[v], zero[v], k0 + v * VL_@S@, qb + r, kb + r);
}

/* For inputs l < R: (qb[l], kb[l]) = the best key (first index of the max) over categories
   k < n, in one register-tiled pass over the prototypes -- each tile of prototypes is loaded
   once for all R inputs -- which also refreshes the norms N[k < n]. */
static void score_block_@S@(const ctx_@S@ *c, const @T@ *W, int64_t ld, int64_t D, int64_t n,
                            const @T@ *X, int64_t R, @T@ *qb, int64_t *kb) {
    const int64_t TK = ART_VECS * VL_@S@;
    int64_t nt = n - n % TK, r4 = R - R % ART_ROWS;
    for (int64_t l = 0; l < R; l++) { qb[l] = -INFINITY; kb[l] = -1; }
    for (int64_t k0 = 0; k0 < nt; k0 += TK) {
        /* norms of this tile, in feature order (this also pulls the tile into L1) */
        v_@S@ nv[ART_VECS], rc[ART_VECS];
        vi_@S@ zero[ART_VECS];
        for (int v = 0; v < ART_VECS; v++) nv[v] = (v_@S@){0};
        for (int64_t i = 0; i < D; i++)
            for (int v = 0; v < ART_VECS; v++) nv[v] += *(const vu_@S@ *)(W + i * ld + k0 + v * VL_@S@);
        for (int v = 0; v < ART_VECS; v++) {
            *(vu_@S@ *)(c->N + k0 + v * VL_@S@) = nv[v];
            v_@S@ den = vsplat_@S@(c->alpha) + nv[v];
            zero[v] = den <= (v_@S@){0};
            v_@S@ safe = (v_@S@)(((vi_@S@)den & ~zero[v]) | ((vi_@S@)vsplat_@S@(1) & zero[v]));
            rc[v] = vsplat_@S@(1) / safe;
        }
        int64_t l0 = 0;
        for (; l0 < r4; l0 += ART_ROWS) tile_@S@(c, W, ld, D, k0, X + l0 * D, ART_ROWS, rc, zero, qb + l0, kb + l0);
        for (; l0 < R; l0++) tile_@S@(c, W, ld, D, k0, X + l0 * D, 1, rc, zero, qb + l0, kb + l0);
    }
    for (int64_t k = nt; k < n; k++) {
        c->N[k] = snorm_@S@(W, ld, k, D);
        for (int64_t l = 0; l < R; l++) fold1_@S@(c, smatch_@S@(X + l * D, W, ld, k, D), k, qb + l, kb + l);
    }
}

/*
 * Learn B inputs in order for networks p = p0, p0 + pstep, ... < p1.
 * W + p * wsp: network p's prototypes, element (feature i, category k) at [i * ld + k].
 * X + p * xsp: its inputs, input t at [t * D]. variant: 0 = P4, 1 = textbook.
 * on_full: 0 = error (stop the network, err_t[p] = t), 1 = winner.
 * Returns 0, or -1 if scratch memory could not be allocated.
 */
int art_learn_@S@(@T@ *W, int64_t wsp, int64_t ld, int64_t *count, int64_t K, int64_t D,
                  const @T@ *X, int64_t xsp, int64_t B,
                  const @T@ *rho_p, const @T@ *beta_p, const @T@ *alpha_p, const uint8_t *active,
                  int variant, int on_full, int64_t L,
                  int64_t *cat, uint8_t *flags, int64_t *err_t,
                  int64_t p0, int64_t p1, int64_t pstep) {
    const int textbook = variant == 1;
    const @T@ M = (@T@)(D / 2);
    if (L < 1) L = 1;
    @T@ *N = (@T@ *)malloc(sizeof(@T@) * (size_t)(K + 2 * VL_@S@));
    @T@ *xb = (@T@ *)malloc(sizeof(@T@) * (size_t)((L + 1) * D));
    @T@ *wn = (@T@ *)malloc(sizeof(@T@) * (size_t)D);
    @T@ *qb = (@T@ *)malloc(sizeof(@T@) * (size_t)(L + 1));
    int64_t *kb = (int64_t *)malloc(sizeof(int64_t) * (size_t)(L + 1));
    uint8_t *touched = (uint8_t *)calloc((size_t)(K + 1), 1);
    int64_t *tl = (int64_t *)malloc(sizeof(int64_t) * (size_t)(L + 1));
    if (!N || !xb || !wn || !qb || !kb || !touched || !tl) {
        free(N); free(xb); free(wn); free(qb); free(kb); free(touched); free(tl);
        return -1;
    }
    for (int64_t p = p0; p < p1; p += pstep) {
        int64_t *cp = cat + p * B;
        uint8_t *fp = flags + p * B;
        err_t[p] = -1;
        if (active && !active[p]) {
            for (int64_t t = 0; t < B; t++) { cp[t] = -1; fp[t] = 0; }
            continue;
        }
        @T@ *Wp = W + p * wsp;
        const @T@ *Xp = X + p * xsp;
        const @T@ rho = rho_p[p], beta = beta_p[p], alpha = alpha_p[p];
        ctx_@S@ c;
        c.alpha = alpha; c.textbook = textbook; c.N = N;
        /* smin: fl(s / M) is monotone in s, so {s : s / M >= rho} = [smin, inf) */
        @T@ sm = rho * M;
        for (int it = 0; it < 64 && sm / M >= rho; it++) sm = @NEXT@(sm, -INFINITY);
        for (int it = 0; it < 64 && !(sm / M >= rho); it++) sm = @NEXT@(sm, INFINITY);
        c.smin = sm;
        int64_t n = count[p];
        int stopped = 0;
        for (int64_t t0 = 0; t0 < B && !stopped; t0 += L) {
            int64_t Lb = (B - t0 < L) ? B - t0 : L;
            int64_t n0 = n, ntl = 0;
            memcpy(xb, Xp + t0 * D, sizeof(@T@) * (size_t)(Lb * D));
            /* 1. score the whole block against the categories as they are now */
            score_block_@S@(&c, Wp, ld, D, n0, xb, Lb, qb, kb);
            /* 2. resolve the inputs in order; only categories changed (touched) or created
                  since the block started need fresh scores */
            for (int64_t l = 0; l < Lb; l++) {
                const @T@ *x = xb + l * D;
                int64_t t = t0 + l;
                @T@ bv = qb[l]; int64_t bk = kb[l];  /* snapshot winner among categories < n0 */
                if (bk >= 0 && touched[bk]) {         /* stale: score this input afresh (rare) */
                    memcpy(xb + Lb * D, x, sizeof(@T@) * (size_t)D);
                    score_block_@S@(&c, Wp, ld, D, n0, xb + Lb * D, 1, qb + Lb, kb + Lb);
                    bv = qb[Lb]; bk = kb[Lb];
                } else {
                    for (int64_t u = 0; u < ntl; u++) fold1_@S@(&c, smatch_@S@(x, Wp, ld, tl[u], D), tl[u], &bv, &bk);
                }
                for (int64_t k = n0; k < n; k++)      /* created in this block */
                    fold1_@S@(&c, smatch_@S@(x, Wp, ld, k, D), k, &bv, &bk);
                int resonate;
                if (textbook) resonate = bv > -INFINITY;
                else resonate = n > 0 && smatch_@S@(x, Wp, ld, bk, D) >= c.smin;
                if (resonate) {
                    int changed = 0;
                    for (int64_t i = 0; i < D; i++) {
                        @T@ w = Wp[i * ld + bk];
                        @T@ src = textbook ? ((w < x[i]) ? w : x[i]) : x[i];
                        @T@ nw = beta * src + (1 - beta) * w;
                        wn[i] = nw;
                        changed |= nw != w;
                    }
                    if (changed) {
                        for (int64_t i = 0; i < D; i++) Wp[i * ld + bk] = wn[i];
                        N[bk] = snorm_@S@(Wp, ld, bk, D);
                        if (bk < n0 && !touched[bk]) { touched[bk] = 1; tl[ntl++] = bk; }
                    }
                    cp[t] = bk; fp[t] = 2;
                } else if (n < K) {
                    for (int64_t i = 0; i < D; i++) Wp[i * ld + n] = x[i];
                    N[n] = snorm_@S@(Wp, ld, n, D);
                    cp[t] = n; fp[t] = 1;
                    n++;
                } else if (on_full == 1) {  /* full: the winner, without learning */
                    int64_t j = bk;
                    if (textbook) {
                        @T@ best = -INFINITY; j = 0;
                        for (int64_t k = 0; k < n; k++) {
                            @T@ v = choice_@S@(smatch_@S@(x, Wp, ld, k, D), N[k], alpha);
                            if (v > best) { best = v; j = k; }
                        }
                    }
                    cp[t] = j; fp[t] = 0;
                } else {
                    err_t[p] = t;
                    for (int64_t u = t; u < B; u++) { cp[u] = -1; fp[u] = 0; }
                    stopped = 1;
                    break;
                }
            }
            for (int64_t u = 0; u < ntl; u++) touched[tl[u]] = 0;
        }
        count[p] = n;
    }
    free(N); free(xb); free(wn); free(qb); free(kb); free(touched); free(tl);
    return 0;
}
"""


def _c_source() -> str:
    inst = []
    for t, i, s, mn, msk, eps, nxt, set1 in (
        (
            "float",
            "int32_t",
            "f32",
            "__builtin_ia32_minps256",
            "__builtin_ia32_movmskps256",
            "5.9604644775390625e-08",
            "nextafterf",
            "_mm256_set1_ps",
        ),
        (
            "double",
            "int64_t",
            "f64",
            "__builtin_ia32_minpd256",
            "__builtin_ia32_movmskpd256",
            "1.1102230246251565e-16",
            "nextafter",
            "_mm256_set1_pd",
        ),
    ):
        src = _C_TEMPLATE
        for a, v in (
            ("@T@", t),
            ("@I@", i),
            ("@S@", s),
            ("@MIN@", mn),
            ("@MSK@", msk),
            ("@EPS@", eps),
            ("@NEXT@", nxt),
            ("@SET1@", set1),
        ):
            src = src.replace(a, v)
        inst.append(src)
    return _C_PRELUDE + "".join(inst)


_NATIVE: dict = {"lib": None, "error": None, "tried": False, "warned": False}
_NATIVE_LOCK = threading.Lock()
_POOL: ThreadPoolExecutor | None = None


def _cache_dir() -> Path:
    root = os.environ.get("FUZZYRL_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
        "fuzzyrl",
    )
    return Path(root)


def _compile_native():
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise RuntimeError("no C compiler found (set CC, or install gcc/clang)")
    src = _c_source()
    base = ["-O3", "-ffp-contract=off", "-fno-strict-aliasing", "-fPIC", "-shared", "-std=gnu99"]
    key = hashlib.sha256(
        "\0".join(
            [src, cc, " ".join(base), platform.machine(), platform.processor(), platform.node()]
        ).encode()
    ).hexdigest()[:16]
    out_dir = _cache_dir()
    lib_path = out_dir / f"fuzzy_art_{key}.so"
    if not lib_path.exists():
        out_dir.mkdir(parents=True, exist_ok=True)
        errors = []
        with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
            c_file = Path(tmp) / "fuzzy_art.c"
            c_file.write_text(src)
            tmp_lib = Path(tmp) / "fuzzy_art.so"
            # -march=native where the compiler knows it: AVX on x86 (the tile is 32-byte vectors)
            for flags in (base + ["-march=native"], base):
                r = subprocess.run(
                    [cc, *flags, str(c_file), "-o", str(tmp_lib), "-lm"],
                    capture_output=True,
                    text=True,
                )
                if r.returncode == 0:
                    os.replace(
                        tmp_lib, lib_path
                    )  # atomic: concurrent builds cannot see half a file
                    break
                errors.append(r.stderr.strip()[-2000:])
            else:
                raise RuntimeError(
                    f"compiling the Fuzzy ART kernel with {cc} failed:\n" + "\n".join(errors)
                )
    lib = ctypes.CDLL(str(lib_path))
    for name in ("art_learn_f32", "art_learn_f64"):
        f = getattr(lib, name)
        f.restype = ctypes.c_int
        f.argtypes = (
            [
                ctypes.c_void_p,
                ctypes.c_int64,
                ctypes.c_int64,
                ctypes.c_void_p,
                ctypes.c_int64,
                ctypes.c_int64,
            ]
            + [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64]
            + [ctypes.c_void_p] * 4
            + [ctypes.c_int, ctypes.c_int, ctypes.c_int64]
            + [ctypes.c_void_p] * 3
            + [ctypes.c_int64] * 3
        )
    return lib


def native_available(warn: bool = False) -> bool:
    """Whether the native CPU kernel compiled and loaded (compiles it on the first call).

    Set ``FUZZYRL_ART_NATIVE=0`` to disable it. With ``warn``, a failure is reported once.
    """
    with _NATIVE_LOCK:
        if not _NATIVE["tried"]:
            _NATIVE["tried"] = True
            if os.environ.get("FUZZYRL_ART_NATIVE", "1") == "0":
                _NATIVE["error"] = "disabled by FUZZYRL_ART_NATIVE=0"
            else:
                try:
                    _NATIVE["lib"] = _compile_native()
                except Exception as err:  # no compiler, odd platform: the torch backend still works
                    _NATIVE["error"] = str(err)
        if _NATIVE["lib"] is None and warn and not _NATIVE["warned"]:
            _NATIVE["warned"] = True
            if not _NATIVE["error"].startswith("disabled"):
                warnings.warn(
                    f"fuzzyrl.art: native kernel unavailable, using torch ({_NATIVE['error']})",
                    stacklevel=3,
                )
        return _NATIVE["lib"] is not None


def _pool(n: int) -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None or _POOL._max_workers < n:
        _POOL = ThreadPoolExecutor(max_workers=n, thread_name_prefix="fuzzyrl-art")
    return _POOL


def _learn_native_(w, n, x, rho, beta, alpha, act, variant, on_full, block):
    p, k, d = w.shape
    b = x.shape[-2]
    # the kernel wants [P, 2M, K] with the K dim contiguous: FuzzyART stores exactly that
    soa = w.transpose(1, 2)
    work = soa if (soa.stride(2) == 1 and soa.stride(1) >= k) else soa.contiguous()
    ld, wsp = work.stride(1), work.stride(0)
    counts = n if n.is_contiguous() else n.contiguous()
    cat = torch.empty(p, b, dtype=torch.long)
    flags = torch.empty(p, b, dtype=torch.uint8)
    err_t = torch.full((p,), -1, dtype=torch.long)
    act_u8 = None if act is None else act.to(torch.uint8).contiguous()
    xsp = 0 if x.dim() == 2 else b * d
    fn = _NATIVE["lib"].art_learn_f32 if w.dtype == torch.float32 else _NATIVE["lib"].art_learn_f64
    # threads: split the networks (interleaved, so big and small ones mix); small jobs run inline
    nthreads = min(torch.get_num_threads(), p)
    if (
        nthreads > 1
    ):  # below ~1M category-features of work a thread hand-off costs more than it saves
        nthreads = max(1, min(nthreads, 1 + p * b * max(1, int(counts.max())) * d // 1_000_000))

    def run(t0: int) -> int:
        return fn(
            work.data_ptr(),
            wsp,
            ld,
            counts.data_ptr(),
            k,
            d,
            x.data_ptr(),
            xsp,
            b,
            rho.data_ptr(),
            beta.data_ptr(),
            alpha.data_ptr(),
            None if act_u8 is None else act_u8.data_ptr(),
            int(variant == "textbook"),
            int(on_full == "winner"),
            int(block),
            cat.data_ptr(),
            flags.data_ptr(),
            err_t.data_ptr(),
            t0,
            p,
            nthreads,
        )

    if nthreads == 1:
        codes = [run(0)]
    else:
        codes = list(_pool(nthreads).map(run, range(nthreads)))
    if any(codes):
        raise MemoryError("fuzzyrl.art: the native kernel could not allocate its scratch memory")
    if work is not soa:
        soa.copy_(work)
    if counts is not n:
        n.copy_(counts)
    return cat, (flags & _CREATED).bool(), (flags & _RESONATED).bool(), err_t


# --------------------------------------------------------------------------------------------
# Module: owns the networks' state.
# --------------------------------------------------------------------------------------------


class FuzzyART(nn.Module):
    """``P`` independent Fuzzy ART networks (``batch_shape``) with a fixed category capacity.

    Args:
        num_inputs: ``M``, the input dimension before complement coding.
        capacity: ``K``, categories per network (preallocated; see ``on_full``).
        rho: vigilance in [0, 1], a float or ``[*P]`` (P4 draws one per learner).
        beta: learning rate in [0, 1], float or ``[*P]`` (P4: 0; textbook fast learning: 1).
        alpha: choice parameter >= 0, float or ``[*P]`` (P4: 0; textbook: small, e.g. 1e-3).
        batch_shape: the network dims ``P`` (e.g. ``(runs, learners)``).
        variant: ``"p4"`` (winner only: resonate or create) or ``"textbook"`` (search with reset).
        on_full: ``"error"`` or ``"winner"`` at capacity (module docstring).
        backend: ``"auto"``, ``"native"`` or ``"torch"`` (module docstring).
        dtype, device: of the prototypes.

    State (buffers, checkpointed): ``prototypes [*P, 2M, K]`` (stored feature-major so the
    native kernel reads categories contiguously; :attr:`weights` is the ``[*P, K, 2M]`` view),
    ``count [*P]``, and ``raw_rho``, ``raw_beta``, ``raw_alpha [*P]`` read through clamps.

    ``learn(a: [*P, B, M] or [B, M]) -> ARTResult`` learns in order; ``predict`` classifies
    without learning. Inputs are raw ``a`` in [0, 1]; the module complement codes them.
    """

    def __init__(
        self,
        num_inputs: int,
        capacity: int,
        *,
        rho: Tensor | float,
        beta: Tensor | float = 0.0,
        alpha: Tensor | float = 0.0,
        batch_shape: Sequence[int] = (),
        variant: str = "p4",
        on_full: str = "error",
        backend: str = "auto",
        dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
    ):
        super().__init__()
        if int(num_inputs) < 1 or int(capacity) < 1:
            raise ValueError(f"num_inputs and capacity must be >= 1, got {num_inputs}, {capacity}")
        for name, value, allowed in (
            ("variant", variant, VARIANTS),
            ("on_full", on_full, ON_FULL),
            ("backend", backend, BACKENDS),
        ):
            if value not in allowed:
                raise ValueError(f"{name}: {value!r} is not one of {allowed}")
        if not dtype.is_floating_point:
            raise ValueError(f"dtype must be floating point, got {dtype}")
        self.num_inputs = int(num_inputs)
        self.capacity = int(capacity)
        self.batch_shape = torch.Size(batch_shape)
        self.variant, self.on_full, self.backend = variant, on_full, backend
        d = 2 * self.num_inputs
        self.register_buffer(
            "prototypes",
            torch.ones(*self.batch_shape, d, self.capacity, dtype=dtype, device=device),
        )
        self.register_buffer(
            "count", torch.zeros(self.batch_shape, dtype=torch.long, device=device)
        )
        for name in ("rho", "beta", "alpha"):
            self.register_buffer(
                f"raw_{name}", torch.zeros(self.batch_shape, dtype=dtype, device=device)
            )
        self.rho, self.beta, self.alpha = rho, beta, alpha

    # constrained parameters: raw buffers, clamped views; setters validate
    def _set(self, name: str, value, lo: float, hi: float) -> None:
        p = max(1, self.batch_shape.numel())
        raw = getattr(self, f"raw_{name}")
        v = _as_param(value, p, raw.dtype, raw.device, name, lo, hi)
        raw.copy_(v.view(self.batch_shape))

    @property
    def rho(self) -> Tensor:
        """``[*P]`` vigilance in [0, 1]."""
        return self.raw_rho.clamp(0.0, 1.0)

    @rho.setter
    def rho(self, value) -> None:
        self._set("rho", value, 0.0, 1.0)

    @property
    def beta(self) -> Tensor:
        """``[*P]`` learning rate in [0, 1]."""
        return self.raw_beta.clamp(0.0, 1.0)

    @beta.setter
    def beta(self, value) -> None:
        self._set("beta", value, 0.0, 1.0)

    @property
    def alpha(self) -> Tensor:
        """``[*P]`` choice parameter >= 0."""
        return self.raw_alpha.clamp_min(0.0)

    @alpha.setter
    def alpha(self, value) -> None:
        self._set("alpha", value, 0.0, math.inf)

    @property
    def weights(self) -> Tensor:
        """``[*P, K, 2M]`` prototypes (a view of :attr:`prototypes`; rows >= count unused)."""
        return self.prototypes.transpose(-1, -2)

    @property
    def mask(self) -> Tensor:
        """``[*P, K]`` bool: category in use."""
        return torch.arange(self.capacity, device=self.count.device) < self.count.unsqueeze(-1)

    def _coded(self, a: Tensor) -> Tensor:
        if a.dim() < 2 or a.shape[-1] != self.num_inputs:
            raise ValueError(
                f"inputs must be [*{tuple(self.batch_shape)}, B, {self.num_inputs}] or "
                f"[B, {self.num_inputs}], got {tuple(a.shape)}"
            )
        return complement_code(a.to(self.prototypes.dtype))

    def learn(self, a: Tensor, *, active: Tensor | None = None, check: bool = True) -> ARTResult:
        """Present inputs ``a [*P, B, M]`` (or ``[B, M]``, the same for every network) in order.

        ``active [*P]`` bool limits learning to some networks. Returns :class:`ARTResult`.
        """
        if check:
            _check_unit(a, "inputs")
        if active is not None and active.shape != self.batch_shape:
            raise ValueError(
                f"active must be [*P] = {tuple(self.batch_shape)}, got {tuple(active.shape)}"
            )
        w = self.weights if self.batch_shape else self.weights.unsqueeze(0)
        n = self.count if self.batch_shape else self.count.unsqueeze(0)
        res = fuzzy_art_learn_(  # the clamped parameters are valid by construction: check=False
            w,
            n,
            self._coded(a),
            self.rho.reshape(-1),
            self.beta.reshape(-1),
            self.alpha.reshape(-1),
            variant=self.variant,
            on_full=self.on_full,
            active=None if active is None else active.reshape(n.shape),
            backend=self.backend,
            check=False,
        )
        if not self.batch_shape:
            res = ARTResult(*(r.squeeze(0) for r in res))
        return res

    forward = learn

    @torch.no_grad()
    def predict(self, a: Tensor, *, check: bool = True) -> tuple[Tensor, Tensor]:
        """Classify ``a [*P, B, M]`` or ``[B, M]`` without learning: ``(category, resonant)``,
        each ``[*P, B]`` (see :func:`fuzzy_art_predict`)."""
        if check:
            _check_unit(a, "inputs")
        w = self.weights if self.batch_shape else self.weights.unsqueeze(0)
        n = self.count if self.batch_shape else self.count.unsqueeze(0)
        cat, res = fuzzy_art_predict(
            w, n, self._coded(a), self.rho.reshape(-1), self.alpha.reshape(-1), variant=self.variant
        )
        if not self.batch_shape:
            cat, res = cat.squeeze(0), res.squeeze(0)
        return cat, res

    @torch.no_grad()
    def reset(self, mask: Tensor | None = None) -> None:
        """Forget all categories of the networks where ``mask [*P]`` is True (all if None)."""
        if mask is None:
            self.count.zero_()
            self.prototypes.fill_(1.0)
            return
        mask = mask.to(device=self.count.device, dtype=torch.bool)
        self.count.masked_fill_(mask, 0)
        self.prototypes.masked_fill_(mask[..., None, None], 1.0)

    def extra_repr(self) -> str:
        return (
            f"num_inputs={self.num_inputs}, capacity={self.capacity}, batch_shape={tuple(self.batch_shape)}, "
            f"variant={self.variant!r}, on_full={self.on_full!r}, backend={self.backend!r}"
        )
