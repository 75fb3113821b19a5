"""The primitive step of the legged soccer simulator: one fused Warp function per field.

This file is :func:`field_step`, its three phases (:func:`walk_robot`, :func:`field_contacts`,
:func:`sense_robot`) and their kernels: the CPU runs the step as one function, the whole primitive
step of a field in one thread and one launch; CUDA builds may run the phases as three launches
(``split``, :data:`CUDA_VARIANTS`), which changes no value. Its parts live in sibling
modules: :mod:`.kernels_structs` (parameter and state structs, module options),
:mod:`.kernels_maths` (angles, fast atan2/sincos, random numbers, noise streams),
:mod:`.kernels_collision` (walls, posts, the ball's swept substep) and
:mod:`.kernels_perception` (head, camera, local map, features, reward).

A field holds ``R = robots_per_field`` robots and one ball. :func:`field_step` runs, in order:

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

import functools

import warp as wp

from ..noise import noise_state
from .ids import Command
from .kernels_collision import ball_substep, push_out
from .kernels_maths import (
    STREAM_KICK,
    STREAM_MOTION,
    STREAM_PERCEPTION,
    fast_atan2,
    fast_sincos,
    randf_,
    randn,
    to_robot,
    wrap,
)
from .kernels_perception import finish_robot, perceive
from .kernels_structs import MODULE_OPTIONS, Params, SimState

wp.set_module_options(MODULE_OPTIONS)

__all__ = [
    "walk_robot", "field_contacts", "sense_robot", "field_step", "step_kernel", "walk_kernel",
    "contacts_kernel", "sense_kernel", "cuda_step_kernels", "CUDA_VARIANTS", "STEP_PHASES",
]


@wp.func
def walk_robot(i: int, p: Params, s: SimState):
    """Phase 1 of the step for robot i: command delay, falls, the walking step from the step
    table plus Gaussian noise, collision with walls, goal boxes and posts (reads and writes
    robot i only)."""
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
        if ex == Command.STAND_UP:
            fallen = fallen - 1
        mv = Command.STAND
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


@wp.func
def field_contacts(f: int, p: Params, s: SimState):
    """Phases 2-5 of the step for field f: robot-robot separation, kicks and pushes, the ball's
    roll and bounces, goal detection (reads the walked robots of the field, writes the field)."""
    R = p.robots_per_field
    base = f * R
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
        if s.exec_cmd[i] == Command.KICK and s.fallen[i] == 0:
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


@wp.func
def sense_robot(i: int, f: int, p: Params, s: SimState):
    """Phase 6 of the step for robot i of field f: head pan, camera detection and the local map,
    the P2 feature state, the monitor view and the reward; then the robot's clocks tick (reads
    field f's ball and goal event, writes robot i only)."""
    scored = s.scored[f]
    tick = s.tick[i]
    odo = wp.where(p.odometry != 0, s.odo[i], wp.vec4(0.0, 0.0, 1.0, 0.0))
    perceive(i, f, odo, p.cv_decay, tick, STREAM_PERCEPTION, True, p, s)
    finish_robot(i, f, scored, True, p, s)
    s.tick[i] = tick + 1
    s.t[i] = s.t[i] + 1


@wp.func
def field_step(f: int, p: Params, s: SimState):
    """The whole primitive step of field f, phases 1-6 in order (one thread per field)."""
    R = p.robots_per_field
    base = f * R
    for r in range(R):
        walk_robot(base + r, p, s)
    field_contacts(f, p, s)
    for r in range(R):
        sense_robot(base + r, f, p, s)


@wp.kernel
def step_kernel(p: Params, s: SimState):
    """One primitive step of every field (one thread per field)."""
    field_step(wp.tid(), p, s)


@wp.kernel
def walk_kernel(p: Params, s: SimState):
    """Phase 1 of the step (:func:`walk_robot`), one thread per robot."""
    walk_robot(wp.tid(), p, s)


