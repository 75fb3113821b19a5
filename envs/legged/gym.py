"""Gymnasium adapters over the legged soccer simulator.

* :class:`SoccerVectorEnv` — a ``gymnasium.vector.VectorEnv`` of N robots stepped together
  (next-step autoreset, partial resets through ``options={"reset_mask": mask}``).
* :class:`SoccerGymEnv` — one robot as a plain ``gymnasium.Env`` (passes
  ``gymnasium.utils.env_checker.check_env``); slow per step, meant for tools that need it.

Registered ids: ``fuzzyrl/Soccer-v0`` (``gymnasium.make`` gives :class:`SoccerGymEnv`,
``gymnasium.make_vec`` gives :class:`SoccerVectorEnv`). Observations and actions are the
same as :class:`~fuzzyrl.envs.legged.env.SoccerEnv`'s, as NumPy arrays (an action outside
``[0, n)``, non-integer or wrongly shaped is refused: :func:`discrete_actions`): both adapters render
the table of :mod:`~fuzzyrl.envs.legged.spaces` (the ``monitor`` key is always included here).
``feature_state`` is a ``MultiDiscrete([16])`` of shape ``(1,)`` per robot (``(N, 1)`` batched),
as its ``[N, 1]`` TorchRL spec; ``flat_observation=True`` adds ``"observation"``, a float32 ``Box``
``[47]`` of every key in the table's order (:func:`~fuzzyrl.envs.legged.spaces.flat_columns`),
``"only"`` keeps that key alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..registration import register_envs
from .behaviours import P2_BEHAVIOURS, behaviour_ids
from .config import SoccerConfig
from .sim import SoccerSim
from .spaces import (
    FLAT_KEY,
    ObservationKey,
    flat_bounds,
    flat_columns,
    flat_mode,
    flatten,
    num_actions,
    observation_keys,
    observation_rst,
    observe,
)

__all__ = ["SoccerVectorEnv", "SoccerGymEnv", "soccer_observation_space", "discrete_actions"]


def soccer_observation_space(config: SoccerConfig, *, flat_observation: bool | str = False) -> spaces.Dict:
    """The single-robot observation space (the table of :mod:`~fuzzyrl.envs.legged.spaces`;
    with ``flat_observation`` also, or with ``"only"`` instead, the float32 ``"observation"`` ``Box``)."""
    flat, per_key = flat_mode(flat_observation)
    keys = observation_keys(config)
    out = {r.key: _space(r) for r in keys} if per_key else {}
    if flat:
        lo, hi = (b.numpy() for b in flat_bounds(keys))
        out[FLAT_KEY] = spaces.Box(lo, hi, shape=lo.shape, dtype=np.float32)
    return spaces.Dict(out)


def _space(row: ObservationKey) -> spaces.Space:
    dtype = torch.empty((), dtype=row.dtype).numpy().dtype
    if row.categories and row.shape == ():
        return spaces.Discrete(row.categories)
    if row.categories and row.dtype != torch.bool:
        return spaces.MultiDiscrete(np.full(row.shape, row.categories, dtype=dtype), dtype=dtype)
    if row.categories:
        return spaces.Box(0, row.categories - 1, shape=row.shape, dtype=dtype)
    lo, hi = row.bounds()
    return spaces.Box(lo.numpy().astype(dtype), hi.numpy().astype(dtype), shape=row.shape, dtype=dtype)


def discrete_actions(actions, num_envs: int, n: int) -> np.ndarray:
    """Check Gymnasium actions: integers in ``[0, n)``, shape ``(num_envs,)``; returns int64.

    A scalar is taken when ``num_envs == 1``. Wrong shapes (``(8,)`` for 4 envs), non-integer or
    non-finite values and out-of-range commands are refused with a ``ValueError`` naming them.
    """
    a = np.asarray(actions)
    if a.shape != (num_envs,) and not (num_envs == 1 and a.shape in ((), (1,))):
        raise ValueError(f"actions: expected shape ({num_envs},) (one command per robot), got {a.shape}")
    a = a.reshape(num_envs)
    if a.dtype.kind not in "iub":
        if a.dtype.kind != "f" or not np.isfinite(a).all() or (a != np.round(a)).any():
            raise ValueError(f"actions: expected integer commands in [0, {n}), got {a.dtype} values {a[:8].tolist()}")
    a = a.astype(np.int64)
    if ((a < 0) | (a >= n)).any():
        bad = a[(a < 0) | (a >= n)]
        raise ValueError(f"actions: commands must be in [0, {n}), got {bad[:8].tolist()}")
    return a


class _Core:
    """The simulator plus the observation/step logic shared by both adapters."""

    def __init__(self, config, num_fields, level, start, behaviours, device, seed, flat=False):
        config = config if config is not None else SoccerConfig()
        self.flat, self.per_key = flat_mode(flat)
        self.n_actions = num_actions(level, behaviours)
        self.sim = SoccerSim(config, num_fields=num_fields, device=device)
        if seed is not None:
            self.sim.set_seed(int(seed) % 2**31)
        self.level = level
        self.start = start
        self.behaviours = tuple(behaviours)
        self.beh_table = torch.tensor(behaviour_ids(self.behaviours), dtype=torch.int64, device=self.sim.device)
        self.keys = observation_keys(self.sim.config)

    def obs(self, steps: torch.Tensor) -> dict[str, np.ndarray]:
        out = observe(self.sim, steps.to(torch.int64).reshape(-1, 1), self.keys)
        if self.flat:
            f = flatten(out, self.keys)
            out = {FLAT_KEY: f} if not self.per_key else {**out, FLAT_KEY: f}
        return {k: v.cpu().numpy() for k, v in out.items()}

    def reseed(self, seed: int | None) -> None:
        if seed is not None:
            self.sim.set_seed(int(seed) % 2**31)

    def act(self, action) -> tuple[torch.Tensor, torch.Tensor]:
        a = torch.as_tensor(discrete_actions(action, self.sim.num_robots, self.n_actions), device=self.sim.device)
        if self.level == "primitive":
            self.sim.step(a)
            return self.sim.state.reward.clone(), torch.ones_like(a)
        self.sim.step_behaviour(self.beh_table[a])
        return self.sim.behaviour_reward.clone(), self.sim.behaviour_steps.to(torch.int64)

    def done(self) -> tuple[torch.Tensor, torch.Tensor]:
        return self.sim.terminated(), self.sim.truncated()


class SoccerVectorEnv(VectorEnv):
    """N soccer robots (``num_envs``) as one Gymnasium vector env, stepped by Warp kernels.

    Autoreset mode is **next step** (``metadata["autoreset_mode"]``): after a robot's episode
    ends (terminated: a goal on its field; truncated: ``config.max_steps`` primitive steps),
    its next ``step`` ignores the action, resets that field and returns the first observation
    with reward 0. ``reset(options={"reset_mask": mask})`` resets only the masked robots'
    fields. With ``robots_per_field > 1``, ``num_envs`` counts robots and must be a multiple.

    Observation (a ``Dict`` of arrays [N, ...]):

