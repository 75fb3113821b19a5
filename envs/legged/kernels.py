"""Warp kernels of the legged soccer simulator: one thread per field.

A field holds ``R = robots_per_field`` robots and one ball. The primitive step of a field
(:func:`field_step`) is one fused function, in this order:

1. per robot: command delay, falls, the walking step from the step table plus Gaussian noise,
   collision with walls, goal boxes and posts;
2. robot-robot separation (R > 1);
3. kicks (an impulse along the heading when the ball is in the kick zone) and pushes (a ball
   walked into is moved to contact and given the robot's normal speed times ``push_gain``);
4. the ball: constant rolling-friction deceleration, integrated in substeps, each swept against
   the walls, posts and robot bodies (a bounce keeps ``restitution`` of the normal speed; the
   goal-box net and the robots have their own, lower, restitution);
5. goal detection (ball fully over a goal line between the posts);
6. per robot: head pan, camera detection and the local map B(θ, d, s, CV), the P2 feature
   state, the overhead-monitor view and the reward.

Why one thread per field and not per robot: robots of a field share the ball, and running them
in one thread keeps every update race-free without atomics; with R = 1 it is one thread per
robot. Behaviour-level steps (:mod:`.kernels_behaviour`) loop over primitive steps inside the
thread until the field's feature state changes, so a temporally extended action is one launch.

All noise comes from :func:`fuzzyrl.envs.noise.noise_state` keyed on (seed, robot id, the
robot's step tick, stream), so a robot's noise does not depend on the batch size or device.
Warp user functions take scalars by value, so the RNG state is threaded through return values.

CPU performance notes (measured, see benchmarks/soccer_step.py): data-dependent branches that
differ from robot to robot mispredict (one CPU thread runs the robots in turn), so the
perception is written with selects; libm sincos/atan2 and Box-Muller were replaced by
polynomial/ziggurat versions (max errors 1.3e-7 and 1.7e-6 rad); the fused step is kept small
enough (no unrolling, separate Warp modules for the other kernels) for the C++ compiler to
inline it, since struct arguments are passed by value.
"""

from __future__ import annotations

import warp as wp

from fuzzyrl.warp_util import init

from ..noise import noise_state

init()
# Module options: no adjoints (nothing here is differentiated); no loop unrolling, which keeps
# the fused step small enough to be inlined; FMA contraction on CPU (Warp's CUDA build already
# fuses by default).
CPU_FLAGS = (wp.config.cpu_compiler_flags or "") + " -ffp-contract=fast"
wp.set_module_options({"enable_backward": False, "max_unroll": 1, "cpu_compiler_flags": CPU_FLAGS})

__all__ = [
    "Params",
    "BehaviourParams",
    "FSMParams",
    "SimState",
    "field_step",
    "step_kernel",
    "NUM_OBJECTS",
    "NUM_LANDMARKS",
]

# ---------------------------------------------------------------------------------------------
# constants (python ints mirrored as Warp constants)

NUM_LANDMARKS = 6
NUM_OBJECTS = 3 + NUM_LANDMARKS  # ball, target goal, own goal, six landmarks

CMD_FORWARD = wp.constant(0)
CMD_BACKWARD = wp.constant(1)
CMD_LEFT = wp.constant(2)
CMD_RIGHT = wp.constant(3)
CMD_TURN_LEFT = wp.constant(4)
CMD_TURN_RIGHT = wp.constant(5)
CMD_FAST_FORWARD = wp.constant(8)
CMD_KICK = wp.constant(9)
CMD_STAND = wp.constant(10)
CMD_STAND_UP = wp.constant(11)
CMD_ARC_LEFT = wp.constant(12)
CMD_ARC_RIGHT = wp.constant(13)
CMD_FAST_ARC_LEFT = wp.constant(14)
CMD_FAST_ARC_RIGHT = wp.constant(15)
CMD_ORBIT_LEFT = wp.constant(16)
CMD_ORBIT_RIGHT = wp.constant(17)

