"""``curriculum: true`` of the P1 trainer: a learner that escapes a map goes on in the next one."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

pytest.importorskip("warp")
ROOT = Path(__file__).resolve().parents[2]
# two one-row mazes the initial ("forward") rule base drives straight out of: a 1 m cell (exit box
# x in [1, 2]) and a 2 m corridor (exit box x in [2, 3]), both 1 m wide, exit on the right
MAPS = "maps=[random_maze:1x1:0,random_maze:1x2:0]"


def cli(*args):
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-m", "fuzzyrl.cli", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"fuzzyrl {' '.join(args)}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return Path(next(line for line in proc.stdout.splitlines() if line.startswith("run directory:")).split(": ", 1)[1])


def test_curriculum_moves_a_learner_on_until_a_clean_lap(tmp_path):
    common = ("configs/p1_smoke.yaml", MAPS, "seeds=2", "steps=400", "noise=false", "plots=false", "export=false",
              "eval_maps=[random_maze:1x2:0]", "eval_starts=2", "eval_steps=200")
    run = cli("train", *common, "curriculum=true", "--runs", str(tmp_path / "c"))
    res = json.loads((run / "results.json").read_text())
    # learner 0 starts in the 1 m cell, learner 1 in the corridor; each escapes both without a
    # collision (a clean lap) and stops in the map it started beside
    assert [x["maps_escaped"] for x in res["learners"]] == [2, 2]
    assert [x["clean_streak"] for x in res["learners"]] == [2, 2]
    assert [x["map"] for x in res["learners"]] == ["random_maze:1x2:0", "random_maze:1x1:0"]
    assert [x["success"] for x in res["learners"]] == [True, True] and res["curriculum"]["clean_laps"] == 2
    ck = torch.load(run / "checkpoints/last.pt", weights_only=True)
    x = ck["sim"]["pose"][:, 0]
    assert 2.0 < x[0] < 3.0 and 1.0 < x[1] < 2.0  # in the exit box of the map each one moved to
    assert ck["curriculum"]["done"].tolist() == [True, True]
    ev = res["evaluation"]["random_maze:1x2:0"]
    assert ev["learner_ids"] == [0, 1] and len(ev["learner_success_rate"]) == 2
    assert sum(ev["learner_success_rate"]) / 2 == pytest.approx(ev["success_rate"])
    # without the curriculum each stops at its first escape, in the map it started in
    run = cli("train", *common, "--runs", str(tmp_path / "p1"))
    res = json.loads((run / "results.json").read_text())
    assert "curriculum" not in res and "maps_escaped" not in res["learners"][0]
    x = torch.load(run / "checkpoints/last.pt", weights_only=True)["sim"]["pose"][:, 0]
    assert 1.0 < x[0] < 2.0 and 2.0 < x[1] < 3.0


def test_curriculum_step_counts_clean_escapes_and_resets_the_moved_learner():
    from fuzzyrl.algorithms.online_fcs.learner import FREE
    from fuzzyrl.config import load_config
    from fuzzyrl.trainers import online_fcs as T

    config = load_config(T.Config, "configs/p1_smoke.yaml", [MAPS, "seeds=3", "curriculum=true", "noise=false"])
    members = config.members()
    sim = T.make_world(config, 3, config.maps, config.seed, members)
    hflc, learner = T.build_learner(config, sim.model.robot, 3, members)
    cur = T.curriculum_start(config, learner, members)
    assert cur["map"].tolist() == [0, 1, 0]
    # learner 0 escapes cleanly, learner 1 after a collision (a new situation), learner 2 not at all
    learner.escape_step[:2] = 17
    learner.phase[:2] = T.DONE
    learner.situations[1] += 1
    learner.stm_count[:] = 5
    before = sim.state.pose.clone()
    T.curriculum_step(config, sim, learner, cur)
    assert cur["escapes"].tolist() == [1, 1, 0] and cur["streak"].tolist() == [1, 0, 0]
    assert cur["map"].tolist() == [1, 0, 0] and sim.model.map_id.tolist() == [1, 0, 0]
    assert learner.phase.tolist() == [FREE, FREE, FREE] and learner.stm_count.tolist() == [0, 0, 5]
    assert cur["entry"].tolist() == [0, 1, 0] and not bool(cur["done"].any())
    assert torch.equal(sim.state.pose[2], before[2])  # not moved
    # the same escape is not counted twice; a second clean one (a lap of both maps) ends learner 0
    T.curriculum_step(config, sim, learner, cur)
    assert cur["escapes"].tolist() == [1, 1, 0]
    learner.escape_step[0] = 40
    learner.phase[0] = T.DONE
    T.curriculum_step(config, sim, learner, cur)
    assert cur["streak"].tolist() == [2, 0, 0] and cur["done"].tolist() == [True, False, False]
    assert learner.phase[0] == T.DONE and cur["map"].tolist() == [1, 0, 0]
    # learner 2 escapes cleanly with rule base A, then after a collision with B: 'last' keeps B, 'clean' A
    a = learner.consequents().clone()
    learner.escape_step[2] = 50
    T.curriculum_step(config, sim, learner, cur)
    b = a.clone()
    b[:, 0] = (b[:, 0] + 1) % 4
    learner.set_consequents(b, torch.ones(3, dtype=torch.bool))
    learner.situations[2] += 1
    learner.escape_step[2] = 60
    T.curriculum_step(config, sim, learner, cur)
    assert cur["clean_escapes"].tolist() == [2, 0, 1] and cur["escapes"].tolist() == [2, 1, 2]
    ck = {"curriculum": cur}
    last, ok, escaped = T._learned(config, ck)
    assert torch.equal(last[2], b[2]) and ok.tolist() == [True, False, False] and escaped.tolist() == [True, True, True]
    clean, _, _ = T._learned(load_config(T.Config, "configs/p1_smoke.yaml", [MAPS, "curriculum_keep=clean"]), ck)
    assert torch.equal(clean[2], a[2]) and torch.equal(clean[1], last[1])  # learner 1 never escaped cleanly


def test_curriculum_needs_stop_escape():
    from fuzzyrl.config import ConfigError, load_config
    from fuzzyrl.trainers import online_fcs as T

    with pytest.raises(ConfigError, match="curriculum: true needs stop: escape"):
        load_config(T.Config, "configs/p1_smoke.yaml", ["curriculum=true", "stop=first_solve"])
