"""The gradient-tuned ablation: the AB controller's input sets tuned by back-propagation through a
differentiable torch kinematic step instead of by the GA.

The walking command is blended continuously between the step-table rows of the two singletons
next to the crisp output ``o`` on :data:`~.flc.COMMAND_AXIS` (``o`` between ``c_k`` and
``c_{k+1}``: ``step = (1 - l) table[k] + l table[k+1]``, ``l = (o - c_k) / (c_{k+1} - c_k)``), so
the pose is piecewise-linear in ``o`` and ``o`` is differentiable in the membership parameters
(Mamdani min and the centre of area). The model is the simulator's noise-free kinematics (robot
frame steps, one step of command delay) with the ball fixed and true bearings as inputs (no
camera, no ball push); its payoff is eq 3 with the trial's end smoothed: each step is weighted by
``alive_t``, which falls by ``sigmoid((d - reach) / tau)`` per step once the ball is within reach.

The step table comes in as a tensor (the trainer reads it from the simulator's config); nothing
here imports the simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from fuzzyrl.config import check_range

from .flc import CANDIDATES, COMMAND_AXIS, grid_infer
from .learner import PayoffWeights, final_payoff, final_terms

__all__ = ["GradientParams", "blend_step", "rollout", "start_poses"]


@dataclass
class GradientParams:
    """Back-propagation tuning of the input sets (the ablation of P0's GA)."""

    enabled: bool = False
    """run the ablation after the GA (same structured FLCs, same starts)"""
    iterations: int = 150
    """Adam steps (each a differentiable rollout of every start)"""
    lr: float = 0.02
    """Adam learning rate on the raw (increments) parameters"""
    tau: float = 0.02
    """softness of the trial's end [m]"""

    def __post_init__(self):
        check_range("gradient.iterations", self.iterations, 0, 10**6)
        check_range("gradient.lr", self.lr, 0.0, 10.0, low_open=True)
        check_range("gradient.tau", self.tau, 0.0, 1.0, low_open=True)


def _wrap(a: Tensor) -> Tensor:
    return torch.atan2(torch.sin(a), torch.cos(a))  # smooth away from +-pi


def blend_step(o: Tensor, table: Tensor) -> Tensor:
    """``[...]`` crisp outputs -> ``[..., 3]`` (dx, dy, dtheta) blended between the step-table
    rows ``table [A, 3]`` (rows in :data:`~.flc.CANDIDATES` order) of the neighbouring singletons."""
    pos = torch.tensor([COMMAND_AXIS[c] for c in CANDIDATES], dtype=o.dtype, device=o.device)
    order = torch.argsort(pos)
    p, rows = pos[order], table.to(o.dtype)[order]  # ascending axis
    oc = o.clamp(p[0], p[-1])
    k = (torch.searchsorted(p, oc.detach().contiguous(), right=True) - 1).clamp(0, p.numel() - 2)
    lo, hi = p[k], p[k + 1]
    lam = ((oc - lo) / (hi - lo)).unsqueeze(-1)
    return (1 - lam) * rows[k] + lam * rows[k + 1]


def rollout(flc, pose: Tensor, ball: Tensor, goal: Tensor, table: Tensor, steps: int,
            w: PayoffWeights, tau: float) -> tuple[Tensor, Tensor]:
    """Differentiable approach trials of ``P`` controllers.

    Args:
        flc: the AB controller (``batch_shape = (P,)``); pose: ``[P, B, 3]`` start (x, y, theta);
        ball, goal: ``[2]`` positions [m]; table: ``[A, 3]`` step table of the candidates.

    Returns:
        payoff ``[P, B]`` (eq 3, smoothed end) and the final terms ``[P, B, 3]``.
    """
    x, y, h = pose.unbind(-1)
    pending = torch.zeros(*pose.shape[:-1], 3, dtype=pose.dtype, device=pose.device)
    alive = torch.ones_like(x)

    def geometry(x, y, h):
        rb = ball - torch.stack([x, y], -1)
        d = rb.norm(dim=-1)
        tb = _wrap(torch.atan2(rb[..., 1], rb[..., 0]) - h)
        rg = goal - torch.stack([x, y], -1)
        tg = _wrap(torch.atan2(rg[..., 1], rg[..., 0]) - h)
        return d, tb, tg

    d, tb, tg = geometry(x, y, h)
    payoff = torch.zeros_like(x)
    for _ in range(steps):
        o, _ = grid_infer(flc, torch.stack([tb, d, tg], -1))
        step = pending  # one step of command delay
        pending = blend_step(o, table)
        c, s = torch.cos(h), torch.sin(h)
        a = alive.unsqueeze(-1)
        dx, dy, dh = (step * a).unbind(-1)
        x, y, h = x + c * dx - s * dy, y + s * dx + c * dy, h + dh
        d_new, tb, tg = geometry(x, y, h)
        payoff = payoff + alive * (w.w1 * (d - d_new) - w.w2)
        alive = alive * torch.sigmoid((d_new - w.reach_distance) / tau)
        d = d_new
    terms = final_terms(d, tb, tg, w)
    return payoff + final_payoff(terms, w), terms


def start_poses(cells: Tensor, cell: Tensor, ball: Tensor) -> Tensor:
    """``[..., 3]`` start poses of start cells ``cells [C, 3]`` (rho, phi, psi) indexed by
    ``cell [...]``, around ``ball [2]`` (as the trainer places them, without jitter)."""
    rho, phi, psi = cells[cell].unbind(-1)
    x = ball[0] + rho * torch.cos(phi)
    y = ball[1] + rho * torch.sin(phi)
    return torch.stack([x, y, _wrap(phi + math.pi + psi)], -1)
