"""Warp kernels of the wheeled-robot simulator: one fused step (motion, collision, sensing).

One thread per robot. A step is:

1. **Motion.** Wheel speeds (clipped to the limit, NaN -> 0, optional keyed Gaussian noise)
   give ``v = (vl + vr) / 2`` and ``w = (vr - vl) / track``. The exact arc over ``dt`` is a turn
   by ``a = w dt`` and a chord of length ``v dt sinc(a / 2)`` along heading ``theta + a / 2``
   (the "rotate, translate, rotate" form of the odometry motion model).
2. **Collision, no tunnelling.** *Disc*: the centre sweeps the chord and stops at the first time
   of impact with any wall's capsule of radius ``r + skin`` (analytic: two offset lines and two
   end circles per wall), so no speed can jump a wall; on contact the whole step is cut to that
   fraction (translation and turn) and the bumper is set. Only the walls that the last sensing
   pass listed as near this very pose are tested when the move is short enough; otherwise all.
   *Rectangle*: rotate by ``a / 2``, translate, rotate by ``a / 2``; each phase has an exact
   time of impact (corners against walls and wall ends against edges, on lines for the
   translation and on circles for the rotations) and the step stops at the first contact. A
   robot already within ``skin`` of a wall may move away from it but not closer.
3. **Sensing** at the new pose: every ray against every wall of the robot's map, walls in the
   outer loop and rays in the inner loop (a loop over local arrays that the compiler
   vectorises), in the body frame. The rays are split into up to four clusters of similar
   direction (P1: front, left, right), each padded to a multiple of 4; a cluster is only tested
   against walls whose bounding box touches the box its rays can reach. A sensor's reading is
   the minimum over its rays, plus keyed noise, clipped to ``[0, max_range]``. The IR beacon
   gives bearing and distance to the goal (optionally blocked by walls).
4. **Bookkeeping**: odometry, bumper, collision count, escape test (goal disc, exit boxes),
   step and tick counters.

Noise is keyed on (seed, robot id, tick, stream) through :func:`fuzzyrl.envs.noise.noise_state`,
so robot ``i`` draws the same numbers in a batch of 8 or of 4096, on CPU or CUDA.

Kernels are specialised at compile time on the footprint and the ray clusters, built on first
use by :func:`step_kernel` and cached (in memory, and by Warp on disk).
"""

from __future__ import annotations

import functools
import math

import warp as wp

from fuzzyrl.warp_util import init

from ..noise import noise_state

__all__ = [
    "step_kernel",
    "reset_kernel",
    "ray_clusters",
    "padded_rays",
    "normal_table",
    "STREAM_MOTION",
    "STREAM_SENSE",
    "SKIN",
]

init()

BIG = wp.constant(1.0e30)
TWO_PI = wp.constant(2.0 * math.pi)
PI = wp.constant(math.pi)

STREAM_MOTION = 0
STREAM_SENSE = 1
STREAM_BEACON = 2
STREAM_SENSE_RESET = 3
STREAM_RESET = 4

SKIN = 1.0e-4
"""Contact distance (m): a move stops this far from a wall, so float round-off cannot cross it."""

_S_MOTION = wp.constant(STREAM_MOTION)
_S_SENSE = wp.constant(STREAM_SENSE)
_S_BEACON = wp.constant(STREAM_BEACON)
_S_SENSE_RESET = wp.constant(STREAM_SENSE_RESET)
_S_RESET = wp.constant(STREAM_RESET)


MAX_CLUSTERS = 4
CLUSTER_PAD = 4
CLUSTER_GAP = math.radians(15.0)


