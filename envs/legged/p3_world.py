r"""P3's skill world: continuous walking, a head with pan / tilt / mouth, a head camera that sees
the ball as a blob (h, v, s), and a trap outcome when the ball is caught under the chin.

P3 (Grollman & Jenkins, "Dogged Learning") teaches an Aibo its soccer skills at the rate of its
control loop (900 points are "roughly 30 seconds of data": about 30 Hz), with walk *parameters*
(forward, strafe, turn) as the approach skill's output and the head's three motors (neck pan,
tilt, mouth) as the trap skill's. The soccer simulator (:class:`~.sim.SoccerSim`) steps in
discrete walking commands of 0.25 s and has a pan-only head, so this module adds what P3 needs,
as a separate, additive world on the same field, robot and ball (:class:`~.config.SoccerConfig`;
the existing simulator and its kernels are untouched):

* **continuous walk** ``walk [N, 3]`` in [-1, 1]: forward, strafe (left +), turn (left +),
  scaled by the top speeds of the step table (``forward`` 0.05 m, ``left`` 0.03 m,
  ``turn_left`` 15 degrees per 0.25 s step: 0.2 m/s, 0.12 m/s, 1.05 rad/s), with the step
  table's relative and absolute Gaussian noise per control period (scaled to the period);
* **head** ``(pan, tilt, mouth)`` [rad] servoed to commanded angles at a limited rate (P3: "PD
  servoing to commanded motor angles"; a rate-limited first-order servo, *(choice)*);
* **camera**: a pinhole camera on the head (``fov``, ``image_width`` / ``height`` of
  ``PerceptionConfig``) at the end of a neck; the ball blob is ``h`` (image x, +1 the left edge),
  ``v`` (image y, +1 the top edge) and ``s`` (apparent ball radius as a fraction of the half
  image width); an unseen ball is (0, 0, 0). A ball under the lowered chin is hidden by the
  head. Noise on h, v and s from ``bearing_noise`` / ``size_noise``;
* **trap**: when the head comes down (tilt <= ``trap_tilt``) with the ball in the chin zone in
  front of the body, the ball is caught: it is held under the chin (moves with the robot) and
  props the mouth open (the sensed mouth angle is at least ``mouth_ball``, which is how P3's
  robot detects a trap); raising the head (tilt > ``release_tilt``) lets it go;
* **ball**: rolling friction and wall bounces as in :class:`~.config.BallConfig`, pushed by the
  body when walked into (no goals: the field is a closed box here).

Shapes: ``N`` robots, each alone on its own field with its own ball. Units SI. Every random
draw is keyed on (seed, robot id, the robot's tick or episode, index) (:func:`fuzzyrl.rng.hash_uniform`),
so robot i sees the same world in any batch. Autoreset: none; :meth:`P3World.reset` takes a mask.

>>> import torch
>>> w = P3World(4, seed=1)
>>> w.reset(task="approach")
>>> w.step(torch.tensor([[1.0, 0.0, 0.0]]).expand(4, 3), torch.zeros(4, 3))
>>> w.blob().shape, w.head.shape, bool(w.trapped.any())
(torch.Size([4, 3]), torch.Size([4, 3]), False)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from fuzzyrl.config import check_choice, check_range
from fuzzyrl.rng import hash_uniform

from .config import SoccerConfig, p0_config
from .ids import Command

__all__ = ["P3WorldConfig", "P3World", "START_KINDS"]

START_KINDS = ("approach", "trap", "acquire")
"""Start distributions of :meth:`P3World.reset` (one per P3 task that moves the ball)."""

_STREAM_RESET, _STREAM_WALK, _STREAM_CAMERA = 1, 2, 3


@dataclass
class P3WorldConfig:
    """P3's additions to the soccer world; values P3 does not give are *(choice)*."""

    dt: float = 1.0 / 30.0
    """control period [s] (P3: 900 points are about 30 s, so about 30 Hz)"""
    neck: list[float] = field(default_factory=lambda: [0.08, 0.2])
    """neck pivot (x forward of the body centre, z height) [m] *(choice)*"""
    camera_offset: float = 0.06
    """camera distance from the neck pivot along the head [m] *(choice)*"""
    tilt_range: list[float] = field(default_factory=lambda: [-1.4, 0.3])
    """head tilt limits [rad], negative looks down *(choice)*"""
    mouth_range: list[float] = field(default_factory=lambda: [0.0, 0.7])
    """mouth (jaw) limits [rad], 0 closed *(choice)*"""
    head_rate: float = 4.0
    """pan / tilt servo speed limit [rad/s] *(choice)*"""
    mouth_rate: float = 6.0
    """mouth servo speed limit [rad/s] *(choice)*"""
    servo_gain: float = 0.5
    """fraction of the remaining angle error a servo closes per period (before the rate limit) *(choice)*"""
    chin_zone: list[float] = field(default_factory=lambda: [0.12, 0.22, 0.05])
    """ball centre positions under the chin: x from .. to [m] ahead of the body centre, |y| up to [m] *(choice)*"""
    trap_tilt: float = -1.0
    """the head is down (a trap closes) at tilt <= this [rad] *(choice)*"""
    release_tilt: float = -0.6
    """a held ball is released when the tilt rises above this [rad] *(choice)*"""
    mouth_ball: float = 0.4
    """a trapped ball props the mouth open at least this far [rad] *(choice)*"""
    occlude_tilt: float = -0.6
    """with the tilt below this the head hides a ball in the chin zone from the camera *(choice)*"""
    base: str = "p0"
    """soccer world the field, robot, ball and camera come from: 'p0' (3 m x 2 m) or 'p2' (4 m x 3 m)"""
    noise: bool = True
    """walk and camera noise (the soccer world's levels)"""

    def __post_init__(self):
        check_range("dt", self.dt, 1e-3, 1.0)
        check_range("camera_offset", self.camera_offset, 0.0, 0.5)
        for k in ("head_rate", "mouth_rate"):
            check_range(k, getattr(self, k), 0.0, 100.0, low_open=True)
        check_range("servo_gain", self.servo_gain, 0.0, 1.0, low_open=True)
        check_range("trap_tilt", self.trap_tilt, -math.pi, 0.0)
        check_range("release_tilt", self.release_tilt, self.trap_tilt, math.pi)
        check_range("mouth_ball", self.mouth_ball, 0.0, math.pi)
        check_choice("base", self.base, ("p0", "p2"))
        for name, n in (("neck", 2), ("tilt_range", 2), ("mouth_range", 2), ("chin_zone", 3)):
            if len(getattr(self, name)) != n:
                from fuzzyrl.config import ConfigError

                raise ConfigError(f"{name}: needs {n} values, got {getattr(self, name)}")