HEAD_AUTO = wp.constant(0)  # track the ball when its CV >= track_cv, else scan
HEAD_SCAN = wp.constant(1)
HEAD_FORWARD = wp.constant(2)
HEAD_GOAL = wp.constant(3)  # track the target goal when known, else scan

STREAM_MOTION = wp.constant(1)
STREAM_KICK = wp.constant(2)
STREAM_PERCEPTION = wp.constant(3)
STREAM_RESET = wp.constant(5)
STREAM_REFRESH = wp.constant(6)

# behaviour ids (see behaviours.py for names and documentation)
B_FIND_BALL = wp.constant(0)
B_CHASE_BALL = wp.constant(1)
B_ALIGN_WITH_GOAL = wp.constant(2)
B_KICK_BALL = wp.constant(3)
B_DRIBBLE_BALL = wp.constant(4)
B_LOOK_FOR_BALL = wp.constant(5)
B_APPROACH_BALL = wp.constant(6)
B_LOOK_FOR_GOAL = wp.constant(7)
B_BACKWARD_LOOK = wp.constant(8)
B_STAND_UP = wp.constant(9)

# FSM predicates (see behaviours.py: FSM_PREDICATES)
P_TRUE = wp.constant(0)
P_FALLEN = wp.constant(1)
P_STANDING = wp.constant(2)
P_BALL_SEEN = wp.constant(3)
P_BALL_LOST = wp.constant(4)
P_BALL_NEAR = wp.constant(5)
P_BALL_FAR = wp.constant(6)
P_GOAL_KNOWN = wp.constant(7)
P_GOAL_UNKNOWN = wp.constant(8)
P_ALIGNED = wp.constant(9)
P_MISALIGNED = wp.constant(10)
P_TIMEOUT = wp.constant(11)

PI = wp.constant(3.14159265358979)
TWO_PI = wp.constant(6.28318530717959)


# ---------------------------------------------------------------------------------------------
# parameter and state structs


@wp.struct
class Params:
    # field
    hl: float  # half length [m]
    hw: float  # half width [m]
    ghw: float  # goal half width [m]
    goal_h: float  # goal height [m]
    seg_a: wp.array(dtype=wp.vec4)  # (ax, ay, tx, ty): start point and unit tangent
    seg_n: wp.array(dtype=wp.vec4)  # (nx, ny, length, restitution): inward normal, length, bounce
    n_segs: int
    posts: wp.array(dtype=wp.vec3)  # (cx, cy, radius)
    n_posts: int
    post_r: float
    landmarks: wp.array(dtype=wp.vec2)
    lm_r: float
    lm_h: float
    px_ball: float  # blob area of the ball at 1 m [px²] (area = px_ball / d²)
    px_goal: float  # goal mouth area seen head-on at 1 m [px²] (area = px_goal cos(incidence) / d²)
    px_landmark: float  # landmark area at 1 m [px²]
    # robot
    robot_r: float
    step_time: float
    table: wp.array(dtype=wp.vec3)
    odo_table: wp.array(dtype=wp.vec4)  # per command: translation R(dθ/2)(dx, dy), cos dθ, sin dθ
    zig_k: wp.array(dtype=int)  # ziggurat tables (randn)
    zig_w: wp.array(dtype=float)
    zig_f: wp.array(dtype=float)
    n_cmd: int
    delay: int
    noise_rel: wp.vec3
    noise_abs: wp.vec3
    fall_prob: float
    standup_steps: int
    kick_speed: float
    kick_speed_noise: float
    kick_dir_noise: float
    kick_reach: float
    kick_half_angle: float
    push_gain: float
    # ball
    ball_r: float
    friction: float
    restitution: float
    robot_restitution: float
    substeps: int
    # perception
    focal: float  # [px]
    img_area: float  # [px²]
    min_px: float
    tan_half_fov: float
    pan_limit: float
    pan_speed: float
    track_cv: float
    cv_decay: float  # per step
    forget_cv: float
    bearing_noise: float
    dist_noise: float
    size_noise: float
    odometry: int
    # features
    found_cv: float
    near_d: float
    near_a: float
    goal_cv: float
    behind_d: float
    behind_a: float
    aligned_d: float
    aligned_a: float
    aligned_ba: float
    # rewards
    w_goal: float
    w_own: float
    w_dist: float
    w_angle: float
    w_step: float
    dense_abs: int
    # run
    noisy: int
    seed: int
    robots_per_field: int
    id_offset: int


