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

Observation
    One key per sensor group of the layout (P1: ``sonar [N, 7]``; P4: ``laser [N, 177]``,
    ``ring [N, 16]``, metres), then ``beacon [N, 3]`` (P1 layouts), ``bumper [N, 1]`` bool,
    ``pose [N, 3]`` and ``odometry [N, 1]``; every key is ``[N, k]`` (a trailing dimension
    even for one value) and float32 but ``bumper``. With ``flat_observation=True`` one more key,
    ``"observation" [N, D]`` float32, holds all of them in that order, flattened and cast
    (``bumper`` 0.0/1.0), with a ``Bounded`` spec of the concatenated bounds; the per-key
    outputs stay (both are written every step), or go with ``flat_observation="only"`` (a
    rollout then stacks half the bytes; costs measured in
    ``benchmarks/results/env_flat_observation_2026-12-22.md``).
    :meth:`WheeledEnv.observation_columns` gives each key's columns (P1: ``sonar`` 0:7,
    ``beacon`` 7:10, ``bumper`` 10, ``pose`` 11:14, ``odometry`` 14; D = 15). Bounds: hard for ranges, angles, visibility and odometry (at most
    ``max_steps`` steps of driving), an envelope from the env's maps for positions and the
    beacon distance. The table of keys, shapes, bounds, dtypes and units is
    :mod:`~fuzzyrl.envs.wheeled.spaces`, which the Gymnasium adapter renders too.

Rewards, termination
    From the task (:mod:`~fuzzyrl.envs.wheeled.tasks`): :class:`MazeEscapeTask` for P1 (distance
    driven, contact = failure, escape = success), :class:`WallFollowTask` for P4 (-1 outside the
    wall-distance band). ``truncated`` when an episode reaches ``max_steps``;
    ``done = terminated | truncated``.

