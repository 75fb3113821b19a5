"""The batched legged-soccer simulator: many fields stepped by one Warp launch.

>>> import torch
>>> from fuzzyrl.envs.legged import SoccerSim, p2_config
>>> sim = SoccerSim(p2_config(), num_fields=8)
>>> sim.reset(start="play2")
>>> sim.step(torch.zeros(8, dtype=torch.long))      # everybody walks forward one step
>>> sim.local_map.shape                              # B(theta, d, s, CV) of 9 objects
torch.Size([8, 9, 4])
>>> steps = sim.step_behaviour(torch.full((8,), 1))  # chase_ball until the feature state changes

Shapes: N = num_fields x robots_per_field robots, F = num_fields fields, O = 9 objects in the
order of :data:`~fuzzyrl.envs.legged.ids.OBJECTS` (ball, target goal, own goal, six
landmarks). Robot i lives on field i // robots_per_field.

Autoreset: none. A field whose goal is scored keeps stepping (its goal stays latched) until it is
reset by mask; the env adapters reset it.
"""

from __future__ import annotations

import copy
import math
import os
from collections.abc import Sequence

import torch

from .behaviours import BehaviourConfig
from .config import SoccerConfig
from .ids import HeadMode
from .model import SoccerModel, SoccerState
from .plays import Start, start_boxes

__all__ = ["SoccerSim", "CUDA_KERNEL_ENV", "CUDA_DEFAULT"]

CUDA_KERNEL_ENV = "FUZZYRL_SOCCER_CUDA_KERNEL"
"""Environment variable naming the primitive step's CUDA build (one of
:data:`~.kernels.CUDA_VARIANTS`, optionally ``/B`` or ``/BxK``; default :data:`CUDA_DEFAULT`);
the CPU always runs the plain kernel."""

CUDA_DEFAULT = "split/128x4"
"""The CUDA build when :data:`CUDA_KERNEL_ENV` is unset. One H100, 2026-12-22
(``benchmarks/soccer_step.py --device cuda --cuda-kernels plain,split,split/128x4``): 4.2 M robots
``plain`` 9.9e8, ``split`` 1.14e9, ``split/128x4`` 1.19e9 robot-steps/s; 16.8 M ``plain`` 1.01e9,
``split/128x4`` 1.20e9. With perception as one loop over the objects: H100, 4.2 M, ``plain``
1.09e9, ``split/128x4`` 1.55e9; H200, 16.8 M, 1.14e9 / 1.85e9 (``split/128x6`` 1.60e9 at 4.2 M).
Perception is still ~75 % of the step (``benchmarks/step_phases.py``)."""


