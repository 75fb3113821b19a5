"""The ``fuzzyrl`` command line.

::

    fuzzyrl --version
    fuzzyrl list [configs|maps|envs|benchmarks|trainers]
                                          configs found (./configs and the repository's), ...
    fuzzyrl show CONFIG [key=value ...]   a config's keys: value, default where it differs, doc
    fuzzyrl warmup [--device cpu|cuda]    build every kernel once (first SoccerEnv: ~25 s cold)
    fuzzyrl train CONFIG [key=value ...]  run a trainer from a YAML preset, with overrides
    fuzzyrl train --resume RUN [--extend] [threads=N device=D]
                                          continue a killed run from its last checkpoint
    fuzzyrl sweep CONFIG [key=[v1,v2,...] ...] [--seeds N] [--per-trial K]
                  [--address local|auto|HOST:PORT|ray://HOST:PORT] [--workers N] [--resume DIR]
                                          a grid x seeds as trials, on Ray Tune or in process
    fuzzyrl teach OUT [--plays ...] [--config YAML] [--force] [key=value ...]
                                          teach P2's learner at the terminal (lessons to a file)
    fuzzyrl eval RUN [--map FILE] [--band NEAR FAR] [--json]
    fuzzyrl export RUN                    write the run's policy (TorchScript, torch.export, FLL)
    fuzzyrl bench NAME [--json] [args]    a benchmark from benchmarks/ (NAME, or "all": the speed ones)
    fuzzyrl demo                          the main job of ``make demo``

A trainer is a module ``fuzzyrl.trainers.<name>`` with a ``Config`` dataclass and
``train(config, run) -> dict``; optional ``evaluate(run, map=None) -> dict`` and
``export(run) -> list[Path]``; for ``fuzzyrl sweep``, the ``SWEEP_*`` names and ``sweep_*``
functions :mod:`fuzzyrl.sweep` describes. A YAML preset names its trainer in its ``trainer:`` key,
one of :data:`TRAINERS`. Optional module attributes: ``validate(config)`` (checks that need the
trainer's world: maps resolvable, sizes within :data:`fuzzyrl.config.MEMORY_BUDGET_BYTES`),
``PATH_KEYS`` (keys holding map or lesson files, resolved relative to the preset's folder) and
``EXTEND_KEYS`` (budget keys ``--extend`` may raise).

Errors: a user error (a bad config, key, value, file or run directory) is one line on stderr,
``fuzzyrl: ...``, naming the key, the value and what is allowed, with exit status 2 and no
traceback; ``--debug`` (before the command) shows the traceback. ``fuzzyrl train`` validates the
whole config (the trainer's ``Config`` checks and ``validate``) before the run directory is made.

Resume: ``fuzzyrl train --resume RUN`` reads the run's own ``config.yaml`` (a CONFIG given as
well must describe the same run). Only the runtime keys :data:`RUNTIME_KEYS` (``threads``,
``device``) may differ; any other override that changes a value is an error naming the key. A
finished run (``results.json`` present) is refused unless ``--extend`` is given; ``--extend``
also allows raising the trainer's ``EXTEND_KEYS`` (e.g. P1's ``steps``), recorded in
``config.yaml``. A device change continues the run but is not promised to give the same numbers.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import runpy
import sys
from pathlib import Path

from .catalog import BENCH_ALL, BENCH_NO_JSON, BENCHMARKS

__all__ = ["main", "BENCHMARKS", "TRAINERS", "RUNTIME_KEYS", "UserError", "UserExit", "find_configs", "resolve_config"]

REPO_ROOT = Path(__file__).resolve().parents[1]

TRAINERS = {
    "approach_ball": "P0: approach-ball behaviour (fuzzy Q structure, then a real GA)",
    "online_fcs": "P1: on-line GA fuzzy classifier system, maze escape",
    "q_teaching": "P2: Q(lambda) with a teacher, soccer plays",
    "dogged": "P3: dogged learning from demonstration",
    "ensemble_tbf": "P4: TBF ensembles of Fuzzy ART learners, wall following",
    "ppo": "PPO on the wheeled or soccer env (TorchRL)",
}
"""the trainers a config may name (``trainer:``); nothing else is ever imported by name"""

RUNTIME_KEYS = ("threads", "device", "logger")
"""config keys a resumed run may change: they do not change what the run computes (a device
change may change the rounding of what follows; a TorchRL logger switched on at resume is filled
from metrics.csv, one switched off keeps the files it wrote)"""


def _json_ready(value):
    """``value`` with every non-finite float (and 0-d tensor) as ``None``: strict JSON, no NaN."""
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if hasattr(value, "item") and getattr(value, "ndim", 1) == 0:
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class UserError(Exception):
    """An error in what the user gave (shown as one line, exit status 2, no traceback)."""


class UserExit(SystemExit):
    """What :func:`main` raises for a user error once its line is on stderr: exit status 2
    (``code``), the line as ``str()`` (for callers of :func:`main` in process)."""

    def __init__(self, message: str):
        super().__init__(2)
        self.message = message

    def __str__(self) -> str:
        return self.message

def _config_dirs() -> list[Path]:
    dirs = [Path.cwd() / "configs", REPO_ROOT / "configs"]
    out: list[Path] = []
    for d in dirs:
        if d.is_dir() and d.resolve() not in [o.resolve() for o in out]:
            out.append(d)
    return out


def find_configs() -> dict[str, Path]:
    """Config name (file stem) -> path, from ./configs then the repository's configs/."""
    found: dict[str, Path] = {}
    for d in _config_dirs():
        for p in sorted(d.glob("*.yaml")):
            found.setdefault(p.stem, p)
    return found


