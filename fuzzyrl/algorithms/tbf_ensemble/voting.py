r"""P4's vote (eq 15), the U gate and the growing subset of voting learners, batched.

Pure functions over ``P`` ensembles (runs) of ``L`` learners each (``PL`` when the two are
flattened), ``A`` intervals per learner and ``E`` elementary segments; see :mod:`.ensemble` for
the learner that uses them and the choices P4 leaves open.

* :func:`random_partitions`, :func:`interval_of`, :func:`action_segments`,
  :func:`segment_intervals` -- each learner's random partition of the action range into ``A``
  intervals and the elementary segments cut by all of them;
* :func:`greedy_policy`, :func:`vote_counts`, :func:`select_segment` -- eq 15 with the gate;
* :func:`update_gate_`, :func:`mutate_` -- the U function and mutation where ``U > 0``;
* :class:`ActiveSubset` -- the learners that vote and learn.
"""

from __future__ import annotations

import torch
from torch import Tensor

from fuzzyrl.rng import KeyedRNG

__all__ = [
    "random_partitions",
    "interval_of",
    "action_segments",
    "segment_intervals",
    "greedy_policy",
    "vote_counts",
    "select_segment",
    "update_gate_",
    "mutate_",
    "ActiveSubset",
]


def random_partitions(u: Tensor, low: float, high: float) -> Tensor:
    """Random partitions of ``[low, high]`` into ``A`` intervals from ``A - 1`` uniform cuts.

    Args:
        u: ``[..., A - 1]`` uniform [0, 1) draws.
        low, high: the action range (e.g. rad/s).

    Returns:
        ``edges [..., A + 1]`` ascending, ``edges[..., 0] = low``, ``edges[..., -1] = high``;
        interval ``k`` is ``[edges[k], edges[k + 1])`` (the last one closed), P4 eq 8.
    """
    cuts = low + (high - low) * u.sort(dim=-1).values
    lo = torch.full_like(cuts[..., :1], low)
    hi = torch.full_like(cuts[..., :1], high)
    return torch.cat([lo, cuts, hi], dim=-1)


def interval_of(edges: Tensor, action: Tensor) -> Tensor:
    """Index of the interval containing ``action``: ``edges [..., A + 1]``, ``action [...]`` -> long ``[...]``.

    Actions outside ``[low, high]`` go to the first or last interval.
    """
    inner = edges[..., 1:-1].contiguous()
    return torch.searchsorted(inner, action.unsqueeze(-1).contiguous(), right=True).squeeze(-1)


def action_segments(edges: Tensor) -> tuple[Tensor, Tensor]:
    """The elementary segments cut by all learners' edges of a run.

    Args:
        edges: ``[P, L, A + 1]``.

    Returns:
        ``mids [P, E]`` and ``widths [P, E]`` (``E = L (A - 1) + 1``; zero-width segments
        where cuts coincide).
    """
    r, n, a1 = edges.shape
    lo, hi = edges[:, :1, 0], edges[:, :1, -1]
    cuts = edges[:, :, 1:-1].reshape(r, -1).sort(dim=-1).values
    pts = torch.cat([lo, cuts, hi], dim=-1)  # [P, E + 1]
    return 0.5 * (pts[:, 1:] + pts[:, :-1]), pts[:, 1:] - pts[:, :-1]


def segment_intervals(edges: Tensor, mids: Tensor) -> Tensor:
    """``[P, L, E]`` long: the interval of learner ``l`` containing segment ``s`` (its midpoint)."""
    n = edges.shape[1]
    inner = edges[..., 1:-1].contiguous()
    return torch.searchsorted(inner, mids.unsqueeze(1).expand(-1, n, -1).contiguous(), right=True)


# ------------------------------------------------------------------------------ policies and votes
def greedy_policy(q: Tensor) -> Tensor:
    """Eq 11: ``pi*(s) = argmax_k Q(s, A(k))`` for ``q [..., K, A] -> [..., K]`` (ties: lowest k)."""
    return q.argmax(dim=-1)


def vote_counts(choice: Tensor, seg_interval: Tensor, weight: Tensor) -> Tensor:
    r"""Eq 15's sum for every segment: :math:`\sum_l [s \in \pi^l(s^l)] \, w_l`.

    Args:
        choice: ``[P, L]`` long, each learner's proposed interval ``pi^l(s^l)`` (any value
            where ``weight`` is 0).
        seg_interval: ``[P, L, E]`` from :func:`segment_intervals`.
        weight: ``[P, L]``: ``1 - U^l(s^l)`` for voters, 0 for learners that do not vote.

    Returns:
        ``votes [P, E]``.
    """
    hit = seg_interval == choice.unsqueeze(-1)
    return (hit.to(weight.dtype) * weight.unsqueeze(-1)).sum(dim=1)


