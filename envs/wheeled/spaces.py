"""Observation and action keys of the wheeled envs: one table that both adapters render.

:func:`observation_keys` lists what a robot with a given sensor layout observes, as
:class:`ObservationKey` rows (key, shape, dtype, bounds, unit, meaning, and the State field it
is read from); :func:`action_key` describes the wheel-speed action. The TorchRL adapter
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
``pose``     [3]     float32 [-1e6, 1e6] (envelope)       m, rad  x, y, heading (for plots and
                                                                  privileged baselines)
``odometry`` [1]     float32 [0, 1e9] (envelope)          m       path length this episode
action       [2]     float32 [-max, max] (robot's         m/s     left and right wheel speed;
                             ``max_wheel_speed``)                 negative drives backwards
============ ======= ======= ============================ ======= ==================================

Bounds are hard where the simulator guarantees them (ranges within each sensor's
``max_range``, bearing, visibility, wheel speeds; the beacon's 1e6 m too, far beyond any map) and
a nominal envelope for ``pose`` and ``odometry``, which have no limit of their own. Rendering,
as in the legged envs' table: TorchRL gets ``Categorical(2)`` for bool, ``Bounded`` for hard
bounds and ``Unbounded`` for an envelope; Gymnasium gets a ``Box`` with every bound (its
checker warns on infinite ones) and the same dtype.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .model import State
from .robot import RobotConfig, SensorLayout

__all__ = ["ObservationKey", "observation_keys", "action_key", "observe"]

_FAR = 1.0e6
"""Envelope of positions (m) and angles (rad) in ``pose`` (Gymnasium wants finite bounds)."""
_LONG = 1.0e9
"""Envelope of path lengths (m)."""


@dataclass(frozen=True)
class ObservationKey:
    """One row of the table: an observation (or the action) of one robot."""

    key: str
    """the observation's name (TensorDict key / Gymnasium ``Dict`` key)"""
    shape: tuple[int, ...]
    """shape per robot (the adapters prepend N)"""
    dtype: torch.dtype
    """``torch.float32`` or ``torch.bool`` (the Gymnasium adapter uses the same NumPy dtype)"""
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
    hard: bool = True
    """the bounds are guaranteed (False: a nominal envelope, see the module docstring)"""

    def __post_init__(self):
        n = math.prod(self.shape)
        if len(self.low) != n or len(self.high) != n:
            raise ValueError(
                f"{self.key}: expected {n} bounds, got {len(self.low)}/{len(self.high)}"
            )


def _names(names: list[str]) -> str:
    return ", ".join(names) if len(names) <= 8 else f"{names[0]} .. {names[-1]}"


def observation_keys(layout: SensorLayout) -> list[ObservationKey]:
    """The observation keys of a robot with ``layout``, in order: one per sensor group, then
    ``beacon`` (if the layout has it), ``bumper``, ``pose`` and ``odometry``."""
    keys = []
    for group, sl in layout.groups().items():
        sensors = layout.sensors[sl]
        keys.append(
            ObservationKey(
                key=group,
                shape=(len(sensors),),
                dtype=torch.float32,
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
            ObservationKey(
                key="beacon",
                shape=(3,),
                dtype=torch.float32,
                low=(-math.pi, 0.0, 0.0),
                high=(math.pi, 1.0e6, 1.0),
                unit="rad, m",
                meaning="bearing (CCW +), distance and visibility (0/1) of the goal beacon",
                field="beacon",
            )
        )
    keys += [
        ObservationKey(
            key="bumper",
            shape=(1,),
            dtype=torch.bool,
            low=(0.0,),
            high=(1.0,),
            unit="",
            meaning="the last step ended in a contact",
            field="bumper",
        ),
        ObservationKey(
            key="pose",
            shape=(3,),
            dtype=torch.float32,
            low=(-_FAR,) * 3,
            high=(_FAR,) * 3,
            unit="m, rad",
            meaning="x, y, heading in [-pi, pi)",
            field="pose",
            hard=False,
        ),
        ObservationKey(
            key="odometry",
            shape=(1,),
            dtype=torch.float32,
            low=(0.0,),
            high=(_LONG,),
            unit="m",
            meaning="path length this episode (forward or backward)",
            field="odometry",
            hard=False,
        ),
    ]
    return keys


def action_key(robot: RobotConfig) -> ObservationKey:
    """The action, as a row of the same kind: left and right wheel speed (m/s), within the
    robot's ``max_wheel_speed``."""
    v = float(robot.max_wheel_speed)
    return ObservationKey(
        key="action",
        shape=(2,),
        dtype=torch.float32,
        low=(-v, -v),
        high=(v, v),
        unit="m/s",
        meaning="left and right wheel speed; negative drives backwards",
    )


def observe(keys: list[ObservationKey], state: State) -> dict[str, torch.Tensor]:
    """``{key: [N, *shape] tensor}``: copies of the state's values for ``keys``."""
    out = {}
    for k in keys:
        value = getattr(state, k.field)
        if k.columns is not None:
            value = value[:, k.columns[0] : k.columns[1]]
        elif value.ndim == 1:
            value = value[:, None]
        out[k.key] = value.clone()
    return out
