"""Warp kernels of the scripted behaviours and P0's attacker FSM (see :mod:`.behaviours`).

A separate Warp module from :mod:`.kernels` on purpose: :func:`~.kernels.field_step` is then called
from one kernel per module, so the C++ compiler inlines it (a by-value struct copy per call cost
a third of the primitive step when it was not).
"""

from __future__ import annotations

import warp as wp

from .ids import Behaviour, Command, HeadMode, Predicate
from .kernels import field_step
from .kernels_maths import fast_atan2, fast_sincos, wrap
from .kernels_structs import MODULE_OPTIONS, BehaviourParams, FSMParams, Params, SimState

# the same options as .kernels: field_step must compile to the same arithmetic in every module
wp.set_module_options(MODULE_OPTIONS)

__all__ = ["behaviour_kernel", "behaviour_step_kernel", "fsm_kernel", "behaviour_command"]

# ---------------------------------------------------------------------------------------------
# scripted behaviours: local map -> (walking command, head mode)


@wp.func
def predict(r: wp.vec4, i: int, p: Params, s: SimState):
    """Local-map record r = (θ, d, s, CV) of robot i as it will be once its pending (delayed)
    commands have run: the scripted behaviours decide on this, so the one-step command delay
    does not make them overshoot. Never-seen records (CV = 0) are returned as they are."""
    if r[3] <= 0.0:
        return r
    sa, ca = fast_sincos(r[0])
    u = r[1] * ca
    v = r[1] * sa
    for k in range(p.delay):
        odo = p.odo_table[s.cmd_buf[i, k]]
        ux = u - odo[0]
        uy = v - odo[1]
        u = odo[2] * ux + odo[3] * uy
        v = -odo[3] * ux + odo[2] * uy
    return wp.vec4(fast_atan2(v, u), wp.sqrt(u * u + v * v), r[2], r[3])


@wp.func
def turn_toward(a: float):
    if a >= 0.0:
        return Command.TURN_LEFT
    return Command.TURN_RIGHT


@wp.func
def b_face(a: float, bp: BehaviourParams):
    """Turn in place until the bearing a is within face_angle."""
    if wp.abs(a) > bp.face_angle:
        return turn_toward(a)
    return Command.STAND


@wp.func
def b_search(b: wp.vec4, steps: int, bp: BehaviourParams):
    """Ball not known: stand while the head sweeps (scan_steps), then turn in place toward the
    side the ball was last seen on with the head forward (a scanning head would co-rotate with
    the body and sweep slowly). Returns (command, head mode)."""
    if steps < bp.scan_steps:
        return Command.STAND, HeadMode.SCAN
    return turn_toward(b[0]), HeadMode.FORWARD


@wp.func
def b_walk_to(a: float, d: float, bp: BehaviourParams):
    """Walk toward a point at bearing a, distance d (turn, arc, walk, fast walk)."""
    if wp.abs(a) > bp.turn_angle:
        return turn_toward(a)
    if wp.abs(a) > bp.arc_angle:
        if a > 0.0:
            return Command.ARC_LEFT
        return Command.ARC_RIGHT
    if d > bp.fast_distance:
        return Command.FAST_FORWARD
    return Command.FORWARD


@wp.func
def b_orbit(e: float):
    """Circle around the ball in front so that the goal-minus-ball bearing e shrinks
    (orbit_right turns the body left, which lowers every far bearing)."""
    if e > 0.0:
        return Command.ORBIT_RIGHT
    return Command.ORBIT_LEFT


