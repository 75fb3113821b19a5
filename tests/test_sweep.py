"""``fuzzyrl sweep``: a grid split into trials gives every learner exactly the results it has in
the one vectorised ``fuzzyrl train`` run, on Ray Tune (a 2-CPU cluster this file starts) and in
process; a killed trial resumes from its checkpoint to the same results; bad input is one line.

Tiny runs (a few hundred steps, no plots or policy export), so the file stays within minutes.
"""

import csv
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("warp")
from fuzzyrl.cli import main  # noqa: E402
from fuzzyrl.sweep import KILL_ENV  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# P1: right-turn corridor; max_generations=1 stops learners at different steps (early stops in a
# batch must not change a learner's numbers)
P1 = ["configs/p1_smoke.yaml", "steps=200", "log_every=50", "checkpoint_every=100", "max_generations=1",
      "plots=false", "export=false"]
P1_GRID = ["fcs.pm=[0.3,0.5]", "fcs.pc=[0.4,1.0]"]
P4 = ["configs/p4_eq18.yaml", "max_minutes=1", "learned_minutes=0.25", "log_every=50", "checkpoint_every=100",
      "plots=false", "eval_maps=[]"]


@pytest.fixture(autouse=True)
def _cwd_and_backend(monkeypatch):
    monkeypatch.chdir(ROOT)  # the configs' relative map paths
    monkeypatch.setenv("MPLBACKEND", "Agg")


def only_dir(root: Path) -> Path:
    (d,) = [p for p in root.iterdir() if p.is_dir()]
    return d


def train(root: Path, *args) -> dict:
    main(["train", *args, "--runs", str(root)])
    return json.loads((only_dir(root) / "results.json").read_text())


def sweep(root: Path, *args) -> Path:
    main(["sweep", *args, "--runs", str(root)])
    return only_dir(root)


def trial_rows(sweep_dir: Path, key: str, id_key: str) -> list[dict]:
    rows = []
    for r in sorted((sweep_dir / "trials").glob("*/results.json")):
        rows += json.loads(r.read_text())[key]
    return sorted(rows, key=lambda x: x[id_key])


@pytest.fixture(scope="module")
def p1_vectorised(tmp_path_factory):
    """The 2 x 2 pm x pc grid with 2 seeds as one batch of 8 learners."""
    os.chdir(ROOT)
    return train(tmp_path_factory.mktemp("p1_train"), *P1, "sweep.pm=[0.3,0.5]", "sweep.pc=[0.4,1.0]", "seeds=2")


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    pytest.importorskip("ray.tune")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def check_p1_merge(sweep_dir: Path, vectorised: dict) -> None:
    """sweep.csv: a row per cell whose share solved and mean generations are the batch's cells'."""
    with open(sweep_dir / "sweep.csv") as fh:
        table = {(float(r["fcs.pm"]), float(r["fcs.pc"])): r for r in csv.DictReader(fh)}
    assert len(table) == 4 and (sweep_dir / "plots" / "sweep.png").is_file()
    for cell in vectorised["cells"]:
        row = table[(cell["pm"], cell["pc"])]
        assert int(row["seeds"]) == cell["of"] == 2
        assert float(row["success_mean"]) * 2 == cell["solved"]
        if cell["generations"]["n"]:
            assert float(row["generations_solved_mean"]) == pytest.approx(cell["generations"]["mean"])
    assert "| fcs.pm | fcs.pc | seeds |" in (sweep_dir / "sweep.md").read_text()


# ------------------------------------------------------------------------ (a) P1 on Ray
def test_p1_sweep_on_ray_equals_the_vectorised_run(ray_cluster, p1_vectorised, tmp_path):
    d = sweep(tmp_path, *P1, *P1_GRID, "--seeds", "2", "--per-trial", "4", "--address", "auto")
    plan = json.loads((d / "sweep.json").read_text())
    assert [(t["offset"], t["learners"]) for t in plan["trials"]] == [(0, 4), (4, 4)]  # two cells per trial
    assert trial_rows(d, "learners", "learner") == p1_vectorised["learners"]
    assert (d / "ray").is_dir()
    check_p1_merge(d, p1_vectorised)


# ------------------------------------------------------------------------ (b) P4 on Ray
def test_p4_gate_sweep_on_ray_equals_vectorised_runs(ray_cluster, tmp_path):
    d = sweep(tmp_path / "sweep", *P4, "ensemble.gate=[true,false]", "--seeds", "2", "--per-trial", "1",
              "--address", "auto")
    plan = json.loads((d / "sweep.json").read_text())
    assert len(plan["trials"]) == 4 and [g["values"] for g in plan["groups"]] == [{"ensemble.gate": True},
                                                                                 {"ensemble.gate": False}]
    for g, gate in enumerate(("true", "false")):
        ref = train(tmp_path / f"train_{gate}", *P4, f"ensemble.gate={gate}", "runs=2")
        rows = []
        for t in plan["trials"]:
            if t["group"] == g:
                rows += json.loads((d / "trials" / t["id"] / "results.json").read_text())["per_run"]
        assert sorted(rows, key=lambda p: p["run"]) == ref["per_run"]
    with open(d / "sweep.csv") as fh:
        assert [r["ensemble.gate"] for r in csv.DictReader(fh)] == ["True", "False"]