%(observation_table)s

    Args:
        num_envs: number of robots N.
        config, level, start, behaviours, device, seed, flat_observation: as for
            :class:`~fuzzyrl.envs.legged.env.SoccerEnv`.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        *,
        config: SoccerConfig | None = None,
        level: str = "primitive",
        start: str | Sequence[str] = "random",
        behaviours: Sequence[str] = P2_BEHAVIOURS,
        device: torch.device | str = "cpu",
        seed: int | None = None,
        flat_observation: bool | str = False,
    ):
        R = (config or SoccerConfig()).robots_per_field
        if num_envs % R:
            raise ValueError(f"num_envs: {num_envs} is not a multiple of robots_per_field={R}")
        self._core = _Core(config, num_envs // R, level, start, behaviours, device, seed, flat_observation)
        self.num_envs = num_envs
        self.single_observation_space = soccer_observation_space(self._core.sim.config, flat_observation=flat_observation)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.single_action_space = spaces.Discrete(self._core.n_actions)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._prev_done = np.zeros(num_envs, dtype=bool)
        self._core.sim.reset(start=self._core.start)

    @property
    def sim(self) -> SoccerSim:
        return self._core.sim

    def observation_columns(self) -> dict[str, slice]:
        """``{key: slice}``: each key's columns in ``"observation"`` (``flat_observation=True``)."""
        return flat_columns(self._core.keys)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset all robots (or ``options["reset_mask"]`` [N] bool); a seed restarts the noise."""
        super().reset(seed=seed)
        self._core.reseed(seed)
        mask = None if options is None else options.get("reset_mask")
        core = self._core
        if mask is None:
            core.sim.reset(start=core.start)
            self._prev_done[:] = False
        else:
            mask = np.asarray(mask, dtype=bool)
            core.sim.reset(torch.as_tensor(mask, device=core.sim.device), start=core.start)
            self._prev_done[mask] = False
        steps = torch.zeros(self.num_envs, dtype=torch.int64)
        return core.obs(steps), {}

    def step(self, actions):
        core = self._core
        reward, steps = core.act(actions)
        reward, steps = reward.cpu().numpy().astype(np.float32), steps.cpu()
        term, trunc = (x.cpu().numpy() for x in core.done())
        if self._prev_done.any():
            core.sim.reset(torch.as_tensor(self._prev_done, device=core.sim.device), start=core.start)
            reward[self._prev_done] = 0.0
            term = term & ~self._prev_done
            trunc = trunc & ~self._prev_done
            steps[torch.as_tensor(self._prev_done)] = 0
        obs = core.obs(steps)
        self._prev_done = term | trunc
        return obs, reward, term, trunc, {}


class SoccerGymEnv(gymnasium.Env):
    """One soccer robot as a ``gymnasium.Env`` (N = 1 under the hood).

    Observation and action spaces are the single-robot spaces of :class:`SoccerVectorEnv`.
    ``reset(seed=s)`` restarts the keyed noise, so equal seeds give equal episodes.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        *,
        config: SoccerConfig | None = None,
        level: str = "primitive",
        start: str = "random",
        behaviours: Sequence[str] = P2_BEHAVIOURS,
        seed: int | None = None,
        flat_observation: bool | str = False,
    ):
        if (config or SoccerConfig()).robots_per_field != 1:
            raise ValueError("SoccerGymEnv: robots_per_field must be 1 (use SoccerVectorEnv)")
        self._core = _Core(config, 1, level, start, behaviours, "cpu", seed, flat_observation)
        self.observation_space = soccer_observation_space(self._core.sim.config, flat_observation=flat_observation)
        self.action_space = spaces.Discrete(self._core.n_actions)

    @property
    def sim(self) -> SoccerSim:
        return self._core.sim

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._core.reseed(seed)
        self._core.sim.reset(start=self._core.start)
        return self._one(self._core.obs(torch.zeros(1, dtype=torch.int64))), {}

    def step(self, action):
        reward, steps = self._core.act(np.asarray([action]))
        term, trunc = self._core.done()
        return self._one(self._core.obs(steps)), float(reward[0]), bool(term[0]), bool(trunc[0]), {}

    @staticmethod
    def _one(obs: dict[str, np.ndarray]) -> dict[str, Any]:
        return {k: v[0] for k, v in obs.items()}


SoccerVectorEnv.__doc__ = SoccerVectorEnv.__doc__.replace("%(observation_table)s", "\n".join("    " + s for s in observation_rst().splitlines()))


register_envs()
