"""PPO, fuzzy actor vs MLP actor, over seeds: the README's PPO tables and learning curves.

Each (actor, seed) is one ``fuzzyrl train configs/ppo_<task>_<actor>.yaml seed=K`` run, one at a
time (``OMP_NUM_THREADS=1``, ``threads: 1``), in ``RUNS/<task>/<actor>_s<K>/``; a run that already
has its ``results.json`` is not run again, so an interrupted comparison goes on where it stopped.
Then the runs are read back (``metrics.csv``, ``results.json``) and the baselines evaluated on
the deterministic evaluation's starts (``eval_envs`` robots, seed + 1): uniform random actions
and, for soccer, P0's scripted attacker FSM. Written: ``OUT.md`` (the table), ``OUT.json``
(every number), ``OUT_return.png`` and ``OUT_success.png`` (mean and range over seeds per frames),
``OUT`` = ``benchmarks/results/ppo_<task>_<date>`` unless ``--out`` says otherwise.

Tasks: ``escape`` (``configs/ppo_escape_*.yaml``: Hoffmann's benchmark from random starts,
success = escaped), ``soccer`` (``configs/ppo_soccer_*.yaml``: primitive level, success = the
target goal fell).

    python benchmarks/ppo_compare.py escape [--seeds 0,1,2,3,4] [--actors fuzzy,mlp]
    python benchmarks/ppo_compare.py soccer --seeds 0,1,2
    python benchmarks/ppo_compare.py escape --collect      # tables from existing runs only
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from machine import cpu_name, load  # noqa: E402

TASKS = {
    "escape": dict(success="escape_rate", train_success="escapes", what="escaped"),
    "soccer": dict(success="scored_rate", train_success="goals", what="scored"),
}
"""per task: the evaluation's success rate key and the metrics.csv column counting successes"""


def config_path(task: str, actor: str) -> Path:
    return ROOT / "configs" / f"ppo_{task}_{actor}.yaml"


def run_dir(runs: Path, task: str, actor: str, seed: int) -> Path | None:
    """The finished run of (actor, seed), or None."""
    done = sorted((runs / task / f"{actor}_s{seed}").glob("*/results.json"))
    return done[-1].parent if done else None


def train(runs: Path, task: str, actor: str, seed: int) -> Path:
    """One training run through the CLI (skipped when it has finished before)."""
    found = run_dir(runs, task, actor, seed)
    if found is not None:
        return found
    parent = runs / task / f"{actor}_s{seed}"
    parent.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "fuzzyrl.cli", "train", str(config_path(task, actor)), f"seed={seed}",
           "--runs", str(parent)]
    print(f"{time.strftime('%H:%M:%S')} {task} {actor} seed {seed} (load {load()})", flush=True)
    with open(parent / "train.log", "w") as log:
        subprocess.run(cmd, check=True, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                       env={**os.environ, "OMP_NUM_THREADS": "1"})
    found = run_dir(runs, task, actor, seed)
    if found is None:
        raise RuntimeError(f"{parent}: the run wrote no results.json (see train.log there)")
    return found


def read_run(path: Path, train_success: str) -> dict:
    rows = list(csv.DictReader(open(path / "metrics.csv")))
    summary = json.loads((path / "results.json").read_text())
    frames = [int(r["frames"]) for r in rows]
    ret = [float(r["return_mean"]) for r in rows]
    share = [int(r[train_success]) / max(int(r["episodes"]), 1) for r in rows]
    return dict(path=str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path), frames=frames,
                ret=ret, share=share, summary=summary)


