"""Model (static), State (time-varying) and Control (input) of a fleet of N wheeled robots.

The split follows Newton: a :class:`Model` holds what does not change during a rollout (maps,
robot geometry, sensor layout, control period), a :class:`State` what does (poses, odometry,
bumpers, readings), a :class:`Control` the wheel speeds. All are torch tensors ``[N, ...]`` on
one device (struct of arrays); each keeps zero-copy Warp views of its tensors, made once here.
Write into the tensors in place (``state.pose[mask] = ...``) and the views stay valid; never
rebind them (``state.pose = new_tensor``).

Each robot lives in one of ``M`` maps: walls are stored once per map, padded to ``[M, W, 4]`` with
counts ``[M]``, and ``map_id [N]`` says which map each robot is in (``model.walls`` gives the
per-robot ``[N, W, 4]`` view). Many robots in one map cost no extra memory.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
import torch
import warp as wp

from fuzzyrl.warp_util import init, torch_device, view, warp_device

from .kernels import SKIN, MapArrays, RobotParams, SensorParams, StateArrays
from .kernels_tables import normal_table, padded_rays, ray_clusters
from .maps import Map, get_map
from .robot import RobotConfig, SensorLayout, p1_layout, p1_robot

__all__ = ["Model", "State", "Control", "make_state", "body_overlap"]


def body_overlap(
    walls: torch.Tensor, count: torch.Tensor, pose: torch.Tensor, geom: tuple[float, float, float, float],
    disc: bool,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Which robots' bodies overlap a wall at ``pose``: the pure, batched test the simulator's
    start and teleport checks use (torch, any device; no host sync).

    Args:
        walls: ``[K, W, 4]`` segments ``(x0, y0, x1, y1)`` in m (padded).
        count: ``[K]`` valid segments per row.
        pose: ``[K, 3]`` ``(x, y, theta)``, m and rad.
        geom: ``(hx, hy, offset, radius)`` as :attr:`Model.geom` (half length, half width and
            centre offset of a rectangle; radius of a disc), m.
        disc: the disc footprint (else the rectangle).

    Returns:
        ``overlap [K]`` bool, ``clearance [K]`` (m, centre to the nearest wall) and ``wall [K]``
        (index of the nearest wall).
    """
    hx, hy, off, radius = (float(v) for v in geom)
    valid = torch.arange(walls.shape[1], device=walls.device) < count.unsqueeze(-1)  # [K, W]
    c, s = torch.cos(pose[:, 2:3]), torch.sin(pose[:, 2:3])
    x0, y0 = walls[..., 0] - pose[:, :1], walls[..., 1] - pose[:, 1:2]
    x1, y1 = walls[..., 2] - pose[:, :1], walls[..., 3] - pose[:, 1:2]
    ex, ey = x1 - x0, y1 - y0
    t = ((-x0 * ex - y0 * ey) / (ex * ex + ey * ey).clamp_min(1e-12)).clamp(0, 1)
    dist = torch.hypot(x0 + t * ex, y0 + t * ey)
    dist = torch.where(valid, dist, torch.full_like(dist, float("inf")))
    clearance, wall = dist.min(-1)
    if disc:
        hit = dist < radius
    else:  # Liang-Barsky: does the segment, in the body frame, cut the box [-hx, hx] x [-hy, hy]?
        bx0, by0 = c * x0 + s * y0 - off, -s * x0 + c * y0
        bx1, by1 = c * x1 + s * y1 - off, -s * x1 + c * y1
        dx, dy = bx1 - bx0, by1 - by0
        lo, up = torch.zeros_like(dx), torch.ones_like(dx)
        hit = torch.ones_like(valid)
        for p, q in ((-dx, bx0 + hx), (dx, hx - bx0), (-dy, by0 + hy), (dy, hy - by0)):
            ratio = q / torch.where(p == 0, torch.ones_like(p), p)
            hit = hit & ~((p == 0) & (q < 0))
            lo = torch.where(p < 0, torch.maximum(lo, ratio), lo)
            up = torch.where(p > 0, torch.minimum(up, ratio), up)
        hit = hit & (lo <= up)
    return (hit & valid).any(-1), clearance, wall


