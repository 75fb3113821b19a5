r"""P1's on-line fuzzy classifier system: its mechanisms as batched tensor functions.

Every function works on ``P`` independent learners at once (leading dim), so a trainer can run
many robots learning side by side. ``R`` is the number of rules in the hierarchical controller
(52 for P1's HFLC), ``O`` the outputs (left, right wheel).

* :func:`rule_shares` -- each rule's share of the fused output (P1 eq 3-4, as a share of
  :math:`Y_t`), averaged over the two wheels.
* :func:`blame` -- the ``k`` most contributing learnable rules that fired (P1 step 4).
* :func:`first_fitness` (eq 6) and :func:`fitness` (eq 5).
* :func:`turn_direction` -- P1's sensor-narrowed search (step 7).
* :func:`situation_distance` -- P1 eq 10.
* :class:`LongTermMemory` -- chunks of (rule -> consequent) with frequency, difficulty and age
  counters, eviction by importance = frequency x difficulty with least-recently-used ties.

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
    "LongTermMemory",
]

LEFT, RIGHT = 1, -1


def rule_shares(contribution: Tensor, output: Tensor, literal: bool = False) -> Tensor:
    """Share of the fused output owed to each rule, mean over outputs: ``[P, R]``.

    Args:
        contribution: ``[P, R, O]`` from :class:`~fuzzyrl.hierarchy.HierarchicalOutput`.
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


