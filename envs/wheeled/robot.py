"""Robot geometry and sensor layouts (plain dataclasses; no torch, no Warp).

Body frame: origin at the midpoint of the wheel axle, +x forward, +y to the left, angles in
radians counter-clockwise from +x. All lengths in metres, speeds in m/s.

The papers' robots and layouts (named together, with a control period and a task, by the
presets of :mod:`~fuzzyrl.envs.wheeled.presets`):

* :func:`p1_robot` + :func:`p1_layout`: P1's 25 cm differential-drive robot with seven
  sonars (front LFS, MFS, RFS; left LSF, LSB; right RSF, RSB), each a cone of several rays whose
  minimum is the reading, plus the infrared bearing to the goal beacon.
* :func:`p4_robot` + :func:`p4_layout`: a Pioneer 3-DX with a 177-beam laser (0..176 degrees,
  1 degree apart, 8 m; 0 degrees points to the robot's right) and the ring of 16 sonars.

Values the papers do not give are marked *(choice)* in the docstrings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from fuzzyrl.config import check_choice, check_range

__all__ = [
    "RobotConfig",
    "RangeSensor",
    "BeaconSensor",
    "SensorLayout",
    "sonar",
    "laser_scanner",
    "p1_robot",
    "p1_layout",
    "p4_robot",
    "p4_layout",
    "pioneer_sonar_ring",
]


@dataclass
class RobotConfig:
    """A differential-drive robot: footprint, wheels, speed limit and motion noise.

    The ``robot`` of a wheeled preset (:func:`p1_robot`, :func:`p4_robot`); the legged
    simulator's ``fuzzyrl.envs.legged.RobotConfig`` is a different class (a walking robot).
    """

    footprint: str = "disc"
    """collision shape: ``"disc"`` (radius = width / 2, centred on the axle) or ``"rect"``"""
    width: float = 0.25
    """body width across the axle (m); the disc's diameter"""
    length: float = 0.25
    """body length along +x (m); used by ``"rect"`` (and by learners, e.g. P1 eq 9)"""
    body_offset: float = 0.0
    """x of the rectangle's centre in the body frame (m; ``"rect"`` only, the Pioneer's axle is
    ahead of its centre)"""
    wheel_track: float = 0.22
    """distance between the two wheels' contact points (m)"""
    max_wheel_speed: float = 0.3
    """commands are clipped to ``[-max, max]`` per wheel (m/s); negative = reverse"""
    wheel_noise_abs: float = 0.0
    """standard deviation of additive Gaussian noise on each wheel speed (m/s)"""
    wheel_noise_rel: float = 0.0
    """standard deviation of noise proportional to each wheel's |speed| (fraction)"""

    def __post_init__(self):
        check_choice("footprint", self.footprint, ("disc", "rect"))
        check_range("width", self.width, 0.0, 10.0, low_open=True)
        check_range("length", self.length, 0.0, 10.0, low_open=True)
        check_range("wheel_track", self.wheel_track, 0.0, 10.0, low_open=True)
        check_range("max_wheel_speed", self.max_wheel_speed, 0.0, 100.0, low_open=True)
        check_range("wheel_noise_abs", self.wheel_noise_abs, 0.0)
        check_range("wheel_noise_rel", self.wheel_noise_rel, 0.0)
        check_range("body_offset", self.body_offset, -self.length, self.length)
        if self.footprint == "disc" and self.body_offset != 0.0:
            raise ValueError(
                "body_offset: a disc footprint is centred on the axle (body_offset must be 0)"
            )

    @property
    def radius(self) -> float:
        """Collision radius of the disc, or half-diagonal-from-axle reach of the rectangle (m)."""
        if self.footprint == "disc":
            return self.width / 2
        hx, hy = self.length / 2, self.width / 2
        return math.hypot(abs(self.body_offset) + hx, hy)


@dataclass
class RangeSensor:
    """One range sensor: a sonar cone (``rays > 1``) or a single beam (laser, IR)."""

    name: str
    """unique name, e.g. ``"LFS"`` or ``"laser_090"``"""
    x: float
    """mount position in the body frame (m)"""
    y: float
    """mount position in the body frame (m)"""
    angle: float
    """pointing direction in the body frame (rad, 0 = forward, CCW positive)"""
    max_range: float = 3.0
    """readings are clipped to this (m); no echo reads ``max_range``"""
    cone: float = 0.0
    """full opening angle of the cone (rad); rays are spread evenly across it"""
    rays: int = 1
    """rays cast across the cone; the reading is their minimum"""
    noise_abs: float = 0.0
    """standard deviation of additive Gaussian noise on the reading (m)"""
    noise_rel: float = 0.0
    """standard deviation of noise proportional to the reading (fraction)"""
    group: str = "sonar"
    """observation group this sensor belongs to (``"sonar"``, ``"laser"``, ``"ring"``, ...)"""

    def __post_init__(self):
        check_range(f"{self.name}.max_range", self.max_range, 0.0, 1000.0, low_open=True)
        check_range(f"{self.name}.cone", self.cone, 0.0, math.pi)
        check_range(f"{self.name}.rays", self.rays, 1, 64)
        check_range(f"{self.name}.noise_abs", self.noise_abs, 0.0)
        check_range(f"{self.name}.noise_rel", self.noise_rel, 0.0)

    def ray_angles(self) -> list[float]:
        """Body-frame angles (rad) of this sensor's rays."""
        if self.rays == 1:
            return [self.angle]
        return [
            self.angle - self.cone / 2 + self.cone * k / (self.rays - 1) for k in range(self.rays)
        ]