def _check_starts(maps: Sequence[Map], geom, disc: bool) -> None:
    """Refuse a map whose start pose puts the robot's body on or across a wall."""
    for m in maps:
        k = len(m.start)
        walls = torch.tensor(m.segments, dtype=torch.float64).expand(k, -1, -1)
        count = torch.full((k,), m.num_segments)
        hit, clear, wall = body_overlap(walls, count, torch.tensor(m.start, dtype=torch.float64), geom, disc)
        if bool(hit.any()):
            i = int(torch.nonzero(hit)[0])
            shape = f"disc of radius {geom[3]:g} m" if disc else f"{2 * geom[0]:g} x {2 * geom[1]:g} m rectangle"
            raise ValueError(
                f"map {m.name!r} ({m.source or 'in code'}): start {i} {tuple(round(float(v), 4) for v in m.start[i])} "
                f"puts the robot's body ({shape}) on a wall: clearance {float(clear[i]):.4g} m to segment "
                f"{int(wall[i])} {m.segments[int(wall[i])].tolist()}"
            )


class Model:
    """Static data of N robots: maps, robot geometry, sensor layout, control period.

    Args:
        maps: one map or a list of maps (built-in names, file paths or :class:`Map`).
        num_robots: N.
        robot: geometry and limits (default: P1's robot).
        layout: sensors (default: P1's seven sonars + beacon).
        dt: control period T (s).
        map_id: ``[N]`` index into ``maps`` for each robot (default: robot i in map ``i % M``).
        noise: ``False`` switches every noise source off (motion, sensors, beacon).
        cull: test each cluster of rays only against walls near the box it can reach (exact;
            ``False`` tests every ray against every wall, for benchmarks and checks).
        device: torch device (``"cpu"`` or ``"cuda[:k]"``); Warp runs on the same device.

    Attributes (tensors on ``device``): ``map_walls [M, W, 4]`` (m), ``map_wall_count [M]``,
    ``map_goals [M, 3]`` (x, y, radius; radius 0 = no goal), ``map_exits [M, E, 4]``,
    ``map_exit_count [M]``, ``map_starts [M, S, 3]``, ``map_start_count [M]``, ``map_id [N]``,
    ``rays [R, 4]`` (body-frame origin and direction cosines), ``ray_range [R]``,
    ``ray_sensor [R]`` (sensor index, -1 for padding), ``clusters`` (ray ranges of similar
    direction), ``covers [4, 4]`` (body-frame box each cluster can reach), ``sensor_par [S, 3]``
    (max range, noise abs, noise rel).
    """

    def __init__(
        self,
        maps: Map | str | Sequence[Map | str],
        num_robots: int,
        *,
        robot: RobotConfig | None = None,
        layout: SensorLayout | None = None,
        dt: float = 0.1,
        map_id: torch.Tensor | Sequence[int] | None = None,
        noise: bool = True,
        cull: bool = True,
        device: str | torch.device = "cpu",
    ):
        init()
        if num_robots < 1:
            raise ValueError(f"num_robots: expected >= 1, got {num_robots}")
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt: expected a positive control period in seconds, got {dt}")
        if isinstance(maps, (Map, str)) or hasattr(maps, "__fspath__"):
            maps = [maps]
        self.maps: list[Map] = [get_map(m) for m in maps]
        self.num_robots = int(num_robots)
        self.robot = robot if robot is not None else p1_robot()
        self.layout = layout if layout is not None else p1_layout()
        self.dt = float(dt)
        self.noise = bool(noise)
        self.cull = bool(cull)
        self.device = torch_device(device)
        self.wp_device = warp_device(self.device)
        dev = self.device
        M = len(self.maps)

        W = max(m.num_segments for m in self.maps)
        E = max(1, max(len(m.exits) for m in self.maps))
        S = max(len(m.start) for m in self.maps)
        walls = np.zeros((M, W, 4), np.float32)
        exits = np.zeros((M, E, 4), np.float32)
        starts = np.zeros((M, S, 3), np.float32)
        goals = np.zeros((M, 3), np.float32)
        for k, m in enumerate(self.maps):
            walls[k, : m.num_segments] = m.segments
            exits[k, : len(m.exits)] = m.exits
            starts[k, : len(m.start)] = m.start
            if m.goal is not None:
                goals[k] = m.goal
        f32 = dict(dtype=torch.float32, device=dev)
        i32 = dict(dtype=torch.int32, device=dev)
        self.map_walls = torch.tensor(walls, **f32)
        self.map_wall_count = torch.tensor([m.num_segments for m in self.maps], **i32)
        self.map_exits = torch.tensor(exits, **f32)
        self.map_exit_count = torch.tensor([len(m.exits) for m in self.maps], **i32)
        self.map_starts = torch.tensor(starts, **f32)
        self.map_start_count = torch.tensor([len(m.start) for m in self.maps], **i32)
        self.map_goals = torch.tensor(goals, **f32)
        if map_id is None:
            ids = torch.arange(self.num_robots, **i32) % M
        else:
            ids = torch.as_tensor(map_id, device=dev).to(torch.int32).reshape(-1)
            if ids.shape != (self.num_robots,):
                raise ValueError(
                    f"map_id: expected shape [{self.num_robots}], got {list(ids.shape)}"
                )
            if ids.numel() and (int(ids.min()) < 0 or int(ids.max()) >= M):
                raise ValueError(f"map_id: values must be in [0, {M - 1}] (there are {M} maps)")
        self.map_id = ids.contiguous().clone()

        # sensor tables: one row per ray, grouped into direction clusters each padded to a
        # multiple of 4 (see kernels.ray_clusters); one row per sensor
        all_rays = []
        for j, s in enumerate(self.layout.sensors):
            for a in s.ray_angles():
                all_rays.append((j, s.x, s.y, a, s.max_range))
        rays, ray_range, ray_sensor, clusters, covers = [], [], [], [], []
        for group in ray_clusters([q[3] for q in all_rays]):
            start = len(rays)
            xs, ys = [], []
            for q in group:
                j, sx, sy, a, mr = all_rays[q]
                rays.append([sx, sy, math.cos(a), math.sin(a)])
                ray_range.append(mr)
                ray_sensor.append(j)
                xs += [sx, sx + mr * math.cos(a)]
                ys += [sy, sy + mr * math.sin(a)]
            while len(rays) < start + padded_rays(len(group)):
                rays.append([0.0, 0.0, 1.0, 0.0])
                ray_range.append(0.0)
                ray_sensor.append(-1)
            clusters.append((start, len(rays)))
            if cull and xs:
                covers.append([min(xs) - 1e-3, min(ys) - 1e-3, max(xs) + 1e-3, max(ys) + 1e-3])
            else:
                covers.append([-1e30, -1e30, 1e30, 1e30])
        while len(covers) < 4:
            covers.append([1e30, 1e30, -1e30, -1e30])  # unused slot: meets nothing
        self.clusters = tuple(clusters)
        # farthest body-frame point any ray reaches: walls farther than this are never seen
        self.sense_reach = (
            1e30
            if not cull
            else max(
                [
                    math.hypot(max(abs(c[0]), abs(c[2])), max(abs(c[1]), abs(c[3])))
                    for c in covers[: len(clusters)]
                ]
                + [0.0]
            )
        )
        self.num_rays = len(rays)
        self.rays = torch.tensor(rays, **f32)
        self.ray_range = torch.tensor(ray_range, **f32)
        self.ray_sensor = torch.tensor(ray_sensor, **i32)
        self.covers = torch.tensor(covers, **f32)
        par = [[s.max_range, s.noise_abs, s.noise_rel] for s in self.layout.sensors] or [
            [0.0, 0.0, 0.0]
        ]
        self.sensor_par = torch.tensor(par, **f32)
        self.num_sensors = self.layout.num_sensors

        r = self.robot
        if r.footprint == "disc":
            self.geom = wp.vec4(r.width / 2, 0.0, 0.0, r.width / 2)
        else:
            self.geom = wp.vec4(r.length / 2, r.width / 2, r.body_offset, r.radius)
        self.skin = SKIN
        # radius within which the sensing pass lists walls for the next step's collision test:
        # the robot plus the longest move at full speed with 4.1-sigma wheel noise, plus margin
        vmax = r.max_wheel_speed
        reach_move = (vmax * (1 + 4.1 * r.wheel_noise_rel) + 4.1 * r.wheel_noise_abs) * self.dt
        self.near_radius = float(r.radius + SKIN + 1.05 * reach_move + 1e-3)
        self.disc = r.footprint == "disc"
        _check_starts(self.maps, tuple(self.geom), self.disc)

        self.normal_table = torch.tensor(normal_table(), **f32)
        self._wp_ntab = view(self.normal_table)
        # the kernels' typed parameters, made once: zero-copy views of the tensors above
        self._wp_maps = _struct(
            MapArrays,
            walls=view(self.map_walls, wp.vec4),
            wall_count=view(self.map_wall_count),
            goals=view(self.map_goals, wp.vec3),
            exits=view(self.map_exits, wp.vec4),
            exit_count=view(self.map_exit_count),
            starts=view(self.map_starts, wp.vec3),
            start_count=view(self.map_start_count),
            map_id=view(self.map_id),
        )
        self._wp_robot = _struct(
            RobotParams,
            geom=self.geom,
            track=float(r.wheel_track),
            vmax=float(r.max_wheel_speed),
            wheel_noise=wp.vec2(r.wheel_noise_abs, r.wheel_noise_rel),
            skin=float(self.skin),
            near_r=float(self.near_radius),
        )
        b = self.layout.beacon
        self._wp_sensors = _struct(
            SensorParams,
            rays=view(self.rays, wp.vec4),
            ray_range=view(self.ray_range),
            ray_sensor=view(self.ray_sensor),
            par=view(self.sensor_par, wp.vec3),
            count=int(self.num_sensors),
            covers=view(self.covers, wp.vec4),
            reach=float(self.sense_reach),
            beacon_on=int(b is not None),
            beacon_noise=float(b.noise) if b else 0.0,
            beacon_occlusion=int(b.occlusion) if b else 0,
        )

    # ---- per-robot views ----------------------------------------------------------------
    @property
    def walls(self) -> torch.Tensor:
        """``[N, W, 4]`` walls of each robot's map (an expanded view when there is one map)."""
        if len(self.maps) == 1:
            return self.map_walls.expand(self.num_robots, -1, -1)
        return self.map_walls[self.map_id.long()]

    @property
    def wall_count(self) -> torch.Tensor:
        """``[N]`` number of valid walls in each robot's map."""
        return self.map_wall_count[self.map_id.long()]

    @property
    def goals(self) -> torch.Tensor:
        """``[N, 3]`` goal ``(x, y, radius)`` of each robot's map (radius 0: no goal)."""
        return self.map_goals[self.map_id.long()]

    def __repr__(self) -> str:
        names = ", ".join(m.name for m in self.maps[:4]) + (", ..." if len(self.maps) > 4 else "")
        return (
            f"Model(N={self.num_robots}, maps=[{names}], footprint={self.robot.footprint}, "
            f"sensors={self.num_sensors}, rays={self.num_rays}, dt={self.dt}, noise={self.noise}, "
            f"device={self.device})"
        )


