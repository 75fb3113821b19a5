"""What fuzzyrl has, for people at a terminal: config keys with their docs, maps, envs, and a warm-up.

* :func:`config_fields` -- every key of a trainer's ``Config`` (nested dataclasses as dotted keys,
  ``fcs.pm``), its type, default and the docstring written under the field in the source.
* :func:`show_config` -- those keys as a table for one preset: the value the preset gives, the
  default where it differs, and the doc (``fuzzyrl show CONFIG``).
* :func:`maps` / :func:`envs` -- the built-in maps (with their size and walls) and the registered
  environments (``fuzzyrl list maps|envs``).
* :data:`BENCHMARKS` -- the benchmark scripts ``fuzzyrl bench NAME`` runs (``fuzzyrl list benchmarks``).
* :func:`warmup` -- build every Warp kernel module and native library once, so the first real
  run does not pay for it (``fuzzyrl warmup``; the first ``SoccerEnv`` takes ~25 s cold).

Nothing here is imported by ``import fuzzyrl``; each function imports what it describes.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import textwrap
import time
import typing
from collections.abc import Callable
from typing import Any, NamedTuple

__all__ = ["BENCHMARKS", "BENCH_ALL", "BENCH_NO_JSON", "ConfigField", "config_fields", "show_config", "maps", "envs",
           "warmup"]

BENCHMARKS = {
    "fuzzy": "fuzzy_inference.py",
    "wheeled": "wheeled_step.py",
    "soccer": "soccer_step.py",
    "art": "fuzzy_art.py",
    "gp": "gp_sogp.py",
    "ga": "ga_operators.py",
    "td": "td_qlambda.py",
    "p0": "p0_generation.py",
    "p1": "p1_learning.py",
    "p2": "p2_protocol.py",
    "fuzzy_kernel": "fuzzy_kernel_gpu.py",
    "wheeled_check": "wheeled_gpu_check.py",
    "env_flat": "env_flat_observation.py",
    "loggers": "loggers.py",
    "p0_ablation": "p0_ablation.py",
    "ppo": "ppo_compare.py",
    "p3_fig4": "p3_walk_fig4.py",
    "p1_arms": "p1_arms.py",
    "cuda_resources": "cuda_resources.py",
    "step_phases": "step_phases.py",
}
"""benchmark name -> script in ``benchmarks/``"""

BENCH_ALL = ("fuzzy", "wheeled", "soccer", "art", "gp", "ga", "td", "p0", "p1", "p2")
"""what ``fuzzyrl bench all`` runs: the speed benchmarks (the others take hours or a run directory)"""

BENCH_NO_JSON = ("wheeled_check", "env_flat", "loggers", "p0_ablation", "ppo", "p3_fig4", "p1_arms")
"""benchmarks that write markdown or plots and take no ``--json``"""


class ConfigField(NamedTuple):
    key: str
    """dotted key, as in an override (``ensemble.rho``)"""
    type: str
    default: Any
    doc: str


def _field_docs(cls: type) -> dict[str, str]:
    """The string literal right below each annotated field in ``cls``'s source (attribute docs)."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):  # no source (a frozen app, a class made at run time)
        return {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    docs = {}
    for node, after in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)):
            docs[node.target.id] = " ".join(inspect.cleandoc(after.value.value).split())
    return docs