def baselines(task: str, actors: list[str]) -> dict:
    """Uniform random actions (and, soccer, the scripted attacker FSM) on the evaluation's starts."""
    from fuzzyrl.config import load_config
    from fuzzyrl.trainers import ppo

    config = load_config(ppo.Config, str(config_path(task, actors[0])))
    torch.manual_seed(config.seed)
    env = ppo.make_env(config, config.eval_envs, config.seed + 1)
    out = {"random": ppo.evaluate_policy(config, env, None)}
    if task == "soccer":
        from fuzzyrl.envs.legged.behaviours import AttackerFSM

        env = ppo.make_env(config, config.eval_envs, config.seed + 1)
        env.reset()
        fsm = AttackerFSM(env.base_env.sim).run(max_steps=config.episode_steps)
        scored = fsm["scored"]
        out["scripted (P0 attacker FSM)"] = dict(
            episodes=int(scored.numel()), scored_rate=float(scored.float().mean()),
            own_goal_rate=float(fsm["own_goal"].float().mean()),
            goal_steps=float(fsm["steps"][scored].float().mean()) if bool(scored.any()) else math.nan)
    return out


def _ms(values: list[float], fmt: str = "{:.2f}") -> str:
    """'mean ± sd' over seeds (sd with n - 1; just the value for one seed)."""
    v = [x for x in values if not math.isnan(x)]
    if not v:
        return "-"
    t = torch.tensor(v, dtype=torch.float64)
    return fmt.format(float(t.mean())) + ("" if len(v) == 1 else " ± " + fmt.format(float(t.std())))


def _at(run: dict, frac: float) -> float:
    """Training return of the iteration at ``frac`` of the run's frames."""
    i = max(0, min(len(run["frames"]) - 1, round(frac * len(run["frames"])) - 1))
    return run["ret"][i]


def _half(rs: list[dict]) -> str:
    """Frames until a training batch's success share first reached 50 %: the median over the seeds
    that got there, and how many did."""
    hit = [next((f for f, v in zip(r["frames"], r["share"]) if v >= 0.5), None) for r in rs]
    got = sorted(f for f in hit if f is not None)
    if not got:
        return f"never (0/{len(rs)})"
    return f"{got[len(got) // 2] // 1000} k ({len(got)}/{len(rs)})"


