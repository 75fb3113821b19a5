"""fuzzyrl.envs: the simulators (Warp) and their TorchRL / Gymnasium adapters.

Nothing heavy is imported here: ``from fuzzyrl.envs import WheeledEnv`` loads the wheeled
simulator (Warp, TorchRL) on first access, through the lazy table below. The Gymnasium ids
``fuzzyrl/Wheeled-v0`` and ``fuzzyrl/Soccer-v0`` are registered by importing this package, before
or after ``gymnasium`` (see :mod:`fuzzyrl.envs.registration`).
"""

import importlib

from .registration import register_envs, register_on_gymnasium_import

register_on_gymnasium_import()

_LAZY = {
    "WheeledEnv": "fuzzyrl.envs.wheeled.env",
    "WheeledVectorEnv": "fuzzyrl.envs.wheeled.gym",
    "WheeledGymEnv": "fuzzyrl.envs.wheeled.gym",
    "WheeledSim": "fuzzyrl.envs.wheeled.sim",
    "SoccerEnv": "fuzzyrl.envs.legged.env",
    "SoccerVectorEnv": "fuzzyrl.envs.legged.gym",
    "SoccerGymEnv": "fuzzyrl.envs.legged.gym",
    "SoccerSim": "fuzzyrl.envs.legged.sim",
}

__all__ = [*_LAZY, "register_envs"]


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