def _struct(cls, **fields):
    """A Warp struct instance of ``cls`` with ``fields`` set."""
    out = cls()
    for name, value in fields.items():
        setattr(out, name, value)
    return out


def _as_index(mask, n: int, device) -> torch.Tensor:
    """A bool mask ``[N]`` or integer indices -> something usable as ``tensor[index]``."""
    m = torch.as_tensor(mask, device=device)
    if m.dtype == torch.bool:
        if m.shape != (n,):
            raise ValueError(f"mask: expected a bool tensor of shape [{n}], got {list(m.shape)}")
        return m
    m = m.reshape(-1).long()
    if m.numel() and (int(m.min()) < -n or int(m.max()) >= n):
        raise IndexError(f"robot index out of range for {n} robots")
    return m


@dataclass(eq=False)
class State:
    """Time-varying data of N robots (all ``[N, ...]`` tensors; update in place).

    ============== ======== ======= ===========================================================
    field          shape    unit    meaning
    ============== ======== ======= ===========================================================
    pose           [N, 3]   m, rad  x, y, heading theta in [-pi, pi)
    wheel          [N, 2]   m/s     wheel speeds executed in the last step (left, right):
                                    command, clipped, with noise, times ``frac``
    odometry       [N]      m       path length driven this episode (forward or backward)
    odometry_signed [N]     m       signed path length (reverse counts negative)
    mark_odometry  [N]      m       ``odometry`` at the last :func:`mark`
    mark_pose      [N, 3]   m, rad  pose at the last :func:`mark`
    bumper         [N]      bool    the last step was stopped by a contact
    collisions     [N]      count   contacts this episode
    escaped        [N]      bool    reached the goal disc or an exit box (sticky)
    step           [N]      count   steps this episode
    tick           [N]      count   steps since creation (keys the noise; not reset)
    episode        [N]      count   episodes started (keys random start choice)
    seed           [N]      int     noise seed
    robot_id       [N]      int     noise key (default ``arange(N)``; give a global id when
                                    sharding a fleet so noise stays per robot)
    frac           [N]      1       fraction of the last commanded step executed (1 = free)
    ranges         [N, S]   m       range readings in layout order, clipped to max range
    beacon         [N, 3]   rad, m  bearing, distance and visibility (0/1) of the goal beacon
    near           [N]      bits    walls near the pose of the last sensing pass (bit k = wall k)
    near_at        [N, 3]   m, id   that pose (x, y) and map id; a step tests only the ``near``
                                    walls while the robot is still there (internal cache)
    ============== ======== ======= ===========================================================
    """

    pose: torch.Tensor
    wheel: torch.Tensor
    odometry: torch.Tensor
    odometry_signed: torch.Tensor
    mark_odometry: torch.Tensor
    mark_pose: torch.Tensor
    bumper: torch.Tensor
    collisions: torch.Tensor
    escaped: torch.Tensor
    step: torch.Tensor
    tick: torch.Tensor
    episode: torch.Tensor
    seed: torch.Tensor
    robot_id: torch.Tensor
    frac: torch.Tensor
    ranges_buffer: torch.Tensor
    beacon: torch.Tensor
    near: torch.Tensor
    near_at: torch.Tensor
    num_sensors: int

    def __post_init__(self):
        self._all = torch.ones(self.num_robots, dtype=torch.bool, device=self.device)
        self._mask = torch.zeros(self.num_robots, dtype=torch.bool, device=self.device)
        self._control = torch.zeros(self.num_robots, 2, dtype=torch.float32, device=self.device)
        self._launches: dict = {}
        vec = {
            "pose": wp.vec3,
            "wheel": wp.vec2,
            "mark_pose": wp.vec3,
            "beacon": wp.vec3,
            "near_at": wp.vec3,
        }
        views = {name: view(getattr(self, name), vec.get(name)) for name in self.tensor_fields()}
        views["ranges"] = views.pop("ranges_buffer")
        self._wp_state = _struct(StateArrays, **views)  # the kernels' typed view, made once
        self._wp = {"_all": view(self._all)}
        self._wp["_mask"] = view(self._mask)
        self._wp["_control"] = view(self._control, wp.vec2)

    @classmethod
    def tensor_fields(cls) -> list[str]:
        return [f.name for f in fields(cls) if f.name != "num_sensors"]

    @property
    def num_robots(self) -> int:
        return int(self.pose.shape[0])

    @property
    def device(self) -> torch.device:
        return self.pose.device

    @property
    def ranges(self) -> torch.Tensor:
        """``[N, S]`` range readings (m), in the layout's sensor order."""
        return self.ranges_buffer[:, : self.num_sensors]

    def distance_since_mark(self) -> torch.Tensor:
        """``[N]`` path length (m) driven since the last :func:`mark` (forward or backward)."""
        return self.odometry - self.mark_odometry

    def displacement_since_mark(self) -> torch.Tensor:
        """``[N]`` straight-line distance (m) from the pose at the last :func:`mark`."""
        return torch.linalg.vector_norm(self.pose[:, :2] - self.mark_pose[:, :2], dim=-1)

    def clone(self) -> State:
        """An independent copy (new tensors and views), e.g. a snapshot to restore later."""
        return State(
            **{n: getattr(self, n).clone() for n in self.tensor_fields()},
            num_sensors=self.num_sensors,
        )

    def copy_(self, other: State, mask=None) -> State:
        """Copy every field from ``other`` (all robots, or those in ``mask``) in place."""
        if mask is None:
            for n in self.tensor_fields():
                getattr(self, n).copy_(getattr(other, n))
            return self
        idx = _as_index(mask, self.num_robots, self.device)
        for n in self.tensor_fields():
            getattr(self, n)[idx] = getattr(other, n)[idx]
        return self