@wp.kernel
def contacts_kernel(p: Params, s: SimState):
    """Phases 2-5 of the step (:func:`field_contacts`), one thread per field."""
    field_contacts(wp.tid(), p, s)


@wp.kernel
def sense_kernel(p: Params, s: SimState):
    """Phase 6 of the step (:func:`sense_robot`), one thread per robot."""
    i = wp.tid()
    sense_robot(i, i // p.robots_per_field, p, s)


CUDA_VARIANTS = ("plain", "unroll", "fast", "split")
"""CUDA builds of the step. ``plain``: :data:`step_kernel` as on the CPU (loops not unrolled);
``unroll``: loops of up to 16 constant trips unrolled (per-object and per-substep values kept in
registers rather than a GPU thread's local memory); ``fast``: ``unroll`` with CUDA fast math;
``split``: the step as three launches, :data:`walk_kernel` (a thread per robot),
:data:`contacts_kernel` (a thread per field) and :data:`sense_kernel` (a thread per robot): the
same functions in the same order as ``plain`` (the phases meet only through the state arrays,
so splitting changes no value), in kernels of 27-59 kB of code against 104 kB; walking holds 94
registers a thread (25 % occupancy on sm_90), contacts 156 (12.5 %, as the fused step) and
perception 100 (25 %), read offline by ``benchmarks/cuda_resources.py``; ``split/128x4`` is the CUDA default
(:data:`~.sim.CUDA_DEFAULT`, 1.42x ``plain`` on an H100 at 4.2 M robots). A build
may be suffixed ``/B`` or ``/BxK`` (e.g. ``plain/128x4``): blocks of B threads and
``__launch_bounds__(B, K)`` (registers capped so that K blocks fit on a multiprocessor)."""

STEP_PHASES = ((walk_kernel, "robots"), (contacts_kernel, "fields"), (sense_kernel, "robots"))
"""The ``split`` step: its kernels in launch order, each with what it has a thread for."""


@functools.cache
def cuda_step_kernels(variant: str = "plain") -> tuple[tuple[wp.Kernel, str], ...]:
    """The launches of one step built as ``variant`` (see :data:`CUDA_VARIANTS`): (kernel,
    ``"fields"`` or ``"robots"``, the launch dimension) in launch order. The kernels run on any
    device; they are meant for CUDA (the CPU runs :data:`step_kernel`)."""
    name, _, bounds = variant.partition("/")
    if name not in CUDA_VARIANTS:
        raise ValueError(f"variant: {name!r} is not one of {CUDA_VARIANTS} (optionally /B or /BxK)")
    phases = STEP_PHASES if name == "split" else ((step_kernel, "fields"),)
    if name in ("plain", "split") and not bounds:
        return phases
    options = dict(MODULE_OPTIONS)
    if name in ("unroll", "fast"):
        options |= {"max_unroll": 16, "fast_math": name == "fast"}
    kw = {}
    if bounds:
        b, _, k = bounds.partition("x")
        try:
            block, blocks = int(b), (int(k) if k else None)
        except ValueError:
            raise ValueError(f"variant: {variant!r}: expected NAME/B or NAME/BxK with integers") from None
        options["block_dim"] = block
        kw["launch_bounds"] = block if blocks is None else (block, blocks)
    build = functools.partial(wp.kernel, module="unique", module_options=options, **kw)
    if name != "split":

        @build
        def step_cuda(p: Params, s: SimState):
            field_step(wp.tid(), p, s)

        return ((step_cuda, "fields"),)

    @build
    def walk_cuda(p: Params, s: SimState):
        walk_robot(wp.tid(), p, s)

    @build
    def contacts_cuda(p: Params, s: SimState):
        field_contacts(wp.tid(), p, s)

    @build
    def sense_cuda(p: Params, s: SimState):
        i = wp.tid()
        sense_robot(i, i // p.robots_per_field, p, s)

    return ((walk_cuda, "robots"), (contacts_cuda, "fields"), (sense_cuda, "robots"))