class SoccerSim:
    """N legged robots on F soccer fields, stepped by Warp kernels on ``device``.

    Args:
        config: the world (default: :class:`SoccerConfig`, P0's 3 m x 2 m field).
        num_fields: F, the number of independent fields.
        device: a torch device (``cpu`` or ``cuda``); the kernels run there.
        attack: [N] +1 / -1 goal each robot attacks (default all +1: the +x goal).
        behaviour: thresholds of the scripted behaviours.
        id_offset: added to the robot index in the noise key, so a batch split across processes
            reproduces the noise of the whole batch.

    The state is in :attr:`state` (a :class:`SoccerState` of tensors); the commonly read parts
    are exposed as properties returning the live tensors (clone to keep them).
    """

    def __init__(
        self,
        config: SoccerConfig | None = None,
        *,
        num_fields: int = 1,
        device: torch.device | str = "cpu",
        attack: torch.Tensor | Sequence[int] | None = None,
        behaviour: BehaviourConfig | None = None,
        id_offset: int = 0,
    ):
        import warp as wp

        from fuzzyrl.warp_util import init, torch_device, view, warp_device

        from . import kernels, kernels_behaviour, kernels_reset

        init()
        if num_fields < 1:
            raise ValueError(f"num_fields: {num_fields} must be >= 1")
        self._wp = wp
        self._k = kernels
        self._kb = kernels_behaviour
        self._kr = kernels_reset
        # a private copy: the kernels' parameters are packed from it once
        self.config = copy.deepcopy(config) if config is not None else SoccerConfig()
        self.device = torch_device(device)
        self._wp_device = warp_device(self.device)
        self.num_fields = int(num_fields)
        self.robots_per_field = self.config.robots_per_field
        self.num_robots = self.num_fields * self.robots_per_field
        self.model = SoccerModel(self.config, self.device)
        self.state = SoccerState.allocate(self.num_fields, self.config, self.device)
        if attack is not None:
            a = torch.as_tensor(attack, dtype=torch.int32, device=self.device).reshape(-1)
            if a.shape[0] != self.num_robots or not bool(((a == 1) | (a == -1)).all()):
                raise ValueError(f"attack: needs {self.num_robots} values of +1 or -1")
            self.state.attack.copy_(a)
        self.behaviour_config = behaviour if behaviour is not None else BehaviourConfig()
        self._bp = self.behaviour_config.params(self.config.robot.radius + self.config.ball.radius)
        self._s = self.state.warp()
        self._id_offset = int(id_offset)
        self._noisy = bool(self.config.noise)
        self._seed = int(self.config.seed)
        self._beh = torch.zeros(self.num_robots, dtype=torch.int32, device=self.device)
        self._fmask = torch.zeros(self.num_fields, dtype=torch.int32, device=self.device)
        self.behaviour_steps = torch.zeros(self.num_robots, dtype=torch.int32, device=self.device)
        """[N] primitive steps taken by the last :meth:`step_behaviour`"""
        self.behaviour_reward = torch.zeros(self.num_robots, dtype=torch.float32, device=self.device)
        """[N] reward summed over the last :meth:`step_behaviour`"""
        self._views = dict(
            beh=view(self._beh),
            fmask=view(self._fmask),
            bsteps=view(self.behaviour_steps),
            breward=view(self.behaviour_reward),
        )
        self.field_of_robot = torch.arange(self.num_robots, device=self.device) // self.robots_per_field
        """[N] long: the field index of each robot"""
        self._rebuild()
        self.reset()

    # ------------------------------------------------------------------ parameters
    def _record(self, kernel, dim, inputs):
        """A recorded launch: replaying it skips Warp's per-launch argument packing (~45 us
        with these structs, against ~6 us for a replay)."""
        block = kernel.module.options.get("block_dim", 256)  # a bounded CUDA build's block size
        return self._wp.launch(kernel, dim=dim, inputs=inputs, device=self._wp_device, block_dim=block, record_cmd=True)

    def step_launches(self, build: str = "plain") -> tuple:
        """The recorded launches of one primitive step as the build ``build`` of
        :data:`~.kernels.CUDA_VARIANTS` (any device; ``plain`` is the CPU's and the default)."""
        dims = {"fields": self.num_fields, "robots": self.num_robots}
        return tuple(self._record(k, dims[per], [self._p, self._s]) for k, per in self._k.cuda_step_kernels(build))

    def _rebuild(self) -> None:
        self._p = self.model.params(noisy=self._noisy, seed=self._seed, id_offset=self._id_offset)
        F, N, v = self.num_fields, self.num_robots, self._views
        build = os.environ.get(CUDA_KERNEL_ENV) or CUDA_DEFAULT if self.device.type == "cuda" else "plain"
        self._step_cmds = self.step_launches(build)
        self._act_cmd = self._record(self._kb.behaviour_kernel, N, [self._p, self._bp, self._s, v["beh"]])
        self._beh_k = self.config.behaviour_max_steps
        self._beh_cmd = self._record(
            self._kb.behaviour_step_kernel,
            F,
            [self._p, self._bp, self._s, v["beh"], self._beh_k, self.config.max_steps, v["bsteps"], v["breward"]],
        )
        self._refresh_cmd = self._record(self._kr.refresh_kernel, F, [self._p, self._s, v["fmask"], 1])
        self._refresh_clear = 1
        self._boxes_cache = {}

    @property
    def noise(self) -> bool:
        """Whether motion, kick, perception and fall noise are on."""
        return self._noisy

    def set_noise(self, enabled: bool) -> None:
        """Switch all noise on or off (the noise-free mode is exact: step table, geometry)."""
        self._noisy = bool(enabled)
        self._rebuild()

    def set_seed(self, seed: int, *, restart: bool = True) -> None:
        """Change the noise seed (noise is keyed on seed, robot index and the robot's tick).

        With ``restart`` the robots' tick and episode counters go back to 0 too, so from the
        next reset on the sim replays exactly what a fresh sim with this seed would do.
        """
        self._seed = int(seed)
        if restart:
            self.state.tick.zero_()
            self.state.episode.zero_()
        self._rebuild()

    # ------------------------------------------------------------------ masks
    @property
    def _stream(self):
        """Warp stream of torch's current CUDA stream (None on the CPU): launches stay ordered
        with torch's work and go into a CUDA graph being captured on it."""
        if self.device.type != "cuda":
            return None
        return self._wp.stream_from_torch(torch.cuda.current_stream(self.device))

    def _field_mask(self, mask: torch.Tensor | None) -> torch.Tensor:
        """Robot mask [N] (or field mask [F]) -> int32 field mask [F] in the shared buffer."""
        if mask is None:
            self._fmask.fill_(1)
            return self._fmask
        mask = torch.as_tensor(mask, device=self.device).to(torch.bool).reshape(-1)
        if mask.shape[0] == self.num_robots:
            fm = mask.view(self.num_fields, self.robots_per_field).any(1)
        elif mask.shape[0] == self.num_fields:
            fm = mask
        else:
            raise ValueError(f"mask: needs {self.num_robots} robot or {self.num_fields} field entries, got {mask.shape[0]}")
        self._fmask.copy_(fm)
        return self._fmask

    # ------------------------------------------------------------------ reset
    def reset(
        self,
        mask: torch.Tensor | None = None,
        *,
        start: str | Start | Sequence[str | Start] = "random",
        jitter: float = 0.0,
        heading_jitter: float = 0.0,
    ) -> None:
        """Reset the fields selected by ``mask`` ([N] robots or [F] fields, bool; None: all).

        Robots and balls are drawn from the start boxes (``start``: a name in
        :data:`~fuzzyrl.envs.legged.plays.STARTS` such as ``"play3"``, ``"p0"``, ``"random"``,
        or one per robot), keyed on (seed, robot, episode count), so a reset is reproducible and
        independent of the batch size. The local map is cleared and the robot looks once.
        A field resets as a whole: every robot of a field in the mask is reset.
        """
        for name, value in (("jitter", jitter), ("heading_jitter", heading_jitter)):
            if not (math.isfinite(float(value)) and float(value) >= 0):
                raise ValueError(f"{name}: {value} must be a finite number >= 0 (m, rad)")
        key = (start if isinstance(start, (str, Start)) else tuple(start), float(jitter), float(heading_jitter))
        cached = self._boxes_cache.get(key)
        if cached is None:
            boxes = start_boxes(start, self.config, self.state.attack, jitter=jitter, heading_jitter=heading_jitter)
            if len(self._boxes_cache) > 16:
                self._boxes_cache.clear()
            wb = self._wp.from_torch(boxes)
            cmd = self._record(self._kr.reset_kernel, self.num_fields, [self._p, self._s, self._views["fmask"], wb])
            cached = self._boxes_cache[key] = (boxes, wb, cmd)
        self._field_mask(mask)
        cached[2].launch(stream=self._stream)

    # ------------------------------------------------------------------ stepping
    def step(self, command: torch.Tensor | None = None, head: torch.Tensor | int | None = None) -> None:
        """One primitive step of every field.

        Args:
            command: [N] walking command ids (into :data:`~.ids.COMMANDS`); None keeps the
                commands already in the control buffer (written by :meth:`act` or an FSM).
            head: [N] head mode ids or one (into :data:`~.ids.HEAD_MODES`: auto, scan, forward,
                goal; e.g. ``HeadMode.FORWARD``); None: auto when ``command`` is given, else
                keep the buffer.
        """
        if command is not None:
            self.state.cmd.copy_(command)
            if head is None:
                self.state.head_cmd.fill_(HeadMode.AUTO)
        if head is not None:
            if isinstance(head, int):
                self.state.head_cmd.fill_(head)
            else:
                self.state.head_cmd.copy_(head)
        for cmd in self._step_cmds:
            cmd.launch(stream=self._stream)

    def act(self, behaviour: torch.Tensor) -> None:
        """Write the scripted behaviours' commands for the current local map into the control
        buffer ([N] behaviour ids into :data:`~.ids.BEHAVIOURS`); a following ``step()`` executes them.

        Behaviours decide on the local map predicted past the robot's pending (delayed)
        commands, and count their own ticks (reset with :meth:`start_behaviour`)."""
        self._beh.copy_(behaviour)
        self._act_cmd.launch(stream=self._stream)

    def start_behaviour(self, mask: torch.Tensor | None = None) -> None:
        """Restart the behaviour step counters (the scripted behaviours' internal time)."""
        if mask is None:
            self.state.beh_steps.zero_()
        else:
            self.state.beh_steps.masked_fill_(torch.as_tensor(mask, device=self.device, dtype=torch.bool), 0)

    def step_behaviour(self, behaviour: torch.Tensor, *, max_steps: int | None = None) -> torch.Tensor:
        """A temporally extended action (P2 §2.2): run behaviour ``behaviour[i]`` on each robot
        until its feature state changes (with several robots per field: any robot's on the
        field), a goal, the episode limit, or ``max_steps`` primitive steps (default
        ``config.behaviour_max_steps``). Fields run independently inside one launch; a field
        whose behaviour has ended waits, unchanged, for the others.

        Returns:
            [N] int32 primitive steps each robot's behaviour took (also in
            :attr:`behaviour_steps`; the summed reward is in :attr:`behaviour_reward`). A field
            that is already done takes 0 steps.
        """
        self._beh.copy_(behaviour)
        k = self.config.behaviour_max_steps if max_steps is None else int(max_steps)
        if k < 1:
            raise ValueError(f"max_steps: {k} must be >= 1")
        if k != self._beh_k:
            self._beh_cmd.set_param_by_name("max_k", k)
            self._beh_k = k
        self._beh_cmd.launch(stream=self._stream)
        return self.behaviour_steps

    # ------------------------------------------------------------------ teleports
    def set_state(
        self,
        *,
        robot_pose: torch.Tensor | None = None,
        ball_pos: torch.Tensor | None = None,
        ball_vel: torch.Tensor | None = None,
        mask: torch.Tensor | None = None,
        clear_map: bool = True,
    ) -> None:
        """Teleport robots and balls of the masked fields, then let the robots look once.

        Positions must be finite and on the field (inside its walls or a goal box; x along the
        field, 0 at the centre), velocities finite: anything else is refused with a ``ValueError`` naming the row.

        Args:
            robot_pose: [N, 3] (x, y, theta) for every robot, or [M, 3] for the M masked robots.
            ball_pos: [F, 2] for every field, or [Mf, 2] for the masked fields; the ball's
                velocity becomes ``ball_vel`` (or 0) and the field's latched goal is cleared.
            ball_vel: [F, 2] or [Mf, 2] ball velocity [m/s] (without ball_pos: just the velocity).
            mask: [N] robots or [F] fields (bool); None: all.
            clear_map: forget the local maps of the affected robots (a teleported robot's memory
                is wrong); False keeps them (then the records are stale until seen again).
        """
        for name, value, cols in (("robot_pose", robot_pose, 3), ("ball_pos", ball_pos, 2), ("ball_vel", ball_vel, 2)):
            if value is not None:
                _check_rows(name, torch.as_tensor(value, dtype=torch.float32), cols,
                            None if name == "ball_vel" else self.config.field)
        st = self.state
        fm = self._field_mask(mask).to(torch.bool).clone()
        rm = fm.repeat_interleave(self.robots_per_field)
        if robot_pose is not None:
            _masked_set(st.pose, rm, torch.as_tensor(robot_pose, dtype=torch.float32, device=self.device))
        if ball_pos is not None:
            _masked_set(st.ball_pos, fm, torch.as_tensor(ball_pos, dtype=torch.float32, device=self.device))
            st.ball_vel[fm] = 0.0
            st.goal[fm] = 0
            st.goal_t[fm] = 0
        if ball_vel is not None:
            _masked_set(st.ball_vel, fm, torch.as_tensor(ball_vel, dtype=torch.float32, device=self.device))
        if int(clear_map) != self._refresh_clear:
            self._refresh_clear = int(clear_map)
            self._refresh_cmd.set_param_by_name("clear", self._refresh_clear)
        self._refresh_cmd.launch(stream=self._stream)

    def get_state(self) -> dict[str, torch.Tensor]:
        """Copies of the true poses: ``robot_pose`` [N, 3], ``ball_pos`` [F, 2], ``ball_vel`` [F, 2]."""
        st = self.state
        return {"robot_pose": st.pose.clone(), "ball_pos": st.ball_pos.clone(), "ball_vel": st.ball_vel.clone()}

    def snapshot(self) -> SoccerState:
        """A full copy of the state (restore it with :meth:`restore`)."""
        return self.state.clone()

    def restore(self, snapshot: SoccerState) -> None:
        """Copy a :meth:`snapshot` back in place."""
        self.state.copy_(snapshot)

    # ------------------------------------------------------------------ observations
    @property
    def local_map(self) -> torch.Tensor:
        """[N, 9, 4] B(theta [rad], d [m], s [px], CV) per object, theta relative to the heading."""
        return self.state.lmap

    @property
    def feature_state(self) -> torch.Tensor:
        """[N] int32 P2 feature state s = 8·p1 + 4·p2 + 2·p3 + p4 (0..15)."""
        return self.state.feature

    @property
    def features(self) -> torch.Tensor:
        """[N, 4] bool feature events (p1 ball found, p2 ball near, p3 behind ball, p4 aligned)."""
        s = self.state.feature
        return torch.stack([(s >> 3) & 1, (s >> 2) & 1, (s >> 1) & 1, s & 1], dim=-1).bool()

    @property
    def reward(self) -> torch.Tensor:
        """[N] reward of the last primitive step (P2 heterogeneous rewards)."""
        return self.state.reward

    @property
    def head_pan(self) -> torch.Tensor:
        """[N] head pan [rad]."""
        return self.state.pan

    @property
    def fallen(self) -> torch.Tensor:
        """[N] bool: the robot is down."""
        return self.state.fallen > 0

    @property
    def t(self) -> torch.Tensor:
        """[N] int32 primitive steps in the current episode."""
        return self.state.t

    def goal_for_robot(self) -> torch.Tensor:
        """[N] int32: +1 the robot's target goal was scored, -1 its own goal, 0 no goal yet."""
        return self.state.goal[self.field_of_robot] * self.state.attack

    def goal_steps(self) -> torch.Tensor:
        """[N] int32 episode step at which the field's goal fell (0 if none)."""
        return self.state.goal_t[self.field_of_robot]

    def terminated(self) -> torch.Tensor:
        """[N] bool: a goal was scored on the robot's field."""
        if self.robots_per_field == 1:
            return self.state.goal != 0
        return self.state.goal[self.field_of_robot] != 0

    def truncated(self) -> torch.Tensor:
        """[N] bool: the episode limit ``config.max_steps`` was reached without a goal."""
        return (self.state.t >= self.config.max_steps) & ~self.terminated()


