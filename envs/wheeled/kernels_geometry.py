"""Geometry of the wheeled step kernel, as Warp functions: angles, times of impact, ray hits.

* Angles: :func:`wrap_pi`, :func:`wrap_2pi`.
* Contact (motion and collision, step 2 of :mod:`.kernels`): the first time of impact of a point
  sweeping a line (:func:`capsule_toi`) or an arc (:func:`arc_toi`) with a wall kept ``skin`` m
  away; the rectangle's corners and edges against a wall, for a translation
  (:func:`rect_translation_toi`) and a turn about the axle (:func:`rect_rotation_toi`,
  :func:`rect_rotate_phase` over all walls of a map).
* Culling and ray casting (sensing, step 3): bounding-box gaps (:func:`aabb_gap`,
  :func:`far_from`, :func:`box_gap`) and one ray against one segment (:func:`ray_hit`).

Lengths in metres, angles in radians; segments are ``wp.vec4`` ``(x0, y0, x1, y1)``.
"""

from __future__ import annotations

import functools
import math

import warp as wp

__all__ = [
    "BIG",
    "wrap_pi",
    "wrap_2pi",
    "capsule_toi",
    "closest_on_segment",
    "arc_toi",
    "body_to_world",
    "rect_rotation_toi",
    "rect_translation_toi",
    "aabb_gap",
    "far_from",
    "box_gap",
    "ray_hit",
    "ray_hit_rcp",
    "rect_rotate_phase",
]

BIG = wp.constant(1.0e30)
TWO_PI = wp.constant(2.0 * math.pi)
PI = wp.constant(math.pi)


# ---- angles -------------------------------------------------------------------------------


@wp.func
def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return a - TWO_PI * wp.floor((a + PI) / TWO_PI)


@wp.func
def wrap_2pi(a: float) -> float:
    """Angle wrapped to [0, 2 pi)."""
    return a - TWO_PI * wp.floor(a / TWO_PI)


# ---- contact: times of impact ------------------------------------------------------------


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


# ---- culling boxes and rays ---------------------------------------------------------------


@wp.func
def aabb_gap(x: float, y: float, sg: wp.vec4) -> float:
    """How far (m, largest axis gap) the segment's bounding box is from point (x, y); <= 0 inside."""
    gx = wp.max(wp.min(sg[0], sg[2]) - x, x - wp.max(sg[0], sg[2]))
    gy = wp.max(wp.min(sg[1], sg[3]) - y, y - wp.max(sg[1], sg[3]))
    return wp.max(gx, gy)


@wp.func
def body_frame(sg: wp.vec4, x: float, y: float, c: float, s: float) -> wp.vec4:
    """Segment ``sg`` (x0, y0, x1, y1) in the frame of a robot at (x, y) with heading cos ``c``,
    sin ``s``: (ax, ay, bx, by), m (the arithmetic of the sensing loops, term for term)."""
    qx = sg[0] - x
    qy = sg[1] - y
    rx = sg[2] - x
    ry = sg[3] - y
    return wp.vec4(c * qx + s * qy, c * qy - s * qx, c * rx + s * ry, c * ry - s * rx)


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
def ray_hit_rcp(
    best: float, hx: float, hy: float, ex: float, ey: float, dx: float, dy: float
) -> float:
    """:func:`ray_hit` with one reciprocal instead of two divisions (the CUDA kernels' form).

    ``t`` and ``u`` are the numerators times ``1 / den`` (within an ulp or two of the quotients;
    the two forms can disagree only for a ray that grazes a wall end). A parallel ray gives an
    infinite or NaN ``t`` or ``u`` and misses, as in :func:`ray_hit`."""
    inv = 1.0 / (dx * ey - dy * ex)
    t = (hx * ey - hy * ex) * inv
    u = (hx * dy - hy * dx) * inv
    ok = (t >= 0.0) and (u >= 0.0) and (u <= 1.0)
    return wp.where(ok, wp.min(best, t), best)


@functools.cache
def four_rays(ray_test):
    """A Warp function testing one wall against four rays with ``ray_test`` (:func:`ray_hit` or
    :func:`ray_hit_rcp`): ``(wb, ra, rb, rc, rd, ba, bb, bc, bd) -> (ba, bb, bc, bd)``, where ``wb``
    is the wall in the body frame (:func:`body_frame`), ``ra..rd`` the rays (origin x, y and unit
    direction, the ray table's rows) and ``ba..bd`` their running minima (m). One wall load and
    transform serve four independent minima (the ``rays4`` and ``split`` sensing loops)."""

    @wp.func
    def test4(
        wb: wp.vec4, ra: wp.vec4, rb: wp.vec4, rc: wp.vec4, rd: wp.vec4, ba: float, bb: float, bc: float, bd: float
    ):
        ex = wb[2] - wb[0]
        ey = wb[3] - wb[1]
        return (
            wp.static(ray_test)(ba, wb[0] - ra[0], wb[1] - ra[1], ex, ey, ra[2], ra[3]),
            wp.static(ray_test)(bb, wb[0] - rb[0], wb[1] - rb[1], ex, ey, rb[2], rb[3]),
            wp.static(ray_test)(bc, wb[0] - rc[0], wb[1] - rc[1], ex, ey, rc[2], rc[3]),
            wp.static(ray_test)(bd, wb[0] - rd[0], wb[1] - rd[1], ex, ey, rd[2], rd[3]),
        )

    return test4


# ---- the rectangle's turn against every wall of a map --------------------------------------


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