@wp.func
def b_align(b: wp.vec4, g: wp.vec4, bp: BehaviourParams):
    """AG: get behind the ball on the ball-goal line, facing the goal: walk up to the ball,
    then circle around it at orbit_radius until goal and ball bearings agree."""
    a = b[0]
    d = b[1]
    if wp.abs(a) > 2.0 * bp.center_angle:
        return turn_toward(a)
    if d > bp.orbit_radius + bp.orbit_slack:
        return b_walk_to(a, d, bp)
    if d < bp.orbit_radius - bp.orbit_slack:
        return Command.BACKWARD
    e = wrap(g[0] - a)
    if g[3] < bp.known_cv:
        if g[3] > 0.0:
            return b_orbit(e)
        return Command.ORBIT_LEFT
    if wp.abs(e) > bp.align_tol:
        return b_orbit(e)
    if wp.abs(a) > bp.center_angle:
        return turn_toward(a)
    return Command.STAND


@wp.func
def b_kick(b: wp.vec4, g: wp.vec4, bp: BehaviourParams):
    """KB (P2): kick when the ball is in the kick zone with the goal behind it; else align
    first, then creep up to the ball with small steps."""
    a = b[0]
    d = b[1]
    e = float(0.0)  # noqa: UP018 (a Warp dynamic variable)
    if g[3] >= bp.known_cv:
        e = wrap(g[0] - a)
    if d <= bp.kick_distance and wp.abs(a) <= bp.kick_angle and wp.abs(e) <= bp.kick_align:
        return Command.KICK
    if wp.abs(a) > bp.turn_angle:
        return turn_toward(a)
    if wp.abs(e) > bp.kick_align:
        return b_align(b, g, bp)
    if d > 2.0 * bp.kick_distance:
        return b_walk_to(a, d, bp)
    if a > bp.center_angle:
        return Command.LEFT
    if a < -bp.center_angle:
        return Command.RIGHT
    return Command.FORWARD


@wp.func
def b_dribble(b: wp.vec4, g: wp.vec4, bp: BehaviourParams):
    """DB (P2) and KB (P0): fast walk into the ball along the goal-ball line.

    A push sends the ball along the line of centres, so the robot first gets onto the line
    behind the ball (walking to a point dribble_behind behind it, or sidestepping the last few
    centimetres), then fast-walks along the line toward the goal. From beside or in front of
    the ball it goes around it as align_with_goal does. Without a known goal it just pushes.
    The goal point is taken goal_beyond metres behind the mouth."""
    a = b[0]
    if wp.abs(a) > bp.dribble_turn:
        return turn_toward(a)
    if g[3] < bp.known_cv:
        return b_push(a, bp)
    sb, cb = fast_sincos(b[0])
    sg, cg = fast_sincos(g[0])
    bx = b[1] * cb
    by = b[1] * sb
    # aim past the goal mouth (by goal_beyond, along the robot's view of it), so that a ball on
    # the goal line still has a "toward the goal" direction
    gd = g[1] + bp.goal_beyond
    gx = gd * cg - bx
    gy = gd * sg - by
    gl = wp.max(wp.sqrt(gx * gx + gy * gy), 1.0e-6)
    ux = gx / gl
    uy = gy / gl
    along = -(bx * ux + by * uy)  # robot position along the line from the ball (< 0: behind)
    lat = uy * bx - ux * by  # robot's offset from the line, > 0 on its left
    if along > -bp.contact:
        return b_align(b, g, bp)
    if wp.abs(lat) > bp.dribble_lateral:
        if b[1] > bp.dribble_behind + bp.orbit_slack:
            px = bx - bp.dribble_behind * ux
            py = by - bp.dribble_behind * uy
            return b_walk_to(fast_atan2(py, px), wp.sqrt(px * px + py * py), bp)
        hu = fast_atan2(uy, ux)
        if wp.abs(hu) > bp.turn_angle:
            return turn_toward(hu)
        if lat > 0.0:
            return Command.RIGHT
        return Command.LEFT
    return b_push(fast_atan2(uy, ux), bp)


@wp.func
def b_push(heading: float, bp: BehaviourParams):
    """Fast walk steering toward the bearing ``heading``."""
    if heading > bp.dribble_steer:
        return Command.FAST_ARC_LEFT
    if heading < -bp.dribble_steer:
        return Command.FAST_ARC_RIGHT
    return Command.FAST_FORWARD


