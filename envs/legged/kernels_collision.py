"""Collisions of the legged soccer world (Warp functions only): discs against the static
geometry (walls as segments with inward normals, goal posts as circles) and the ball's swept
substep against walls, posts and robot bodies.
"""

from __future__ import annotations

import warp as wp

from .kernels_structs import MODULE_OPTIONS, Params, SimState

wp.set_module_options(MODULE_OPTIONS)

__all__ = ["push_out", "circle_hit", "robots_hit", "first_hit", "ball_substep"]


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
