"""Genetic-algorithm operators on tensors, batched over independent populations ``P``.

Pure functions: randomness comes in as tensors of uniform numbers (e.g. from
:class:`fuzzyrl.rng.KeyedRNG`), so a trainer decides where its random numbers come from and a
population member's evolution does not depend on how many others run beside it.

* binary coding of set indices: :func:`encode_bits` / :func:`decode_bits` (P1: 2 bits per wheel,
  VL = 00, L = 01, M = 10, H = 11, so a rule's chromosome is 4 bits);
* :func:`roulette` -- fitness-proportional selection;
* :func:`one_point_crossover`, :func:`bit_flip_mutation`;
* :func:`adaptive_mutation_rate` -- P1 eq 9.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = [
    "encode_bits",
    "decode_bits",
    "roulette",
    "one_point_crossover",
    "bit_flip_mutation",
    "adaptive_mutation_rate",
]


def encode_bits(values: Tensor, bits: int) -> Tensor:
    """Integers ``[..., G]`` in ``[0, 2^bits)`` -> bool ``[..., G * bits]``, most significant bit first."""
    shifts = torch.arange(bits - 1, -1, -1, device=values.device)
    return ((values.unsqueeze(-1) >> shifts) & 1).bool().flatten(-2)


def decode_bits(code: Tensor, bits: int) -> Tensor:
    """Inverse of :func:`encode_bits`: bool ``[..., G * bits]`` -> long ``[..., G]``."""
    weights = 2 ** torch.arange(bits - 1, -1, -1, device=code.device)
    return (code.unflatten(-1, (-1, bits)).long() * weights).sum(-1)


def roulette(fitness: Tensor, valid: Tensor, u: Tensor) -> Tensor:
    """Fitness-proportional selection of ``k`` individuals per population.

    Args:
        fitness: ``[P, n]`` (values <= 0 count as a tiny positive weight, so everyone valid can
            be drawn).
        valid: ``[P, n]`` bool, which individuals exist (at least one per row where used).
        u: ``[P, k]`` uniform [0, 1) numbers, one per draw.

    Returns:
        ``[P, k]`` long indices into ``n`` (a row with no valid individual returns 0s).
    """
    w = torch.where(valid, fitness.clamp_min(1e-6), torch.zeros_like(fitness))
    cum = torch.cumsum(w, dim=-1)
    total = cum[..., -1:]
    target = u * total
    idx = torch.searchsorted(cum.contiguous(), target.contiguous(), right=True)
    return idx.clamp_max(fitness.shape[-1] - 1)


def one_point_crossover(a: Tensor, b: Tensor, do: Tensor, point: Tensor) -> tuple[Tensor, Tensor]:
    """Swap the tails of bit strings ``a`` and ``b`` after ``point`` where ``do``.

    Args:
        a, b: ``[..., L]`` bool parents; do: ``[...]`` bool; point: ``[...]`` long in ``[1, L-1]``.

    Returns:
        two children ``[..., L]``.
    """
    pos = torch.arange(a.shape[-1], device=a.device)
    tail = (pos >= point.unsqueeze(-1)) & do.unsqueeze(-1)
    return torch.where(tail, b, a), torch.where(tail, a, b)


def bit_flip_mutation(code: Tensor, rate: Tensor | float, u: Tensor) -> Tensor:
    """Flip each bit with probability ``rate`` (broadcast to ``code``'s leading dims).

    Args:
        code: ``[..., L]`` bool; rate: scalar or ``[...]``; u: ``[..., L]`` uniform [0, 1).
    """
    rate = torch.as_tensor(rate, dtype=u.dtype, device=u.device)
    if rate.dim() > 0:
        rate = rate.unsqueeze(-1)
    return code ^ (u < rate)


def adaptive_mutation_rate(d_new: Tensor, d_old: Tensor, robot_length: float | Tensor, base: float = 0.5) -> Tensor:
    """P1 eq 9: ``pm = base - base (d_new - d_old) / length`` if ``d_new > d_old``, else ``base``.

    A distance improvement of one robot length (or more) brings the rate to 0; no improvement
    puts it back at ``base``. Distances in metres; returns ``[...]`` in ``[0, base]``.
    """
    gain = d_new - d_old
    pm = base - base * gain / torch.as_tensor(robot_length, dtype=gain.dtype, device=gain.device)
    return torch.where(gain > 0, pm.clamp(0.0, base), torch.full_like(gain, base))
