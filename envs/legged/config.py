"""Typed configuration of the legged soccer simulator (P0, P2, P3 worlds).

Every physical quantity is SI: metres, seconds, radians, m/s, m/s². One primitive step is one
walking step of an Aibo-like quadruped (``robot.step_time`` seconds). The dataclasses are plain
``@dataclass`` objects that :func:`fuzzyrl.config.load_config` can fill from YAML presets, and each
checks its ranges in ``__post_init__`` (a bad value raises :class:`fuzzyrl.config.ConfigError`
naming the key). :class:`SoccerConfig` nests one dataclass per part of the world: ``field``
(:class:`FieldConfig`), ``robot`` (:class:`RobotConfig`), ``ball``, ``perception``, ``features``
and ``rewards``.

Presets (:data:`PRESETS`; by name through :func:`preset`, e.g. ``preset("p2", seed=3)``):

* ``"p0"``, :func:`p0_config`: P0's world (Gu & Hu, fuzzy behaviour learning for Sony legged
  robots): the RoboCup legged-league field of the time, 3 m x 2 m, goals 0.6 m wide and 0.3 m
  high on both short ends, six landmarks around the edges; one robot per field.
* ``"p2"``, :func:`p2_config`: P2's world (Gu & Hu, teaching robots to plan through
  Q-learning): a 4 m x 3 m field with the same goals and landmarks; P2's episodes end after
  2000 steps (``max_steps``, the default of both presets).

Both presets use the same robot, the defaults of :class:`RobotConfig`: an Aibo-like quadruped
walking by the discrete commands of :data:`~.ids.COMMANDS` (P0's eight primitives, plus a fast
walk, a kick, stand, stand up, arcs and orbits), with Gaussian motion noise and a one-step
command delay (P0: the step dynamics were "identified by measuring each walking command",
noise is Gaussian, commands run one step late).

The papers give the field, goal and landmark layout, the eight primitive commands, Gaussian
noise, the one-step delay, exponential certainty decay and the feature events, but not the step
lengths, the camera model or the thresholds: values the papers do not give are marked
*(choice)* in the field docstrings. They are named so they can be retuned; the step table's
*rows* may be retuned but not reordered (row k is command ``COMMANDS[k]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from dataclasses import field as dc_field

from fuzzyrl.config import ConfigError, check_choice, check_range

from .ids import COMMANDS

__all__ = [
    "DEFAULT_STEP_TABLE",
    "FieldConfig",
    "RobotConfig",
    "BallConfig",
    "PerceptionConfig",
    "FeatureConfig",
    "RewardConfig",
    "SoccerConfig",
    "p0_config",
    "p2_config",
    "PRESETS",
    "preset",
]

_T15 = math.radians(15.0)
_T7 = math.radians(7.5)
_T5 = math.radians(5.0)
_STEPS: dict[str, tuple[float, float, float]] = {  # (choice): the papers give no step lengths
    "forward": (0.05, 0.0, 0.0),
    "backward": (-0.04, 0.0, 0.0),
    "left": (0.0, 0.03, 0.0),
    "right": (0.0, -0.03, 0.0),
    "turn_left": (0.0, 0.0, _T15),
    "turn_right": (0.0, 0.0, -_T15),
    "forward_left": (0.035, 0.025, 0.0),
    "forward_right": (0.035, -0.025, 0.0),
    "fast_forward": (0.08, 0.0, 0.0),
    "kick": (0.0, 0.0, 0.0),
    "stand": (0.0, 0.0, 0.0),
    "stand_up": (0.0, 0.0, 0.0),
    "arc_left": (0.04, 0.0, _T7),
    "arc_right": (0.04, 0.0, -_T7),
    "fast_arc_left": (0.07, 0.0, _T5),
    "fast_arc_right": (0.07, 0.0, -_T5),
    "orbit_left": (0.0, 0.03, -0.15),
    "orbit_right": (0.0, -0.03, 0.15),
}
assert set(_STEPS) == set(COMMANDS)
DEFAULT_STEP_TABLE: tuple[tuple[float, float, float], ...] = tuple(_STEPS[c] for c in COMMANDS)
"""(dx [m], dy [m], dtheta [rad]) per command in the robot frame at the start of the step, one
row per command in the order of :data:`~.ids.COMMANDS`."""


@dataclass
class FieldConfig:
    """Field geometry: x runs goal to goal, y across; the origin is the centre spot."""

    length: float = 3.0
    """field length between the goal lines [m] (P0: 3, P2: 4)"""
    width: float = 2.0
    """field width between the side walls [m] (P0: 2, P2: 3)"""
    goal_width: float = 0.6
    """goal mouth width between the post centres [m] (both papers: 0.6)"""
    goal_height: float = 0.3
    """goal height [m], used for its apparent size in the camera (both papers: 0.3)"""
    goal_depth: float = 0.2
    """depth of the walled goal box behind the goal line [m]"""
    post_radius: float = 0.02
    """radius of the goal posts the ball bounces off [m]"""
    landmark_radius: float = 0.05
    """radius of the six cylindrical landmarks [m]"""
    landmark_height: float = 0.2
    """visible height of the coloured part of a landmark [m]"""
    landmark_offset: float = 0.1
    """landmarks stand this far outside the walls [m] (corners and halfway line, P2 §4.1)"""

    def __post_init__(self):
        check_range("field.length", self.length, 0.5, 100.0)
        check_range("field.width", self.width, 0.5, 100.0)
        check_range("field.goal_width", self.goal_width, 0.05, self.width)
        check_range("field.goal_height", self.goal_height, 0.01, 10.0)
        check_range("field.goal_depth", self.goal_depth, 0.05, 10.0)
        check_range("field.post_radius", self.post_radius, 0.0, 0.5)
        check_range("field.landmark_radius", self.landmark_radius, 0.001, 1.0)
        check_range("field.landmark_height", self.landmark_height, 0.001, 10.0)
        check_range("field.landmark_offset", self.landmark_offset, 0.0, 10.0)


def _step_table() -> list[list[float]]:
    return [list(row) for row in DEFAULT_STEP_TABLE]


@dataclass
class RobotConfig:
    """An Aibo-like quadruped: a disc for collisions, discrete walking steps, kicks.

    One walking command (a row of ``step_table``, see :data:`~.ids.COMMANDS`) runs per primitive
    step, ``delay`` steps after it was given (P0: one), with Gaussian noise on each component
    (P0). P0 identified the step of each command on the real robot without giving the numbers:
    the step table, body size, noise levels and kick model are *(choice)*.
    """

    radius: float = 0.1
    """collision radius of the body [m] *(choice)*"""
    step_time: float = 0.25
    """duration of one walking step (one primitive step) [s] *(choice)*"""
    step_table: list[list[float]] = dc_field(default_factory=_step_table)
    """(dx [m], dy [m], dtheta [rad]) per command in the robot frame, one row per command of
    COMMANDS, in that order (default :data:`DEFAULT_STEP_TABLE`, *(choice)*)"""
    delay: int = 1
    """command delay in steps: the command given at step t runs at step t + delay (P0: 1)"""
    motion_noise_rel: list[float] = dc_field(default_factory=lambda: [0.1, 0.1, 0.1])
    """std of the Gaussian step noise per (dx, dy, dtheta), relative to |component| *(choice)*"""
    motion_noise_abs: list[float] = dc_field(default_factory=lambda: [0.003, 0.003, 0.01])
    """std of the Gaussian step noise added to every moving step [m, m, rad] *(choice)*"""
    fall_prob: float = 0.0
    """probability per step of falling over (0: falls off, P0's SU state optional)"""
    standup_steps: int = 4
    """stand_up commands needed to get up after a fall *(choice)*"""
    kick_speed: float = 1.6
    """ball speed given by a kick [m/s] *(choice)*"""
    kick_speed_noise: float = 0.1
    """relative std of the kick speed *(choice)*"""
    kick_dir_noise: float = 0.05
    """std of the kick direction [rad] *(choice)*"""
    kick_reach: float = 0.07
    """the ball is kickable up to this far beyond body contact [m] *(choice)*"""
    kick_half_angle: float = 0.45
    """the ball is kickable within this bearing of the heading [rad] *(choice)*"""
    push_gain: float = 1.2
    """a ball walked into leaves at push_gain x the robot's normal speed *(choice)*"""

    def __post_init__(self):
        check_range("robot.radius", self.radius, 0.01, 1.0)
        check_range("robot.step_time", self.step_time, 1e-3, 10.0)
        if len(self.step_table) != len(COMMANDS) or any(len(r) != 3 for r in self.step_table):
            raise ConfigError(
                f"robot.step_table: needs {len(COMMANDS)} rows of (dx, dy, dtheta), one per command "
                f"in COMMANDS, got {len(self.step_table)} rows"
            )
        for r, row in enumerate(self.step_table):
            for c, v in enumerate(row):
                check_range(f"robot.step_table[{r}][{c}]", v, -1.0, 1.0)
        check_range("robot.delay", self.delay, 0, 8)
        for name in ("motion_noise_rel", "motion_noise_abs"):
            vals = getattr(self, name)
            if len(vals) != 3:
                raise ConfigError(f"robot.{name}: needs 3 values (dx, dy, dtheta), got {len(vals)}")
            for c, v in enumerate(vals):
                check_range(f"robot.{name}[{c}]", v, 0.0, 1.0)
        check_range("robot.fall_prob", self.fall_prob, 0.0, 1.0)
        check_range("robot.standup_steps", self.standup_steps, 1, 1000)
        check_range("robot.kick_speed", self.kick_speed, 0.0, 20.0)
        check_range("robot.kick_speed_noise", self.kick_speed_noise, 0.0, 1.0)
        check_range("robot.kick_dir_noise", self.kick_dir_noise, 0.0, 1.0)
        check_range("robot.kick_reach", self.kick_reach, 0.0, 1.0)
        check_range("robot.kick_half_angle", self.kick_half_angle, 0.0, math.pi)
        check_range("robot.push_gain", self.push_gain, 0.0, 5.0)


@dataclass
class BallConfig:
    """Rolling ball with constant rolling-friction deceleration and bouncy walls."""

    radius: float = 0.04
    """ball radius [m] (the legged-league ball was about 8 cm across)"""
    friction: float = 0.6
    """rolling deceleration [m/s²]: a ball at v0 rolls v0²/(2·friction) metres"""
    restitution: float = 0.6
    """fraction of the normal speed kept when bouncing off walls and posts"""
    net_restitution: float = 0.1
    """the same for the goal box walls (the net absorbs the ball)"""
    robot_restitution: float = 0.3
    """the same for a ball rolling into a robot's body"""
    substeps: int = 2
    """ball integration substeps per primitive step (collisions are swept within each)"""

    def __post_init__(self):
        check_range("ball.radius", self.radius, 0.005, 0.5)
        check_range("ball.friction", self.friction, 0.0, 100.0)
        check_range("ball.restitution", self.restitution, 0.0, 1.0)
        check_range("ball.net_restitution", self.net_restitution, 0.0, 1.0)
        check_range("ball.robot_restitution", self.robot_restitution, 0.0, 1.0)
        check_range("ball.substeps", self.substeps, 1, 64)


@dataclass
class PerceptionConfig:
    """Head camera and local map B(θ, d, s, CV) (P0 §2.2)."""

    fov: float = math.radians(57.6)
    """horizontal camera field of view [rad] (Aibo ERS-210: 57.6°)"""
    image_width: int = 176
    """image width [px]; with fov it sets the focal length"""
    image_height: int = 144
    """image height [px]; blob sizes are clipped to the image area"""
    min_pixels: float = 8.0
    """an object smaller than this many pixels is not detected"""
    pan_limit: float = math.radians(80.0)
    """head pan range ±pan_limit [rad]"""
    pan_speed: float = 0.35
    """head pan change per step [rad]"""
    track_cv: float = 0.3
    """the head tracks an object whose certainty is at least this, else it scans"""
    cv_tau: float = 1.5
    """certainty time constant: unseen, CV decays as exp(-t / cv_tau) [s]"""
    forget_cv: float = 1e-3
    """a record whose CV decays below this is forgotten (CV = 0, zeros in the local map)"""
    bearing_noise: float = 0.03
    """std of the bearing measurement [rad]"""
    distance_noise: float = 0.05
    """relative std of the distance measurement"""
    size_noise: float = 0.05
    """relative std of the pixel-size measurement"""
    odometry: bool = True
    """move remembered (unseen) objects by the commanded step, as a local map does"""

    def __post_init__(self):
        check_range("perception.fov", self.fov, 0.01, math.pi, high_open=True)
        check_range("perception.image_width", self.image_width, 1, 100000)
        check_range("perception.image_height", self.image_height, 1, 100000)
        check_range("perception.min_pixels", self.min_pixels, 0.0, 1e9)
        check_range("perception.pan_limit", self.pan_limit, 0.0, math.pi)
        check_range("perception.pan_speed", self.pan_speed, 0.0, 2 * math.pi)
        check_range("perception.track_cv", self.track_cv, 0.0, 1.0)
        check_range("perception.cv_tau", self.cv_tau, 1e-3, 1e6)
        check_range("perception.forget_cv", self.forget_cv, 0.0, 1.0)
        check_range("perception.bearing_noise", self.bearing_noise, 0.0, 1.0)
        check_range("perception.distance_noise", self.distance_noise, 0.0, 1.0)
        check_range("perception.size_noise", self.size_noise, 0.0, 1.0)


@dataclass
class FeatureConfig:
    """Thresholds of P2's feature events p1..p4 (state s = 8·p1 + 4·p2 + 2·p3 + p4)."""

    found_cv: float = 0.5
    """p1 ball found: ball CV >= found_cv"""
    near_distance: float = 0.3
    """p2 ball near: found and ball distance <= near_distance [m] ..."""
    near_angle: float = 0.4
    """... and |ball bearing| <= near_angle [rad] (the head looks just ahead)"""
    goal_cv: float = 0.2
    """p3/p4 need the target goal known: goal CV >= goal_cv"""
    behind_distance: float = 1.0
    """p3 behind the ball: found, goal known, ball distance <= behind_distance [m] ..."""
    behind_angle: float = 0.6
    """... and |goal bearing - ball bearing| <= behind_angle [rad]"""
    aligned_distance: float = 0.45
    """p4 aligned: p3 and ball distance <= aligned_distance [m] ..."""
    aligned_angle: float = 0.2
    """... |goal bearing - ball bearing| <= aligned_angle [rad] ..."""
    aligned_ball_angle: float = 0.3
    """... and |ball bearing| <= aligned_ball_angle [rad]"""

    def __post_init__(self):
        for k in ("found_cv", "goal_cv"):
            check_range(f"features.{k}", getattr(self, k), 0.0, 1.0)
        for k in ("near_distance", "behind_distance", "aligned_distance"):
            check_range(f"features.{k}", getattr(self, k), 0.0, 100.0)
        for k in ("near_angle", "behind_angle", "aligned_angle", "aligned_ball_angle"):
            check_range(f"features.{k}", getattr(self, k), 0.0, math.pi)


@dataclass
class RewardConfig:
    """P2's heterogeneous rewards: a task reward from the monitor plus dense sub-task terms."""

    goal: float = 10.0
    """task reward when the robot's target goal is scored (overhead monitor)"""
    own_goal: float = -10.0
    """reward when the robot's own goal is scored"""
    distance: float = 1.0
    """weight of the robot-ball distance term (monitor, true positions) [1/m]"""
    angle: float = 0.1
    """weight of the robot-ball angle term (on-board ball bearing) [1/rad]"""
    dense: str = "progress"
    """'progress': weight x decrease of the term this step; 'absolute': -weight x term"""
    step: float = 0.0
    """reward added every step (negative: a time penalty)"""

    def __post_init__(self):
        for k in ("goal", "own_goal", "distance", "angle", "step"):
            check_range(f"rewards.{k}", getattr(self, k), -1e6, 1e6)
        check_choice("rewards.dense", self.dense, ("progress", "absolute"))


@dataclass
class SoccerConfig:
    """Everything that defines a soccer world; the batch size is given to the simulator."""

    field: FieldConfig = dc_field(default_factory=FieldConfig)
    """field geometry"""
    robot: RobotConfig = dc_field(default_factory=RobotConfig)
    """walking model, step table, noise, kicks"""
    ball: BallConfig = dc_field(default_factory=BallConfig)
    """ball physics"""
    perception: PerceptionConfig = dc_field(default_factory=PerceptionConfig)
    """camera, head and local map"""
    features: FeatureConfig = dc_field(default_factory=FeatureConfig)
    """thresholds of the P2 feature events"""
    rewards: RewardConfig = dc_field(default_factory=RewardConfig)
    """reward weights"""
    noise: bool = True
    """False: a noise-free world (motion, kicks, perception, falls); for tests and teaching"""
    seed: int = 0
    """noise seed; noise is keyed on (seed, robot index, step), so it is batch-size invariant"""
    robots_per_field: int = 1
    """robots sharing one field and ball (1: one field per robot)"""
    max_steps: int = 2000
    """episode limit in primitive steps (P2: 2000)"""
    behaviour_max_steps: int = 100
    """a behaviour-level step ends after this many primitive steps at the latest"""

    def __post_init__(self):
        check_range("seed", self.seed, 0, 2**31 - 1)
        check_range("robots_per_field", self.robots_per_field, 1, 64)
        check_range("max_steps", self.max_steps, 1, 2**30)
        check_range("behaviour_max_steps", self.behaviour_max_steps, 1, 2**30)


def p0_config(**overrides) -> SoccerConfig:
    """P0's world: a 3 m x 2 m field (Gu & Hu, fuzzy behaviour learning for Sony legged robots).

    P0 gives the field, the 0.6 m x 0.3 m goals and the six landmarks; the robot, ball and
    camera are the *(choice)* defaults. ``overrides`` replace top-level :class:`SoccerConfig`
    fields (``p0_config(noise=False, seed=3)``).
    """
    cfg = SoccerConfig(field=FieldConfig(length=3.0, width=2.0))
    return _apply(cfg, overrides)


def p2_config(**overrides) -> SoccerConfig:
    """P2's world: a 4 m x 3 m field (Gu & Hu, teaching robots to plan through Q-learning).

    P2 gives the field size and the 2000-step episode limit; everything else is as in
    :func:`p0_config`. ``overrides`` replace top-level :class:`SoccerConfig` fields.
    """
    cfg = SoccerConfig(field=FieldConfig(length=4.0, width=3.0))
    return _apply(cfg, overrides)


PRESETS = {"p0": p0_config, "p2": p2_config}
"""The world of each paper by name: ``p0`` (3 m x 2 m, attacker FSM, FLC learning) and ``p2``
(4 m x 3 m, Q-learning over behaviours); each value builds a fresh :class:`SoccerConfig`."""


def preset(name: str, **overrides) -> SoccerConfig:
    """The preset ``name`` of :data:`PRESETS` (``"p0"`` or ``"p2"``) with ``overrides``."""
    check_choice("preset", name, tuple(PRESETS))
    return PRESETS[name](**overrides)


def _apply(cfg: SoccerConfig, overrides: dict) -> SoccerConfig:
    for k, v in overrides.items():
        if not hasattr(cfg, k):
            raise ConfigError(f"{k}: not a SoccerConfig field")
        setattr(cfg, k, v)
    cfg.__post_init__()
    return cfg
