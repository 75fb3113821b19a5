"""P0's approach-ball (AB) behaviour as a :class:`~fuzzyrl.fuzzy.FuzzyController`.

Inputs (the robot's local map, P0 §2.2), in this order:

=============  ======  ==========================================================  =====
input          unit    meaning                                                     sets
=============  ======  ==========================================================  =====
``ball_theta`` rad     ball bearing relative to the heading (+ left)                5
``ball_d``     m       ball distance                                               3
``goal_theta`` rad     target-goal bearing relative to the heading (+ left)        3
=============  ======  ==========================================================  =====

Every input set is a trapezoid quadruple ``(a, b, c, d)`` (a triangle is one with ``b = c``, as
in P0), stored with kind ``TRAPEZOID`` so that any ``a <= b <= c <= d`` is a valid set and the GA
may move ``b`` and ``c`` apart. The rule grid is the full 5 x 3 x 3 = 45 rules (fixed, P0 §4.3);
the rule of thumb sets are :data:`DEFAULT_SETS`.

Output: the walking command as fuzzy singletons ``c_m`` on one axis, Mamdani minimum for each
rule's truth value and P0's centre of area over the singletons, ``o = sum_i a_i c_i / sum_i a_i``
(the controller's ``weighted_average`` over each rule's singleton). **(choice)** the singletons
sit on :data:`COMMAND_AXIS` (ordered by how much the command turns/moves the robot to the left,
so that a blend of neighbouring commands is a command in between), and the crisp output is mapped
to the **nearest** singleton's command (``mapping="nearest"``); ``mapping="vote"`` instead takes
the command with the largest summed firing (no axis order assumed).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch
from torch import Tensor

from fuzzyrl.fuzzy.controller import FuzzyController
from fuzzyrl.fuzzy.membership import TRAPEZOID, MembershipError, Term, Variable, singleton
from fuzzyrl.fuzzy.rules import RuleBase, full_grid

__all__ = [
    "INPUTS",
    "CANDIDATES",
    "COMMAND_AXIS",
    "DEFAULT_SETS",
    "GENE_SCALE",
    "MAPPINGS",
    "ab_variables",
    "ab_controller",
    "num_sets",
    "quadruples_of",
    "gene_scale",
    "set_quadruples",
    "grid_infer",
    "crisp_from_firing",
    "command_from_output",
    "vote_command",
]

PI = math.pi
INPUTS: tuple[str, ...] = ("ball_theta", "ball_d", "goal_theta")
"""The AB inputs, in the order of the last axis of ``x``."""

CANDIDATES: tuple[str, ...] = (
    "forward", "backward", "left", "right", "turn_left", "turn_right", "forward_left", "forward_right",
)
"""Candidate consequents of every rule: P0's eight primitives (names of ``envs.legged.ids.COMMANDS``;
the learner never imports envs, the trainer maps names to ids)."""

COMMAND_AXIS: dict[str, float] = {  # (choice) ordered by leftward motion / turn
    "turn_left": 3.0,
    "left": 2.0,
    "forward_left": 1.0,
    "forward": 0.0,
    "forward_right": -1.0,
    "right": -2.0,
    "turn_right": -3.0,
    "backward": -4.0,
}
"""Singleton position of each candidate command on the output axis **(choice)**."""

MAPPINGS = ("nearest", "vote")

DEFAULT_SETS: dict[str, dict[str, tuple[float, float, float, float]]] = {  # rule of thumb
    "ball_theta": {
        "right_big": (-3.5, -3.5, -0.8, -0.3),
        "right": (-0.8, -0.3, -0.3, 0.0),
        "ahead": (-0.3, 0.0, 0.0, 0.3),
        "left": (0.0, 0.3, 0.3, 0.8),
        "left_big": (0.3, 0.8, 3.5, 3.5),
    },
    "ball_d": {
        "near": (-1.0, -1.0, 0.2, 0.35),
        "mid": (0.2, 0.35, 0.35, 0.65),
        "far": (0.35, 0.65, 5.0, 5.0),
    },
    "goal_theta": {
        "right": (-3.5, -3.5, -0.7, -0.1),
        "ahead": (-0.7, 0.0, 0.0, 0.7),
        "left": (0.1, 0.7, 3.5, 3.5),
    },
}
"""The structured FLC's input sets, ``(a, b, c, d)`` per set, set by rule of thumb (P0 §4.3)."""

