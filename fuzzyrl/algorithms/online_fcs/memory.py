"""P1's long-term memory (step 5): chunks of (rule -> consequent) for ``P`` learners at once.

Each learner keeps up to ``C`` chunks in preallocated tensors, with frequency, difficulty and
age counters; when full, the chunk of lowest importance = frequency x difficulty is evicted,
ties by least-recently-used (the age counter is reset on access).
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["LongTermMemory"]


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

    _COUNTERS = ("rules", "consequents", "frequency", "difficulty", "age", "stamp")
    """per-slot tensors ``[P, C, ...]``; slots past :attr:`span` hold their initial values"""
    _EMPTY = {"rules": -1, "consequents": 0, "frequency": 0, "difficulty": 0, "age": 0, "stamp": -1}
    """the value of each per-slot tensor in a slot that never held a chunk"""

    def state_dict(self) -> dict:
        """The memory with the per-slot tensors cut to the used prefix ``[:, :span]``.

        Slots past the span were never written (stores fill the lowest free slot), so they are
        not saved: a checkpoint grows with the chunks stored, not with ``capacity`` (2 000 slots
        of 45 rules x 2 outputs are ~1.4 MB of int64 per learner when saved whole).
        """
        n = self.span
        out = {k: getattr(self, k)[:, :n].clone() for k in self._COUNTERS}
        out.update(count=self.count.clone(), _clock=self._clock.clone(), capacity=self.capacity)
        return out

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`'s output (or an older full-capacity one), padding the
        per-slot tensors back to ``capacity`` with the values of never-used slots."""
        capacity = int(state.get("capacity", self.capacity))
        if capacity != self.capacity:
            raise ValueError(f"ltm capacity: checkpoint has {capacity} slots, this learner {self.capacity}")
        for k in self._COUNTERS:
            saved = state[k]
            full = getattr(self, k)
            if saved.shape[2:] != full.shape[2:] or saved.shape[0] != full.shape[0] or saved.shape[1] > self.capacity:
                raise ValueError(f"ltm {k}: checkpoint shape {tuple(saved.shape)} does not fit {tuple(full.shape)}")
            value = torch.full_like(full, self._EMPTY[k])
            value[:, : saved.shape[1]] = saved.to(full.device)
            setattr(self, k, value)
        self.count = state["count"].clone()
        self._clock = state["_clock"].clone()
