"""Static world data (Model), time-varying data (State) and the action (Control) of the legged
soccer simulator (Newton's split).

:class:`SoccerModel` turns a :class:`~fuzzyrl.envs.legged.config.SoccerConfig` into tensors:
the wall segments (start, unit tangent, inward normal, length), the goal posts, the landmarks
and the step table, plus the packed Warp :class:`~fuzzyrl.envs.legged.kernels.Params`.

:class:`SoccerState` holds every time-varying tensor as a struct of arrays on the sim device,
and makes the zero-copy Warp views once (:meth:`SoccerState.warp`). :class:`SoccerControl` is
the command and head-mode pair of one step; its buffers live in the state.

Coordinates: x from the -x goal to the +x goal, y across, origin at the centre spot, heading
theta counter-clockwise from +x. The six landmarks stand ``landmark_offset`` outside the side
walls at x = -L/2, 0, +L/2 (corners and halfway line).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch

from .config import SoccerConfig
from .ids import COMMANDS, NUM_OBJECTS, Command
from .kernels_structs import Params

__all__ = ["SoccerModel", "SoccerState", "SoccerControl", "field_segments", "field_posts", "field_landmarks"]


def field_segments(cfg: SoccerConfig) -> torch.Tensor:
    """Wall segments [12, 8]: (ax, ay, tx, ty, nx, ny, length, restitution), t unit tangent,
    n inward normal; the goal box walls (the net) have ``ball.net_restitution``.

    The two side walls, then per end (+x, then -x): the two end-wall pieces beside the goal
    mouth and the goal box (two sides and a back wall ``goal_depth`` behind the line).
    """
    hl, hw = cfg.field.length / 2, cfg.field.width / 2
    g, D = cfg.field.goal_width / 2, cfg.field.goal_depth
    walls = [  # (a, b, inward normal); the kernels rely on this order (2..6: +x end, 7..11: -x end)
        ((-hl, hw), (hl, hw), (0.0, -1.0)),
        ((-hl, -hw), (hl, -hw), (0.0, 1.0)),
        ((hl, g), (hl, hw), (-1.0, 0.0)),
        ((hl, -hw), (hl, -g), (-1.0, 0.0)),
        ((hl, g), (hl + D, g), (0.0, -1.0)),
        ((hl, -g), (hl + D, -g), (0.0, 1.0)),
        ((hl + D, -g), (hl + D, g), (-1.0, 0.0)),
        ((-hl, g), (-hl, hw), (1.0, 0.0)),
        ((-hl, -hw), (-hl, -g), (1.0, 0.0)),
        ((-hl, g), (-hl - D, g), (0.0, -1.0)),
        ((-hl, -g), (-hl - D, -g), (0.0, 1.0)),
        ((-hl - D, -g), (-hl - D, g), (1.0, 0.0)),
    ]
    rows = []
    for k, ((ax, ay), (bx, by), (nx, ny)) in enumerate(walls):
        length = math.hypot(bx - ax, by - ay)
        e = cfg.ball.net_restitution if k in (4, 5, 6, 9, 10, 11) else cfg.ball.restitution
        rows.append([ax, ay, (bx - ax) / length, (by - ay) / length, nx, ny, length, e])
    return torch.tensor(rows, dtype=torch.float32)


def field_posts(cfg: SoccerConfig) -> torch.Tensor:
    """Goal posts [4, 3]: (cx, cy, radius); +x posts first."""
    hl, g, r = cfg.field.length / 2, cfg.field.goal_width / 2, cfg.field.post_radius
    return torch.tensor([[hl, g, r], [hl, -g, r], [-hl, g, r], [-hl, -g, r]], dtype=torch.float32)


def field_landmarks(cfg: SoccerConfig) -> torch.Tensor:
    """Landmark positions [6, 2] in the order of :data:`~.ids.OBJECTS` [3:]."""
    hl, y = cfg.field.length / 2, cfg.field.width / 2 + cfg.field.landmark_offset
    return torch.tensor([[-hl, y], [0.0, y], [hl, y], [-hl, -y], [0.0, -y], [hl, -y]], dtype=torch.float32)


def ziggurat_tables() -> tuple[list[int], list[float], list[float]]:
    """Marsaglia & Tsang (2000) ziggurat tables for standard normals, 128 layers (``zigset``)."""
    m1 = 2147483648.0
    dn = tn = 3.442619855899
    vn = 9.91256303526217e-3
    kn, wn, fn = [0] * 128, [0.0] * 128, [0.0] * 128
    q = vn / math.exp(-0.5 * dn * dn)
    kn[0] = int((dn / q) * m1)
    wn[0], wn[127] = q / m1, dn / m1
    fn[0], fn[127] = 1.0, math.exp(-0.5 * dn * dn)
    for i in range(126, 0, -1):
        dn = math.sqrt(-2.0 * math.log(vn / dn + math.exp(-0.5 * dn * dn)))
        kn[i + 1] = int((dn / tn) * m1)
        tn = dn
        fn[i] = math.exp(-0.5 * dn * dn)
        wn[i] = dn / m1
    return kn, wn, fn


class SoccerModel:
    """Static tensors of a soccer world on ``device`` and its packed Warp parameters.

    Attributes:
        config: the :class:`SoccerConfig` it was built from.
        step_table: [C, 3] (dx [m], dy [m], dtheta [rad]) per walking command.
        segments: [S, 8] wall segments (see :func:`field_segments`).
        posts: [4, 3] goal posts (cx, cy, radius) [m].
        landmarks: [6, 2] landmark positions [m].
        focal: camera focal length [px]; cv_decay: certainty factor per unseen step.
    """

    def __init__(self, config: SoccerConfig, device: torch.device | str = "cpu"):
        from fuzzyrl.warp_util import torch_device, view

        self.config = config
        self.device = torch_device(device)
        dev = self.device
        self.step_table = torch.tensor(config.robot.step_table, dtype=torch.float32, device=dev)
        self.segments = field_segments(config).to(dev)
        self.posts = field_posts(config).to(dev)
        self.landmarks = field_landmarks(config).to(dev)
        per = config.perception
        self.focal = (per.image_width / 2) / math.tan(per.fov / 2)
        self.cv_decay = math.exp(-config.robot.step_time / per.cv_tau)
        self.num_commands = len(COMMANDS)
        odo = []
        for dx, dy, dth in config.robot.step_table:  # nominal odometry per command, in float64
            cm, sm = math.cos(dth / 2), math.sin(dth / 2)
            odo.append([dx * cm - dy * sm, dx * sm + dy * cm, math.cos(dth), math.sin(dth)])
        self.odo_table = torch.tensor(odo, dtype=torch.float32, device=dev)
        zk, zw, zf = ziggurat_tables()
        self._zig = (
            torch.tensor(zk, dtype=torch.int32, device=dev),
            torch.tensor(zw, dtype=torch.float32, device=dev),
            torch.tensor(zf, dtype=torch.float32, device=dev),
        )
        # contiguous pieces that the Warp views alias (kept alive here)
        self._seg_a = self.segments[:, 0:4].contiguous()
        self._seg_n = self.segments[:, 4:8].contiguous()
        self._posts = self.posts.contiguous()
        self._views = dict(
            seg_a=view(self._seg_a, _wp().vec4),
            seg_n=view(self._seg_n, _wp().vec4),
            posts=view(self._posts, _wp().vec3),
            landmarks=view(self.landmarks, _wp().vec2),
            table=view(self.step_table, _wp().vec3),
            odo_table=view(self.odo_table, _wp().vec4),
            zig_k=view(self._zig[0]),
            zig_w=view(self._zig[1]),
            zig_f=view(self._zig[2]),
        )

    def params(self, *, noisy: bool | None = None, seed: int | None = None, id_offset: int = 0) -> Params:
        """The packed Warp parameter struct (noise switch and seed may be overridden)."""
        wp = _wp()
        c = self.config
        p = Params()
        f, r, b, per, fe, rw = c.field, c.robot, c.ball, c.perception, c.features, c.rewards
        p.hl = f.length / 2
        p.hw = f.width / 2
        p.ghw = f.goal_width / 2
        p.goal_h = f.goal_height
        p.seg_a = self._views["seg_a"]
        p.seg_n = self._views["seg_n"]
        p.n_segs = int(self.segments.shape[0])
        p.posts = self._views["posts"]
        p.n_posts = int(self.posts.shape[0])
        p.post_r = f.post_radius
        p.landmarks = self._views["landmarks"]
        p.lm_r = f.landmark_radius
        p.lm_h = f.landmark_height
        F = self.focal
        p.px_ball = math.pi * (F * b.radius) ** 2
        p.px_goal = F * F * f.goal_width * f.goal_height
        p.px_landmark = F * F * 2.0 * f.landmark_radius * f.landmark_height
        p.robot_r = r.radius
        p.step_time = r.step_time
        p.table = self._views["table"]
        p.odo_table = self._views["odo_table"]
        p.zig_k = self._views["zig_k"]
        p.zig_w = self._views["zig_w"]
        p.zig_f = self._views["zig_f"]
        p.n_cmd = self.num_commands
        p.delay = r.delay
        p.noise_rel = wp.vec3(*r.motion_noise_rel)
        p.noise_abs = wp.vec3(*r.motion_noise_abs)
        p.fall_prob = r.fall_prob
        p.standup_steps = r.standup_steps
        p.kick_speed = r.kick_speed
        p.kick_speed_noise = r.kick_speed_noise
        p.kick_dir_noise = r.kick_dir_noise
        p.kick_reach = r.kick_reach
        p.kick_half_angle = r.kick_half_angle
        p.push_gain = r.push_gain
        p.ball_r = b.radius
        p.friction = b.friction
        p.restitution = b.restitution
        p.robot_restitution = b.robot_restitution
        p.substeps = b.substeps
        p.focal = self.focal
        p.img_area = float(per.image_width * per.image_height)
        p.min_px = per.min_pixels
        p.tan_half_fov = math.tan(per.fov / 2)
        p.pan_limit = per.pan_limit
        p.pan_speed = per.pan_speed
        p.track_cv = per.track_cv
        p.cv_decay = self.cv_decay
        p.forget_cv = per.forget_cv
        p.bearing_noise = per.bearing_noise
        p.dist_noise = per.distance_noise
        p.size_noise = per.size_noise
        p.odometry = int(per.odometry)
        p.found_cv = fe.found_cv
        p.near_d = fe.near_distance
        p.near_a = fe.near_angle
        p.goal_cv = fe.goal_cv
        p.behind_d = fe.behind_distance
        p.behind_a = fe.behind_angle
        p.aligned_d = fe.aligned_distance
        p.aligned_a = fe.aligned_angle
        p.aligned_ba = fe.aligned_ball_angle
        p.w_goal = rw.goal
        p.w_own = rw.own_goal
        p.w_dist = rw.distance
        p.w_angle = rw.angle
        p.w_step = rw.step
        p.dense_abs = int(rw.dense == "absolute")
        p.noisy = int(c.noise if noisy is None else noisy)
        p.seed = int(c.seed if seed is None else seed)
        p.robots_per_field = c.robots_per_field
        p.id_offset = int(id_offset)
        return p


def _wp():
    import warp

    return warp


@dataclass
class SoccerState:
    """Time-varying tensors (struct of arrays). N robots, F = N / R fields, O = 9 objects.

    Control inputs ``cmd`` and ``head_cmd`` live here too (one buffer, written by the env, the
    behaviours or the FSM, read by the step kernel).
    """

    cmd: torch.Tensor  # [N] int32 walking command, index into COMMANDS (control)
    head_cmd: torch.Tensor  # [N] int32 head mode, index into HEAD_MODES (control)
    pose: torch.Tensor  # [N, 3] (x [m], y [m], theta [rad])
    ball_pos: torch.Tensor  # [F, 2] [m]
    ball_vel: torch.Tensor  # [F, 2] [m/s]
    cmd_buf: torch.Tensor  # [N, max(delay, 1)] int32 delayed commands, oldest first
    exec_cmd: torch.Tensor  # [N] int32 command executed in the last step
    fallen: torch.Tensor  # [N] int32 stand-up steps still needed (0: standing)
    pan: torch.Tensor  # [N] head pan [rad]
    scan_dir: torch.Tensor  # [N] head scan direction (+-1)
    rec: torch.Tensor  # [N, O, 4] internal local map (u [m], v [m], s [px], cv), robot frame
    lmap: torch.Tensor  # [N, O, 4] local map B(theta [rad], d [m], s [px], CV)
    odo: torch.Tensor  # [N, 4] odometry of the last tick: nominal (tx [m], ty [m], cos, sin) of the step
    rvel: torch.Tensor  # [N, 2] robot velocity of the last tick [m/s]
    tick: torch.Tensor  # [N] int32 steps since creation (noise key)
    t: torch.Tensor  # [N] int32 steps in the current episode
    episode: torch.Tensor  # [N] int32 episodes started
    goal: torch.Tensor  # [F] int32 latched goal: +1 in the +x goal, -1 in the -x goal, 0 none
    scored: torch.Tensor  # [F] int32 goal event of the last step
    goal_t: torch.Tensor  # [F] int32 episode step at which the latched goal was scored
    feature: torch.Tensor  # [N] int32 P2 feature state 0..15
    monitor: torch.Tensor  # [N, 7] overhead monitor: robot x, y, theta, ball x, y, vx, vy
    prev_dist: torch.Tensor  # [N] robot-ball distance after the last step [m]
    prev_angle: torch.Tensor  # [N] |ball bearing| after the last step [rad] (pi if not found)
    reward: torch.Tensor  # [N] reward of the last step
    attack: torch.Tensor  # [N] int32 +1 attacks the +x goal, -1 the -x goal
    beh_steps: torch.Tensor  # [N] int32 steps since the running behaviour started
    feat0: torch.Tensor  # [N] int32 scratch

    @classmethod
    def allocate(cls, num_fields: int, config: SoccerConfig, device: torch.device | str) -> SoccerState:
        R = config.robots_per_field
        N, F, O = num_fields * R, num_fields, NUM_OBJECTS
        D = max(config.robot.delay, 1)
        dev = torch.device(device)

        def z(*shape, dtype=torch.float32):
            return torch.zeros(shape, dtype=dtype, device=dev)

        i32 = torch.int32
        return cls(
            cmd=torch.full((N,), Command.STAND, dtype=i32, device=dev),
            head_cmd=z(N, dtype=i32),
            pose=z(N, 3),
            ball_pos=z(F, 2),
            ball_vel=z(F, 2),
            cmd_buf=torch.full((N, D), Command.STAND, dtype=i32, device=dev),
            exec_cmd=torch.full((N,), Command.STAND, dtype=i32, device=dev),
            fallen=z(N, dtype=i32),
            pan=z(N),
            scan_dir=torch.ones(N, device=dev),
            rec=z(N, O, 4),
            lmap=z(N, O, 4),
            odo=torch.tensor([0.0, 0.0, 1.0, 0.0], device=dev).repeat(N, 1),
            rvel=z(N, 2),
            tick=z(N, dtype=i32),
            t=z(N, dtype=i32),
            episode=z(N, dtype=i32),
            goal=z(F, dtype=i32),
            scored=z(F, dtype=i32),
            goal_t=z(F, dtype=i32),
            feature=z(N, dtype=i32),
            monitor=z(N, 7),
            prev_dist=z(N),
            prev_angle=z(N),
            reward=z(N),
            attack=torch.ones(N, dtype=i32, device=dev),
            beh_steps=z(N, dtype=i32),
            feat0=z(N, dtype=i32),
        )

    def warp(self):
        """The Warp :class:`SimState` struct of zero-copy views (make once, reuse every launch)."""
        from fuzzyrl.warp_util import view

        from .kernels_structs import SimState

        wp = _wp()
        vec = {"pose": wp.vec3, "ball_pos": wp.vec2, "ball_vel": wp.vec2, "rec": wp.vec4, "lmap": wp.vec4, "odo": wp.vec4, "rvel": wp.vec2}
        s = SimState()
        for fl in fields(self):
            setattr(s, fl.name, view(getattr(self, fl.name), vec.get(fl.name)))
        return s

    @property
    def control(self) -> SoccerControl:
        """The control buffers of this state (the same tensors)."""
        return SoccerControl(command=self.cmd, head=self.head_cmd)

    def clone(self) -> SoccerState:
        """A deep copy of every tensor (for snapshots)."""
        return SoccerState(**{fl.name: getattr(self, fl.name).clone() for fl in fields(self)})

    def copy_(self, other: SoccerState) -> None:
        """Copy ``other`` into these tensors in place (the Warp views stay valid)."""
        for fl in fields(self):
            getattr(self, fl.name).copy_(getattr(other, fl.name))


@dataclass
class SoccerControl:
    """The action of one primitive step (views of :class:`SoccerState`'s control buffers).

    ``command``: [N] int32 walking command, index into :data:`~.ids.COMMANDS`;
    ``head``: [N] int32 head mode, index into :data:`~.ids.HEAD_MODES` (auto: track the ball
    when known, else scan; scan; forward; goal: track the target goal when known, else scan).
    Written by the env, the scripted behaviours or the FSM; read by the step kernel.
    """

    command: torch.Tensor
    head: torch.Tensor
