r"""P3's skills on :class:`~.p3_world.P3World`: inputs, outputs, the hand-coded teachers, the
self-protective default and the task outcomes (the "platform" and "demonstrator" boxes of
Dogged Learning; the learner and arbitrator are in :mod:`fuzzyrl.algorithms.dogged`).

Every input and output is normalised to about [-1, 1] (the GP sees ``x [N, D]`` and predicts
``a [N, O]``). Head targets are encoded as ``2 (angle - lo) / (hi - lo) - 1`` over the world's
limits; the trap indicator is -1 NoTrap, 0 Unknown, +1 Trap (decoded with thresholds at
+-0.5); an exposed controller state is -1 Seeking, +1 Trapping (decoded by its sign).

=============  =====================================  ========================================
task           inputs x                               outputs a
=============  =====================================  ========================================
``approach``   blob (h, v, s / s_stop)                forward, strafe, turn, tilt
``trap``       head (pan, tilt, mouth)                pan, tilt, mouth, indicator
``acquire``    blob, tilt, mouth [, state]            forward, strafe, turn, tilt, mouth,
                                                      indicator [, state]
``walk``       12 sensed joint angles, joystick (2)   12 commanded joint angles
=============  =====================================  ========================================

The walk task runs on a :class:`~.p3_walk.P3Walk` (the 12-joint kinematic legs, no ball), built
from the given world's robots, ids, seed, device and control period; it replaces ``world`` on
the task, so ``task.world`` snapshots and restores the legs. Joint angles are encoded as
``(angle - stand) / angle_scale`` (0 the stand), the joystick as ``stick * stick_scale``.

Teachers (P3 §IV; gains and thresholds *(choice)*):

* approach: turn toward the ball (turn = 2.5 h), walk forward and slow down as the blob grows
  (stop at ``s_stop``), strafe a little toward it when close, bring the head down as it nears
  (tilt from -0.1 to -0.55 rad with s); with no ball in sight circle (forward 0.3, turn 1) while
  bobbing the head (a 1.5 s sine from the teacher's own clock, which the learner cannot see).
* trap (stateless, as P3's): centre the pan, bring the head down, keep the mouth closed; the
  indicator is Unknown until the head is down, then Trap if the sensed mouth is propped open
  (>= ``mouth_trap``) and NoTrap if not.
* acquire: P3's two-state controller. Seeking: the approach law (no stop); with the ball close
  and centred (s >= ``s_trap``, |h| <= 0.2) it switches to Trapping: walk forward at full speed
  while lowering the head step by step (tilt target = sensed tilt - 0.05 rad), mouth closed;
  once the head is down it stops and reads the mouth: Trap (stays), or NoTrap and back to
  Seeking. With ``expose_state`` the state is an input and an output: the executed output's
  state is written to the world and read back next step (P3's dashed "State" line), and the
  teacher reads its state from there; without it the teacher keeps it to itself.

* walk: the open-loop trot of :func:`~.p3_walk.trot_angles` on the teacher's own gait clock
  (restarted with each episode, running whoever controls), its stride from the joystick; the
  sensed angles do not enter (P3: "partially open-loop").

Default (self-protective, P3's 10 % box): stand still, hold the head where it is, mouth closed,
indicator Unknown, state unchanged; walk: command the stand.

Outcomes: approach succeeds when the robot has stood (forward < 0.15) within 0.42 m of the ball,
within 0.35 rad of its heading, for ``hold`` steps; acquire when the ball has been trapped for
``hold`` steps; trap episodes last ``steps`` steps and are judged at the end (the indicator
matches the world's trap outcome, and the ball is caught exactly when it was catchable); walk
episodes last ``max_steps`` and succeed when the body followed the joystick: its tracking error
(:meth:`~.p3_walk.P3Walk.tracking`) is at most ``track_ok``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from fuzzyrl.config import check_choice, check_range

from .p3_walk import P3Walk, WalkConfig, trot_angles
from .p3_world import P3World

__all__ = ["P3TaskConfig", "P3Task", "TASKS", "TRAP", "NO_TRAP", "UNKNOWN", "SEEKING", "TRAPPING"]

TASKS = ("approach", "trap", "acquire", "walk")
TRAP, UNKNOWN, NO_TRAP = 1, 0, -1
SEEKING, TRAPPING = -1, 1


@dataclass
class P3TaskConfig:
    """Which skill, and the thresholds of its teacher and outcome *(choice)*."""

    name: str = "approach"
    """'approach', 'trap', 'acquire' or 'walk'"""
    expose_state: bool = True
    """acquire: the controller state (Seeking / Trapping) is an input and an output"""
    s_stop: float = 0.34
    """blob size at which the approach stops (about 0.3 m from the ball)"""
    s_trap: float = 0.3
    """acquire: blob size at which Seeking switches to Trapping"""
    mouth_trap: float = 0.25
    """sensed mouth angle above which a lowered head has the ball [rad]"""
    max_steps: int = 600
    """episode limit [control periods]"""
    hold: int = 10
    """steps the success condition must hold"""
    walk: WalkConfig = field(default_factory=WalkConfig)
    """walk: the kinematic legs, joystick and trot teacher (fuzzyrl.envs.legged.p3_walk)"""
    angle_scale: float = 1.0
    """walk: joint angles are encoded as (angle - stand) / angle_scale [rad] (a stride spans about
    +-0.5; with the SOGP's length scale 0.3, 0.5 resolves the phase but generalises less across
    joystick values: 4-robot sessions tracked 0.27-0.28 at 0.5 or 0.75, 0.22 at 1.0, 0.48 at 2.0)"""
    stick_scale: float = 0.35
    """walk: the joystick is encoded as stick * stick_scale (its weight against the angles in the
    learner's RBF distance; 4-robot sessions tracked 0.23 at 0.25 and 0.35, 0.28 at 0.5, 0.50 at
    1.0 and 0.83 at 3.0: a heavy joystick leaves the learner unsure at every new joystick value)"""
    track_ok: float = 0.25
    """walk: an episode succeeds with a tracking error at most this (normalised velocity RMS)"""

    def __post_init__(self):
        check_choice("name", self.name, TASKS)
        check_range("s_stop", self.s_stop, 0.01, 2.0)
        check_range("s_trap", self.s_trap, 0.01, 2.0)
        check_range("mouth_trap", self.mouth_trap, 0.0, math.pi)
        check_range("max_steps", self.max_steps, 1, 10**7)
        check_range("hold", self.hold, 1, 10**6)
        check_range("angle_scale", self.angle_scale, 1e-3, 10.0)
        check_range("stick_scale", self.stick_scale, 0.0, 100.0)
        check_range("track_ok", self.track_ok, 0.0, 100.0)


class P3Task:
    """One skill on a :class:`P3World` of ``N`` robots (batched; no loop over robots).

    Call order per step: ``x = observe()``; teacher / default / learner propose on ``x``
    (:meth:`teacher`, :meth:`default`); the arbitrated ``a [N, O]`` goes to :meth:`apply`, which
    steps the world; then :meth:`outcome`.
    """

    def __init__(self, world: P3World, config: P3TaskConfig | None = None):
        self.world = world
        self.config = c = config or P3TaskConfig()
        N, dev = world.num_robots, world.device
        self.stateful = c.name == "acquire"
        self.exposed = self.stateful and c.expose_state
        self.input_dim = {"approach": 3, "trap": 3, "acquire": 5, "walk": 14}[c.name] + int(self.exposed)
        self.output_dim = {"approach": 4, "trap": 4, "acquire": 6, "walk": 12}[c.name] + int(self.exposed)
        self.start = {"approach": "approach", "trap": "trap", "acquire": "acquire", "walk": None}[c.name]
        if c.name == "walk":
            self.world = P3Walk(N, c.walk, seed=world.seed, robot_ids=world.ids, device=dev, dt=world.config.dt)
        self.mode = torch.full((N,), SEEKING, dtype=torch.float32, device=dev)
        """[N] the teacher's own state (hidden condition) or the world's exposed state"""
        self.clock = torch.zeros(N, device=dev)  # the teacher's private clock (head bobbing)
        self.good = torch.zeros(N, dtype=torch.long, device=dev)  # consecutive steps of success
        self.last_indicator = torch.zeros(N, device=dev)

    # ------------------------------------------------------------------ encoding
    def _norm(self, angle: Tensor, k: int) -> Tensor:
        lo, hi = self.world.lo[k], self.world.hi[k]
        return 2 * (angle - lo) / (hi - lo) - 1

    def _denorm(self, u: Tensor, k: int) -> Tensor:
        lo, hi = self.world.lo[k], self.world.hi[k]
        return lo + (u.clamp(-1, 1) + 1) * 0.5 * (hi - lo)

    def reset(self, mask: Tensor | None = None) -> None:
        """New episodes for ``mask [N]`` (None: all)."""
        m = torch.ones_like(self.good, dtype=torch.bool) if mask is None else mask
        if self.config.name == "walk":
            self.world.reset(m)
            self.clock = torch.where(m, torch.zeros_like(self.clock), self.clock)  # the gait restarts
        else:
            self.world.reset(m, task=self.start)
        self.mode = torch.where(m, torch.full_like(self.mode, SEEKING), self.mode)
        self.good = torch.where(m, torch.zeros_like(self.good), self.good)
        self.last_indicator = torch.where(m, torch.zeros_like(self.last_indicator), self.last_indicator)

    def observe(self) -> Tensor:
        """``[N, D]`` the learner's inputs (table in the module docstring)."""
        w, c = self.world, self.config
        if c.name == "walk":
            return torch.cat([self._encode(w.sensed), w.stick * c.stick_scale], 1)
        b, hd = w.blob(), w.head
        if c.name == "approach":
            return torch.stack([b[:, 0], b[:, 1], b[:, 2] / c.s_stop], 1)
        if c.name == "trap":
            return torch.stack([self._norm(hd[:, k], k) for k in range(3)], 1)
        cols = [b[:, 0], b[:, 1], b[:, 2] / c.s_stop, self._norm(hd[:, 1], 1), self._norm(hd[:, 2], 2)]
        if self.exposed:
            cols.append(self.mode)
        return torch.stack(cols, 1)

    def _encode(self, q: Tensor) -> Tensor:
        """walk: ``q [N, 4, 3]`` [rad] -> ``[N, 12]`` (angle - stand) / angle_scale."""
        return ((q - self.world.stand) / self.config.angle_scale).flatten(1)

    def _decode(self, u: Tensor) -> Tensor:
        """walk: ``u [N, 12]`` -> ``[N, 4, 3]`` joint angles [rad] (the world clips them)."""
        return self.world.stand + self.config.angle_scale * u.view(-1, 4, 3)

    # ------------------------------------------------------------------ controllers
    def _seek(self, stop: bool) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        w, c = self.world, self.config
        h, s = w.blob()[:, 0], w.blob()[:, 2]
        seen = s > 0
        slow = ((c.s_stop - s) / 0.15).clamp(0, 1) if stop else torch.ones_like(s)
        fwd = slow * (1 - 1.5 * h.abs()).clamp(0, 1)
        turn = (2.5 * h).clamp(-1, 1)
        strafe = (1.5 * h * (s / c.s_stop).clamp(0, 1)).clamp(-0.5, 0.5)
        tilt = -0.1 - 0.45 * (s / c.s_stop).clamp(0, 1)
        bob = -0.25 + 0.2 * torch.sin(2 * math.pi * self.clock * w.config.dt / 1.5)
        one = torch.ones_like(s)
        fwd = torch.where(seen, fwd, 0.3 * one)
        turn = torch.where(seen, turn, one)
        strafe = torch.where(seen, strafe, 0 * one)
        tilt = torch.where(seen, tilt, bob)
        return fwd, strafe, turn, tilt

    def _indicator(self) -> Tensor:
        w, c = self.world, self.config
        down = w.head[:, 1] <= w.config.trap_tilt
        ind = torch.where(w.head[:, 2] >= c.mouth_trap, float(TRAP), float(NO_TRAP))
        return torch.where(down, ind, torch.full_like(ind, float(UNKNOWN)))

    def teacher(self) -> Tensor:
        """``[N, O]`` the hand-coded demonstrator's output for the current world."""
        w, c = self.world, self.config
        N = w.num_robots
        zero = torch.zeros(N, device=w.device)
        if c.name == "walk":
            return self._encode(trot_angles(self.clock, w.commanded_velocity(), c.walk, w.dt))
        if c.name == "approach":
            fwd, strafe, turn, tilt = self._seek(stop=True)
            return torch.stack([fwd, strafe, turn, self._norm(tilt, 1)], 1)
        if c.name == "trap":
            return torch.stack([self._norm(zero, 0), self._norm(zero - 1.3, 1), self._norm(zero, 2),
                                self._indicator()], 1)
        fwd, strafe, turn, tilt = self._seek(stop=False)
        h, s = w.blob()[:, 0], w.blob()[:, 2]
        trapping = self.mode > 0
        close = (s >= c.s_trap) & (h.abs() <= 0.2)
        down = w.head[:, 1] <= w.config.trap_tilt
        ind = self._indicator()
        # Seeking -> Trapping when close; Trapping -> Seeking when the head is down without the ball
        nxt = torch.where(trapping, torch.where(down & (ind < 0), -1.0, 1.0), torch.where(close, 1.0, -1.0))
        act_trap = nxt > 0
        fwd = torch.where(act_trap, torch.where(down, zero, zero + 1.0), fwd)
        strafe = torch.where(act_trap, zero, strafe)
        turn = torch.where(act_trap, zero, turn)
        tilt = torch.where(act_trap, w.head[:, 1] - 0.05, tilt)
        ind = torch.where(act_trap | trapping, ind, zero)
        cols = [fwd, strafe, turn, self._norm(tilt, 1), self._norm(zero, 2), ind]
        if self.exposed:
            cols.append(nxt)
        else:
            self._next_mode = nxt
        return torch.stack(cols, 1)

    def default(self) -> Tensor:
        """``[N, O]`` the self-protective default: stand still, hold the head, mouth closed."""
        w, c = self.world, self.config
        z = torch.zeros(w.num_robots, device=w.device)
        if c.name == "walk":
            return torch.zeros(w.num_robots, 12, device=w.device)
        hd = w.head_cmd
        if c.name == "approach":
            return torch.stack([z, z, z, self._norm(hd[:, 1], 1)], 1)
        if c.name == "trap":
            return torch.stack([self._norm(hd[:, 0], 0), self._norm(hd[:, 1], 1), self._norm(z, 2), z], 1)
        cols = [z, z, z, self._norm(hd[:, 1], 1), self._norm(z, 2), z]
        if self.exposed:
            cols.append(self.mode)
        return torch.stack(cols, 1)

    def errant(self, action: Tensor, teacher: Tensor, threshold: float) -> Tensor:
        """``[N]`` bool: the step is one a person would correct (``presence.correct_threshold``):
        the executed ``action [N, O]`` is further than ``threshold`` (RMS) from ``teacher [N, O]``;
        walk: the body is further than ``threshold`` off the joystick's course
        (:meth:`~.p3_walk.P3Walk.off_course`: the open-loop teacher's own phase is no reference for
        a learner walking at another phase)."""
        if self.config.name == "walk":
            return self.world.off_course() > threshold
        return (action - teacher).pow(2).mean(1).sqrt() > threshold

    # ------------------------------------------------------------------ platform
    def apply(self, a: Tensor) -> None:
        """Execute ``a [N, O]`` (the arbitrated output): walk parameters and head targets to the
        world's motion box; an exposed state goes out into the world. Then one world step."""
        w, c = self.world, self.config
        if c.name == "walk":
            self.clock += 1
            w.step(self._decode(a))
            return
        z = torch.zeros(w.num_robots, device=w.device)
        if c.name == "approach":
            walk, head = a[:, :3], torch.stack([z, self._denorm(a[:, 3], 1), z], 1)
        elif c.name == "trap":
            walk = torch.zeros(w.num_robots, 3, device=w.device)
            head = torch.stack([self._denorm(a[:, k], k) for k in range(3)], 1)
            self.last_indicator = decode_indicator(a[:, 3])
        else:
            walk, head = a[:, :3], torch.stack([z, self._denorm(a[:, 3], 1), self._denorm(a[:, 4], 2)], 1)
            self.last_indicator = decode_indicator(a[:, 5])
        self._walk = walk
        if self.exposed:
            self.mode = torch.where(a[:, 6] > 0, float(TRAPPING), float(SEEKING))
        elif self.stateful and hasattr(self, "_next_mode"):
            self.mode = self._next_mode  # the teacher's own state, updated whoever controls
        self.clock += 1
        w.step(walk, head)

    def outcome(self) -> tuple[Tensor, Tensor]:
        """``(done [N], success [N])`` after :meth:`apply` (bool)."""
        w, c = self.world, self.config
        if c.name == "walk":
            done = w.t >= c.max_steps
            return done, done & (w.tracking() <= c.track_ok)
        if c.name == "trap":
            done = w.t >= c.max_steps
            truth = torch.where(w.trapped, float(TRAP), float(NO_TRAP))
            ok = (self.last_indicator == truth) & (w.trapped == w.trappable)
            return done, done & ok
        if c.name == "approach":
            d, bearing = w.ball_relative().unbind(1)
            good = (d <= 0.42) & (bearing.abs() <= 0.35) & (self._walk[:, 0] < 0.15)
        else:
            good = w.trapped
        self.good = torch.where(good, self.good + 1, torch.zeros_like(self.good))
        success = self.good >= c.hold
        return success | (w.t >= c.max_steps), success


def decode_indicator(u: Tensor) -> Tensor:
    """``[N]`` ternary indicator from its regression output: +1 above 0.5, -1 below -0.5, else 0."""
    return torch.where(u > 0.5, float(TRAP), torch.where(u < -0.5, float(NO_TRAP), float(UNKNOWN)))