# ------------------------------------------------------------------------ (c) fault tolerance
def test_killed_ray_worker_is_retried_from_its_checkpoint(ray_cluster, p1_vectorised, tmp_path, monkeypatch):
    monkeypatch.setenv(KILL_ENV, "t0001")  # its worker process exits after its first checkpoint
    d = sweep(tmp_path, *P1, *P1_GRID, "--seeds", "2", "--per-trial", "4", "--address", "auto")
    trial = d / "trials" / "t0001"
    assert (trial / ".killed").is_file()
    log = trial / "train.log"
    pids = re.findall(r"^--- .* pid (\d+) ", log.read_text(), flags=re.M)
    assert len(pids) == 2 and pids[0] != pids[1]  # a second attempt, in another process
    assert "resumed from step 100" in log.read_text()
    assert trial_rows(d, "learners", "learner") == p1_vectorised["learners"]


def test_interrupted_local_sweep_resumes_without_redoing_finished_trials(p1_vectorised, tmp_path):
    # one cell (pm 0.3, pc 0.4) is cell 0 of the 2 x 2 grid too: learners 0 and 1, one per trial
    args = [*P1, "fcs.pm=[0.3]", "fcs.pc=[0.4]", "--seeds", "2", "--per-trial", "1", "--address", "local"]
    env = dict(os.environ, **{KILL_ENV: "t0001", "MPLBACKEND": "Agg"})
    proc = subprocess.run([sys.executable, "-m", "fuzzyrl.cli", "sweep", *args, "--runs", str(tmp_path)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 3, proc.stderr[-2000:]  # the whole sweep process died mid-trial
    d = only_dir(tmp_path)
    first = d / "trials" / "t0000" / "results.json"
    assert first.is_file() and not (d / "trials" / "t0001" / "results.json").exists()
    stamp = first.stat().st_mtime_ns
    main(["sweep", "--resume", str(d)])
    assert first.stat().st_mtime_ns == stamp  # the finished trial was not run again
    assert "resumed from step 100" in (d / "trials" / "t0001" / "train.log").read_text()
    assert trial_rows(d, "learners", "learner") == p1_vectorised["learners"][:2]


# ------------------------------------------------------------------------ (d) bad input
@pytest.mark.parametrize("args, message", [
    (["fcs.pmm=[0.1,0.2]"], "fcs.pmm: not a key of"),
    (["fcs.pm=[]"], "fcs.pm: empty value list"),
    (["fcs.pm=[0.3,1.5]"], "1.5 is not in [0, 1]"),
    (["fcs.pm=[0.3]", "fcs.pm=[0.5]"], "fcs.pm: given twice"),
    (["fcs.pm=[0.3]", "sweep.pm=[0.5]"], "fcs.pm: swept both as fcs.pm=[...] and through sweep.pm"),
    (["--seeds", "0"], "--seeds: 0 is not >= 1"),
    (["--per-trial", "0"], "--per-trial: 0 is not >= 1"),
    (["--address", "127.0.0.1:1"], "--address 127.0.0.1:1: no Ray cluster answers there"),
    (["--address", "ray://127.0.0.1:1"], "--address ray://127.0.0.1:1: no Ray cluster answers there"),
    (["--address", "nowhere"], "expected local, auto, HOST:PORT or ray://HOST:PORT"),
])
def test_bad_input_is_one_line_before_anything_starts(args, message, tmp_path):
    pytest.importorskip("ray")
    with pytest.raises(SystemExit) as err:
        main(["sweep", "configs/p1_smoke.yaml", *args, "--runs", str(tmp_path / "runs")])
    text = str(err.value)
    assert message in text and "\n" not in text and text.startswith("fuzzyrl sweep: ")
    assert not (tmp_path / "runs").exists()  # nothing was started


def test_list_valued_keys_take_a_list_of_lists():
    from fuzzyrl.sweep import parse_grid
    from fuzzyrl.trainers.ensemble_tbf import Config

    fixed, axes = parse_grid(Config, ["ensemble.rho=[0.8,0.92]", "ensemble.gate=[true,false]", "seed=3"])
    assert fixed == ["ensemble.rho=[0.8,0.92]", "seed=3"] and axes == {"ensemble.gate": [True, False]}
    _, axes = parse_grid(Config, ["ensemble.rho=[[0.8,0.92],[0.86,0.92]]"])
    assert axes == {"ensemble.rho": [[0.8, 0.92], [0.86, 0.92]]}
