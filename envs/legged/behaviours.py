"""Scripted soccer behaviours (P0, P2) and P0's attacker finite-state machine, batched.

Each behaviour maps the robot's local map (ball and target-goal records B(θ, d, s, CV)) to a
walking command and a head mode; they run inside Warp kernels (:mod:`.kernels_behaviour`), one
thread per robot, so a behaviour-level step of thousands of fields is one launch.

=================  ===================================================================
name               what it does
=================  ===================================================================
find_ball          P2 FB: head sweeps, then the body turns toward the side the ball
                   was last seen on; once found, turns to face it
chase_ball         P2 CB: head tracks the ball; turn / arc / walk / fast-walk to it
align_with_goal    P2 AG, P0 AG: walk up to the ball, then circle around it (sidestep
                   while turning) until the target goal is behind it; looks for the goal
                   with the head when the goal's certainty runs low
kick_ball          P2 KB: get the ball into the kick zone with the goal behind it, kick
dribble_ball       P2 DB, P0 KB: get onto the goal-ball line behind the ball, then
                   fast-walk along it (each push sends the ball toward the goal)
look_for_ball      P0 LB: the same search as find_ball (stand while the head sweeps,
                   then turn), under P0's name
approach_ball      P0 AB: walk to the ball and stop close to it, facing it
look_for_goal      P0 LG: head looks for the target goal; keeps the ball close by
                   circling around it toward the goal's remembered side
backward_look      P0 BL: step back a few steps while the head searches
stand_up           P0 SU: stand up after a fall, else stand
=================  ===================================================================

A behaviour's id is its position in :data:`~.ids.BEHAVIOURS` (the order of this table).
Every behaviour decides on the local map *predicted* past the robot's pending commands (the
command delay would otherwise make it overshoot), and stands up first if the robot is down.

The attacker FSM (P0 §3.3, figure 3 not legible) has states SU, LB, AB, LG, AG, KB, BL. Its
transition table is data: rows ``(from, predicate, to)`` in priority order (``from = "any"``
matches every state); each tick the first row whose ``from`` matches and whose predicate holds
fires. Predicates read the local map with the thresholds of :class:`FSMConfig`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import torch

from fuzzyrl.config import ConfigError, check_range

from .ids import BEHAVIOURS, FSM_PREDICATES, FSM_STATES, HEAD_MODES  # noqa: F401  (re-exported)

__all__ = [
    "P2_BEHAVIOURS",
    "P0_BEHAVIOURS",
    "DEFAULT_TRANSITIONS",
    "BehaviourConfig",
    "FSMConfig",
    "AttackerFSM",
    "behaviour_ids",
]

P2_BEHAVIOURS: tuple[str, ...] = ("find_ball", "chase_ball", "align_with_goal", "kick_ball", "dribble_ball")
"""P2's five behaviours FB, CB, AG, KB, DB (the behaviour-level action set, in this order)."""
P0_BEHAVIOURS: tuple[str, ...] = (
    "stand_up", "look_for_ball", "approach_ball", "look_for_goal", "align_with_goal", "dribble_ball", "backward_look",
)
"""P0's attacker behaviours SU, LB, AB, LG, AG, KB (fast-walk kick = dribble_ball), BL."""


def behaviour_ids(names: Sequence[str]) -> list[int]:
    """Ids of behaviour names (clear error on an unknown one)."""
    out = []
    for n in names:
        if n not in BEHAVIOURS:
            raise ConfigError(f"behaviour {n!r} is not one of {', '.join(BEHAVIOURS)}")
        out.append(BEHAVIOURS.index(n))
    return out


