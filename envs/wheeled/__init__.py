"""Wheeled robots: a Warp fleet simulator with range sensors and mazes.

Core (torch + Warp only): maps (:mod:`.maps`, :mod:`.builtin`), robot and sensor layouts
(:mod:`.robot`), presets "p1" / "p4" naming a robot, layout, control period and task
(:mod:`.presets`), Model/State/Control (:mod:`.model`), kernels (:mod:`.kernels`, with
:mod:`.kernels_geometry` and :mod:`.kernels_tables`), the simulator functions and
:class:`WheeledSim` (:mod:`.sim`), tasks (:mod:`.tasks`), the observation table both adapters
render (:mod:`.spaces`), pictures (:mod:`.render`).
Adapters, imported on first use: :class:`WheeledEnv` (TorchRL, :mod:`.env`),
:class:`WheeledVectorEnv` and :class:`WheeledGymEnv` (Gymnasium, :mod:`.gym`).
"""

from __future__ import annotations

import importlib

from .maps import Map, MapError, builtin_maps, get_map, load_map, parse_map, random_maze, save_map
from .model import Control, Model, State, make_state
from .presets import PRESETS, Preset, preset
from .render import render_gif, render_png
from .robot import (
    BeaconSensor,
    RangeSensor,
    RobotConfig,
    SensorLayout,
    laser_scanner,
    p1_layout,
    p1_robot,
    p4_layout,
    p4_robot,
    pioneer_sonar_ring,
    sonar,
)
from .sim import WheeledSim, capture_steps, get_pose, mark, reset, sense, set_pose, step
from .tasks import MazeEscapeTask, Task, WallFollowTask

__all__ = [
    "Map",
    "MapError",
    "builtin_maps",
    "get_map",
    "load_map",
    "parse_map",
    "random_maze",
    "save_map",
    "PRESETS",
    "Preset",
    "preset",
    "Control",
    "Model",
    "State",
    "make_state",
    "render_gif",
    "render_png",
    "BeaconSensor",
    "RangeSensor",
    "RobotConfig",
    "SensorLayout",
    "laser_scanner",
    "p1_robot",
    "p1_layout",
    "p4_layout",
    "p4_robot",
    "pioneer_sonar_ring",
    "sonar",
    "WheeledSim",
    "capture_steps",
    "get_pose",
    "mark",
    "reset",
    "sense",
    "set_pose",
    "step",
    "MazeEscapeTask",
    "Task",
    "WallFollowTask",
    "WheeledEnv",
    "WheeledVectorEnv",
    "WheeledGymEnv",
]

_LAZY = {
    "WheeledEnv": "fuzzyrl.envs.wheeled.env",
    "WheeledVectorEnv": "fuzzyrl.envs.wheeled.gym",
    "WheeledGymEnv": "fuzzyrl.envs.wheeled.gym",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