class P3World:
    """``N`` Aibo-like robots, each with its own ball, for P3's skills.

    Args:
        num_robots: ``N``.
        config: :class:`P3WorldConfig`.
        soccer: the soccer world (default: the preset named by ``config.base``).
        seed: noise and start seed. robot_ids: ``[N]`` global ids keying the random streams
            (default ``0..N-1``).

    State (live tensors): ``pose [N, 3]`` (x, y, theta) [m, m, rad]; ``ball [N, 2]``,
    ``ball_vel [N, 2]``; ``head [N, 3]`` sensed (pan, tilt, mouth) [rad]; ``head_cmd [N, 3]``;
    ``trapped [N]`` bool; ``tick [N]`` steps since construction; ``t [N]`` steps in the episode;
    ``episode [N]`` resets so far.
    """

    def __init__(self, num_robots: int, config: P3WorldConfig | None = None, *,
                 soccer: SoccerConfig | None = None, seed: int = 0, robot_ids: Tensor | None = None,
                 device: torch.device | str = "cpu"):
        if num_robots < 1:
            raise ValueError(f"num_robots: {num_robots} must be >= 1")
        self.config = config or P3WorldConfig()
        c = self.config
        if soccer is None:
            from .config import p2_config

            soccer = p0_config() if c.base == "p0" else p2_config()
        self.soccer = soccer
        self.device = torch.device(device)
        self.seed = int(seed)
        self.num_robots = N = int(num_robots)
        self.ids = torch.arange(N, device=self.device) if robot_ids is None else robot_ids.to(self.device, torch.int64)
        r = soccer.robot
        table = torch.tensor(r.step_table, dtype=torch.float32)
        st = r.step_time
        self.top_speed = torch.tensor([table[Command.FORWARD, 0] / st, table[Command.LEFT, 1] / st,
                                       table[Command.TURN_LEFT, 2] / st], device=self.device)
        """[3] top forward [m/s], strafe [m/s] and turn [rad/s] speeds (the step table's)"""
        self.noise_rel = torch.tensor(r.motion_noise_rel, device=self.device)
        self.noise_abs = torch.tensor(r.motion_noise_abs, device=self.device) * math.sqrt(c.dt / st)
        self.robot_r, self.ball_r = r.radius, soccer.ball.radius
        self.half = (soccer.field.length / 2, soccer.field.width / 2)
        p = soccer.perception
        self.tan_h = math.tan(p.fov / 2)
        self.tan_v = self.tan_h * p.image_height / p.image_width
        self.min_s = math.sqrt(p.min_pixels / math.pi) / (p.image_width / 2)  # radius fraction
        self.pan_limit = p.pan_limit
        self.lo = torch.tensor([-p.pan_limit, c.tilt_range[0], c.mouth_range[0]], device=self.device)
        self.hi = torch.tensor([p.pan_limit, c.tilt_range[1], c.mouth_range[1]], device=self.device)
        self.rate = torch.tensor([c.head_rate, c.head_rate, c.mouth_rate], device=self.device) * c.dt
        z = dict(device=self.device)
        self.pose = torch.zeros(N, 3, **z)
        self.ball = torch.zeros(N, 2, **z)
        self.ball_vel = torch.zeros(N, 2, **z)
        self.head = torch.zeros(N, 3, **z)
        self.head_cmd = torch.zeros(N, 3, **z)
        self.trapped = torch.zeros(N, dtype=torch.bool, **z)
        self.trap_closed = torch.zeros(N, dtype=torch.bool, **z)  # the head came down this episode
        self.tick = torch.zeros(N, dtype=torch.int64, **z)
        self.t = torch.zeros(N, dtype=torch.int64, **z)
        self.episode = torch.zeros(N, dtype=torch.int64, **z)
        self._blob = torch.zeros(N, 3, **z)
        self.trappable = torch.zeros(N, dtype=torch.bool, **z)
        """[N] the start put the ball in the chin zone (trap task)"""

    # ------------------------------------------------------------------ randomness
    def _uniform(self, counter: Tensor, stream: int, n: int) -> Tensor:
        idx = torch.arange(n, device=self.device).unsqueeze(0) + 64 * stream
        return hash_uniform(self.seed, self.ids.unsqueeze(1), counter.unsqueeze(1), idx)

    def _normal(self, counter: Tensor, stream: int, n: int) -> Tensor:
        u = self._uniform(counter, stream, 2 * n)
        return torch.sqrt(-2.0 * torch.log(u[:, :n].clamp_min(1e-7))) * torch.cos(2 * math.pi * u[:, n:])

    # ------------------------------------------------------------------ reset
    def reset(self, mask: Tensor | None = None, *, task: str = "approach") -> None:
        """Start new episodes for the robots in ``mask [N]`` (bool; None: all), drawn from the
        ``task`` start distribution (:data:`START_KINDS`), keyed on (seed, robot, episode).

        * ``approach``: robot near the centre, any heading; ball 0.5-1.5 m away at any bearing.
        * ``acquire``: ball 0.4-1.2 m away within 1.2 rad of the heading.
        * ``trap``: robot still; ball at rest in the chin zone (half the episodes) or just
          outside it; head at a random pose.
        """
        check_choice("task", task, START_KINDS)
        m = torch.ones(self.num_robots, dtype=torch.bool, device=self.device) if mask is None else mask.to(torch.bool)
        u = self._uniform(self.episode, _STREAM_RESET, 8)
        hl, hw = self.half
        pose = torch.stack([(u[:, 0] - 0.5) * 0.5 * hl, (u[:, 1] - 0.5) * 0.5 * hw,
                            (u[:, 2] * 2 - 1) * math.pi], 1)
        head = torch.zeros(self.num_robots, 3, device=self.device)
        if task == "trap":
            pose[:, 2] = 0.0
            inside = u[:, 3] < 0.5
            z0, z1, zy = self.config.chin_zone
            bx = torch.where(inside, z0 + 0.01 + (z1 - z0 - 0.02) * u[:, 4], z1 + 0.04 + 0.1 * u[:, 4])
            by = torch.where(inside, (u[:, 5] * 2 - 1) * (zy - 0.01), (u[:, 5] * 2 - 1) * 0.12)
            rel = torch.stack([bx, by], 1)
            head = torch.stack([(u[:, 6] * 2 - 1) * 0.5, -0.5 + 0.7 * u[:, 7], 0.6 * u[:, 3].mul(7).frac()], 1)
            self.trappable = torch.where(m, inside, self.trappable)
        else:
            near, far, span = (0.5, 1.5, math.pi) if task == "approach" else (0.4, 1.2, 1.2)
            d = near + (far - near) * u[:, 3]
            b = (u[:, 4] * 2 - 1) * span
            rel = torch.stack([d * torch.cos(b), d * torch.sin(b)], 1)
            head[:, 1] = -0.2
            self.trappable = torch.where(m, torch.zeros_like(m), self.trappable)
        c, s = torch.cos(pose[:, 2]), torch.sin(pose[:, 2])
        ball = pose[:, :2] + torch.stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]], 1)
        lim = torch.tensor([hl - self.ball_r, hw - self.ball_r], device=self.device)
        ball = torch.maximum(torch.minimum(ball, lim), -lim)
        mm = m.unsqueeze(1)
        self.pose = torch.where(mm, pose, self.pose)
        self.ball = torch.where(mm, ball, self.ball)
        self.ball_vel = torch.where(mm, torch.zeros_like(self.ball_vel), self.ball_vel)
        self.head = torch.where(mm, head, self.head)
        self.head_cmd = torch.where(mm, head, self.head_cmd)
        self.trapped &= ~m
        self.trap_closed &= ~m
        self.t = torch.where(m, torch.zeros_like(self.t), self.t)
        self.episode += m.long()
        self._see(m)

    # ------------------------------------------------------------------ step
    def step(self, walk: Tensor, head: Tensor) -> None:
        """One control period for every robot.

        Args:
            walk: ``[N, 3]`` forward, strafe (left +), turn (left +) in [-1, 1] (clipped),
                fractions of :attr:`top_speed`.
            head: ``[N, 3]`` commanded (pan, tilt, mouth) [rad] (clipped to the limits).

        Non-finite commands (defined, no host sync): a NaN walk entry is 0 (that axis does not
        move), a NaN head entry holds that joint where it is; +-inf saturate like any value
        beyond the limits. So a NaN from a learner can never put a NaN into the world's state.
        """
        c, dt = self.config, self.config.dt
        if walk.shape != (self.num_robots, 3) or head.shape != (self.num_robots, 3):
            raise ValueError(f"walk and head must be [{self.num_robots}, 3], got {list(walk.shape)}, {list(head.shape)}")
        walk = torch.nan_to_num(walk, nan=0.0)
        head = torch.where(torch.isnan(head), self.head, head)
        v = walk.clamp(-1.0, 1.0) * self.top_speed * dt  # [N, 3] step in the robot frame
        if c.noise:
            n = self._normal(self.tick, _STREAM_WALK, 3)
            moving = (walk.abs() > 1e-3).any(1, keepdim=True)
            v = v + moving * n * (self.noise_rel * v.abs() + self.noise_abs)
        th = self.pose[:, 2]
        mid = th + 0.5 * v[:, 2]
        cm, sm = torch.cos(mid), torch.sin(mid)
        old_xy = self.pose[:, :2]
        xy = old_xy + torch.stack([v[:, 0] * cm - v[:, 1] * sm, v[:, 0] * sm + v[:, 1] * cm], 1)
        hl, hw = self.half
        lim = torch.tensor([hl - self.robot_r, hw - self.robot_r], device=self.device)
        xy = torch.maximum(torch.minimum(xy, lim), -lim)
        th = torch.remainder(th + v[:, 2] + math.pi, 2 * math.pi) - math.pi
        self.pose = torch.cat([xy, th.unsqueeze(1)], 1)
        rvel = (xy - old_xy) / dt
        # head servos: close servo_gain of the error, at most rate per period
        self.head_cmd = torch.maximum(torch.minimum(head, self.hi), self.lo)
        err = self.head_cmd - self.head
        self.head = self.head + torch.maximum(torch.minimum(c.servo_gain * err, self.rate), -self.rate)
        # ball: held, pushed, rolling
        rel = self._to_robot(self.ball)
        z0, z1, zy = c.chin_zone
        in_zone = (rel[:, 0] >= z0) & (rel[:, 0] <= z1) & (rel[:, 1].abs() <= zy)
        down = self.head[:, 1] <= c.trap_tilt
        self.trap_closed |= down
        self.trapped = (self.trapped | (down & in_zone)) & (self.head[:, 1] <= c.release_tilt)
        held_rel = torch.stack([rel[:, 0].clamp(z0, z1), rel[:, 1].clamp(-zy, zy)], 1)
        held = self._to_world(held_rel)
        ball, bv = self._roll(self.ball, self.ball_vel, dt)
        contact = self.robot_r + self.ball_r
        delta = ball - xy
        dist = delta.norm(dim=1, keepdim=True).clamp_min(1e-9)
        nrm = delta / dist
        inside = dist < contact
        pushed = xy + nrm * contact
        vn = ((rvel * nrm).sum(1, keepdim=True) * self.soccer.robot.push_gain)
        bvn = (bv * nrm).sum(1, keepdim=True)
        bv = torch.where(inside & (vn > bvn), bv + (vn - bvn) * nrm, bv)
        ball = torch.where(inside, pushed, ball)
        t = self.trapped.unsqueeze(1)
        self.ball = torch.where(t, held, ball)
        self.ball_vel = torch.where(t, torch.zeros_like(bv), bv)
        # the mouth is propped open by a trapped ball
        mouth = torch.where(self.trapped, self.head[:, 2].clamp_min(c.mouth_ball), self.head[:, 2])
        self.head = torch.cat([self.head[:, :2], mouth.unsqueeze(1)], 1)
        self.tick += 1
        self.t += 1
        self._see(None)

    def _roll(self, pos: Tensor, vel: Tensor, dt: Tensor) -> tuple[Tensor, Tensor]:
        b = self.soccer.ball
        speed = vel.norm(dim=1, keepdim=True)
        new = (speed - b.friction * dt).clamp_min(0.0)
        vel = vel * (new / speed.clamp_min(1e-9))
        pos = pos + vel * dt
        hl, hw = self.half
        lim = torch.tensor([hl - self.ball_r, hw - self.ball_r], device=self.device)
        out = pos.abs() > lim
        pos = torch.where(out, torch.sign(pos) * (2 * lim - pos.abs()), pos)
        vel = torch.where(out, -vel * b.restitution, vel)
        return pos, vel

    def _to_robot(self, p: Tensor) -> Tensor:
        d = p - self.pose[:, :2]
        c, s = torch.cos(self.pose[:, 2]), torch.sin(self.pose[:, 2])
        return torch.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], 1)

    def _to_world(self, r: Tensor) -> Tensor:
        c, s = torch.cos(self.pose[:, 2]), torch.sin(self.pose[:, 2])
        return self.pose[:, :2] + torch.stack([c * r[:, 0] - s * r[:, 1], s * r[:, 0] + c * r[:, 1]], 1)

    # ------------------------------------------------------------------ perception
    def _see(self, mask: Tensor | None) -> None:
        c = self.config
        rel = self._to_robot(self.ball)
        pan, tilt = self.head[:, 0], self.head[:, 1]
        cp, sp, ct, stl = torch.cos(pan), torch.sin(pan), torch.cos(tilt), torch.sin(tilt)
        f = torch.stack([ct * cp, ct * sp, stl], 1)
        left = torch.stack([-sp, cp, torch.zeros_like(sp)], 1)
        up = torch.stack([-stl * cp, -stl * sp, ct], 1)
        cam = torch.tensor([c.neck[0], 0.0, c.neck[1]], device=self.device) + c.camera_offset * f
        d = torch.cat([rel, torch.full_like(rel[:, :1], self.ball_r)], 1) - cam
        df, dl, du = (d * f).sum(1), (d * left).sum(1), (d * up).sum(1)
        ahead = df > 0.02
        dfs = torch.where(ahead, df, torch.ones_like(df))
        h, v = dl / (dfs * self.tan_h), du / (dfs * self.tan_v)
        s = self.ball_r / d.norm(dim=1).clamp_min(1e-6) / self.tan_h
        if c.noise:
            n = self._normal(self.tick, _STREAM_CAMERA, 3)
            p = self.soccer.perception
            h = h + n[:, 0] * p.bearing_noise / self.tan_h
            v = v + n[:, 1] * p.bearing_noise / self.tan_v
            s = s * (1.0 + p.size_noise * n[:, 2])
        z0, z1, zy = c.chin_zone
        under_chin = (rel[:, 0] <= z1 + 0.02) & (rel[:, 1].abs() <= zy + 0.02) & (tilt <= c.occlude_tilt)
        seen = ahead & (h.abs() <= 1.0) & (v.abs() <= 1.0) & (s >= self.min_s) & ~under_chin
        blob = torch.where(seen.unsqueeze(1), torch.stack([h, v, s], 1), torch.zeros(self.num_robots, 3, device=self.device))
        self._blob = blob if mask is None else torch.where(mask.unsqueeze(1), blob, self._blob)

    def blob(self) -> Tensor:
        """``[N, 3]`` the ball blob (h, v, s) seen after the last step; (0, 0, 0) if unseen.
        h: image x, +1 the left edge; v: image y, +1 the top edge; s: apparent radius / half
        image width."""
        return self._blob

    def ball_relative(self) -> Tensor:
        """``[N, 2]`` true (distance [m], bearing [rad]) of the ball from the body centre."""
        rel = self._to_robot(self.ball)
        return torch.stack([rel.norm(dim=1), torch.atan2(rel[:, 1], rel[:, 0])], 1)

    def snapshot(self) -> dict[str, Tensor]:
        """A copy of every state tensor (restore with :meth:`restore`)."""
        return {k: getattr(self, k).clone() for k in _STATE}

    def restore(self, snap: dict[str, Tensor]) -> None:
        for k in _STATE:
            setattr(self, k, snap[k].clone())


_STATE = ("pose", "ball", "ball_vel", "head", "head_cmd", "trapped", "trap_closed", "tick", "t", "episode",
          "_blob", "trappable")
