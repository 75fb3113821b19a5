"""The id vocabularies of the legged soccer simulator, each written once as a tuple of names.

An id is the name's position in its tuple. Everything else is derived from these tuples: the
:class:`~enum.IntEnum` next to each one (``Command.KICK == COMMANDS.index("kick")``), which the
Warp kernels use as compile-time constants (Warp inlines an ``IntEnum`` member as an integer
literal and hashes its value into the module's cache key, so editing a tuple recompiles the
kernels), the action sets of the env adapters, and the ranges checked by the configs.

=====================  =================  ======================================================
names                  enum               ids of
=====================  =================  ======================================================
:data:`COMMANDS`       :class:`Command`   walking commands (primitive actions, step-table rows)
:data:`HEAD_MODES`     :class:`HeadMode`  head modes (how the head pans while walking)
:data:`BEHAVIOURS`     :class:`Behaviour` scripted behaviours (behaviour-level actions)
:data:`FSM_STATES`     --                 states of P0's attacker FSM
:data:`FSM_PREDICATES` :class:`Predicate` predicates of the FSM's transition table
:data:`OBJECTS`        --                 objects of the local map (rows of ``local_map``)
=====================  =================  ======================================================

Pure Python: no torch, no Warp.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = [
    "COMMANDS",
    "Command",
    "HEAD_MODES",
    "HeadMode",
    "BEHAVIOURS",
    "Behaviour",
    "FSM_STATES",
    "FSM_PREDICATES",
    "Predicate",
    "OBJECTS",
    "NUM_OBJECTS",
    "NUM_LANDMARKS",
]


def _enum(name: str, names: tuple[str, ...]) -> type[IntEnum]:
    """An IntEnum whose members are the upper-cased names, valued by position."""
    return IntEnum(name, [(n.upper(), i) for i, n in enumerate(names)], module=__name__)


COMMANDS: tuple[str, ...] = (
    # P0's eight primitives (figure 2 is not legible; the choice written in papers/README.md)
    "forward",
    "backward",
    "left",  # sidestep left
    "right",  # sidestep right
    "turn_left",
    "turn_right",
    "forward_left",  # diagonal step
    "forward_right",  # diagonal step
    # the fast walk used to kick / dribble (P0 KB, P2 KB/DB), a kick, standing, standing up
    # after a fall (P0 SU), and combined steps that real Aibo gaits offer
    "fast_forward",  # fast walk (kick by walking, dribble)
    "kick",  # impulse on the ball if it is in the kick zone; the body does not move
    "stand",  # no motion
    "stand_up",  # one step of getting up after a fall
    "arc_left",  # forward while turning left
    "arc_right",
    "fast_arc_left",  # fast walk while turning (dribble steering)
    "fast_arc_right",
    "orbit_left",  # sidestep left while turning right: circles a point ~0.2 m ahead
    "orbit_right",
)
"""Walking commands; one primitive step runs one (its row of ``RobotConfig.step_table``)."""
Command = _enum("Command", COMMANDS)

HEAD_MODES: tuple[str, ...] = (
    "auto",  # track the ball while its CV >= perception.track_cv, else scan
    "scan",  # sweep between the pan limits
    "forward",  # look straight ahead
    "goal",  # track the target goal while its CV >= track_cv, else scan
)
"""Head modes (the ``head`` input of :meth:`~fuzzyrl.envs.legged.sim.SoccerSim.step`)."""
HeadMode = _enum("HeadMode", HEAD_MODES)

BEHAVIOURS: tuple[str, ...] = (
    "find_ball",  # P2 FB
    "chase_ball",  # P2 CB
    "align_with_goal",  # P2 AG, P0 AG
    "kick_ball",  # P2 KB
    "dribble_ball",  # P2 DB, P0 KB
    "look_for_ball",  # P0 LB
    "approach_ball",  # P0 AB
    "look_for_goal",  # P0 LG
    "backward_look",  # P0 BL
    "stand_up",  # P0 SU
)
"""Scripted behaviours (documented in :mod:`~fuzzyrl.envs.legged.behaviours`)."""
Behaviour = _enum("Behaviour", BEHAVIOURS)

FSM_STATES: tuple[str, ...] = ("SU", "LB", "AB", "LG", "AG", "KB", "BL")
"""States of P0's attacker FSM (P0 §3.3): stand up, look for ball, approach ball, look for goal,
align with goal, kick ball, backward look."""

FSM_PREDICATES: tuple[str, ...] = (
    "true",  # always
    "fallen",  # the robot is down
    "standing",
    "ball_seen",  # ball CV >= seen_cv (seen in the last step or so)
    "ball_lost",  # ball CV < lost_cv
    "ball_near",  # ball known, d <= near_d and |theta| <= near_a
    "ball_far",  # d > far_d
    "goal_known",  # target goal CV >= goal_cv
    "goal_unknown",
    "aligned",  # goal known, d <= aligned_d, |theta_ball| <= aligned_ba, |theta_goal - theta_ball| <= aligned_ga
    "misaligned",  # goal known and |theta_goal - theta_ball| > misaligned_ga
    "timeout",  # steps in the state >= timeout_steps
)
"""Predicates of the FSM's transition table (thresholds in :class:`~.behaviours.FSMConfig`)."""
Predicate = _enum("Predicate", FSM_PREDICATES)

OBJECTS: tuple[str, ...] = (
    "ball",
    "target_goal",
    "own_goal",
    "landmark_top_left",  # (-L/2, +W/2)
    "landmark_top_mid",  # (0, +W/2)
    "landmark_top_right",  # (+L/2, +W/2)
    "landmark_bottom_left",
    "landmark_bottom_mid",
    "landmark_bottom_right",
)
"""Objects of the local map, in row order (the kernels look at them in this order, one loop whose
body picks the kind's position and blob size by the row index)."""
NUM_OBJECTS = len(OBJECTS)
NUM_LANDMARKS = sum(o.startswith("landmark_") for o in OBJECTS)
assert OBJECTS[:3] == ("ball", "target_goal", "own_goal") and NUM_LANDMARKS == NUM_OBJECTS - 3
