"""trainers/ppo.py through the CLI: two iterations on WheeledEnv and SoccerEnv write the run
directory and a finite loss, and the exported policies, loaded in a process that does not import
fuzzyrl, reproduce the checkpoint actor's deterministic actions on the env's observations."""

import csv
import json
import math
import os
import subprocess
import sys

import pytest
import torch

from fuzzyrl.config import ConfigError, load_config

RUNNER = r"""
import sys, torch
assert "fuzzyrl" not in sys.modules
x = torch.load(sys.argv[1], weights_only=True)
out = {"ts": torch.jit.load(sys.argv[2])(x), "ep": torch.export.load(sys.argv[3]).module()(x)}
assert not any(m == "fuzzyrl" or m.startswith("fuzzyrl.") for m in sys.modules)
torch.save(out, sys.argv[4])
"""


def exported_actions_match(run_path, tmp_path):
    """The checkpoint actor's deterministic actions on 40 observations of the run's env (random
    actions, 4 robots x 10 steps) equal what policy/actor.pt and actor.pt2 give in a fresh process."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from fuzzyrl.runs import RunDir
    from fuzzyrl.trainers import ppo

    run_path, tmp_path = run_path.resolve(), tmp_path.resolve()
    config = load_config(ppo.Config, str(run_path / "config.yaml"))
    torch.manual_seed(0)
    env = ppo.make_env(config, 4, 123)
    obs = env.rollout(10, break_when_any_done=False).reshape(-1)
    actor = ppo._load_actor(RunDir.open(run_path), config, env)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        want = actor(obs.clone())["action"]
    meta = json.loads((run_path / "policy/actor.json").read_text())
    x = torch.cat([obs.get(k).reshape(40, -1).float() for k in meta["in_keys"]], -1)
    assert x.shape == (40, sum(meta["widths"])) and x.unique(dim=0).shape[0] > 20  # varied observations
    torch.save(x, tmp_path / "x.pt")
    env_vars = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    subprocess.run([sys.executable, "-c", RUNNER, str(tmp_path / "x.pt"), str(run_path / "policy/actor.pt"),
                    str(run_path / "policy/actor.pt2"), str(tmp_path / "y.pt")],
                   check=True, cwd=tmp_path, env=env_vars, timeout=600)
    got = torch.load(tmp_path / "y.pt", weights_only=True)
    for k in ("ts", "ep"):
        torch.testing.assert_close(got[k].reshape(want.shape).to(want.dtype), want, rtol=0, atol=1e-5, msg=k)
    return want


ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.mark.parametrize("preset, actor", [("ppo_wheeled_fuzzy", "fuzzy"), ("ppo_wheeled_fuzzy", "p1_hflc"),
                                           ("ppo_soccer_fuzzy", "mlp")])
def test_two_iterations_through_the_cli(tmp_path, preset, actor):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    runs = tmp_path / "runs"
    cmd = [sys.executable, "-m", "fuzzyrl.cli", "train", f"configs/{preset}.yaml", f"actor={actor}",
           "iterations=2", "num_envs=4", "episode_steps=32", "minibatch=64", "eval_envs=4", "checkpoint_every=1",
           "--runs", str(runs)]
    subprocess.run(cmd, check=True, env=env, timeout=900, capture_output=True, cwd=ROOT)
    (run,) = list(runs.iterdir())
    for f in ("config.yaml", "trainer.txt", "metrics.csv", "results.json", "results.md", "checkpoints/last.pt",
              "plots/learning_curve.png", "policy/actor.pt", "policy/actor.pt2", "policy/actor.json"):
        assert (run / f).is_file(), f
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert [int(r["iteration"]) for r in rows] == [1, 2]
    assert [int(r["frames"]) for r in rows] == [128, 256]
    assert all(math.isfinite(float(r["loss"])) for r in rows)
    assert any((run / "logs").rglob("*.csv")), "TorchRL CSVLogger wrote nothing"
    summary = json.loads((run / "results.json").read_text())
    ev = summary["evaluation"]
    assert summary["frames"] == 256 and ev["episodes"] == 4
    meta = json.loads((run / "policy/actor.json").read_text())
    want = exported_actions_match(run, tmp_path)
    if preset == "ppo_wheeled_fuzzy":
        # p1_complex's starts are 10.9 m and 7.7 m from the goal (8.4, 7.8); jitter 0.1 m
        assert "escapes" in rows[0] and 7.4 < ev["goal_start_m"] < 11.2
        assert meta["in_keys"] == ["sonar", "beacon"] and meta["widths"] == [7, 3]
        assert want.shape == (40, 2) and bool((want.abs() <= 0.3).all())
    else:
        assert "goals" in rows[0] and {"scored_rate", "own_goal_rate", "ball_reached_rate"} <= set(ev)
        assert meta["in_keys"] == ["local_map", "head_pan"] and meta["widths"] == [36, 1]
        assert want.shape == (40,) and bool(((want >= 0) & (want < 18)).all())


def test_first_episode_mask():
    """Steps up to and including each robot's first episode end (hand-written)."""
    from tensordict import TensorDict

    from fuzzyrl.trainers.ppo import _first_episode

    done = torch.tensor([[0, 0, 1, 0, 1], [0, 0, 0, 0, 0], [1, 0, 0, 0, 0]], dtype=torch.bool)[..., None]
    td = TensorDict({"next": TensorDict({"done": done}, [3, 5])}, [3, 5])
    assert _first_episode(td).int().tolist() == [[1, 1, 1, 0, 0], [1, 1, 1, 1, 1], [1, 0, 0, 0, 0]]


def test_config_errors_name_the_key():
    from fuzzyrl.trainers.ppo import Config

    with pytest.raises(ConfigError, match="actor: 'cnn' is not one of"):
        load_config(Config, overrides=["actor=cnn"])
    with pytest.raises(ConfigError, match="p1_hflc"):
        load_config(Config, overrides=["env=soccer", "actor=p1_hflc"])
    with pytest.raises(ConfigError, match=r"clip: 0.0 is not in \(0, 1\]"):
        load_config(Config, overrides=["clip=0"])
