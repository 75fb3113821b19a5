"""Gymnasium ids of the fuzzyrl simulators: ``fuzzyrl/Wheeled-v0`` and ``fuzzyrl/Soccer-v0``.

``gymnasium.make("fuzzyrl/Wheeled-v0", map="p1_complex")`` gives a
:class:`~fuzzyrl.envs.wheeled.gym.WheeledGymEnv` (one robot) and
``gymnasium.make_vec("fuzzyrl/Wheeled-v0", num_envs=64)`` a
:class:`~fuzzyrl.envs.wheeled.gym.WheeledVectorEnv`; the same for ``fuzzyrl/Soccer-v0`` with
:class:`~fuzzyrl.envs.legged.gym.SoccerGymEnv` / ``SoccerVectorEnv``. Keyword arguments go to the
adapter's constructor.

When the ids are registered (a decision, since Gymnasium 1.x has no plugin entry points --
``load_plugin_envs`` was removed in 1.0): importing ``fuzzyrl.envs`` registers them, in either
order -- at once if ``gymnasium`` is already imported, else the moment it is
(:func:`register_on_gymnasium_import`: a one-shot import hook, so ``import fuzzyrl.envs`` stays
free of Gymnasium); without importing fuzzyrl at all,
``gymnasium.make("fuzzyrl.envs:fuzzyrl/Wheeled-v0")`` does it through Gymnasium's ``module:id``
syntax; :func:`register_envs` does it explicitly. Registering imports only Gymnasium (not Warp,
TorchRL or the simulators: the entry points are strings, loaded by ``make``), and registering
twice is a no-op.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys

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


class _AfterImport(importlib.abc.Loader):
    """Runs the real loader, then ``then()``."""

    def __init__(self, loader: importlib.abc.Loader, then):
        self.loader, self.then = loader, then

    def create_module(self, spec):
        return self.loader.create_module(spec)

    def exec_module(self, module) -> None:
        self.loader.exec_module(module)
        self.then()


class _GymnasiumHook(importlib.abc.MetaPathFinder):
    """Finds ``gymnasium`` the normal way and registers the ids once it has loaded; then leaves
    ``sys.meta_path``. (A bare ``importlib.util.find_spec("gymnasium")``, as TorchRL does to
    probe for it, loads nothing: the hook stays until a real import runs the module.)"""

    def __init__(self):
        self.searching = False

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium" or self.searching:
            return None
        self.searching = True
        try:
            spec = importlib.util.find_spec(name)
        finally:
            self.searching = False
        if spec is not None and spec.loader is not None:
            spec.loader = _AfterImport(spec.loader, self.loaded)
        return spec

    def loaded(self) -> None:
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        register_envs()


def register_on_gymnasium_import() -> None:
    """Register the ids now if Gymnasium is imported, else as soon as it is (once)."""
    if "gymnasium" in sys.modules:
        register_envs()
    elif not any(isinstance(f, _GymnasiumHook) for f in sys.meta_path):
        sys.meta_path.insert(0, _GymnasiumHook())
