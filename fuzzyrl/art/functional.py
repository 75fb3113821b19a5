r"""Fuzzy ART as pure batched functions: complement coding, choice, match, predict and learn.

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
``D = 2M`` complement-coded width, ``B`` inputs per call. A network's state is its prototypes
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
``"native"`` (CPU float32/float64, the C kernel of :mod:`fuzzyrl.art.native`) and ``"torch"``
(any device, any float dtype: one vectorised step per input, :func:`_learn_torch_` below).
``"auto"`` picks ``"native"`` where it can and falls back to ``"torch"`` (with one warning) if no
compiler works. The native kernel sums in feature order and divides as artlib does, so its
float64 results are artlib's ``FuzzyART`` results bit for bit; the torch backend's reductions
may round differently in the last bit (on the tests' random data both match artlib exactly).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from .native import KERNEL, _learn_native_, native_available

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
]

VARIANTS = ("p4", "textbook")
ON_FULL = ("error", "winner")
BACKENDS = ("auto", "native", "torch")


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
    if not bool(((t >= lo) & (t <= hi) & torch.isfinite(t)).all()):
        raise ValueError(f"{name} must lie in [{lo}, {hi}] and be finite, got {t.tolist()[:8]}")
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
            raise RuntimeError(f"the native Fuzzy ART kernel is unavailable: {KERNEL.error}")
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
