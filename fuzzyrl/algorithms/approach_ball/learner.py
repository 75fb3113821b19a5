"""P0's two learning stages for the AB controller, and its payoff (eq 3), as batched tensor code.

* :class:`PayoffWeights`, :func:`step_payoff`, :func:`final_terms`, :func:`reached` -- eq 3:
  ``R = w1 sum_t (d_{t-1} - d_t) - w2 L + w3 f(d_T) + w4 g(theta_T) + w5 h(theta_goal_T)`` with
  ``f(d) = exp(-max(d - reach, 0) / d_scale)`` (ball close), ``g = cos(theta_ball)`` (ball centred
  in view) and ``h = cos(theta_goal)`` (robot facing the goal). The garbled eq 3 gives only the
  five terms; the forms and weights are a **(choice)** (config keys ``payoff.w1 .. w5``).
* structure learning (P0 §4.3): :class:`FuzzyQParams`, :func:`select_rule_actions` (epsilon-greedy
  per rule), :func:`fuzzy_q_batch_update` (the firing-weighted update of
  :func:`fuzzyrl.td.fuzzy_q_update`, summed over the ``B`` parallel trials of each learner),
  :func:`start_cells` and :func:`backup_stage` (backup updating: near cells first, then
  outwards; the schedule ``stage_episodes`` is a **(choice)**);
* parameter learning (P0 §4.4): :class:`P0GAParams` (nests :class:`fuzzyrl.ga.RealGAConfig`),
  :func:`genes_from_quadruples` / :func:`quadruples_from_genes` for the ``raw`` genes (checked
  with :func:`fuzzyrl.ga.valid_quadruples`; invalid FLCs are given up) or the ``increments``
  genes (cannot be invalid).

Shapes: ``G`` learners (independent runs), ``B`` trials per learner, ``R`` rules, ``A``
candidate commands, ``Q`` input sets, ``L = 4 Q`` genes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from fuzzyrl.config import ConfigError, check_choice, check_range
from fuzzyrl.ga import (
    RealGAConfig,
    increments_from_quadruples,
    increments_low,
    quadruples_from_increments,
)
from fuzzyrl.td import epsilon_greedy, fuzzy_q_update

__all__ = [
    "wrap_angle",
    "ball_goal_geometry",
    "PayoffWeights",
    "step_payoff",
    "final_terms",
    "final_payoff",
    "reached",
    "FuzzyQParams",
    "select_rule_actions",
    "normalised_firing",
    "fuzzy_q_batch_update",
    "start_cells",
    "backup_stage",
    "P0GAParams",
    "PARAMETRIZATIONS",
    "genes_from_quadruples",
    "quadruples_from_genes",
    "gene_bounds",
]


# ------------------------------------------------------------------------------------- payoff
@dataclass
class PayoffWeights:
    """Eq 3's weights and the final-pose shapes **(choice)**."""

    w1: float = 1.0
    """payoff during the movement: per metre the ball distance shrinks"""
    w2: float = 0.01
    """cost per walking step (fewer steps are better)"""
    w3: float = 1.0
    """final position: ball close, f(d) = exp(-max(d - reach_distance, 0) / d_scale)"""
    w4: float = 0.5
    """final position: ball centred in view, g = cos(ball bearing)"""
    w5: float = 0.5
    """final position: facing the goal, h = cos(goal bearing)"""
    reach_distance: float = 0.25
    """the ball is reached within this distance [m] (robot centre to ball centre) ..."""
    reach_angle: float = 0.4
    """... and this bearing [rad]; a trial ends when the ball is reached"""
    d_scale: float = 0.25
    """length scale of f [m]"""

    def __post_init__(self):
        for k in ("w1", "w2", "w3", "w4", "w5"):
            check_range(f"payoff.{k}", getattr(self, k), 0.0, 1e6)
        check_range("payoff.reach_distance", self.reach_distance, 0.0, 10.0, low_open=True)
        check_range("payoff.reach_angle", self.reach_angle, 0.0, math.pi, low_open=True)
        check_range("payoff.d_scale", self.d_scale, 0.0, 10.0, low_open=True)


