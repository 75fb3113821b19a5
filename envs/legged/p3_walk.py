r"""P3's walk world: a 12-joint kinematic quadruped (4 legs x 3 joints), steered by a 2-axis
joystick, and the open-loop trot that teaches it (P3 §IV-A, fig 4).

P3 teaches an Aibo to walk: the inputs are the sensed motor angles and the control pad's
joysticks, the outputs the next commanded motor angles, and the teacher is the UPenn walk engine,
"partially open-loop": its own gait clock and the joystick make the next pose, the sensed angles
do not enter. This module is that platform without contact physics.

**Leg model** *(choices, Aibo ERS-7-like sizes)*. Legs ``LF, RF, LH, RH`` (index ``l``), hips
at ``(+-hip_x, +-hip_y, 0)`` in the body frame (x forward, y left, z up, origin the body
centre). Each leg has three joints ``q [.., 4, 3]`` [rad]: ``rotator`` (pitch: the upper leg
swings fore (+) / aft about the hip's y axis), ``abductor`` (roll: + spreads the leg outward, away
from the midline) and ``knee``; links ``upper`` and ``lower`` [m]. With every angle 0 a leg
points straight down. In the leg's sagittal plane (angles from the downward vertical, + forward)
the upper link is at ``q1`` and the lower at ``q1 + k q3``, ``k = +1`` on the front legs (the
elbow points back) and ``-1`` on the hind legs (the knee points forward)::

    xs = upper sin q1 + lower sin(q1 + k q3)
    zs = -(upper cos q1 + lower cos(q1 + k q3))
    foot = hip + (xs, side sin(q2) |zs|, cos(q2) zs)          side = +1 left legs, -1 right

(:func:`foot_positions`; :func:`leg_ik` inverts it in closed form, knee ``q3 >= 0``.) Joint
limits ``[4, 3]`` are ERS-7-like (rotator -120..135 deg front, -135..120 deg hind; abductor
-15..93 deg; knee -30..127 deg); a commanded angle outside them is clipped.

**Motors.** Each joint servos to its commanded angle: it closes ``servo_gain`` of the error per
control period, at most ``joint_rate * dt`` (a rate-limited first-order servo, the P3 world's
head servo; P3: "due to effects of gravity and friction, the motors do not obtain the commanded
angles"). The sensed angles are the true ones plus Gaussian noise ``sensor_noise`` [rad].

**Body.** The body stays level at the height of its lowest foot (no pitch, roll or falling: no
contact physics). Its planar pose ``(x, y, theta)`` moves so that the feet on the ground stay
where they are: each period, the weighted 2-D rigid motion (translation + yaw, closed-form
Kabsch) that best maps the feet's new body-frame positions onto their old ones is the body's
motion in its own frame. A foot's weight is ``exp(-(z - z_lowest) / contact_tol)``, so the
lowest feet carry the body and a lifted foot (a swing) barely counts; feet on the ground that
move differently slip (the fit averages them). So the body walks exactly when the stance feet
push backwards: the gait's stance sweep, not a velocity command, moves it.

**Joystick** ``[N, 2]`` in [-1, 1]: two of P3's walk directions (``axes``, default forward and
turn), each axis times its top speed (``top_speed``: forward 0.2 m/s, strafe 0.12 m/s, turn
1.05 rad/s, the P3 world's) is the commanded body velocity ``[N, 3]`` (forward, strafe, turn).
P3's pad steers "forward/back, side to side, and turning gaits" with two sticks; with two axes,
forward + turn is the pair that reaches every position and heading on the field (a unicycle,
as the approach teacher steers), where forward + strafe cannot turn the robot. Without a
person (:meth:`P3Walk.set_joystick`) the joystick is a keyed sequence: a new uniform value in
[-1, 1]^2 (or one of ``stick_levels`` levels per axis) every ``segment_steps``, keyed on (seed, robot id, episode, segment), so another seed
is another sequence.

**Teacher** (:func:`trot_angles`): a trot with a private clock ``k`` (steps); its cycle is
``cycle_steps`` periods, diagonal pairs (LF, RH) and (RF, LH) half a cycle apart, duty factor
1/2. A foot in stance moves linearly from ``+d/2`` to ``-d/2`` (body frame, on the ground at
``-stand_height``), in swing back from ``-d/2`` to ``+d/2`` while lifted ``lift sin(pi s)``;
its stride ``d = g (v + omega x r) T_stance`` follows the joystick's commanded velocity ``(v,
omega)`` at the foot's nominal point ``r``, with ``g = stride_gain`` the engine's calibration
(the lagging servos sweep short). The angles are :func:`leg_ik` of those feet, so for
a fixed joystick the teacher outputs exactly the same angles every cycle (P3 fig 4), with
corners where stance meets swing.

**Tracking**: the body-frame displacement over each joystick segment after its first
``settle_steps``, divided by that time, against the commanded velocity; the normalised error
``(measured - commanded) / top_speed`` over the three axes, RMS over the robot's segments
(:meth:`P3Walk.tracking`; standing still scores about 0.8 on uniform joysticks, the teacher
about 0.02). :meth:`P3Walk.off_course` is the same error now, on the body velocity averaged
over about a cycle (what a person watching the robot would correct).

Shapes: ``N`` robots, ``q [N, 4, 3]`` [rad], ``pose [N, 3]`` [m, m, rad]. Every random draw is
keyed on (seed, robot id, counter, index), so robot i sees the same world in any batch.
Autoreset: none; :meth:`P3Walk.reset` takes a mask.

>>> import torch
>>> w = P3Walk(2, seed=0)
>>> vel = w.commanded_velocity(torch.tensor([[1.0, 0.0], [0.0, 0.0]]))     # full forward; trot in place
>>> for k in range(32):                                                     # two cycles, 1.07 s
...     w.step(trot_angles(torch.full((2,), k), vel, w.config, w.dt))
>>> bool(w.pose[0, 0] > 0.1), bool(w.pose[1, :2].abs().max() < 0.01)
(True, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from fuzzyrl.config import ConfigError, check_list, check_range
from fuzzyrl.rng import hash_uniform

__all__ = ["WalkConfig", "P3Walk", "LEGS", "JOINTS", "AXES", "foot_positions", "leg_ik", "trot_angles",
           "joint_limits", "stand_angles"]

LEGS = ("LF", "RF", "LH", "RH")
"""leg order (left front, right front, left hind, right hind)"""
JOINTS = ("rotator", "abductor", "knee")
"""joint order within a leg"""
AXES = ("forward", "strafe", "turn")
"""walk directions a joystick axis may command"""

_SIDE = (1.0, -1.0, 1.0, -1.0)  # +1 left legs
_FORE = (1.0, 1.0, -1.0, -1.0)  # +1 front legs
_KNEE = (1.0, 1.0, -1.0, -1.0)  # lower link at q1 + k q3
_PAIR = (0.0, 0.5, 0.5, 0.0)  # trot phase offsets: (LF, RH) and (RF, LH)
_STREAM_STICK, _STREAM_SENSOR = 11, 12


@dataclass
class WalkConfig:
    """The kinematic quadruped, its motors, joystick and trot teacher (all *(choice)*)."""

    upper: float = 0.07
    """upper leg (hip to knee) [m] (ERS-7: 69.5 mm)"""
    lower: float = 0.077
    """lower leg (knee to foot) [m] (ERS-7: 76.5 / 79.4 mm front / hind)"""
    hip: list[float] = field(default_factory=lambda: [0.065, 0.0625])
    """hip position (x from the body centre, |y| from the midline) [m]"""
    stand_height: float = 0.11
    """hip height above the ground in the stand and the trot [m]"""
    lift: float = 0.02
    """swing foot lift [m]"""
    cycle_steps: int = 16
    """trot cycle [control periods] (0.53 s at 30 Hz)"""
    axes: list[str] = field(default_factory=lambda: ["forward", "turn"])
    """the walk directions of joystick axes 0 and 1 (two of 'forward', 'strafe', 'turn')"""
    top_speed: list[float] = field(default_factory=lambda: [0.2, 0.12, 1.0472])
    """forward [m/s], strafe [m/s] and turn [rad/s] at a full joystick (the P3 world's)"""
    stride_gain: float = 1.44
    """the teacher's stride per unit of commanded velocity (the walk engine's calibration: with
    the servos' lag the stance sweep falls short, 0.69 of the commanded speed at 1.0; 1.44 brings
    the teacher to within 0.02 of it, measured)"""
    servo_gain: float = 0.5
    """fraction of a joint's angle error its servo closes per period"""
    joint_rate: float = 8.0
    """joint speed limit [rad/s]"""
    sensor_noise: float = 0.003
    """sensed angle noise (sd) [rad]"""
    contact_tol: float = 0.003
    """height above the lowest foot at which a foot's ground weight falls by e [m]"""
    stick_levels: int = 0
    """scheduled joystick values: 0 uniform in [-1, 1] per axis; n >= 2 one of n evenly spaced
    levels (3: -1, 0, 1, a pad pushed fully or let go)"""
    segment_steps: int = 90
    """control periods a scheduled joystick value is held (3 s at 30 Hz)"""
    settle_steps: int = 16
    """first periods of a segment left out of the tracking measure"""
    noise: bool = True
    """sensor noise on"""

    def __post_init__(self):
        for k in ("upper", "lower", "stand_height"):
            check_range(k, getattr(self, k), 0.0, 1.0, low_open=True)
        check_list("hip", self.hip, 0.0, 1.0, length=2)
        check_range("lift", self.lift, 0.0, 0.5)
        check_range("cycle_steps", self.cycle_steps, 2, 10000)
        if self.cycle_steps % 2:
            raise ConfigError(f"cycle_steps: {self.cycle_steps} must be even (two stance halves)")
        if len(self.axes) != 2 or len(set(self.axes)) != 2 or any(a not in AXES for a in self.axes):
            raise ConfigError(f"axes: {list(self.axes)!r} must be two different of {', '.join(map(repr, AXES))}")
        check_list("top_speed", self.top_speed, 0.0, 10.0, length=3, low_open=True)
        check_range("stride_gain", self.stride_gain, 0.0, 10.0)
        check_range("servo_gain", self.servo_gain, 0.0, 1.0, low_open=True)
        check_range("joint_rate", self.joint_rate, 0.0, 1000.0, low_open=True)
        check_range("sensor_noise", self.sensor_noise, 0.0, 1.0)
        check_range("contact_tol", self.contact_tol, 0.0, 1.0, low_open=True)
        check_range("segment_steps", self.segment_steps, 1, 10**7)
        if self.stick_levels == 1 or not 0 <= self.stick_levels <= 1000:
            raise ConfigError(f"stick_levels: {self.stick_levels} must be 0 (continuous) or 2..1000")
        check_range("settle_steps", self.settle_steps, 0, self.segment_steps - 1)
        reach = self.upper + self.lower
        if self.stand_height + 1e-9 >= reach or self.stand_height - self.lift <= abs(self.upper - self.lower):
            raise ConfigError(f"stand_height: {self.stand_height} (lift {self.lift}) is out of the legs' reach "
                              f"({abs(self.upper - self.lower):g}, {reach:g}) m")


def _legs(device, dtype=torch.float32) -> tuple[Tensor, Tensor, Tensor]:
    t = dict(device=device, dtype=dtype)
    return torch.tensor(_SIDE, **t), torch.tensor(_FORE, **t), torch.tensor(_KNEE, **t)


def hips(config: WalkConfig, device=None) -> Tensor:
    """``[4, 3]`` hip positions in the body frame [m]."""
    side, fore, _ = _legs(device)
    z = torch.zeros(4, device=device)
    return torch.stack([fore * config.hip[0], side * config.hip[1], z], 1)


def joint_limits(device=None) -> tuple[Tensor, Tensor]:
    """``(lo [4, 3], hi [4, 3])`` joint limits [rad] (ERS-7-like, module docstring)."""
    d = math.radians
    front = [(d(-120), d(135)), (d(-15), d(93)), (d(-30), d(127))]
    hind = [(d(-135), d(120)), (d(-15), d(93)), (d(-30), d(127))]
    lim = torch.tensor([front, front, hind, hind], device=device)  # [4, 3, 2]
    return lim[..., 0], lim[..., 1]


def foot_positions(q: Tensor, config: WalkConfig) -> Tensor:
    """Forward kinematics: ``q [*B, 4, 3]`` joint angles [rad] -> ``[*B, 4, 3]`` feet in the body
    frame [m] (formula in the module docstring)."""
    side, _, k = _legs(q.device, q.dtype)
    q1, q2, q3 = q.unbind(-1)
    xs = config.upper * torch.sin(q1) + config.lower * torch.sin(q1 + k * q3)
    zs = -(config.upper * torch.cos(q1) + config.lower * torch.cos(q1 + k * q3))
    rel = torch.stack([xs, -side * torch.sin(q2) * zs, torch.cos(q2) * zs], -1)
    return hips(config, q.device).to(q.dtype) + rel


def leg_ik(feet: Tensor, config: WalkConfig) -> Tensor:
    """Inverse kinematics: ``feet [*B, 4, 3]`` body-frame targets [m] -> ``q [*B, 4, 3]`` [rad]
    (knee >= 0; for feet below the hip, the walking workspace: a foot above it comes out mirrored;
    a target out of reach gets the stretched leg pointing at it)."""
    side, _, k = _legs(feet.device, feet.dtype)
    rel = feet - hips(config, feet.device).to(feet.dtype)
    x, y, z = rel.unbind(-1)
    q2 = torch.atan2(side * y, -z)
    zs = -torch.sqrt(y * y + z * z)
    l1, l2 = config.upper, config.lower
    c3 = ((x * x + zs * zs - l1 * l1 - l2 * l2) / (2 * l1 * l2)).clamp(-1.0, 1.0)
    q3 = torch.acos(c3)
    beta = torch.atan2(l2 * torch.sin(q3), l1 + l2 * torch.cos(q3))
    q1 = torch.atan2(x, -zs) - k * beta
    return torch.stack([q1, q2, q3], -1)


def stand_angles(config: WalkConfig, device=None) -> Tensor:
    """``[4, 3]`` the stand: every foot under its hip, ``stand_height`` down [rad]."""
    feet = hips(config, device) - torch.tensor([0.0, 0.0, config.stand_height], device=device)
    return leg_ik(feet, config)


def trot_angles(clock: Tensor, velocity: Tensor, config: WalkConfig, dt: float = 1.0 / 30.0) -> Tensor:
    """The open-loop trot teacher's pose.

    Args:
        clock: ``[N]`` the teacher's gait clock [control periods] (integer-valued).
        velocity: ``[N, 3]`` commanded body velocity (forward [m/s], strafe [m/s], turn [rad/s]).
        config: :class:`WalkConfig`. dt: the control period [s]; a stance lasts
            ``cycle_steps / 2`` periods, so a foot's stride is its velocity times that time.

    Returns:
        ``[N, 4, 3]`` commanded joint angles [rad] (not clipped). A function of ``clock mod
        cycle_steps`` and ``velocity`` only: the same angles every cycle.
    """
    if velocity.dim() != 2 or velocity.shape[1] != 3 or clock.shape != velocity.shape[:1]:
        raise ValueError(f"clock must be [N] and velocity [N, 3], got {list(clock.shape)}, {list(velocity.shape)}")
    dev = velocity.device
    C = config.cycle_steps
    pair = torch.tensor(_PAIR, device=dev)
    nominal = hips(config, dev)  # [4, 3] the feet's nominal points (under the hips)
    # phase of each leg in [0, 1): stance [0, 1/2), swing [1/2, 1)
    k = torch.remainder(clock.to(torch.int64), C).to(torch.float32)  # [N]
    s = torch.remainder(k.unsqueeze(1) / C + pair, 1.0)  # [N, 4]
    t_stance = 0.5 * C * dt
    v, w = velocity[:, :2], velocity[:, 2:]
    foot_v = v.unsqueeze(1) + w.unsqueeze(1) * torch.stack([-nominal[:, 1], nominal[:, 0]], 1)  # [N, 4, 2]
    d = foot_v * (t_stance * config.stride_gain)  # stride over a stance [m]
    stance = s < 0.5
    a = torch.where(stance, 0.5 - 2 * s, -0.5 + 2 * (s - 0.5))  # +1/2 -> -1/2, then back
    xy = nominal[:, :2] + a.unsqueeze(-1) * d
    up = torch.where(stance, torch.zeros_like(s), config.lift * torch.sin(math.pi * 2 * (s - 0.5)))
    z = -config.stand_height + up
    return leg_ik(torch.cat([xy, z.unsqueeze(-1)], -1), config)


class P3Walk:
    """``N`` kinematic quadrupeds with joysticks (module docstring).

    Args:
        num_robots: ``N``. config: :class:`WalkConfig`. seed: keys the joystick sequences and
            the sensor noise. robot_ids: ``[N]`` global ids (default ``0..N-1``).
        dt: control period [s] (P3: about 30 Hz).

    State (live tensors): ``q [N, 4, 3]`` true joint angles, ``q_cmd [N, 4, 3]`` commanded,
    ``sensed [N, 4, 3]`` [rad]; ``pose [N, 3]`` (x, y, theta) [m, m, rad]; ``stick [N, 2]`` the
    joystick; ``vel [N, 3]`` last body-frame velocity (forward, strafe [m/s], turn [rad/s]) and ``vel_avg
    [N, 3]`` its running mean over about a cycle;
    ``t [N]`` steps in the episode, ``tick [N]`` since construction, ``episode [N]``; tracking
    sums ``seg_disp [N, 3]``, ``err_sq [N]``, ``segments [N]``.
    """

    def __init__(self, num_robots: int, config: WalkConfig | None = None, *, seed: int = 0,
                 robot_ids: Tensor | None = None, device: torch.device | str = "cpu", dt: float = 1.0 / 30.0):
        if num_robots < 1:
            raise ValueError(f"num_robots: {num_robots} must be >= 1")
        check_range("dt", dt, 1e-3, 1.0)
        self.config = c = config or WalkConfig()
        self.device = torch.device(device)
        self.seed, self.dt = int(seed), float(dt)
        self.num_robots = N = int(num_robots)
        self.ids = torch.arange(N, device=self.device) if robot_ids is None else robot_ids.to(self.device, torch.int64)
        self.lo, self.hi = joint_limits(self.device)
        self.stand = stand_angles(c, self.device)
        self.top = torch.tensor(c.top_speed, device=self.device)
        self.axes = torch.zeros(3, 2, device=self.device)
        """[3, 2] joystick axes -> (forward, strafe, turn) fractions"""
        for j, a in enumerate(c.axes):
            self.axes[AXES.index(a), j] = 1.0
        z = dict(device=self.device)
        self.q = self.stand.expand(N, 4, 3).clone()
        self.q_cmd = self.q.clone()
        self.sensed = self.q.clone()
        self.pose = torch.zeros(N, 3, **z)
        self.stick = torch.zeros(N, 2, **z)
        self.vel = torch.zeros(N, 3, **z)
        self.vel_avg = torch.zeros(N, 3, **z)
        self.t = torch.zeros(N, dtype=torch.int64, **z)
        self.tick = torch.zeros(N, dtype=torch.int64, **z)
        self.episode = torch.zeros(N, dtype=torch.int64, **z)
        self.seg_disp = torch.zeros(N, 3, **z)
        self.err_sq = torch.zeros(N, **z)
        self.segments = torch.zeros(N, dtype=torch.int64, **z)
        self.held = torch.zeros(N, dtype=torch.bool, **z)
        """[N] the joystick was set by :meth:`set_joystick` (the schedule is off)"""

    # ------------------------------------------------------------------ joystick
    def _scheduled(self) -> Tensor:
        seg = self.t // self.config.segment_steps
        counter = (self.episode << 24) + seg
        idx = torch.arange(2, device=self.device) + 64 * _STREAM_STICK
        u = hash_uniform(self.seed, self.ids.unsqueeze(1), counter.unsqueeze(1), idx)
        n = self.config.stick_levels
        if n:
            return torch.floor(u * n).clamp_max(n - 1) * (2.0 / (n - 1)) - 1.0
        return u * 2 - 1

    def set_joystick(self, stick: Tensor | None, mask: Tensor | None = None) -> None:
        """Hold the joystick of the robots in ``mask [N]`` (None: all) at ``stick [N, 2]`` in
        [-1, 1] (clipped) until changed; ``None`` gives those robots back to the schedule."""
        m = torch.ones(self.num_robots, dtype=torch.bool, device=self.device) if mask is None else mask.to(torch.bool)
        if stick is None:
            self.held &= ~m
            self.stick = torch.where((m & ~self.held).unsqueeze(1), self._scheduled(), self.stick)
            return
        if stick.shape != (self.num_robots, 2):
            raise ValueError(f"stick: the joystick must be [{self.num_robots}, 2] (two axes: {', '.join(self.config.axes)}), "
                             f"got {list(stick.shape)}")
        if not bool(torch.isfinite(stick).all()):
            raise ValueError("stick: the joystick must be finite (no NaN or inf)")
        self.stick = torch.where(m.unsqueeze(1), stick.to(self.stick).clamp(-1.0, 1.0), self.stick)
        self.held |= m

    def commanded_velocity(self, stick: Tensor | None = None) -> Tensor:
        """``[N, 3]`` the body velocity a joystick ``[N, 2]`` (default: the current one) asks for:
        forward [m/s], strafe [m/s], turn [rad/s]."""
        s = self.stick if stick is None else stick
        if s.dim() != 2 or s.shape[1] != 2:
            raise ValueError(f"stick: the joystick must be [N, 2], got {list(s.shape)}")
        return (s @ self.axes.T) * self.top

    # ------------------------------------------------------------------ randomness
    def _sense(self, mask: Tensor | None) -> None:
        s = self.q
        if self.config.noise and self.config.sensor_noise > 0:
            idx = torch.arange(24, device=self.device) + 64 * _STREAM_SENSOR
            u = hash_uniform(self.seed, self.ids.unsqueeze(1), self.tick.unsqueeze(1), idx)
            n = torch.sqrt(-2.0 * torch.log(u[:, :12].clamp_min(1e-7))) * torch.cos(2 * math.pi * u[:, 12:])
            s = s + self.config.sensor_noise * n.view(-1, 4, 3)
        self.sensed = s if mask is None else torch.where(mask.view(-1, 1, 1), s, self.sensed)

    # ------------------------------------------------------------------ reset / step
    def reset(self, mask: Tensor | None = None) -> None:
        """New episodes for ``mask [N]`` (None: all): standing at the origin facing +x, the
        tracking sums cleared, the scheduled joystick at the episode's first segment."""
        m = torch.ones(self.num_robots, dtype=torch.bool, device=self.device) if mask is None else mask.to(torch.bool)
        m3, m1 = m.view(-1, 1, 1), m.unsqueeze(1)
        stand = self.stand.expand_as(self.q)
        self.q = torch.where(m3, stand, self.q)
        self.q_cmd = torch.where(m3, stand, self.q_cmd)
        self.pose = torch.where(m1, torch.zeros_like(self.pose), self.pose)
        self.vel = torch.where(m1, torch.zeros_like(self.vel), self.vel)
        self.vel_avg = torch.where(m1, torch.zeros_like(self.vel_avg), self.vel_avg)
        self.seg_disp = torch.where(m1, torch.zeros_like(self.seg_disp), self.seg_disp)
        self.err_sq = torch.where(m, torch.zeros_like(self.err_sq), self.err_sq)
        self.segments = torch.where(m, torch.zeros_like(self.segments), self.segments)
        self.t = torch.where(m, torch.zeros_like(self.t), self.t)
        self.episode += m.long()
        self.stick = torch.where((m & ~self.held).unsqueeze(1), self._scheduled(), self.stick)
        self._sense(m)

    def step(self, q_cmd: Tensor) -> None:
        """One control period: command ``q_cmd [N, 4, 3]`` (or ``[N, 12]``) [rad], clipped to the
        joint limits; a NaN entry holds that joint's last command (defined, no host sync)."""
        c, N = self.config, self.num_robots
        if q_cmd.shape not in ((N, 4, 3), (N, 12)):
            raise ValueError(f"q_cmd: must be [{N}, 4, 3] or [{N}, 12] joint angles, got {list(q_cmd.shape)}")
        q_cmd = q_cmd.reshape(N, 4, 3).to(self.q.dtype)
        q_cmd = torch.where(torch.isnan(q_cmd), self.q_cmd, q_cmd)
        self.q_cmd = torch.maximum(torch.minimum(q_cmd, self.hi), self.lo)
        rate = c.joint_rate * self.dt
        old_feet = foot_positions(self.q, c)
        self.q = self.q + (c.servo_gain * (self.q_cmd - self.q)).clamp(-rate, rate)
        feet = foot_positions(self.q, c)
        dx, dy, dth = body_motion(old_feet, feet, c.contact_tol).unbind(1)
        th = self.pose[:, 2]
        cs, sn = torch.cos(th), torch.sin(th)
        xy = self.pose[:, :2] + torch.stack([cs * dx - sn * dy, sn * dx + cs * dy], 1)
        th = torch.remainder(th + dth + math.pi, 2 * math.pi) - math.pi
        self.pose = torch.cat([xy, th.unsqueeze(1)], 1)
        disp = torch.stack([dx, dy, dth], 1)
        self.vel = disp / self.dt
        self.vel_avg = self.vel_avg + (self.vel - self.vel_avg) / c.cycle_steps
        # tracking: displacement over the segment after its settling periods
        phase = self.t % c.segment_steps  # the period just done, within its segment
        self.seg_disp = self.seg_disp + disp * (phase >= c.settle_steps).unsqueeze(1)
        self.t += 1
        self.tick += 1
        end = (self.t % c.segment_steps) == 0
        window = (c.segment_steps - c.settle_steps) * self.dt
        e = (self.seg_disp / window - self.commanded_velocity()) / self.top
        self.err_sq = torch.where(end, self.err_sq + e.pow(2).sum(1), self.err_sq)
        self.segments += end.long()
        self.seg_disp = torch.where(end.unsqueeze(1), torch.zeros_like(self.seg_disp), self.seg_disp)
        self.stick = torch.where((end & ~self.held).unsqueeze(1), self._scheduled(), self.stick)
        self._sense(None)

    def tracking(self) -> Tensor:
        """``[N]`` RMS over the finished joystick segments of the normalised velocity error
        ``|(measured - commanded) / top_speed|`` (3 axes); NaN before the first segment ends."""
        n = self.segments.to(self.err_sq.dtype)
        return torch.where(self.segments > 0, (self.err_sq / n.clamp_min(1)).sqrt(), torch.full_like(n, math.nan))

    def off_course(self) -> Tensor:
        """``[N]`` how far the body is from the joystick's command now: ``|(vel_avg - commanded) /
        top_speed|`` (3 axes; ``vel_avg`` the body velocity averaged over about a cycle), 0 in a
        segment's first ``settle_steps`` (what a person watching the robot walk would see)."""
        e = ((self.vel_avg - self.commanded_velocity()) / self.top).norm(dim=1)
        return torch.where(self.t % self.config.segment_steps >= self.config.settle_steps, e, torch.zeros_like(e))

    def feet(self) -> Tensor:
        """``[N, 4, 3]`` the feet in the body frame [m] (true angles)."""
        return foot_positions(self.q, self.config)

    def snapshot(self) -> dict[str, Tensor]:
        """A copy of every state tensor (restore with :meth:`restore`)."""
        return {k: getattr(self, k).clone() for k in _STATE}

    def restore(self, snap: dict[str, Tensor]) -> None:
        for k in _STATE:
            setattr(self, k, snap[k].clone())


def body_motion(old: Tensor, new: Tensor, contact_tol: float) -> Tensor:
    """The body's planar motion in its own (old) frame that keeps the ground feet in place.

    Args:
        old, new: ``[N, 4, 3]`` feet in the body frame before and after the period [m].
        contact_tol: [m] ground weight ``exp(-(z - z_lowest) / contact_tol)`` of each foot.

    Returns:
        ``[N, 3]`` (dx, dy [m], dtheta [rad]): the weighted rigid 2-D map (closed-form Kabsch)
        of ``new`` onto ``old``, i.e. the new body pose in the old body frame.
    """
    z = 0.5 * (old[..., 2] + new[..., 2])  # [N, 4]
    w = torch.exp(-(z - z.min(1, keepdim=True).values) / contact_tol)
    w = w / w.sum(1, keepdim=True)
    a, b = new[..., :2], old[..., :2]
    ca, cb = (w.unsqueeze(-1) * a).sum(1), (w.unsqueeze(-1) * b).sum(1)  # [N, 2]
    a0, b0 = a - ca.unsqueeze(1), b - cb.unsqueeze(1)
    cross = (w * (a0[..., 0] * b0[..., 1] - a0[..., 1] * b0[..., 0])).sum(1)
    dot = (w * (a0 * b0).sum(-1)).sum(1)
    th = torch.atan2(cross, dot)
    c, s = torch.cos(th), torch.sin(th)
    t = cb - torch.stack([c * ca[:, 0] - s * ca[:, 1], s * ca[:, 0] + c * ca[:, 1]], 1)
    return torch.cat([t, th.unsqueeze(1)], 1)


_STATE = ("q", "q_cmd", "sensed", "pose", "stick", "vel", "vel_avg", "t", "tick", "episode", "seg_disp", "err_sq", "segments",
          "held")
