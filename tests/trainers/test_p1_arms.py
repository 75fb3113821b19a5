"""benchmarks/p1_arms.py: each arm of one batch learns exactly as its own ``fuzzyrl train`` run."""

import importlib.util
import json
import os
import sys
from pathlib import Path

import pytest
import torch

pytest.importorskip("warp")
ROOT = Path(__file__).resolve().parents[2]
SMOKE = str(ROOT / "configs" / "p1_smoke.yaml")
STEPS = 600
# a: the defaults; b: a per-learner field (same learner group as a); c: a shared field (own group)
ARMS = {"a": ["seeds=2"], "b": ["seeds=2", "fcs.side_l1=0.45", "fcs.side_l2=0.45"], "c": ["seeds=3", "fcs.min_backing=0.25"]}
KEYS = ("generations", "situations", "ltm_hits", "ltm_trials", "gave_up")


def load_arms_module():
    spec = importlib.util.spec_from_file_location("p1_arms", ROOT / "benchmarks" / "p1_arms.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("p1_arms", module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def train(overrides, root: Path) -> Path:
    from fuzzyrl.cli import main

    assert main(["train", SMOKE, f"steps={STEPS}", *overrides, "plots=false", "export=false", "eval_maps=[]",
                 "--runs", str(root)]) == 0
    (run,) = root.iterdir()
    return run


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    os.environ.setdefault("MPLBACKEND", "Agg")
    out = tmp_path_factory.mktemp("arms")
    arms = [f"{name}:{SMOKE}:{','.join(o)}" for name, o in ARMS.items()]
    results = load_arms_module().main([str(out), str(STEPS), *arms])
    return out, {r["name"]: r for r in results}


def test_every_arm_equals_its_own_train_run(batch, tmp_path):
    out, results = batch
    numbers, cons = {}, {}
    for name, overrides in ARMS.items():
        run = train(overrides, tmp_path / name)
        trained = json.loads((run / "results.json").read_text())["learners"]
        numbers[name] = [[x[k] for k in KEYS] for x in trained]
        arm = [[x[k] for k in KEYS] for x in results[name]["learners"]]
        assert arm == numbers[name], name
        cons[name] = torch.load(run / "checkpoints" / "last.pt", weights_only=False)["learner"]["consequents"]
        arm_cons = torch.load(out / name / "checkpoints" / "last.pt", weights_only=False)["learner"]["consequents"]
        assert torch.equal(arm_cons, cons[name]), name
    # the overrides matter in this short run, so the equalities above tell the arms apart
    assert numbers["b"] != numbers["a"] and not torch.equal(cons["b"], cons["a"])
    assert numbers["c"][:2] != numbers["a"]


def test_results_files_and_tests_against_the_reference(batch):
    out, results = batch
    assert [r["of"] for r in results.values()] == [2, 2, 3]
    assert "vs_reference" not in results["a"]
    for name in ("b", "c"):
        c = results[name]["vs_reference"]
        assert 0.0 <= c["fisher_p"] <= 1.0 and 0.0 <= c["mw_p_all"] <= 1.0
    assert results["c"]["command"].endswith(f"steps={STEPS} seeds=3 fcs.min_backing=0.25")
    table = (out / "results.md").read_text()
    assert all(f"| {name} | " in table for name in ARMS)
    assert json.loads((out / "c" / "results.json").read_text())["learners"] == results["c"]["learners"]