def _type_name(tp: Any) -> str:
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def config_fields(cls: type, prefix: str = "") -> list[ConfigField]:
    """Every key of dataclass ``cls``, nested dataclass fields flattened to dotted keys."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    docs = _field_docs(cls)
    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # an annotation that does not resolve: fall back to its text
        hints = {}
    rows = []
    for f in dataclasses.fields(cls):
        tp = hints.get(f.name, f.type)
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = dataclasses.MISSING
        if dataclasses.is_dataclass(tp) and isinstance(tp, type):
            rows.extend(config_fields(tp, prefix=f"{prefix}{f.name}."))
            continue
        rows.append(ConfigField(f"{prefix}{f.name}", _type_name(tp), default, docs.get(f.name, "")))
    return rows


def _lookup(data: dict, dotted: str):
    node: Any = data
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return dataclasses.MISSING
        node = node[part]
    return node


def _fmt(value: Any) -> str:
    if value is dataclasses.MISSING:
        return "(required)"
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, str) else str(value)


def show_config(config_cls: type, preset: dict[str, Any], *, title: str = "", width: int = 100) -> str:
    """A table of ``config_cls``'s keys for ``preset`` (a YAML preset's mapping, ``trainer`` key
    and all): ``key = value`` (``[default: d]`` where the preset changes it), then the doc,
    wrapped. Keys the preset sets that the config does not have are listed at the end."""
    rows = config_fields(config_cls)
    known = {r.key for r in rows}
    lines = [title] if title else []
    keyw = max((len(r.key) for r in rows), default=0)
    for r in rows:
        given = _lookup(preset, r.key)
        value = r.default if given is dataclasses.MISSING else given
        head = f"{r.key:<{keyw}} = {_fmt(value)}"
        if given is not dataclasses.MISSING and given != r.default:
            head += f"   [default: {_fmt(r.default)}]"
        lines.append(head + f"   ({r.type})")
        if r.doc:
            lines.extend(textwrap.wrap(r.doc, width=width, initial_indent=" " * (keyw + 3),
                                       subsequent_indent=" " * (keyw + 3)))

    def flat(d: dict, prefix: str = ""):
        for k, v in d.items():
            if isinstance(v, dict) and f"{prefix}{k}" not in known:
                yield from flat(v, f"{prefix}{k}.")
            else:
                yield f"{prefix}{k}"

    extra = [k for k in flat({k: v for k, v in preset.items() if k != "trainer"}) if k not in known]
    if extra:
        lines.append(f"not keys of {config_cls.__module__}.{config_cls.__qualname__}: {', '.join(extra)}")
    return "\n".join(lines)


def maps() -> list[dict[str, Any]]:
    """The built-in wheeled maps: name, extent of the walls (m), walls, start poses, description."""
    from fuzzyrl.envs.wheeled.maps import builtin_maps, get_map

    out = []
    for name in builtin_maps():
        m = get_map(name)
        xs, ys = m.segments[:, 0::2], m.segments[:, 1::2]
        out.append({"name": name, "size_m": f"{xs.max() - xs.min():.2f} x {ys.max() - ys.min():.2f}",
                    "walls": int(m.segments.shape[0]), "starts": int(m.start.shape[0]),
                    "description": m.description})
    out.append({"name": "random_maze:ROWSxCOLS:SEED[:CELL]", "size_m": "-", "walls": "-", "starts": 1,
                "description": "a perfect maze generated from the seed, cells of CELL m (default 1; "
                               "e.g. random_maze:6x8:3, random_maze:4x4:101:0.8)"})
    return out


def envs() -> list[dict[str, str]]:
    """The environments: TorchRL classes and the registered Gymnasium ids."""
    from fuzzyrl.envs.registration import IDS

    rows = [
        {"name": "fuzzyrl.envs.WheeledEnv", "kind": "TorchRL EnvBase",
         "what": "N wheeled robots in a maze (P1, P4 presets), Warp"},
        {"name": "fuzzyrl.envs.SoccerEnv", "kind": "TorchRL EnvBase",
         "what": "legged soccer fields, primitive or behaviour level (P0, P2, P3), Warp"},
    ]
    for env_id, (single, vector) in IDS.items():
        rows.append({"name": env_id, "kind": "Gymnasium id",
                     "what": f"gymnasium.make -> {single.split(':')[1]}, make_vec -> {vector.split(':')[1]}"})
    return rows


def _timed(what: str, fn: Callable[[], Any], out: list[tuple[str, float, str]]) -> None:
    t0 = time.perf_counter()
    try:
        fn()
        status = "ok"
    except Exception as err:  # report and go on: one missing compiler must not stop the rest
        status = f"failed: {type(err).__name__}: {err}"
    out.append((what, time.perf_counter() - t0, status))


def warmup(devices: tuple[str, ...] = ("cpu",), progress: Callable[[str], None] | None = None) -> list[tuple[str, float, str]]:
    """Build (or load from the caches) every kernel fuzzyrl runs: the wheeled simulator with the
    P1 and P4 presets, the soccer simulator at both levels, the fuzzy inference kernel (Warp and
    native), and the native Fuzzy ART, Q(lambda), GA and sparse online GP libraries. Returns ``(what, seconds, status)``.
    Later processes load the built modules from Warp's kernel cache and ``$FUZZYRL_CACHE_DIR``."""
    import torch

    out: list[tuple[str, float, str]] = []

    def step(what: str, fn: Callable[[], Any]) -> None:
        if progress is not None:
            progress(what)
        _timed(what, fn, out)

    for device in devices:
        def wheeled(preset: str, device=device):
            from fuzzyrl.envs.wheeled.sim import WheeledSim

            sim = WheeledSim("p4_room" if preset == "p4" else "p1_complex", 2, preset=preset, device=device)
            sim.step(torch.zeros(2, 2, device=device))

        def soccer(level: str, device=device):
            from fuzzyrl.envs.legged.env import SoccerEnv

            env = SoccerEnv(num_envs=2, level=level, device=device)
            env.rollout(2)

        def fuzzy_kernel(device=device):
            from fuzzyrl.algorithms.online_fcs import p1_hflc
            from fuzzyrl.fuzzy.kernel import ControllerKernel

            h = p1_hflc()
            for backend in ("warp", "native") if device == "cpu" else ("warp",):
                for b in h.behaviour_names:
                    c = h.behaviours[b]
                    ControllerKernel(c, device=device, backend=backend)(torch.zeros(2, c.num_inputs, device=device))

        step(f"wheeled simulator, P1 preset ({device})", lambda: wheeled("p1"))
        step(f"wheeled simulator, P4 preset ({device})", lambda: wheeled("p4"))
        step(f"soccer simulator, primitive level ({device})", lambda: soccer("primitive"))
        step(f"soccer simulator, behaviour level ({device})", lambda: soccer("behaviour"))
        step(f"fuzzy inference kernel ({device})", fuzzy_kernel)

    def art():
        from fuzzyrl.art import native

        if not native.native_available():
            raise RuntimeError("the native Fuzzy ART library did not build (see FUZZYRL_ART_NATIVE)")

    def td():
        from fuzzyrl import td_native

        if not td_native.native_available():
            raise RuntimeError("the native Q(lambda) library did not build")

    def ga():
        from fuzzyrl import ga_native

        if not ga_native.native_available():
            raise RuntimeError(f"the native GA library did not build ({ga_native.native_error()})")

    def sogp():
        from fuzzyrl.gp import native as gp_native

        if not gp_native.native_available():
            raise RuntimeError(f"the native sparse online GP library did not build ({gp_native.native_error()})")

    step("native Fuzzy ART library", art)
    step("native Q(lambda) library", td)
    step("native GA offspring library", ga)
    step("native sparse online GP library", sogp)
    return out
