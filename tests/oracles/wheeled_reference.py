"""Reference implementations of the same physics, for tests and benchmarks (not the fast path).

* :func:`torch_step` / :func:`torch_sense`: the step written in plain vectorised torch over
  ``[N, W]`` and ``[N, R, W]`` tensors (disc footprint, no noise or torch-RNG noise). Tests use
  it as an oracle for the Warp kernel; ``benchmarks/wheeled_step.py`` times it as peer (b).
* :class:`NumpyWheeledEnv`: one robot as a ``gymnasium.Env`` in NumPy, what a user would
  otherwise write; the benchmark loops over many of them as peer (c).
* :func:`footprint_overlaps`: whether robots' footprints (disc or rectangle) overlap walls,
  for the no-tunnelling tests.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from fuzzyrl.envs.wheeled.kernels import SKIN
from fuzzyrl.envs.wheeled.model import Model

__all__ = ["torch_step", "torch_sense", "footprint_overlaps", "NumpyWheeledEnv"]

_BIG = 1.0e30


def _walls(model: Model) -> tuple[torch.Tensor, torch.Tensor]:
    walls = model.walls  # [N, W, 4]
    valid = torch.arange(walls.shape[1], device=walls.device)[None, :] < model.wall_count[:, None]
    return walls, valid


def _capsule_toi(p, d, a, b, r):
    """Torch version of ``kernels.capsule_toi`` over broadcast shapes ``[..., 2]``."""
    e = b - a
    l2 = (e * e).sum(-1)
    n = torch.stack([-e[..., 1], e[..., 0]], -1) / l2.sqrt()[..., None]
    s0 = ((p - a) * n).sum(-1)
    side = torch.where(s0 >= 0, 1.0, -1.0)
    approach = -(d * n).sum(-1) * side
    moving_in = approach > 1e-12
    t_line = (
        (s0 * side - r) / torch.where(moving_in, approach, torch.ones_like(approach))
    ).clamp_min(0)
    q = p + d * t_line.clamp_max(1.0)[..., None]
    u = ((q - a) * e).sum(-1) / l2
    best = torch.where(
        moving_in & (u >= 0) & (u <= 1) & (t_line <= 1), t_line, torch.full_like(t_line, _BIG)
    )
    dd = (d * d).sum(-1).clamp_min(1e-30)
    for c in (a, b):
        f = p - c
        bc = (f * d).sum(-1)
        disc = bc * bc - dd * ((f * f).sum(-1) - r * r)
        t = ((-bc - disc.clamp_min(0).sqrt()) / dd).clamp_min(0)
        best = torch.where((disc >= 0) & (bc < 0) & (t <= 1), torch.minimum(best, t), best)
    return best


def torch_sense(model: Model, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Noise-free readings at ``pose [N, 3]``: ``(ranges [N, S], beacon [N, 3])``."""
    walls, valid = _walls(model)
    x, y, th = pose[:, 0:1], pose[:, 1:2], pose[:, 2:3]
    c, s = torch.cos(th), torch.sin(th)
    rays = model.rays  # [R, 4] body frame
    ox = x + c * rays[None, :, 0] - s * rays[None, :, 1]  # [N, R]
    oy = y + s * rays[None, :, 0] + c * rays[None, :, 1]
    dx = c * rays[None, :, 2] - s * rays[None, :, 3]
    dy = s * rays[None, :, 2] + c * rays[None, :, 3]
    ax, ay = walls[:, None, :, 0], walls[:, None, :, 1]  # [N, 1, W]
    ex, ey = walls[:, None, :, 2] - ax, walls[:, None, :, 3] - ay
    hx, hy = ax - ox[..., None], ay - oy[..., None]  # [N, R, W]
    den = dx[..., None] * ey - dy[..., None] * ex
    t = (hx * ey - hy * ex) / den
    u = (hx * dy[..., None] - hy * dx[..., None]) / den
    ok = (t >= 0) & (u >= 0) & (u <= 1) & valid[:, None, :]
    best = torch.where(ok, t, torch.full_like(t, _BIG)).amin(-1)
    best = torch.minimum(best, model.ray_range[None, :])  # [N, R]
    S = model.num_sensors
    par = model.sensor_par[:S, 0]
    ranges = par[None, :].expand(pose.shape[0], S).clone()
    keep = model.ray_sensor >= 0
    idx = model.ray_sensor[keep].long()[None, :].expand(pose.shape[0], -1)
    ranges = ranges.scatter_reduce(1, idx, best[:, keep], reduce="amin")
    goals = model.goals
    gx, gy = goals[:, 0] - pose[:, 0], goals[:, 1] - pose[:, 1]
    dist = torch.sqrt(gx * gx + gy * gy)
    bearing = torch.remainder(torch.atan2(gy, gx) - pose[:, 2] + math.pi, 2 * math.pi) - math.pi
    has = goals[:, 2] > 0
    beacon = torch.where(
        has[:, None],
        torch.stack([bearing, dist, torch.ones_like(dist)], -1),
        torch.zeros(pose.shape[0], 3, device=pose.device),
    )
    return ranges, beacon


