"""Legged-robot soccer (P0, P2, P3): Aibo-like quadrupeds on RoboCup legged-league fields.

Cheap to import: the Warp-backed pieces load on first use.

* :class:`SoccerSim` — the batched simulator (fields, ball, walking commands, local map).
* :class:`SoccerEnv` — TorchRL ``EnvBase`` (primitive or behaviour level).
* :class:`SoccerVectorEnv`, :class:`SoccerGymEnv` — Gymnasium adapters.
* :class:`AttackerFSM` — P0's attacker finite-state machine over the scripted behaviours.
* configs: :class:`SoccerConfig` and its parts, presets :func:`p0_config`, :func:`p2_config`
  (by name: :data:`PRESETS`, :func:`preset`).
* ids (:mod:`.ids`): :data:`COMMANDS`, :data:`HEAD_MODES`, :data:`BEHAVIOURS`, :data:`FSM_STATES`,
  :data:`FSM_PREDICATES`, :data:`OBJECTS`, each a tuple of names, and the IntEnums built from them
  (:class:`Command`, :class:`HeadMode`, :class:`Behaviour`, :class:`Predicate`).
* :func:`observation_keys` (:mod:`.spaces`): the observation table both adapters render.
* :func:`save_trajectory_png` — field plot with robot and ball trajectories.
"""

from __future__ import annotations

import importlib

_LAZY = {
    "SoccerSim": ".sim",
    "SoccerModel": ".model",
    "SoccerState": ".model",
    "SoccerControl": ".model",
    "SoccerEnv": ".env",
    "SoccerVectorEnv": ".gym",
    "SoccerGymEnv": ".gym",
    "AttackerFSM": ".behaviours",
    "BehaviourConfig": ".behaviours",
    "FSMConfig": ".behaviours",
    "P0_BEHAVIOURS": ".behaviours",
    "P2_BEHAVIOURS": ".behaviours",
    "COMMANDS": ".ids",
    "Command": ".ids",
    "HEAD_MODES": ".ids",
    "HeadMode": ".ids",
    "BEHAVIOURS": ".ids",
    "Behaviour": ".ids",
    "FSM_STATES": ".ids",
    "FSM_PREDICATES": ".ids",
    "Predicate": ".ids",
    "OBJECTS": ".ids",
    "ObservationKey": ".spaces",
    "observation_keys": ".spaces",
    "SoccerConfig": ".config",
    "FieldConfig": ".config",
    "RobotConfig": ".config",
    "BallConfig": ".config",
    "PerceptionConfig": ".config",
    "FeatureConfig": ".config",
    "RewardConfig": ".config",
    "p0_config": ".config",
    "p2_config": ".config",
    "PRESETS": ".config",
    "preset": ".config",
    "STARTS": ".plays",
    "PLAYS": ".plays",
    "Start": ".plays",
    "save_trajectory_png": ".render",
    "plot_field": ".render",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
