"""The observation table of the legged soccer envs, rendered by both adapters.

Each row of :func:`observation_keys` gives one observation key: its per-robot shape, dtype,
bounds, unit and meaning, and how it is read from the simulator. The TorchRL adapter
(:class:`~.env.SoccerEnv`) makes its ``observation_spec`` from these rows, the Gymnasium
adapters (:class:`~.gym.SoccerVectorEnv`, :class:`~.gym.SoccerGymEnv`) their
``observation_space``, and both read the values with :func:`observe`; the observation tables in
their docstrings are rendered from the rows too (:func:`observation_rst`).

Every key is ``[N, k...]`` with at least one trailing dimension (``feature_state`` is ``[N,
1]``, like ``steps``, ``head_pan`` and ``fallen``). Dtypes: float32 but ``feature_state`` and
``steps`` (int64) and ``fallen`` (bool); the flat ``"observation"`` (``flat_observation=True``)
casts all of them to float32 (bool -> 0.0/1.0, ints exactly: all are below 2**24), concatenated
in the table's order (:func:`flat_columns`).

Bounds are hard where the simulator guarantees them (angles, certainty values, the head's pan
range, counts: ``steps`` at most ``config.behaviour_max_steps``) and an envelope elsewhere,
which values stay inside in practice, taken from the world (:func:`world_box`: the field, the
goal boxes and the landmarks, half extents ``X = length/2 + goal_depth`` and ``Y = width/2 +
landmark_offset``, diagonal ``diag``): monitor positions within +-X, +-Y (the walls keep
robots and ball inside); local-map distances up to :data:`REACH` x ``diag`` (a remembered object
drifts with the odometry error until it is forgotten; 512 fields x 1500 random steps reached
1.23 ``diag`` on P0's field and 1.16 on P2's); ball speeds up to :data:`SPEED` x
``robot.kick_speed`` (reached: 1.16 x). The blob size ``s`` goes up to the image area times ``1
+ 10 * perception.size_noise`` (its Gaussian noise is applied after the blob is clipped to the
image area, so a goal seen from up close reads above the image area). Gymnasium gets every bound
as a ``Box``; TorchRL renders a row with envelope bounds as ``Unbounded``, one with hard bounds
as ``Bounded``, and the categorical rows as ``Categorical``; the flat ``"observation"`` is
``Bounded`` by the concatenated bounds (categorical rows: 0 .. categories - 1).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

from ..flat import flat_columns, flat_mode, flatten
from .config import SoccerConfig
from .ids import COMMANDS, NUM_OBJECTS

__all__ = [
    "LEVELS", "REACH", "SPEED", "FLAT_KEY", "ObservationKey", "observation_keys", "observe", "num_actions",
    "observation_rst", "world_box", "flat_columns", "flat_bounds", "flatten", "flat_mode",
]

LEVELS: tuple[str, ...] = ("primitive", "behaviour")
"""Action levels: a walking command per step, or a scripted behaviour until the feature state
changes (P2's temporally extended actions)."""

REACH = 2.0
"""Envelope of local-map distances, in world diagonals (:func:`world_box`)."""
SPEED = 2.0
"""Envelope of ball speeds, in kick speeds (``robot.kick_speed``)."""
FLAT_KEY = "observation"
"""The key of the flat observation (``flat_observation=True``)."""


@dataclass(frozen=True)
class ObservationKey:
    """One observation key; the adapters prepend the batch dimension N to ``shape``."""

    key: str
    """the observation's name (TensorDict key / Gymnasium Dict key)"""
    shape: tuple[int, ...]
    """shape per robot"""
    dtype: torch.dtype
    """dtype of the values (the Gymnasium adapter uses the same NumPy dtype)"""
    low: tuple[float, ...] | float
    """lower bound, broadcast to ``shape`` (e.g. one value per last-dimension column)"""
    high: tuple[float, ...] | float
    """upper bound, broadcast to ``shape``"""
    unit: str
    """units of the values (per column where they differ)"""
    meaning: str
    """what the values are, one line"""
    categories: int = 0
    """> 0: the values are the integers (or bools) 0 .. categories - 1 (low/high unused)"""
    read: Callable[[object], torch.Tensor] | None = None
    """sim -> [N, *shape] tensor of ``dtype`` (fresh, not a live buffer); None: given by the
    adapter (``steps``)"""
    hard: bool = True
    """the bounds are guaranteed (False: an envelope, see the module docstring)"""
    optional: bool = False
    """the TorchRL adapter leaves it out with ``monitor=False``"""

    def bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(low, high) as float64 tensors of ``shape`` (categorical rows: 0 and categories - 1)."""
        if self.categories:
            lo, hi = 0.0, float(self.categories - 1)
        else:
            lo, hi = self.low, self.high
        lo = torch.as_tensor(lo, dtype=torch.float64).expand(self.shape)
        hi = torch.as_tensor(hi, dtype=torch.float64).expand(self.shape)
        return lo, hi


def world_box(config: SoccerConfig) -> tuple[float, float, float]:
    """``(X, Y, diag)`` [m]: half extents of the box holding the field, both goal boxes and the
    landmarks (``X = length/2 + goal_depth``, ``Y = width/2 + landmark_offset``), and its
    diagonal ``hypot(2X, 2Y)``."""
    f = config.field
    X = f.length / 2 + f.goal_depth
    Y = f.width / 2 + f.landmark_offset
    return X, Y, math.hypot(2 * X, 2 * Y)


def observation_keys(config: SoccerConfig, *, monitor: bool = True) -> tuple[ObservationKey, ...]:
    """The observation rows of a world (bounds depend on the head's pan range)."""
    per = config.perception
    pan = per.pan_limit
    s_max = per.image_width * per.image_height * (1.0 + 10.0 * per.size_noise)
    X, hw = config.field.length / 2 + config.field.goal_depth, config.field.width / 2
    d_max = REACH * world_box(config)[2]
    v = SPEED * config.robot.kick_speed
    rows = (
        ObservationKey(
            "local_map", (NUM_OBJECTS, 4), torch.float32,
            (-math.pi, 0.0, 0.0, 0.0), (math.pi, d_max, s_max, 1.0), "rad, m, px, 1",
            "B(θ, d, s, CV) for ball, target goal, own goal and six landmarks (zeros if never seen)",
            read=lambda sim: sim.state.lmap.clone(), hard=False,
        ),
        ObservationKey(
            "feature_state", (1,), torch.int64, 0, 15, "",
            "P2 feature state 8·p1 + 4·p2 + 2·p3 + p4 (0..15)",
            categories=16, read=lambda sim: sim.state.feature.to(torch.int64).unsqueeze(-1),
        ),
        ObservationKey(
            "head_pan", (1,), torch.float32, -pan, pan, "rad", "head pan, within ±perception.pan_limit",
            read=lambda sim: sim.state.pan.unsqueeze(-1).clone(),
        ),
        ObservationKey(
            "fallen", (1,), torch.bool, 0, 1, "", "the robot is down (falls are off by default)",
            categories=2, read=lambda sim: (sim.state.fallen > 0).unsqueeze(-1),
        ),
        ObservationKey(
            "monitor", (7,), torch.float32,
            (-X, -hw, -math.pi, -X, -hw, -v, -v), (X, hw, math.pi, X, hw, v, v),
            "m, m, rad, m, m, m/s, m/s",
            "overhead monitor, true robot x, y, θ and ball x, y, vx, vy (for rewards and teachers)",
            read=lambda sim: sim.state.monitor.clone(), hard=False, optional=True,
        ),
        ObservationKey(
            "steps", (1,), torch.int64, 0, max(1, config.behaviour_max_steps), "steps",
            "primitive steps the last action took (1 at the primitive level, 0 after a reset)",
        ),
    )
    return tuple(r for r in rows if monitor or not r.optional)


def observe(sim, steps: torch.Tensor, keys: Sequence[ObservationKey]) -> dict[str, torch.Tensor]:
    """The observation of every robot: {key: [N, *shape] tensor}; ``steps`` [N, 1] int64."""
    return {r.key: (steps if r.read is None else r.read(sim)) for r in keys}


def flat_bounds(keys: Sequence[ObservationKey]) -> tuple[torch.Tensor, torch.Tensor]:
    """``(low, high)`` float32 ``[D]``: the rows' bounds flattened and concatenated."""
    lo, hi = zip(*(r.bounds() for r in keys))
    return (torch.cat([b.reshape(-1) for b in x]).to(torch.float32) for x in (lo, hi))


def num_actions(level: str, behaviours: Sequence[str]) -> int:
    """Size of the discrete action set: the walking commands, or the behaviour-level set."""
    if level not in LEVELS:
        raise ValueError(f"level: {level!r} is not one of {', '.join(LEVELS)}")
    return len(COMMANDS) if level == "primitive" else len(behaviours)


def observation_rst() -> str:
    """The observation table as reStructuredText (for the adapters' docstrings)."""
    rows = [(f"``{r.key}``", str(["N", *r.shape]).replace("'", ""), str(r.dtype).removeprefix("torch."), r.unit or "-", r.meaning + (" (``SoccerEnv(monitor=False)`` leaves it out)" if r.optional else ""))
            for r in observation_keys(SoccerConfig())]
    rows.append(("``observation``", "[N, D]", "float32", "-", "only with ``flat_observation=True``: every key above in this "
                 "order, flattened and cast to float32 (D = 47; 40 with ``monitor=False``)"))
    head = ("key", "shape", "dtype", "unit", "meaning")
    widths = [max(len(x[k]) for x in [head, *rows]) for k in range(4)]
    rule = "  ".join("=" * w for w in widths) + "  " + "=" * 40
    lines = [rule, "  ".join(h.ljust(w) for h, w in zip(head[:4], widths)) + "  " + head[4], rule]
    lines += ["  ".join(c.ljust(w) for c, w in zip(x[:4], widths)) + "  " + x[4] for x in rows]
    return "\n".join([*lines, rule])