@dataclass
class BehaviourConfig:
    """Thresholds of the scripted behaviours (distances in m, angles in rad)."""

    known_cv: float = 0.2
    """an object with CV >= known_cv is used from memory; below it, it is searched for"""
    face_angle: float = 0.2
    """find/approach stop turning when |ball bearing| <= face_angle"""
    turn_angle: float = 0.5
    """walking behaviours turn in place when |bearing| > turn_angle"""
    arc_angle: float = 0.15
    """... arc (walk while turning) when |bearing| > arc_angle, else walk straight"""
    fast_distance: float = 0.8
    """chase with the fast walk when the ball is farther than this"""
    approach_stop: float = 0.25
    """approach_ball stops at this ball distance"""
    orbit_radius: float = 0.2
    """distance kept from the ball while circling around it (matches orbit_left/right)"""
    orbit_slack: float = 0.06
    """tolerance around orbit_radius before walking closer or backing off"""
    align_tol: float = 0.12
    """aligned when |goal bearing - ball bearing| <= align_tol"""
    center_angle: float = 0.15
    """the ball counts as centred when |ball bearing| <= center_angle"""
    goal_refresh_cv: float = 0.5
    """align_with_goal looks at the goal with the head when its CV drops below this"""
    kick_distance: float = 0.2
    """kick_ball kicks when the ball is this close ..."""
    kick_angle: float = 0.3
    """... within this bearing ..."""
    kick_align: float = 0.25
    """... and |goal bearing - ball bearing| <= kick_align (if the goal is known)"""
    dribble_turn: float = 0.5
    """dribble turns in place to regain the ball beyond this bearing"""
    dribble_steer: float = 0.1
    """dribble walks straight while |steer| <= dribble_steer"""
    dribble_behind: float = 0.25
    """dribble first walks to a point this far behind the ball on the goal-ball line [m]"""
    dribble_lateral: float = 0.04
    """dribble pushes once the robot is this close to the goal-ball line [m]"""
    goal_beyond: float = 0.3
    """dribble aims at a point this far behind the goal mouth [m]"""
    scan_steps: int = 9
    """searching (ball or goal unknown): the head sweeps this many steps before the body turns"""
    backward_steps: int = 6
    """backward_look steps back this many steps"""

    def __post_init__(self):
        for k in ("known_cv", "goal_refresh_cv"):
            check_range(f"behaviour.{k}", getattr(self, k), 0.0, 1.0)
        for k in ("face_angle", "turn_angle", "arc_angle", "align_tol", "center_angle", "kick_angle", "kick_align", "dribble_turn", "dribble_steer"):
            check_range(f"behaviour.{k}", getattr(self, k), 0.0, math.pi)
        for k in ("fast_distance", "approach_stop", "orbit_radius", "orbit_slack", "kick_distance", "dribble_behind", "dribble_lateral", "goal_beyond"):
            check_range(f"behaviour.{k}", getattr(self, k), 0.0, 100.0)
        check_range("behaviour.scan_steps", self.scan_steps, 0, 10000)
        check_range("behaviour.backward_steps", self.backward_steps, 0, 10000)

    def params(self, contact: float):
        """The Warp :class:`~fuzzyrl.envs.legged.kernels_structs.BehaviourParams` struct; ``contact`` is
        the robot-ball contact distance R + r [m]."""
        from .kernels_structs import BehaviourParams

        bp = BehaviourParams()
        for k, v in self.__dict__.items():
            setattr(bp, k, v)
        bp.contact = contact
        return bp


DEFAULT_TRANSITIONS: tuple[tuple[str, str, str], ...] = (
    ("any", "fallen", "SU"),
    ("SU", "standing", "LB"),
    ("LB", "ball_seen", "AB"),
    ("AB", "ball_lost", "BL"),
    ("AB", "ball_near", "LG"),
    ("LG", "ball_lost", "BL"),
    ("LG", "ball_far", "AB"),
    ("LG", "goal_known", "AG"),
    ("AG", "ball_lost", "BL"),
    ("AG", "ball_far", "AB"),
    ("AG", "goal_unknown", "LG"),
    ("AG", "aligned", "KB"),
    ("KB", "ball_lost", "BL"),
    ("KB", "ball_far", "AB"),
    ("KB", "misaligned", "AG"),
    ("BL", "ball_seen", "AB"),
    ("BL", "timeout", "LB"),
)
"""P0's attacker FSM (papers/README.md choice): LB→AB when the ball is seen, AB→LG when near,
LG→AG when the goal is seen, AG→KB when ball and goal line up, back to BL when the ball is lost,
BL→LB when not re-found, any→SU on a fall."""