def resolve_config(name: str) -> Path:
    """A config path from a file path or a config name (clear error listing the known ones)."""
    p = Path(name)
    if p.is_file():
        return p
    configs = find_configs()
    if name in configs:
        return configs[name]
    known = ", ".join(sorted(configs)) or "(none)"
    raise UserError(f"no config {name!r} (a YAML file or one of: {known})")


def _trainer_module(name):
    """The module of a trainer named in :data:`TRAINERS` (any other name is refused, unimported)."""
    if not isinstance(name, str) or name not in TRAINERS:
        raise UserError(f"trainer: {name!r} is not one of {', '.join(TRAINERS)}")
    return importlib.import_module(f"fuzzyrl.trainers.{name}")


def _load(module, preset, overrides, source: str):
    """The trainer's config from a preset and overrides, validated in full (``Config`` checks,
    then the module's ``validate``); errors name ``source``."""
    from .config import ConfigError, load_config

    try:
        config = load_config(module.Config, preset, overrides)
        if hasattr(module, "validate"):
            module.validate(config)
    except ConfigError as err:
        raise UserError(f"{source}: {err}") from None
    return config


def _set_threads(n: int | None) -> None:
    import torch

    if n:
        torch.set_num_threads(int(n))


LISTS = ("configs", "maps", "envs", "benchmarks", "trainers")
"""what ``fuzzyrl list`` lists"""


def _table(rows: list[dict], keys: list[str]) -> None:
    widths = [max(len(k), *(len(str(r[k])) for r in rows)) for k in keys]
    for r in [dict(zip(keys, keys)), *rows]:
        print("  ".join(f"{str(r[k]):<{w}}" for k, w in zip(keys, widths)).rstrip())


def cmd_list(args) -> int:
    from . import catalog

    what = args.what or "configs"
    if what not in LISTS:
        raise UserError(f"list: {what!r} is not one of {', '.join(LISTS)}")
    if what == "maps":
        _table(catalog.maps(), ["name", "size_m", "walls", "starts", "description"])
    elif what == "envs":
        _table(catalog.envs(), ["name", "kind", "what"])
    elif what == "benchmarks":
        _table([{"name": k, "script": f"benchmarks/{v}"} for k, v in BENCHMARKS.items()], ["name", "script"])
    elif what == "trainers":
        _table([{"name": k, "what": v} for k, v in TRAINERS.items()], ["name", "what"])
    else:
        _list_configs()
    return 0


def cmd_show(args) -> int:
    """The keys of a config (preset + overrides): value, default where it differs, doc."""
    from . import catalog
    from .config import config_to_dict

    path = resolve_config(args.config)
    trainer, preset = _preset_of(path)
    module = _trainer_module(trainer)
    config = _load(module, preset, args.overrides, str(path))
    title = f"{path}  (trainer {trainer}: {TRAINERS[trainer]})"
    print(catalog.show_config(module.Config, config_to_dict(config), title=title))
    return 0


def cmd_warmup(args) -> int:
    """Build every kernel once (Warp modules, native libraries), so later runs start fast."""
    from . import catalog

    devices = tuple(args.device) if args.device else ("cpu",)
    report = catalog.warmup(devices, progress=lambda what: print(f"building {what} ...", flush=True))
    for what, seconds, status in report:
        print(f"{seconds:7.1f} s  {what}: {status}")
    failed = [r for r in report if r[2] != "ok"]
    return 1 if failed else 0


