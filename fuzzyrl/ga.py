"""Genetic-algorithm operators on tensors, batched over independent populations.

Pure functions: randomness comes in as tensors of uniform numbers (e.g. from
:class:`fuzzyrl.rng.KeyedRNG`), so a trainer decides where its random numbers come from and a
population member's evolution does not depend on how many others run beside it.

Binary operators (P1; ``P`` learners side by side, each with its own rule population):

* binary coding of set indices: :func:`encode_bits` / :func:`decode_bits` (P1: 2 bits per wheel,
  VL = 00, L = 01, M = 10, H = 11, so a rule's chromosome is 4 bits);
* :func:`roulette` -- fitness-proportional selection;
* :func:`one_point_crossover`, :func:`bit_flip_mutation`;
* :func:`adaptive_mutation_rate` -- P1 eq 9.

Real-valued operators (P0; shapes ``[G, N, L]``: ``G`` independent GA runs side by side, ``N``
individuals each, ``L`` real genes; fitness ``[G, N]``, higher is better, ``-inf`` = invalid):

* :func:`select_tournament`, :func:`select_roulette` -- parent indices ``[G, K]`` into ``N``;
  neither ever picks an invalid individual while its population holds a valid one;
* :func:`crossover_blx` (BLX-alpha, one blend factor per gene, as DEAP's ``cxBlend``) and
  :func:`crossover_arithmetic` (one factor per pair), each applied to a pair with probability pc;
* :func:`mutate_gaussian` -- each gene with probability pm gets ``+ sigma * z``, ``z ~ N(0, 1)``;
  one uniform per gene carries both the decision and ``z`` (see the function);
* :func:`elitism` -- the best ``e`` parents, copied exactly, then the children;
* :func:`init_around` -- the first generation, uniform in ``center +- spread``;
* P0's FLC genes as quadruples ``[..., Q, 4]`` (``L = 4 Q``): :func:`valid_quadruples`,
  :func:`mask_invalid_fitness`, and the parametrisation that cannot give an invalid set,
  :func:`quadruples_from_increments` / :func:`increments_from_quadruples` / :func:`increments_low`;
* :class:`RealGAConfig`, :class:`RealGAState`, :func:`ga_offspring` (selection -> crossover ->
  mutation -> elitism for all ``G`` populations in one call) and :func:`ga_generation` (the
  same, then the caller's ``evaluate``), EvoTorch-style: explicit state in, new state out.

Random numbers for the real-valued GA come from ``rng.uniform(shape) -> [G, *shape]``; with a
:class:`~fuzzyrl.rng.KeyedRNG` keyed by population id, population ``g`` evolves the same alone
or among 1 000 others.

>>> from fuzzyrl.rng import KeyedRNG
>>> def sphere(x):                                     # [G, N, L] -> fitness [G, N]
...     return -(x * x).sum(-1)
>>> rng = KeyedRNG(seed=0, members=torch.arange(4))    # G = 4 GA runs
>>> genes = init_around(torch.zeros(10), 2.0, rng.uniform((20, 10)))   # [4, 20, 10]
>>> state = RealGAState(genes, sphere(genes), 0)
>>> cfg = RealGAConfig(pc=0.2, pm=0.2, sigma=0.1, elite=1)
>>> for _ in range(30):
...     state = ga_generation(state, sphere, rng, cfg)
>>> state.genes.shape, state.generation
(torch.Size([4, 20, 10]), 30)
>>> bool((state.fitness.max(-1).values > sphere(genes).max(-1).values).all())
True
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import torch
from torch import Tensor

__all__ = [
    "encode_bits",
    "decode_bits",
    "roulette",
    "one_point_crossover",
    "bit_flip_mutation",
    "adaptive_mutation_rate",
    "select_tournament",
    "select_roulette",
    "crossover_blx",
    "crossover_arithmetic",
    "mutate_gaussian",
    "elitism",
    "init_around",
    "valid_quadruples",
    "mask_invalid_fitness",
    "quadruples_from_increments",
    "increments_from_quadruples",
    "increments_low",
    "RealGAConfig",
    "RealGAState",
    "ga_offspring",
    "ga_generation",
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


# --------------------------------------------------------------------------------------------
# Real-valued operators (P0): genes [G, N, L], fitness [G, N], higher is better, -inf = invalid.
# --------------------------------------------------------------------------------------------

_SQRT2 = math.sqrt(2.0)
_ONE_ROW = "rng.uniform must give one row per population"
_EPS_V = 1e-6  # mutation: |2 u / pm - 1| <= 1 - 1e-6, so |z| <= sqrt(2) erfinv(1 - 1e-6) = 4.89


def _check_prob(name: str, value: float) -> None:
    if not 0.0 <= float(value) <= 1.0:
        raise ValueError(f"{name}: must be a probability in [0, 1], got {value}")


def _check_shape(name: str, t: Tensor, shape: tuple[int, ...], what: str) -> None:
    if tuple(t.shape) != tuple(shape):
        raise ValueError(f"{name}: shape {tuple(t.shape)} must be {tuple(shape)} ({what})")


def _valid_rows(fitness: Tensor) -> tuple[Tensor, Tensor]:
    """``valid [G, N]`` (finite-or-+inf fitness; NaN and -inf are invalid), where a population
    with no valid individual counts all of them as valid so it can still reproduce; and
    ``fitness`` with the invalid entries set to -inf (NaN would break a sort)."""
    valid = fitness > -math.inf  # False for -inf and NaN
    clean = torch.where(valid, fitness, torch.full_like(fitness, -math.inf))
    valid = valid | ~valid.any(-1, keepdim=True)
    return valid, clean


def _rank_order(fitness: Tensor) -> Tensor:
    """``[G, N]`` indices, best first, invalid last, ties kept in index order."""
    _, clean = _valid_rows(fitness)
    return torch.sort(clean, dim=-1, descending=True, stable=True).indices


def select_tournament(fitness: Tensor, u: Tensor) -> Tensor:
    """Tournament selection: ``K`` tournaments of ``k`` contestants per population.

    The contestants of a tournament are drawn uniformly, with replacement, among the valid
    individuals of their population (fitness > -inf; all of them if none is valid), and the
    fittest wins (ties: the lower index). Drawing the contestants' *ranks* gives this in one
    sort: rank ``r_j = floor(u_j n_valid)``, winner = the individual of rank ``min_j r_j``.

    Args:
        fitness: ``[G, N]``, higher is better.
        u: ``[G, K, k]`` uniform [0, 1), one per contestant (k >= 1).

    Returns:
        ``[G, K]`` long indices into ``N``.
    """
    if fitness.dim() != 2 or u.dim() != 3 or u.shape[0] != fitness.shape[0]:
        raise ValueError(
            f"u: shape {tuple(u.shape)} must be [G, K, k] with G = {fitness.shape[0]} "
            f"(fitness is [G, N] = {tuple(fitness.shape)})"
        )
    valid, clean = _valid_rows(fitness)
    order = torch.sort(clean, dim=-1, descending=True, stable=True).indices  # [G, N]
    n = valid.sum(-1, keepdim=True)  # [G, 1] valid count (N where none is valid)
    ranks = (u * n.unsqueeze(-1).to(u.dtype)).long()  # [G, K, k] in [0, n)
    best = torch.minimum(ranks.amin(-1), n - 1)  # [G, K]; u < 1, the min guards rounding
    return order.gather(-1, best)


def select_roulette(fitness: Tensor, u: Tensor, *, window: bool = True) -> Tensor:
    """Fitness-proportional selection for real-valued fitness, via :func:`roulette`.

    P0's fitness is a reward sum and can be negative, so by default the weights are *windowed*:
    ``w = f - min(valid f)`` (the worst valid individual keeps :func:`roulette`'s tiny weight
    1e-6, every better one its distance above it). ``window=False`` uses ``f`` as it is
    (values <= 0 count as 1e-6, as in P1). Invalid individuals (-inf, NaN) have weight 0 while
    a valid one exists; a population with none valid draws uniformly.

    Args:
        fitness: ``[G, N]``; u: ``[G, K]`` uniform [0, 1), one per draw.

    Returns:
        ``[G, K]`` long indices into ``N``.
    """
    if fitness.dim() != 2 or u.dim() != 2 or u.shape[0] != fitness.shape[0]:
        raise ValueError(
            f"u: shape {tuple(u.shape)} must be [G, K] with G = {fitness.shape[0]} "
            f"(fitness is [G, N] = {tuple(fitness.shape)})"
        )
    valid, clean = _valid_rows(fitness)
    finite = torch.where(valid & (clean > -math.inf), clean, torch.zeros_like(clean))
    if window:
        worst = torch.where(valid, finite, torch.full_like(finite, math.inf)).amin(-1, keepdim=True)
        finite = finite - worst
    return roulette(finite, valid, u)


def crossover_blx(
    a: Tensor, b: Tensor, do: Tensor, u: Tensor, alpha: float = 0.5
) -> tuple[Tensor, Tensor]:
    """BLX-alpha crossover of pairs ``(a, b)`` where ``do``; elsewhere the parents are copied.

    Per gene ``gamma = (1 + 2 alpha) u - alpha`` (uniform in [-alpha, 1 + alpha]) and
    ``c1 = a + gamma (b - a)``, ``c2 = b - gamma (b - a)`` -- DEAP's ``cxBlend``: each child is
    uniform on the parents' interval widened by ``alpha`` times its length on each side, and
    the two children are mirror images (``c1 + c2 = a + b``).

    Args:
        a, b: ``[..., L]`` parents; do: ``[...]`` bool (uniform < pc);
        u: ``[..., L]`` uniform [0, 1); alpha: >= 0.

    Returns:
        children ``c1, c2``, each ``[..., L]``.
    """
    gamma = ((1.0 + 2.0 * alpha) * u - alpha) * do.unsqueeze(-1).to(u.dtype)  # 0 where not do
    d = gamma * (b - a)
    return a + d, b - d


def crossover_arithmetic(a: Tensor, b: Tensor, do: Tensor, u: Tensor) -> tuple[Tensor, Tensor]:
    """Whole arithmetic crossover where ``do``: ``c1 = u a + (1 - u) b``, ``c2 = (1 - u) a + u b``
    with one factor ``u`` per pair (children on the segment between the parents).

    Args:
        a, b: ``[..., L]``; do: ``[...]`` bool; u: ``[...]`` uniform [0, 1).

    Returns:
        ``c1, c2``, each ``[..., L]`` (the parents where not ``do``).
    """
    lam = torch.where(do, u, torch.ones_like(u)).unsqueeze(-1)  # lam = 1 copies the parents
    return lam * a + (1.0 - lam) * b, (1.0 - lam) * a + lam * b


def mutate_gaussian(
    x: Tensor,
    u: Tensor,
    pm: float,
    sigma: float | Tensor,
    *,
    low: Tensor | None = None,
    high: Tensor | None = None,
    relative: bool = False,
) -> Tensor:
    """Gaussian mutation: each gene with probability ``pm`` gets ``+ sigma z``, ``z ~ N(0, 1)``.

    One uniform per gene does both: the gene mutates iff ``u < pm``, and then ``u / pm`` is
    again uniform on [0, 1), so ``z = sqrt(2) erfinv(2 u / pm - 1)`` (the normal inverse CDF)
    is standard normal, independent of the decision. (``2 u / pm - 1`` is clipped to
    ``+-(1 - 1e-6)``, so ``|z| <= 4.89``; 24-bit uniforms give ``z`` about 21 bits.)

    Args:
        x: ``[..., L]`` genes; u: ``[..., L]`` uniform [0, 1).
        pm: in [0, 1]. sigma: > 0, scalar or ``[L]``; the standard deviation itself, or with
            ``relative=True`` a fraction of each gene's range ``high - low``.
        low, high: ``[L]`` (or scalars) bounds; if given, every gene of the result is clamped
            to them (crossover can leave the box as well as mutation).

    Returns:
        ``[..., L]``.
    """
    _check_prob("pm", pm)
    sig = torch.as_tensor(sigma, dtype=x.dtype, device=x.device)
    if not bool(((sig > 0) & torch.isfinite(sig)).all()):  # also refuses NaN
        raise ValueError(f"sigma: must be > 0 and finite, got {sigma}")
    if relative:
        if low is None or high is None:
            raise ValueError("relative: sigma relative to the gene range needs both low and high")
        width = torch.as_tensor(high, dtype=x.dtype) - torch.as_tensor(low, dtype=x.dtype)
        if not bool(torch.isfinite(width).all()):
            raise ValueError("relative: sigma relative to the gene range needs finite low, high")
        sig = sig * width
    if pm > 0:
        hit = u < pm
        v = (u * (2.0 / pm) - 1.0).clamp(-1.0 + _EPS_V, 1.0 - _EPS_V)
        z = torch.erfinv(v) * _SQRT2
        x = torch.where(hit, x + sig * z, x)
    if low is not None or high is not None:
        x = _clamp(x, low, high)
    return x


def _clamp(x: Tensor, low, high) -> Tensor:
    lo = None if low is None else torch.as_tensor(low, dtype=x.dtype, device=x.device)
    hi = None if high is None else torch.as_tensor(high, dtype=x.dtype, device=x.device)
    return torch.clamp(x, lo, hi)


def elitism(genes: Tensor, fitness: Tensor, children: Tensor, elite: int) -> Tensor:
    """The next generation: the ``elite`` best of ``genes`` (copied exactly, best first; valid
    before invalid; ties by index), then the first ``N - elite`` of ``children``.

    Args:
        genes: ``[G, N, L]`` parents; fitness: ``[G, N]``; children: ``[G, C, L]``,
            ``C >= N - elite``; elite: in [0, N).

    Returns:
        ``[G, N, L]``.
    """
    G, N, L = genes.shape
    if not 0 <= elite < N:
        raise ValueError(f"elite: must be in [0, N) = [0, {N}), got {elite}")
    if children.dim() != 3 or children.shape[0] != G or children.shape[1] < N - elite:
        raise ValueError(
            f"children: shape {tuple(children.shape)} must be [G, >= N - elite, L] = "
            f"[{G}, >= {N - elite}, {L}]"
        )
    if elite == 0:
        return children[:, :N]
    best = _rank_order(fitness)[:, :elite]  # [G, e]
    kept = genes.gather(1, best.unsqueeze(-1).expand(G, elite, L))
    return torch.cat([kept, children[:, : N - elite]], dim=1)


def init_around(
    center: Tensor,
    spread: float | Tensor,
    u: Tensor,
    *,
    low: Tensor | None = None,
    high: Tensor | None = None,
) -> Tensor:
    """The first generation drawn uniformly around ``center``: ``center + spread (2 u - 1)``.

    Args:
        center: ``[L]`` (the same for every population) or ``[G, L]`` (the structured FLC).
        spread: >= 0, scalar or ``[L]`` half-widths.
        u: ``[G, N, L]`` uniform [0, 1).
        low, high: optional bounds, ``[L]`` or scalars, to clamp to.

    Returns:
        ``[G, N, L]``.
    """
    if u.dim() != 3:
        raise ValueError(f"u: shape {tuple(u.shape)} must be [G, N, L]")
    G, N, L = u.shape
    if center.shape not in ((L,), (G, L)):
        raise ValueError(
            f"center: shape {tuple(center.shape)} must be [L] = [{L}] or [G, L] = [{G}, {L}]"
        )
    spread = torch.as_tensor(spread, dtype=u.dtype, device=u.device)
    if bool((spread < 0).any()):
        raise ValueError(f"spread: must be >= 0, got {spread}")
    c = center.to(u.dtype).reshape((1, 1, L) if center.dim() == 1 else (G, 1, L))
    x = c + spread * (2.0 * u - 1.0)
    return x if low is None and high is None else _clamp(x, low, high)


def valid_quadruples(q: Tensor) -> Tensor:
    """Whether every set of an FLC is a proper trapezoid: ``a <= b <= c <= d`` for each
    quadruple (NaN is invalid).

    Args:
        q: ``[..., Q, 4]`` quadruples (genes ``[..., 4 Q]`` viewed with ``unflatten(-1, (-1, 4))``).

    Returns:
        bool ``[...]``.
    """
    if q.shape[-1] != 4:
        raise ValueError(f"q: last dimension must be 4 (a, b, c, d), got shape {tuple(q.shape)}")
    return (q[..., 1:] >= q[..., :-1]).all(-1).all(-1)


def mask_invalid_fitness(fitness: Tensor, valid: Tensor) -> Tensor:
    """``fitness [...]`` with the invalid individuals (``valid [...]`` False) set to -inf, the
    lowest fitness: the selections above never pick them while a valid one exists, and
    :func:`elitism` never keeps one ahead of a valid one."""
    if fitness.shape != valid.shape:
        raise ValueError(
            f"valid: shape {tuple(valid.shape)} must equal fitness's {tuple(fitness.shape)}"
        )
    return torch.where(valid, fitness, torch.full_like(fitness, -math.inf))


def quadruples_from_increments(r: Tensor) -> Tensor:
    """The constrained parametrisation: raw ``(a, g1, g2, g3)`` -> ``(a, a + g1, ..., )``.

    Gaps are clamped at 0 (``max(g, 0)``), so any raw value gives ``a <= b <= c <= d``
    (float addition of a non-negative number never decreases). Clamping rather than softplus:
    a gap of exactly 0 stays reachable (P0's triangles have ``b = c``), the map is the identity
    on valid increments, and its inverse is exact subtraction. Keep the raw gaps from drifting
    below 0 by giving the GA the bounds :func:`increments_low`.

    Args:
        r: ``[..., Q, 4]`` raw (start, gap, gap, gap).

    Returns:
        ``[..., Q, 4]`` quadruples, always valid (unless ``r`` holds NaN or inf).
    """
    if r.shape[-1] != 4:
        raise ValueError(f"r: last dimension must be 4 (a, g1, g2, g3), got shape {tuple(r.shape)}")
    a = r[..., 0]
    g = r[..., 1:].clamp_min(0.0)
    b = a + g[..., 0]  # sequential sums, not cumsum: each step is one monotone rounding
    c = b + g[..., 1]
    d = c + g[..., 2]
    return torch.stack([a, b, c, d], dim=-1)


def increments_from_quadruples(q: Tensor) -> Tensor:
    """Inverse of :func:`quadruples_from_increments` on valid quadruples: ``[..., Q, 4]``
    ``(a, b, c, d)`` -> ``(a, b - a, c - b, d - c)``. Exact where the differences are exactly
    representable (e.g. values on a binary grid); otherwise the round trip is within an ulp."""
    if q.shape[-1] != 4:
        raise ValueError(f"q: last dimension must be 4 (a, b, c, d), got shape {tuple(q.shape)}")
    return torch.cat([q[..., :1], q[..., 1:] - q[..., :-1]], dim=-1)


def increments_low(quadruples: int, start_low: float = -math.inf) -> Tensor:
    """``low [4 Q]`` for a GA over increment genes: ``start_low`` for each ``a``, 0 for the gaps
    (pass as ``low=`` to :func:`ga_offspring` / :func:`mutate_gaussian`)."""
    low = torch.zeros(quadruples, 4)
    low[:, 0] = start_low
    return low.flatten()


class UniformSource(Protocol):
    """What the real-valued GA draws from: ``uniform(shape) -> [G, *shape]`` in [0, 1), one row
    per population (:class:`fuzzyrl.rng.KeyedRNG` with ``members = population ids [G]``)."""

    def uniform(self, shape: tuple[int, ...] = ()) -> Tensor: ...


@dataclass(frozen=True)
class RealGAConfig:
    """Operator settings of the real-valued GA (P0: pc = pm = 0.2, population 50)."""

    pc: float = 0.2
    """Crossover probability per pair of parents, in [0, 1]."""
    pm: float = 0.2
    """Mutation probability per gene, in [0, 1]."""
    sigma: float = 0.1
    """Gaussian mutation standard deviation, > 0 (a fraction of ``high - low`` if relative)."""
    sigma_relative: bool = False
    """Whether ``sigma`` is relative to each gene's range (needs finite low and high)."""
    selection: str = "tournament"
    """``"tournament"`` or ``"roulette"`` (windowed, :func:`select_roulette`)."""
    tournament_size: int = 2
    """Contestants per tournament, >= 1."""
    crossover: str = "blx"
    """``"blx"`` (BLX-alpha, per gene) or ``"arithmetic"`` (one factor per pair)."""
    alpha: float = 0.5
    """BLX-alpha widening, >= 0."""
    elite: int = 1
    """Best parents copied unchanged into the next generation, in [0, N)."""

    def __post_init__(self):
        _check_prob("pc", self.pc)
        _check_prob("pm", self.pm)
        if not (self.sigma > 0 and math.isfinite(self.sigma)):
            raise ValueError(f"sigma: must be > 0 and finite, got {self.sigma}")
        if self.selection not in ("tournament", "roulette"):
            raise ValueError(
                f"selection: must be 'tournament' or 'roulette', got {self.selection!r}"
            )
        if self.crossover not in ("blx", "arithmetic"):
            raise ValueError(f"crossover: must be 'blx' or 'arithmetic', got {self.crossover!r}")
        if int(self.tournament_size) < 1:
            raise ValueError(f"tournament_size: must be >= 1, got {self.tournament_size}")
        if not (self.alpha >= 0 and math.isfinite(self.alpha)):
            raise ValueError(f"alpha: must be >= 0 and finite, got {self.alpha}")
        if int(self.elite) < 0:
            raise ValueError(f"elite: must be >= 0 (and < N), got {self.elite}")


class RealGAState(NamedTuple):
    """Explicit GA state (EvoTorch functional style): pass it in, get the next one back."""

    genes: Tensor
    """``[G, N, L]`` the current generation."""
    fitness: Tensor
    """``[G, N]`` its fitness, higher is better, -inf for invalid individuals."""
    generation: int
    """Generations done since the initial one (0)."""


def ga_offspring(
    genes: Tensor,
    fitness: Tensor,
    rng: UniformSource,
    config: RealGAConfig,
    *,
    low: Tensor | None = None,
    high: Tensor | None = None,
    backend: str = "auto",
) -> Tensor:
    """The next generation of ``G`` populations at once: selection -> crossover -> mutation ->
    elitism (the "ask" half; evaluate it yourself, or use :func:`ga_generation`).

    ``N - e`` children come from ``ceil((N - e) / 2)`` pairs (the last pair's second child is
    dropped when ``N - e`` is odd); each pair's two parents are selected independently.
    Uniforms drawn per population, in this order: selection ``[2 pairs, k]`` (tournament) or
    ``[2 pairs]`` (roulette); crossover decision ``[pairs]``; crossover factors ``[pairs, L]``
    (BLX) or ``[pairs]`` (arithmetic); mutation ``[N - e, L]``.

    Args:
        genes: ``[G, N, L]``; fitness: ``[G, N]`` (higher is better, -inf invalid).
        rng: ``uniform(shape) -> [G, *shape]`` (a :class:`~fuzzyrl.rng.KeyedRNG` over the ``G``
            population ids makes each population's evolution independent of ``G``).
        config: :class:`RealGAConfig`. low, high: ``[L]`` or scalar gene bounds (optional).
        backend: ``"auto"`` (the fused native CPU kernel of :mod:`fuzzyrl.ga_native` where it
            built and supports the settings, else torch), ``"torch"``, or ``"native"`` (an error
            naming the reason when it cannot run). The native kernel draws a
            :class:`~fuzzyrl.rng.KeyedRNG`'s numbers itself, bit for bit; its mutation normals are
            correctly rounded where torch's CPU ``erfinv`` is 1 ulp off in ~0.03 % of draws, so a
            mutated gene may differ from the torch path's by at most ``sigma * 2**-20``.

    Returns:
        ``[G, N, L]``: the ``e`` elites first, then the children.

    Non-finite values: NaN or -inf fitness marks an individual invalid (defined: it is not
    selected while a valid one exists); NaN or +-inf *genes*, NaN bounds and ``low > high`` are
    refused with a :class:`ValueError` (a NaN gene would spread through crossover to the whole
    population). The gene check is one host sync per generation.
    """
    if genes.dim() != 3:
        raise ValueError(f"genes: shape {tuple(genes.shape)} must be [G, N, L]")
    G, N, L = genes.shape
    _check_shape("fitness", fitness, (G, N), "[G, N], one value per individual")
    for name, bound in (("low", low), ("high", high)):
        shape = tuple(torch.as_tensor(bound).shape) if bound is not None else ()
        if shape not in ((), (1,), (L,)):
            raise ValueError(f"{name}: must be a scalar or [L] = [{L}], got shape {shape}")
        if bound is not None and bool(torch.isnan(torch.as_tensor(bound)).any()):
            raise ValueError(f"{name}: gene bounds must not be NaN, got {torch.as_tensor(bound).tolist()}")
    if low is not None and high is not None and bool((torch.as_tensor(low) > torch.as_tensor(high)).any()):
        raise ValueError(f"low, high: need low <= high per gene, got {torch.as_tensor(low).tolist()} > "
                         f"{torch.as_tensor(high).tolist()}")
    if backend not in ("auto", "torch", "native"):
        raise ValueError(f"backend: must be 'auto', 'torch' or 'native', got {backend!r}")
    if backend != "torch":
        from .ga_native import ga_offspring_native  # lazy: builds the kernel on first use

        out = ga_offspring_native(genes, fitness, rng, config, low=low, high=high, strict=backend == "native")
        if out is not NotImplemented:
            return out  # the kernel refuses NaN/inf genes itself, with the ValueError below
    finite = torch.isfinite(genes)
    if not bool(finite.all()):
        g, n, gene = (int(v) for v in torch.nonzero(~finite)[0])
        raise ValueError(f"genes: population {g}, individual {n}, gene {gene} is {float(genes[g, n, gene])} "
                         "(genes must be finite)")
    e = int(config.elite)
    if not 0 <= e < N:
        raise ValueError(f"elite: must be in [0, N) = [0, {N}), got {e}")
    K = N - e
    pairs = (K + 1) // 2
    if config.selection == "tournament":
        u = rng.uniform((2 * pairs, int(config.tournament_size)))
        _check_shape("rng", u, (G, 2 * pairs, int(config.tournament_size)), _ONE_ROW)
        idx = select_tournament(fitness, u)
    else:
        u = rng.uniform((2 * pairs,))
        _check_shape("rng", u, (G, 2 * pairs), _ONE_ROW)
        idx = select_roulette(fitness, u)
    parents = genes.gather(1, idx.unsqueeze(-1).expand(G, 2 * pairs, L))  # [G, 2 pairs, L]
    a, b = parents[:, :pairs], parents[:, pairs:]
    do = rng.uniform((pairs,)) < config.pc  # [G, pairs]
    if config.crossover == "blx":
        c1, c2 = crossover_blx(a, b, do, rng.uniform((pairs, L)), config.alpha)
    else:
        c1, c2 = crossover_arithmetic(a, b, do, rng.uniform((pairs,)))
    children = torch.cat([c1, c2], dim=1)[:, :K]  # [G, K, L]
    children = mutate_gaussian(
        children, rng.uniform((K, L)), config.pm, config.sigma,
        low=low, high=high, relative=config.sigma_relative,
    )
    return elitism(genes, fitness, children, e)


def ga_generation(
    state: RealGAState,
    evaluate: Callable[[Tensor], Tensor],
    rng: UniformSource,
    config: RealGAConfig,
    *,
    low: Tensor | None = None,
    high: Tensor | None = None,
    backend: str = "auto",
) -> RealGAState:
    """One generation: :func:`ga_offspring`, then ``evaluate(genes [G, N, L]) -> [G, N]`` on all
    ``N`` (elites included, so a noisy fitness is re-measured; apply
    :func:`mask_invalid_fitness` inside ``evaluate`` to give up invalid FLCs).

    Returns:
        the new :class:`RealGAState` (``generation + 1``).
    """
    genes = ga_offspring(state.genes, state.fitness, rng, config, low=low, high=high, backend=backend)
    fitness = evaluate(genes)
    _check_shape("evaluate", fitness, genes.shape[:2], "evaluate must return [G, N]")
    return RealGAState(genes, fitness, state.generation + 1)
