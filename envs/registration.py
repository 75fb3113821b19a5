"""Gymnasium ids of the fuzzyrl simulators: ``fuzzyrl/Wheeled-v0`` and ``fuzzyrl/Soccer-v0``.

``gymnasium.make("fuzzyrl/Wheeled-v0", map="p1_complex")`` gives a
:class:`~fuzzyrl.envs.wheeled.gym.WheeledGymEnv` (one robot) and
``gymnasium.make_vec("fuzzyrl/Wheeled-v0", num_envs=64)`` a
:class:`~fuzzyrl.envs.wheeled.gym.WheeledVectorEnv`; the same for ``fuzzyrl/Soccer-v0`` with
:class:`~fuzzyrl.envs.legged.gym.SoccerGymEnv` / ``SoccerVectorEnv``. Keyword arguments go to the
adapter's constructor.

When the ids are registered (a decision, since Gymnasium 1.x has no plugin entry points --
``load_plugin_envs`` was removed in 1.0): importing ``fuzzyrl.envs`` registers them when
``gymnasium`` is already imported (the usual ``import gymnasium; import fuzzyrl.envs`` order);
without any import, ``gymnasium.make("fuzzyrl.envs:fuzzyrl/Wheeled-v0")`` does it through
Gymnasium's ``module:id`` syntax; :func:`register_envs` does it explicitly. Registering imports
only Gymnasium (not Warp, TorchRL or the simulators: the entry points are strings, loaded by
``make``), and registering twice is a no-op.
"""

from __future__ import annotations

IDS = {
    "fuzzyrl/Wheeled-v0": ("fuzzyrl.envs.wheeled.gym:WheeledGymEnv", "fuzzyrl.envs.wheeled.gym:WheeledVectorEnv"),
    "fuzzyrl/Soccer-v0": ("fuzzyrl.envs.legged.gym:SoccerGymEnv", "fuzzyrl.envs.legged.gym:SoccerVectorEnv"),
}
"""Gymnasium id -> (single-env entry point, vector-env entry point)."""


def register_envs() -> list[str]:
    """Register every id of :data:`IDS` that Gymnasium does not know yet; returns all the ids."""
    import gymnasium

    for env_id, (entry_point, vector_entry_point) in IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, vector_entry_point=vector_entry_point)
    return list(IDS)
