"""trainers/dogged.py: the approach skill learned from the scripted teacher (a learning test),
the trap demonstration curve, the key-toggled teacher through stdin, roughness, bad config."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from fuzzyrl.config import ConfigError, load_config
from fuzzyrl.runs import RunDir
from fuzzyrl.trainers import dogged

ROOT = Path(__file__).resolve().parents[2]


def test_approach_learned_from_the_scripted_teacher(tmp_path):
    # 4 robots, one 10 s demonstration each (300 steps), then the teacher only on request for 10 s more;
    # the learner alone must then reach and stop at the ball in >= 75 % of 8 fresh episodes,
    # within at most 3 demonstrations per robot (fixed seed)
    cfg = load_config(dogged.Config, ROOT / "configs/p3_approach.yaml",
                      ["runs=4", "session_steps=600", "eval_episodes=2", "dogged.learner.capacity=300",
                       "task.max_steps=450", "plots=false", "log_every=100"])
    s = dogged.train(cfg, RunDir.create("t", root=tmp_path))
    assert s["eval_learner"]["success_rate"] >= 0.75, s["eval_learner"]
    assert s["demonstrations"]["mean"] <= 3.0
    assert s["eval_teacher"]["success_rate"] == 1.0
    assert s["eval_learner"]["control_fractions"]["learner"] > 0.5
    assert s["control_fractions"]["teacher"] == pytest.approx(s["teacher_seconds"]["mean"] / 20.0, abs=1e-6)
    rows = (tmp_path / next(os.walk(tmp_path))[1][0] / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("step,session_minutes,teacher_seconds") and len(rows) == 7


def test_trap_curve_smoke(tmp_path):
    cfg = load_config(dogged.Config, ROOT / "configs/p3_trap.yaml",
                      ["runs=2", "eval_after_demos=[1,2]", "eval_episodes=4", "dogged.learner.capacity=100"])
    run = RunDir.create("trap", root=tmp_path)
    s = dogged.train(cfg, run)
    assert [c["demos"] for c in s["curve"]] == [1, 2]
    assert s["eval_teacher"]["success_rate"] == 1.0
    assert json.loads((run.path / "results.json").read_text())["task"] == "trap"
    assert "demonstration" in (run.path / "results.md").read_text()


def test_roughness_hand_value():
    # a = [0, 1, 0, 1] (one output): second differences -2, 2 -> mean square 4
    a = torch.tensor([0.0, 1.0, 0.0, 1.0]).view(4, 1, 1)
    alive = torch.ones(4, 1, dtype=torch.bool)
    assert dogged.roughness(a, alive).tolist() == [4.0]
    alive[3] = False  # only one full triple left: (0, 1, 0) -> 4
    assert dogged.roughness(a, alive).tolist() == [4.0]
    alive[1] = False
    assert torch.isnan(dogged.roughness(a, alive)).all()


def test_keys_toggle_presence_through_stdin(tmp_path):
    # one key per step from the pipe: '..t' removes the teacher at step 2, the next 't' at step 5 calls it back
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "fuzzyrl.cli", "train", "--runs", str(tmp_path), str(ROOT / "configs/p3_approach.yaml"),
           "presence.mode=keys", "runs=2", "session_steps=12", "eval_episodes=1", "task.max_steps=20",
           "dogged.learner.capacity=20", "plots=false", "log_every=1"]
    p = subprocess.run(cmd, input="..t..t....q", capture_output=True, text=True, env=env, timeout=300, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stderr.count("[dogged] teacher absent") == 1 and p.stderr.count("[dogged] teacher present") == 1
    run = next(d for d in tmp_path.iterdir() if d.is_dir())
    rows = (run / "metrics.csv").read_text().splitlines()[1:]
    teacher = [float(r.split(",")[2]) for r in rows]  # cumulative teacher seconds, robot mean
    dt = 1 / 30
    # present on steps 0-2, absent 3-5, present 6-10; 'q' read after step 10 ends the session at 11 steps
    assert len(rows) == 11
    assert [round(v / dt) for v in teacher] == [1, 2, 3, 3, 3, 3, 4, 5, 6, 7, 8]


@pytest.mark.parametrize("override, match", [
    (["eval_after_demos=[2,1]"], "eval_after_demos"),
    (["task.name=approach", "eval_after_demos=[1]"], "eval_after_demos"),
    (["runs=0"], "runs"),
    (["presence.mode=maybe"], "mode"),
    (["dogged.learner.capacity=0"], "capacity"),
    (["task.bogus=1"], "bogus"),
])
def test_bad_config(override, match):
    with pytest.raises(ConfigError, match=match):
        load_config(dogged.Config, ROOT / "configs/p3_trap.yaml", override)
