"""The ``fuzzyrl`` command line.

::

    fuzzyrl list                          configs found (./configs and the repository's)
    fuzzyrl train CONFIG [key=value ...]  run a trainer from a YAML preset, with overrides
    fuzzyrl sweep CONFIG [key=[v1,v2,...] ...] [--seeds N] [--per-trial K]
                  [--address local|auto|HOST:PORT|ray://HOST:PORT] [--workers N] [--resume DIR]
                                          a grid x seeds as trials, on Ray Tune or in process
    fuzzyrl teach OUT [--plays ...] [--config YAML] [--force] [key=value ...]
                                          teach P2's learner at the terminal (lessons to a file)
    fuzzyrl eval RUN [--map FILE] [--json]
    fuzzyrl export RUN                    write the run's policy (TorchScript, torch.export, FLL)
    fuzzyrl bench NAME [--json] [args]    a benchmark from benchmarks/ (NAME or "all")
    fuzzyrl demo                          the main job of ``make demo``

A trainer is a module ``fuzzyrl.trainers.<name>`` with a ``Config`` dataclass and
``train(config, run) -> dict``; optional ``evaluate(run, map=None) -> dict`` and
``export(run) -> list[Path]``; for ``fuzzyrl sweep``, the ``SWEEP_*`` names and ``sweep_*``
functions :mod:`fuzzyrl.sweep` describes. A YAML preset names its trainer in its ``trainer:`` key.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import runpy
import sys
from pathlib import Path

__all__ = ["main", "BENCHMARKS", "find_configs", "resolve_config"]

REPO_ROOT = Path(__file__).resolve().parents[1]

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
}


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
    raise SystemExit(f"fuzzyrl: no config {name!r} (a YAML file or one of: {known})")


def _trainer_module(name: str):
    try:
        return importlib.import_module(f"fuzzyrl.trainers.{name}")
    except ModuleNotFoundError as err:
        if err.name == f"fuzzyrl.trainers.{name}":
            raise SystemExit(f"fuzzyrl: unknown trainer {name!r} (no module fuzzyrl.trainers.{name})") from None
        raise


def _set_threads(n: int | None) -> None:
    import torch

    if n:
        torch.set_num_threads(int(n))


def cmd_list(args) -> int:
    from .config import read_preset

    configs = find_configs()
    if not configs:
        print("no configs found")
        return 0
    width = max(len(n) for n in configs)
    for name, path in configs.items():
        try:
            trainer = read_preset(path).get("trainer", "?")
        except Exception as err:  # a broken preset is listed, not fatal
            trainer = f"(unreadable: {err})"
        print(f"{name:<{width}}  trainer={trainer}  {path}")
    return 0


def cmd_train(args) -> int:
    from .config import ConfigError, load_config, read_preset
    from .runs import RunDir, atomic_write_text

    path = resolve_config(args.config)
    preset = read_preset(path)
    trainer = preset.get("trainer")
    if not trainer:
        raise SystemExit(f"fuzzyrl: {path} has no 'trainer:' key")
    module = _trainer_module(trainer)
    try:
        config = load_config(module.Config, preset, args.overrides)
    except ConfigError as err:
        raise SystemExit(f"fuzzyrl: {path.name}: {err}") from None
    _set_threads(getattr(config, "threads", None))
    if args.resume:
        run = RunDir.open(args.resume)
    else:
        run = RunDir.create(path.stem, root=args.runs)
    from .config import config_to_yaml

    if not args.resume:
        atomic_write_text(run.config_path, f"# trainer: {trainer}\n" + config_to_yaml(config))
        atomic_write_text(run.path / "trainer.txt", trainer + "\n")
    print(f"run directory: {run.path}")
    summary = module.train(config, run)
    table = run.path / "results.md"
    if table.is_file():  # the human-readable results, then where everything is
        print(table.read_text())
    elif summary:
        print(json.dumps(summary, indent=2, default=float))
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


def _open_run(path: str):
    from .config import load_config, read_preset
    from .runs import RunDir

    run = RunDir.open(path)
    trainer = (run.path / "trainer.txt").read_text().strip()
    module = _trainer_module(trainer)
    config = load_config(module.Config, read_preset(run.config_path))
    return run, module, config


def cmd_eval(args) -> int:
    run, module, config = _open_run(args.run)
    if not hasattr(module, "evaluate"):
        raise SystemExit(f"fuzzyrl: trainer {module.__name__} has no evaluate()")
    result = module.evaluate(run, config, map=args.map)
    if args.json:
        print(json.dumps(result, default=float))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
    return 0


def cmd_export(args) -> int:
    run, module, config = _open_run(args.run)
    if not hasattr(module, "export"):
        raise SystemExit(f"fuzzyrl: trainer {module.__name__} has no export()")
    for p in module.export(run, config):
        print(p)
    return 0


def cmd_bench(args) -> int:
    names = list(BENCHMARKS) if args.name == "all" else [args.name]
    for name in names:
        if name not in BENCHMARKS:
            raise SystemExit(f"fuzzyrl: unknown benchmark {name!r} (one of: all, {', '.join(BENCHMARKS)})")
        script = REPO_ROOT / "benchmarks" / BENCHMARKS[name]
        if not script.is_file():
            raise SystemExit(f"fuzzyrl: {script} not found (benchmarks ship with the repository checkout)")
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
        raise SystemExit(f"fuzzyrl: {demo} not found (the demo config ships with the repository checkout)")
    return cmd_train(argparse.Namespace(config=str(demo), overrides=args.overrides, resume=None, runs=args.runs))


def cmd_teach(args) -> int:
    from fuzzyrl.trainers.q_teaching import teach_main

    return teach_main(list(args.rest))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fuzzyrl", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the configs found").set_defaults(func=cmd_list)
    p = sub.add_parser("train", help="train from a config")
    p.add_argument("config", help="a YAML preset path or a config name from `fuzzyrl list`")
    p.add_argument("overrides", nargs="*", help="key=value overrides")
    p.add_argument("--resume", metavar="RUN", help="resume the run in this directory from its last checkpoint")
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


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and args.command == "sweep" and all("=" in e and not e.startswith("-") for e in extra):
        args.grid += extra  # grid items given after an option (`--seeds 2 steps=300`)
    elif extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
