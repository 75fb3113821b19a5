"""``fuzzyrl sweep``: a grid of configs and seeds, split into trials, on Ray Tune or in one process.

::

    fuzzyrl sweep p1_smoke fcs.pm=[0.3,0.5] fcs.pc=[0.4,1.0] --seeds 10 --per-trial 20 --workers 2
    fuzzyrl sweep p4_eq18 ensemble.gate=[true,false] --seeds 30 --address ray://head:10001
    fuzzyrl sweep --resume runs/sweep-p1_smoke-20261218-101500

A grid key ``key=[v1,v2,...]`` is an axis (a key whose value is itself a list takes a list of
lists); ``key=value`` is a fixed override. Axes the trainer varies per learner in one batch
(its ``SWEEP_AXES``: P1's ``fcs.pm``, ``fcs.pc``, ``fcs.length_factor``) are folded into one
population, exactly the population ``fuzzyrl train`` would run; every other axis makes a
population per value combination (a "group"). A group's learners are then cut into trials of
whole cells (``--per-trial`` learners at most; default one cell per trial), each trial an
ordinary run directory holding learners with their *global* ids, so every learner's random
streams, noise and map are the ones it has in the one-batch run and its results are the same.

The sweep directory::

    sweep.json         the plan: trainer, preset, axes, groups, trials (what --resume reads)
    trials/<id>/       one run directory per trial (config.yaml, metrics.csv, checkpoints/,
                       results.json, train.log, plots/); ``fuzzyrl eval`` works on it
    learners.csv       every learner of every trial, with its cell
    sweep.csv sweep.md a row per cell: mean, sd and n over seeds of each per-learner number
    plots/sweep.png    the trainer's sweep metric against the last swept axis (P1 fig 12 for pm x pc)
    ray/               Ray Tune's experiment state (Ray only)

Trials run on Ray Tune (``Tuner`` over a ``grid_search`` of trial ids, one CPU each,
``FailureConfig(max_failures)``; a retried trial resumes from its run directory's last
checkpoint, which its Ray checkpoints point at) or, with ``--address local`` (the default) or
without Ray installed, one after another in this process through the same :func:`run_trial`.
A trial is finished when its ``results.json`` exists; ``--resume`` runs only the others.

A trainer takes part by defining ``SWEEP_SEEDS``, ``SWEEP_AXES``, ``SWEEP_METRIC``,
``sweep_population(config)``, ``sweep_slice(config, offset, count)`` and
``sweep_rows(config, results)`` (see ``trainers/online_fcs.py``). Ray is imported only here,
inside functions.
"""

from __future__ import annotations

import contextlib
import csv
import io
import itertools
import json
import math
import os
import socket
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .config import ConfigError, config_to_yaml, load_config, read_preset, resolve_paths

__all__ = ["plan", "run_sweep", "run_trial", "merge", "parse_grid", "KILL_ENV"]

KILL_ENV = "FUZZYRL_SWEEP_TEST_KILL"
"""test hook: a trial id whose process ``os._exit``s once, right after its first checkpoint"""

_ABSENT = object()


def _fail(msg: str) -> SystemExit:
    return SystemExit(f"fuzzyrl sweep: {msg}")


def _trainer(name: str):
    import importlib

    from .cli import TRAINERS

    if not isinstance(name, str) or name not in TRAINERS:  # never import an arbitrary name
        raise _fail(f"trainer: {name!r} is not one of {', '.join(TRAINERS)}")
    module = importlib.import_module(f"fuzzyrl.trainers.{name}")
    if not hasattr(module, "sweep_slice"):
        raise _fail(f"trainer {name!r} does not support sweeps (no sweep_slice)")
    return module


def _value(v: Any) -> str:
    """A Python value as the text of a ``key=value`` override (JSON is valid YAML flow)."""
    return json.dumps(v)


