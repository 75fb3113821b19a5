r"""Gaussian-process maths as pure batched functions: RBF kernel, exact GP, sparse online GP.

Every function works on ``P`` independent models at once (a leading dimension, no Python loop
over models or basis points). Dimension letters: ``P`` models, ``S`` basis capacity, ``D`` input
dimension, ``O`` outputs, ``N`` points in a batch (training points or query points).

Kernel (the paper's RBF, no output scale, so :math:`k(x, x) = 1`)::

    k(x, x') = exp(-|x - x'|^2 / (2 l^2))          l: length scale, shared or one per input (ARD)

Exact GP with noise variance s2 on ``N`` points ``X``, targets ``Y [N, O]`` (each output an
independent GP with the same kernel)::

    C = K(X, X) + s2 I
    mean(x*) = k*^T C^-1 Y                             k* = K(X, x*)
    var(x*)  = s2 + 1 - k*^T C^-1 k*                   (latent variance without the s2)
    log p(Y) = sum_o [ -1/2 y_o^T C^-1 y_o ] - O/2 log|C| - O N/2 log(2 pi)

Sparse online GP (Csato & Opper, simplified as in Grollman & Jenkins 2007, "Dogged Learning",
eq 3-11). The state keeps the inverse ``Q = C^-1`` of the stored points directly. Adding a point
``x`` (target ``y``) is the partitioned-inverse update, eq 7-10::

    k = K(X, x),  q = Q k
    gamma = 1 / (s2 + 1 - k^T q)                                  (eq 8)
    m = -gamma q                                                  (eq 9)
    M = Q + m m^T / gamma                                         (eq 10)
    Q_new = [[M, m], [m^T, gamma]]                                (eq 7)
    alpha_new = Q_new [Y; y] = [alpha - gamma q r; gamma r],  r = y - k^T alpha

The novelty score of stored point ``p`` (eq 11) is its leave-one-out predictive variance, the
variance of ``y_p`` predicted from the other stored points::

    eps_p = 1 / Q_pp

Past capacity, the point with the lowest score among the ``S + 1`` (which may be the new point:
then the model is left as it was) is removed by running eq 7-10 in reverse. With ``j`` the point,
``a = Q[:, j]``::

    Q_rest = Q - a a^T / a_j        (row and column j become zero)
    alpha_rest = alpha - a alpha_j / a_j

Implementation note. Forming the ``(S + 1) x (S + 1)`` matrix and shrinking it again costs two
passes over it; :func:`sogp_insert` reaches the same result in one. The scores of the augmented
inverse need only its diagonal (``M_ii = Q_ii + gamma q_i^2``, and ``gamma`` for the new point).
If an old point ``j`` loses, the update is "remove ``j``, then insert ``x`` into the freed slot
``j``", which leaves the same point set and hence the same inverse; with
``q' = q - a q_j / a_j`` (``q`` after the removal) and ``u = q' - e_j`` both steps fold into one
symmetric rank-2 update ``Q += -a a^T / a_j + gamma' u u^T`` (and a rank-2 update of ``alpha``),
one batched ``baddbmm`` (``gamma' = 1 / (1 / gamma + q_j^2 / a_j)``). The new point's row and
column are what that update leaves (``-gamma' q'`` and ``gamma'`` on the diagonal, eq 7-9) up to
rounding, so they are not written separately. Below capacity the removal coefficient is zero
and the new point goes to slot ``count``. Stored points occupy slots ``0 .. count - 1``; rows and
columns of ``Q`` and entries of ``alpha`` for unused slots are zero, which is what lets unused
slots drop out of every sum without a mask. Rounding drifts ``Q`` away from ``C^-1`` over many
updates; :func:`sogp_health` measures ``|C Q - I|`` and :func:`sogp_refresh` recomputes ``Q`` and
``alpha`` from the stored points (Cholesky).

>>> import torch
>>> state = sogp_init(1, capacity=2, input_dim=1, output_dim=1, dtype=torch.float64)
>>> ls, s2 = torch.ones(1, 1, dtype=torch.float64), torch.full((1,), 0.1, dtype=torch.float64)
>>> for x, y in [(0.0, 1.0), (1.0, 1.0)]:
...     state, info = sogp_insert(state, torch.tensor([[x]]).double(), torch.tensor([[y]]).double(),
...                               ls, s2)
>>> mean, var = sogp_predict(state, torch.tensor([[[0.5]]]).double(), ls, s2)
>>> round(mean.item(), 6), round(var.item(), 6)
(1.034258, 0.18727)
>>> exact = exact_gp_predict(state.basis, state.targets, torch.tensor([[[0.5]]]).double(), ls, s2)
>>> torch.allclose(exact[0], mean), int(state.count)
(True, 2)
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = [
    "SOGPState",
    "SOGPInsertInfo",
    "rbf",
    "active_mask",
    "masked_covariance",
    "gp_log_marginal_likelihood",
    "exact_gp_predict",
    "sogp_init",
    "sogp_insert",
    "sogp_remove",
    "novelty_scores",
    "sogp_predict",
    "sogp_refresh",
    "sogp_health",
]

# Above this many elements in the [*, N, M, D] difference tensor, rbf switches to the
# |a|^2 + |b|^2 - 2 a.b expansion (one matmul, no big intermediate).
_DIFF_LIMIT = 1 << 21


class SOGPState(NamedTuple):
    """State of ``P`` sparse online GPs in preallocated capacity ``S``.

    Fields: ``basis [P, S, D]`` stored inputs; ``targets [P, S, O]`` stored targets;
    ``alpha [P, S, O]`` = ``C^-1 targets``; ``c_inv [P, S, S]`` the inverse ``C^-1`` of
    ``C = K + s2 I`` over the stored points; ``count [P]`` (int64) stored points per model.
    Slots ``>= count`` are unused: zero in ``targets``, ``alpha`` and the rows/columns of
    ``c_inv``.
    """

    basis: Tensor
    targets: Tensor
    alpha: Tensor
    c_inv: Tensor
    count: Tensor


class SOGPInsertInfo(NamedTuple):
    """What one :func:`sogp_insert` call did, per model (all ``[P]``).

    ``inserted``: the point is now stored. ``removed``: index of the stored point that was
    dropped to make room (-1: none; the new point then took its slot). ``slot``: the slot the new
    point went to (meaningful where ``inserted``). ``variance``: predictive variance of ``y`` at
    ``x`` before the update (noise included), i.e. the new point's novelty score.
    """

    inserted: Tensor
    removed: Tensor
    slot: Tensor
    variance: Tensor


def rbf(x1: Tensor, x2: Tensor, lengthscale: Tensor) -> Tensor:
    """RBF kernel ``exp(-|x1 - x2|^2 / (2 l^2))`` between two point sets.

    Args:
        x1: ``[*P, N, D]`` points.
        x2: ``[*P, M, D]`` points.
        lengthscale: ``[*P, 1]`` (shared) or ``[*P, D]`` (one per input), > 0; broadcasts.

    Returns:
        ``[*P, N, M]`` kernel values in ``(0, 1]``.
    """
    ls = lengthscale.unsqueeze(-2)  # [*P, 1, L]
    a, b = x1 / ls, x2 / ls
    batch = torch.broadcast_shapes(a.shape[:-2], b.shape[:-2]).numel()
    if batch * a.shape[-2] * b.shape[-2] * a.shape[-1] <= _DIFF_LIMIT:
        d2 = (a.unsqueeze(-2) - b.unsqueeze(-3)).pow(2).sum(-1)  # [*P, N, M]
    else:
        shift = b.mean(-2, keepdim=True).detach()  # centring keeps the expansion accurate
        a, b = a - shift, b - shift
        d2 = (a.pow(2).sum(-1, keepdim=True) + b.pow(2).sum(-1).unsqueeze(-2)
              - 2.0 * a @ b.transpose(-1, -2)).clamp_min(0.0)
    return torch.exp(-0.5 * d2)


def active_mask(count: Tensor, capacity: int) -> Tensor:
    """``[P, S]`` bool: slot ``s`` holds a point (``s < count``). ``count: [P]``."""
    return torch.arange(capacity, device=count.device) < count.unsqueeze(-1)


def masked_covariance(x: Tensor, lengthscale: Tensor, noise: Tensor,
                      mask: Tensor | None = None) -> Tensor:
    """``C = K(x, x) + s2 I`` with unused points replaced by identity rows and columns.

    Args:
        x: ``[P, N, D]`` points. lengthscale: ``[P, 1 or D]``. noise: ``[P]`` variance s2 > 0.
        mask: ``[P, N]`` bool, True where the point is used (default: all).

    Returns:
        ``[P, N, N]`` symmetric positive definite matrix; the diagonal of ``K`` is exactly 1.
    """
    n = x.shape[-2]
    eye = torch.eye(n, dtype=x.dtype, device=x.device)
    k = rbf(x, x, lengthscale)
    k = k * (1 - eye) + eye  # k(x, x) = 1 exactly, whatever the rounding of the distances
    c = k + noise[..., None, None] * eye
    if mask is not None:
        mm = mask.unsqueeze(-1) & mask.unsqueeze(-2)
        c = torch.where(mm, c, eye)
    return c


def gp_log_marginal_likelihood(x: Tensor, y: Tensor, lengthscale: Tensor, noise: Tensor,
                               mask: Tensor | None = None) -> Tensor:
    """Exact log marginal likelihood ``log p(Y | X)``, summed over the ``O`` outputs.

    Args:
        x: ``[P, N, D]`` inputs. y: ``[P, N, O]`` targets. lengthscale: ``[P, 1 or D]``.
        noise: ``[P]``. mask: ``[P, N]`` bool, points to use (default all).

    Returns:
        ``[P]``; differentiable in ``lengthscale`` and ``noise`` (and the data).
    """
    c = masked_covariance(x, lengthscale, noise, mask)
    if mask is not None:
        y = y * mask.unsqueeze(-1)
        n = mask.sum(-1).to(x.dtype)
    else:
        n = torch.full(x.shape[:-2], x.shape[-2], dtype=x.dtype, device=x.device)
    chol = torch.linalg.cholesky(c)
    sol = torch.cholesky_solve(y, chol)
    out = y.shape[-1]
    quad = (y * sol).sum((-1, -2))
    logdet = 2.0 * chol.diagonal(0, -2, -1).log().sum(-1)
    return -0.5 * quad - 0.5 * out * logdet - 0.5 * out * n * math.log(2.0 * math.pi)


def exact_gp_predict(x_train: Tensor, y_train: Tensor, x: Tensor, lengthscale: Tensor,
                     noise: Tensor, *, mask: Tensor | None = None,
                     include_noise: bool = True) -> tuple[Tensor, Tensor]:
    """Exact GP posterior (Cholesky) for ``P`` models.

    Args:
        x_train: ``[P, N, D]``. y_train: ``[P, N, O]``. x: ``[P, M, D]`` query points.
        lengthscale: ``[P, 1 or D]``. noise: ``[P]``. mask: ``[P, N]`` bool, training points to
        use (default all). include_noise: add ``s2`` to the variance (predict ``y``, not ``f``).

    Returns:
        ``(mean [P, M, O], var [P, M])``.
    """
    c = masked_covariance(x_train, lengthscale, noise, mask)
    ks = rbf(x, x_train, lengthscale)  # [P, M, N]
    if mask is not None:
        ks = ks * mask.unsqueeze(-2)
        y_train = y_train * mask.unsqueeze(-1)
    chol = torch.linalg.cholesky(c)
    mean = ks @ torch.cholesky_solve(y_train, chol)
    v = torch.linalg.solve_triangular(chol, ks.transpose(-1, -2), upper=False)  # [P, N, M]
    var = 1.0 - v.pow(2).sum(-2)
    if include_noise:
        var = var + noise.unsqueeze(-1)
    return mean, var


def sogp_init(num_models: int, capacity: int, input_dim: int, output_dim: int = 1, *,
              dtype: torch.dtype = torch.float32, device=None) -> SOGPState:
    """Empty state for ``P = num_models`` models of capacity ``S`` (all tensors zero)."""
    z = dict(dtype=dtype, device=device)
    return SOGPState(
        basis=torch.zeros(num_models, capacity, input_dim, **z),
        targets=torch.zeros(num_models, capacity, output_dim, **z),
        alpha=torch.zeros(num_models, capacity, output_dim, **z),
        c_inv=torch.zeros(num_models, capacity, capacity, **z),
        count=torch.zeros(num_models, dtype=torch.int64, device=device),
    )


def _rows(t: Tensor, index: Tensor) -> Tensor:
    """``t[p, index[p]]`` for each model: ``t [P, S, ...]``, ``index [P]`` -> ``[P, ...]``."""
    return t[torch.arange(t.shape[0], device=t.device), index]


@functools.cache
def _gemm_rank2_is_fast(dtype: torch.dtype, device_type: str) -> bool:
    # Measured at S = 900 (one model / 64 models): a float32 baddbmm with inner dimension 2
    # runs at memory speed with MKL on Intel (0.16 / 18 ms against 0.31 / 40 ms for two
    # addcmul_), but MKL's sgemm on AMD does not (2.0 / 220 ms against 0.32 / 126 ms);
    # float64 and CUDA are fine everywhere.
    if device_type != "cpu" or dtype != torch.float32:
        return True
    try:
        with open("/proc/cpuinfo") as fh:
            amd = "AuthenticAMD" in fh.read(4096)
    except OSError:
        amd = False
    return not (amd and "BLAS_INFO=mkl" in torch.__config__.show())


@functools.lru_cache(maxsize=64)
def _arange(n: int, device: torch.device) -> Tensor:
    return torch.arange(n, device=device)


def _rank2_update(c_inv: Tensor, a: Tensor, ca: Tensor, u: Tensor, cu: Tensor) -> None:
    """In place ``c_inv += ca a a^T + cu u u^T`` (``c_inv [P, S, S]``, ``a, u [P, S]``,
    ``ca, cu [P]``). This pass over ``c_inv`` is most of an insert's cost: one ``baddbmm``
    (one pass over memory) where the BLAS does it at memory speed, else two ``addcmul_``.
    """
    if _gemm_rank2_is_fast(c_inv.dtype, c_inv.device.type):
        uu = torch.stack([a, u], dim=-1)  # [P, S, 2]
        w = torch.stack([ca, cu], dim=-1).unsqueeze(-2)  # [P, 1, 2]
        c_inv.baddbmm_(uu * w, uu.transpose(-1, -2))
    else:
        c_inv.addcmul_((ca.unsqueeze(-1) * a).unsqueeze(-1), a.unsqueeze(-2))
        c_inv.addcmul_((cu.unsqueeze(-1) * u).unsqueeze(-1), u.unsqueeze(-2))


def sogp_insert(state: SOGPState, x: Tensor, y: Tensor, lengthscale: Tensor, noise: Tensor, *,
                mask: Tensor | None = None, novelty_threshold: float = 0.0,
                inplace: bool = False, backend: str = "auto") -> tuple[SOGPState, SOGPInsertInfo]:
    """Add one point to each of ``P`` models (eq 7-10), removing the lowest-score one past capacity.

    A model below capacity stores the point in slot ``count``. A full model scores its ``S``
    points and the new one (eq 11) and drops the lowest: if that is the new point the model is
    unchanged (``inserted`` False); otherwise the new point replaces it in its slot. Ties go to
    the stored point with the lowest index (it is dropped). A model also skips where ``mask`` is
    False, or where the latent predictive variance at ``x`` (``1 - k^T Q k``) is below
    ``novelty_threshold`` (default 0: never).

    Args:
        state: see :class:`SOGPState`; shapes ``[P, S, ...]``.
        x: ``[P, D]`` one input per model. y: ``[P, O]`` its target.
        lengthscale: ``[P, 1 or D]`` > 0. noise: ``[P]`` variance s2 > 0.
        mask: ``[P]`` bool, models that take the point (default all).
        novelty_threshold: skip points whose latent variance is below this.
        inplace: update ``state``'s tensors in place (no copy of ``c_inv``) and return them.
        backend: ``"auto"`` (the fused native CPU kernel of :mod:`fuzzyrl.gp.native` where it
            runs: CPU tensors of one dtype, nothing that requires grad, a contiguous state;
            else torch), ``"torch"``, or ``"native"`` (``ValueError`` saying why where it cannot
            run, ``RuntimeError`` if the kernel did not build). Same decisions and slots; the
            values agree to rounding (see :mod:`fuzzyrl.gp.native`).

    Returns:
        ``(new_state, info)`` with :class:`SOGPInsertInfo`.
    """
    if backend not in ("auto", "torch", "native"):
        raise ValueError(f"backend: must be 'auto', 'torch' or 'native', got {backend!r}")
    basis, targets, alpha, c_inv, count = state
    if not inplace:
        basis, targets, alpha, c_inv = basis.clone(), targets.clone(), alpha.clone(), c_inv.clone()
        count = count.clone()
    if backend != "torch":
        from . import native  # lazy: the kernel builds on first use

        st = SOGPState(basis, targets, alpha, c_inv, count)
        why = native.unsupported(st, x, y, lengthscale, noise, mask)
        if why is None and not all(t.is_contiguous() for t in st):
            why = "the state's tensors are not contiguous (the kernel updates them in place)"
        if why is None and torch.compiler.is_compiling():
            why = "torch.compile traces the torch path"
        if why is not None and backend == "native":
            raise ValueError(f"backend='native' cannot run this insert: {why}")
        if why is None and (backend == "native" or native.native_available(warn=True)):
            inserted, removed, slot, var_new = native.sogp_insert_native_(
                st, x, y, lengthscale, noise, mask, novelty_threshold)
            return st, SOGPInsertInfo(inserted=inserted, removed=removed, slot=slot, variance=var_new)
    n_models, cap, _ = basis.shape
    dtype = c_inv.dtype
    ar, slots = _arange(n_models, c_inv.device), _arange(cap, c_inv.device)
    k = rbf(x.unsqueeze(-2), basis, lengthscale).squeeze(-2)  # [P, S]
    q = torch.bmm(k.unsqueeze(-2), c_inv).squeeze(-2)  # [P, S] = Q k (Q symmetric); 0 if unused
    pred = torch.bmm(k.unsqueeze(-2), alpha).squeeze(-2)  # [P, O]
    latent = (1.0 - (k * q).sum(-1)).clamp_min(0.0)  # [P]
    var_new = noise + latent  # [P] = 1 / gamma (eq 8): the new point's score

    # eq 11 on the augmented inverse: M_ii = Q_ii + gamma q_i^2
    active = slots < count.unsqueeze(-1)  # [P, S]
    score = (1.0 / (c_inv.diagonal(0, -2, -1) + q * q / var_new.unsqueeze(-1)))
    score = score.masked_fill_(~active, math.inf)
    s_min, j = score.min(-1)  # [P] lowest stored point (first on ties)
    full = count >= cap
    want = latent >= novelty_threshold
    if mask is not None:
        want = want & mask
    replace = full & want & (s_min <= var_new)
    do = want & (replace | ~full)
    slot = torch.where(full, j, count.clamp(max=cap - 1))
    hot = slots == slot.unsqueeze(-1)  # [P, S]

    # remove j (reverse eq 7-10) where replace, folded with the insert into slot
    a = c_inv[ar, j]  # [P, S]  Q[:, j] (= row j, Q symmetric)
    a_j = a[ar, j]
    q_j = q[ar, j]
    alpha_j = alpha[ar, j]  # [P, O]
    c1 = -replace.to(dtype) / torch.where(replace, a_j, 1.0)  # [P] -1 / a_j, or 0
    cq = c1 * q_j
    q2 = torch.addcmul(q, cq.unsqueeze(-1), a)  # q' = q - a q_j / a_j
    var2 = var_new - cq * q_j  # 1 / gamma' = var_new + q_j^2 / a_j
    pred2 = torch.addcmul(pred, cq.unsqueeze(-1), alpha_j)  # y' = y_hat - q_j alpha_j / a_j
    gamma = do.to(dtype) / var2  # [P]
    r = y - pred2  # [P, O]
    g = gamma.unsqueeze(-1)

    u = q2 - hot.to(dtype)  # [P, S]  u = q' - e_slot
    _rank2_update(c_inv, a, c1, u, gamma)  # Q += c1 a a^T + gamma u u^T
    alpha.addcmul_(a.unsqueeze(-1), (c1.unsqueeze(-1) * alpha_j).unsqueeze(-2))
    alpha.addcmul_(u.unsqueeze(-1), (-g * r).unsqueeze(-2))

    # the new point's row and column came out of the rank-2 update (to rounding); unused
    # slots stay exactly zero, since q, u and the coefficients are zero there
    put = (hot & do.unsqueeze(-1)).unsqueeze(-1)  # [P, S, 1]
    torch.where(put, (g * r).unsqueeze(-2), alpha, out=alpha)
    torch.where(put, x.to(basis.dtype).unsqueeze(-2), basis, out=basis)
    torch.where(put, y.to(targets.dtype).unsqueeze(-2), targets, out=targets)
    count += (do & ~full).to(count.dtype)
    info = SOGPInsertInfo(inserted=do, removed=torch.where(replace, j, -1), slot=slot,
                          variance=var_new)
    return SOGPState(basis, targets, alpha, c_inv, count), info


def sogp_remove(state: SOGPState, index: Tensor, *, mask: Tensor | None = None,
                inplace: bool = False) -> SOGPState:
    """Remove stored point ``index[p]`` from each model (eq 7-10 in reverse), keeping slots packed.

    The last stored point (slot ``count - 1``) moves into the freed slot, so stored points stay
    in slots ``0 .. count - 2``.

    Args:
        state: see :class:`SOGPState`.
        index: ``[P]`` int64, ``0 <= index < count`` where removing.
        mask: ``[P]`` bool, models that remove (default: all with ``count > 0``).
        inplace: update the state's tensors in place.

    Returns:
        the new state.
    """
    basis, targets, alpha, c_inv, count = state
    if not inplace:
        basis, targets, alpha, c_inv = basis.clone(), targets.clone(), alpha.clone(), c_inv.clone()
        count = count.clone()
    n_models, cap, _ = basis.shape
    do = count > 0
    if mask is not None:
        do = do & mask
    j = torch.where(do, index, 0)
    a = _rows(c_inv, j)
    a_j = a.gather(-1, j.unsqueeze(-1)).squeeze(-1)
    c1 = torch.where(do, -1.0 / torch.where(do, a_j, 1.0), 0.0)
    c_inv.baddbmm_(a.unsqueeze(-1) * c1[:, None, None], a.unsqueeze(-2))
    alpha.baddbmm_(a.unsqueeze(-1), (c1.unsqueeze(-1) * _rows(alpha, j)).unsqueeze(-2))
    # swap slot j with the last stored slot, then clear the (new) last slot
    last = (count - 1).clamp_min(0)
    ar = torch.arange(cap, device=c_inv.device).expand(n_models, cap)
    d = do.unsqueeze(-1)
    perm = torch.where((ar == j.unsqueeze(-1)) & d, last.unsqueeze(-1), ar)
    perm = torch.where((ar == last.unsqueeze(-1)) & d, j.unsqueeze(-1), perm)
    keep = (ar < last.unsqueeze(-1)) | ~do.unsqueeze(-1)
    keep = keep & (ar < count.unsqueeze(-1))  # [P, S] slots stored after the removal

    def permute(t: Tensor) -> Tensor:
        g = t.gather(1, perm.view(n_models, cap, *([1] * (t.dim() - 2))).expand_as(t))
        return g * keep.view(n_models, cap, *([1] * (t.dim() - 2))).to(g.dtype)

    basis.copy_(permute(basis))
    targets.copy_(permute(targets))
    alpha.copy_(permute(alpha))
    c_inv.copy_(permute(permute(c_inv).transpose(-1, -2)).transpose(-1, -2))
    count -= do.to(count.dtype)
    return SOGPState(basis, targets, alpha, c_inv, count)


def novelty_scores(c_inv: Tensor, count: Tensor) -> Tensor:
    """Novelty score (eq 11) of each stored point: ``1 / Q_pp``, its leave-one-out variance.

    Args:
        c_inv: ``[P, S, S]``. count: ``[P]``.

    Returns:
        ``[P, S]``; ``inf`` in unused slots (never the lowest).
    """
    d = c_inv.diagonal(0, -2, -1)
    active = active_mask(count, c_inv.shape[-1])
    return torch.where(active, 1.0 / torch.where(active, d, 1.0), math.inf)


def sogp_predict(state: SOGPState, x: Tensor, lengthscale: Tensor, noise: Tensor, *,
                 include_noise: bool = True, backend: str = "auto") -> tuple[Tensor, Tensor]:
    """Predictive mean ``k*^T alpha`` (eq 5) and variance ``s2 + 1 - k*^T Q k*`` (eq 6).

    Args:
        state: see :class:`SOGPState`. x: ``[P, N, D]`` queries. lengthscale: ``[P, 1 or D]``.
        noise: ``[P]``. include_noise: add ``s2`` (the paper's eq 6) or return the latent part.
        backend: ``"auto"`` (the native CPU kernel, which reads the upper triangle of ``Q``
            once, for up to :data:`fuzzyrl.gp.native.PREDICT_MAX_QUERIES` queries per model
            with nothing requiring grad; else torch), ``"torch"`` or ``"native"`` (errors as
            :func:`sogp_insert`'s). The two agree to rounding.

    Returns:
        ``(mean [P, N, O], var [P, N])``.
    """
    if backend not in ("auto", "torch", "native"):
        raise ValueError(f"backend: must be 'auto', 'torch' or 'native', got {backend!r}")
    if backend != "torch":
        from . import native

        why = native.predict_unsupported(state, x, lengthscale, noise)
        if why is None and torch.compiler.is_compiling():
            why = "torch.compile traces the torch path"
        if why is not None and backend == "native":
            raise ValueError(f"backend='native' cannot run this prediction: {why}")
        if why is None and (backend == "native" or native.native_available(warn=True)):
            return native.sogp_predict_native(state, x, lengthscale, noise, include_noise)
    ks = rbf(x, state.basis, lengthscale)  # [P, N, S]; unused slots meet zero alpha / Q rows
    mean = ks @ state.alpha
    var = (1.0 - ((ks @ state.c_inv) * ks).sum(-1)).clamp_min(0.0)
    if include_noise:
        var = var + noise.unsqueeze(-1)
    return mean, var


def sogp_refresh(state: SOGPState, lengthscale: Tensor, noise: Tensor) -> SOGPState:
    """Recompute ``c_inv`` and ``alpha`` from the stored points (Cholesky), e.g. after drift.

    Also needed after the hyperparameters change. Returns a new state (basis, targets and
    count shared with the input). Cost ``O(P S^3)``.
    """
    active = active_mask(state.count, state.basis.shape[-2])
    c = masked_covariance(state.basis, lengthscale, noise, active)
    c_inv = torch.cholesky_inverse(torch.linalg.cholesky(c))
    mm = (active.unsqueeze(-1) & active.unsqueeze(-2)).to(c_inv.dtype)
    c_inv = c_inv * mm
    targets = state.targets * active.unsqueeze(-1)
    alpha = c_inv @ targets
    return SOGPState(state.basis, state.targets, alpha, c_inv, state.count)


def sogp_health(state: SOGPState, lengthscale: Tensor, noise: Tensor, *,
                rows: Tensor | None = None) -> Tensor:
    """How far ``c_inv`` is from ``C^-1``: ``max |C Q - I|`` over the stored block, per model.

    Args:
        state: see :class:`SOGPState`. lengthscale: ``[P, 1 or D]``. noise: ``[P]``.
        rows: ``[R]`` int64 slot indices to check (``O(R S^2)``; each is taken modulo the
            model's count), or None for the full product (``O(S^3)``).

    Returns:
        ``[P]`` max absolute entry of ``C Q - I`` over the checked rows (0 for empty models).
    """
    basis, c_inv, count = state.basis, state.c_inv, state.count
    cap = basis.shape[-2]
    active = active_mask(count, cap)
    if rows is None:
        c = masked_covariance(basis, lengthscale, noise, active)
        eye = torch.diag_embed(active.to(c_inv.dtype))
        err = (c @ c_inv - eye).abs()
        return err.amax((-1, -2))
    idx = rows.unsqueeze(0) % count.clamp_min(1).unsqueeze(-1)  # [P, R]
    xr = basis.gather(1, idx.unsqueeze(-1).expand(-1, -1, basis.shape[-1]))  # [P, R, D]
    cr = rbf(xr, basis, lengthscale) * active.unsqueeze(-2)  # [P, R, S]
    onehot = F.one_hot(idx, cap).to(c_inv.dtype)
    cr = cr * (1 - onehot) + onehot * (1.0 + noise[:, None, None])
    err = (cr @ c_inv - onehot * active.unsqueeze(-2)).abs().amax((-1, -2))
    return torch.where(count > 0, err, 0.0)
