"""Observation and action keys of the wheeled envs: one table that both adapters render.

:func:`observation_keys` lists what a robot with a given sensor layout observes, as
:class:`ObservationKey` rows (key, shape, dtype, bounds, unit, meaning, and the State field it
is read from); :func:`action_key` describes the wheel-speed action. The TorchRL adapter
(:class:`~fuzzyrl.envs.wheeled.env.WheeledEnv`) renders each row as a spec, the Gymnasium
adapters (:mod:`~fuzzyrl.envs.wheeled.gym`) as a space, and both read the values with
:func:`observe`, so the two cannot drift. Shapes are per robot; the adapters add the batch
dimension N (TorchRL ``[N, ...]`` specs; Gymnasium single spaces, batched by ``batch_space``).

=============== ===== ======= ============================= ====== ====================================
key             shape dtype   bounds                        unit   meaning
=============== ===== ======= ============================= ====== ====================================
``sonar``       [7]   float32 [0, 3]                        m      P1 sonars LFS, MFS, RFS, LSF, LSB,
                                                                   RSF, RSB (one key per sensor group
                                                                   of the layout, in order)
``laser``       [177] float32 [0, 8]                        m      P4 laser, scanner 0..176 degrees (0
                                                                   = robot's right)
``ring``        [16]  float32 [0, 5]                        m      P4 sonar ring, front array first
``beacon``      [3]   float32 [-pi, pi], [0, diag], [0, 1]  rad, m bearing (CCW +), distance and
                              (envelope: diag)                     visibility of the goal (layouts with
                                                                   the IR beacon)
``bumper``      [1]   bool    {False, True}                        the last step ended in a contact
                                                                   (0.0 / 1.0 in ``observation``)
``pose``        [3]   float32 [xmin, xmax], [ymin, ymax],   m, rad x, y, heading (for plots and
                              [-pi, pi] (envelope: x, y)           privileged baselines)
``odometry``    [1]   float32 [0, max_steps v_top dt]       m      path length this episode
``observation`` [D]   float32 the rows' bounds, in order           only with ``flat_observation=True``:
                                                                   every key above in this order,
                                                                   flattened and cast to float32
                                                                   (:func:`flat_columns`)
action          [2]   float32 [-max, max] (robot's          m/s    left and right wheel speed; negative
                              ``max_wheel_speed``)                 drives backwards
=============== ===== ======= ============================= ====== ====================================

Bounds are hard where the simulator guarantees them: ranges within each sensor's
``max_range``; bearing and heading in [-pi, pi] (wrapped); visibility 0 or 1; wheel speeds;
and ``odometry``, whose bound is the farthest a robot can drive in an episode of ``max_steps``
steps: ``max_steps * v_top * dt`` with ``v_top`` the wheel limit plus the largest wheel noise
the simulator can draw (its normal table stops at about 3.6 sigma), see :func:`episode_bounds`.
Positions have no limit of their own (an open map, or a robot stepped on after its episode
ended, can drive anywhere), so ``pose`` x, y and the beacon distance get an *envelope*: the
bounding box of the env's maps (walls, starts, goal, exits; :meth:`Map.bounds`) padded by
:data:`POSE_MARGIN`, and that box's diagonal ``diag`` (the goal lies inside the box). A robot
inside closed walls never leaves the envelope, and where a built-in P1 maze is open its exits end
the episode (escape) first. Without an env (``observation_keys(layout)`` alone) the envelope is the map
format's own limit, +-:data:`~fuzzyrl.envs.wheeled.maps.MAX_COORD` m.

Rendering, as in the legged envs' table: TorchRL gets ``Categorical(2)`` for bool, ``Bounded``
for a row whose bounds are all hard and ``Unbounded`` for one with an envelope (``beacon``,
``pose``); Gymnasium gets a ``Box`` with every bound (finite: its checker warns on infinite
ones) and the same dtype. The flat ``"observation"`` (float32, the only key whose dtype is not the
row's) is ``Bounded`` by the concatenated bounds in TorchRL and a ``Box`` in Gymnasium; its
envelope columns are nominal there, as in the per-key spaces. Every dtype concatenates with a cast
to float32 (bool ``bumper`` -> 0/1; no integer keys here).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from ..flat import flat_columns, flat_mode, flatten
from .maps import MAX_COORD
from .model import State
from .robot import RobotConfig, SensorLayout

__all__ = [
    "ObservationKey",
    "observation_keys",
    "action_key",
    "observe",
    "episode_bounds",
    "flat_columns",
    "flat_bounds",
    "flatten",
    "flat_mode",
    "FLAT_KEY",
    "POSE_MARGIN",
]

FLAT_KEY = "observation"
"""The key of the flat observation (``flat_observation=True``)."""
POSE_MARGIN = 1.0
"""Padding (m) of the maps' bounding box in the position envelope: start jitter, a step past an
exit, a wheel's noise (see the module docstring)."""
_WORLD = (-MAX_COORD, -MAX_COORD, MAX_COORD, MAX_COORD)
"""Position envelope without an env: the map format's coordinate limit (m)."""
_LONG = 1.0e9
"""Path-length envelope (m) without an episode length."""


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


