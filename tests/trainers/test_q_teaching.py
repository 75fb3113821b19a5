"""The P2 trainer: resume == uninterrupted, determinism, a learning test, lesson files and the
interactive teacher (piped keys), bad input (nothing on disk lost), and the CLI round trip."""

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

pytest.importorskip("warp")
from fuzzyrl.config import ConfigError, load_config  # noqa: E402
from fuzzyrl.runs import RunDir, load_checkpoint  # noqa: E402
from fuzzyrl.trainers.q_teaching import Config, LessonError, read_lessons, train  # noqa: E402
from fuzzyrl.trainers.teach import teach_main  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
# 3 learners, one trial per play: 5 lessons, 5 + 5 greedy trials and 5 autonomous episodes each
TINY = ["learners=3", "trials_per_play=1", "max_steps=800", "fail_steps=600", "plots=false"]


def _train(root: Path, name: str, overrides=(), run: RunDir | None = None) -> RunDir:
    config = load_config(Config, overrides=[*TINY, *overrides])
    run = run or RunDir.create(name, root=root)
    train(config, run)
    return run


def _q(run: RunDir) -> torch.Tensor:
    return load_checkpoint(run.checkpoint_path())["learner"]["q"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("p2")
    full = _train(root, "full")
    again = _train(root, "again")
    cut = _train(root, "cut", ["stop_after=4"])  # killed after teaching, phase 2 and 2 episodes
    state = load_checkpoint(cut.checkpoint_path())
    assert state["unit"] == 4 and not (cut.path / "results.json").exists()
    _train(root, "cut", run=cut)  # resumed
    other = _train(root, "other", ["seed=1"])
    return root, full, again, cut, other


def test_resume_equals_uninterrupted(runs):
    _, full, _, cut, _ = runs
    assert torch.equal(_q(full), _q(cut))
    assert json.loads((full.path / "results.json").read_text()) == json.loads((cut.path / "results.json").read_text())
    rows = [r["unit"] for r in cut.metrics().read()]
    assert rows == [str(u) for u in range(1, 9)]  # 1 + 1 + 5 + 1 units, each logged once


def test_determinism(runs):
    _, full, again, _, other = runs
    assert torch.equal(_q(full), _q(again))
    assert (full.path / "results.json").read_text() == (again.path / "results.json").read_text()
    assert not torch.equal(_q(full), _q(other))  # another seed: other noise, other tables


def test_learner_results_do_not_depend_on_the_population(runs):
    # noise is keyed on the robot index (learner p's fields are p * trials + j) and exploration
    # on the learner id: learners 0 and 1 of a run of 2 are learners 0 and 1 of a run of 3
    root, full, *_ = runs
    two = _train(root, "two", ["learners=2"])
    assert torch.equal(_q(two), _q(full)[:2])
    rec2, rec3 = (load_checkpoint(r.checkpoint_path())["records"] for r in (two, full))
    assert torch.equal(rec2["online_steps"], rec3["online_steps"][:2])


def test_run_directory_and_export(runs):
    _, full, *_ = runs
    for name in ("metrics.csv", "results.json", "results.md", "checkpoints/last.pt", "policy/q_tables.pt",
                 "policy/greedy_policies.json", "policy/greedy_learner0.pt"):
        assert (full.path / name).is_file(), name
    scripted = torch.jit.load(str(full.path / "policy/greedy_learner0.pt"))
    assert torch.equal(scripted(torch.arange(16)), _q(full)[0].argmax(-1))


def test_learning_play1_and_fewer_failures(tmp_path):
    # Measured with these settings (seed 0, 4 learners, 2 trials per play, 10 autonomous
    # episodes): play 1 scored in 8/8 greedy trials after learning; all plays 0.80 after
    # teaching -> 0.95 after learning, failures 8 -> 2. Asserted with margin.
    run = _train(tmp_path, "learn", ["learners=4", "trials_per_play=2", "max_steps=2000", "fail_steps=1500"])
    s = json.loads((run.path / "results.json").read_text())
    assert s["after"]["per_play"]["play1"]["scored"] >= 0.85
    assert s["after"]["scored"] >= 0.85
    assert s["after"]["failures"] <= s["before"]["failures"]
    assert s["lessons_scored"] >= 0.8  # the scripted coach scores its lessons


def test_teacher_piped_keys_lesson_file_replayed(tmp_path):
    out = tmp_path / "lesson.json"
    # play1: an unknown key (refused, asked again), then chase / kick until the goal falls
    keys = "x\n" + "c\nk\n" * 12
    text = io.StringIO()
    rc = teach_main([str(out), "--plays", "play1", *TINY[2:4]], stdin=io.StringIO(keys), stdout=text)
    log = text.getvalue()
    assert rc == 0, log
    assert "unknown key 'x'" in log and "lesson 1 over: goal" in log and "R" in log
    config = load_config(Config, overrides=[*TINY, f"lessons={out}"])
    lessons = read_lessons(out, config)
    assert len(lessons) == 1 and lessons[0]["complete"] and lessons[0]["decisions"][-1][4] == 1
    run = _train(tmp_path, "replay", [f"lessons={out}"])
    # every learner was taught the same decisions: one table after teaching (phase 3 then diverges)
    hist = load_checkpoint(run.checkpoint_path())["records"]["q_hist"]
    assert torch.equal(hist[4][0], hist[4][2]) and hist[4].abs().sum() > 0
    # end of input mid-lesson: what was taught is saved, rc 1; an existing file is not overwritten
    part = tmp_path / "part.json"
    assert teach_main([str(part), "--plays", "play2", *TINY[2:4]], stdin=io.StringIO("c\n"), stdout=io.StringIO()) == 1
    data = json.loads(part.read_text())
    assert len(data["lessons"][0]["decisions"]) == 1 and not data["lessons"][0]["complete"]
    before = part.read_bytes()
    msg = io.StringIO()
    assert teach_main([str(part), *TINY[2:4]], stdin=io.StringIO("c\n"), stdout=msg) == 2
    assert "exists" in msg.getvalue() and part.read_bytes() == before


def test_bad_lesson_files_and_config(tmp_path, runs):
    config = load_config(Config, overrides=TINY)
    cases = {
        "broken.json": ("{not json", "invalid JSON"),
        "other.json": (json.dumps({"format": "something else"}), "not a lesson file"),
    }
    world = config.fingerprint()
    cases["world.json"] = (json.dumps({"format": "fuzzyrl-p2-lessons", "world": {**world, "max_steps": 2000},
                                       "lessons": [{"decisions": [[0, 0, 0.0, 8, 0, 3]]}]}), "another world; differs in max_steps")
    cases["decision.json"] = (json.dumps({"format": "fuzzyrl-p2-lessons", "world": world,
                                          "lessons": [{"decisions": [[0, 7, 0.0, 8, 0, 3]]}]}), "lesson 0, decision 0")
    cases["empty.json"] = (json.dumps({"format": "fuzzyrl-p2-lessons", "world": world, "lessons": []}), "non-empty list")
    for name, (text, message) in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(LessonError, match=message):
            read_lessons(tmp_path / name, config)
    with pytest.raises(LessonError, match="not found"):
        read_lessons(tmp_path / "missing.json", config)
    # a bad lesson file given to a finished run's directory: error, nothing on disk changes
    _, full, *_ = runs
    snapshot = {p: p.read_bytes() for p in full.path.rglob("*") if p.is_file()}
    with pytest.raises(LessonError, match="another world"):
        train(load_config(Config, overrides=[*TINY, f"lessons={tmp_path / 'world.json'}"]), full)
    assert snapshot == {p: p.read_bytes() for p in full.path.rglob("*") if p.is_file()}
    for override, message in (("learner.alpha=2", "alpha"), ("teacher=[1,2]", "teacher"), ("fail_steps=9000", "fail_steps"),
                              ("nope=1", "nope")):
        with pytest.raises(ConfigError, match=message):
            load_config(Config, overrides=[override])


def test_cli_train_then_eval_export(tmp_path):
    # one CLI run of a preset (a subprocess: the import of Warp + TorchRL dominates), then the
    # trainer's evaluate / export in-process on its directory
    from fuzzyrl.trainers.q_teaching import evaluate, export

    env = dict(os.environ, MPLBACKEND="Agg", OMP_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-m", "fuzzyrl.cli", "train", "p2_one_step", "learners=2", *TINY[1:4],
                        "plots=true", "--runs", str(tmp_path)], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    run = Path(next(x for x in p.stdout.splitlines() if x.startswith("run directory:")).split(": ", 1)[1])
    assert "one-step Q" in (run / "results.md").read_text() and "| play1 |" in p.stdout
    for fig in ("fig11_reward", "fig12_policy_changes", "fig13_q_values", "fig14_round_steps", "fig15_17_per_play"):
        assert (run / "plots" / f"p2_{fig}.png").stat().st_size > 1000
    config = load_config(Config, run / "config.yaml")
    assert config.learner.lam == 0.0 and config.learners == 2
    ev = evaluate(RunDir.open(run), config)
    assert ev["trials"] == 2 * 5 and 0.0 <= ev["scored"] <= 1.0 and (run / "eval.json").is_file()
    assert any(x.name == "q_tables.pt" for x in export(RunDir.open(run), config))
