"""Perception of the legged soccer robots (Warp functions only): head pan, camera detection and
the local map B(θ, d, s, CV) (P0 §2.2), then the P2 feature state, the overhead-monitor row and
the reward of each robot.

Written nearly branch-free: on a CPU one thread handles many robots in turn, and a branch that
differs from robot to robot ("is object o visible / known") mispredicts; only the noise of a
visible object is behind a branch.
"""

from __future__ import annotations

import warp as wp

from ..noise import noise_state
from .ids import NUM_OBJECTS, HeadMode
from .kernels_maths import PI, fast_atan2, fast_sincos, randn, wrap
from .kernels_structs import MODULE_OPTIONS, Params, SimState

wp.set_module_options(MODULE_OPTIONS)

__all__ = ["odometry", "detect", "store", "perceive", "feature_state", "finish_robot"]


@wp.func
def odometry(r: wp.vec4, odo: wp.vec4, decay: float, forget: float):
    """A remembered record moved by the robot's step odo = (tx, ty, cos, sin); CV decays, and
    below ``forget`` the record is forgotten (CV 0; this also keeps CVs out of denormals)."""
    ux = r[0] - odo[0]
    uy = r[1] - odo[1]
    cv = r[3] * decay
    return wp.vec4(odo[2] * ux + odo[3] * uy, -odo[3] * ux + odo[2] * uy, r[2], wp.where(cv < forget, 0.0, cv))


@wp.func
def detect(
    r: wp.vec4,
    rel: wp.vec2,
    c: float,
    sn: float,
    cp: float,
    sp: float,
    kpx: float,
    goal: bool,
    seeing: bool,
    rng: wp.uint32,
    p: Params,
):
    """Record r of one object after looking: a (noisy) measurement if the object is seen.

    rel: world offset robot -> object; (c, sn): heading cos/sin; (cp, sp): head pan cos/sin;
    kpx: the object's blob area at 1 m (area = kpx / d², or kpx |dx| / d³ for a goal mouth seen
    obliquely). Seen = centre in the horizontal FOV and area >= min_px, tested without dividing
    and combined into one test, so that the only data-dependent branch is "visible" (``goal`` is
    a select, not a branch: :func:`perceive` calls this once, in one loop over all objects)."""
    u = c * rel[0] + sn * rel[1]
    v = -sn * rel[0] + c * rel[1]
    uc = cp * u + sp * v
    vc = -sp * u + cp * v
    d2 = u * u + v * v + 1.0e-12
    big = wp.where(goal, kpx * wp.abs(rel[0]) - p.min_px * d2 * wp.sqrt(d2), kpx - p.min_px * d2)
    fov = p.tan_half_fov * uc - wp.abs(vc)
    margin = wp.where(uc < fov, uc, fov)  # min without NaN handling
    margin = wp.where(big < margin, big, margin)
    out = r
    if margin > 0.0 and seeing:
        d = wp.sqrt(d2)
        px = kpx / d2
        px = wp.where(goal, px * wp.abs(rel[0]) / d, px)
        ru = u
        rv = v
        pm = wp.min(px, p.img_area)
        if p.noisy != 0:
            nb, rng = randn(rng, p)
            nd, rng = randn(rng, p)
            ns, rng = randn(rng, p)
            k = wp.max(1.0 + p.dist_noise * nd, 1.0e-3 / d)
            sb, cb = fast_sincos(p.bearing_noise * nb)
            ru = k * (u * cb - v * sb)
            rv = k * (v * cb + u * sb)
            pm = wp.max(pm * (1.0 + p.size_noise * ns), 0.0)
        out = wp.vec4(ru, rv, pm, 1.0)
    return out, rng


@wp.func
def store(i: int, o: int, r: wp.vec4, s: SimState):
    """Write record r = (u, v, s, cv) and its local-map form (theta, d, s, cv), branch-free."""
    s.rec[i, o] = r
    known = wp.where(r[3] > 0.0, 1.0, 0.0)
    s.lmap[i, o] = wp.vec4(fast_atan2(r[1], r[0]), wp.sqrt(r[0] * r[0] + r[1] * r[1]), r[2], r[3]) * known