def torch_step(
    model: Model,
    pose: torch.Tensor,
    wheels: torch.Tensor,
    dt: float | None = None,
    *,
    noise: bool = False,
    generator: torch.Generator | None = None,
):
    """One step of the disc robot in plain torch.

    Returns ``(pose [N, 3], bumper [N], travel [N], ranges [N, S], beacon [N, 3])``. With
    ``noise``, Gaussian wheel and sensor noise from torch's RNG (not keyed like the kernel's).
    """
    if model.robot.footprint != "disc":
        raise NotImplementedError("torch_step models the disc footprint only")
    dt = model.dt if dt is None else dt
    r = model.robot
    w = torch.nan_to_num(wheels, nan=0.0).clamp(-r.max_wheel_speed, r.max_wheel_speed)
    if noise:
        sd = r.wheel_noise_abs + r.wheel_noise_rel * w.abs()
        w = w + sd * torch.randn(w.shape, generator=generator, device=w.device)
    v = 0.5 * (w[:, 0] + w[:, 1])
    turn = (w[:, 1] - w[:, 0]) / r.wheel_track * dt
    half = 0.5 * turn
    small = half.abs() < 1e-4
    sinc = torch.where(
        small,
        1 - half * half / 6,
        torch.sin(half) / torch.where(small, torch.ones_like(half), half),
    )
    chord = v * dt * sinc
    heading = pose[:, 2] + half
    d = torch.stack([chord * torch.cos(heading), chord * torch.sin(heading)], -1)  # [N, 2]
    walls, valid = _walls(model)
    toi = _capsule_toi(
        pose[:, None, :2], d[:, None, :], walls[..., :2], walls[..., 2:], r.width / 2 + SKIN
    )
    toi = torch.where(valid, toi, torch.full_like(toi, _BIG)).amin(-1)
    hit = toi <= 1
    g = torch.where(hit, toi, torch.ones_like(toi))
    xy = pose[:, :2] + g[:, None] * d
    th = torch.remainder(pose[:, 2] + g * turn + math.pi, 2 * math.pi) - math.pi
    new_pose = torch.cat([xy, th[:, None]], -1)
    ranges, beacon = torch_sense(model, new_pose)
    if noise:
        par = model.sensor_par[: model.num_sensors]
        noisy = ranges + (par[:, 1] + par[:, 2] * ranges) * torch.randn(
            ranges.shape, generator=generator, device=ranges.device
        )
        ranges = torch.where(
            ranges < par[:, 0], noisy.clamp(min=torch.zeros_like(par[:, 0]), max=par[:, 0]), ranges
        )
    return new_pose, hit, g * v * dt, ranges, beacon


def footprint_overlaps(model: Model, pose: torch.Tensor, margin: float = 0.0) -> torch.Tensor:
    """``[N]`` bool: the robot's footprint at ``pose [N, 3]`` comes closer than ``-margin`` to a
    wall, i.e. overlaps it by more than ``margin`` (m). Exact for disc and rectangle."""
    walls, valid = _walls(model)
    pose = pose.double()
    walls = walls.double()
    a, b = walls[..., :2], walls[..., 2:]
    rb = model.robot
    if rb.footprint == "disc":
        p = pose[:, None, :2]
        e = b - a
        u = (((p - a) * e).sum(-1) / (e * e).sum(-1)).clamp(0, 1)
        dist = torch.linalg.vector_norm(p - (a + u[..., None] * e), dim=-1)
        return ((dist < rb.width / 2 - margin) & valid).any(-1)
    # rectangle: shrink by margin, then segment-vs-box in the body frame (slab clipping)
    hx, hy = rb.length / 2 - margin, rb.width / 2 - margin
    c, s = torch.cos(pose[:, 2])[:, None], torch.sin(pose[:, 2])[:, None]

    def body(q):
        qx, qy = q[..., 0] - pose[:, None, 0], q[..., 1] - pose[:, None, 1]
        return torch.stack([c * qx + s * qy - rb.body_offset, -s * qx + c * qy], -1)

    pa, pb = body(a), body(b)
    d = pb - pa
    t0 = torch.zeros(pa.shape[:-1], dtype=pa.dtype)
    t1 = torch.ones(pa.shape[:-1], dtype=pa.dtype)
    for k, h in ((0, hx), (1, hy)):
        dk, pk = d[..., k], pa[..., k]
        par = dk.abs() < 1e-15
        inside = pk.abs() < h
        ta = (-h - pk) / torch.where(par, torch.ones_like(dk), dk)
        tb = (h - pk) / torch.where(par, torch.ones_like(dk), dk)
        lo, hi = torch.minimum(ta, tb), torch.maximum(ta, tb)
        t0 = torch.where(
            par, torch.where(inside, t0, torch.full_like(t0, 2.0)), torch.maximum(t0, lo)
        )
        t1 = torch.where(
            par, torch.where(inside, t1, torch.full_like(t1, -1.0)), torch.minimum(t1, hi)
        )
    return ((t0 < t1) & valid).any(-1)


