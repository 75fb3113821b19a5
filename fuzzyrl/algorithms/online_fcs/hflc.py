"""P1's hierarchical fuzzy logic controller (HFLC) and its sensor layout, defined once.

The sensor vector, the behaviour names and which of them learn are here; the learner
(:mod:`.learner`), the trainer and the exports all read them from this module.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

from fuzzyrl.fuzzy.controller import FuzzyController
from fuzzyrl.fuzzy.hierarchy import HierarchicalController
from fuzzyrl.fuzzy.membership import Variable, left_shoulder, right_shoulder, triangle
from fuzzyrl.fuzzy.rules import RuleBase, full_grid

__all__ = [
    "P1_SENSORS",
    "P1_SONARS",
    "P1_BEHAVIOURS",
    "P1_BEHAVIOUR_SENSORS",
    "P1_LEARNED",
    "P1_SPEED_SETS",
    "p1_hflc",
    "set_learned_consequents_",
]

P1_SENSORS = ("LFS", "MFS", "RFS", "LSF", "LSB", "RSF", "RSB", "bearing")
"""P1's sensor vector: seven sonar ranges [m] and the goal bearing [rad, positive = goal on the
robot's right, the sign that makes P1 table 1 steer toward the goal]."""

P1_SONARS = P1_SENSORS[:7]
"""The seven sonars, named as in P1 (front LFS, MFS, RFS; left side LSF, LSB; right RSF, RSB)."""

P1_BEHAVIOURS = ("obstacle_avoidance", "left_wall_following", "right_wall_following", "goal_seeking")

P1_LEARNED = P1_BEHAVIOURS[:3]
"""The behaviours whose consequents the on-line GA learns (goal seeking is fixed, table 1)."""

P1_BEHAVIOUR_SENSORS = {
    "obstacle_avoidance": ("LFS", "MFS", "RFS"),
    "left_wall_following": ("LSF", "LSB"),
    "right_wall_following": ("RSF", "RSB"),
    "goal_seeking": ("bearing",),
}
"""Which sensors each behaviour reads, in the order of its input variables."""

P1_SPEED_SETS = ("VL", "L", "M", "H", "VH")
"""Wheel-speed sets; the learned behaviours use the first four (P1's 2-bit code 00..11)."""

_P1_GOAL_TABLE = (  # P1 table 1: bearing set -> (left, right) wheel speed
    ("VVNeg", "VL", "VH"),
    ("VNeg", "VL", "VH"),
    ("MNeg", "L", "M"),
    ("Normal", "VH", "VH"),
    ("MPos", "M", "L"),
    ("VPos", "H", "VL"),
    ("VVPos", "VH", "VL"),
)


def _low_med_high(name: str, a: float, b: float) -> Variable:
    """LOW / MED / HIGH with shoulders at A and B and MED peaked midway (a strong partition)."""
    m = 0.5 * (a + b)
    return Variable(
        name,
        [left_shoulder("LOW", a, m), triangle("MED", a, m, b), right_shoulder("HIGH", m, b)],
        (0.0, max(5.0, 2 * b)),
    )


def _speed_variable(name: str, speeds: Sequence[float]) -> Variable:
    step = min(b - a for a, b in zip(speeds[:-1], speeds[1:]))
    terms = [triangle(n, v - step, v, v + step) for n, v in zip(P1_SPEED_SETS, speeds)]
    return Variable(name, terms, (speeds[0] - step, speeds[-1] + step))


