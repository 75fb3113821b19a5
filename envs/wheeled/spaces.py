"""Observation and action keys of the wheeled envs: one table that both adapters render.

:func:`observation_keys` lists what a robot with a given sensor layout observes, as :class:`Key`
rows (name, shape, dtype, bounds, unit, meaning, and the State field it is read from);
:func:`action_key` describes the wheel-speed action. The TorchRL adapter
(:class:`~fuzzyrl.envs.wheeled.env.WheeledEnv`) renders each row as a spec, the Gymnasium
adapters (:mod:`~fuzzyrl.envs.wheeled.gym`) as a space, and both read the values with
:func:`observe`, so the two cannot drift. Shapes are per robot; the adapters add the batch
dimension N (TorchRL ``[N, ...]`` specs; Gymnasium single spaces, batched by ``batch_space``).

============ ======= ======= ============================ ======= ==================================
key          shape   dtype   bounds                       unit    meaning
============ ======= ======= ============================ ======= ==================================
``sonar``    [7]     float32 [0, 3]                       m       P1 sonars LFS, MFS, RFS, LSF, LSB,
                                                                  RSF, RSB (one key per sensor
                                                                  group of the layout, in order)
``laser``    [177]   float32 [0, 8]                       m       P4 laser, scanner 0..176 degrees
                                                                  (0 = robot's right)
``ring``     [16]    float32 [0, 5]                       m       P4 sonar ring, front array first
``beacon``   [3]     float32 [-pi, pi], [0, 1e6], [0, 1]  rad, m  bearing (CCW +), distance and
                                                                  visibility of the goal (layouts
                                                                  with the IR beacon)
``bumper``   [1]     bool    {False, True}                        the last step ended in a contact
``pose``     [3]     float32 [-1e6, 1e6]                  m, rad  x, y, heading (for plots and
                                                                  privileged baselines)
``odometry`` [1]     float32 [0, 1e9]                     m       path length this episode
action       [2]     float32 [-max, max] (robot's         m/s     left and right wheel speed;
                             ``max_wheel_speed``)                 negative drives backwards
============ ======= ======= ============================ ======= ==================================

Range bounds are each sensor's ``max_range``; the bounds of distances, positions and path
lengths are nominal (finite, since Gymnasium's checker warns on infinite boxes; no built-in map
comes near them). Rendering: TorchRL gets ``Categorical(2)`` for bool, ``Bounded`` where every
bound is finite and ``Unbounded`` otherwise; Gymnasium gets a ``Box`` with the same shape,
dtype and bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .model import State
from .robot import RobotConfig, SensorLayout

__all__ = ["Key", "observation_keys", "action_key", "observe"]

_FAR = 1.0e6
"""Nominal bound of positions (m): finite because Gymnasium's checker warns on infinite boxes."""
_LONG = 1.0e9
"""Nominal bound of path lengths (m)."""


@dataclass(frozen=True)
class Key:
    """One row of the table: an observation (or the action) of one robot."""

    name: str
    """key in the TensorDict / Gymnasium ``Dict``"""
    shape: tuple[int, ...]
    """shape per robot (the adapters prepend N)"""
    dtype: str
    """``"float32"`` or ``"bool"`` (``torch`` and ``numpy`` spell both the same)"""
    low: tuple[float, ...]
    """lower bound of each element (``-inf``: none)"""
    high: tuple[float, ...]
    """upper bound of each element (``inf``: none)"""
    unit: str
    """SI unit(s) of the elements ("" for flags)"""
    meaning: str
    """what the elements are"""
    field: str = ""
    """the :class:`~fuzzyrl.envs.wheeled.model.State` attribute it is read from ("" for the action)"""
    columns: tuple[int, int] | None = None
    """``(start, stop)`` columns of that attribute (sensor groups of ``ranges``), or None"""

    def __post_init__(self):
        n = math.prod(self.shape)
        if len(self.low) != n or len(self.high) != n:
            raise ValueError(
                f"{self.name}: expected {n} bounds, got {len(self.low)}/{len(self.high)}"
            )

    @property
    def bounded(self) -> bool:
        """Whether every bound is finite."""
        return all(math.isfinite(v) for v in self.low + self.high)


def _names(names: list[str]) -> str:
    return ", ".join(names) if len(names) <= 8 else f"{names[0]} .. {names[-1]}"


def observation_keys(layout: SensorLayout) -> list[Key]:
    """The observation keys of a robot with ``layout``, in order: one per sensor group, then
    ``beacon`` (if the layout has it), ``bumper``, ``pose`` and ``odometry``."""
    keys = []
    for group, sl in layout.groups().items():
        sensors = layout.sensors[sl]
        keys.append(
            Key(
                name=group,
                shape=(len(sensors),),
                dtype="float32",
                low=(0.0,) * len(sensors),
                high=tuple(float(s.max_range) for s in sensors),
                unit="m",
                meaning=f"range readings of {_names([s.name for s in sensors])}",
                field="ranges",
                columns=(sl.start, sl.stop),
            )
        )
    if layout.beacon is not None:
        keys.append(
            Key(
                name="beacon",
                shape=(3,),
                dtype="float32",
                low=(-math.pi, 0.0, 0.0),
                high=(math.pi, 1.0e6, 1.0),
                unit="rad, m",
                meaning="bearing (CCW +), distance and visibility (0/1) of the goal beacon",
                field="beacon",
            )
        )
    keys += [
        Key(
            name="bumper",
            shape=(1,),
            dtype="bool",
            low=(0.0,),
            high=(1.0,),
            unit="",
            meaning="the last step ended in a contact",
            field="bumper",
        ),
        Key(
            name="pose",
            shape=(3,),
            dtype="float32",
            low=(-_FAR,) * 3,
            high=(_FAR,) * 3,
            unit="m, rad",
            meaning="x, y, heading in [-pi, pi)",
            field="pose",
        ),
        Key(
            name="odometry",
            shape=(1,),
            dtype="float32",
            low=(0.0,),
            high=(_LONG,),
            unit="m",
            meaning="path length this episode (forward or backward)",
            field="odometry",
        ),
    ]
    return keys


def action_key(robot: RobotConfig) -> Key:
    """The action: left and right wheel speed (m/s), within the robot's ``max_wheel_speed``."""
    v = float(robot.max_wheel_speed)
    return Key(
        name="action",
        shape=(2,),
        dtype="float32",
        low=(-v, -v),
        high=(v, v),
        unit="m/s",
        meaning="left and right wheel speed; negative drives backwards",
    )


def observe(keys: list[Key], state: State) -> dict[str, torch.Tensor]:
    """``{key: [N, *shape] tensor}``: copies of the state's values for ``keys``."""
    out = {}
    for k in keys:
        value = getattr(state, k.field)
        if k.columns is not None:
            value = value[:, k.columns[0] : k.columns[1]]
        elif value.ndim == 1:
            value = value[:, None]
        out[k.name] = value.clone()
    return out
