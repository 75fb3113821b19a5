r"""Fit GP hyperparameters by maximising the log marginal likelihood (optional: P3 fixes them).

Adam on the raw parameters (``raw_lengthscale``, ``raw_noise``), each model its own objective::

    loss = -sum_p log p(Y_p | X_p; l_p, s2_p) / N_total

The sum over models keeps them independent (each model's gradient is its own). A
:class:`~fuzzyrl.gp.sogp.SparseOnlineGP` is fitted on its stored basis points and refreshed after
(its ``C^-1`` depends on the hyperparameters).

>>> import torch
>>> from fuzzyrl.gp import ExactGP
>>> gp = ExactGP(1, 1, lengthscale=3.0, noise=0.5, dtype=torch.float64)
>>> x = torch.linspace(0, 6, 40).unsqueeze(-1).double()
>>> gp.set_train_data(x, torch.sin(2 * x))
>>> before = gp.log_marginal_likelihood().item()
>>> losses = fit_hyperparameters(gp, steps=60, lr=0.1)
>>> gp.log_marginal_likelihood().item() > before, gp.lengthscale.item() < 3.0
(True, True)
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

__all__ = ["fit_hyperparameters"]


def fit_hyperparameters(model: nn.Module, *, steps: int = 100, lr: float = 0.05) -> Tensor:
    """Maximise ``model.log_marginal_likelihood()`` over its raw hyperparameters with Adam.

    Args:
        model: an :class:`~fuzzyrl.gp.exact.ExactGP` or :class:`~fuzzyrl.gp.sogp.SparseOnlineGP`.
        steps: optimiser steps (>= 1). lr: Adam learning rate (> 0).

    Returns:
        ``[steps]`` loss per step (negative total log marginal likelihood).
    """
    if not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
    if not lr > 0:
        raise ValueError(f"lr must be > 0, got {lr!r}")
    params = [model.raw_lengthscale, model.raw_noise]
    opt = torch.optim.Adam(params, lr=lr)
    losses = []
    for _ in range(steps):
        opt.zero_grad()
        loss = -model.log_marginal_likelihood().sum()
        loss.backward()
        opt.step()
        losses.append(loss.detach())
    if hasattr(model, "refresh"):
        model.refresh()
    return torch.stack(losses)