def p1_hflc(
    *,
    batch_shape: Sequence[int] = (),
    speeds: Sequence[float] = (0.03, 0.09, 0.15, 0.21, 0.27),
    initial: str = "forward",
    front: tuple[float, float] = (0.40, 1.00),
    side: tuple[float, float] = (0.18, 0.36),
    bearing_peaks_deg: Sequence[float] = (-90.0, -50.0, -20.0, 0.0, 20.0, 50.0, 90.0),
    learn_mf: bool = False,
    learn_consequents: bool = False,
    dtype: torch.dtype = torch.float32,
) -> HierarchicalController:
    """P1's hierarchical fuzzy logic controller (HFLC).

    Obstacle avoidance (LFS, MFS, RFS; 27 rules), left and right wall following (LSF, LSB and
    RSF, RSB; 9 rules each) and goal seeking (bearing; 7 rules, P1 table 1, fixed), each with
    triangular sets, product t-norm and height defuzzification (P1 eq 1), fused by the context
    rules ``IF d1 LOW -> OA; IF d2 LOW -> LWF; IF d3 LOW -> RWF; IF d1, d2, d3 HIGH -> GS``.

    Args:
        batch_shape: population dims (P independent robots' controllers).
        speeds: wheel-speed set peaks VL, L, M, H, VH [m/s] (a choice: P1's figure 4a is not
            legible; evenly spaced below the 0.3 m/s top speed of the simulated P1 robot); the
            learned behaviours use VL..H.
        initial: starting consequents of OA, LWF, RWF: ``"forward"`` (M, M: forward at normal
            speed), ``"left"`` (L, M) or ``"right"`` (M, L) -- a slight bias, never zero speed.
        front, side: (A, B) of the front and side sensors [m] (P1: 40/100 cm and 18/36 cm).
        bearing_peaks_deg: the seven goal-bearing set peaks [deg] (a choice; figure 5 is not legible).
        learn_mf: the input sets of all four behaviours are parameters (ordered,
            constrained parametrisation), for fine-tuning by gradient (the context sets stay fixed).
        learn_consequents: every rule of all four behaviours gets a learnable crisp consequent
            (``consequent_values [*P, R_b, 2]`` m/s, initialised from the named sets' peaks, so the
            controller's output is unchanged at initialisation). P1's GA still writes set indices
            through :func:`set_learned_consequents_`, which then refreshes these values.

    With both flags off (the default) the controller has no parameters: P1's learner and
    trainer use it that way.

    Input ``x: [*P, *B, 8]`` in the order of :data:`P1_SENSORS`; output ``[*P, *B, 2]``
    (left, right) wheel speeds [m/s].
    """
    if initial not in ("forward", "left", "right"):
        raise ValueError(f"initial: {initial!r} is not one of 'forward', 'left', 'right'")
    if len(speeds) != 5 or any(b <= a for a, b in zip(speeds[:-1], speeds[1:])):
        raise ValueError(f"speeds: need 5 increasing values (VL, L, M, H, VH), got {list(speeds)}")
    if len(bearing_peaks_deg) != 7 or any(b <= a for a, b in zip(bearing_peaks_deg[:-1], bearing_peaks_deg[1:])):
        raise ValueError(f"bearing_peaks_deg: need 7 increasing values, got {list(bearing_peaks_deg)}")
    left, right = _speed_variable("left", speeds), _speed_variable("right", speeds)
    outputs = [left, right]
    start = {"forward": ("M", "M"), "left": ("L", "M"), "right": ("M", "L")}[initial]
    start_idx = [left.term_index(start[0]), right.term_index(start[1])]

    def learned(names: Sequence[str], a: float, b: float) -> FuzzyController:
        ins = [_low_med_high(n, a, b) for n in names]
        ant = full_grid([3] * len(ins))
        cons = torch.tensor(start_idx).expand(ant.shape[0], 2)
        return FuzzyController(
            ins, outputs, RuleBase(ant, consequents=cons), tnorm="product",
            defuzz="weighted_average", batch_shape=batch_shape, dtype=dtype,
            learn_mf=learn_mf, learn_consequents=learn_consequents,
        )

    pk = [math.radians(v) for v in bearing_peaks_deg]
    names = [row[0] for row in _P1_GOAL_TABLE]
    terms = [left_shoulder(names[0], pk[0], pk[1])]
    terms += [triangle(names[k], pk[k - 1], pk[k], pk[k + 1]) for k in range(1, 6)]
    terms += [right_shoulder(names[6], pk[5], pk[6])]
    bearing = Variable("bearing", terms, (-math.pi, math.pi))
    goal_text = "\n".join(f"IF bearing IS {s} THEN left IS {l} AND right IS {r}" for s, l, r in _P1_GOAL_TABLE)
    goal = FuzzyController(
        [bearing], outputs, goal_text, tnorm="product", defuzz="weighted_average",
        batch_shape=batch_shape, dtype=dtype, learn_mf=learn_mf, learn_consequents=learn_consequents,
    )
    behaviours = {
        name: learned(P1_BEHAVIOUR_SENSORS[name], *(front if name == "obstacle_avoidance" else side))
        for name in P1_LEARNED
    }
    behaviours["goal_seeking"] = goal
    inputs = {name: [P1_SENSORS.index(s) for s in P1_BEHAVIOUR_SENSORS[name]] for name in P1_BEHAVIOURS}

    def ctx(name: str, a: float, b: float) -> Variable:
        return Variable(name, [left_shoulder("LOW", a, b), right_shoulder("HIGH", a, b)], (0.0, max(5.0, 2 * b)))

    context_vars = [ctx("d1", *front), ctx("d2", *side), ctx("d3", *side)]
    context_rules = (
        "IF d1 IS LOW THEN behaviour IS obstacle_avoidance\n"
        "IF d2 IS LOW THEN behaviour IS left_wall_following\n"
        "IF d3 IS LOW THEN behaviour IS right_wall_following\n"
        "IF d1 IS HIGH AND d2 IS HIGH AND d3 IS HIGH THEN behaviour IS goal_seeking\n"
    )
    return HierarchicalController(
        behaviours, inputs, [inputs[n] for n in P1_LEARNED], context_vars, context_rules,
        context_tnorm="min", default=speeds[2],
    )


def set_learned_consequents_(hflc: HierarchicalController, cons: Tensor, mask: Tensor | None = None) -> None:
    """Write learned consequents into P1's HFLC in place.

    Args:
        hflc: an HFLC from :func:`p1_hflc` with ``batch_shape=(P,)``.
        cons: ``[P, R, 2]`` long (left, right) set indices of every rule, goal seeking included
            (its part is ignored: it is fixed), in the order of ``hflc.behaviour_names``.
        mask: ``[P]`` bool, the learners to write (default: all).
    """
    m = torch.ones(cons.shape[0], dtype=torch.bool, device=cons.device) if mask is None else mask
    for b, name in enumerate(hflc.behaviour_names):
        if name not in P1_LEARNED:
            continue
        lo, hi = hflc.rule_offsets[b], hflc.rule_offsets[b + 1]
        beh = hflc.behaviours[name]
        dst = beh.consequents
        dst.copy_(torch.where(m.view(-1, 1, 1), cons[:, lo:hi], dst))
        if beh.consequent_values is not None:  # learn_consequents: the crisp values follow the sets
            with torch.no_grad():
                beh.consequent_values.copy_(torch.where(m.view(-1, 1, 1), beh._peak_values(dst), beh.consequent_values))