def _list_configs() -> None:
    from .config import read_preset

    configs = find_configs()
    if not configs:
        print("no configs found")
        return
    width = max(len(n) for n in configs)
    for name, path in configs.items():
        try:
            trainer = read_preset(path).get("trainer", "?")
        except Exception as err:  # a broken preset is listed, not fatal
            trainer = f"(unreadable: {err})"
        print(f"{name:<{width}}  trainer={trainer}  {path}")


def _preset_of(path: Path, module=None) -> tuple[str, dict]:
    """(trainer name, preset) of a YAML file; map paths in it resolved relative to its folder."""
    from .config import read_preset, resolve_paths

    preset = read_preset(path)
    trainer = preset.get("trainer")
    if not trainer:
        raise UserError(f"{path}: no 'trainer:' key (one of {', '.join(TRAINERS)})")
    module = module or _trainer_module(trainer)
    keys = getattr(module, "PATH_KEYS", ())
    return trainer, resolve_paths(preset, keys, path.parent)


def _absolute_paths(module, config) -> None:
    """Relative file paths in the config's ``PATH_KEYS`` (given on the command line, relative to
    the working directory) made absolute, so the run's config.yaml works from any directory."""
    def one(v):
        return str(Path(v).resolve()) if isinstance(v, str) and v and Path(v).is_file() else v

    for key in getattr(module, "PATH_KEYS", ()):
        value = getattr(config, key)
        setattr(config, key, [one(v) for v in value] if isinstance(value, list) else one(value))


