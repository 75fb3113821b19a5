"""``WheeledEnv``: the wheeled-robot simulator as a TorchRL ``EnvBase`` with ``batch_size=[N]``.

A thin shell around :class:`~fuzzyrl.envs.wheeled.sim.WheeledSim`: ``_step`` runs one fused
Warp step and asks the task for reward and termination; ``_reset`` resets the robots named by
the ``"_reset"`` mask (all when absent), leaving the others untouched.

Description
    N differential-drive robots, each in a map of wall segments (a built-in maze, a map file,
    or one per robot). P1 preset: 25 cm robot, seven sonars and an IR beacon bearing, dt 0.1 s.
    P4 preset: Pioneer 3-DX, 177-beam laser and 16 sonars, dt 0.3 s.

Action
    ``"action"`` ``[N, 2]`` float32: left and right wheel speed (m/s), bounded by the robot's
    ``max_wheel_speed`` in the spec; negative values drive backwards.

Observation (one key per sensor group of the layout, plus bookkeeping)

    ============ ========= ======= =======================================================
    key          shape     unit    meaning
    ============ ========= ======= =======================================================
    ``sonar``    [N, 7]    m       P1 sonars LFS, MFS, RFS, LSF, LSB, RSF, RSB
    ``laser``    [N, 177]  m       P4 laser, scanner 0..176 degrees (0 = robot's right)
    ``ring``     [N, 16]   m       P4 sonar ring
    ``beacon``   [N, 3]    rad, m  bearing (CCW +), distance, visible (P1 layouts)
    ``bumper``   [N, 1]    bool    the last step ended in a contact
    ``pose``     [N, 3]    m, rad  x, y, heading (for plots and privileged baselines)
    ``odometry`` [N, 1]    m       path length this episode
    ============ ========= ======= =======================================================

Rewards, termination
    From the task (:mod:`~fuzzyrl.envs.wheeled.tasks`): :class:`MazeEscapeTask` for P1 (distance
    driven, contact = failure, escape = success), :class:`WallFollowTask` for P4 (-1 outside the
    wall-distance band). ``truncated`` when an episode reaches ``max_steps``;
    ``done = terminated | truncated``.

Starting state
    A start pose of the robot's map (``start="cycle"``: robot i takes start ``i % count``;
    ``"random"``: keyed random choice per episode), optional jitter.

Arguments
    ``map`` (name, path, :class:`Map`, or a list for several maps), ``num_envs`` (N),
    ``preset``, ``task``, ``robot``, ``layout``, ``dt``, ``max_steps``, ``seed``, ``noise``,
    ``start``, ``jitter``, ``map_id``, ``device``.

Version history
    v0: first version.

>>> env = WheeledEnv("p1_complex", num_envs=8)
>>> td = env.rollout(20, break_when_any_done=False)   # random actions, failed robots restart
>>> td["next", "sonar"].shape
torch.Size([8, 20, 7])
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .maps import Map
from .robot import RobotConfig, SensorLayout
from .sim import WheeledSim
from .tasks import Task

__all__ = ["WheeledEnv"]


class WheeledEnv(EnvBase):
    """TorchRL environment over the Warp wheeled-robot simulator (see the module docstring)."""

    def __init__(
        self,
        map: Map | str | Sequence[Map | str] = "p1_complex",
        num_envs: int = 1,
        *,
        preset: str = "p1",
        task: Task | None = None,
        robot: RobotConfig | None = None,
        layout: SensorLayout | None = None,
        dt: float | None = None,
        max_steps: int = 1000,
        seed: int = 0,
        noise: bool = True,
        start: str = "cycle",
        jitter: tuple[float, float] = (0.0, 0.0),
        map_id=None,
        cull: bool = True,
        device: str | torch.device = "cpu",
    ):
        super().__init__(device=torch.device(device), batch_size=torch.Size([num_envs]))
        if max_steps < 1:
            raise ValueError(f"max_steps: expected >= 1, got {max_steps}")
        self.sim = WheeledSim(
            map,
            num_envs,
            preset=preset,
            robot=robot,
            layout=layout,
            dt=dt,
            seed=seed,
            noise=noise,
            start=start,
            map_id=map_id,
            cull=cull,
            device=device,
        )
        self.task = task if task is not None else self.sim.preset.task()
        self.task.bind(self.sim.model)
        self.max_steps = int(max_steps)
        self.jitter = tuple(float(v) for v in jitter)
        self._groups = self.sim.model.layout.groups()
        self._make_specs()

    # ---- specs --------------------------------------------------------------------------
    def _make_specs(self) -> None:
        N = self.batch_size[0]
        dev = self.device
        lay = self.sim.model.layout
        obs = {}
        for name, sl in self._groups.items():
            high = torch.tensor(
                [s.max_range for s in lay.sensors[sl]], dtype=torch.float32, device=dev
            )
            k = high.numel()
            obs[name] = Bounded(
                low=torch.zeros(N, k, device=dev),
                high=high.expand(N, k).clone(),
                shape=(N, k),
                dtype=torch.float32,
                device=dev,
            )
        if lay.beacon is not None:
            low = torch.tensor([-math.pi, 0.0, 0.0], device=dev).expand(N, 3).clone()
            high = torch.tensor([math.pi, 1.0e6, 1.0], device=dev).expand(N, 3).clone()
            obs["beacon"] = Bounded(
                low=low, high=high, shape=(N, 3), dtype=torch.float32, device=dev
            )
        obs["bumper"] = Categorical(2, shape=(N, 1), dtype=torch.bool, device=dev)
        obs["pose"] = Unbounded(shape=(N, 3), dtype=torch.float32, device=dev)
        obs["odometry"] = Unbounded(shape=(N, 1), dtype=torch.float32, device=dev)
        self.observation_spec = Composite(obs, shape=(N,), device=dev)
        vmax = float(self.sim.model.robot.max_wheel_speed)
        self.action_spec = Bounded(
            low=-vmax, high=vmax, shape=(N, 2), dtype=torch.float32, device=dev
        )
        self.reward_spec = Unbounded(shape=(N, 1), dtype=torch.float32, device=dev)
        self.done_spec = Composite(
            done=Categorical(2, shape=(N, 1), dtype=torch.bool, device=dev),
            terminated=Categorical(2, shape=(N, 1), dtype=torch.bool, device=dev),
            truncated=Categorical(2, shape=(N, 1), dtype=torch.bool, device=dev),
            shape=(N,),
            device=dev,
        )

    # ---- observation --------------------------------------------------------------------
    def _observation(self) -> dict[str, torch.Tensor]:
        s = self.sim.state
        ranges = s.ranges
        out = {name: ranges[:, sl].clone() for name, sl in self._groups.items()}
        if self.sim.model.layout.beacon is not None:
            out["beacon"] = s.beacon.clone()
        out["bumper"] = s.bumper[:, None].clone()
        out["pose"] = s.pose.clone()
        out["odometry"] = s.odometry[:, None].clone()
        return out

    # ---- EnvBase hooks ------------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.batch_size)
        self.sim.reset(mask, jitter=self.jitter)
        N = self.batch_size[0]
        false = torch.zeros(N, 1, dtype=torch.bool, device=self.device)
        return TensorDict(
            {
                **self._observation(),
                "done": false,
                "terminated": false.clone(),
                "truncated": false.clone(),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.sim.step(tensordict.get("action"))
        state = self.sim.state
        reward, terminated = self.task.evaluate(self.sim.model, state)
        truncated = (state.step >= self.max_steps) & ~terminated
        done = terminated | truncated
        return TensorDict(
            {
                **self._observation(),
                "reward": reward[:, None].to(torch.float32),
                "done": done[:, None],
                "terminated": terminated[:, None],
                "truncated": truncated[:, None],
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _set_seed(self, seed: int | None) -> None:
        """Every robot's noise seed := ``seed``; noise streams restart (tick, episode = 0)."""
        if seed is not None:
            st = self.sim.state
            st.seed.fill_(int(seed) & 0x7FFFFFFF)
            st.tick.zero_()
            st.episode.zero_()

    # ---- pictures -----------------------------------------------------------------------
    def save_trajectory_png(
        self, path, rollout: TensorDictBase, robots: Sequence[int] | int = 8, **kw
    ):
        """PNG of the map with the poses of ``robots`` from ``rollout`` (``env.rollout(...)``).

        ``robots``: indices, or a count (the first ones). Robots must share the drawn map
        (the map of the first listed robot is drawn).
        """
        idx = (
            list(range(min(robots, self.batch_size[0])))
            if isinstance(robots, int)
            else list(robots)
        )
        poses = rollout.get(("next", "pose"))[idx]  # [K, T, 3]
        first = rollout.get("pose")[idx][:, :1]
        traj = torch.cat([first, poses], dim=1).transpose(0, 1)  # [T+1, K, 3]
        m = int(self.sim.model.map_id[idx[0]])
        kw.setdefault("labels", [f"robot {i}" for i in idx])
        return self.sim.render_png(path, traj, map_index=m, **kw)