@wp.struct
class BehaviourParams:
    known_cv: float
    face_angle: float
    turn_angle: float
    arc_angle: float
    fast_distance: float
    approach_stop: float
    orbit_radius: float
    orbit_slack: float
    align_tol: float
    center_angle: float
    goal_refresh_cv: float
    kick_distance: float
    kick_angle: float
    kick_align: float
    dribble_turn: float
    dribble_steer: float
    dribble_behind: float
    dribble_lateral: float
    goal_beyond: float
    contact: float
    scan_steps: int
    backward_steps: int


@wp.struct
class FSMParams:
    seen_cv: float
    lost_cv: float
    near_d: float
    near_a: float
    far_d: float
    goal_cv: float
    aligned_d: float
    aligned_ba: float
    aligned_ga: float
    misaligned_ga: float
    timeout_steps: int
    transitions: wp.array(dtype=wp.vec3i)  # (from state or -1 for any, predicate, to state)
    n_transitions: int
    state_behaviour: wp.array(dtype=int)


@wp.struct
class SimState:
    cmd: wp.array(dtype=int)  # [N] commanded walking command (input)
    head_cmd: wp.array(dtype=int)  # [N] head mode (input)
    pose: wp.array(dtype=wp.vec3)  # [N] (x, y, theta)
    ball_pos: wp.array(dtype=wp.vec2)  # [F]
    ball_vel: wp.array(dtype=wp.vec2)  # [F]
    cmd_buf: wp.array2d(dtype=int)  # [N, max(delay, 1)]
    exec_cmd: wp.array(dtype=int)  # [N] command executed this step
    fallen: wp.array(dtype=int)  # [N] stand-up steps still needed
    pan: wp.array(dtype=float)  # [N] head pan [rad]
    scan_dir: wp.array(dtype=float)  # [N] +-1
    rec: wp.array2d(dtype=wp.vec4)  # [N, O] internal record (u, v, s, cv), robot frame
    lmap: wp.array2d(dtype=wp.vec4)  # [N, O] local map (theta, d, s, cv)
    odo: wp.array(dtype=wp.vec4)  # [N] odometry of this tick: nominal (tx, ty, cos, sin) of the step
    rvel: wp.array(dtype=wp.vec2)  # [N] robot velocity this tick [m/s]
    tick: wp.array(dtype=int)  # [N] steps since creation (noise key)
    t: wp.array(dtype=int)  # [N] steps in this episode
    episode: wp.array(dtype=int)  # [N] episodes started (reset noise key)
    goal: wp.array(dtype=int)  # [F] latched: +1 ball in the +x goal, -1 in the -x goal
    scored: wp.array(dtype=int)  # [F] goal event of this step
    goal_t: wp.array(dtype=int)  # [F] episode step at which the latched goal was scored
    feature: wp.array(dtype=int)  # [N] P2 feature state 0..15
    monitor: wp.array2d(dtype=float)  # [N, 7] robot x, y, theta, ball x, y, vx, vy
    prev_dist: wp.array(dtype=float)  # [N]
    prev_angle: wp.array(dtype=float)  # [N]
    reward: wp.array(dtype=float)  # [N] reward of this step
    attack: wp.array(dtype=int)  # [N] +1 attacks the +x goal, -1 the -x goal
    beh_steps: wp.array(dtype=int)  # [N] steps since the running behaviour started
    feat0: wp.array(dtype=int)  # [N] scratch: feature state at a behaviour's start


# ---------------------------------------------------------------------------------------------
# small maths


@wp.func
def wrap(a: float):
    """Angle wrapped to [-pi, pi)."""
    return a - TWO_PI * wp.floor((a + PI) / TWO_PI)