def table(task: str, runs: dict[str, list[dict]], base: dict) -> str:
    spec = TASKS[task]
    any_run = next(iter(runs.values()))[0]
    frames = any_run["summary"]["frames"]
    lines = [f"| actor | parameters | return at {frames // 5 // 1000} k frames | at {frames // 2 // 1000} k "
             f"| last 5 iterations | {spec['what']} in the last 5 iterations | frames to 50 % {spec['what']} "
             f"| deterministic evaluation: return "
             f"| {spec['what']} | " + ("collided | steps to escape" if task == "escape" else "own goals | ball reached")
             + " | wall per run |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for actor, rs in runs.items():
        ev = [r["summary"]["evaluation"] for r in rs]
        last = [sum(r["ret"][-5:]) / len(r["ret"][-5:]) for r in rs]
        share = [sum(r["share"][-5:]) / len(r["share"][-5:]) for r in rs]
        pct = "{:.0%}"
        extra = ([_ms([e["collision_rate"] for e in ev], pct), _ms([e["escape_steps"] for e in ev], "{:.0f}")]
                 if task == "escape" else
                 [_ms([e["own_goal_rate"] for e in ev], pct), _ms([e["ball_reached_rate"] for e in ev], pct)])
        cells = [f"{actor} ({len(rs)} seeds)", str(rs[0]["summary"]["parameters"]), _ms([_at(r, 0.2) for r in rs]),
                 _ms([_at(r, 0.5) for r in rs]), _ms(last), _ms(share, pct), _half(rs), _ms([e["return_mean"] for e in ev]),
                 _ms([e[spec["success"]] for e in ev], pct), *extra,
                 _ms([r["summary"]["wall_s"] for r in rs], "{:.0f}") + " s"]
        lines.append("| " + " | ".join(cells) + " |")
    for name, ev in base.items():
        if task == "escape":
            extra = [f"{ev['collision_rate']:.0%}", "-" if math.isnan(ev["escape_steps"]) else f"{ev['escape_steps']:.0f}"]
        else:
            extra = [f"{ev['own_goal_rate']:.0%}", f"{ev['ball_reached_rate']:.0%}" if "ball_reached_rate" in ev else "-"]
        ret = f"{ev['return_mean']:.2f}" if "return_mean" in ev else "-"
        lines.append("| " + " | ".join([name, "-", "-", "-", "-", "-", "-", ret, f"{ev[spec['success']]:.0%}", *extra, "-"]) + " |")
    return "\n".join(lines) + "\n"


def plots(out: Path, task: str, runs: dict[str, list[dict]]) -> list[Path]:
    from fuzzyrl.plots import save_curves

    paths = []
    for key, ylabel, name in (("ret", "mean return of the episodes ended in the batch", "return"),
                              ("share", f"share of the batch's episodes that {TASKS[task]['what']}", "success")):
        curves, band = {}, {}
        for actor, rs in runs.items():
            n = min(len(r[key]) for r in rs)
            y = torch.tensor([r[key][:n] for r in rs], dtype=torch.float64)  # [seeds, iterations]
            x = rs[0]["frames"][:n]
            label = f"{actor} ({len(rs)} seeds)"
            curves[label] = (x, y.mean(0).tolist())
            band[label] = (y.amin(0).tolist(), y.amax(0).tolist())
        paths.append(save_curves(Path(f"{out}_{name}.png"), curves, "frames", ylabel,
                                 title=f"PPO {task}: mean over seeds, band = min..max", band=band))
    return paths


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("task", choices=sorted(TASKS))
    ap.add_argument("--seeds", default=None, help="comma-separated (default: 0..4 escape, 0..2 soccer)")
    ap.add_argument("--actors", default="fuzzy,mlp")
    ap.add_argument("--runs", default=str(ROOT / "runs" / "ppo_compare"), help="parent of the run directories")
    ap.add_argument("--out", default=None, help="output prefix (default benchmarks/results/ppo_<task>_<date>)")
    ap.add_argument("--collect", action="store_true", help="read finished runs only, train nothing")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in (args.seeds or ("0,1,2,3,4" if args.task == "escape" else "0,1,2")).split(",")]
    actors = args.actors.split(",")
    for a in actors:
        if not config_path(args.task, a).is_file():
            raise SystemExit(f"--actors: no config {config_path(args.task, a).relative_to(ROOT)}")
    runs_root = Path(args.runs)
    out = Path(args.out or ROOT / "benchmarks" / "results" / f"ppo_{args.task}_{time.strftime('%Y-%m-%d')}")
    torch.set_num_threads(1)
    runs = {}
    for actor in actors:
        rs = []
        for s in seeds:
            path = run_dir(runs_root, args.task, actor, s) if args.collect else train(runs_root, args.task, actor, s)
            if path is not None:
                rs.append(read_run(path, TASKS[args.task]["train_success"]))
        if rs:
            runs[actor] = rs
    if not runs:
        raise SystemExit(f"no finished runs under {runs_root / args.task}")
    base = baselines(args.task, actors)
    text = table(args.task, runs, base)
    out.parent.mkdir(parents=True, exist_ok=True)
    pngs = plots(out, args.task, runs)
    head = (f"PPO {args.task}: `python benchmarks/ppo_compare.py {args.task} --seeds {','.join(map(str, seeds))} "
            f"--actors {','.join(actors)}` (a seed without a finished run is left out) "
            f"({time.strftime('%Y-%m-%d')}, {cpu_name()}, load {load()} at the end)\n\n")
    from fuzzyrl.runs import atomic_write_text

    atomic_write_text(Path(f"{out}.md"), head + text)
    result = {"task": args.task, "seeds": seeds, "baselines": base, "load_at_end": load(), "cpu": cpu_name(),
              "runs": {a: [{k: r[k] for k in ("path", "frames", "ret", "share", "summary")} for r in rs]
                       for a, rs in runs.items()}}
    atomic_write_text(Path(f"{out}.json"), json.dumps(result, indent=1, default=float))
    print(head + text + "\n" + "\n".join(str(p) for p in pngs))
    return result


if __name__ == "__main__":
    main()