GENE_SCALE: dict[str, float] = {"ball_theta": PI, "ball_d": 1.0, "goal_theta": PI}
"""GA genes are quadruples divided by these (unitless genes, so one mutation sigma fits all)."""

RANGES = {"ball_theta": (-PI, PI), "ball_d": (0.0, 4.0), "goal_theta": (-PI, PI)}


def ab_variables(sets: Mapping[str, Mapping[str, Sequence[float]]] | None = None) -> list[Variable]:
    """The three input variables from ``sets`` (default :data:`DEFAULT_SETS`).

    Raises:
        MembershipError: an unknown variable, or a quadruple that is not ``a <= b <= c <= d``
            (the message names the variable, the set and the values).
    """
    sets = DEFAULT_SETS if sets is None else sets
    unknown = set(sets) - set(INPUTS)
    if unknown:
        raise MembershipError(f"sets: unknown input variable(s) {sorted(unknown)}; the inputs are {', '.join(INPUTS)}")
    out = []
    for name in INPUTS:
        terms = []
        for tname, q in (sets.get(name) or DEFAULT_SETS[name]).items():
            q = tuple(float(v) for v in q)
            if len(q) != 4:
                raise MembershipError(f"variable '{name}', set '{tname}': needs a quadruple (a, b, c, d), got {q}")
            if not all(math.isfinite(v) for v in q) or not (q[0] <= q[1] <= q[2] <= q[3]):
                raise MembershipError(
                    f"variable '{name}', set '{tname}' (trapezoid): expected a <= b <= c <= d, got (a, b, c, d) = {q}"
                )
            terms.append(Term(tname, TRAPEZOID, q))
        out.append(Variable(name, terms, RANGES[name]))
    return out


def _output_variable() -> Variable:
    return Variable("command", [singleton(c, COMMAND_AXIS[c]) for c in CANDIDATES], (-4.5, 3.5))


def ab_controller(
    sets: Mapping[str, Mapping[str, Sequence[float]]] | None = None,
    consequents: Tensor | None = None,
    *,
    batch_shape: Sequence[int] = (),
    learn_mf: bool = False,
    dtype: torch.dtype = torch.float32,
) -> FuzzyController:
    """The AB controller: full rule grid, Mamdani min, centre of area over the singletons.

    Args:
        sets: input sets by variable and set name (default :data:`DEFAULT_SETS`).
        consequents: ``[*P, R]`` long, each rule's command as an index into :data:`CANDIDATES`
            (default all ``forward``).
        batch_shape: population dims ``P``.
        learn_mf: the input sets are an ``nn.Parameter`` (constrained increments
            parametrisation) for the gradient-tuned ablation; else raw quadruples (buffer),
            which a GA writes with :func:`set_quadruples`.
        dtype: parameter dtype.
    """
    inputs = ab_variables(sets)
    grid = full_grid([len(v.terms) for v in inputs])
    R = grid.shape[0]
    cons = torch.zeros(R, 1, dtype=torch.long) if consequents is None else consequents.unsqueeze(-1)
    rules = RuleBase(grid, consequents=cons)
    return FuzzyController(
        inputs, [_output_variable()], rules, tnorm="min", defuzz="weighted_average",
        default=COMMAND_AXIS["forward"], batch_shape=batch_shape, learn_mf=learn_mf, dtype=dtype,
    )


def num_sets(flc: FuzzyController) -> int:
    """Q: the number of input sets (one quadruple, four genes, each)."""
    return int(flc.input_sets.valid.sum())


def quadruples_of(flc: FuzzyController) -> Tensor:
    """``[*P, Q, 4]`` the controller's input quadruples in physical units (valid slots only)."""
    params = flc.input_sets.params  # [*P, I, M, 4]
    return params[..., flc.input_sets.valid, :]