def select_segment(votes: Tensor, widths: Tensor, u: Tensor, secondary: Tensor | None = None,
                   tol: float = 1e-6) -> Tensor:
    """The most voted segment of each run; ties at random, with probability proportional to width.

    Args:
        votes: ``[P, E]``; widths: ``[P, E]`` (> 0 for a segment to be eligible); u: ``[P, E]``
            uniform [0, 1) draws (Gumbel tie-break).
        secondary: ``[P, E]`` or None: among segments tied on ``votes``, those with the most
            ``secondary`` votes win before the random draw (the ensemble passes the ungated
            counts, so when the gate discards every vote the learners' policies still decide).
        tol: votes within ``tol`` of the maximum count as tied.

    Returns:
        ``[P]`` long segment index.
    """
    ok = widths > 0
    ninf = torch.full_like(votes, -torch.inf)
    best = torch.where(ok, votes, ninf).amax(dim=1, keepdim=True)
    top = ok & (votes >= best - tol)
    if secondary is not None:
        best2 = torch.where(top, secondary, ninf).amax(dim=1, keepdim=True)
        top &= secondary >= best2 - tol
    gumbel = -torch.log(-torch.log(u.clamp(1e-7, 1 - 1e-7)))
    key = torch.where(top, torch.log(widths.clamp_min(1e-30)) + gumbel, ninf)
    return key.argmax(dim=1)


# ------------------------------------------------------------------------------ gate and mutation
@torch.no_grad()
def update_gate_(
    gate: Tensor,
    states: Tensor,
    voted: Tensor,
    length: Tensor,
    failed: Tensor,
    *,
    near: int,
    far: int,
    up: float,
    down: float,
    mask: Tensor | None = None,
) -> Tensor:
    """P4's U update at the end of an episode, in place.

    A learner "voted for the executed action" at a record when its policy's interval contained
    it (``voted``; gated learners included, their proposal is still compared). With ``d`` the
    records from a record to the episode's newest (0 for the newest):

    * ``d >= far`` (far from any failure, in failed and timed-out episodes): ``U -= down``;
    * ``d < near`` in a failed episode (just before the failure): ``U += up``;
    * otherwise, and where the learner did not vote for the executed action: unchanged.

    Decreases are applied before increases; ``U`` is clipped to [0, 1] after each.

    Args:
        gate: ``[PL, K]`` ``U`` values.
        states: ``[PL, H]`` long (< 0: learner inactive at that record); voted: ``[PL, H]`` bool.
        length: ``[PL]`` records; failed: ``[PL]`` bool.
        near, far: record counts (``near <= far``); up, down: steps in [0, 1].
        mask: ``[PL]`` bool, learners whose episode ends now.

    Returns:
        ``gate``.
    """
    p, h = states.shape
    d = length.unsqueeze(1) - 1 - torch.arange(h, device=states.device)  # [PL, H]
    ok = voted & (states >= 0) & (d >= 0)
    if mask is not None:
        ok &= mask.unsqueeze(1)
    idx = states.clamp_min(0)
    dec = torch.zeros_like(gate).scatter_add_(1, idx, (ok & (d >= far)).to(gate.dtype))
    inc = torch.zeros_like(gate).scatter_add_(1, idx, (ok & (d < near) & failed.unsqueeze(1)).to(gate.dtype))
    gate.sub_(down * dec).clamp_(0.0, 1.0)
    gate.add_(up * inc).clamp_(0.0, 1.0)
    return gate


@torch.no_grad()
def mutate_(policy: Tensor, q: Tensor, gate: Tensor, mask: Tensor | None = None) -> Tensor:
    """After a mistake: ``pi(s) <- pi*(s)`` wherever ``U(s) > 0`` (P4 sec. II-C), in place.

    Args:
        policy: ``[PL, K]`` long; q: ``[PL, K, A]``; gate: ``[PL, K]``.
        mask: ``[PL]`` bool, learners that mutate now (default all).

    Returns:
        ``[PL]`` long: entries whose interval changed.
    """
    where = gate > 0
    if mask is not None:
        where &= mask.unsqueeze(1)
    new = torch.where(where, greedy_policy(q), policy)
    changed = (new != policy).sum(dim=1)
    policy.copy_(new)
    return changed


class ActiveSubset:
    """The learners that vote and learn: a random join order per run and a size per run.

    ``rank [P, L]`` is each learner's place in its run's join order (a keyed random
    permutation); learners with ``rank < size`` are active. :meth:`grow` adds the next ones.
    """

    def __init__(self, rank: Tensor, size: Tensor):
        self.rank, self.size = rank, size

    @classmethod
    def random(cls, rng: KeyedRNG, num_learners: int, initial: int) -> ActiveSubset:
        u = rng.uniform((num_learners,))  # [P, L]
        rank = u.argsort(dim=1, stable=True).argsort(dim=1, stable=True)
        size = torch.full((u.shape[0],), min(initial, num_learners), dtype=torch.long, device=u.device)
        return cls(rank, size)

    @property
    def mask(self) -> Tensor:
        """``[P, L]`` bool: active learners."""
        return self.rank < self.size.unsqueeze(1)

    def grow(self, where: Tensor, k: int) -> None:
        """Add ``k`` learners (the next in the join order, capped at ``L``) to the runs in ``where [P]``."""
        n = self.rank.shape[1]
        self.size.copy_(torch.where(where, (self.size + k).clamp_max(n), self.size))