class LongTermMemory:
    """P learners' long-term memories of rule chunks, in preallocated capacity.

    A chunk is up to ``S`` (rule id, consequent) pairs. Tensors: ``rules [P, C, S]`` (-1 pads),
    ``consequents [P, C, S, O]``, counters ``frequency``, ``difficulty``, ``age`` and ``stamp``
    (store order, for most-recent-first queues) ``[P, C]``, ``count [P]``.
    """

    def __init__(self, members: int, capacity: int = 2000, slots: int = 8, outputs: int = 2, device=None):
        self.capacity, self.slots = capacity, slots
        z = dict(device=device, dtype=torch.long)
        self.rules = torch.full((members, capacity, slots), -1, **z)
        self.consequents = torch.zeros(members, capacity, slots, outputs, **z)
        self.frequency = torch.zeros(members, capacity, **z)
        self.difficulty = torch.zeros(members, capacity, **z)
        self.age = torch.zeros(members, capacity, **z)
        self.stamp = torch.full((members, capacity), -1, **z)
        self.count = torch.zeros(members, **z)
        self._clock = torch.zeros(members, **z)

    @property
    def used(self) -> Tensor:
        """``[P, C]`` bool: slots holding a chunk."""
        return self.stamp >= 0

    def store(self, mask: Tensor, rules: Tensor, consequents: Tensor, difficulty: Tensor) -> Tensor:
        """Store one chunk for each masked learner; evict when full. Returns the slot ``[P]``.

        Args:
            mask: ``[P]`` bool; rules: ``[P, S]`` (-1 pads); consequents: ``[P, S, O]``;
            difficulty: ``[P]`` iterations it took to learn.

        Eviction: the lowest importance ``frequency x difficulty``; ties go to the oldest
        ``age`` (least recently used), then to the lowest slot.
        """
        p = torch.arange(self.count.shape[0], device=self.count.device)
        free = ~self.used
        first_free = torch.argmax(free.long(), dim=-1)
        importance = torch.where(self.used, self.frequency * self.difficulty, torch.iinfo(torch.long).max)
        least = self.used & (importance == importance.min(-1, keepdim=True).values)
        lru = torch.argmax(torch.where(least, self.age, -1), dim=-1)  # oldest; lowest slot on ties
        slot = torch.where(free.any(-1), first_free, lru)
        m = mask.bool()
        idx = (p[m], slot[m])
        self.rules[idx] = rules[m]
        self.consequents[idx] = consequents[m]
        self.frequency[idx] = 0
        self.difficulty[idx] = difficulty[m].long()
        self.age[idx] = 0
        self.stamp[idx] = self._clock[m]
        self._clock += m.long()
        self.count = self.used.sum(-1)
        return slot

    @property
    def span(self) -> int:
        """Slots in use form a prefix (stores fill the lowest free slot; evictions reuse one):
        work on ``[:, :span]`` only."""
        return int(self.count.max()) if self.count.numel() else 0

    def matching(self, blamed: Tensor, current: Tensor | None = None) -> Tensor:
        """``[P, C]`` bool: chunks containing at least one of the ``blamed [P, B]`` rule ids.

        With ``current [P, R, O]`` (the rule base that just failed), only chunks that would
        change it: a chunk whose overlapping consequents are already in place cannot help.
        """
        n = self.span
        out = torch.zeros_like(self.used)
        if n == 0:
            return out
        rules = self.rules[:, :n]
        hit = ((rules.unsqueeze(-1) == blamed[:, None, None, :]) & (blamed[:, None, None, :] >= 0)).any(-1)
        if current is not None:
            rows = torch.arange(current.shape[0], device=current.device).view(-1, 1, 1)
            now = current[rows, rules.clamp_min(0)]  # [P, n, S, O]
            hit &= (now != self.consequents[:, :n]).any(-1)
        out[:, :n] = hit.any(-1) & self.used[:, :n]
        return out

    def queue(self, candidates: Tensor) -> Tensor:
        """Candidate slots ``[P, C]`` ordered most recent first, ``-1`` after the last: ``[P, C]``."""
        out = torch.full_like(self.stamp, -1)
        n = self.span
        if n == 0:
            return out
        key = torch.where(candidates[:, :n], self.stamp[:, :n], -1)
        order = torch.argsort(key, dim=-1, descending=True, stable=True)
        valid = torch.gather(candidates[:, :n], -1, order)
        out[:, :n] = torch.where(valid, order, -1)
        return out

    def apply(self, consequents: Tensor, slot: Tensor, blamed: Tensor, mask: Tensor) -> Tensor:
        """Write the chunk ``slot [P]``'s consequents for the rules it shares with ``blamed``.

        Args:
            consequents: ``[P, R, O]`` long, the learners' current consequents (not modified).
            slot: ``[P]`` chunk index per learner (ignored where ``~mask``).
            blamed: ``[P, B]`` rule ids to be replaced (-1 pads).
            mask: ``[P]`` bool.

        Returns:
            new ``[P, R, O]`` consequents.
        """
        p = torch.arange(consequents.shape[0], device=consequents.device)
        safe = slot.clamp_min(0)
        rules = self.rules[p, safe]  # [P, S]
        cons = self.consequents[p, safe]  # [P, S, O]
        overlap = (rules.unsqueeze(-1) == blamed.unsqueeze(-2)).any(-1) & (rules >= 0) & mask.unsqueeze(-1)
        out = consequents.clone()
        pi, si = torch.nonzero(overlap, as_tuple=True)
        out[pi, rules[pi, si]] = cons[pi, si]
        return out

    def touch(self, slot: Tensor, mask: Tensor) -> None:
        """A masked learner retrieved chunk ``slot``: frequency + 1, age reset."""
        m = mask.bool()
        p = torch.arange(self.count.shape[0], device=self.count.device)[m]
        self.frequency[p, slot[m]] += 1
        self.age[p, slot[m]] = 0

    def tick(self, mask: Tensor | None = None) -> None:
        """Age every stored chunk by one (per situation learned, for the masked learners)."""
        inc = self.used.long() if mask is None else self.used.long() * mask.long().unsqueeze(-1)
        self.age += inc

    def state_dict(self) -> dict:
        return {k: getattr(self, k).clone() for k in
                ("rules", "consequents", "frequency", "difficulty", "age", "stamp", "count", "_clock")}

    def load_state_dict(self, state: dict) -> None:
        for k, v in state.items():
            setattr(self, k, v.clone())
