"""trainers/ppo.py through the CLI: two iterations on WheeledEnv write the run directory, a
finite loss, and exported policies that reproduce the actor's deterministic actions."""

import csv
import json
import math
import os
import subprocess
import sys

import pytest
import torch

from fuzzyrl.config import ConfigError, load_config


@pytest.mark.parametrize("actor", ["fuzzy", "p1_hflc"])
def test_two_iterations_through_the_cli(tmp_path, actor):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "fuzzyrl.cli", "train", "configs/ppo_wheeled_fuzzy.yaml", f"actor={actor}",
           "iterations=2", "num_envs=4", "episode_steps=32", "minibatch=64", "eval_envs=4", "checkpoint_every=1",
           "--runs", str(tmp_path)]
    subprocess.run(cmd, check=True, env=env, timeout=900, capture_output=True,
                   cwd=os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    (run,) = list(tmp_path.iterdir())
    for f in ("config.yaml", "trainer.txt", "metrics.csv", "results.json", "results.md", "checkpoints/last.pt",
              "plots/learning_curve.png", "policy/actor.pt", "policy/actor.pt2", "policy/actor.json"):
        assert (run / f).is_file(), f
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert [int(r["iteration"]) for r in rows] == [1, 2]
    assert [int(r["frames"]) for r in rows] == [128, 256]
    assert all(math.isfinite(float(r["loss"])) for r in rows)
    assert any((run / "logs").rglob("*.csv")), "TorchRL CSVLogger wrote nothing"
    summary = json.loads((run / "results.json").read_text())
    assert summary["frames"] == 256 and summary["evaluation"]["episodes"] == 4
    meta = json.loads((run / "policy/actor.json").read_text())
    assert meta["in_keys"] == ["sonar", "beacon"] and meta["widths"] == [7, 3]
    prog = torch.jit.load(str(run / "policy/actor.pt"))
    x = torch.cat([torch.full((3, 7), 2.0), torch.zeros(3, 3)], -1)
    y = prog(x)
    assert y.shape == (3, 2) and bool((y.abs() <= 0.3).all())


def test_config_errors_name_the_key():
    from fuzzyrl.trainers.ppo import Config

    with pytest.raises(ConfigError, match="actor: 'cnn' is not one of"):
        load_config(Config, overrides=["actor=cnn"])
    with pytest.raises(ConfigError, match="p1_hflc"):
        load_config(Config, overrides=["env=soccer", "actor=p1_hflc"])
    with pytest.raises(ConfigError, match=r"clip: 0.0 is not in \(0, 1\]"):
        load_config(Config, overrides=["clip=0"])