@wp.func
def fast_atan2(y: float, x: float):
    """atan2 from an odd degree-11 polynomial on [0, 1]; max error 1.7e-6 rad.

    Branch-free (selects) with an Estrin-scheme polynomial: this runs for every object of every
    robot, and its latency, not its operation count, is what costs on a CPU."""
    ax = wp.abs(x)
    ay = wp.abs(y)
    swap = ay > ax
    mx = wp.where(swap, ay, ax)
    mn = wp.where(swap, ax, ay)
    a = mn / (mx + 1.0e-30)
    s = a * a
    s2 = s * s
    lo = (0.99997726 - 0.33262347 * s) + s2 * (0.19354346 - 0.11643287 * s)
    hi = 0.05265332 - 0.01172120 * s
    r = a * (lo + (s2 * s2) * hi)
    r = wp.where(swap, 1.57079633 - r, r)
    r = wp.where(x < 0.0, PI - r, r)
    return wp.where(y < 0.0, -r, r)


@wp.func
def fast_sincos(a: float):
    """(sin a, cos a): Cody-Waite reduction to [-pi/4, pi/4] and Cephes polynomials, branch-free;
    error <= 1.3e-7 for |a| <= 10 (libm sincosf was a sixth of the step's time)."""
    k = wp.floor(a * 0.636619772 + 0.5)
    r = (a - k * 1.5703125) - k * 4.83826795e-4
    z = r * r
    sr = r + r * z * (-1.6666654611e-1 + z * (8.3321608736e-3 + z * (-1.9515295891e-4)))
    cr = 1.0 - 0.5 * z + z * z * (4.166664568298827e-2 + z * (-1.388731625493765e-3 + z * 2.443315711809948e-5))
    q = int(k)
    odd = (q & 1) != 0
    # quadrant q: sin = +-(cr if q odd else sr), cos = +-(sr if q odd else cr); signs by
    # arithmetic, as nested selects compiled to unpredictable branches
    ss = float(1 - 2 * ((q >> 1) & 1))
    cs = float(1 - 2 * (((q + 1) >> 1) & 1))
    return ss * wp.where(odd, cr, sr), cs * wp.where(odd, sr, cr)


@wp.func
def randn(state: wp.uint32, p: Params):
    """One standard normal and the advanced RNG state: Marsaglia & Tsang's ziggurat (128 layers,
    tables in Params). About 97 % of draws take the fast path (one random int, a table lookup, a
    multiply); it replaced Box-Muller, whose log and sincos were a quarter of a noisy step."""
    hz = wp.randi(state)
    iz = hz & 127
    x = float(hz) * p.zig_w[iz]
    if wp.abs(hz) >= p.zig_k[iz]:
        done = bool(False)  # noqa: UP018 (a Warp dynamic variable)
        for _t in range(32):
            if not done:
                if iz == 0:
                    # the tail beyond r = 3.442620 (Marsaglia's exponential rejection)
                    for _u in range(32):
                        if not done:
                            xx = -wp.log(wp.max(wp.randf(state), 1.0e-12)) * 0.2904764
                            yy = -wp.log(wp.max(wp.randf(state), 1.0e-12))
                            if yy + yy >= xx * xx:
                                x = wp.where(hz > 0, 3.442620 + xx, -3.442620 - xx)
                                done = True
                    done = True
                else:
                    u = wp.randf(state)
                    if p.zig_f[iz] + u * (p.zig_f[iz - 1] - p.zig_f[iz]) < wp.exp(-0.5 * x * x):
                        done = True
                    else:
                        hz = wp.randi(state)
                        iz = hz & 127
                        x = float(hz) * p.zig_w[iz]
                        if wp.abs(hz) < p.zig_k[iz]:
                            done = True
    return x, state


@wp.func
def randf_(state: wp.uint32):
    """A uniform [0, 1) number and the advanced RNG state."""
    u = wp.randf(state)
    return u, state


@wp.func
def to_robot(rel: wp.vec2, c: float, s: float):
    """World-frame offset -> robot frame (heading with cos c, sin s)."""
    return wp.vec2(c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1])


