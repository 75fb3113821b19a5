"""Kill -9 and resume, for every trainer: the resumed run ends byte-identical to an uninterrupted one.

Each case runs the CLI in subprocesses from a scratch working directory (so configs and maps must
resolve from anywhere): an uninterrupted run A and, side by side, a run B that is sent SIGKILL
soon after its first checkpoint appears (once ``metrics.csv`` has grown past it, so there are rows
to drop); then ``fuzzyrl train --resume B``. Every file of A and B must then be equal byte for
byte, except what holds wall time by design (named in ``WALL`` per trainer: those files are
compared with the wall-time fields removed, never skipped).
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}

# trainer: (config, overrides, the checkpoint whose appearance triggers the kill)
CASES = {
    "online_fcs": ("p1_smoke", ["steps=900", "seeds=2", "checkpoint_every=300", "log_every=50", "export=false",
                                "trajectory_learners=2"], "last.pt"),
    "ensemble_tbf": ("p4_eq19", ["runs=2", "max_minutes=3.0", "learned_minutes=10", "checkpoint_every=200",
                                 "log_every=20", "plots=false", "eval_maps=[]"], "last.pt"),
    "q_teaching": ("p2_one_step", ["learners=2", "trials_per_play=1", "max_steps=400", "fail_steps=300",
                                   "plots=false"], "last.pt"),
    "ppo": ("ppo_wheeled_fuzzy", ["iterations=3", "num_envs=4", "episode_steps=32", "minibatch=64", "eval_envs=4",
                                  "checkpoint_every=1"], "last.pt"),
    "approach_ball": ("p0_smoke", ["fuzzy_q.stage_episodes=[1,1,1]", "fuzzy_q.steps=20", "ga.population=6",
                                   "ga.generations=6", "ga.trials=3", "checkpoint_every=1", "compare_increments=false",
                                   "fsm_fields=8", "fsm_steps=100", "plots=false"], "ga_main.pt"),
    "dogged": ("p3_approach", ["runs=2", "session_steps=300", "eval_episodes=1", "task.max_steps=200",
                               "log_every=20", "checkpoint_every=100", "plots=false"], "session.pt"),
}

# files that hold wall-clock time by design, and the fields that hold it (compared without them)
WALL = {
    "approach_ball": {"results.json": ["wall_s"], "checkpoints/ga_main.pt": ["wall"], "results.md": ["wall"]},
    "ppo": {"metrics.csv": ["wall_s"], "results.json": ["wall_s"], "checkpoints/last.pt": ["wall_s"],
            "results.md": ["wall"], "logs/ppo/scalars/wall_s.csv": None},  # None: a wall-time series
    "dogged": {"results.json": ["wall_seconds_session"], "checkpoints/session.pt": ["wall_s"]},
    "ensemble_tbf": {"results.json": ["learning_wall_s", "learner_steps_per_s"], "results.md": ["wall"]},
}


def _cli(*args, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "fuzzyrl.cli", *args], cwd=cwd, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen, what: str, timeout: float = 170) -> str:
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, f"{what} failed ({proc.returncode}):\n{out[-2000:]}\n{err[-3000:]}"
    return out


def _only_run(root: Path) -> Path:
    runs = [p for p in root.iterdir() if p.is_dir()]
    assert len(runs) == 1, runs
    return runs[0]


def _kill_after_checkpoint(proc: subprocess.Popen, root: Path, checkpoint: str, timeout: float = 170) -> Path:
    """SIGKILL ``proc`` once ``checkpoint`` exists and metrics.csv has grown past it (or 1 s later)."""
    t0 = time.monotonic()
    run = ck = None
    while time.monotonic() - t0 < timeout:
        assert proc.poll() is None, f"finished before the kill:\n{proc.communicate()[1][-3000:]}"
        if run is None and root.is_dir() and any(root.iterdir()):
            run = _only_run(root)
        if run is not None and (run / "checkpoints" / checkpoint).is_file():
            ck = run / "checkpoints" / checkpoint
            break
        time.sleep(0.005)
    assert ck is not None, "no checkpoint within the time limit"
    metrics = run / "metrics.csv"
    size = metrics.stat().st_size if metrics.is_file() else 0
    seen = time.monotonic()
    while time.monotonic() - seen < 1.0 and proc.poll() is None:
        if metrics.is_file() and metrics.stat().st_size > size:
            break
        time.sleep(0.002)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    assert proc.returncode == -signal.SIGKILL, f"the run ended by itself ({proc.returncode}) before the kill"
    assert not (run / "results.json").exists(), "the run had finished: nothing was resumed"
    return run


def _files(run: Path) -> dict[str, Path]:
    return {str(p.relative_to(run)): p for p in sorted(run.rglob("*")) if p.is_file()}


def _without(path: Path, rel: str, fields) -> object:
    """``path``'s content with the wall-time ``fields`` removed (parsed by type)."""
    if rel.endswith(".json"):
        def strip(x):
            if isinstance(x, dict):
                return {k: strip(v) for k, v in x.items() if k not in fields}
            return [strip(v) for v in x] if isinstance(x, list) else x
        return strip(json.loads(path.read_text()))
    if rel.endswith(".md"):  # the "N s wall" phrase and the last cell of tables headed "... | wall [s] |"
        out, masked = [], False
        for line in path.read_text().splitlines():
            line = re.sub(r"[0-9.]+ s wall", "? s wall", line)
            line = re.sub(r"[0-9.e+]+ learner-steps/s", "? learner-steps/s", line)
            if line.startswith("|"):
                masked = masked or line.rstrip(" |").endswith("wall [s]")
                if masked and not line.startswith("|---"):
                    line = line.rstrip(" |").rsplit("|", 1)[0] + "| ? |"
            else:
                masked = False
            out.append(line)
        return out
    if rel.endswith(".csv"):
        rows = list(csv.DictReader(io.StringIO(path.read_text())))
        return [{k: v for k, v in r.items() if k not in fields} for r in rows]
    state = torch.load(path, weights_only=True)
    buf = io.BytesIO()
    torch.save({k: v for k, v in state.items() if k not in fields}, buf)
    return buf.getvalue()


