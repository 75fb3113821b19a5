"""TorchRL environment over the legged soccer simulator (P0, P2, P3).

>>> from fuzzyrl.envs import SoccerEnv
>>> env = SoccerEnv(num_envs=64, level="behaviour", start="play1")
>>> td = env.rollout(10, break_when_any_done=False)
>>> td["next", "feature_state"].shape, td["next", "steps"].shape  # steps: primitive steps taken
(torch.Size([64, 10, 1]), torch.Size([64, 10, 1]))
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ..fast_mdp import FastStepAndReset
from ..rollout_graph import GraphRollout
from .behaviours import P2_BEHAVIOURS, BehaviourConfig, behaviour_ids
from .config import SoccerConfig
from .plays import Start
from .sim import SoccerSim
from .spaces import (
    FLAT_KEY,
    LEVELS,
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

__all__ = ["SoccerEnv"]


def _fields(num_envs: int | None, num_fields: int | None, robots_per_field: int) -> int:
    """Fields for ``num_envs`` robots (or the deprecated ``num_fields``; default one field)."""
    if num_fields is not None:
        if num_envs is not None:
            raise ValueError("give num_envs (robots) or the deprecated num_fields, not both")
        warnings.warn("SoccerEnv(num_fields=F) is deprecated: pass num_envs=F * robots_per_field (robots)",
                      FutureWarning, stacklevel=3)
        return int(num_fields)
    if num_envs is None:
        return 1
    if int(num_envs) < 1 or int(num_envs) % robots_per_field:
        raise ValueError(f"num_envs: {num_envs} must be a positive multiple of robots_per_field={robots_per_field}")
    return int(num_envs) // robots_per_field


class SoccerEnv(GraphRollout, FastStepAndReset, EnvBase):
    """Batched legged-robot soccer (RoboCup legged league, Aibo-like quadrupeds) as a TorchRL env.

    **Description.** ``num_envs`` robots step together (batch size N), on ``num_envs /
    config.robots_per_field`` independent fields. A robot walks by discrete commands from a step table with Gaussian
    noise and a one-step delay, pushes and kicks a rolling ball, and perceives the world only
    through its head camera as a local map B(θ, d, s, CV) per object (P0 §2.2).

    **Levels and actions.**

    * ``level="primitive"`` (P0's FLC learning, P3): ``action`` [N] is a walking command index
      into :data:`~fuzzyrl.envs.legged.ids.COMMANDS` (18: P0's eight primitives, fast walk,
      kick, stand, stand up, arcs, orbits); one env step is one walking step. The head tracks
      the ball when it is known and scans otherwise.
    * ``level="behaviour"`` (P2's Q-learning over behaviours): ``action`` [N] indexes
      ``behaviours`` (default P2's FB, CB, AG, KB, DB). One env step runs that scripted behaviour
      until the field's feature state changes, a goal, the episode limit, or
      ``config.behaviour_max_steps`` primitive steps (a temporally extended action, P2 §2.2);
      ``steps`` says how many primitive steps it took, so step counts compare with P2.

    **Observation** (all [N, ...] with a trailing dimension; the table of
    :mod:`~fuzzyrl.envs.legged.spaces`, which also gives the bounds):

%(observation_table)s

    With ``flat_observation=True`` the env also writes ``"observation" [N, D]`` float32: the
    keys above in this order, flattened and cast (``feature_state``, ``fallen`` and ``steps``
    as float 0..15, 0/1 and counts), with a ``Bounded`` spec of the concatenated bounds; the
    per-key outputs stay, or go with ``flat_observation="only"`` (a rollout then stacks half
    the bytes). :meth:`observation_columns` gives each key's columns
    (``local_map`` 0:36, ``feature_state`` 36, ``head_pan`` 37, ``fallen`` 38, ``monitor``
    39:46, ``steps`` 46; without the monitor ``steps`` is 39 and D = 40).

    **Rewards** (P2's heterogeneous rewards, weights in ``config.rewards``): the task reward
    from the monitor when a goal falls (target goal ``goal``, own goal ``own_goal``) plus dense
    terms on the robot-ball distance (monitor) and the on-board ball bearing, as progress
    (weight x decrease) or absolute (-weight x value); summed over a behaviour's steps.

    **Starting state.** ``start`` names a start box from
    :data:`~fuzzyrl.envs.legged.plays.STARTS` (``"random"``, the default: robot and ball
    anywhere on the field; ``"p0"``, ``"play1"``..``"play5"``) or one name per robot;
    placements are drawn inside the box keyed on (seed, robot, episode), so robots of a batch
    start apart already (unlike the wheeled envs' start *poses*, nothing to jitter: ``jitter``
    only widens the boxes). No step-counter stagger here: the episode step also times the goal
    (``goal_steps``), which P2's step counts read.

    **Episode end.** ``terminated`` when a goal is scored on the robot's field; ``truncated``
    after ``config.max_steps`` primitive steps (P2: 2000).

    **Autoreset.** None inside the env: TorchRL's ``rollout``/collectors reset done entries
    through ``"_reset"`` masks (partial resets are supported; a field resets as a whole).

    Args:
        config: the world (default :class:`SoccerConfig`, P0's 3 m x 2 m field).
        num_envs: number of robots N (a multiple of ``config.robots_per_field``), as in
            :class:`~fuzzyrl.envs.legged.gym.SoccerVectorEnv` and ``WheeledEnv``.
        num_fields: deprecated: the number of fields F (``num_envs = F x robots_per_field``).
        level: ``"primitive"`` or ``"behaviour"``.
        start: start box name(s) used by resets.
        behaviours: behaviour names of the behaviour-level action set.
        monitor: include the overhead-monitor observation.
        flat_observation: ``True``: also write the flat float32 ``"observation" [N, D]`` (see
            above); ``"only"``: write it instead of the per-key outputs.
        jitter: widen start boxes by +- jitter metres (jittered plays).
        device: torch device; the simulator runs there.
        seed: noise/placement seed (default ``config.seed``).
        behaviour_config: thresholds of the scripted behaviours.
        cuda_graph: on CUDA, replay each step from a captured CUDA graph, and a rollout
            ``rollout_chunk`` steps at a time with the policy in the graph
            (:mod:`~fuzzyrl.envs.fast_mdp`, :mod:`~fuzzyrl.envs.rollout_graph`; off by default:
            the graph fixes the Python numbers of the step until ``env.release_graph()``).
    """

    metadata = {"autoreset_mode": "none (TorchRL _reset masks)"}

    # _reset_gives_all stays False: _reset gives steps = 0 to every robot, and a field of
    # several robots resets them all

    def __init__(
        self,
        config: SoccerConfig | None = None,
        *,
        num_envs: int | None = None,
        num_fields: int | None = None,
        level: str = "primitive",
        start: str | Start | Sequence[str | Start] = "random",
        behaviours: Sequence[str] = P2_BEHAVIOURS,
        monitor: bool = True,
        jitter: float = 0.0,
        device: torch.device | str = "cpu",
        seed: int | None = None,
        behaviour_config: BehaviourConfig | None = None,
        flat_observation: bool | str = False,
        cuda_graph: bool = False,
    ):
        if level not in LEVELS:
            raise ValueError(f"level: {level!r} is not one of {', '.join(LEVELS)}")
        config = config if config is not None else SoccerConfig()
        num_fields = _fields(num_envs, num_fields, config.robots_per_field)
        sim = SoccerSim(config, num_fields=num_fields, device=device, behaviour=behaviour_config)
        if seed is not None:  # the caller's config is left as it is
            sim.set_seed(int(seed) % 2**31)
            sim.reset()
        super().__init__(device=device, batch_size=torch.Size([sim.num_robots]))
        self.sim = sim
        self.cuda_graph = bool(cuda_graph)
        self.level = level
        self.start = start if isinstance(start, (str, Start)) else list(start)
        self.jitter = float(jitter)
        self.with_monitor = bool(monitor)
        self._flat, self._per_key = flat_mode(flat_observation)
        self.flat_observation = flat_observation
        self.behaviour_names = tuple(behaviours)
        self._beh_table = torch.tensor(behaviour_ids(self.behaviour_names), dtype=torch.int64, device=self.device)
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        N = self.sim.num_robots
        dev = self.device
        self._obs_keys = observation_keys(self.sim.config, monitor=self.with_monitor)
        specs = {r.key: _spec(r, N, dev) for r in self._obs_keys} if self._per_key else {}
        if self._flat:
            lo, hi = (b.to(dev).expand(N, -1).clone() for b in flat_bounds(self._obs_keys))
            specs[FLAT_KEY] = Bounded(lo, hi, shape=lo.shape, dtype=torch.float32, device=dev)
        self.observation_spec = Composite(specs, shape=(N,), device=dev)
        n_act = num_actions(self.level, self.behaviour_names)
        self.action_spec = Categorical(n_act, shape=(N,), dtype=torch.int64, device=dev)
        self.reward_spec = Unbounded(shape=(N, 1), dtype=torch.float32, device=dev)
        self.done_spec = Composite(
            done=Categorical(2, shape=(N, 1), dtype=torch.bool, device=dev),
            terminated=Categorical(2, shape=(N, 1), dtype=torch.bool, device=dev),
            truncated=Categorical(2, shape=(N, 1), dtype=torch.bool, device=dev),
            shape=(N,),
            device=dev,
        )

    # ------------------------------------------------------------------ core
    def _observation(self, steps: torch.Tensor) -> dict:
        sim = self.sim
        out = observe(sim, steps, self._obs_keys)
        if self._flat:
            flat = flatten(out, self._obs_keys)
            out = {FLAT_KEY: flat} if not self._per_key else {**out, FLAT_KEY: flat}
        terminated = sim.terminated().unsqueeze(-1)
        truncated = sim.truncated().unsqueeze(-1)
        out["terminated"] = terminated
        out["truncated"] = truncated
        out["done"] = terminated | truncated
        return out

    def observation_columns(self) -> dict[str, slice]:
        """``{key: slice}``: each observation key's columns in ``"observation" [N, D]``
        (``flat_observation=True``), in the table's order."""
        return flat_columns(self._obs_keys)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None:
            mask = tensordict.get("_reset", None)
            if mask is not None:
                mask = mask.reshape(-1)
        self.sim.reset(mask, start=self.start, jitter=self.jitter)
        steps = torch.zeros((self.sim.num_robots, 1), dtype=torch.int64, device=self.device)
        return TensorDict._new_unsafe(self._observation(steps), batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        sim = self.sim
        if self.level == "primitive":
            sim.step(action)
            reward = sim.state.reward.unsqueeze(-1).clone()
            steps = torch.ones((sim.num_robots, 1), dtype=torch.int64, device=self.device)
        else:
            sim.step_behaviour(self._beh_table[action])
            reward = sim.behaviour_reward.unsqueeze(-1).clone()
            steps = sim.behaviour_steps.to(torch.int64).unsqueeze(-1)
        out = self._observation(steps)
        out["reward"] = reward
        # fresh tensors of the right shapes and device: skip TensorDict's per-entry checks
        return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        if seed is not None:
            self.sim.set_seed(int(seed) % 2**31)


def _spec(row: ObservationKey, N: int, device) -> Categorical | Bounded | Unbounded:
    """The TorchRL spec of one observation row for N robots."""
    shape = (N, *row.shape)
    if row.categories:
        return Categorical(row.categories, shape=shape, dtype=row.dtype, device=device)
    if not row.hard:
        return Unbounded(shape=shape, dtype=row.dtype, device=device)
    lo, hi = row.bounds()
    lo, hi = (b.to(row.dtype).expand(shape).clone() for b in (lo, hi))
    return Bounded(lo, hi, shape=shape, dtype=row.dtype, device=device)


SoccerEnv.__doc__ = SoccerEnv.__doc__.replace("%(observation_table)s", "\n".join("    " + s for s in observation_rst().splitlines()))