# ---------------------------------------------------------------------------------------------
# static geometry: walls (segments with inward normals) and posts (circles)


@wp.func
def push_out(pos: wp.vec2, radius: float, p: Params):
    """Move a disc of ``radius`` out of every wall and post it overlaps.

    Walls are one-sided (inward normals), so a centre that got past a wall line is pushed back
    in, not out. The side walls are a clamp; near an end, that end's five walls and two posts
    (segments 2..6 or 7..11, posts 0..1 or 2..3 of :func:`~.model.field_segments`) are checked
    twice. Random walks spend half their time against a wall, so this path matters."""
    if wp.abs(pos[0]) <= p.hl - radius - p.post_r and wp.abs(pos[1]) <= p.hw - radius:
        return pos  # interior: nothing can touch
    q = wp.vec2(pos[0], wp.clamp(pos[1], radius - p.hw, p.hw - radius))
    if wp.abs(q[0]) > p.hl - radius - p.post_r:
        k0 = wp.where(q[0] > 0.0, 2, 7)
        c0 = wp.where(q[0] > 0.0, 0, 2)
        again = bool(True)  # noqa: UP018 (a Warp dynamic variable)
        for _it in range(2):
            if again:  # a second pass only if the first one moved the disc (corners, posts)
                again = bool(False)  # noqa: UP018 (a Warp dynamic variable)
                for k in range(k0, k0 + 5):
                    sa = p.seg_a[k]
                    sn = p.seg_n[k]
                    a = wp.vec2(sa[0], sa[1])
                    lam = wp.dot(q - a, wp.vec2(sa[2], sa[3]))
                    if lam >= 0.0 and lam <= sn[2]:
                        n = wp.vec2(sn[0], sn[1])
                        sd = wp.dot(q - a, n)
                        if sd < radius and sd > -radius:
                            q = q + n * (radius - sd)
                            again = bool(True)  # noqa: UP018 (a Warp dynamic variable)
                for k in range(c0, c0 + 2):
                    c3 = p.posts[k]
                    m = q - wp.vec2(c3[0], c3[1])
                    rr = c3[2] + radius
                    d2 = wp.dot(m, m)
                    if d2 < rr * rr:
                        d = wp.sqrt(d2)
                        if d > 1.0e-9:
                            q = wp.vec2(c3[0], c3[1]) + m * (rr / d)
                            again = bool(True)  # noqa: UP018 (a Warp dynamic variable)
    return q


@wp.func
def circle_hit(pos: wp.vec2, disp: wp.vec2, c: wp.vec2, rr: float):
    """Time t in [0, 1] (2: none) at which pos + t disp reaches distance rr from c, moving in."""
    m = pos - c
    b = wp.dot(m, disp)
    t = float(2.0)  # noqa: UP018 (a Warp dynamic variable)
    if b < 0.0:
        cc = wp.dot(m, m) - rr * rr
        if cc <= 0.0:
            t = 0.0
        else:
            aa = wp.dot(disp, disp)
            disc = b * b - aa * cc
            if disc >= 0.0:
                t = (-b - wp.sqrt(disc)) / aa
    return t


@wp.func
def robots_hit(pos: wp.vec2, disp: wp.vec2, f: int, p: Params, s: SimState):
    """Earliest contact of the ball with a robot body of field f: (t or 2, robot centre)."""
    best = float(2.0)  # noqa: UP018 (a Warp dynamic variable)
    cb = wp.vec2(0.0, 0.0)
    rr = p.robot_r + p.ball_r
    for r in range(p.robots_per_field):
        q = s.pose[f * p.robots_per_field + r]
        c = wp.vec2(q[0], q[1])
        t = circle_hit(pos, disp, c, rr)
        if t < best:
            best = t
            cb = c
    return best, cb