@wp.func
def behaviour_command(beh: int, b: wp.vec4, g: wp.vec4, steps: int, fallen: int, bp: BehaviourParams):
    """(walking command, head mode) of behaviour ``beh`` from the (predicted) ball and
    target-goal records b, g = (θ, d, s, CV); ``steps`` counts ticks since it started."""
    if fallen > 0:
        return Command.STAND_UP, HeadMode.FORWARD
    known = b[3] >= bp.known_cv
    head = HeadMode.AUTO
    cmd = Command.STAND
    if beh == Behaviour.STAND_UP:
        cmd = Command.STAND
    elif beh == Behaviour.BACKWARD_LOOK:
        if steps < bp.backward_steps:
            cmd = Command.BACKWARD
    elif beh == Behaviour.LOOK_FOR_GOAL:
        head = HeadMode.GOAL
        if g[3] >= bp.known_cv:
            if known:
                cmd = b_face(b[0], bp)
        elif not known:
            cmd, _h = b_search(b, steps, bp)
        elif b[1] > bp.orbit_radius + bp.orbit_slack or wp.abs(b[0]) > bp.turn_angle:
            cmd = b_walk_to(b[0], b[1], bp)
        elif steps >= bp.scan_steps:
            cmd = Command.ORBIT_LEFT  # never seen: any way round
            if g[3] > 0.0:
                cmd = b_orbit(wrap(g[0] - b[0]))  # toward the goal's remembered side
    elif not known:
        cmd, head = b_search(b, steps, bp)
    elif beh == Behaviour.FIND_BALL or beh == Behaviour.LOOK_FOR_BALL:
        cmd = b_face(b[0], bp)
    elif beh == Behaviour.CHASE_BALL:
        cmd = b_walk_to(b[0], b[1], bp)
    elif beh == Behaviour.APPROACH_BALL:
        if b[1] <= bp.approach_stop:
            cmd = b_face(b[0], bp)
        else:
            cmd = b_walk_to(b[0], b[1], bp)
    elif beh == Behaviour.ALIGN_WITH_GOAL:
        if g[3] < bp.goal_refresh_cv:
            head = HeadMode.GOAL
        cmd = b_align(b, g, bp)
    elif beh == Behaviour.KICK_BALL:
        cmd = b_kick(b, g, bp)
    elif beh == Behaviour.DRIBBLE_BALL:
        cmd = b_dribble(b, g, bp)
    return cmd, head


@wp.func
def robot_command(i: int, beh: int, p: Params, bp: BehaviourParams, s: SimState):
    """Behaviour ``beh`` of robot i on its predicted local map (writes nothing)."""
    b = predict(s.lmap[i, 0], i, p, s)
    g = predict(s.lmap[i, 1], i, p, s)
    return behaviour_command(beh, b, g, s.beh_steps[i], s.fallen[i], bp)


@wp.kernel
def behaviour_kernel(p: Params, bp: BehaviourParams, s: SimState, beh: wp.array(dtype=int)):
    """Commands of the scripted behaviours ``beh`` [N] from the current local map (no stepping)."""
    i = wp.tid()
    cmd, head = robot_command(i, beh[i], p, bp, s)
    s.cmd[i] = cmd
    s.head_cmd[i] = head
    s.beh_steps[i] = s.beh_steps[i] + 1


