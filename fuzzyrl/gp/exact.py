r"""Exact batched GP regression with the same RBF kernel as the sparse online GP.

For small data and as the parity reference of :class:`~fuzzyrl.gp.sogp.SparseOnlineGP`. With
training inputs ``X [N, D]``, targets ``Y [N, O]`` and ``C = K(X, X) + s2 I`` (Cholesky
``C = L L^T``)::

    mean(x*) = k*^T C^-1 Y
    var(x*)  = s2 + 1 - |L^-1 k*|^2                      (s2 dropped with include_noise=False)
    log p(Y) = -1/2 sum_o y_o^T C^-1 y_o - O sum_i log L_ii - O N/2 log(2 pi)

Every prediction solves from the stored data (``O(N^3)``), so everything is differentiable in
the raw hyperparameters. ``P`` models train on their own data ``[P, N, D]``; a ``mask [P, N]``
lets them have different numbers of points in one padded tensor.

>>> import torch
>>> gp = ExactGP(1, 1, lengthscale=1.0, noise=0.1, dtype=torch.float64)
>>> gp.set_train_data(torch.tensor([[0.0], [1.0]]), torch.tensor([[1.0], [1.0]]))
>>> mean, var = gp.predict(torch.tensor([[0.5]]))
>>> round(mean.item(), 6), round(var.item(), 6)
(1.034258, 0.18727)
>>> round(gp.log_marginal_likelihood().item(), 6)
-2.337945
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from .functional import exact_gp_predict, gp_log_marginal_likelihood
from .hyperparameters import GPHyperparameters

__all__ = ["ExactGP"]


class ExactGP(GPHyperparameters):
    """``P`` exact GPs (zero mean, RBF kernel without output scale, Gaussian noise).

    Args:
        input_dim: ``D``. output_dim: ``O``. batch_shape: ``(*P,)``.
        lengthscale, noise, ard, noise_floor: see
            :class:`~fuzzyrl.gp.hyperparameters.GPHyperparameters`.
    """

    def __init__(self, input_dim: int, output_dim: int = 1, *, batch_shape=(), lengthscale=1.0,
                 noise=0.1, ard: bool = False, noise_floor: float = 1e-6,
                 dtype: torch.dtype = torch.float32, device=None) -> None:
        if not isinstance(output_dim, int) or output_dim < 1:
            raise ValueError(f"output_dim must be an integer >= 1, got {output_dim!r}")
        super().__init__(input_dim, batch_shape=batch_shape, lengthscale=lengthscale,
                         noise=noise, ard=ard, noise_floor=noise_floor, dtype=dtype,
                         device=device)
        self.output_dim = output_dim
        z = dict(dtype=dtype, device=device)
        self.register_buffer("train_x", torch.zeros(*self.batch_shape, 0, input_dim, **z))
        self.register_buffer("train_y", torch.zeros(*self.batch_shape, 0, output_dim, **z))
        self.register_buffer("train_mask", None)

    def set_train_data(self, x: Tensor, y: Tensor, mask: Tensor | None = None) -> None:
        """Store training data: ``x [*P, N, D]``, ``y [*P, N, O]``, ``mask [*P, N]`` bool.

        Raises:
            ValueError: wrong shapes or non-finite values (the stored data is kept).
        """
        bs, d, o = tuple(self.batch_shape), self.input_dim, self.output_dim
        if x.dim() != len(bs) + 2 or tuple(x.shape[:-2]) != bs or x.shape[-1] != d:
            raise ValueError(f"x must have shape [*batch_shape={list(bs)}, N, input_dim={d}], "
                             f"got {list(x.shape)}")
        n = x.shape[-2]
        if tuple(y.shape) != (*bs, n, o):
            raise ValueError(f"y must have shape {[*bs, n, o]} ([*batch_shape, N, output_dim]), "
                             f"got {list(y.shape)}")
        if mask is not None and (tuple(mask.shape) != (*bs, n) or mask.dtype != torch.bool):
            raise ValueError(f"mask must be a bool tensor of shape {[*bs, n]}, "
                             f"got {mask.dtype} {list(mask.shape)}")
        if not (bool(torch.isfinite(x).all()) and bool(torch.isfinite(y).all())):
            raise ValueError("x and y must contain only finite values (no NaN or inf)")
        dt = self.raw_noise.dtype
        self.train_x = x.detach().to(dt)
        self.train_y = y.detach().to(dt)
        self.train_mask = None if mask is None else mask.detach()

    def _flat_data(self):
        p = self.batch_shape.numel()
        n = self.train_x.shape[-2]
        m = None if self.train_mask is None else self.train_mask.reshape(p, n)
        return self.train_x.reshape(p, n, -1), self.train_y.reshape(p, n, -1), m

    def predict(self, x: Tensor, *, include_noise: bool = True) -> tuple[Tensor, Tensor]:
        """Posterior mean and variance at ``x [*P, M, D]``: ``(mean [*P, M, O], var [*P, M])``;
        NaN (with zero gradient) for a query row holding a NaN or +-inf."""
        bs = tuple(self.batch_shape)
        if x.dim() != len(bs) + 2 or tuple(x.shape[:-2]) != bs or x.shape[-1] != self.input_dim:
            raise ValueError(f"x must have shape [*batch_shape={list(bs)}, M, "
                             f"input_dim={self.input_dim}], got {list(x.shape)}")
        xt, yt, m = self._flat_data()
        ls, s2 = self._flat()
        q = x.reshape(xt.shape[0], x.shape[-2], -1)
        # as SparseOnlineGP.predict: a non-finite query row gives NaN with zero gradient (no sync)
        finite = torch.isfinite(q).all(-1)
        q = torch.nan_to_num(q, nan=0.0, posinf=0.0, neginf=0.0)
        mean, var = exact_gp_predict(xt, yt, q, ls, s2, mask=m, include_noise=include_noise)
        mean, var = torch.where(finite.unsqueeze(-1), mean, math.nan), torch.where(finite, var, math.nan)
        return mean.reshape(*bs, *mean.shape[1:]), var.reshape(*bs, var.shape[-1])

    def forward(self, x: Tensor) -> Tensor:
        """Posterior mean ``[*P, M, O]`` at ``x [*P, M, D]``."""
        return self.predict(x)[0]

    def log_marginal_likelihood(self) -> Tensor:
        """``log p(Y | X)`` of the training data, ``[*P]``, summed over outputs."""
        xt, yt, m = self._flat_data()
        ls, s2 = self._flat()
        return gp_log_marginal_likelihood(xt, yt, ls, s2, m).reshape(tuple(self.batch_shape))

    def extra_repr(self) -> str:
        return (f"input_dim={self.input_dim}, output_dim={self.output_dim}, "
                f"batch_shape={tuple(self.batch_shape)}, n_train={self.train_x.shape[-2]}")
