"""Presets: the robot, sensor layout, control period and task of each paper's wheeled setup.

The wheeled simulator's vocabulary:

* a **robot** is a :class:`~fuzzyrl.envs.wheeled.robot.RobotConfig`: footprint, wheels, speed
  limit and motion noise;
* a **layout** is a :class:`~fuzzyrl.envs.wheeled.robot.SensorLayout`: the range sensors (in
  observation order, in groups) and the optional IR beacon;
* **dt** is the control period (s): one :func:`~fuzzyrl.envs.wheeled.sim.step`;
* a **task** (:mod:`~fuzzyrl.envs.wheeled.tasks`) turns the state into reward and termination;
* a **preset** names one of each, for one paper:

====== ============================ ========================================== ===== ==================
preset robot                        layout                                     dt    task
====== ============================ ========================================== ===== ==================
``p1`` ``p1_robot()``: 25 cm disc   ``p1_layout()``: 7 sonar cones, IR beacon  0.1 s ``MazeEscapeTask``
``p4`` ``p4_robot()``: Pioneer 3-DX ``p4_layout()``: 177-beam laser, 16 sonars 0.3 s ``WallFollowTask``
====== ============================ ========================================== ===== ==================

``WheeledSim(preset="p4")`` (and the env adapters) start from a preset; their ``robot=``,
``layout=`` and ``dt=`` (and the envs' ``task=``) arguments replace its parts. Built-in maps
are chosen separately (:func:`~fuzzyrl.envs.wheeled.maps.builtin_maps`). The YAML files in
``configs/`` are trainer configs (``fuzzyrl train``), not these presets; each trainer picks its
preset (``trainers/online_fcs.py``: ``p1``, ``trainers/ensemble_tbf.py``: ``p4``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from fuzzyrl.config import check_choice

from .robot import RobotConfig, SensorLayout, p1_layout, p1_robot, p4_layout, p4_robot
from .tasks import MazeEscapeTask, Task, WallFollowTask

__all__ = ["Preset", "PRESETS", "preset"]


@dataclass(frozen=True)
class Preset:
    """One paper's wheeled setup. ``robot``, ``layout`` and ``task`` are factories (called
    with no arguments they give the paper's values; each call gives a fresh object)."""

    name: str
    """``"p1"`` or ``"p4"``"""
    robot: Callable[[], RobotConfig]
    """the robot, e.g. :func:`~fuzzyrl.envs.wheeled.robot.p1_robot`"""
    layout: Callable[[], SensorLayout]
    """the sensors, e.g. :func:`~fuzzyrl.envs.wheeled.robot.p1_layout`"""
    dt: float
    """control period (s)"""
    task: Callable[[], Task]
    """the paper's task (reward and termination)"""
    summary: str
    """one line for listings and error messages"""


PRESETS: dict[str, Preset] = {
    "p1": Preset(
        name="p1",
        robot=p1_robot,
        layout=p1_layout,
        dt=0.1,
        task=MazeEscapeTask,
        summary="P1 maze escape: 25 cm disc robot, 7 sonar cones + IR beacon, dt 0.1 s",
    ),
    "p4": Preset(
        name="p4",
        robot=p4_robot,
        layout=p4_layout,
        dt=0.3,
        task=WallFollowTask,
        summary="P4 wall following: Pioneer 3-DX, 177-beam laser + 16 sonars, dt 0.3 s",
    ),
}
"""The presets by name (see the module docstring's table)."""


def preset(name: str) -> Preset:
    """The preset called ``name`` (``"p1"`` or ``"p4"``); a clear error for any other name."""
    check_choice("preset", name, tuple(PRESETS))
    return PRESETS[name]
