"""P4 end to end (trainers/ensemble_tbf.py): learning in the room, batched == per-run on the
simulator, resume == uninterrupted, frozen evaluation in the unseen room.

The learning test: 8 runs in P4's room with experiment 2's config (eq 19, noise on); >= 7 of 8
(80 %) learn by P4's criterion, 10 simulated minutes without a mistake, within BUDGET simulated
minutes (at the 0.25-1.2 m band, the default since 2026-12-22: runs 0-7 of experiment 2 all
learn, in 8.1-26.8 min, benchmarks/results/p4_band_2026-12-22.md; at the earlier 0.3-1.0 m band
also 8 of 8, measured 2026-12-13). About 4 min on one core; deterministic, as every run is keyed.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from fuzzyrl.config import load_config
from fuzzyrl.runs import RunDir, load_checkpoint
from fuzzyrl.trainers import ensemble_tbf as tbf

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "p4_eq19.yaml"
BUDGET = 90.0  # simulated minutes per run


def _config(**kw) -> tbf.Config:
    over = [f"{k}={json.dumps(v) if isinstance(v, list) else v}" for k, v in kw.items()]
    return load_config(tbf.Config, CONFIG, ["log_every=100000", "checkpoint_every=100000", "plots=false", *over])


def _train(tmp_path, name="run", **kw):
    config = _config(**kw)
    run = RunDir.create(name, root=tmp_path)
    return config, run, tbf.train(config, run)


def test_learns_by_p4_criterion(tmp_path):
    _, run, summary = _train(tmp_path, runs=8, max_minutes=BUDGET, plots="true")
    assert summary["learned"] >= 7, summary  # >= 80 % of 8 runs: 10 minutes without a mistake
    for name in ("learning_time_hist", "cumulative_mistakes", "trajectory_last_laps", "categories"):
        assert (run.path / "plots" / f"{name}.png").is_file(), name
    assert (run.path / "results.md").read_text().count("learning time [simulated min]") == 1
    steps = summary["steps"] * 8 * 100  # learner-steps: steps x runs x learners per run
    assert summary["learning_wall_s"] > 0
    assert summary["learner_steps_per_s"] * summary["learning_wall_s"] <= steps * 1.0001
    assert "learner-steps/s (cpu)" in (run.path / "results.md").read_text()


def test_batched_run_equals_run_alone(tmp_path):
    # run 2 of a batch of 3 and run 2 alone (first_run=2): the same path, mistakes and tables
    _, run3, _ = _train(tmp_path, "b3", runs=3, max_minutes=1.0, trajectory_runs=3)
    _, run1, _ = _train(tmp_path, "b1", runs=1, first_run=2, max_minutes=1.0, trajectory_runs=1)
    s3, s1 = load_checkpoint(run3.checkpoint_path()), load_checkpoint(run1.checkpoint_path())
    assert torch.equal(s3["trajectory"][:, 2], s1["trajectory"][:, 0])
    for key in ("q", "gate", "policy", "mistakes", "art.prototypes", "art.count"):
        assert torch.equal(s3["learner"][key][2], s1["learner"][key][0]), key


def test_resume_equals_uninterrupted(tmp_path):
    _, full, _ = _train(tmp_path, "full", runs=2, max_minutes=1.0)
    cut = _config(runs=2, max_minutes=0.5)
    run = RunDir.create("cut", root=tmp_path)
    tbf.train(cut, run)  # stops at 100 steps with a checkpoint, as if killed there
    tbf.train(_config(runs=2, max_minutes=1.0), run)  # resumes from step 100
    a, b = load_checkpoint(full.checkpoint_path()), load_checkpoint(run.checkpoint_path())
    assert a["step"] == b["step"] == 200
    assert torch.equal(a["trajectory"], b["trajectory"])
    assert torch.equal(a["trajectory_mistake"], b["trajectory_mistake"])
    for key, value in a["driver"].items():  # backing-up state, incl. the escalation counter
        assert torch.equal(value, b["driver"][key]), key
    for key, value in a["learner"].items():
        assert torch.equal(value, b["learner"][key]), key


def test_frozen_evaluation_in_unseen_room(tmp_path):
    config, run, _ = _train(tmp_path, runs=2, max_minutes=2.0)
    before = load_checkpoint(run.checkpoint_path())["learner"]
    result = tbf.evaluate(run, _config(runs=2, max_minutes=2.0, eval_minutes=0.5), map="p4_room_unseen")
    assert result["map"] == "p4_room_unseen" and result["runs"] == 2
    assert result["clean_runs"] == sum(m == 0 for m in result["per_run_mistakes"])
    assert (run.path / "plots" / "eval_p4_room_unseen.png").is_file()
    after = load_checkpoint(run.checkpoint_path())["learner"]
    assert all(torch.equal(before[k], after[k]) for k in before)  # evaluation never writes the learner


def test_config_errors_name_the_key():
    from fuzzyrl.config import ConfigError

    with pytest.raises(ConfigError, match="scaling"):
        _config(scaling="eq20")
    with pytest.raises(ConfigError, match="ensemble.subset"):
        _config(**{"ensemble.learners": 10, "ensemble.subset": 20})
    with pytest.raises(ConfigError, match="backup_steps"):
        _config(backup_steps=0)
    with pytest.raises(ConfigError, match="backup_escalate"):
        _config(backup_steps=50, backup_escalate=5)  # 300 steps back: more than the path keeps


class _PoseLog:
    def __init__(self):
        self.poses = []

    def set_pose(self, pose, mask):
        self.poses.append(pose[:, 0].tolist())


def _drive(drv, sim, config, poses, fail_last, t0):
    """Forward steps from ``poses`` (x values), a mistake on the last one if ``fail_last``."""
    one = torch.ones(1, dtype=torch.bool)
    for i, x in enumerate(poses):
        drv.before_step(torch.tensor([[float(x), 0.0, 0.0]]), one)
        mistake = torch.tensor([fail_last and i == len(poses) - 1])
        drv.after_step(t0 + i, mistake, one, one, sim, config)
    t = t0 + len(poses)
    while bool(drv.backing.any()):  # waits as long as backing up takes
        drv.after_step(t, torch.zeros(1, dtype=torch.bool), torch.zeros(1, dtype=torch.bool), one, sim, config)
        t += 1
    return t


@pytest.mark.parametrize("escalate", [0, 2])
def test_backing_up_pops_the_path_and_escalates_on_repeats(escalate):
    config, sim = _config(runs=1, backup_steps=10, backup_escalate=escalate), _PoseLog()
    drv = tbf.Driver(1)
    t = _drive(drv, sim, config, range(30), True, 0)  # 30 clean steps, then a mistake: back 10 steps
    assert sim.poses[-1] == [20.0]
    t = _drive(drv, sim, config, range(100, 105), True, t)  # fails again 5 steps after the restart
    assert sim.poses[-1] == ([5.0] if escalate else [15.0])  # the path is a stack; escalated: 20 back
    t = _drive(drv, sim, config, range(200, 203), True, t)
    assert sim.poses[-1] == ([0.0] if escalate else [8.0])  # escalated: 30 back, capped by the 8 left
    assert int(drv.repeats[0]) == 2
    _drive(drv, sim, config, range(300, 340), True, t)  # a long clean stretch resets the escalation
    assert int(drv.repeats[0]) == 0 and sim.poses[-1] == [330.0]
