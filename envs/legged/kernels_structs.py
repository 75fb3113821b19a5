"""The Warp structs the legged kernels take, and the module options every kernel module uses.

``Params`` (the packed world: field, robot, ball, perception, features, rewards; filled by
:meth:`~.model.SoccerModel.params`), ``BehaviourParams`` and ``FSMParams`` (thresholds of the
scripted behaviours and the attacker FSM, filled by :mod:`.behaviours`) and ``SimState`` (zero-copy
views of :class:`~.model.SoccerState`'s tensors, made once by :meth:`~.model.SoccerState.warp`).

Module options: no adjoints (nothing here is differentiated); no loop unrolling, which keeps the
fused step small enough to be inlined; FMA contraction on CPU (Warp's CUDA build already fuses by
default). Every module with kernels sets the same options, so that :func:`~.kernels.field_step`
compiles to the same arithmetic in each module that calls it.
"""

from __future__ import annotations

import warp as wp

from fuzzyrl.warp_util import init

init()
CPU_FLAGS = (wp.config.cpu_compiler_flags or "") + " -ffp-contract=fast"
MODULE_OPTIONS = {"enable_backward": False, "max_unroll": 1, "cpu_compiler_flags": CPU_FLAGS}
wp.set_module_options(MODULE_OPTIONS)

__all__ = ["Params", "BehaviourParams", "FSMParams", "SimState", "MODULE_OPTIONS", "CPU_FLAGS"]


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