@pytest.mark.parametrize("trainer", list(CASES))
def test_killed_and_resumed_equals_uninterrupted(trainer, tmp_path):
    config, overrides, checkpoint = CASES[trainer]
    work = tmp_path / "cwd"  # not the repository: presets and their maps must resolve from anywhere
    work.mkdir()
    a = _cli("train", config, *overrides, "--runs", str(tmp_path / "a"), cwd=work)
    b = _cli("train", config, *overrides, "--runs", str(tmp_path / "b"), cwd=work)
    run_b = _kill_after_checkpoint(b, tmp_path / "b", checkpoint)
    _finish(a, f"uninterrupted {trainer}")
    out = _finish(_cli("train", "--resume", str(run_b), cwd=work), f"resumed {trainer}")
    assert "resumed" in out, out[-500:]
    run_a = _only_run(tmp_path / "a")
    fa, fb = _files(run_a), _files(run_b)
    assert sorted(fa) == sorted(fb)
    assert not [f for f in fb if f.endswith(".tmp")]
    assert "metrics.csv" in fa and "results.json" in fa
    wall = WALL.get(trainer, {})
    for rel in fa:
        if rel in wall:
            if wall[rel] is None:
                continue
            assert _without(fa[rel], rel, wall[rel]) == _without(fb[rel], rel, wall[rel]), rel
        else:
            assert fa[rel].read_bytes() == fb[rel].read_bytes(), f"{trainer}: {rel} differs after the resume"


@pytest.mark.parametrize("trainer, config", [
    ("online_fcs", "maps: [p1_complex]\nseeds: 1\nsteps: 120\nlog_every: 40\ncheckpoint_every: 1000\nplots: false\n"
                   "export: false\n"),
    ("ensemble_tbf", "runs: 1\nmax_minutes: 0.5\nlog_every: 20\ncheckpoint_every: 1000\nplots: false\n"),
], ids=["online_fcs", "ensemble_tbf"])
def test_a_kill_before_the_first_checkpoint_restarts_metrics_clean(trainer, config, tmp_path, capsys):
    from fuzzyrl.cli import main

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text(config)
    (run / "trainer.txt").write_text(trainer + "\n")
    (run / "metrics.csv").write_text("step,stale\n40,1\n80,1\n")  # rows of the killed attempt
    assert main(["train", "--resume", str(run)]) == 0
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert "stale" not in rows[0] and [int(r["step"]) for r in rows] == sorted({int(r["step"]) for r in rows})
    assert int(rows[0]["step"]) == 20 if trainer == "ensemble_tbf" else int(rows[0]["step"]) == 40