class NumpyWheeledEnv(gym.Env):
    """One disc robot with range sensors in NumPy, as a ``gymnasium.Env`` (peer (c)).

    Same kinematics, collision (swept disc) and ray casting as the kernel, written the way a
    single-robot Gymnasium env usually is: NumPy over walls and rays, one robot per instance.
    Construct from a :class:`Model` (robot 0's map and layout are used).
    """

    def __init__(self, model: Model, seed: int = 0):
        m = model.maps[int(model.map_id[0])]
        self.walls = m.segments.astype(np.float64)
        self.start = m.start[0].astype(np.float64)
        self.robot = model.robot
        self.dt = model.dt
        lay = model.layout
        self.rays = []
        self.ray_sensor = []
        for j, s in enumerate(lay.sensors):
            for a in s.ray_angles():
                self.rays.append((s.x, s.y, a, s.max_range))
                self.ray_sensor.append(j)
        self.rays = np.asarray(self.rays)
        self.ray_sensor = np.asarray(self.ray_sensor)
        self.max_range = np.asarray([s.max_range for s in lay.sensors])
        self.noise = np.asarray([[s.noise_abs, s.noise_rel] for s in lay.sensors])
        vmax = self.robot.max_wheel_speed
        self.action_space = spaces.Box(-vmax, vmax, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(
            0.0, float(self.max_range.max()), shape=(len(lay.sensors),), dtype=np.float32
        )
        self.rng = np.random.default_rng(seed)
        self.pose = self.start.copy()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.pose = self.start.copy()
        return self._sense(), {}

    def _toi(self, p, d, r):
        a, b = self.walls[:, :2], self.walls[:, 2:]
        e = b - a
        l2 = (e * e).sum(1)
        n = np.stack([-e[:, 1], e[:, 0]], 1) / np.sqrt(l2)[:, None]
        s0 = ((p - a) * n).sum(1)
        side = np.where(s0 >= 0, 1.0, -1.0)
        approach = -(n @ d) * side
        moving_in = approach > 1e-12
        with np.errstate(divide="ignore", invalid="ignore"):
            t_line = np.maximum((s0 * side - r) / np.where(moving_in, approach, 1.0), 0.0)
        q = p + np.minimum(t_line, 1.0)[:, None] * d
        u = ((q - a) * e).sum(1) / l2
        best = np.where(moving_in & (u >= 0) & (u <= 1) & (t_line <= 1), t_line, _BIG)
        dd = max(float(d @ d), 1e-30)
        for c in (a, b):
            f = p - c
            bc = f @ d
            disc = bc * bc - dd * ((f * f).sum(1) - r * r)
            t = np.maximum((-bc - np.sqrt(np.maximum(disc, 0))) / dd, 0.0)
            best = np.where((disc >= 0) & (bc < 0) & (t <= 1), np.minimum(best, t), best)
        return best.min()

    def _sense(self):
        x, y, th = self.pose
        c, s = math.cos(th), math.sin(th)
        ox = x + c * self.rays[:, 0] - s * self.rays[:, 1]
        oy = y + s * self.rays[:, 0] + c * self.rays[:, 1]
        dx, dy = np.cos(th + self.rays[:, 2]), np.sin(th + self.rays[:, 2])
        ax, ay = self.walls[None, :, 0], self.walls[None, :, 1]
        ex, ey = self.walls[None, :, 2] - ax, self.walls[None, :, 3] - ay
        hx, hy = ax - ox[:, None], ay - oy[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            den = dx[:, None] * ey - dy[:, None] * ex
            t = (hx * ey - hy * ex) / den
            u = (hx * dy[:, None] - hy * dx[:, None]) / den
        best = np.where((t >= 0) & (u >= 0) & (u <= 1), t, _BIG).min(1)
        best = np.minimum(best, self.rays[:, 3])
        ranges = self.max_range.copy()
        np.minimum.at(ranges, self.ray_sensor, best)
        noisy = ranges + (self.noise[:, 0] + self.noise[:, 1] * ranges) * self.rng.standard_normal(
            len(ranges)
        )
        ranges = np.where(ranges < self.max_range, np.clip(noisy, 0.0, self.max_range), ranges)
        return ranges.astype(np.float32)

    def step(self, action):
        r = self.robot
        w = np.clip(np.asarray(action, dtype=np.float64), -r.max_wheel_speed, r.max_wheel_speed)
        w = w + (r.wheel_noise_abs + r.wheel_noise_rel * np.abs(w)) * self.rng.standard_normal(2)
        v = 0.5 * (w[0] + w[1])
        turn = (w[1] - w[0]) / r.wheel_track * self.dt
        half = 0.5 * turn
        sinc = 1 - half * half / 6 if abs(half) < 1e-4 else math.sin(half) / half
        chord = v * self.dt * sinc
        d = np.array([chord * math.cos(self.pose[2] + half), chord * math.sin(self.pose[2] + half)])
        toi = self._toi(self.pose[:2], d, r.width / 2 + SKIN)
        hit = toi <= 1
        g = toi if hit else 1.0
        self.pose[:2] += g * d
        self.pose[2] = (self.pose[2] + g * turn + math.pi) % (2 * math.pi) - math.pi
        reward = g * v * self.dt - float(hit)
        return self._sense(), reward, bool(hit), False, {}