@dataclass
class FSMConfig:
    """P0's attacker FSM: predicate thresholds, transition table and state behaviours."""

    seen_cv: float = 0.9
    """ball_seen: ball CV >= seen_cv"""
    lost_cv: float = 0.3
    """ball_lost: ball CV < lost_cv"""
    near_distance: float = 0.3
    """ball_near: d <= near_distance [m] ..."""
    near_angle: float = 0.4
    """... and |theta| <= near_angle [rad]"""
    far_distance: float = 0.6
    """ball_far: d > far_distance [m] (hysteresis against ball_near)"""
    goal_cv: float = 0.2
    """goal_known: target goal CV >= goal_cv"""
    aligned_distance: float = 0.3
    """aligned: ball d <= aligned_distance [m] ..."""
    aligned_ball_angle: float = 0.25
    """... |ball theta| <= aligned_ball_angle ..."""
    aligned_goal_angle: float = 0.2
    """... |goal theta - ball theta| <= aligned_goal_angle [rad]"""
    misaligned_goal_angle: float = 0.5
    """misaligned: |goal theta - ball theta| > misaligned_goal_angle [rad]"""
    timeout_steps: int = 8
    """timeout: steps spent in the current state"""
    transitions: list[list[str]] = field(default_factory=lambda: [list(t) for t in DEFAULT_TRANSITIONS])
    """rows [from state or 'any', predicate, to state], first match wins"""
    state_behaviours: list[str] = field(default_factory=lambda: list(P0_BEHAVIOURS))
    """behaviour run in each state, in FSM_STATES order (SU, LB, AB, LG, AG, KB, BL)"""
    initial_state: str = "LB"
    """state after a reset (P0: the robot first goes into LB)"""

    def __post_init__(self):
        for k in ("seen_cv", "lost_cv", "goal_cv"):
            check_range(f"fsm.{k}", getattr(self, k), 0.0, 1.0)
        for k in ("near_distance", "far_distance", "aligned_distance"):
            check_range(f"fsm.{k}", getattr(self, k), 0.0, 100.0)
        for k in ("near_angle", "aligned_ball_angle", "aligned_goal_angle", "misaligned_goal_angle"):
            check_range(f"fsm.{k}", getattr(self, k), 0.0, math.pi)
        check_range("fsm.timeout_steps", self.timeout_steps, 0, 10**9)
        for k, row in enumerate(self.transitions):
            if len(row) != 3:
                raise ConfigError(f"fsm.transitions[{k}]: needs [from, predicate, to], got {row!r}")
            src, pred, dst = row
            if src != "any" and src not in FSM_STATES:
                raise ConfigError(f"fsm.transitions[{k}]: from {src!r} is not 'any' or one of {', '.join(FSM_STATES)}")
            if pred not in FSM_PREDICATES:
                raise ConfigError(f"fsm.transitions[{k}]: predicate {pred!r} is not one of {', '.join(FSM_PREDICATES)}")
            if dst not in FSM_STATES:
                raise ConfigError(f"fsm.transitions[{k}]: to {dst!r} is not one of {', '.join(FSM_STATES)}")
        if len(self.state_behaviours) != len(FSM_STATES):
            raise ConfigError(f"fsm.state_behaviours: needs {len(FSM_STATES)} names (one per state), got {len(self.state_behaviours)}")
        behaviour_ids(self.state_behaviours)
        if self.initial_state not in FSM_STATES:
            raise ConfigError(f"fsm.initial_state: {self.initial_state!r} is not one of {', '.join(FSM_STATES)}")

    def params(self, device):
        """The Warp FSMParams struct and the tensors its arrays alias (keep them alive)."""
        import warp as wp

        from fuzzyrl.warp_util import view

        from .kernels_structs import FSMParams

        table = torch.tensor(
            [[-1 if s == "any" else FSM_STATES.index(s), FSM_PREDICATES.index(p), FSM_STATES.index(d)] for s, p, d in self.transitions],
            dtype=torch.int32,
            device=device,
        ).reshape(-1, 3)
        sb = torch.tensor(behaviour_ids(self.state_behaviours), dtype=torch.int32, device=device)
        fp = FSMParams()
        fp.seen_cv = self.seen_cv
        fp.lost_cv = self.lost_cv
        fp.near_d = self.near_distance
        fp.near_a = self.near_angle
        fp.far_d = self.far_distance
        fp.goal_cv = self.goal_cv
        fp.aligned_d = self.aligned_distance
        fp.aligned_ba = self.aligned_ball_angle
        fp.aligned_ga = self.aligned_goal_angle
        fp.misaligned_ga = self.misaligned_goal_angle
        fp.timeout_steps = self.timeout_steps
        fp.transitions = view(table, wp.vec3i)
        fp.n_transitions = int(table.shape[0])
        fp.state_behaviour = view(sb)
        return fp, (table, sb)