@wp.kernel
def behaviour_step_kernel(
    p: Params,
    bp: BehaviourParams,
    s: SimState,
    beh: wp.array(dtype=int),
    max_k: int,
    max_t: int,
    steps_out: wp.array(dtype=int),
    reward_sum: wp.array(dtype=float),
):
    """A temporally extended action: run behaviour beh[i] until the field's feature state changes,
    a goal, the episode limit ``max_t`` or ``max_k`` primitive steps; report the steps and the
    summed reward."""
    f = wp.tid()
    R = p.robots_per_field
    base = f * R
    for r in range(R):
        i = base + r
        s.feat0[i] = s.feature[i]
        s.beh_steps[i] = 0
        reward_sum[i] = 0.0
    k = int(0)  # noqa: UP018 (a Warp dynamic variable)
    done = bool(s.goal[f] != 0 or s.t[base] >= max_t)
    while not done and k < max_k:
        for r in range(R):
            i = base + r
            cmd, head = robot_command(i, beh[i], p, bp, s)
            s.cmd[i] = cmd
            s.head_cmd[i] = head
        field_step(f, p, s)
        k += 1
        changed = bool(False)  # noqa: UP018 (a Warp dynamic variable)
        for r in range(R):
            i = base + r
            reward_sum[i] = reward_sum[i] + s.reward[i]
            s.beh_steps[i] = s.beh_steps[i] + 1
            if s.feature[i] != s.feat0[i]:
                changed = True
        done = changed or s.goal[f] != 0 or s.t[base] >= max_t
    for r in range(R):
        steps_out[base + r] = k


# ---------------------------------------------------------------------------------------------
# P0's attacker finite-state machine


@wp.func
def fsm_predicate(pred: int, b: wp.vec4, g: wp.vec4, fallen: int, steps: int, fp: FSMParams):
    e = wrap(g[0] - b[0])
    goal_known = g[3] >= fp.goal_cv
    res = False
    if pred == Predicate.TRUE:
        res = True
    elif pred == Predicate.FALLEN:
        res = fallen > 0
    elif pred == Predicate.STANDING:
        res = fallen == 0
    elif pred == Predicate.BALL_SEEN:
        res = b[3] >= fp.seen_cv
    elif pred == Predicate.BALL_LOST:
        res = b[3] < fp.lost_cv
    elif pred == Predicate.BALL_NEAR:
        res = b[3] >= fp.lost_cv and b[1] <= fp.near_d and wp.abs(b[0]) <= fp.near_a
    elif pred == Predicate.BALL_FAR:
        res = b[1] > fp.far_d
    elif pred == Predicate.GOAL_KNOWN:
        res = goal_known
    elif pred == Predicate.GOAL_UNKNOWN:
        res = not goal_known
    elif pred == Predicate.ALIGNED:
        res = goal_known and b[1] <= fp.aligned_d and wp.abs(b[0]) <= fp.aligned_ba and wp.abs(e) <= fp.aligned_ga
    elif pred == Predicate.MISALIGNED:
        res = goal_known and wp.abs(e) > fp.misaligned_ga
    elif pred == Predicate.TIMEOUT:
        res = steps >= fp.timeout_steps
    return res


@wp.kernel
def fsm_kernel(
    p: Params,
    bp: BehaviourParams,
    fp: FSMParams,
    s: SimState,
    state: wp.array(dtype=int),
    state_steps: wp.array(dtype=int),
    beh_out: wp.array(dtype=int),
):
    """One FSM tick per robot: the first matching transition fires, then the state's behaviour
    writes the robot's command and head mode."""
    i = wp.tid()
    st = state[i]
    steps = state_steps[i]
    b = s.lmap[i, 0]
    g = s.lmap[i, 1]
    fallen = s.fallen[i]
    for k in range(fp.n_transitions):
        tr = fp.transitions[k]
        if (tr[0] == st or tr[0] < 0) and tr[2] != st:
            if fsm_predicate(tr[1], b, g, fallen, steps, fp):
                st = tr[2]
                steps = 0
                break
    beh = fp.state_behaviour[st]
    cmd, head = behaviour_command(beh, predict(b, i, p, s), predict(g, i, p, s), steps, fallen, bp)
    s.cmd[i] = cmd
    s.head_cmd[i] = head
    state[i] = st
    state_steps[i] = steps + 1
    beh_out[i] = beh
