"""The P1 trainer through the CLI: train, resume (same result as uninterrupted), eval, export."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

pytest.importorskip("warp")
ROOT = Path(__file__).resolve().parents[2]


def cli(*args):
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-m", "fuzzyrl.cli", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"fuzzyrl {' '.join(args)}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def run_dir(out: str) -> Path:
    return Path(next(line for line in out.splitlines() if line.startswith("run directory:")).split(": ", 1)[1])


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    out = cli("train", "configs/p1_smoke.yaml", "steps=600", "seeds=3", "checkpoint_every=300",
              "eval_maps=[configs/maps/p1_right_turn.json]", "eval_starts=2", "eval_steps=300", "--runs", str(root))
    return root, run_dir(out)


def test_train_writes_a_complete_run(trained):
    _, run = trained
    for name in ("config.yaml", "metrics.csv", "results.json", "results.md", "trials.json", "checkpoints/last.pt",
                 "plots/learning_curve.png", "plots/surfaces_obstacle_avoidance.png", "plots/trajectories_learning.png"):
        assert (run / name).is_file(), name
    for pattern in ("policy/hflc_learner*.pt", "policy/hflc_learner*.pt2", "policy/obstacle_avoidance_learner*.fll"):
        assert list(run.glob(pattern)), pattern
    res = json.loads((run / "results.json").read_text())
    assert res["learners_total"] == 3 and res["steps"] == 600
    (ev,) = [v for k, v in res["evaluation"].items() if k.endswith("configs/maps/p1_right_turn.json")]  # recorded absolute
    # no learner escaped in 600 steps, so all three are evaluated, from 2 starts each
    assert res["success_rate"] == 0.0 and ev["learner_ids"] == [0, 1, 2] and ev["runs"] == 6
    assert [x["escape_minutes"] for x in res["learners"]] == [None, None, None]  # never escaped: null, not -0.0017
    # half-learned rule bases crash in the turn (fixed seeds; measured): no run succeeds
    assert ev["collision_rate"] == 1.0 and ev["success_rate"] == 0.0
    rows = (run / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("step,") and len(rows) >= 2


def test_resume_gives_the_uninterrupted_result(trained, tmp_path):
    _, full = trained
    part = run_dir(cli("train", "configs/p1_smoke.yaml", "steps=300", "seeds=3", "checkpoint_every=300",
                       "eval_maps=[]", "--runs", str(tmp_path)))
    # a finished run is continued only with --extend, which may raise its step budget
    refused = subprocess.run([sys.executable, "-m", "fuzzyrl.cli", "train", "--resume", str(part), "steps=600"],
                             cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert refused.returncode == 2 and "Traceback" not in refused.stderr
    assert "steps: 600 differs from the run's 300" in refused.stderr, refused.stderr
    cli("train", "--resume", str(part), "--extend", "steps=600")
    assert "steps: 600" in (part / "config.yaml").read_text()
    a = torch.load(full / "checkpoints/last.pt", weights_only=True)["learner"]
    b = torch.load(part / "checkpoints/last.pt", weights_only=True)["learner"]
    assert torch.equal(a["consequents"], b["consequents"])
    assert torch.equal(a["generations"], b["generations"]) and a["steps"] == b["steps"] == 600
    steps = [int(r.split(",")[0]) for r in (part / "metrics.csv").read_text().splitlines()[1:]]
    assert steps == sorted(set(steps))  # no duplicated rows across the resume


def test_eval_and_export_commands(trained):
    _, run = trained
    out = json.loads(cli("eval", str(run), "--map", "configs/maps/p1_right_turn.json", "--json"))
    assert set(out) >= {"success_rate", "collision_rate", "mean_distance_m", "repeatability"}
    proc = subprocess.run([sys.executable, "-m", "fuzzyrl.cli", "export", str(run)], cwd="/", capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "warning: no learner of" in proc.stderr and "exporting learner 0" in proc.stderr  # success rate 0
    paths = proc.stdout.split()
    ts = next(p for p in paths if p.endswith(".pt"))
    policy = torch.jit.load(ts)
    from fuzzyrl.algorithms.online_fcs.hflc import p1_hflc, set_learned_consequents_

    cons = torch.load(run / "checkpoints/last.pt", weights_only=True)["learner"]["consequents"]
    i = int(Path(ts).stem.removeprefix("hflc_learner"))
    hflc = p1_hflc(batch_shape=(1,))
    set_learned_consequents_(hflc, cons[i : i + 1])
    x = torch.rand(1, 50, 8) * 2
    assert torch.allclose(policy(x[0]), hflc(x)[0], atol=1e-6)
