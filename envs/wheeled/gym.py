"""Gymnasium adapters over the same simulator.

* :class:`WheeledVectorEnv` (``gymnasium.vector.VectorEnv``): N robots, NumPy in and out,
  ``metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP``: after a sub-env reports
  ``terminated`` or ``truncated``, its *next* ``step`` ignores the action, resets it and returns
  the first observation of the new episode with reward 0 and both flags False (Gymnasium 1.x
  default, as in ``CartPoleVectorEnv``). ``reset(options={"reset_mask": mask})`` resets only
  the masked sub-envs.
* :class:`WheeledGymEnv` (``gymnasium.Env``): one robot, for ``gymnasium.utils.env_checker``
  and single-env code.

Observations are a ``spaces.Dict`` of ``Box`` spaces with the keys, shapes, bounds and dtypes of
:class:`~fuzzyrl.envs.wheeled.env.WheeledEnv`: both adapters render the table in
:mod:`~fuzzyrl.envs.wheeled.spaces` (one key per sensor group, ``beacon``, ``bumper`` (bool),
``pose``, ``odometry``; with ``flat_observation=True`` also ``"observation"``, a float32
``Box`` ``[D]`` of all of them in that order, :meth:`WheeledVectorEnv.observation_columns`;
``"only"``: that key alone).
Starts, jitter and ``stagger`` are those of ``WheeledEnv`` (default: a keyed random start pose
per episode, jitter (0.05 m, 0.3 rad); ``start="cycle", jitter=(0, 0)`` for the old ones); a
reset without ``reset_mask`` is the full reset that ``stagger`` acts on.
Actions are wheel speeds ``[2]`` (m/s) per sub-env. Seeding:
``reset(seed=s)`` sets every robot's noise seed to ``s`` (and robot ``i`` keys its noise on
``i``), so results are reproducible and independent of N. A wrongly shaped or non-finite action
is refused with a ``ValueError`` (:func:`wheel_speeds`); finite speeds past the wheel limit are
clipped to it. Gymnasium ids: ``fuzzyrl/Wheeled-v0`` (:mod:`fuzzyrl.envs.registration`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..registration import register_envs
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

__all__ = ["WheeledVectorEnv", "WheeledGymEnv", "wheel_speeds"]


def _space(row: ObservationKey) -> spaces.Box:
    """The Gymnasium ``Box`` of a table row: its shape, dtype and bounds."""
    dtype = torch.empty(0, dtype=row.dtype).numpy().dtype
    low, high = (np.asarray(b, dtype=dtype).reshape(row.shape) for b in (row.low, row.high))
    return spaces.Box(low, high, shape=row.shape, dtype=dtype)


def wheel_speeds(actions, num_envs: int, device) -> torch.Tensor:
    """Check and convert Gymnasium actions to wheel speeds ``[num_envs, 2]`` float32 (m/s).

    The shape must be ``(num_envs, 2)`` exactly (``(2,)`` also taken when ``num_envs == 1``): a
    flat ``(2 * num_envs,)`` array is refused rather than silently reshaped. NaN or infinite
    speeds are refused (the simulator itself reads NaN as 0). Finite speeds beyond the robot's
    limit are clipped to ``[-vmax, vmax]`` per wheel by the simulator, like the real motors.
    """
    a = np.asarray(actions, dtype=np.float32)
    if a.shape != (num_envs, 2) and not (num_envs == 1 and a.shape == (2,)):
        raise ValueError(
            f"actions: expected shape ({num_envs}, 2) (num_envs x [left, right] wheel speed, m/s), got {a.shape}"
        )
    if not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a.reshape(num_envs, 2)))[0]
        raise ValueError(
            f"actions: wheel speeds must be finite, got {a.reshape(num_envs, 2)[tuple(bad)]} for env {bad[0]}"
        )
    return torch.as_tensor(a.reshape(num_envs, 2), device=device)


def _observation(
    keys: list[ObservationKey], sim: WheeledSim, flat: bool = False, per_key: bool = True
) -> dict[str, np.ndarray]:
    obs = observe(keys, sim.state)
    if flat:
        f = flatten(obs, keys)
        obs = {FLAT_KEY: f} if not per_key else {**obs, FLAT_KEY: f}
    return {name: v.cpu().numpy() for name, v in obs.items()}


class WheeledVectorEnv(VectorEnv):
    """N wheeled robots as a Gymnasium vector env (next-step autoreset; see the module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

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
        device: str | torch.device = "cpu",
    ):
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
            device=device,
        )
        self.task = task if task is not None else self.sim.preset.task()
        self.task.bind(self.sim.model)
        self.max_steps = int(max_steps)
        self.jitter = jitter
        self.stagger = bool(stagger)
        self._flat, self._per_key = flat_mode(flat_observation)
        self.flat_observation = flat_observation
        self.num_envs = int(num_envs)
        box, path = episode_bounds(self.sim.model, self.max_steps)
        self._keys = observation_keys(self.sim.model.layout, box=box, path=path)
        obs_spaces = {k.key: _space(k) for k in self._keys} if self._per_key else {}
        if self._flat:
            low, high = (b.numpy() for b in flat_bounds(self._keys))
            obs_spaces[FLAT_KEY] = spaces.Box(low, high, shape=low.shape, dtype=np.float32)
        self.single_observation_space = spaces.Dict(obs_spaces)
        self.single_action_space = _space(action_key(self.sim.model.robot))
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._prev_done = np.zeros(self.num_envs, dtype=np.bool_)
        self._device = self.sim.model.device

    def observation_columns(self) -> dict[str, slice]:
        """``{key: slice}``: each key's columns in ``"observation"`` (``flat_observation``)."""
        return flat_columns(self._keys)

    def _obs(self) -> dict[str, np.ndarray]:
        return _observation(self._keys, self.sim, self._flat, self._per_key)

    def reset(
        self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
    ):
        """Reset all sub-envs, or those in ``options["reset_mask"]`` (bool ``[num_envs]``).

        ``seed``: an int for every robot, or one int per robot; it also restarts the robots'
        noise streams (tick and episode counters), so the same seed replays the same episode.
        """
        super().reset(seed=None if seed is None or not isinstance(seed, int) else seed)
        mask = None
        if options is not None and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
                raise ValueError(
                    f"options['reset_mask']: expected a bool array of shape ({self.num_envs},), got {mask.dtype} {mask.shape}"
                )
        if seed is not None:
            seeds = torch.as_tensor(
                np.broadcast_to(
                    np.asarray(seed, dtype=np.int64) & 0x7FFFFFFF, (self.num_envs,)
                ).copy(),
                device=self._device,
            ).to(torch.int32)
            # a seed restarts the noise streams: same seed, same episode, whatever came before
            st = self.sim.state
            m = slice(None) if mask is None else torch.as_tensor(mask, device=self._device)
            st.seed[m] = seeds[m]
            st.tick[m] = 0
            st.episode[m] = 0
        self.sim.reset(
            None if mask is None else torch.as_tensor(mask, device=self._device), jitter=self.jitter
        )
        if mask is None:
            if self.stagger:
                stagger(self.sim.state, self.max_steps)
            self._prev_done[:] = False
        else:
            self._prev_done[mask] = False
        return self._obs(), {}

    def step(self, actions):
        a = wheel_speeds(actions, self.num_envs, self._device)
        prev = self._prev_done.copy()
        if prev.any():
            prev_t = torch.as_tensor(prev, device=self._device)
            self.sim.step(a, mask=~prev_t)
            self.sim.reset(prev_t, jitter=self.jitter)
        else:
            self.sim.step(a)
        reward, terminated = self.task.evaluate(self.sim.model, self.sim.state)
        truncated = (self.sim.state.step >= self.max_steps) & ~terminated
        reward = reward.cpu().numpy().astype(np.float64)
        terminated = terminated.cpu().numpy().copy()
        truncated = truncated.cpu().numpy().copy()
        reward[prev] = 0.0
        terminated[prev] = False
        truncated[prev] = False
        self._prev_done = terminated | truncated
        return self._obs(), reward, terminated, truncated, {}

    def close_extras(self, **kwargs):
        pass


class WheeledGymEnv(gym.Env):
    """One wheeled robot as a ``gymnasium.Env`` (same arguments as :class:`WheeledVectorEnv`)."""

    metadata = {"render_modes": []}

    def __init__(self, map: Map | str = "p1_complex", **kwargs):
        self.vec = WheeledVectorEnv(map, num_envs=1, **kwargs)
        self.observation_space = self.vec.single_observation_space
        self.action_space = self.vec.single_action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        obs, info = self.vec.reset(seed=seed)
        return {k: v[0].copy() for k, v in obs.items()}, info

    def step(self, action):
        vec = self.vec
        a = wheel_speeds(action, 1, vec._device)
        vec.sim.step(a)
        reward, terminated = vec.task.evaluate(vec.sim.model, vec.sim.state)
        truncated = (vec.sim.state.step >= vec.max_steps) & ~terminated
        obs = vec._obs()
        return (
            {k: v[0].copy() for k, v in obs.items()},
            float(reward[0]),
            bool(terminated[0]),
            bool(truncated[0]),
            {},
        )


register_envs()