def gene_scale(flc: FuzzyController) -> Tensor:
    """``[Q, 1]`` the unit of each quadruple's genes (:data:`GENE_SCALE` of its variable)."""
    valid = flc.input_sets.valid
    rows = torch.tensor([GENE_SCALE[v.name] for v in flc.inputs]).unsqueeze(-1).expand(valid.shape)
    return rows[valid].unsqueeze(-1)


@torch.no_grad()
def set_quadruples(flc: FuzzyController, q: Tensor) -> None:
    """Write quadruples ``[*P, Q, 4]`` (physical units, valid) into a raw-parametrised FLC
    without validation (the caller has checked them, :func:`fuzzyrl.ga.valid_quadruples`)."""
    sets = flc.input_sets
    if sets.parametrization != "raw":
        raise ValueError("set_quadruples needs a raw-parametrised controller (learn_mf=False)")
    sets.raw[..., sets.valid, :] = q.to(sets.raw.dtype)


def crisp_from_firing(firing: Tensor, a_rule: Tensor, default: float = COMMAND_AXIS["forward"]) -> Tensor:
    """P0's centre of area with per-rule commands chosen outside the controller (fuzzy Q).

    Args:
        firing: ``[..., R]`` rule truth values (Mamdani min); a_rule: ``[..., R]`` long indices
            into :data:`CANDIDATES`.

    Returns:
        ``[...]`` ``o = sum_i a_i c_{a_i} / sum_i a_i`` (``default`` where no rule fires).
    """
    axis = torch.tensor([COMMAND_AXIS[c] for c in CANDIDATES], dtype=firing.dtype, device=firing.device)
    c = axis[a_rule]
    s = firing.sum(-1)
    o = (firing * c).sum(-1) / s.clamp_min(1e-12)
    return torch.where(s > 0, o, torch.full_like(o, default))


def command_from_output(o: Tensor) -> Tensor:
    """``[...]`` crisp outputs -> ``[...]`` long candidate indices (the nearest singleton)."""
    axis = torch.tensor([COMMAND_AXIS[c] for c in CANDIDATES], dtype=o.dtype, device=o.device)
    return (o.unsqueeze(-1) - axis).abs().argmin(-1)


def vote_command(firing: Tensor, a_rule: Tensor) -> Tensor:
    """``mapping="vote"``: the candidate with the largest summed firing, ``[...]`` long."""
    votes = torch.zeros(*firing.shape[:-1], len(CANDIDATES), dtype=firing.dtype, device=firing.device)
    return votes.scatter_add_(-1, a_rule, firing).argmax(-1)


def grid_infer(flc: FuzzyController, x: Tensor) -> tuple[Tensor, Tensor]:
    """The AB controller's inference with the Mamdani minimum taken over the rule grid by
    broadcasting (``min(mu_0[i], mu_1[j], mu_2[k])`` for rule ``(i, j, k)``, first input slowest,
    the order of :func:`~fuzzyrl.fuzzy.rules.full_grid`) instead of gathering every rule's
    antecedents: the same numbers as ``flc.infer(x)`` (a test checks it), several times faster.

    Args:
        x: ``[*P, *B, I]`` inputs.

    Returns:
        crisp output ``[*P, *B]`` (centre of area over the rule singletons, the controller's
        default where nothing fires) and the firing ``[*P, *B, R]``.
    """
    mu = flc.input_sets(x)  # [*P, *B, I, M]
    sizes = [len(v.terms) for v in flc.inputs]
    w = mu[..., 0, : sizes[0]]
    for i in range(1, len(sizes)):
        m = mu[..., i, : sizes[i]]
        w = torch.minimum(w.unsqueeze(-1), m.reshape(*m.shape[:-1], *([1] * i), sizes[i]))
    w = w.flatten(-len(sizes))  # [*P, *B, R]
    v = flc.rule_outputs()[..., 0]  # [*P, R]
    extra = x.dim() - 1 - len(flc.batch_shape)
    v = v.reshape(*v.shape[:-1], *([1] * extra), v.shape[-1])
    s = w.sum(-1)
    o = (w * v).sum(-1) / s.clamp_min(1e-12)
    return torch.where(s > 0, o, flc.default[0].expand_as(o)), w
