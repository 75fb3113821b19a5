"""Warp kernels for resets and teleports (a separate Warp module, see :mod:`.kernels_behaviour`)."""

from __future__ import annotations

import warp as wp

from ..noise import noise_state
from .ids import NUM_OBJECTS, Command, HeadMode
from .kernels_collision import push_out
from .kernels_maths import STREAM_REFRESH, STREAM_RESET, wrap
from .kernels_perception import finish_robot, perceive
from .kernels_structs import MODULE_OPTIONS, Params, SimState

# the same options as .kernels: perceive must compile to the same arithmetic in every module
wp.set_module_options(MODULE_OPTIONS)

__all__ = ["reset_kernel", "refresh_kernel"]

# ---------------------------------------------------------------------------------------------
# resets and teleports


@wp.func
def clear_robot(i: int, p: Params, s: SimState):
    for k in range(s.cmd_buf.shape[1]):
        s.cmd_buf[i, k] = Command.STAND
    s.cmd[i] = Command.STAND
    s.exec_cmd[i] = Command.STAND
    s.head_cmd[i] = HeadMode.AUTO
    s.fallen[i] = 0
    s.pan[i] = 0.0
    s.scan_dir[i] = 1.0
    s.odo[i] = wp.vec4(0.0, 0.0, 1.0, 0.0)
    s.rvel[i] = wp.vec2(0.0, 0.0)
    s.t[i] = 0
    s.beh_steps[i] = 0
    for o in range(NUM_OBJECTS):
        s.rec[i, o] = wp.vec4(0.0, 0.0, 0.0, 0.0)


@wp.func
def uniform(lo: float, hi: float, rng: wp.uint32):
    u = wp.randf(rng)
    return lo + (hi - lo) * u, rng


@wp.kernel
def reset_kernel(p: Params, s: SimState, mask: wp.array(dtype=int), boxes: wp.array2d(dtype=float)):
    """Reset the masked fields [F]: robots and ball drawn uniformly from their start boxes
    [N, 10] = (x lo, x hi, y lo, y hi, theta lo, theta hi, ball x lo, hi, ball y lo, hi), keyed on
    (seed, robot, episode), without overlaps (up to 16 tries); then a first perception."""
    f = wp.tid()
    if mask[f] == 0:
        return
    R = p.robots_per_field
    base = f * R
    bp = wp.vec2(0.0, 0.0)
    for r in range(R):
        i = base + r
        rng = noise_state(p.seed, i + p.id_offset, s.episode[i], STREAM_RESET)
        clear_robot(i, p, s)
        xy = wp.vec2(0.0, 0.0)
        th = float(0.0)  # noqa: UP018 (a Warp dynamic variable)
        for _try in range(16):
            x, rng = uniform(boxes[i, 0], boxes[i, 1], rng)
            y, rng = uniform(boxes[i, 2], boxes[i, 3], rng)
            th, rng = uniform(boxes[i, 4], boxes[i, 5], rng)
            xy = push_out(wp.vec2(x, y), p.robot_r, p)
            if r == 0:
                bx, rng = uniform(boxes[i, 6], boxes[i, 7], rng)
                by, rng = uniform(boxes[i, 8], boxes[i, 9], rng)
                bp = push_out(wp.vec2(bx, by), p.ball_r, p)
            ok = bool(wp.length(bp - xy) >= p.robot_r + p.ball_r + 0.01)
            for o in range(r):
                qo = s.pose[base + o]
                if wp.length(wp.vec2(qo[0], qo[1]) - xy) < 2.0 * p.robot_r:
                    ok = False
            if ok:
                break
        s.pose[i] = wp.vec3(xy[0], xy[1], wrap(th))
        s.episode[i] = s.episode[i] + 1
    s.ball_pos[f] = bp
    s.ball_vel[f] = wp.vec2(0.0, 0.0)
    s.goal[f] = 0
    s.scored[f] = 0
    s.goal_t[f] = 0
    for r in range(R):
        i = base + r
        perceive(i, f, wp.vec4(0.0, 0.0, 1.0, 0.0), 1.0, s.tick[i], STREAM_RESET, False, p, s)
        finish_robot(i, f, 0, False, p, s)


@wp.kernel
def refresh_kernel(p: Params, s: SimState, mask: wp.array(dtype=int), clear: int):
    """After a teleport of the masked fields [F]: optionally forget the local map, look once
    (no odometry, no decay) and recompute features, monitor and reward baselines."""
    f = wp.tid()
    if mask[f] == 0:
        return
    R = p.robots_per_field
    base = f * R
    for r in range(R):
        i = base + r
        if clear != 0:
            for o in range(NUM_OBJECTS):
                s.rec[i, o] = wp.vec4(0.0, 0.0, 0.0, 0.0)
        perceive(i, f, wp.vec4(0.0, 0.0, 1.0, 0.0), 1.0, s.tick[i], STREAM_REFRESH, False, p, s)
        finish_robot(i, f, 0, False, p, s)