@dataclass(eq=False)
class Control:
    """Wheel speeds ``[N, 2]`` (left, right) in m/s; negative drives backwards.

    Keep one Control and write into ``wheels`` in place: its Warp view is made once.
    """

    wheels: torch.Tensor

    def __post_init__(self):
        if self.wheels.ndim != 2 or self.wheels.shape[1] != 2:
            raise ValueError(f"wheels: expected shape [N, 2], got {list(self.wheels.shape)}")
        if self.wheels.dtype != torch.float32 or not self.wheels.is_contiguous():
            raise ValueError("wheels: expected a contiguous float32 tensor")
        self._wp = view(self.wheels, wp.vec2)

    @classmethod
    def zeros(cls, num_robots: int, device="cpu") -> Control:
        return cls(torch.zeros(num_robots, 2, dtype=torch.float32, device=device))


def make_state(
    model: Model, *, seed: int | torch.Tensor = 0, robot_id: torch.Tensor | None = None
) -> State:
    """A fresh State for ``model`` (poses unset: call :func:`~fuzzyrl.envs.wheeled.sim.reset`).

    ``seed``: int or ``[N]`` ints keying the noise; ``robot_id``: ``[N]`` noise keys (default
    ``arange(N)``).
    """
    n, dev = model.num_robots, model.device
    f32 = dict(dtype=torch.float32, device=dev)
    i32 = dict(dtype=torch.int32, device=dev)
    seeds = torch.as_tensor(seed, device=dev).to(torch.int32).expand(n).contiguous().clone()
    rid = (
        torch.arange(n, **i32)
        if robot_id is None
        else torch.as_tensor(robot_id, device=dev).to(torch.int32).reshape(n).clone()
    )
    return State(
        pose=torch.zeros(n, 3, **f32),
        wheel=torch.zeros(n, 2, **f32),
        odometry=torch.zeros(n, **f32),
        odometry_signed=torch.zeros(n, **f32),
        mark_odometry=torch.zeros(n, **f32),
        mark_pose=torch.zeros(n, 3, **f32),
        bumper=torch.zeros(n, dtype=torch.bool, device=dev),
        collisions=torch.zeros(n, **i32),
        escaped=torch.zeros(n, dtype=torch.bool, device=dev),
        step=torch.zeros(n, **i32),
        tick=torch.zeros(n, **i32),
        episode=torch.zeros(n, **i32),
        seed=seeds,
        robot_id=rid,
        frac=torch.ones(n, **f32),
        ranges_buffer=torch.zeros(n, max(1, model.num_sensors), **f32),
        beacon=torch.zeros(n, 3, **f32),
        near=torch.zeros(n, dtype=torch.int64, device=dev),
        near_at=torch.full((n, 3), float("nan"), **f32),
        num_sensors=model.num_sensors,
    )