Starting state
    A start pose of the robot's map, chosen at each reset by ``start``: ``"random"`` (the
    default) draws one per robot and episode, keyed on (seed, robot id, episode number), so the
    choice does not depend on N and the same seed replays it; ``"cycle"`` gives robot i start
    ``i % count`` every episode; ``"first"`` the first. ``jitter`` = (position, heading)
    standard deviations (m, rad) of keyed Gaussian noise on it, default (0.05, 0.3) (see
    :data:`~fuzzyrl.envs.wheeled.sim.ENV_JITTER`: rarely on a wall, enough to drive apart).
    Why these defaults: with the old ones (``"cycle"``, no jitter) the 64 robots of a batch on
    ``p1_complex`` (two start poses) started as 32 copies each of two robots (without noise
    they drove two trajectories), so a batch explored two starts and evaluation was bimodal;
    RL wants i.i.d. starts. The old
    behaviour is ``start="cycle", jitter=(0, 0)``.

    ``stagger=True`` (default False) also draws each robot's step counter in ``[0,
    max_steps)`` at a full reset (one without a ``"_reset"`` mask, e.g. a collector's first),
    keyed like the start (:func:`~fuzzyrl.envs.wheeled.sim.stagger`), so that robots that
    survive do not all truncate at the same step (and a collector's batches do not all end
    episodes together); later resets of done robots start at 0. Off by default because it
    shortens each robot's first episode (returns logged for it are partial), as RSL-RL's
    ``init_at_random_ep_len``; turn it on for long on-policy training runs.

Arguments
    ``map`` (name, path, :class:`Map`, or a list for several maps), ``num_envs`` (N),
    ``preset``, ``task``, ``robot``, ``layout``, ``dt``, ``max_steps``, ``seed``, ``noise``,
    ``start``, ``jitter``, ``stagger``, ``flat_observation``, ``map_id``, ``device``,
    ``cuda_graph`` (on CUDA, replay each step -- simulator, task, masked reset, observations --
    from one captured CUDA graph, and ``env.rollout(T, policy, break_when_any_done=False)``
    ``env.rollout_chunk`` (32) steps at a time with the policy in the graph:
    :mod:`~fuzzyrl.envs.fast_mdp`, :mod:`~fuzzyrl.envs.rollout_graph`; off by default: the
    graph fixes the Python numbers of the step, such as ``max_steps``, until
    ``env.release_graph()``, and the policy must be capturable. On an H100 the P1 rollout ran
    1.8-2.7x faster than one graph a step at 4 096-1 M robots: 0.37-0.39 of the raw step at
    65 536, 0.50 at 262 144, 0.60 at 1 M).

Speed
    ``env.rollout`` and TorchRL collectors step through a fused ``step_and_maybe_reset``
    (:mod:`~fuzzyrl.envs.fast_mdp`) that gives TorchRL's entries without its generic per-step
    bookkeeping; with ``cuda_graph`` a rollout runs as graphs of many steps (above).

Version history
    v0: first version. 2026-12-22: default starts ``"random"`` with jitter (0.05, 0.3) (were
    ``"cycle"``, no jitter); ``stagger`` and ``flat_observation``; realistic bounds (map
    envelope, episode path length) instead of 1e6 / 1e9.

>>> env = WheeledEnv("p1_complex", num_envs=8)
>>> td = env.rollout(20, break_when_any_done=False)   # random actions, failed robots restart
>>> td["next", "sonar"].shape
torch.Size([8, 20, 7])
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ..fast_mdp import FastStepAndReset
from ..rollout_graph import GraphRollout
from .maps import Map
from .robot import RobotConfig, SensorLayout
from .sim import ENV_JITTER, ENV_START, WheeledSim, stagger
from .spaces import (
    FLAT_KEY,
    ObservationKey,
    action_key,
    episode_bounds,
    flat_bounds,
    flat_columns,
    flat_mode,
    flatten,
    observation_keys,
    observe,
)
from .tasks import Task

__all__ = ["WheeledEnv"]


def _spec(row: ObservationKey, n: int, device) -> Bounded | Unbounded | Categorical:
    """The TorchRL spec ``[n, *row.shape]`` of a table row: ``Categorical(2)`` for bool,
    ``Bounded`` for hard bounds, ``Unbounded`` for an envelope (see :mod:`.spaces`)."""
    shape = (n, *row.shape)
    if row.dtype == torch.bool:
        return Categorical(2, shape=shape, dtype=row.dtype, device=device)
    if not row.hard:
        return Unbounded(shape=shape, dtype=row.dtype, device=device)
    low, high = (
        torch.tensor(b, dtype=row.dtype, device=device).reshape(row.shape).expand(shape).clone()
        for b in (row.low, row.high)
    )
    return Bounded(low=low, high=high, shape=shape, dtype=row.dtype, device=device)


class WheeledEnv(GraphRollout, FastStepAndReset, EnvBase):
    """TorchRL environment over the Warp wheeled-robot simulator (see the module docstring)."""

    _reset_gives_all = True  # a masked reset leaves the other robots' state as it was; flags False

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
        start: str = ENV_START,
        jitter: tuple[float, float] = ENV_JITTER,
        stagger: bool = False,
        flat_observation: bool | str = False,
        map_id=None,
        cull: bool = True,
        device: str | torch.device = "cpu",
        cuda_graph: bool = False,
    ):
        super().__init__(device=torch.device(device), batch_size=torch.Size([num_envs]))
        self.cuda_graph = bool(cuda_graph)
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
        self.stagger = bool(stagger)
        self._flat, self._per_key = flat_mode(flat_observation)
        self.flat_observation = flat_observation
        self._make_specs()

    # ---- specs (rendered from the table in .spaces) ----------------------------------------
    def _make_specs(self) -> None:
        N = self.batch_size[0]
        dev = self.device
        box, path = episode_bounds(self.sim.model, self.max_steps)
        self._keys = observation_keys(self.sim.model.layout, box=box, path=path)
        specs = {k.key: _spec(k, N, dev) for k in self._keys} if self._per_key else {}
        if self._flat:
            low, high = flat_bounds(self._keys)
            D = low.numel()
            specs[FLAT_KEY] = Bounded(
                low=low.to(dev).expand(N, D).clone(),
                high=high.to(dev).expand(N, D).clone(),
                shape=(N, D),
                dtype=torch.float32,
                device=dev,
            )
        self.observation_spec = Composite(specs, shape=(N,), device=dev)
        self.action_spec = _spec(action_key(self.sim.model.robot), N, dev)
        low, high = self.action_spec.space.low, self.action_spec.space.high
        self._action_box = (low, high, high - low)
        self.reward_spec = Unbounded(shape=(N, 1), dtype=torch.float32, device=dev)
        # done flags of a reset inside a rollout graph (never written; made here, not while capturing)
        self.__dict__["_false_flags"] = torch.zeros(N, 1, dtype=torch.bool, device=dev)
        self.done_spec = Composite(
            done=Categorical(2, shape=(N, 1), dtype=torch.bool, device=dev),
            terminated=Categorical(2, shape=(N, 1), dtype=torch.bool, device=dev),
            truncated=Categorical(2, shape=(N, 1), dtype=torch.bool, device=dev),
            shape=(N,),
            device=dev,
        )

    def _observation(self) -> dict[str, torch.Tensor]:
        out = observe(self._keys, self.sim.state, copy=not self.__dict__.get("_observe_views", False))
        if self._flat:
            flat = flatten(out, self._keys)
            if not self._per_key:
                return {FLAT_KEY: flat}
            out[FLAT_KEY] = flat
        return out

    def observation_columns(self) -> dict[str, slice]:
        """``{key: slice}``: the columns of each observation key in ``"observation" [N, D]``
        (``flat_observation=True``), in the table's order; e.g. ``td["observation"][:,
        env.observation_columns()["sonar"]]`` equals ``td["sonar"]``."""
        return flat_columns(self._keys)

    def rand_action(self, tensordict: TensorDictBase | None = None) -> TensorDictBase:
        """Uniform random wheel speeds within the action bounds, written to ``"action"``.

        The same numbers as the spec's generic sampler (``uniform_() * (high - low) + low``,
        clipped to the bounds, from torch's generator) in four tensor ops: TorchRL's
        ``rollout`` without a policy calls this every step.
        """
        low, high, span = self._action_box
        action = torch.empty(low.shape, dtype=low.dtype, device=low.device).uniform_()
        action = action * span + low  # clamp(x, low, high) = minimum(maximum(x, low), high)
        if tensordict is None:
            return TensorDict._new_unsafe({"action": torch.clamp(action, low, high)}, batch_size=self.batch_size,
                                          device=self.device)
        if self.__dict__.get("_observe_views", False):  # a rollout graph's buffer: write in place
            torch.clamp(action, low, high, out=tensordict.get("action"))
        else:
            tensordict.set("action", torch.clamp(action, low, high))
        return tensordict

    # ---- EnvBase hooks ------------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.batch_size)
        self.sim.reset(mask, jitter=self.jitter)
        if self.stagger and mask is None:
            stagger(self.sim.state, self.max_steps)
        N = self.batch_size[0]
        if self.__dict__.get("_observe_views", False):  # inside a rollout graph: one shared False
            false = self.__dict__["_false_flags"]
            flags = (false, false, false)
        else:
            false = torch.zeros(N, 1, dtype=torch.bool, device=self.device)
            flags = (false, false.clone(), false.clone())
        return TensorDict(
            {
                **self._observation(),
                "done": flags[0],
                "terminated": flags[1],
                "truncated": flags[2],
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
        # the keys and shapes are the specs' by construction: skip TensorDict's per-key checks
        return TensorDict._new_unsafe(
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
        def pose(td):  # [N, T, 3]: the "pose" key, or its columns of the flat observation
            if "pose" in td.keys():
                return td.get("pose")
            return td.get(FLAT_KEY)[..., self.observation_columns()["pose"]]

        poses = pose(rollout.get("next"))[idx]  # [K, T, 3]
        first = pose(rollout)[idx][:, :1]
        traj = torch.cat([first, poses], dim=1).transpose(0, 1)  # [T+1, K, 3]
        m = int(self.sim.model.map_id[idx[0]])
        kw.setdefault("labels", [f"robot {i}" for i in idx])
        return self.sim.render_png(path, traj, map_index=m, **kw)