@wp.func
def first_hit(pos: wp.vec2, disp: wp.vec2, r: float, f: int, p: Params, s: SimState):
    """Earliest contact of a ball of radius r moving pos -> pos + disp with a wall, a post or a
    robot of field f: (t in [0, 1] or 2, normal, restitution of what it hits)."""
    best, cr = robots_hit(pos, disp, f, p, s)
    nb = wp.vec2(0.0, 0.0)
    eb = p.robot_restitution
    if best <= 1.0:
        hr = pos + disp * best - cr
        nb = hr / wp.max(wp.length(hr), 1.0e-9)
    for k in range(p.n_segs):
        sa = p.seg_a[k]
        sn = p.seg_n[k]
        n = wp.vec2(sn[0], sn[1])
        dn = wp.dot(disp, n)
        if dn < 0.0:
            a = wp.vec2(sa[0], sa[1])
            sd = wp.dot(pos - a, n)
            if sd > -r:
                t = float(0.0)  # noqa: UP018 (a Warp dynamic variable)
                if sd > r:
                    t = (sd - r) / (-dn)
                if t < best:
                    lam = wp.dot(pos + disp * t - a, wp.vec2(sa[2], sa[3]))
                    if lam >= 0.0 and lam <= sn[2]:
                        best = t
                        nb = n
                        eb = sn[3]
    for k in range(p.n_posts):
        c3 = p.posts[k]
        c = wp.vec2(c3[0], c3[1])
        t = circle_hit(pos, disp, c, c3[2] + r)
        if t < best:
            best = t
            hit = pos + disp * t - c
            nb = hit / wp.max(wp.length(hit), 1.0e-9)
            eb = p.restitution
    return best, nb, eb


@wp.func
def ball_substep(pos: wp.vec2, vel: wp.vec2, h: float, f: int, p: Params, s: SimState):
    """Advance the ball of field f by h seconds: exact constant deceleration, bounces swept
    against walls, posts and the (now still) robot bodies."""
    speed = wp.length(vel)
    if speed <= 0.0:
        return pos, vel
    dirv = vel / speed
    dist = speed * h - 0.5 * p.friction * h * h
    new_speed = speed - p.friction * h
    if new_speed <= 0.0:
        dist = speed * speed / (2.0 * p.friction)
        new_speed = 0.0
    end = pos + dirv * dist
    lx = p.hl - p.ball_r - p.post_r
    ly = p.hw - p.ball_r
    if wp.abs(pos[0]) <= lx and wp.abs(pos[1]) <= ly and wp.abs(end[0]) <= lx and wp.abs(end[1]) <= ly:
        tr, _c = robots_hit(pos, end - pos, f, p, s)
        if tr > 1.0:
            return end, dirv * new_speed  # no wall, post or robot in the way
    q = pos
    remaining = dist
    scale = float(1.0)  # noqa: UP018 (a Warp dynamic variable)
    for _b in range(4):
        if remaining > 0.0:
            disp = dirv * remaining
            t, n, e = first_hit(q, disp, p.ball_r, f, p, s)
            if t > 1.0:
                q = q + disp
                remaining = 0.0
            else:
                q = q + disp * t
                dn = wp.dot(dirv, n)
                nd = dirv - (1.0 + e) * dn * n
                k = wp.length(nd)
                if k < 1.0e-6:
                    remaining = 0.0
                    scale = 0.0
                else:
                    dirv = nd / k
                    remaining = remaining * (1.0 - t) * k
                    scale = scale * k
    return q, dirv * (new_speed * scale)


