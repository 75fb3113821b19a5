"""trainers/dogged.py on the walk task (configs/p3_walk.yaml): a short session end to end, with
the walk's tracking error in the results (the learning test is in tests/envs/test_p3_walk.py)."""

import json
from pathlib import Path

from fuzzyrl.config import load_config
from fuzzyrl.runs import RunDir
from fuzzyrl.trainers import dogged

ROOT = Path(__file__).resolve().parents[2]


def test_walk_session_smoke(tmp_path):
    cfg = load_config(dogged.Config, ROOT / "configs/p3_walk.yaml",
                      ["runs=2", "session_steps=240", "eval_episodes=1", "dogged.learner.capacity=100",
                       "task.max_steps=120", "task.walk.segment_steps=60", "plots=false", "log_every=60"])
    run = RunDir.create("walk", root=tmp_path)
    s = dogged.train(cfg, run)
    assert s["task"] == "walk" and s["session_steps"] == 240
    et, el = s["eval_teacher"], s["eval_learner"]
    assert et["tracking"]["n"] == 2 and et["tracking"]["mean"] < 0.06  # the teacher follows the joystick
    assert el["tracking"]["n"] == 2 and et["success_rate"] == 1.0
    assert et["roughness"]["n"] == 2 and el["roughness"]["mean"] < et["roughness"]["mean"]
    assert "walk tracking error" in (run.path / "results.md").read_text()
    assert json.loads((run.path / "results.json").read_text())["eval_learner"]["tracking"]["n"] == 2
