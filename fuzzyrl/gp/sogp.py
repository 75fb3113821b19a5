r"""Sparse online Gaussian process (Csato & Opper; P3's learner), many models at once.

``SparseOnlineGP`` owns the hyperparameters (raw, see :mod:`fuzzyrl.gp.hyperparameters`) and the
state buffers of ``P`` independent models in preallocated capacity ``S``; the maths is in
:mod:`fuzzyrl.gp.functional` (equations there). In short, with ``Q = C^-1``, ``C = K + s2 I``::

    mean(x*) = k*^T Q Y,  var(x*) = s2 + 1 - k*^T Q k*           (P3 eq 5-6)
    insert:  partitioned-inverse update of Q (eq 7-10), O(S^2)
    full:    score eps_p = 1 / Q_pp of every stored point and the new one (eq 11); drop the
             lowest by the reverse update (if it is the new point, the model is unchanged)

One :meth:`~SparseOnlineGP.insert` call updates all ``P`` models with one point each: models
below capacity append, full models replace (or skip), masked-out models are untouched; there is
no Python branch per model. Buffers (checkpointed with the module): ``basis [*P, S, D]``,
``targets [*P, S, O]``, ``alpha [*P, S, O]`` (``= Q targets``), ``c_inv [*P, S, S]``,
``count [*P]``.

Backends. On the CPU an insert runs by default as one fused C pass per model
(:mod:`fuzzyrl.gp.native`: kernel vector, ``Q k`` from the upper triangle, scores, decision and
the folded rank-2 update, one read and one write of ``Q``); on CUDA, where the kernel did not
build (``FUZZYRL_GP_NATIVE=0``, no compiler) or with ``backend="torch"`` it runs as torch ops.
Both make the same decisions; the values agree to rounding.

Numerical health. Rounding moves ``Q`` away from ``C^-1`` over many rank-2 updates. Every
``health_every`` inserts the module checks ``max |C Q - I|`` on ``health_rows`` rows (cycling
through the slots, ``O(rows S^2)``) and recomputes ``Q`` and ``alpha`` by Cholesky for the
models above ``health_tol`` (default 1e-8 in float64, 1e-3 in float32). ``health()`` and
``refresh()`` are also public. Changing the hyperparameters invalidates ``Q``: call ``refresh()``
(:func:`fuzzyrl.gp.fit.fit_hyperparameters` does).

>>> import torch
>>> gp = SparseOnlineGP(1, 1, capacity=2, lengthscale=1.0, noise=0.1, dtype=torch.float64)
>>> _ = gp.insert(torch.tensor([0.0]), torch.tensor([1.0]))
>>> _ = gp.insert(torch.tensor([1.0]), torch.tensor([1.0]))
>>> mean, var = gp.predict(torch.tensor([[0.5]]))
>>> round(mean.item(), 6), round(var.item(), 6), int(gp.count)
(1.034258, 0.18727, 2)
>>> pop = SparseOnlineGP(6, 2, capacity=50, batch_shape=(64,))     # 64 models, D = 6, O = 2
>>> info = pop.insert(torch.rand(64, 6), torch.rand(64, 2))
>>> pop.count.shape, bool(info.inserted.all()), pop.predict(torch.rand(64, 5, 6))[0].shape
(torch.Size([64]), True, torch.Size([64, 5, 2]))
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from fuzzyrl.config import MEMORY_BUDGET_BYTES, memory_budget

from .functional import (
    SOGPInsertInfo,
    SOGPState,
    active_mask,
    gp_log_marginal_likelihood,
    novelty_scores,
    sogp_health,
    sogp_insert,
    sogp_predict,
    sogp_refresh,
    sogp_remove,
)
from .hyperparameters import GPHyperparameters

__all__ = ["SparseOnlineGP"]


MEMORY_BUDGET = MEMORY_BUDGET_BYTES
"""the default of the most bytes of ``[*P, S, S]`` state one :class:`SparseOnlineGP` may allocate (16 GiB, the trainers'
budget); ``FUZZYRL_MEMORY_BUDGET_GIB`` sets another (:func:`fuzzyrl.config.memory_budget`)"""


class SparseOnlineGP(GPHyperparameters):
    """``P`` sparse online GPs with RBF kernel, capacity ``S``, ``D`` inputs, ``O`` outputs.

    Args:
        input_dim: ``D``.
        output_dim: ``O`` (each output a GP sharing the kernel and the basis).
        capacity: ``S >= 1`` basis points per model (P3: 900).
        batch_shape: ``(*P,)`` (``()``: one model, inputs without a leading ``P``).
        lengthscale: RBF length scale ``l > 0`` (float or tensor ``[*P, 1]`` / ``[*P, D]``).
        noise: observation noise variance ``s2`` (P3: 0.1).
        ard: one length scale per input.
        novelty_threshold: skip points whose latent predictive variance ``1 - k^T Q k`` is below
            this (default 0: every point is considered; past capacity eq 11 decides).
        health_every: inserts between health checks (0: never check automatically).
        health_rows: rows of ``C Q - I`` checked each time.
        health_tol: refresh a model when the check exceeds this (default 1e-8 for float64,
            1e-3 for float32).
        validate: check inputs on every call (shapes, finite values; one host sync per call).
        backend: the insert's update: ``"auto"`` (the fused native C kernel of
            :mod:`fuzzyrl.gp.native` on the CPU where it built, else torch; torch on CUDA),
            ``"torch"`` or ``"native"`` (see :func:`~fuzzyrl.gp.functional.sogp_insert`).
    """

    def __init__(self, input_dim: int, output_dim: int = 1, *, capacity: int = 900,
                 batch_shape=(), lengthscale=1.0, noise=0.1, ard: bool = False,
                 novelty_threshold: float = 0.0, health_every: int = 256, health_rows: int = 4,
                 health_tol: float | None = None, validate: bool = True,
                 noise_floor: float = 1e-6, dtype: torch.dtype = torch.float32,
                 device=None, backend: str = "auto") -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"capacity must be an integer >= 1, got {capacity!r}")
        if not isinstance(output_dim, int) or output_dim < 1:
            raise ValueError(f"output_dim must be an integer >= 1, got {output_dim!r}")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        models = max(1, torch.Size(batch_shape).numel())
        nbytes = models * (2 * capacity**2 + capacity * (int(input_dim) + output_dim)) * (4 if dtype == torch.float32 else 8)
        budget = memory_budget()
        if nbytes > budget:
            raise ValueError(
                f"capacity: {capacity} basis points x {models} models need {nbytes / 2**30:.4g} GiB "
                f"(two [S, S] matrices each), more than the {budget / 2**30:g} GiB allowed (FUZZYRL_MEMORY_BUDGET_GIB sets another budget)"
            )
        if backend not in ("auto", "torch", "native"):
            raise ValueError(f"backend must be 'auto', 'torch' or 'native', got {backend!r}")
        if not (novelty_threshold >= 0.0):
            raise ValueError(f"novelty_threshold must be >= 0, got {novelty_threshold!r}")
        if not isinstance(health_every, int) or health_every < 0:
            raise ValueError(f"health_every must be an integer >= 0, got {health_every!r}")
        if not isinstance(health_rows, int) or health_rows < 1:
            raise ValueError(f"health_rows must be an integer >= 1, got {health_rows!r}")
        super().__init__(input_dim, batch_shape=batch_shape, lengthscale=lengthscale,
                         noise=noise, ard=ard, noise_floor=noise_floor, dtype=dtype,
                         device=device)
        self.output_dim = output_dim
        self.capacity = capacity
        self.novelty_threshold = float(novelty_threshold)
        self.health_every = health_every
        self.health_rows = health_rows
        self.health_tol = (1e-8 if dtype == torch.float64 else 1e-3) if health_tol is None \
            else float(health_tol)
        self.validate = validate
        self.backend = backend
        self._inserts = 0
        self._health_cursor = 0
        self.refreshes = 0  # models refreshed by the automatic health check (a diagnostic)
        z = dict(dtype=dtype, device=device)
        bs, s = self.batch_shape, capacity
        self.register_buffer("basis", torch.zeros(*bs, s, input_dim, **z))
        self.register_buffer("targets", torch.zeros(*bs, s, output_dim, **z))
        self.register_buffer("alpha", torch.zeros(*bs, s, output_dim, **z))
        if torch.device(device or "cpu").type == "cpu":  # streamed every call: huge pages
            from .native import hugepage_zeros

            self.register_buffer("c_inv", hugepage_zeros(*bs, s, s, dtype=dtype))
        else:
            self.register_buffer("c_inv", torch.zeros(*bs, s, s, **z))
        self.register_buffer("count", torch.zeros(bs, dtype=torch.int64, device=device))

    # -- state plumbing -------------------------------------------------------------------
    @property
    def num_models(self) -> int:
        """``P``, the number of models (product of ``batch_shape``)."""
        return self.batch_shape.numel()

    def state(self) -> SOGPState:
        """The buffers as a flat :class:`SOGPState` (views: ``[P, S, ...]``)."""
        p, s = self.num_models, self.capacity
        return SOGPState(self.basis.view(p, s, -1), self.targets.view(p, s, -1),
                         self.alpha.view(p, s, -1), self.c_inv.view(p, s, s),
                         self.count.view(p))

    def _load(self, st: SOGPState) -> None:
        for name, t in zip(SOGPState._fields, st, strict=True):
            buf = getattr(self, name)
            if t.data_ptr() != buf.data_ptr():
                buf.copy_(t.view(buf.shape))

    def _check(self, name: str, t: Tensor, tail: tuple[int, ...], what: str) -> Tensor:
        want = (*self.batch_shape, *tail)
        if not isinstance(t, Tensor):
            t = torch.as_tensor(t, dtype=self.basis.dtype, device=self.basis.device)
        if tuple(t.shape) != want:
            raise ValueError(f"{name} must have shape {list(want)} ({what}), "
                             f"got {list(t.shape)}")
        return t

    def _unflat(self, t: Tensor) -> Tensor:
        return t.reshape(tuple(self.batch_shape) + tuple(t.shape[1:]))

    # -- learning ---------------------------------------------------------------------------
    @torch.no_grad()
    def insert(self, x: Tensor, y: Tensor, mask: Tensor | None = None) -> SOGPInsertInfo:
        """Offer one point to every model (eq 7-11); see :func:`~fuzzyrl.gp.functional.sogp_insert`.

        Args:
            x: ``[*P, D]`` inputs. y: ``[*P, O]`` targets. mask: ``[*P]`` bool, models that
                take their point (default all).

        Returns:
            :class:`~fuzzyrl.gp.functional.SOGPInsertInfo`, each field ``[*P]``.

        Raises:
            ValueError: wrong shape or non-finite values (the model is left unchanged).
        """
        d, o = self.input_dim, self.output_dim
        if self.validate:
            x = self._check("x", x, (d,), "[*batch_shape, input_dim]")
            y = self._check("y", y, (o,), "[*batch_shape, output_dim]")
            if mask is not None:
                mask = self._check("mask", mask, (), "[*batch_shape], bool")
                if mask.dtype != torch.bool:
                    raise ValueError(f"mask must be a bool tensor, got {mask.dtype}")
            if not bool(torch.isfinite(x).all() & torch.isfinite(y).all()):  # one host sync
                name = "x" if not bool(torch.isfinite(x).all()) else "y"
                raise ValueError(f"{name} must contain only finite values (no NaN or inf)")
        p = self.num_models
        ls, s2 = self._flat()
        st, info = sogp_insert(
            self.state(), x.reshape(p, d).to(self.basis.dtype),
            y.reshape(p, o).to(self.basis.dtype),
            ls, s2, mask=None if mask is None else mask.reshape(p),
            novelty_threshold=self.novelty_threshold, inplace=True, backend=self.backend)
        self._load(st)
        self._inserts += 1
        if self.health_every and self._inserts % self.health_every == 0:
            self._auto_health()
        return SOGPInsertInfo(*(self._unflat(t) for t in info))

    def insert_sequence(self, x: Tensor, y: Tensor, mask: Tensor | None = None) -> Tensor:
        """Offer ``T`` points in order (a loop over time). ``x [T, *P, D]``, ``y [T, *P, O]``,
        ``mask [T, *P]``. Returns ``inserted [T, *P]`` bool."""
        out = [self.insert(x[t], y[t], None if mask is None else mask[t]).inserted
               for t in range(x.shape[0])]
        return torch.stack(out)

    @torch.no_grad()
    def remove(self, index: Tensor, mask: Tensor | None = None) -> None:
        """Remove stored point ``index [*P]`` (``0 <= index < count``) from each model (masked);
        the last stored point moves into its slot."""
        index = torch.as_tensor(index, device=self.count.device)
        if tuple(index.shape) != tuple(self.batch_shape):
            raise ValueError(f"index must have shape {list(self.batch_shape)}, "
                             f"got {list(index.shape)}")
        sel = self.count > 0 if mask is None else mask & (self.count > 0)
        if bool(((index < 0) | (index >= self.count))[sel].any()):
            raise ValueError("index must satisfy 0 <= index < count for every removing model")
        p = self.num_models
        st = sogp_remove(self.state(), index.reshape(p).long(),
                         mask=None if mask is None else mask.reshape(p), inplace=True)
        self._load(st)

    @torch.no_grad()
    def reset(self) -> None:
        """Forget every stored point (capacity and hyperparameters kept)."""
        for name in SOGPState._fields:
            getattr(self, name).zero_()

    # -- prediction -------------------------------------------------------------------------
    def predict(self, x: Tensor, *, include_noise: bool = True) -> tuple[Tensor, Tensor]:
        """Predictive mean (eq 5) and variance (eq 6).

        Args:
            x: ``[*P, N, D]`` queries. include_noise: add ``s2`` (eq 6) or not (latent).

        Returns:
            ``(mean [*P, N, O], var [*P, N])``; NaN (with zero gradient) for a query row that
            holds a NaN or +-inf.
        """
        if self.validate:
            if x.dim() != len(self.batch_shape) + 2 or tuple(x.shape[:-2]) != self.batch_shape \
                    or x.shape[-1] != self.input_dim:
                raise ValueError(f"x must have shape [{', '.join(map(str, self.batch_shape))}"
                                 f"{', ' if self.batch_shape else ''}N, {self.input_dim}], "
                                 f"got {list(x.shape)}")
        p, n = self.num_models, x.shape[-2]
        ls, s2 = self._flat()
        # a query with NaN / +-inf gets NaN mean and variance and no gradient (no host sync):
        # it is evaluated at 0 and masked, so it cannot poison the hyperparameters' gradients
        q = x.reshape(p, n, -1)
        finite = torch.mv((q.detach() * 0).reshape(p * n, -1), q.new_ones(q.shape[-1])).eq(0).reshape(p, n)
        q = torch.nan_to_num(q, nan=0.0, posinf=0.0, neginf=0.0)
        mean, var = sogp_predict(self.state(), q, ls, s2, include_noise=include_noise,
                                 backend=self.backend)
        mean = torch.where(finite.unsqueeze(-1), mean, math.nan)
        var = torch.where(finite, var, math.nan)
        return self._unflat(mean), self._unflat(var)

    def forward(self, x: Tensor) -> Tensor:
        """Predictive mean ``[*P, N, O]`` of ``x [*P, N, D]``."""
        return self.predict(x)[0]

    def novelty_scores(self) -> Tensor:
        """Eq 11 score ``1 / Q_pp`` of each stored point, ``[*P, S]`` (inf in unused slots)."""
        st = self.state()
        return self._unflat(novelty_scores(st.c_inv, st.count))

    # -- health and hyperparameters ---------------------------------------------------------
    @torch.no_grad()
    def health(self, rows: Tensor | None = None) -> Tensor:
        """``max |C Q - I|`` per model, ``[*P]`` (all rows, or the slots in ``rows [R]``)."""
        ls, s2 = self._flat()
        return self._unflat(sogp_health(self.state(), ls, s2, rows=rows))

    @torch.no_grad()
    def refresh(self, mask: Tensor | None = None) -> None:
        """Recompute ``Q = C^-1`` and ``alpha`` by Cholesky for the models in ``mask [*P]``
        (default all), e.g. after drift or a hyperparameter change."""
        ls, s2 = self._flat()
        st = self.state()
        if mask is None:
            new = sogp_refresh(st, ls, s2)
            st.c_inv.copy_(new.c_inv)
            st.alpha.copy_(new.alpha)
            return
        idx = mask.reshape(-1).nonzero().squeeze(-1)
        if idx.numel() == 0:
            return
        sub = SOGPState(*(t[idx] for t in st))
        new = sogp_refresh(sub, ls[idx], s2[idx])
        st.c_inv[idx] = new.c_inv
        st.alpha[idx] = new.alpha

    def _auto_health(self) -> None:
        rows = torch.arange(self._health_cursor, self._health_cursor + self.health_rows,
                            device=self.count.device)
        self._health_cursor = (self._health_cursor + self.health_rows) % self.capacity
        bad = self.health(rows) > self.health_tol
        if bool(bad.any()):
            self.refreshes += int(bad.sum())
            self.refresh(bad)

    def log_marginal_likelihood(self) -> Tensor:
        """Exact log marginal likelihood of the stored points, ``[*P]``; differentiable in
        ``raw_lengthscale`` and ``raw_noise`` (for fitting; call :meth:`refresh` after)."""
        st = self.state()
        ls, s2 = self._flat()
        mask = active_mask(st.count, self.capacity)
        return self._unflat(gp_log_marginal_likelihood(st.basis, st.targets, ls, s2, mask))

    def extra_repr(self) -> str:
        return (f"input_dim={self.input_dim}, output_dim={self.output_dim}, "
                f"capacity={self.capacity}, batch_shape={tuple(self.batch_shape)}")