@dataclass
class BeaconSensor:
    """P1's infrared bearing scanner: bearing (rad) and distance (m) to the map's goal beacon."""

    noise: float = 0.0
    """standard deviation of Gaussian noise on the bearing (rad)"""
    occlusion: bool = False
    """if True, walls block the beacon (reading ``visible = 0``); P1 does not say *(choice: off)*"""


@dataclass
class SensorLayout:
    """The robot's sensors: range sensors (in observation order) and an optional beacon.

    Sensors of one ``group`` must be contiguous; each group becomes one observation key of shape
    ``[N, count]`` (metres). ``readings[:, layout.index("LFS")]`` picks one sensor.
    """

    sensors: list[RangeSensor] = field(default_factory=list)
    """range sensors in reading order"""
    beacon: BeaconSensor | None = None
    """infrared bearing to the goal beacon, or None"""

    def __post_init__(self):
        names = [s.name for s in self.sensors]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"sensors: duplicate names {dup}")
        seen: list[str] = []
        for s in self.sensors:
            if seen and s.group != seen[-1] and s.group in seen:
                raise ValueError(
                    f"sensors: group {s.group!r} is not contiguous (sensors of a group must be adjacent)"
                )
            if not seen or s.group != seen[-1]:
                seen.append(s.group)

    @property
    def num_sensors(self) -> int:
        return len(self.sensors)

    @property
    def num_rays(self) -> int:
        return sum(s.rays for s in self.sensors)

    @property
    def names(self) -> list[str]:
        return [s.name for s in self.sensors]

    def index(self, name: str) -> int:
        """Column of sensor ``name`` in the readings ``[N, S]``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(
                f"no sensor {name!r} (have: {', '.join(self.names[:12])}{', ...' if len(self.names) > 12 else ''})"
            ) from None

    def groups(self) -> dict[str, slice]:
        """Group name -> slice of reading columns, in order."""
        out: dict[str, slice] = {}
        for i, s in enumerate(self.sensors):
            if s.group in out:
                out[s.group] = slice(out[s.group].start, i + 1)
            else:
                out[s.group] = slice(i, i + 1)
        return out


def sonar(name: str, x: float, y: float, angle_deg: float, **kw) -> RangeSensor:
    """A :class:`RangeSensor` with the angle given in degrees."""
    return RangeSensor(name=name, x=x, y=y, angle=math.radians(angle_deg), **kw)


def laser_scanner(
    *,
    x: float = 0.0,
    y: float = 0.0,
    beams: int = 177,
    first_deg: float = 0.0,
    step_deg: float = 1.0,
    zero_deg_body: float = -90.0,
    max_range: float = 8.0,
    noise_abs: float = 0.0,
    noise_rel: float = 0.0,
    group: str = "laser",
) -> list[RangeSensor]:
    """A scanning laser as ``beams`` single-ray sensors named ``laser_000``... .

    Scanner angle ``first_deg + k * step_deg`` maps to body angle ``zero_deg_body + that``; for a
    SICK LMS-200 mounted forward, scanner 0 degrees points to the robot's right (body -90).
    """
    out = []
    for k in range(beams):
        a = zero_deg_body + first_deg + k * step_deg
        out.append(
            sonar(
                f"{group}_{k:03d}",
                x,
                y,
                a,
                max_range=max_range,
                noise_abs=noise_abs,
                noise_rel=noise_rel,
                group=group,
            )
        )
    return out


# ---- P1 -----------------------------------------------------------------------------------


def p1_robot(**overrides) -> RobotConfig:
    """P1's robot: 25 cm wide differential drive with bumpers.

    P1 gives the width only; the round footprint, the 22 cm wheel track and the 0.3 m/s top
    wheel speed are *(choice)*. ``length`` = width, for P1 eq 9.
    """
    base = dict(
        footprint="disc",
        width=0.25,
        length=0.25,
        wheel_track=0.22,
        max_wheel_speed=0.3,
        wheel_noise_abs=0.005,
        wheel_noise_rel=0.02,
    )
    base.update(overrides)
    return RobotConfig(**base)


def p1_layout(
    *,
    rays_per_cone: int = 3,
    cone_deg: float = 25.0,
    max_range: float = 3.0,
    noise_abs: float = 0.01,
    noise_rel: float = 0.01,
    front_deg: float = 30.0,
    radius: float = 0.125,
    beacon_noise: float = 0.02,
    beacon_occlusion: bool = False,
) -> SensorLayout:
    """P1's seven sonars and the IR beacon bearing (P1 fig 2; positions *(choice)*).

    Front: LFS at +``front_deg``, MFS at 0, RFS at -``front_deg`` on the rim. Sides: LSF/LSB
    point left (+90 degrees) from 6 cm ahead of and behind the axle; RSF/RSB likewise to the
    right, so the front-back difference gives the wall's angle for wall following. Each sonar is
    a ``cone_deg`` cone of ``rays_per_cone`` rays (minimum taken), range 0-``max_range`` m.
    """
    kw = dict(
        max_range=max_range,
        cone=math.radians(cone_deg),
        rays=rays_per_cone,
        noise_abs=noise_abs,
        noise_rel=noise_rel,
        group="sonar",
    )
    r = radius
    a = math.radians(front_deg)
    side_x, side_y = 0.06, r * 0.96
    sensors = [
        sonar("LFS", r * math.cos(a), r * math.sin(a), front_deg, **kw),
        sonar("MFS", r, 0.0, 0.0, **kw),
        sonar("RFS", r * math.cos(a), -r * math.sin(a), -front_deg, **kw),
        sonar("LSF", side_x, side_y, 90.0, **kw),
        sonar("LSB", -side_x, side_y, 90.0, **kw),
        sonar("RSF", side_x, -side_y, -90.0, **kw),
        sonar("RSB", -side_x, -side_y, -90.0, **kw),
    ]
    return SensorLayout(
        sensors=sensors, beacon=BeaconSensor(noise=beacon_noise, occlusion=beacon_occlusion)
    )


# ---- P4 -----------------------------------------------------------------------------------

# Pioneer 3-DX sonar poses (x, y, degrees) in the body frame, front array then rear array, as in
# the robot's manual and Player/Stage's p3dx model.
_P3DX_SONARS = [
    (0.069, 0.136, 90),
    (0.114, 0.119, 50),
    (0.148, 0.078, 30),
    (0.166, 0.027, 10),
    (0.166, -0.027, -10),
    (0.148, -0.078, -30),
    (0.114, -0.119, -50),
    (0.069, -0.136, -90),
    (-0.157, -0.136, -90),
    (-0.203, -0.119, -130),
    (-0.237, -0.078, -150),
    (-0.255, -0.027, -170),
    (-0.255, 0.027, 170),
    (-0.237, 0.078, 150),
    (-0.203, 0.119, 130),
    (-0.157, 0.136, 90),
]


def p4_robot(**overrides) -> RobotConfig:
    """Pioneer 3-DX: 45.5 x 38.1 cm body, axle 4 cm ahead of the body centre, 33 cm track.

    Top wheel speed 1.2 m/s (the robot's limit); P4 drives at a constant 0.1524 m/s.
    Dimensions from the Pioneer 3-DX datasheet; axle offset and track *(choice)*.
    """
    base = dict(
        footprint="rect",
        width=0.381,
        length=0.455,
        body_offset=-0.04,
        wheel_track=0.33,
        max_wheel_speed=1.2,
        wheel_noise_abs=0.005,
        wheel_noise_rel=0.02,
    )
    base.update(overrides)
    return RobotConfig(**base)


def pioneer_sonar_ring(
    *,
    cone_deg: float = 15.0,
    rays: int = 3,
    max_range: float = 5.0,
    noise_abs: float = 0.02,
    noise_rel: float = 0.01,
    group: str = "ring",
) -> list[RangeSensor]:
    """The Pioneer 3-DX's 16 sonars (``ring_00`` .. ``ring_15``, front array first)."""
    return [
        sonar(
            f"{group}_{k:02d}",
            x,
            y,
            a,
            max_range=max_range,
            cone=math.radians(cone_deg),
            rays=rays,
            noise_abs=noise_abs,
            noise_rel=noise_rel,
            group=group,
        )
        for k, (x, y, a) in enumerate(_P3DX_SONARS)
    ]


def p4_layout(
    *, laser_noise: float = 0.01, sonar_rays: int = 3, laser_x: float = 0.16
) -> SensorLayout:
    """P4's sensors: the SICK laser (177 beams, scanner 0..176 degrees = body -90..+86, 8 m)
    mounted ``laser_x`` m ahead of the axle *(choice)*, then the 16-sonar ring (5 m, 15 degree
    cones *(choice)*)."""
    sensors = laser_scanner(x=laser_x, noise_abs=laser_noise) + pioneer_sonar_ring(rays=sonar_rays)
    return SensorLayout(sensors=sensors, beacon=None)