def ray_clusters(angles: list[float]) -> list[list[int]]:
    """Split rays (body-frame ``angles``, rad) into at most 4 groups of similar direction.

    The cuts go into the largest angular gaps wider than 15 degrees (P1's sonars give front,
    left and right); without such gaps (a dense scan) the rays are cut into 4 equal arcs; while
    there are fewer than 4 groups, the largest one (if at least 16 rays) is halved by angle.
    Returns the ray indices of each group, in the original order within a group.
    """
    n = len(angles)
    if n == 0:
        return [[]]
    wrapped = [math.atan2(math.sin(a), math.cos(a)) for a in angles]
    order = sorted(range(n), key=lambda i: wrapped[i])
    if n < 2 * CLUSTER_PAD:
        return [sorted(order)]
    gaps = []  # gap after sorted position k (circular)
    for k in range(n):
        a = wrapped[order[k]]
        b = wrapped[order[(k + 1) % n]] + (2 * math.pi if k == n - 1 else 0.0)
        gaps.append((b - a, k))
    big = sorted((g for g in gaps if g[0] > CLUSTER_GAP), reverse=True)[:MAX_CLUSTERS]
    if big:
        cuts = sorted(k for _, k in big)
    else:
        cuts = [(n * q) // MAX_CLUSTERS - 1 for q in range(1, MAX_CLUSTERS + 1)]
    groups = []
    for q in range(len(cuts)):
        start = cuts[q - 1] + 1 if q > 0 else cuts[-1] + 1
        stop = cuts[q]
        idx = []
        k = start
        while True:
            idx.append(order[k % n])
            if k % n == stop:
                break
            k += 1
        groups.append(idx)
    groups = [g for g in groups if g]
    # fewer than 4 groups (a dense scan): halve the largest group by angle while it is big
    while len(groups) < MAX_CLUSTERS:
        big = max(range(len(groups)), key=lambda q: len(groups[q]))
        g = groups[big]
        if len(g) < 4 * CLUSTER_PAD:
            break
        groups[big : big + 1] = [g[: len(g) // 2], g[len(g) // 2 :]]
    return [sorted(g) for g in groups]


def padded_rays(n: int) -> int:
    """A cluster's ray count rounded up to a multiple of 4 (the loop's vector width)."""
    return max(CLUSTER_PAD, (n + CLUSTER_PAD - 1) // CLUSTER_PAD * CLUSTER_PAD)


# ---- geometry helpers ---------------------------------------------------------------------


@wp.func
def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return a - TWO_PI * wp.floor((a + PI) / TWO_PI)


@wp.func
def wrap_2pi(a: float) -> float:
    """Angle wrapped to [0, 2 pi)."""
    return a - TWO_PI * wp.floor(a / TWO_PI)


NORMAL_BINS = 4096
_NB = wp.constant(NORMAL_BINS)


def normal_table() -> list[float]:
    """Knots of a piecewise-linear inverse normal CDF with ``NORMAL_BINS`` equal-mass bins.

    Sampling ``table[k] + f (table[k+1] - table[k])`` at ``u * NORMAL_BINS = k + f`` for a uniform
    ``u`` gives a distribution that matches the normal CDF at every knot ``k / NORMAL_BINS`` and is
    uniform inside each bin; the end bins are placed to keep their conditional means, and the
    whole table is scaled to unit variance. It is truncated at about +-3.6 sigma. One uniform and
    two table reads per sample, instead of Box-Muller's log, sqrt and sin/cos.
    """
    from statistics import NormalDist

    nd = NormalDist()
    B = NORMAL_BINS
    q = [0.0] * (B + 1)
    for k in range(1, B):
        q[k] = nd.inv_cdf(k / B)
    # end bins: uniform on [q0, q1], with the mean of the normal tail below q1, -B pdf(q1)
    q[0] = -2.0 * B * nd.pdf(q[1]) - q[1]
    q[B] = -q[0]
    var = sum((q[k] ** 2 + q[k] * q[k + 1] + q[k + 1] ** 2) / 3.0 for k in range(B)) / B
    scale = 1.0 / math.sqrt(var)
    return [v * scale for v in q]


@wp.func
def table_normal(u: float, table: wp.array(dtype=wp.float32)) -> float:
    """A standard normal sample from a uniform ``u`` in [0, 1) (see :func:`normal_table`)."""
    pos = u * float(_NB)
    k = wp.min(int(pos), _NB - 1)
    f = pos - float(k)
    a = table[k]
    return a + f * (table[k + 1] - a)


@wp.func
def capsule_toi(p: wp.vec2, d: wp.vec2, a: wp.vec2, b: wp.vec2, r: float) -> float:
    """First t in [0, 1] at which the point ``p + t d`` comes within ``r`` of segment ``ab``.

    Returns ``BIG`` if it never does, and 0 if ``p`` starts within ``r`` and ``d`` points closer.
    The capsule's boundary is two lines offset by ``r`` plus a circle at each end.
    """
    e = b - a
    l2 = wp.dot(e, e)
    n = wp.vec2(-e[1], e[0]) / wp.sqrt(l2)
    s0 = wp.dot(p - a, n)
    side = wp.where(s0 >= 0.0, 1.0, -1.0)
    approach = -wp.dot(d, n) * side  # rate at which the distance to the line shrinks
    moving_in = approach > 1.0e-12
    t_line = wp.max((s0 * side - r) / wp.where(moving_in, approach, 1.0), 0.0)
    q = p + d * wp.min(t_line, 1.0)
    u = wp.dot(q - a, e) / l2
    ok_line = moving_in and (u >= 0.0) and (u <= 1.0) and (t_line <= 1.0)
    best = wp.where(ok_line, t_line, BIG)
    # end circles
    dd = wp.max(wp.dot(d, d), 1.0e-30)
    fa = p - a
    ba = wp.dot(fa, d)
    disc_a = ba * ba - dd * (wp.dot(fa, fa) - r * r)
    ta = wp.max((-ba - wp.sqrt(wp.max(disc_a, 0.0))) / dd, 0.0)
    best = wp.where((disc_a >= 0.0) and (ba < 0.0) and (ta <= 1.0), wp.min(best, ta), best)
    fb = p - b
    bb = wp.dot(fb, d)
    disc_b = bb * bb - dd * (wp.dot(fb, fb) - r * r)
    tb = wp.max((-bb - wp.sqrt(wp.max(disc_b, 0.0))) / dd, 0.0)
    best = wp.where((disc_b >= 0.0) and (bb < 0.0) and (tb <= 1.0), wp.min(best, tb), best)
    return best


@wp.func
def closest_on_segment(p: wp.vec2, a: wp.vec2, b: wp.vec2) -> wp.vec2:
    e = b - a
    u = wp.clamp(wp.dot(p - a, e) / wp.dot(e, e), 0.0, 1.0)
    return a + e * u


@wp.func
def arc_toi(c: wp.vec2, v: wp.vec2, sigma: float, a: wp.vec2, b: wp.vec2, skin: float) -> float:
    """Rotation angle (>= 0) after which point ``v``, turning about ``c`` in direction ``sigma``
    (+1 CCW, -1 CW), first meets segment ``ab``, backed off by ``skin`` m of arc.

    ``BIG`` if it never does within a full turn; 0 if ``v`` is within ``2 skin`` of the segment
    and the turn moves it closer.
    """
    rel = v - c
    rho = wp.length(rel)
    phi0 = wp.atan2(rel[1], rel[0])
    e = b - a
    f = a - c
    ee = wp.dot(e, e)
    ef = wp.dot(e, f)
    disc = ef * ef - ee * (wp.dot(f, f) - rho * rho)
    sq = wp.sqrt(wp.max(disc, 0.0))
    best = float(BIG)
    u1 = (-ef - sq) / ee
    h1 = f + e * u1
    d1 = wrap_2pi(sigma * (wp.atan2(h1[1], h1[0]) - phi0))
    best = wp.where((disc >= 0.0) and (u1 >= 0.0) and (u1 <= 1.0), wp.min(best, d1), best)
    u2 = (-ef + sq) / ee
    h2 = f + e * u2
    d2 = wrap_2pi(sigma * (wp.atan2(h2[1], h2[0]) - phi0))
    best = wp.where((disc >= 0.0) and (u2 >= 0.0) and (u2 <= 1.0), wp.min(best, d2), best)
    best = wp.where(best < BIG, wp.max(best - skin / wp.max(rho, 1.0e-9), 0.0), best)
    # already touching and turning into it: blocked
    cp = closest_on_segment(v, a, b)
    gap = cp - v
    vel = wp.vec2(-rel[1], rel[0]) * sigma
    near = (wp.length(gap) < 2.0 * skin) and (wp.dot(vel, gap) > 0.0)
    return wp.where(near, 0.0, best)


@wp.func
def body_to_world(x: float, y: float, c: float, s: float, bx: float, by: float) -> wp.vec2:
    return wp.vec2(x + c * bx - s * by, y + s * bx + c * by)


@wp.func
def rect_rotation_toi(
    x: float,
    y: float,
    th: float,
    hx: float,
    hy: float,
    off: float,
    sigma: float,
    a: wp.vec2,
    b: wp.vec2,
    skin: float,
) -> float:
    """Smallest turn (rad, >= 0) of the rectangle about the axle before it touches segment ab."""
    c = wp.cos(th)
    s = wp.sin(th)
    ctr = wp.vec2(x, y)
    v0 = body_to_world(x, y, c, s, off + hx, hy)
    v1 = body_to_world(x, y, c, s, off - hx, hy)
    v2 = body_to_world(x, y, c, s, off - hx, -hy)
    v3 = body_to_world(x, y, c, s, off + hx, -hy)
    best = arc_toi(ctr, v0, sigma, a, b, skin)
    best = wp.min(best, arc_toi(ctr, v1, sigma, a, b, skin))
    best = wp.min(best, arc_toi(ctr, v2, sigma, a, b, skin))
    best = wp.min(best, arc_toi(ctr, v3, sigma, a, b, skin))
    # the wall's ends against the rectangle's edges: relative to the body they turn by -sigma
    best = wp.min(best, arc_toi(ctr, a, -sigma, v0, v1, skin))
    best = wp.min(best, arc_toi(ctr, a, -sigma, v1, v2, skin))
    best = wp.min(best, arc_toi(ctr, a, -sigma, v2, v3, skin))
    best = wp.min(best, arc_toi(ctr, a, -sigma, v3, v0, skin))
    best = wp.min(best, arc_toi(ctr, b, -sigma, v0, v1, skin))
    best = wp.min(best, arc_toi(ctr, b, -sigma, v1, v2, skin))
    best = wp.min(best, arc_toi(ctr, b, -sigma, v2, v3, skin))
    best = wp.min(best, arc_toi(ctr, b, -sigma, v3, v0, skin))
    return best


@wp.func
def rect_translation_toi(
    x: float,
    y: float,
    th: float,
    hx: float,
    hy: float,
    off: float,
    d: wp.vec2,
    a: wp.vec2,
    b: wp.vec2,
    skin: float,
) -> float:
    """First fraction t in [0, 1] of translation ``d`` at which the rectangle touches segment ab."""
    c = wp.cos(th)
    s = wp.sin(th)
    v0 = body_to_world(x, y, c, s, off + hx, hy)
    v1 = body_to_world(x, y, c, s, off - hx, hy)
    v2 = body_to_world(x, y, c, s, off - hx, -hy)
    v3 = body_to_world(x, y, c, s, off + hx, -hy)
    best = capsule_toi(v0, d, a, b, skin)
    best = wp.min(best, capsule_toi(v1, d, a, b, skin))
    best = wp.min(best, capsule_toi(v2, d, a, b, skin))
    best = wp.min(best, capsule_toi(v3, d, a, b, skin))
    nd = -d
    best = wp.min(best, capsule_toi(a, nd, v0, v1, skin))
    best = wp.min(best, capsule_toi(a, nd, v1, v2, skin))
    best = wp.min(best, capsule_toi(a, nd, v2, v3, skin))
    best = wp.min(best, capsule_toi(a, nd, v3, v0, skin))
    best = wp.min(best, capsule_toi(b, nd, v0, v1, skin))
    best = wp.min(best, capsule_toi(b, nd, v1, v2, skin))
    best = wp.min(best, capsule_toi(b, nd, v2, v3, skin))
    best = wp.min(best, capsule_toi(b, nd, v3, v0, skin))
    return best


@wp.func
def aabb_gap(x: float, y: float, sg: wp.vec4) -> float:
    """How far (m, largest axis gap) the segment's bounding box is from point (x, y); <= 0 inside."""
    gx = wp.max(wp.min(sg[0], sg[2]) - x, x - wp.max(sg[0], sg[2]))
    gy = wp.max(wp.min(sg[1], sg[3]) - y, y - wp.max(sg[1], sg[3]))
    return wp.max(gx, gy)


@wp.func
def far_from(x: float, y: float, sg: wp.vec4, reach: float) -> bool:
    """Whether the segment's bounding box is more than ``reach`` from point (x, y) on some axis.

    One comparison of a max-chain (no short-circuit branches, which mispredict).
    """
    return aabb_gap(x, y, sg) > reach


@wp.func
def box_gap(lox: float, hix: float, loy: float, hiy: float, box: wp.vec4) -> float:
    """Positive when the box ``[lox, hix] x [loy, hiy]`` and ``box`` (xmin, ymin, xmax, ymax) are apart."""
    return wp.max(wp.max(box[0] - hix, lox - box[2]), wp.max(box[1] - hiy, loy - box[3]))


@wp.func
def ray_hit(best: float, hx: float, hy: float, ex: float, ey: float, dx: float, dy: float) -> float:
    """``min(best, t)`` if the ray from the origin along unit ``(dx, dy)`` meets the segment
    ``h + u e`` (u in [0, 1]) at distance ``t >= 0``; else ``best``. Parallel rays miss."""
    den = dx * ey - dy * ex
    t = (hx * ey - hy * ex) / den
    u = (hx * dy - hy * dx) / den
    ok = (t >= 0.0) and (u >= 0.0) and (u <= 1.0)
    return wp.where(ok, wp.min(best, t), best)


@wp.func
def rect_rotate_phase(
    walls: wp.array2d(dtype=wp.vec4),
    m: int,
    nw: int,
    x: float,
    y: float,
    th: float,
    turn: float,
    geom: wp.vec4,
    skin: float,
) -> float:
    """Fraction in [0, 1] of a turn by ``turn`` rad that the rectangle can make before contact."""
    mag = wp.abs(turn)
    sigma = wp.where(turn >= 0.0, 1.0, -1.0)
    reach = geom[3] + skin
    best = float(BIG)
    if mag > 0.0:
        for k in range(nw):
            sg = walls[m, k]
            if far_from(x, y, sg, reach):
                continue
            best = wp.min(
                best,
                rect_rotation_toi(
                    x,
                    y,
                    th,
                    geom[0],
                    geom[1],
                    geom[2],
                    sigma,
                    wp.vec2(sg[0], sg[1]),
                    wp.vec2(sg[2], sg[3]),
                    skin,
                ),
            )
    return wp.where(best < mag, best / wp.max(mag, 1.0e-30), 1.0)


# ---- the step kernel ------------------------------------------------------------------------

DISC = 0
RECT = 1


@functools.cache
def step_kernel(footprint: str, clusters: tuple[tuple[int, int], ...]):
    """The fused step kernel for ``footprint`` ("disc" or "rect") and a ray table split into
    ``clusters``: up to 4 ``(start, end)`` ranges of rays, each tested only against walls that
    touch its bounding box (see :func:`ray_clusters`)."""
    if not 1 <= len(clusters) <= MAX_CLUSTERS:
        raise ValueError(f"clusters: expected 1 to {MAX_CLUSTERS} ray ranges, got {len(clusters)}")
    foot = {"disc": DISC, "rect": RECT}[footprint]
    R = clusters[-1][1]
    G = len(clusters)
    padded = list(clusters) + [(R, R)] * (MAX_CLUSTERS - G)
    (c0s, c0e), (c1s, c1e), (c2s, c2e), (c3s, c3e) = padded
    vec_r = wp.types.vector(length=R, dtype=wp.float32)

    @wp.kernel(module="unique", enable_backward=False, module_options={"max_unroll": 1})
    def step(
        walls: wp.array2d(dtype=wp.vec4),
        wall_count: wp.array(dtype=wp.int32),
        goals: wp.array(dtype=wp.vec3),
        exits: wp.array2d(dtype=wp.vec4),
        exit_count: wp.array(dtype=wp.int32),
        map_id: wp.array(dtype=wp.int32),
        rays: wp.array(dtype=wp.vec4),
        ray_range: wp.array(dtype=wp.float32),
        ray_sensor: wp.array(dtype=wp.int32),
        sensor_par: wp.array(dtype=wp.vec3),
        num_sensors: int,
        covers: wp.array(dtype=wp.vec4),
        sense_reach: float,
        beacon_on: int,
        beacon_noise: float,
        beacon_occlusion: int,
        geom: wp.vec4,
        track: float,
        vmax: float,
        wheel_noise: wp.vec2,
        dt: float,
        skin: float,
        noise_on: int,
        ntab: wp.array(dtype=wp.float32),
        do_move: int,
        active: wp.array(dtype=wp.bool),
        control: wp.array(dtype=wp.vec2),
        pose: wp.array(dtype=wp.vec3),
        wheel: wp.array(dtype=wp.vec2),
        odometry: wp.array(dtype=wp.float32),
        odometry_signed: wp.array(dtype=wp.float32),
        bumper: wp.array(dtype=wp.bool),
        collisions: wp.array(dtype=wp.int32),
        escaped: wp.array(dtype=wp.bool),
        step_count: wp.array(dtype=wp.int32),
        tick: wp.array(dtype=wp.int32),
        seed: wp.array(dtype=wp.int32),
        robot_id: wp.array(dtype=wp.int32),
        frac: wp.array(dtype=wp.float32),
        ranges: wp.array2d(dtype=wp.float32),
        beacon: wp.array(dtype=wp.vec3),
        near: wp.array(dtype=wp.int64),
        near_at: wp.array(dtype=wp.vec3),
        near_r: float,
    ):
        i = wp.tid()
        if not active[i]:
            return
        m = map_id[i]
        nw = wall_count[m]
        p = pose[i]
        x = p[0]
        y = p[1]
        th = p[2]
        rid = robot_id[i]
        sd = seed[i]
        tk = tick[i]

        # ---- 1-2: motion and collision ----
        if do_move != 0:
            u = control[i]
            vl = wp.where(wp.isnan(u[0]), 0.0, wp.clamp(u[0], -vmax, vmax))
            vr = wp.where(wp.isnan(u[1]), 0.0, wp.clamp(u[1], -vmax, vmax))
            if noise_on != 0:
                st = noise_state(sd, rid, tk, _S_MOTION)
                n1 = table_normal(wp.randf(st), ntab)
                n2 = table_normal(wp.randf(st), ntab)
                vl = vl + (wheel_noise[0] + wheel_noise[1] * wp.abs(vl)) * n1
                vr = vr + (wheel_noise[0] + wheel_noise[1] * wp.abs(vr)) * n2
            v = 0.5 * (vl + vr)
            turn = (vr - vl) / track * dt
            half = 0.5 * turn
            small = wp.abs(half) < 1.0e-4
            sinc = wp.where(
                small, 1.0 - half * half / 6.0, wp.sin(half) / wp.where(small, 1.0, half)
            )
            chord = v * dt * sinc
            heading = th + half
            d = wp.vec2(chord * wp.cos(heading), chord * wp.sin(heading))
            g = float(1.0)
            hit = False
            if wp.static(foot == DISC):
                rad = geom[0] + skin
                reach_c = rad + wp.abs(chord)
                p0 = wp.vec2(x, y)
                toi = float(BIG)
                # the last sensing pass listed the walls near this very pose (bit k = wall k);
                # if nothing moved the robot since and the move fits the listing radius, only
                # those walls can be hit; otherwise test them all
                na = near_at[i]
                listed = (
                    (nw <= 64)
                    and (na[0] == x)
                    and (na[1] == y)
                    and (na[2] == float(m))
                    and (reach_c <= near_r)
                )
                if listed:
                    bits = near[i]
                    while bits != wp.int64(0):
                        low = bits & (-bits)
                        k = int(wp.bit_count(low - wp.int64(1)))
                        bits = bits ^ low
                        sg = walls[m, k]
                        toi = wp.min(
                            toi,
                            capsule_toi(p0, d, wp.vec2(sg[0], sg[1]), wp.vec2(sg[2], sg[3]), rad),
                        )
                else:
                    for k in range(nw):
                        sg = walls[m, k]
                        if far_from(x, y, sg, reach_c):
                            continue
                        toi = wp.min(
                            toi,
                            capsule_toi(p0, d, wp.vec2(sg[0], sg[1]), wp.vec2(sg[2], sg[3]), rad),
                        )
                hit = toi <= 1.0
                g = wp.where(hit, toi, 1.0)
                x = x + g * d[0]
                y = y + g * d[1]
                th = th + g * turn
                travel = g * v * dt
            else:
                # rotate half, translate the chord, rotate half; stop at the first contact
                g1 = rect_rotate_phase(walls, m, nw, x, y, th, half, geom, skin)
                th = th + g1 * half
                g2 = float(0.0)
                g3 = float(0.0)
                if g1 >= 1.0:
                    reach_t = geom[3] + skin + wp.abs(chord)
                    toi = float(BIG)
                    for k in range(nw):
                        sg = walls[m, k]
                        if far_from(x, y, sg, reach_t):
                            continue
                        toi = wp.min(
                            toi,
                            rect_translation_toi(
                                x,
                                y,
                                th,
                                geom[0],
                                geom[1],
                                geom[2],
                                d,
                                wp.vec2(sg[0], sg[1]),
                                wp.vec2(sg[2], sg[3]),
                                skin,
                            ),
                        )
                    g2 = wp.where(toi <= 1.0, toi, 1.0)
                    x = x + g2 * d[0]
                    y = y + g2 * d[1]
                    if toi > 1.0:
                        g3 = rect_rotate_phase(walls, m, nw, x, y, th, half, geom, skin)
                        th = th + g3 * half
                hit = (g1 < 1.0) or (g2 < 1.0) or (g3 < 1.0)
                g = (g1 + g2 + g3) / 3.0
                travel = g2 * v * dt
            # escape test: goal disc or exit boxes (sticky until reset)
            esc = escaped[i]
            gl = goals[m]
            dgx = x - gl[0]
            dgy = y - gl[1]
            esc = esc or ((gl[2] > 0.0) and (dgx * dgx + dgy * dgy <= gl[2] * gl[2]))
            for e in range(exit_count[m]):
                eb = exits[m, e]
                esc = esc or ((x >= eb[0]) and (x <= eb[2]) and (y >= eb[1]) and (y <= eb[3]))
            escaped[i] = esc
            bumper[i] = hit
            collisions[i] = collisions[i] + wp.where(hit, 1, 0)
            frac[i] = g
            wheel[i] = wp.vec2(vl * g, vr * g)
            odometry[i] = odometry[i] + wp.abs(travel)
            odometry_signed[i] = odometry_signed[i] + travel
            step_count[i] = step_count[i] + 1
            tick[i] = tk + 1
            th = wrap_pi(th)
            pose[i] = wp.vec3(x, y, th)

        # ---- 3: sensing at the new pose (in the body frame, where the ray table lives) ----
        c = wp.cos(th)
        s = wp.sin(th)
        ox = vec_r()
        oy = vec_r()
        dx = vec_r()
        dy = vec_r()
        best = vec_r()
        for r in range(R):
            ry = rays[r]
            ox[r] = ry[0]
            oy[r] = ry[1]
            dx[r] = ry[2]
            dy[r] = ry[3]
            best[r] = ray_range[r]
        nbits = wp.int64(0)
        for k in range(nw):
            sg = walls[m, k]
            gap = aabb_gap(x, y, sg)
            nbits = nbits | wp.where(
                (gap <= near_r) and (k < 64), wp.int64(1) << wp.int64(k), wp.int64(0)
            )
            if gap > sense_reach:  # cheap world-frame test first
                continue
            # wall ends in the body frame
            qx = sg[0] - x
            qy = sg[1] - y
            ax = c * qx + s * qy
            ay = c * qy - s * qx
            qx = sg[2] - x
            qy = sg[3] - y
            bx = c * qx + s * qy
            by = c * qy - s * qx
            lox = wp.min(ax, bx)
            hix = wp.max(ax, bx)
            loy = wp.min(ay, by)
            hiy = wp.max(ay, by)
            ex = bx - ax
            ey = by - ay
            # each cluster of rays only meets walls that touch the box its rays can reach
            if wp.static(G >= 1):
                if box_gap(lox, hix, loy, hiy, covers[0]) <= 0.0:
                    for r in range(c0s, c0e):
                        best[r] = ray_hit(best[r], ax - ox[r], ay - oy[r], ex, ey, dx[r], dy[r])
            if wp.static(G >= 2):
                if box_gap(lox, hix, loy, hiy, covers[1]) <= 0.0:
                    for r in range(c1s, c1e):
                        best[r] = ray_hit(best[r], ax - ox[r], ay - oy[r], ex, ey, dx[r], dy[r])
            if wp.static(G >= 3):
                if box_gap(lox, hix, loy, hiy, covers[2]) <= 0.0:
                    for r in range(c2s, c2e):
                        best[r] = ray_hit(best[r], ax - ox[r], ay - oy[r], ex, ey, dx[r], dy[r])
            if wp.static(G >= 4):
                if box_gap(lox, hix, loy, hiy, covers[3]) <= 0.0:
                    for r in range(c3s, c3e):
                        best[r] = ray_hit(best[r], ax - ox[r], ay - oy[r], ex, ey, dx[r], dy[r])
        near[i] = nbits
        near_at[i] = wp.vec3(x, y, float(m))
        for j in range(num_sensors):
            ranges[i, j] = sensor_par[j][0]
        for r in range(R):
            j = ray_sensor[r]
            if j >= 0:
                ranges[i, j] = wp.min(ranges[i, j], best[r])
        if noise_on != 0:
            st2 = noise_state(sd, rid, tk, wp.where(do_move != 0, _S_SENSE, _S_SENSE_RESET))
            for j in range(num_sensors):
                sp = sensor_par[j]
                val = ranges[i, j]
                nz = table_normal(wp.randf(st2), ntab)
                noisy = wp.clamp(val + (sp[1] + sp[2] * val) * nz, 0.0, sp[0])
                ranges[i, j] = wp.where(val < sp[0], noisy, val)
        if beacon_on != 0:
            gl2 = goals[m]
            gx = gl2[0] - x
            gy = gl2[1] - y
            dist = wp.sqrt(gx * gx + gy * gy)
            bearing = wrap_pi(wp.atan2(gy, gx) - th)
            if noise_on != 0:
                st3 = noise_state(sd, rid, tk, _S_BEACON)
                bearing = wrap_pi(bearing + beacon_noise * table_normal(wp.randf(st3), ntab))
            vis = float(1.0)
            if beacon_occlusion != 0:
                bdx = gx / wp.max(dist, 1.0e-9)
                bdy = gy / wp.max(dist, 1.0e-9)
                for k in range(nw):
                    sg = walls[m, k]
                    ex = sg[2] - sg[0]
                    ey = sg[3] - sg[1]
                    hx = sg[0] - x
                    hy = sg[1] - y
                    den = bdx * ey - bdy * ex
                    t = (hx * ey - hy * ex) / den
                    uu = (hx * bdy - hy * bdx) / den
                    if (t >= 0.0) and (t < dist) and (uu >= 0.0) and (uu <= 1.0):
                        vis = 0.0
            beacon[i] = wp.where(gl2[2] > 0.0, wp.vec3(bearing, dist, vis), wp.vec3(0.0, 0.0, 0.0))

    return step


@wp.kernel(enable_backward=False)
def reset_kernel(
    starts: wp.array2d(dtype=wp.vec3),
    start_count: wp.array(dtype=wp.int32),
    map_id: wp.array(dtype=wp.int32),
    mode: int,
    jitter: wp.vec2,
    mask: wp.array(dtype=wp.bool),
    seed: wp.array(dtype=wp.int32),
    robot_id: wp.array(dtype=wp.int32),
    episode: wp.array(dtype=wp.int32),
    pose: wp.array(dtype=wp.vec3),
    wheel: wp.array(dtype=wp.vec2),
    odometry: wp.array(dtype=wp.float32),
    odometry_signed: wp.array(dtype=wp.float32),
    mark_odometry: wp.array(dtype=wp.float32),
    mark_pose: wp.array(dtype=wp.vec3),
    bumper: wp.array(dtype=wp.bool),
    collisions: wp.array(dtype=wp.int32),
    escaped: wp.array(dtype=wp.bool),
    step_count: wp.array(dtype=wp.int32),
    frac: wp.array(dtype=wp.float32),
):
    """Start a new episode for the masked robots.

    ``mode``: 0 = start pose ``robot_id % count``, 1 = the first start pose, 2 = a start pose
    drawn at random (keyed on seed, robot id and episode), 3 = keep the current pose.
    ``jitter``: standard deviations of Gaussian noise on the start position (m) and heading (rad).
    """
    i = wp.tid()
    if not mask[i]:
        return
    ep = episode[i] + 1
    episode[i] = ep
    m = map_id[i]
    ns = start_count[m]
    st = noise_state(seed[i], robot_id[i], ep, _S_RESET)
    pick = wp.min(int(wp.randf(st) * float(ns)), ns - 1)
    k = robot_id[i] % ns
    if mode == 1:
        k = 0
    if mode == 2:
        k = pick
    p = starts[m, k]
    if mode == 3:
        p = pose[i]
    jx = wp.randn(st) * jitter[0]
    jy = wp.randn(st) * jitter[0]
    jt = wp.randn(st) * jitter[1]
    p = wp.vec3(p[0] + jx, p[1] + jy, wrap_pi(p[2] + jt))
    pose[i] = p
    wheel[i] = wp.vec2(0.0, 0.0)
    odometry[i] = 0.0
    odometry_signed[i] = 0.0
    mark_odometry[i] = 0.0
    mark_pose[i] = p
    bumper[i] = False
    collisions[i] = 0
    escaped[i] = False
    step_count[i] = 0
    frac[i] = 1.0