# ---------------------------------------------------------------------------------- the plan
def parse_grid(cls: type, items: list[str]) -> tuple[list[str], dict[str, list]]:
    """Split command-line items into fixed ``key=value`` overrides and grid axes ``{key: values}``.

    ``key=[v1,v2]`` is an axis, unless ``key`` is itself a list (``maps``, ``ensemble.rho``):
    then an axis is a list of lists (``ensemble.rho=[[0.8,0.92],[0.86,0.92]]``). Raises
    :class:`ConfigError` naming the key for an unknown key, an empty value list or a key given twice.
    """
    from omegaconf import ListConfig, OmegaConf

    node = OmegaConf.structured(cls)
    fixed: list[str] = []
    axes: dict[str, list] = {}
    seen: set[str] = set()
    for item in items:
        if "=" not in item or item.startswith("="):
            raise ConfigError(f"{item!r} is not of the form key=value or key=[v1,v2,...]")
        key = item.split("=", 1)[0].strip()
        if key in seen:
            raise ConfigError(f"{key}: given twice")
        seen.add(key)
        current = OmegaConf.select(node, key, default=_ABSENT)
        if current is _ABSENT:
            raise ConfigError(f"{key}: not a key of {cls.__module__}.{cls.__name__}")
        try:
            value = OmegaConf.select(OmegaConf.from_dotlist([item]), key)
        except Exception as err:  # a malformed value
            raise ConfigError(f"{key}: cannot parse {item.split('=', 1)[1]!r}: {err}") from None
        if isinstance(value, ListConfig):
            value = OmegaConf.to_container(value)
        is_list_key = isinstance(current, Sequence) and not isinstance(current, str)  # ListConfig, TupleConfig
        if isinstance(value, list) and (not is_list_key or (value and all(isinstance(v, list) for v in value))):
            if not value:
                raise ConfigError(f"{key}: empty value list (give one or more values: {key}=[v1,v2,...])")
            axes[key] = value
        else:
            fixed.append(item)
    return fixed, axes


