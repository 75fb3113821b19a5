"""P0 trainer on the soccer simulator: invalid FLCs never run, batched == loop, determinism,
resume == uninterrupted, a learning test, bad config."""

from __future__ import annotations

import json
import math

import pytest
import torch

from fuzzyrl.algorithms.approach_ball import (
    CANDIDATES,
    FuzzyQParams,
    P0GAParams,
    ab_controller,
    gene_scale,
    genes_from_quadruples,
    quadruples_of,
    set_quadruples,
)
from fuzzyrl.config import ConfigError, load_config
from fuzzyrl.ga import RealGAConfig
from fuzzyrl.runs import RunDir
from fuzzyrl.trainers import approach_ball as tr

pytestmark = pytest.mark.filterwarnings("ignore")


class _Rows:
    def __init__(self):
        self.rows = []

    def write(self, row):
        self.rows.append(row)


def _tiny(**kw) -> tr.Config:
    base = dict(
        fuzzy_q=FuzzyQParams(stage_episodes=[2, 1, 1], steps=20),
        ga=P0GAParams(ga=RealGAConfig(pc=0.2, pm=0.2, sigma=0.03, elite=1), runs=2, population=6,
                      generations=3, trials=3),
        compare_increments=False, fsm_fields=16, fsm_steps=120, plots=False, checkpoint_every=1,
    )
    base.update(kw)
    return tr.Config(**base)


def test_invalid_individuals_are_never_executed():
    cfg = _tiny()
    G, N, B = 1, 3, 3
    cfg.ga.runs, cfg.ga.population, cfg.ga.trials = G, N, B
    cons = torch.zeros(G * N, 45, dtype=torch.long)
    world = tr.Trials(cfg, G * N, B)
    flc = ab_controller(consequents=cons, batch_shape=(G * N,))
    structured = quadruples_of(ab_controller(batch_shape=(G,)))
    scale = gene_scale(flc)
    genes = genes_from_quadruples(structured, scale, "raw").unsqueeze(1).repeat(1, N, 1)
    genes[0, 1, 1] = genes[0, 1, 0] - 0.05  # individual 1: ball_theta 'right_big' has b < a
    counter = {"sim_steps": 0}
    evaluate = tr.ga_fitness_fn(cfg, world, flc, cons, scale, "raw", structured, counter)
    fit, info = evaluate(genes, 0)
    assert info["valid"].tolist() == [[True, False, True]]
    assert fit[0, 1] == -math.inf and bool(torch.isfinite(fit[0, [0, 2]]).all())
    assert info["steps"][0, 1].tolist() == [0, 0, 0] and bool((info["steps"][0, [0, 2]] > 0).all())
    assert counter["sim_steps"] == int(info["steps"].sum())
    moved = world.sim.state.pose.view(N, B, 3).clone()
    world.place(tr.ga_cells(cfg, B).expand(N, B), episode=0, rng_key=0)  # the same start again
    start = world.sim.state.pose.view(N, B, 3)
    torch.testing.assert_close(moved[1], start[1], rtol=0, atol=0)  # the invalid one stood still
    assert not torch.equal(moved[0], start[0])


def test_batched_equals_loop_four_controllers():
    cfg = _tiny()
    P, B = 4, 3
    g = torch.Generator().manual_seed(3)
    cons = torch.randint(0, len(CANDIDATES), (P, 45), generator=g)
    cons[:, :] = torch.where(torch.rand(P, 45, generator=g) < 0.5, cons, CANDIDATES.index("forward"))
    flc = ab_controller(consequents=cons, batch_shape=(P,))
    q = quadruples_of(flc) + torch.linspace(0, 0.03, P).view(P, 1, 1)
    set_quadruples(flc, q)
    cells = torch.tensor([1, 30, 60])
    world = tr.Trials(cfg, P, B)
    world.place(cells.expand(P, B), episode=5, rng_key=5)
    out = world.run(flc, 25, torch.ones(P, B, dtype=torch.bool), consequents=cons)
    for p in range(P):
        one = ab_controller(consequents=cons[p : p + 1], batch_shape=(1,))
        set_quadruples(one, q[p : p + 1])
        w1 = tr.Trials(cfg, 1, B, robot_ids_offset=p * B)  # robot ids (noise keys) as in the batch
        w1.place(cells.expand(1, B), episode=5, rng_key=5)
        o1 = w1.run(one, 25, torch.ones(1, B, dtype=torch.bool), consequents=cons[p : p + 1])
        torch.testing.assert_close(o1["payoff"][0], out["payoff"][p], rtol=0, atol=0)
        assert torch.equal(o1["steps"][0], out["steps"][p])


def test_learning_near_starts():
    # measured (seed 0, 2 learners, 8 episodes of 72 trials x 30 steps on ring 0 only): ring 0
    # reached in 0.58 and 0.71 of its 24 starts, against 0.33 for the untrained all-forward FLC
    cfg = _tiny(fuzzy_q=FuzzyQParams(stage_episodes=[8, 0, 0], steps=30))
    q = tr.structure_learning(cfg, _Rows())
    cells = torch.arange(24)  # ring 0
    res = {}
    for name, qq in (("learned", q), ("untrained", torch.zeros_like(q))):
        c = qq.argmax(-1)
        ev = tr.evaluate_controllers(cfg, ab_controller(consequents=c, batch_shape=(2,)), c, cells, key=5)
        res[name] = ev["reached"].double().mean(1)
    assert float(res["untrained"].mean()) == pytest.approx(8 / 24)
    assert float(res["learned"].mean()) >= 0.55
    assert bool((res["learned"] > res["untrained"] + 0.15).all())


def _strip(s: dict) -> dict:
    s = json.loads(json.dumps(s, default=float))
    s.pop("wall_s")
    for g in s["ga"].values():
        g.pop("wall_s")
    return s


def test_determinism_and_resume(tmp_path, monkeypatch):
    cfg = _tiny()
    a = _strip(tr.train(cfg, RunDir(tmp_path / "a")))
    b = _strip(tr.train(_tiny(), RunDir(tmp_path / "b")))
    assert a == b
    assert set(a["fsm"]) == {"scripted", "learned"} and a["fsm"]["learned"]["fields"] == 16
    # killed after generation 2 (its checkpoint written), then resumed in the same directory
    real, calls = tr.ga_offspring, {"n": 0}

    def dying(*args, **kw):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(*args, **kw)

    monkeypatch.setattr(tr, "ga_offspring", dying)
    with pytest.raises(KeyboardInterrupt):
        tr.train(_tiny(), RunDir(tmp_path / "c"))
    monkeypatch.setattr(tr, "ga_offspring", real)
    assert (tmp_path / "c" / "checkpoints" / "ga_main.pt").is_file()
    c = _strip(tr.train(_tiny(), RunDir(tmp_path / "c")))
    assert c == a
    assert (tmp_path / "c" / "results.md").read_text().startswith("# P0 approach ball")


def test_bad_config_names_the_key():
    with pytest.raises(ConfigError, match="mapping"):
        load_config(tr.Config, overrides=["mapping=closest"])
    with pytest.raises(ConfigError, match=r"ga\.ga\.elite"):
        load_config(tr.Config, {"ga": {"population": 4, "ga": {"elite": 4}}})
    with pytest.raises(ConfigError, match="figure_cells"):
        load_config(tr.Config, {"figure_cells": [100]})
    with pytest.raises(ConfigError, match="rings"):
        load_config(tr.Config, {"rings": [0.5, 0.3, 0.9]})
