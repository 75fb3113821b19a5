r"""P1's on-line fuzzy classifier system: blame, fitness and search direction, batched.

Every function works on ``P`` independent learners at once (leading dim), so a trainer can run
many robots learning side by side. ``R`` is the number of rules in the hierarchical controller
(52 for P1's HFLC), ``O`` the outputs (left, right wheel).

* :func:`rule_shares` -- each rule's share of the fused output (P1 eq 3-4, as a share of
  :math:`Y_t`), averaged over the two wheels.
* :func:`blame` -- the ``k`` most contributing learnable rules that fired (P1 step 4).
* :func:`first_fitness` (eq 6) and :func:`fitness` (eq 5).
* :func:`turn_direction` -- P1's sensor-narrowed search (step 7).
* :func:`situation_distance` -- P1 eq 10.

The long-term memory is in :mod:`.memory`.

Eq 3-4 in the paper's text is garbled (``(Y_t - c_r) / Y_t``); read with the surrounding prose
(rules that contributed more are blamed more, and eq 6 gives them *lower* fitness) the share
``c_r / Y_t`` is what is meant, so :func:`rule_shares` returns that and a flag gives the literal
``1 - c_r / Y_t`` form.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = [
    "rule_shares",
    "blame",
    "first_fitness",
    "fitness",
    "turn_direction",
    "situation_distance",
]

LEFT, RIGHT = 1, -1


def rule_shares(contribution: Tensor, output: Tensor, literal: bool = False) -> Tensor:
    """Share of the fused output owed to each rule, mean over outputs: ``[P, R]``.

    Args:
        contribution: ``[P, R, O]`` from :class:`~fuzzyrl.fuzzy.hierarchy.HierarchicalOutput`.
        output: ``[P, O]`` the fused output ``Y_t``.
        literal: return eq 3-4 as printed, ``(Y_t - c_r) / Y_t``.
    """
    safe = torch.where(output.abs() > 1e-12, output, torch.ones_like(output)).unsqueeze(-2)
    share = torch.where(output.abs().unsqueeze(-2) > 1e-12, contribution / safe, torch.zeros_like(contribution))
    if literal:
        share = 1.0 - share
    return share.mean(-1)


def blame(share: Tensor, fired: Tensor, learnable: Tensor, k: int = 2) -> Tensor:
    """The ``k`` fired, learnable rules with the largest share, most blamed first.

    Args:
        share: ``[P, R]``; fired: ``[P, R]`` bool; learnable: ``[R]`` bool.

    Returns:
        ``[P, k]`` long rule ids, ``-1`` where fewer than ``k`` rules qualify.
    """
    ok = fired & learnable
    score = torch.where(ok, share, torch.full_like(share, -math.inf))
    top = torch.topk(score, k, dim=-1)
    return torch.where(torch.isfinite(top.values), top.indices, torch.full_like(top.indices, -1))


def first_fitness(share: Tensor, constant: float = 1.0) -> Tensor:
    """Eq 6, first generation: ``S_rt = C - share`` (more contribution to the crash, less fitness)."""
    return constant - share


def fitness(share: Tensor, d_new: Tensor, d_old: Tensor, constant: float = 1.0) -> Tensor:
    """Eq 5: ``S_rt = C + (d_new - d_old) * share`` (``d`` in metres, ``[P]``; share ``[P, R]``)."""
    return constant + (d_new - d_old).unsqueeze(-1) * share


def turn_direction(sb: Tensor, fb: Tensor) -> Tensor:
    """P1's sensor-narrowed turn direction from the readings at SB, then FB: ``[P]`` in {+1 left, -1 right}.

    Args:
        sb, fb: ``[P, 4]`` readings (k1 = LFS, k2 = RFS, k3 = LSF, k5 = RSF) in metres.

    At SB: ``k1 > k2 and k3 > k5`` -> left; ``k2 > k1 and k5 > k3`` -> right; if ``k3 == k5``
    decide by ``k1`` vs ``k2``. If undecided, the same at FB; else left.
    """

    def decide(r: Tensor) -> Tensor:
        k1, k2, k3, k5 = r.unbind(-1)
        left = ((k1 > k2) & (k3 > k5)) | ((k3 == k5) & (k1 > k2))
        right = ((k2 > k1) & (k5 > k3)) | ((k3 == k5) & (k2 > k1))
        return torch.where(left, LEFT, torch.where(right, RIGHT, 0))

    at_sb, at_fb = decide(sb), decide(fb)
    return torch.where(at_sb != 0, at_sb, torch.where(at_fb != 0, at_fb, LEFT))


def situation_distance(width: float, length: float) -> float:
    """Eq 10: collision-free travel that ends a situation, ``W + pi W / 2 + L`` [m]."""
    return width + math.pi * width / 2 + length