def wrap_angle(a: Tensor) -> Tensor:
    """Angles [rad] wrapped to [-pi, pi)."""
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


def ball_goal_geometry(pose: Tensor, ball: Tensor, goal: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """True ball distance [m], ball bearing and goal bearing [rad] (robot frame), each ``[N]``,
    from robot poses ``[N, 3]`` (x, y, heading), ball positions ``[N, 2]`` and the goal ``[2]``
    or ``[N, 2]`` (the payoff's geometry, not what the robot perceives)."""
    rel = ball - pose[:, :2]
    g = goal - pose[:, :2]
    bearing = wrap_angle(torch.atan2(rel[:, 1], rel[:, 0]) - pose[:, 2])
    return rel.norm(dim=-1), bearing, wrap_angle(torch.atan2(g[:, 1], g[:, 0]) - pose[:, 2])


def step_payoff(d_prev: Tensor, d: Tensor, w: PayoffWeights) -> Tensor:
    """Terms 1 and 2 of one step: ``w1 (d_prev - d) - w2``; ``[...]`` distances [m]."""
    return w.w1 * (d_prev - d) - w.w2


def final_terms(d: Tensor, theta_ball: Tensor, theta_goal: Tensor, w: PayoffWeights) -> Tensor:
    """Terms 3-5 unweighted, ``[..., 3]``: f(d), g(theta_ball), h(theta_goal) (each <= 1)."""
    f = torch.exp(-(d - w.reach_distance).clamp_min(0.0) / w.d_scale)
    return torch.stack([f, torch.cos(theta_ball), torch.cos(theta_goal)], dim=-1)


def final_payoff(terms: Tensor, w: PayoffWeights) -> Tensor:
    """``w3 f + w4 g + w5 h`` from :func:`final_terms`' ``[..., 3]``."""
    return w.w3 * terms[..., 0] + w.w4 * terms[..., 1] + w.w5 * terms[..., 2]


def reached(d: Tensor, theta_ball: Tensor, w: PayoffWeights) -> Tensor:
    """``[...]`` bool: the ball is within reach and in front."""
    return (d <= w.reach_distance) & (theta_ball.abs() <= w.reach_angle)


# ------------------------------------------------------------------------- structure learning
@dataclass
class FuzzyQParams:
    """Fuzzy Q-learning of the AB rule consequents with backup updating (P0 §4.3)."""

    alpha: float = 0.05
    """learning rate, in (0, 1] (each trial's firing-weighted step is added, summed over trials)"""
    gamma: float = 0.95
    """discount per step, in [0, 1]"""
    eps: float = 0.3
    """exploration per rule at the start of each stage, in [0, 1]"""
    eps_final: float = 0.05
    """exploration at the end of each stage (linear decay), in [0, 1]"""
    q_init: float = 0.0
    """initial Q of every rule-command pair"""
    stage_episodes: list[int] = field(default_factory=lambda: [40, 40, 60])
    """backup updating **(choice)**: episodes (of B parallel trials per learner) trained on the
    start cells of rings <= k, for ring k = 0 (near the ball), 1, 2 (far)"""
    steps: int = 60
    """primitive steps per trial at most (a trial ends when the ball is reached)"""

    def __post_init__(self):
        check_range("fuzzy_q.alpha", self.alpha, 0.0, 1.0, low_open=True)
        check_range("fuzzy_q.gamma", self.gamma, 0.0, 1.0)
        check_range("fuzzy_q.eps", self.eps, 0.0, 1.0)
        check_range("fuzzy_q.eps_final", self.eps_final, 0.0, 1.0)
        check_range("fuzzy_q.q_init", self.q_init, -1e6, 1e6)
        check_range("fuzzy_q.steps", self.steps, 1, 100000)
        if not self.stage_episodes:
            raise ConfigError("fuzzy_q.stage_episodes: needs one count per ring (near first)")
        for k, n in enumerate(self.stage_episodes):
            check_range(f"fuzzy_q.stage_episodes[{k}]", n, 0, 10**7)

    def eps_at(self, stage_episode: int, stage_length: int) -> float:
        """Linear decay from ``eps`` to ``eps_final`` within a stage."""
        f = stage_episode / max(stage_length - 1, 1)
        return self.eps + (self.eps_final - self.eps) * f


def normalised_firing(firing: Tensor) -> Tensor:
    """``[..., R]`` firing -> rows summing to 1 (zeros where nothing fires)."""
    s = firing.sum(-1, keepdim=True)
    return torch.where(s > 0, firing / s.clamp_min(1e-12), torch.zeros_like(firing))


def select_rule_actions(q: Tensor, eps: float, u: Tensor) -> Tensor:
    """Each rule's command for each trial, epsilon-greedy on its Q.

    Args:
        q: ``[G, R, A]``; u: ``[G, B, R, 2]`` uniforms (one keyed stream per learner).

    Returns:
        ``[G, B, R]`` long.
    """
    G, R, A = q.shape
    B = u.shape[1]
    return epsilon_greedy(q.unsqueeze(1).expand(G, B, R, A), eps, u)


def fuzzy_q_batch_update(
    q: Tensor,
    phi: Tensor,
    a_rule: Tensor,
    r: Tensor,
    phi_next: Tensor,
    done: Tensor,
    alpha: float,
    gamma: float,
    mask: Tensor | None = None,
) -> Tensor:
    """The firing-weighted fuzzy Q step of every trial, summed into each learner's table.

    For learner ``g``: ``q[g] + sum_b (fuzzy_q_update(q[g], trial b) - q[g])`` where each trial's
    step is :func:`fuzzyrl.td.fuzzy_q_update` (``q[r, a_r] += alpha delta phi_r``) computed from
    the same ``q[g]`` (the ``B`` trials are applied as one simultaneous update). With ``B = 1``
    this is exactly ``fuzzy_q_update``.

    Args:
        q: ``[G, R, A]``; phi, phi_next: ``[G, B, R]`` normalised firing; a_rule: ``[G, B, R]``;
        r: ``[G, B]``; done: ``[G, B]`` bool (no bootstrap); mask: ``[G, B]`` bool, trials
        that took a step (others add nothing).

    Returns:
        the new ``[G, R, A]``.
    """
    G, R, A = q.shape
    B = phi.shape[1]
    qe = q.unsqueeze(1).expand(G, B, R, A).reshape(G * B, R, A)
    m = None if mask is None else mask.reshape(G * B)
    new = fuzzy_q_update(
        qe, phi.reshape(G * B, R), a_rule.reshape(G * B, R), r.reshape(G * B),
        phi_next.reshape(G * B, R), done.reshape(G * B), alpha, gamma, mask=m, check=False,
    )
    return q + (new - qe).reshape(G, B, R, A).sum(1)


def start_cells(
    rings: tuple[float, ...] = (0.3, 0.55, 0.85),
    directions: int = 8,
    headings: tuple[float, ...] = (-0.35, 0.0, 0.35),
) -> tuple[Tensor, Tensor]:
    """The grid of start cells around the ball, near rings first.

    A cell is ``(rho, phi, psi)``: the robot stands ``rho`` metres from the ball in direction
    ``phi`` (0 = on the target-goal side of the ball), heading ``psi`` away from looking
    straight at the ball (within the camera's view, so the AB behaviour, which follows LB,
    starts with the ball seen).

    Returns:
        cells ``[C, 3]`` and ring index ``[C]`` long (0 = nearest).
    """
    rows, ring = [], []
    for k, rho in enumerate(rings):
        for j in range(directions):
            phi = -math.pi + 2 * math.pi * (j + 0.5) / directions
            for psi in headings:
                rows.append((rho, phi, psi))
                ring.append(k)
    return torch.tensor(rows, dtype=torch.float32), torch.tensor(ring, dtype=torch.long)


def backup_stage(ring: Tensor, stage: int, trials: int) -> Tensor:
    """Backup updating: the cell of each of ``trials`` trials in stage ``stage`` (the cells of
    rings ``<= stage``, cycled), ``[trials]`` long indices into the cells."""
    cells = torch.nonzero(ring <= stage).squeeze(-1)
    return cells[torch.arange(trials) % cells.numel()]


# ------------------------------------------------------------------------- parameter learning
PARAMETRIZATIONS = ("raw", "increments")


@dataclass
class P0GAParams:
    """The real-valued GA on the AB controller's input sets (P0 §4.4)."""

    ga: RealGAConfig = field(default_factory=lambda: RealGAConfig(pc=0.2, pm=0.2, sigma=0.03, elite=1))
    """operators: P0's pc = pm = 0.2; selection, BLX crossover, Gaussian mutation on unitless genes"""
    population: int = 50
    """individuals per GA run (P0: 50)"""
    generations: int = 300
    """generations after the initial one (P0: 300)"""
    runs: int = 10
    """G independent GA runs (seeds) side by side in one batch (P = runs x population)"""
    parametrization: str = "raw"
    """'raw': genes are the quadruples, invalid FLCs are given up (P0); 'increments': genes are
    (a, b - a, c - b, d - c) with gaps kept >= 0, so no FLC is invalid"""
    init_spread: float = 0.05
    """the initial generation is uniform in structured +- init_spread per gene (unitless genes:
    quadruple / pi for bearings, / 1 m for the distance)"""
    include_structured: bool = True
    """individual 0 of the initial generation is the structured FLC itself"""
    trials: int = 24
    """evaluation starts per individual (cells spread over rings, directions and headings; the same for all)"""
    fitness_floor: float = -1.0
    """the 'lowest fitness' an invalid FLC gets in the plotted/averaged curves (the GA itself
    ranks it -inf: never selected while a valid one exists)"""

    def __post_init__(self):
        check_range("ga.population", self.population, 2, 100000)
        check_range("ga.generations", self.generations, 0, 10**7)
        check_range("ga.runs", self.runs, 1, 100000)
        check_choice("ga.parametrization", self.parametrization, PARAMETRIZATIONS)
        check_range("ga.init_spread", self.init_spread, 0.0, 10.0)
        check_range("ga.trials", self.trials, 1, 100000)
        check_range("ga.fitness_floor", self.fitness_floor, -1e9, 1e9)
        check_range("ga.ga.pc", self.ga.pc, 0.0, 1.0)
        check_range("ga.ga.pm", self.ga.pm, 0.0, 1.0)
        check_range("ga.ga.elite", self.ga.elite, 0, self.population - 1)


def genes_from_quadruples(q: Tensor, scale: Tensor, parametrization: str) -> Tensor:
    """``[..., Q, 4]`` quadruples (physical units) -> ``[..., 4 Q]`` genes; ``scale [Q, 1]``."""
    g = q / scale
    if parametrization == "increments":
        g = increments_from_quadruples(g)
    return g.flatten(-2)


def quadruples_from_genes(genes: Tensor, scale: Tensor, parametrization: str) -> Tensor:
    """``[..., 4 Q]`` genes -> ``[..., Q, 4]`` quadruples in physical units (``raw`` genes may
    give invalid quadruples; ``increments`` genes never do)."""
    g = genes.unflatten(-1, (-1, 4))
    if parametrization == "increments":
        g = quadruples_from_increments(g)
    return g * scale


def gene_bounds(num_sets: int, parametrization: str) -> tuple[Tensor | None, Tensor | None]:
    """GA ``low``/``high`` for the genes: gaps >= 0 for ``increments``, none for ``raw``."""
    if parametrization == "increments":
        return increments_low(num_sets), None
    return None, None