def _check_rows(name: str, value: torch.Tensor, cols: int, field=None) -> None:
    """``value [M, cols]`` finite, and (with ``field``) its x, y inside the field's walls."""
    if value.dim() != 2 or value.shape[1] != cols:
        raise ValueError(f"{name}: expected shape [rows, {cols}], got {tuple(value.shape)}")
    bad = ~torch.isfinite(value).all(1)
    if field is not None:
        hl, hw = field.length / 2 + field.goal_depth, field.width / 2  # a ball may be in a goal box
        bad |= (value[:, 0].abs() > hl) | (value[:, 1].abs() > hw)
    if bool(bad.any()):
        i = int(torch.nonzero(bad)[0])
        where = (f" on the field (|x| <= {field.length / 2 + field.goal_depth:g}, |y| <= {field.width / 2:g} m)"
                 if field is not None else "")
        raise ValueError(f"{name}: row {i} {value[i].tolist()} must be finite{where}")


def _masked_set(dst: torch.Tensor, mask: torch.Tensor, value: torch.Tensor) -> None:
    if value.shape[0] == dst.shape[0]:
        dst[mask] = value[mask]
    elif value.shape[0] == int(mask.sum()):
        dst[mask] = value
    else:
        raise ValueError(f"expected {dst.shape[0]} rows or {int(mask.sum())} masked rows, got {value.shape[0]}")