def episode_bounds(model, max_steps: int) -> tuple[tuple[float, float, float, float], float]:
    """``(box, path)`` of a :class:`~fuzzyrl.envs.wheeled.model.Model` run for episodes of
    ``max_steps`` steps: the position envelope ``box = (xmin, ymin, xmax, ymax)`` (m), the
    bounding box of every map of the model padded by :data:`POSE_MARGIN`, and ``path`` (m), the
    most a robot can drive in one episode, ``max_steps * v_top * dt``, where ``v_top`` is the
    wheel limit plus the largest wheel noise the simulator can draw (``wheel_noise_abs +
    wheel_noise_rel * max_wheel_speed`` times the end of its normal table; no noise with
    ``noise=False``). The centre moves at the mean of the two wheels, at most ``v_top``."""
    boxes = [m.bounds(POSE_MARGIN) for m in model.maps]
    box = (
        min(b[0] for b in boxes),
        min(b[1] for b in boxes),
        max(b[2] for b in boxes),
        max(b[3] for b in boxes),
    )
    r = model.robot
    v = float(r.max_wheel_speed)
    if model.noise:
        z = float(model.normal_table.abs().max())
        v += (float(r.wheel_noise_abs) + float(r.wheel_noise_rel) * v) * z
    # the state sums the steps in float32: a sum of n terms rounds up by at most n * 2**-24
    path = float(max_steps) * v * float(model.dt) * (1.0 + (max_steps + 1) * 2.0**-23)
    return box, path


def observation_keys(
    layout: SensorLayout,
    *,
    box: Sequence[float] | None = None,
    path: float | None = None,
) -> list[ObservationKey]:
    """The observation keys of a robot with ``layout``, in order: one per sensor group, then
    ``beacon`` (if the layout has it), ``bumper``, ``pose`` and ``odometry``.

    ``box`` ``(xmin, ymin, xmax, ymax)`` (m) and ``path`` (m) are the position envelope and the
    path-length bound of :func:`episode_bounds` (the env's maps and episode length); without them
    the envelope is the map format's limit (+-``MAX_COORD`` m) and the path an envelope of 1e9 m.
    """
    x0, y0, x1, y1 = (float(v) for v in (box if box is not None else _WORLD))
    if not (x0 < x1 and y0 < y1 and all(math.isfinite(v) for v in (x0, y0, x1, y1))):
        raise ValueError(f"box: expected finite (xmin, ymin, xmax, ymax) with min < max, got {box!r}")
    if path is not None and not (math.isfinite(path) and path > 0):
        raise ValueError(f"path: expected a finite path length > 0 (m), got {path!r}")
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
                high=(math.pi, math.hypot(x1 - x0, y1 - y0), 1.0),
                unit="rad, m",
                meaning="bearing (CCW +), distance and visibility (0/1) of the goal beacon",
                field="beacon",
                hard=False,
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
            low=(x0, y0, -math.pi),
            high=(x1, y1, math.pi),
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
            high=(float(path) if path is not None else _LONG,),
            unit="m",
            meaning="path length this episode (forward or backward)",
            field="odometry",
            hard=path is not None,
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


def observe(keys: list[ObservationKey], state: State, copy: bool = True) -> dict[str, torch.Tensor]:
    """``{key: [N, *shape] tensor}``: copies of the state's values for ``keys`` (views of them
    with ``copy=False``, valid until the state changes)."""
    out = {}
    for k in keys:
        value = getattr(state, k.field)
        if k.columns is not None:
            value = value[:, k.columns[0] : k.columns[1]]
        elif value.ndim == 1:
            value = value[:, None]
        out[k.key] = value.clone() if copy else value
    return out


# ---- the flat observation (flat_mode, flat_columns, flatten: fuzzyrl.envs.flat) ------------
def flat_bounds(keys: Sequence[ObservationKey]) -> tuple[torch.Tensor, torch.Tensor]:
    """``(low, high)`` float32 ``[D]``: the rows' bounds concatenated in :func:`flat_columns`
    order (bool rows [0, 1])."""
    low = torch.tensor([v for k in keys for v in k.low], dtype=torch.float32)
    high = torch.tensor([v for k in keys for v in k.high], dtype=torch.float32)
    return low, high
