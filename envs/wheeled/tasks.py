"""Tasks: reward and termination computed from the simulator state (torch, no Warp).

A task is an object with ``bind(model)`` (called once by the env) and
``evaluate(model, state) -> (reward [N] float32, terminated [N] bool)``, called after every step.
Truncation (a step limit) is the env's business, not the task's. Two tasks ship:

* :class:`MazeEscapeTask` (P1): reward = distance driven this step (reverse counts negative),
  minus a penalty on contact, plus a bonus on escape; a contact is a failure (terminates) and
  so is escaping (a success).
* :class:`WallFollowTask` (P4): the distance to the wall on the right (minimum over the beams
  pointing into a sector) must stay inside a band; reward -1 outside it, 0 inside. Contacts
  optionally terminate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from fuzzyrl.config import check_choice, check_range

from .model import Model, State

__all__ = ["Task", "MazeEscapeTask", "WallFollowTask"]


class Task:
    """Base class (and protocol) of tasks."""

    name = "task"

    def bind(self, model: Model) -> None:
        """Look up what the task needs in the model (sensor indices...). Called once."""

    def evaluate(self, model: Model, state: State) -> tuple[torch.Tensor, torch.Tensor]:
        """``(reward [N] float32, terminated [N] bool)`` after a step."""
        raise NotImplementedError


@dataclass
class MazeEscapeTask(Task):
    """P1: escape the maze without touching a wall.

    ``reward = progress_weight * d - collision_penalty * bumper + escape_bonus * escaped``,
    with ``d`` the signed distance (m) driven in the step. Terminated on contact (P1 counts a
    collision as the end of a trial) or on escape.
    """

    progress_weight: float = 1.0
    """reward per metre driven (m^-1); reverse driving earns the negative"""
    collision_penalty: float = 1.0
    """subtracted on a contact"""
    escape_bonus: float = 10.0
    """added on the step the robot reaches the goal disc or an exit box"""
    terminate_on_collision: bool = True
    """end the episode at the first contact (P1); False lets the robot back off and go on"""

    name = "maze_escape"

    def __post_init__(self):
        check_range("collision_penalty", self.collision_penalty, 0.0)
        check_range("escape_bonus", self.escape_bonus, 0.0)

    def evaluate(self, model: Model, state: State):
        d = state.wheel.mean(dim=1) * model.dt  # executed wheel speeds: contact-cut travel
        progress = d if self.progress_weight == 1.0 else self.progress_weight * d  # 1 * d is d
        reward = progress - _weighted(state.bumper, self.collision_penalty) + _weighted(state.escaped, self.escape_bonus)
        hit = state.bumper if self.terminate_on_collision else torch.zeros_like(state.bumper)
        terminated = state.escaped | hit
        return reward, terminated


@dataclass
class WallFollowTask(Task):
    """P4: follow the wall on the right inside a distance band.

    The wall distance is the minimum reading over the range sensors (of ``group``) whose body
    angle lies in ``sector_deg`` (default: the laser beams from the robot's right, -90 degrees,
    to 60 degrees right of ahead). Reward is -1 when it is outside ``band`` (too close or too
    far), else 0, as in P4's negative reinforcement. P4 does not give the band: 0.35-0.75 m from
    the laser is *(choice)*.
    """

    band: tuple[float, float] = (0.35, 0.75)
    """allowed wall distance (m), measured from the sensor mounts"""
    sector_deg: tuple[float, float] = (-90.0, -60.0)
    """body angles (degrees) of the sensors that measure the wall"""
    group: str = "laser"
    """sensor group to read (``"laser"``; ``"ring"`` or ``"sonar"`` also work)"""
    side: str = "right"
    """``"right"`` (P4) or ``"left"`` (mirrors ``sector_deg``)"""
    outside_reward: float = -1.0
    """reward outside the band"""
    terminate_on_collision: bool = False
    """end the episode on contact (P4 backs up instead; off by default)"""

    name = "wall_follow"

    def __post_init__(self):
        check_choice("side", self.side, ("right", "left"))
        lo, hi = self.band
        check_range("band[0]", lo, 0.0)
        if not hi > lo:
            raise ValueError(f"band: expected (low, high) with high > low, got {self.band}")
        self._index: torch.Tensor | None = None

    def bind(self, model: Model) -> None:
        groups = model.layout.groups()
        if self.group not in groups:
            raise ValueError(
                f"WallFollowTask.group: {self.group!r} is not a sensor group of this layout ({', '.join(groups) or 'none'})"
            )
        lo, hi = sorted(self.sector_deg)
        if self.side == "left":
            lo, hi = -hi, -lo
        sl = groups[self.group]
        idx = [
            j
            for j in range(sl.start, sl.stop)
            if lo - 1e-6 <= math.degrees(model.layout.sensors[j].angle) <= hi + 1e-6
        ]
        if not idx:
            raise ValueError(
                f"WallFollowTask.sector_deg: no {self.group} sensor points into {self.sector_deg} degrees"
            )
        self._index = torch.tensor(idx, dtype=torch.long, device=model.device)

    def wall_distance(self, model: Model, state: State) -> torch.Tensor:
        """``[N]`` distance (m) to the followed wall."""
        if self._index is None:
            self.bind(model)
        return state.ranges.index_select(1, self._index).amin(dim=1)

    def evaluate(self, model: Model, state: State):
        d = self.wall_distance(model, state)
        outside = (d < self.band[0]) | (d > self.band[1])
        reward = _weighted(outside, self.outside_reward)
        terminated = state.bumper & self.terminate_on_collision
        return reward, terminated


def _weighted(flag: torch.Tensor, weight: float) -> torch.Tensor:
    """``weight * flag.float()`` ``[N]`` float32 in one kernel instead of two: ``weight`` where
    the flag is set, ``weight * 0`` (the same signed zero, or NaN for an infinite weight) where not."""
    return torch.where(flag, weight, weight * 0.0)