class AttackerFSM:
    """P0's attacker finite-state machine over the scripted behaviours, for every robot of a sim.

    >>> from fuzzyrl.envs.legged import SoccerSim, p0_config
    >>> sim = SoccerSim(p0_config(), num_fields=64)
    >>> sim.reset(start="p0")
    >>> fsm = AttackerFSM(sim)
    >>> out = fsm.run(max_steps=2000)
    >>> out["scored"].shape, out["steps"].shape
    (torch.Size([64]), torch.Size([64]))

    Attributes:
        state: [N] int32 FSM state index into :data:`FSM_STATES`.
        state_steps: [N] int32 ticks spent in the current state.
        behaviour: [N] int32 behaviour run at the last tick (index into :data:`BEHAVIOURS`).
    """

    def __init__(self, sim, config: FSMConfig | None = None):
        import warp as wp

        self.sim = sim
        self.config = config or FSMConfig()
        dev = sim.device
        N = sim.num_robots
        self.state = torch.full((N,), FSM_STATES.index(self.config.initial_state), dtype=torch.int32, device=dev)
        self.state_steps = torch.zeros(N, dtype=torch.int32, device=dev)
        self.behaviour = torch.zeros(N, dtype=torch.int32, device=dev)
        self._fp, self._keep = self.config.params(dev)
        from fuzzyrl.warp_util import view

        self._views = (view(self.state), view(self.state_steps), view(self.behaviour))
        from .kernels_behaviour import fsm_kernel

        self._cmd = wp.launch(
            fsm_kernel,
            dim=N,
            inputs=[sim._p, sim._bp, self._fp, sim._s, *self._views],
            device=sim._wp_device,
            record_cmd=True,
        )

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Put the masked robots [N] (all if None) back into the initial state."""
        init = FSM_STATES.index(self.config.initial_state)
        if mask is None:
            self.state.fill_(init)
            self.state_steps.zero_()
        else:
            mask = mask.to(self.state.device, torch.bool)
            self.state.masked_fill_(mask, init)
            self.state_steps.masked_fill_(mask, 0)

    def act(self) -> None:
        """One FSM tick: transitions from the current local map, then the state's behaviour
        writes the sim's control buffers (command and head mode); call ``sim.step()`` next."""
        self._cmd.launch(stream=self.sim._stream)

    def run(self, max_steps: int | None = None, *, record: bool = False, check_every: int = 50) -> dict:
        """Run FSM ticks and primitive steps until every field has a goal or ``max_steps``.

        Args:
            max_steps: primitive steps at most (default: the sim's episode limit).
            record: also return the trajectories.
            check_every: test for "all fields done" every this many steps (a device sync).

        Returns:
            dict with ``scored`` [N] bool (the robot's target goal was scored), ``own_goal`` [N]
            bool, ``steps`` [N] int (primitive steps to the goal, -1 if none), and with
            ``record``: ``robot`` [T+1, N, 3], ``ball`` [T+1, F, 2], ``fsm_state`` [T+1, N].
        """
        sim = self.sim
        max_steps = sim.config.max_steps if max_steps is None else int(max_steps)
        traj_r, traj_b, traj_s = [], [], []
        if record:
            traj_r.append(sim.state.pose.clone())
            traj_b.append(sim.state.ball_pos.clone())
            traj_s.append(self.state.clone())
        for k in range(max_steps):
            self.act()
            sim.step()
            if record:
                traj_r.append(sim.state.pose.clone())
                traj_b.append(sim.state.ball_pos.clone())
                traj_s.append(self.state.clone())
            if (k + 1) % check_every == 0 and bool((sim.state.goal != 0).all()):
                break
        goal = sim.goal_for_robot()
        out = {
            "scored": goal > 0,
            "own_goal": goal < 0,
            "steps": torch.where(goal != 0, sim.goal_steps(), torch.full_like(sim.goal_steps(), -1)),
        }
        if record:
            out["robot"] = torch.stack(traj_r)
            out["ball"] = torch.stack(traj_b)
            out["fsm_state"] = torch.stack(traj_s)
        return out