def plan(config: str, items: list[str], seeds: int | None = None, per_trial: int | None = None) -> dict:
    """The sweep's plan (what ``sweep.json`` holds), every trial's config checked.

    Args:
        config: a YAML preset path or config name; items: ``key=value`` / ``key=[v1,...]``;
        seeds: learners per cell (sets the trainer's ``SWEEP_SEEDS`` key); per_trial: most
        learners in one trial (whole cells where a cell fits; default one cell per trial).

    Raises:
        SystemExit: a clear one-line message naming the bad key or option.
    """
    from .cli import resolve_config

    path = resolve_config(config)
    try:
        preset = read_preset(path)
    except ConfigError as err:
        raise _fail(str(err)) from None
    trainer = preset.get("trainer")
    if not trainer:
        raise _fail(f"{path} has no 'trainer:' key")
    module = _trainer(trainer)
    preset = resolve_paths(preset, getattr(module, "PATH_KEYS", ()), Path(path).parent)  # maps beside the preset
    cls = module.Config
    if seeds is not None and seeds < 1:
        raise _fail(f"--seeds: {seeds} is not >= 1")
    if per_trial is not None and per_trial < 1:
        raise _fail(f"--per-trial: {per_trial} is not >= 1")
    try:
        fixed, axes = parse_grid(cls, items)
        if seeds is not None:
            fixed.append(f"{module.SWEEP_SEEDS}={seeds}")
        for key, values in axes.items():  # every value alone, so an error names its grid key
            for v in values:
                load_config(cls, preset, fixed + [f"{key}={_value(v)}"])
        # folded axes: one population varies them per learner
        for key, target in module.SWEEP_AXES.items():
            if key in axes:
                if any(f.split("=", 1)[0].strip() == target for f in fixed):
                    raise ConfigError(f"{key}: swept both as {key}=[...] and through {target}")
                fixed.append(f"{target}={_value(axes[key])}")
        group_axes = {k: v for k, v in axes.items() if k not in module.SWEEP_AXES}
    except ConfigError as err:
        raise _fail(f"{path.name}: {err}") from None
    groups, trials = [], []
    for combo in itertools.product(*group_axes.values()):
        values = dict(zip(group_axes, combo))
        overrides = fixed + [f"{k}={_value(v)}" for k, v in values.items()]
        try:
            cfg = load_config(cls, preset, overrides)
            if hasattr(module, "validate"):  # maps, sizes: checked before the sweep directory is made
                module.validate(cfg)
        except ConfigError as err:
            raise _fail(f"{path.name}: {err}") from None
        n, cell = module.sweep_population(cfg), getattr(cfg, module.SWEEP_SEEDS)
        k = per_trial or cell
        chunk = (k // cell) * cell if k >= cell else k  # whole cells, else a cell's seeds in parts
        g = len(groups)
        groups.append(dict(values=values, overrides=overrides, learners=n))
        for offset in range(0, n, chunk):
            count = min(chunk, n - offset)
            trial_overrides = overrides + module.sweep_slice(cfg, offset, count)
            try:
                load_config(cls, preset, trial_overrides)
            except ConfigError as err:
                raise _fail(f"{path.name}: trial of learners {offset}..{offset + count - 1}: {err}") from None
            trials.append(dict(id=f"t{len(trials):04d}", group=g, offset=offset, learners=count,
                               overrides=trial_overrides))
    if not trials:
        raise _fail(f"{path.name}: the grid makes no trials")
    return dict(config=str(path), name=path.stem, trainer=trainer, preset=preset, items=list(items),
                seeds=seeds, per_trial=per_trial, axes=axes, group_axes=list(group_axes),
                groups=groups, trials=trials)


def _trial_config(sweep: dict, trial: dict):
    module = _trainer(sweep["trainer"])
    return module, load_config(module.Config, sweep["preset"], trial["overrides"])


def _write_trial_dirs(root: Path, sweep: dict) -> None:
    from .runs import atomic_write_text

    for trial in sweep["trials"]:
        d = root / "trials" / trial["id"]
        if not (d / "config.yaml").is_file():
            _, cfg = _trial_config(sweep, trial)
            atomic_write_text(d / "config.yaml", f"# trainer: {sweep['trainer']}\n" + config_to_yaml(cfg))
            atomic_write_text(d / "trainer.txt", sweep["trainer"] + "\n")


def _finished(root: Path, trial: dict) -> bool:
    return (root / "trials" / trial["id"] / "results.json").is_file()


# ---------------------------------------------------------------------------------- one trial
def run_trial(trial_dir: str | Path, on_checkpoint=None, kill: str | None = None) -> dict:
    """Train one trial's run directory (resuming from its last checkpoint), output to ``train.log``.

    ``on_checkpoint(step)`` is called after each trainer checkpoint; ``kill`` (a trial id, the
    :data:`KILL_ENV` test hook) makes that trial's process exit once after its first checkpoint.
    Returns the trial's ``results.json``.
    """
    import torch

    from .runs import RunDir

    trial_dir = Path(trial_dir)
    run = RunDir.open(trial_dir)
    module = _trainer((trial_dir / "trainer.txt").read_text().strip())
    config = load_config(module.Config, read_preset(run.config_path))

    def hook(step: int) -> None:
        if kill == trial_dir.name and not (trial_dir / ".killed").exists():
            (trial_dir / ".killed").write_text(f"killed after the checkpoint at step {step}\n")
            os._exit(3)  # the worker process dies, as a preempted node would
        if on_checkpoint is not None:
            on_checkpoint(step)

    run.on_checkpoint = hook
    if getattr(config, "threads", None):
        torch.set_num_threads(int(config.threads))
    with open(trial_dir / "train.log", "a") as log, contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        print(f"\n--- {time.strftime('%Y-%m-%d %H:%M:%S')} pid {os.getpid()} host {socket.gethostname()}", flush=True)
        module.train(config, run)
    return json.loads((trial_dir / "results.json").read_text())


def _ray_trial(param: dict, root: str, cwd: str, kill: str | None) -> None:
    """Ray Tune's function trainable: one trial; its Ray checkpoints name our run directory."""
    import tempfile

    from ray import tune

    os.chdir(cwd)  # relative map paths, as on the driver (Tune starts trials in their own folder)
    trial_dir = Path(root) / "trials" / param["trial"]
    previous = tune.get_checkpoint()
    if previous is not None:  # a retry: the run directory the last Ray checkpoint points at
        with previous.as_directory() as d:
            trial_dir = Path(json.loads((Path(d) / "run.json").read_text())["run_dir"])

    def report(step: int) -> None:
        with tempfile.TemporaryDirectory() as d:
            (Path(d) / "run.json").write_text(json.dumps({"run_dir": str(trial_dir), "step": step}))
            tune.report({"step": step}, checkpoint=tune.Checkpoint.from_directory(d))

    results = run_trial(trial_dir, on_checkpoint=report, kill=kill)
    tune.report({"step": results.get("steps", 0), "done": 1})


# ---------------------------------------------------------------------------------- running
def _check_address(address: str) -> None:
    """A clear error before anything starts if ``HOST:PORT`` / ``ray://HOST:PORT`` does not answer."""
    if address == "auto":
        return
    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise _fail(f"--address {address!r}: expected local, auto, HOST:PORT or ray://HOST:PORT")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as err:
        raise _fail(f"--address {address}: no Ray cluster answers there ({err.strerror or err})") from None


def connect(address: str, workers: int | None) -> bool:
    """Ray for ``address`` (``local``: none, run in process). Returns whether Ray is used."""
    if address == "local" and not workers:
        return False
    try:
        import ray
        from ray import tune  # noqa: F401  (Tune's dependencies)
    except ImportError as err:
        if address == "local" and workers:
            raise _fail(f"--workers needs Ray (pip install 'fuzzyrl[ray]'): {err}") from None
        raise _fail(f"--address {address} needs Ray (pip install 'fuzzyrl[ray]'): {err}") from None
    if address != "local":
        _check_address(address)
    if ray.is_initialized():  # a notebook or test already connected this process
        return True
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            if address == "local":
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
            else:
                ray.init(address=address, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError) as err:
        raise _fail(f"--address {address}: cannot connect to Ray: {str(err).splitlines()[0]}") from None
    return True


def _run_local(root: Path, pending: list[dict], kill: str | None, bar) -> list[str]:
    for trial in pending:
        bar.set_postfix_str(trial["id"])
        run_trial(root / "trials" / trial["id"], kill=kill)
        bar.update()
    return []


def _run_ray(root: Path, pending: list[dict], kill: str | None, bar, cpus: float, gpus: float,
             max_failures: int) -> list[str]:
    import logging

    from ray import tune

    os.environ.setdefault("TUNE_WARN_EXCESSIVE_EXPERIMENT_CHECKPOINT_SYNC_THRESHOLD_S", "0")
    for name in ("ray.tune", "ray.train", "ray.air"):  # Tune's status lines; the bar is ours
        logging.getLogger(name).setLevel(logging.ERROR)

    attempt = 1 + sum(1 for _ in (root / "ray").glob("tune-*")) if (root / "ray").is_dir() else 1
    trainable = tune.with_parameters(_ray_trial, root=str(root.resolve()), cwd=os.getcwd(), kill=kill)
    resources = {"cpu": cpus, "gpu": gpus} if gpus else {"cpu": cpus}
    tuner = tune.Tuner(
        tune.with_resources(trainable, resources),
        param_space={"trial": tune.grid_search([t["id"] for t in pending])},
        tune_config=tune.TuneConfig(reuse_actors=True),  # a worker keeps torch and Warp loaded
        run_config=tune.RunConfig(
            name=f"tune-{attempt}", storage_path=str((root / "ray").resolve()), verbose=0, log_to_file=True,
            failure_config=tune.FailureConfig(max_failures=max_failures),
            checkpoint_config=tune.CheckpointConfig(num_to_keep=1)),
    )
    stop = threading.Event()

    def progress() -> None:  # tqdm over finished trials (results.json on disk)
        while not stop.wait(2.0):
            n = sum(_finished(root, t) for t in pending) + (bar.total - len(pending))
            if n != bar.n:
                bar.update(n - bar.n)

    watcher = threading.Thread(target=progress, daemon=True)
    watcher.start()
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            results = tuner.fit()
    finally:
        stop.set()
        watcher.join()
    bar.update(sum(_finished(root, t) for t in pending) + (bar.total - len(pending)) - bar.n)
    return [r.config["trial"] for r in results if r.error is not None]


def run_sweep(sweep: dict, root: Path, *, use_ray: bool, cpus: float = 1, gpus: float = 0,
              max_failures: int = 3) -> Path:
    """Run the unfinished trials of ``sweep`` under ``root``, then :func:`merge`. Returns ``root``."""
    from tqdm import tqdm

    _write_trial_dirs(root, sweep)
    pending = [t for t in sweep["trials"] if not _finished(root, t)]
    kill = os.environ.get(KILL_ENV)
    done = len(sweep["trials"]) - len(pending)
    where = "Ray" if use_ray else "this process"
    print(f"sweep directory: {root}\n{len(sweep['trials'])} trials ({done} finished), {len(pending)} to run in {where}")
    bar = tqdm(total=len(sweep["trials"]), initial=done, desc="sweep trials", unit="trial", file=sys.stderr)
    failed = []
    if pending:
        failed = (_run_ray(root, pending, kill, bar, cpus, gpus, max_failures) if use_ray
                  else _run_local(root, pending, kill, bar))
    bar.close()
    missing = [t["id"] for t in sweep["trials"] if not _finished(root, t)]
    if failed or missing:
        raise _fail(f"{len(missing)} trial(s) did not finish ({', '.join(missing[:8])}): see "
                    f"{root}/trials/<id>/train.log; continue with: fuzzyrl sweep --resume {root}")
    merge(sweep, root)
    return root


# ---------------------------------------------------------------------------------- merging
def _stats(values: list) -> dict:
    v = [float(x) for x in values if x is not None]
    if not v:
        return {"n": 0, "mean": None, "sd": None}
    mean = sum(v) / len(v)
    sd = math.sqrt(sum((x - mean) ** 2 for x in v) / (len(v) - 1)) if len(v) > 1 else 0.0
    return {"n": len(v), "mean": mean, "sd": sd}


def merge(sweep: dict, root: Path) -> list[dict]:
    """Every trial's per-learner rows into ``learners.csv``, a row per cell (mean ± sd over seeds)
    into ``sweep.csv`` / ``sweep.md``, and ``plots/sweep.png``. Returns the cell rows."""
    from .runs import atomic_write_text

    learners, cells = [], {}
    for trial in sweep["trials"]:
        module, cfg = _trial_config(sweep, trial)
        results = json.loads((root / "trials" / trial["id"] / "results.json").read_text())
        for row in module.sweep_rows(cfg, results):
            cell = {**sweep["groups"][trial["group"]]["values"], **row.pop("cell")}
            learners.append({**cell, "group": trial["group"], "trial": trial["id"], **row})
            cells.setdefault(json.dumps(cell, sort_keys=True), (cell, []))[1].append(row)
    all_cells = [c for c, _ in cells.values()]
    keys = [k for k in all_cells[0] if len({json.dumps(c[k]) for c in all_cells}) > 1] or list(all_cells[0])
    metrics = [k for k in learners[0] if k not in all_cells[0] and k not in ("group", "trial", "id")]
    table = []
    for cell, rows in cells.values():
        out = {k: cell[k] for k in keys}
        out["seeds"] = len(rows)
        for m in metrics:
            s = _stats([r[m] for r in rows])
            out.update({f"{m}_mean": s["mean"], f"{m}_sd": s["sd"], f"{m}_n": s["n"]})
        table.append(out)

    def csv_text(rows: list[dict]) -> str:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
        return buf.getvalue()

    atomic_write_text(root / "learners.csv", csv_text(learners))
    atomic_write_text(root / "sweep.csv", csv_text(table))

    def fmt(row, m):
        n = row[f"{m}_n"]
        return "-" if not n else f"{row[f'{m}_mean']:.3g} ± {row[f'{m}_sd']:.2g} (n={n})"

    lines = [f"# Sweep of {sweep['name']} (trainer {sweep['trainer']})", "",
             f"{len(table)} cells, {len(learners)} learners in {len(sweep['trials'])} trials; "
             f"grid: {' '.join(sweep['items']) or '(the config as it is)'}"
             + (f", --seeds {sweep['seeds']}" if sweep["seeds"] else ""), "",
             "mean ± sd over seeds (n: seeds with a value; true/false numbers are shares)", "",
             "| " + " | ".join(keys + ["seeds"] + metrics) + " |", "|" + "---|" * (len(keys) + 1 + len(metrics))]
    for row in table:
        lines.append("| " + " | ".join([str(row[k]) for k in keys] + [str(row["seeds"])] + [fmt(row, m) for m in metrics]) + " |")
    atomic_write_text(root / "sweep.md", "\n".join(lines) + "\n")
    module = _trainer(sweep["trainer"])
    _plot(root, keys, table, *module.SWEEP_METRIC)
    return table


def _plot(root: Path, keys: list[str], table: list[dict], metric: str, label: str) -> None:
    """``metric`` against the last swept key, one line per value of the others (P1 fig 12 for pm x pc)."""
    numeric = lambda v: isinstance(v, (int, float))  # noqa: E731  (bools count: 0 / 1)
    if not keys or not all(numeric(r[keys[-1]]) for r in table):
        return
    from .plots import save_curves

    x_key, line_keys = keys[-1], keys[:-1]
    curves, band = {}, {}
    for row in sorted(table, key=lambda r: float(r[x_key])):
        name = ", ".join(f"{k} {row[k]}" for k in line_keys) or metric
        xs, ys = curves.setdefault(name, ([], []))
        lo, hi = band.setdefault(name, ([], []))
        mean, sd = row[f"{metric}_mean"], row[f"{metric}_sd"]
        xs.append(float(row[x_key]))
        ys.append(float("nan") if mean is None else mean)
        lo.append(float("nan") if mean is None else mean - sd)
        hi.append(float("nan") if mean is None else mean + sd)
    save_curves(root / "plots" / "sweep.png", curves, x_key, label, title=f"sweep: {label} (mean ± sd over seeds)",
                band=band)