@wp.func
def perceive(i: int, f: int, odo: wp.vec4, decay: float, tick: int, stream: int, move_head: bool, p: Params, s: SimState):
    """Odometry and CV decay of the local map, head pan, detection; writes rec and lmap of robot i.

    odo = (tx, ty, cos dθ, sin dθ) is the robot's nominal step (identity: (0, 0, 1, 0));
    ``move_head`` False looks with the head where it is (resets and teleports).
    Written nearly branch-free: on a CPU one thread handles many robots in turn, and a branch
    on "is object o visible / known" mispredicts for almost every robot. Only the noise of a
    visible object is behind a branch.
    """
    # 1. head pan: track the ball (or the goal) while it is known well enough, else scan
    mode = s.head_cmd[i]
    pan = s.pan[i]
    sd = s.scan_dir[i]
    tr = odometry(s.rec[i, wp.where(mode == HeadMode.GOAL, 1, 0)], odo, decay, p.forget_cv)
    track = ((mode == HeadMode.AUTO or mode == HeadMode.GOAL) and tr[3] >= p.track_cv) or mode == HeadMode.FORWARD
    target = wp.where(mode == HeadMode.FORWARD, 0.0, wp.clamp(fast_atan2(tr[1], tr[0]), -p.pan_limit, p.pan_limit))
    if not move_head:
        pan = pan
    elif track:
        pan = pan + wp.clamp(target - pan, -p.pan_speed, p.pan_speed)
    else:
        pan = pan + sd * p.pan_speed
        if pan >= p.pan_limit:
            pan = p.pan_limit
            sd = -1.0
        if pan <= -p.pan_limit:
            pan = -p.pan_limit
            sd = 1.0
    s.pan[i] = pan
    s.scan_dir[i] = sd
    # 2. per object: remembered record moved by odometry, replaced by a measurement when the
    #    object's centre is in the camera's horizontal FOV and its blob has >= min_px pixels
    q = s.pose[i]
    xy = wp.vec2(q[0], q[1])
    sn, c = fast_sincos(q[2])
    sp, cp = fast_sincos(pan)
    hx = float(s.attack[i]) * p.hl
    seeing = s.fallen[i] == 0
    rng = noise_state(p.seed, i + p.id_offset, tick, stream)
    ball = s.ball_pos[f]
    # one loop over the objects (ball, own/opponent goal, landmarks), the kind chosen by selects:
    # one inlined detect() instead of three: the perception kernel holds 100 registers a CUDA
    # thread instead of 199 (sm_90, benchmarks/cuda_resources.py): the split step 1.3x on an H100;
    # each record is written back with its polar form
    # B(theta, d, s, CV) (zero for never-seen objects)
    for o in range(NUM_OBJECTS):
        lm = p.landmarks[wp.max(o - 3, 0)]
        w = wp.where(o == 0, ball, wp.where(o == 1, wp.vec2(hx, 0.0), wp.where(o == 2, wp.vec2(-hx, 0.0), lm)))
        kpx = wp.where(o == 0, p.px_ball, wp.where(o < 3, p.px_goal, p.px_landmark))
        r, rng = detect(odometry(s.rec[i, o], odo, decay, p.forget_cv), w - xy, c, sn, cp, sp, kpx, o == 1 or o == 2, seeing, rng, p)
        store(i, o, r, s)


@wp.func
def feature_state(b: wp.vec4, g: wp.vec4, p: Params):
    """P2 feature state 8·p1 + 4·p2 + 2·p3 + p4 from the ball and target-goal records."""
    p1 = b[3] >= p.found_cv
    p2 = p1 and b[1] <= p.near_d and wp.abs(b[0]) <= p.near_a
    diff = wp.abs(wrap(g[0] - b[0]))
    p3 = p1 and g[3] >= p.goal_cv and b[1] <= p.behind_d and diff <= p.behind_a
    p4 = p3 and b[1] <= p.aligned_d and diff <= p.aligned_a and wp.abs(b[0]) <= p.aligned_ba
    return wp.where(p1, 8, 0) + wp.where(p2, 4, 0) + wp.where(p3, 2, 0) + wp.where(p4, 1, 0)


@wp.func
def finish_robot(i: int, f: int, scored: int, with_reward: bool, p: Params, s: SimState):
    """Feature state, monitor row, dense/task reward of robot i after its perception."""
    b = s.lmap[i, 0]
    s.feature[i] = feature_state(b, s.lmap[i, 1], p)
    q = s.pose[i]
    bp = s.ball_pos[f]
    bv = s.ball_vel[f]
    s.monitor[i, 0] = q[0]
    s.monitor[i, 1] = q[1]
    s.monitor[i, 2] = q[2]
    s.monitor[i, 3] = bp[0]
    s.monitor[i, 4] = bp[1]
    s.monitor[i, 5] = bv[0]
    s.monitor[i, 6] = bv[1]
    dist = wp.length(bp - wp.vec2(q[0], q[1]))
    angle = wp.where(b[3] >= p.found_cv, wp.abs(b[0]), PI)
    rew = float(0.0)  # noqa: UP018 (a Warp dynamic variable)
    if with_reward:
        task = wp.where(scored == 0, 0.0, wp.where(scored == s.attack[i], p.w_goal, p.w_own))
        dense = p.w_dist * (s.prev_dist[i] - dist) + p.w_angle * (s.prev_angle[i] - angle)
        if p.dense_abs != 0:
            dense = -(p.w_dist * dist + p.w_angle * angle)
        rew = p.w_step + task + dense
    s.reward[i] = rew
    s.prev_dist[i] = dist
    s.prev_angle[i] = angle