def _changed(a, b, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two config dicts."""
    out = []
    for k in sorted(set(a) | set(b), key=str):
        key = f"{prefix}{k}"
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _changed(va, vb, key + ".")
        elif va != vb:
            out.append(key)
    return out


def _resume_config(args):
    """The config of ``--resume RUN``: the run's own, with only runtime (and, with ``--extend``,
    budget) keys changed. Returns (run, trainer, module, config, rewrite config.yaml)."""
    from .config import config_to_dict, read_preset

    run = _open_rundir(args.resume)
    trainer = _run_trainer(run)
    module = _trainer_module(trainer)
    saved = _load(module, read_preset(run.config_path), [], f"{run.config_path}")
    if args.config:
        path = resolve_config(args.config)
        given_trainer, preset = _preset_of(path)
        if given_trainer != trainer:
            raise UserError(f"--resume {run.path}: the run is trainer {trainer!r}, {path} is {given_trainer!r}")
        source = path.name
    else:
        preset, source = read_preset(run.config_path), f"{run.config_path}"
    config = _load(module, preset, args.overrides, source)
    _absolute_paths(module, config)  # as the run recorded them
    before, after = config_to_dict(saved), config_to_dict(config)
    extend = tuple(getattr(module, "EXTEND_KEYS", ())) if args.extend else ()
    for key in _changed(before, after):
        if key in RUNTIME_KEYS or key in extend:
            continue
        allowed = ", ".join(RUNTIME_KEYS + extend)
        hint = f"; --extend allows raising {', '.join(module.EXTEND_KEYS)}" if getattr(module, "EXTEND_KEYS", ()) and not args.extend else ""
        raise UserError(f"{key}: {_get(after, key)!r} differs from the run's {_get(before, key)!r} "
                        f"(--resume {run.path} keeps the run's config.yaml; only {allowed} may change{hint})")
    for key in extend:
        if _get(after, key) < _get(before, key):
            raise UserError(f"{key}: {_get(after, key)!r} is below the run's {_get(before, key)!r} (--extend only raises it)")
    finished = (run.path / "results.json").is_file()
    if finished and not args.extend:
        raise UserError(f"--resume {run.path}: the run has finished (results.json is there); give --extend "
                        "to continue it" + (f" with a larger {' / '.join(module.EXTEND_KEYS)}"
                                            if getattr(module, "EXTEND_KEYS", ()) else ""))
    rewrite = any(_get(before, k) != _get(after, k) for k in extend)
    return run, trainer, module, config, rewrite


def _get(d: dict, key: str):
    for part in key.split("."):
        d = d.get(part) if isinstance(d, dict) else None
    return d


def cmd_train(args) -> int:
    from .config import config_to_yaml
    from .runs import RunDir, atomic_write_text

    if args.config and "=" in args.config and not Path(args.config).is_file():
        args.overrides, args.config = [args.config, *args.overrides], None  # `train --resume RUN key=value`
    seen: dict[str, str] = {}
    for item in args.overrides:  # a key given twice would silently take the last value
        key = item.split("=", 1)[0].strip()
        if key in seen:
            raise UserError(f"{key}: given twice on the command line ({seen[key]}, {item})")
        seen[key] = item
    if args.resume:
        run, trainer, module, config, rewrite = _resume_config(args)
        if rewrite:
            atomic_write_text(run.config_path, f"# trainer: {trainer}\n" + config_to_yaml(config))
    else:
        if args.extend:
            raise UserError("--extend: only with --resume RUN")
        if not args.config:
            raise UserError("train: the following arguments are required: config (a YAML file or a name from "
                            "`fuzzyrl list`), or --resume RUN")
        path = resolve_config(args.config)
        trainer, preset = _preset_of(path)
        module = _trainer_module(trainer)
        config = _load(module, preset, args.overrides, path.name)  # everything checked: then the run directory
        _absolute_paths(module, config)
        run = RunDir.create(path.stem, root=args.runs)
        atomic_write_text(run.config_path, f"# trainer: {trainer}\n" + config_to_yaml(config))
        atomic_write_text(run.path / "trainer.txt", trainer + "\n")
    _set_threads(getattr(config, "threads", None))
    print(f"run directory: {run.path}")
    summary = module.train(config, run)
    table = run.path / "results.md"
    if table.is_file():  # the human-readable results, then where everything is
        print(table.read_text())
    elif summary:
        print(json.dumps(_json_ready(summary), indent=2, default=float, allow_nan=False))
    print(f"run directory: {run.path}")
    return 0


def cmd_sweep(args) -> int:
    from . import sweep as sw
    from .runs import RunDir, atomic_write_text

    if args.resume:
        root = Path(args.resume)
        if not (root / "sweep.json").is_file():
            raise SystemExit(f"fuzzyrl sweep: --resume {root}: not a sweep directory (no sweep.json)")
        plan = json.loads((root / "sweep.json").read_text())
        if args.config:  # the same command again: its plan must be the one on disk
            again = sw.plan(args.config, args.grid, seeds=args.seeds, per_trial=args.per_trial)
            if again["trials"] != plan["trials"] or again["preset"] != plan["preset"]:
                raise SystemExit(f"fuzzyrl sweep: --resume {root}: CONFIG and grid differ from the sweep's "
                                 "(give --resume DIR alone to continue it as planned)")
    else:
        if not args.config:
            raise SystemExit("fuzzyrl sweep: give a CONFIG (or --resume DIR)")
        plan = sw.plan(args.config, args.grid, seeds=args.seeds, per_trial=args.per_trial)
    if args.workers is not None and args.workers < 1:
        raise SystemExit(f"fuzzyrl sweep: --workers: {args.workers} is not >= 1")
    if args.workers and args.address != "local":
        raise SystemExit("fuzzyrl sweep: --workers starts a Ray cluster on this machine; "
                         "with --address the cluster's size is its own")
    use_ray = sw.connect(args.address, args.workers)  # an unreachable cluster fails here, before any file
    if not args.resume:
        root = RunDir.create(f"sweep-{plan['name']}", root=args.runs).path
        atomic_write_text(root / "sweep.json", json.dumps(plan, indent=1))
    sw.run_sweep(plan, root, use_ray=use_ray, cpus=args.cpus_per_trial, gpus=args.gpus_per_trial,
                 max_failures=args.max_failures)
    print((root / "sweep.md").read_text())
    print(f"sweep directory: {root}")
    return 0


def _open_rundir(path: str):
    from .runs import RunDir

    try:
        return RunDir.open(path)
    except (FileNotFoundError, NotADirectoryError) as err:
        raise UserError(str(err)) from None


def _run_trainer(run) -> str:
    f = run.path / "trainer.txt"
    if not f.is_file():
        raise UserError(f"{run.path} is not a run directory (no trainer.txt)")
    return f.read_text(errors="replace").strip()


def _open_run(path: str):
    from .config import read_preset

    run = _open_rundir(path)
    module = _trainer_module(_run_trainer(run))
    config = _load(module, read_preset(run.config_path), [], f"{run.config_path}")
    if not run.checkpoint_path().is_file() and not any(run.path.glob("checkpoints/*.pt")):
        raise UserError(f"{run.path}: no checkpoint yet (train it first, or --resume it)")
    return run, module, config


def cmd_eval(args) -> int:
    run, module, config = _open_run(args.run)
    if not hasattr(module, "evaluate"):
        raise UserError(f"trainer {module.__name__} has no evaluate()")
    if args.map and hasattr(module, "check_map"):
        from .config import ConfigError

        try:
            module.check_map("--map", args.map)
        except ConfigError as err:
            raise UserError(str(err)) from None
    extra = {}
    if args.band is not None:
        import inspect

        if "band" not in inspect.signature(module.evaluate).parameters:
            raise UserError(f"eval --band: trainer {module.__name__.rsplit('.', 1)[-1]} has no distance band "
                            "(only ensemble_tbf, P4, takes one)")
        near, far = args.band
        if not (math.isfinite(near) and math.isfinite(far) and 0 <= near < far):
            raise UserError(f"eval --band: {near:g} {far:g} is not a band [m]: need 0 <= NEAR < FAR, both finite")
        extra["band"] = [near, far]
    result = module.evaluate(run, config, map=args.map, **extra)
    if args.json:
        print(json.dumps(_json_ready(result), default=float, allow_nan=False))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
    return 0


def cmd_export(args) -> int:
    run, module, config = _open_run(args.run)
    if not hasattr(module, "export"):
        raise UserError(f"trainer {module.__name__} has no export()")
    results = run.path / "results.json"
    if results.is_file():  # say so when no learner succeeded (the export then holds learner 0)
        try:
            rate = json.loads(results.read_text()).get("success_rate")
        except (ValueError, AttributeError):
            rate = None
        if rate == 0:
            print(f"fuzzyrl: warning: no learner of {run.path} succeeded (success_rate 0); "
                  "exporting learner 0's controller", file=sys.stderr)
    for p in module.export(run, config):
        print(p)
    return 0


def cmd_bench(args) -> int:
    names = list(BENCH_ALL) if args.name == "all" else [args.name]
    for name in names:
        if name not in BENCHMARKS:
            raise UserError(f"unknown benchmark {name!r} (one of: all, {', '.join(BENCHMARKS)})")
        if name in BENCH_NO_JSON and (args.json or "--json" in args.rest):
            raise UserError(f"bench {name}: --json is not supported (it writes markdown or plots; "
                            f"--json works with: {', '.join(n for n in BENCHMARKS if n not in BENCH_NO_JSON)})")
        script = REPO_ROOT / "benchmarks" / BENCHMARKS[name]
        if not script.is_file():
            raise UserError(f"{script} not found (benchmarks ship with the repository checkout)")
        argv = [str(script)] + (["--json"] if args.json else []) + list(args.rest)
        old = sys.argv
        try:
            sys.argv = argv
            runpy.run_path(str(script), run_name="__main__")
        finally:
            sys.argv = old
    return 0


def cmd_demo(args) -> int:
    demo = REPO_ROOT / "configs" / "demo.yaml"
    if not demo.is_file():
        raise UserError(f"{demo} not found (the demo config ships with the repository checkout)")
    return cmd_train(argparse.Namespace(config=str(demo), overrides=args.overrides, resume=None, extend=False,
                                        runs=args.runs))


def cmd_teach(args) -> int:
    from fuzzyrl.trainers.teach import teach_main

    return teach_main(list(args.rest))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fuzzyrl", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"fuzzyrl {_version()}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("list", help="list configs (default), maps, envs, benchmarks or trainers")
    p.add_argument("what", nargs="?", help=f"one of: {', '.join(LISTS)} (default: configs)")
    p.set_defaults(func=cmd_list)
    p = sub.add_parser("show", help="a config's keys: value, default, doc")
    p.add_argument("config", help="a YAML preset path or a config name from `fuzzyrl list`")
    p.add_argument("overrides", nargs="*", help="key=value overrides")
    p.set_defaults(func=cmd_show)
    p = sub.add_parser("warmup", help="build every kernel once (Warp modules, native libraries)")
    p.add_argument("--device", action="append", help="cpu (default) and/or cuda; repeatable")
    p.set_defaults(func=cmd_warmup)
    p = sub.add_parser("train", help="train from a config")
    p.add_argument("config", nargs="?", help="a YAML preset path or a config name from `fuzzyrl list` "
                   "(with --resume: optional, must describe the run)")
    p.add_argument("overrides", nargs="*", help="key=value overrides")
    p.add_argument("--resume", metavar="RUN", help="resume the run in this directory from its last checkpoint "
                   f"(its config.yaml; only {', '.join(RUNTIME_KEYS)} may be changed)")
    p.add_argument("--extend", action="store_true", help="with --resume: continue a finished run (and allow "
                   "raising its budget, e.g. steps)")
    p.add_argument("--runs", default="runs", help="parent directory for new runs (default: runs)")
    p.set_defaults(func=cmd_train)
    p = sub.add_parser("sweep", help="a grid of configs x seeds as trials (Ray Tune or in process)")
    p.add_argument("config", nargs="?", help="a YAML preset path or a config name (not needed with --resume)")
    p.add_argument("grid", nargs="*", help="key=[v1,v2,...] grid axes and key=value fixed overrides")
    p.add_argument("--seeds", type=int, help="learners per cell (the trainer's seeds / runs key)")
    p.add_argument("--per-trial", type=int, help="most learners in one trial (default: one cell per trial)")
    p.add_argument("--address", default="local",
                   help="local (default: in this process), auto, HOST:PORT or ray://HOST:PORT of a Ray cluster")
    p.add_argument("--workers", type=int, help="start a Ray cluster of this many CPUs on this machine")
    p.add_argument("--cpus-per-trial", type=float, default=1, help="Ray CPUs per trial (default 1)")
    p.add_argument("--gpus-per-trial", type=float, default=0, help="Ray GPUs per trial (default 0)")
    p.add_argument("--max-failures", type=int, default=3, help="Ray retries of a failed trial (default 3)")
    p.add_argument("--resume", metavar="DIR", help="continue the sweep in DIR (finished trials are kept)")
    p.add_argument("--runs", default="runs", help="parent directory for new sweeps (default: runs)")
    p.set_defaults(func=cmd_sweep)
    p = sub.add_parser("teach", help="teach P2's learner at the terminal (lessons saved to a file)")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="OUT [--plays play1,...] [--config YAML] [--force] [key=value ...]")
    p.set_defaults(func=cmd_teach)
    p = sub.add_parser("eval", help="evaluate a run's learned controller")
    p.add_argument("run")
    p.add_argument("--map", help="a built-in map name or a map file")
    p.add_argument("--band", nargs=2, type=float, metavar=("NEAR", "FAR"),
                   help="P4: score the frozen ensembles with another distance band [m] (own result file)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_eval)
    p = sub.add_parser("export", help="export a run's policy")
    p.add_argument("run")
    p.set_defaults(func=cmd_export)
    p = sub.add_parser("bench", help="run a benchmark")
    p.add_argument("name", help=f"one of: all, {', '.join(BENCHMARKS)}")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="arguments passed to the benchmark")
    p.set_defaults(func=cmd_bench)
    p = sub.add_parser("demo", help="the main job (what `make demo` runs)")
    p.add_argument("overrides", nargs="*", help="key=value overrides")
    p.add_argument("--runs", default="runs")
    p.set_defaults(func=cmd_demo)
    return parser


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("fuzzyrl")
    except PackageNotFoundError:
        return "unknown"


def _user_errors() -> tuple[type[BaseException], ...]:
    from .config import ConfigError
    from .runs import CheckpointError

    return (UserError, ConfigError, CheckpointError, FileNotFoundError, NotADirectoryError, IsADirectoryError,
            PermissionError)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; a user error prints one line to stderr and exits with status 2."""
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    # large CPU tensors on transparent huge pages (torch reads this at its first allocation, so
    # it counts only before torch is imported): a 100-step rollout of 65 536 soccer robots
    # (2.6 GB kept) ran 1.4x faster with it on one core (BENCHMARKS.md, "Legged soccer")
    os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and args.command == "sweep" and all("=" in e and not e.startswith("-") for e in extra):
        args.grid += extra  # grid items given after an option (`--seeds 2 steps=300`)
    elif extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return int(args.func(args) or 0)
    except SystemExit as err:  # a message from a command (e.g. fuzzyrl sweep's checks)
        if args.debug or err.code is None or isinstance(err.code, int):
            raise
        msg = " ".join(str(err.code).split())
        msg = msg if msg.startswith("fuzzyrl") else f"fuzzyrl: {msg}"
        print(msg, file=sys.stderr)
        raise UserExit(msg) from None
    except _user_errors() as err:
        if args.debug:
            raise
        msg = f"fuzzyrl: {' '.join(str(err).split())}"
        print(msg, file=sys.stderr)
        raise UserExit(msg) from None


if __name__ == "__main__":
    sys.exit(main())
