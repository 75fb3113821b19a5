"""P4's frozen evaluation scored with another mistake detector (``evaluate(..., band=...)``):
the band given is the one that counts mistakes, the result says which, and its file does not
replace the evaluation at the run's own band; contacts are counted apart from mistakes."""

from __future__ import annotations

import json
from pathlib import Path

from fuzzyrl.config import load_config
from fuzzyrl.runs import RunDir
from fuzzyrl.trainers import ensemble_tbf as tbf

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "p4_eq18.yaml"


def _config(**kw) -> tbf.Config:
    over = [f"{k}={v}" for k, v in kw.items()]
    return load_config(tbf.Config, CONFIG, ["log_every=100000", "checkpoint_every=100000", "plots=false",
                                            "eval_maps=[]", *over])


def test_evaluate_scores_with_the_band_given(tmp_path):
    config = _config(runs=2, max_minutes=1.0, eval_minutes=0.3, contact_is_mistake="false")
    run = RunDir.create("run", root=tmp_path)
    tbf.train(config, run)
    own = tbf.evaluate(run, config)
    assert own["band"] == config.band and (run.path / "eval_p4_room.json").is_file()
    wide = tbf.evaluate(run, config, band=[0.0, 100.0])  # no distance is outside: no mistake
    far = tbf.evaluate(run, config, band=[50.0, 60.0])  # every distance is outside: mistakes
    assert wide["band"] == [0.0, 100.0] and wide["clean_runs"] == 2 and sum(wide["per_run_mistakes"]) == 0
    assert far["band"] == [50.0, 60.0] and all(m > 0 for m in far["per_run_mistakes"])
    saved = json.loads((run.path / "eval_p4_room_band0-100.json").read_text())
    assert saved["per_run_mistakes"] == wide["per_run_mistakes"]
    assert json.loads((run.path / "eval_p4_room.json").read_text())["band"] == config.band  # not replaced
    assert tbf.evaluate(run, config, band=list(config.band))["band"] == config.band  # its own band: same file
    assert far["contacts"] == sum(far["per_run_contacts"]) and len(far["per_run_contacts"]) == 2
    touch = _config(runs=2, max_minutes=1.0, eval_minutes=0.3, contact_is_mistake="true")
    only = tbf.evaluate(run, touch, band=[0.0, 100.0])  # a contact is then the only mistake
    assert only["per_run_mistakes"] == only["per_run_contacts"]