# ---------------------------------------------------------------------------------------------
# perception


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
    and combined into one test, so that the only data-dependent branch is "visible"."""
    u = c * rel[0] + sn * rel[1]
    v = -sn * rel[0] + c * rel[1]
    uc = cp * u + sp * v
    vc = -sp * u + cp * v
    d2 = u * u + v * v + 1.0e-12
    big = kpx - p.min_px * d2
    if goal:
        big = kpx * wp.abs(rel[0]) - p.min_px * d2 * wp.sqrt(d2)
    fov = p.tan_half_fov * uc - wp.abs(vc)
    margin = wp.where(uc < fov, uc, fov)  # min without NaN handling
    margin = wp.where(big < margin, big, margin)
    out = r
    if margin > 0.0 and seeing:
        d = wp.sqrt(d2)
        px = kpx / d2
        if goal:
            px = px * wp.abs(rel[0]) / d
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
    tr = odometry(s.rec[i, wp.where(mode == HEAD_GOAL, 1, 0)], odo, decay, p.forget_cv)
    track = ((mode == HEAD_AUTO or mode == HEAD_GOAL) and tr[3] >= p.track_cv) or mode == HEAD_FORWARD
    target = wp.where(mode == HEAD_FORWARD, 0.0, wp.clamp(fast_atan2(tr[1], tr[0]), -p.pan_limit, p.pan_limit))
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
    # one loop per object kind, so that no loop body branches on the kind; each record is
    # written back with its polar form B(theta, d, s, CV) (zero for never-seen objects)
    r, rng = detect(odometry(s.rec[i, 0], odo, decay, p.forget_cv), s.ball_pos[f] - xy, c, sn, cp, sp, p.px_ball, False, seeing, rng, p)
    store(i, 0, r, s)
    for o in range(1, 3):
        w = wp.vec2(wp.where(o == 1, hx, -hx), 0.0)
        r, rng = detect(odometry(s.rec[i, o], odo, decay, p.forget_cv), w - xy, c, sn, cp, sp, p.px_goal, True, seeing, rng, p)
        store(i, o, r, s)
    for o in range(3, NUM_OBJECTS):
        r, rng = detect(odometry(s.rec[i, o], odo, decay, p.forget_cv), p.landmarks[o - 3] - xy, c, sn, cp, sp, p.px_landmark, False, seeing, rng, p)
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


# ---------------------------------------------------------------------------------------------
# the primitive step of one field


@wp.func
def field_step(f: int, p: Params, s: SimState):
    R = p.robots_per_field
    base = f * R
    # 1. robots walk
    for r in range(R):
        i = base + r
        tick = s.tick[i]
        new = wp.clamp(s.cmd[i], 0, p.n_cmd - 1)
        ex = new
        if p.delay > 0:
            ex = s.cmd_buf[i, 0]
            for k in range(p.delay - 1):
                s.cmd_buf[i, k] = s.cmd_buf[i, k + 1]
            s.cmd_buf[i, p.delay - 1] = new
        rng = noise_state(p.seed, i + p.id_offset, tick, STREAM_MOTION)
        fallen = s.fallen[i]
        if fallen == 0 and p.noisy != 0 and p.fall_prob > 0.0:
            u, rng = randf_(rng)
            if u < p.fall_prob:
                fallen = p.standup_steps
        mv = ex
        if fallen > 0:
            if ex == CMD_STAND_UP:
                fallen = fallen - 1
            mv = CMD_STAND
        s.fallen[i] = fallen
        s.exec_cmd[i] = ex
        step = p.table[mv]
        s.odo[i] = p.odo_table[mv]
        q = s.pose[i]
        d = step
        if p.noisy != 0 and wp.length_sq(step) > 0.0:
            n0, rng = randn(rng, p)
            n1, rng = randn(rng, p)
            n2, rng = randn(rng, p)
            d = wp.vec3(
                step[0] + n0 * (p.noise_rel[0] * wp.abs(step[0]) + p.noise_abs[0]),
                step[1] + n1 * (p.noise_rel[1] * wp.abs(step[1]) + p.noise_abs[1]),
                step[2] + n2 * (p.noise_rel[2] * wp.abs(step[2]) + p.noise_abs[2]),
            )
        mid = q[2] + 0.5 * d[2]
        sm, cm = fast_sincos(mid)
        xy = wp.vec2(q[0] + d[0] * cm - d[1] * sm, q[1] + d[0] * sm + d[1] * cm)
        xy = push_out(xy, p.robot_r, p)
        s.pose[i] = wp.vec3(xy[0], xy[1], wrap(q[2] + d[2]))
        s.rvel[i] = (xy - wp.vec2(q[0], q[1])) / p.step_time
    # 2. robots of a field do not overlap
    if R > 1:
        for a in range(R):
            for b in range(a + 1, R):
                qa = s.pose[base + a]
                qb = s.pose[base + b]
                m = wp.vec2(qb[0] - qa[0], qb[1] - qa[1])
                dist = wp.length(m)
                if dist < 2.0 * p.robot_r and dist > 1.0e-9:
                    corr = m * (0.5 * (2.0 * p.robot_r - dist) / dist)
                    pa = push_out(wp.vec2(qa[0], qa[1]) - corr, p.robot_r, p)
                    pb = push_out(wp.vec2(qb[0], qb[1]) + corr, p.robot_r, p)
                    s.pose[base + a] = wp.vec3(pa[0], pa[1], qa[2])
                    s.pose[base + b] = wp.vec3(pb[0], pb[1], qb[2])
    # 3. kicks and pushes
    bp = s.ball_pos[f]
    bv = s.ball_vel[f]
    contact = p.robot_r + p.ball_r
    for r in range(R):
        i = base + r
        q = s.pose[i]
        rp = wp.vec2(q[0], q[1])
        if s.exec_cmd[i] == CMD_KICK and s.fallen[i] == 0:
            sn, c = fast_sincos(q[2])
            uv = to_robot(bp - rp, c, sn)
            if wp.length(uv) <= contact + p.kick_reach and wp.abs(fast_atan2(uv[1], uv[0])) <= p.kick_half_angle:
                speed = p.kick_speed
                ang = q[2]
                if p.noisy != 0:
                    rk = noise_state(p.seed, i + p.id_offset, s.tick[i], STREAM_KICK)
                    nk0, rk = randn(rk, p)
                    nk1, rk = randn(rk, p)
                    speed = wp.max(speed * (1.0 + p.kick_speed_noise * nk0), 0.0)
                    ang = ang + p.kick_dir_noise * nk1
                sa, ca = fast_sincos(ang)
                bv = wp.vec2(speed * ca, speed * sa)
        delta = bp - rp
        dist = wp.length(delta)
        if dist < contact:
            sq, cq = fast_sincos(q[2])
            n = wp.vec2(cq, sq)
            if dist > 1.0e-9:
                n = delta / dist
            bp = rp + n * contact
            vn = wp.dot(s.rvel[i], n) * p.push_gain
            bvn = wp.dot(bv, n)
            if vn > bvn:
                bv = bv + (vn - bvn) * n
            # a ball pinned against a wall stops the robot instead
            bq = push_out(bp, p.ball_r, p)
            if wp.length_sq(bq - bp) > 0.0:
                bp = bq
                m = bp - rp
                dm = wp.length(m)
                if dm < contact and dm > 1.0e-9:
                    rp2 = push_out(bp - m * (contact / dm), p.robot_r, p)
                    s.pose[i] = wp.vec3(rp2[0], rp2[1], q[2])
    # 4. the ball rolls
    h = p.step_time / float(p.substeps)
    for _k in range(p.substeps):
        bp, bv = ball_substep(bp, bv, h, f, p, s)
    s.ball_pos[f] = bp
    s.ball_vel[f] = bv
    # 5. goals: the whole ball over the goal line, between the posts
    scored = 0
    if s.goal[f] == 0 and wp.abs(bp[1]) < p.ghw:
        if bp[0] > p.hl + p.ball_r:
            scored = 1
        elif bp[0] < -(p.hl + p.ball_r):
            scored = -1
        s.goal[f] = scored
        if scored != 0:
            s.goal_t[f] = s.t[base] + 1
    s.scored[f] = scored
    # 6. perception, features, monitor, reward
    for r in range(R):
        i = base + r
        tick = s.tick[i]
        odo = wp.where(p.odometry != 0, s.odo[i], wp.vec4(0.0, 0.0, 1.0, 0.0))
        perceive(i, f, odo, p.cv_decay, tick, STREAM_PERCEPTION, True, p, s)
        finish_robot(i, f, scored, True, p, s)
        s.tick[i] = tick + 1
        s.t[i] = s.t[i] + 1


@wp.kernel
def step_kernel(p: Params, s: SimState):
    """One primitive step of every field (one thread per field)."""
    field_step(wp.tid(), p, s)
