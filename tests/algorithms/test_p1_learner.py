"""P1's on-line learner in the simulator: backing, halving, batched == loop, determinism, learning."""

from pathlib import Path

import pytest
import torch

pytest.importorskip("warp")

from fuzzyrl.algorithms.online_fcs.learner import BACK, TRIAL
from fuzzyrl.config import load_config
from fuzzyrl.trainers import online_fcs as T

ROOT = Path(__file__).resolve().parents[2]

RIGHT_TURN = str(ROOT / "configs" / "maps" / "p1_right_turn.json")


def _setup(overrides, members=None):
    cfg = load_config(T.Config, {"maps": [RIGHT_TURN]}, overrides)
    members = torch.arange(cfg.seeds * len(cfg.grid())) if members is None else members
    sim = T.make_world(cfg, len(members), cfg.maps, cfg.seed, members)
    T.jitter_starts(sim, cfg, cfg.seed, members)
    _, learner = T.build_learner(cfg, sim.model.robot, len(members), members)
    return cfg, sim, learner


def _run(cfg, sim, learner, steps, on_step=None):
    for t in range(steps):
        obs = T.learning_step(sim, learner, cfg.beacon)
        if on_step is not None:
            on_step(t, obs)


def test_first_and_second_backing_distances():
    """Head-on into the end wall, noise-free: FB stops where the front sonars read >= W (and at
    least min_backing back), SB a further 2 x FB; the trial starts at SB."""
    cfg, sim, learner = _setup(["seeds=1", "noise=false", "start_jitter=[0,0]"])
    events = {}

    def watch(t, obs):
        if "crash_odo" not in events and bool(obs.bumper[0]):
            events["crash_odo"] = float(obs.odometry[0])
        if "fb" not in events and int(learner.back_stage[0]) == 1:
            events["fb"] = (float(learner.fb_dist[0]), obs.sensors[0, :3].min().item())
        if "sb_odo" not in events and int(learner.phase[0]) == TRIAL:
            events["sb_odo"] = float(obs.odometry[0])

    _run(cfg, sim, learner, 400, watch)
    fb_dist, front = events["fb"]
    W = learner.width
    assert fb_dist >= learner.p.min_backing and front >= W - 0.02
    # backing totals FB + 2 FB = 3 FB, to within one 0.1 s step of backing (<= 0.03 m)
    assert events["sb_odo"] - events["crash_odo"] == pytest.approx(3 * fb_dist, abs=0.035)


def test_situation_distance_halves_every_six_generations():
    cfg, sim, learner = _setup(["seeds=2"])
    _run(cfg, sim, learner, 300)  # into the first situation
    mask = torch.tensor([True, False])
    learner.sit_gen[:] = 0
    learner.trial_kind[:] = 2
    learner.criterion[:] = learner.base_criterion
    seen = []
    for _ in range(13):
        learner._next_candidate(mask, torch.full((2,), 0.3))
        seen.append(float(learner.criterion[0]))
    base = float(learner.base_criterion[0])
    assert seen[4] == pytest.approx(base) and seen[5] == pytest.approx(base / 2)  # after generation 6
    assert seen[11] == pytest.approx(max(base / 4, learner.width))  # after 12
    assert float(learner.criterion[1]) == pytest.approx(base)  # the unmasked learner untouched


def test_batched_equals_loop_for_four_learners():
    steps = 900
    cfg, sim, learner = _setup(["seeds=4"])
    _run(cfg, sim, learner, steps)
    for i in range(4):
        c1, s1, l1 = _setup(["seeds=4"], members=torch.tensor([i]))
        _run(c1, s1, l1, steps)
        assert torch.equal(l1.consequents()[0], learner.consequents()[i])
        assert int(l1.generations[0]) == int(learner.generations[i])
        assert int(l1.situations[0]) == int(learner.situations[i])
        assert torch.allclose(s1.state.pose[0], sim.state.pose[i])


def test_deterministic():
    outs = []
    for _ in range(2):
        cfg, sim, learner = _setup(["seeds=3"])
        _run(cfg, sim, learner, 700)
        outs.append((learner.consequents().clone(), learner.generations.clone(), sim.state.pose.clone()))
    assert all(torch.equal(a, b) for a, b in zip(outs[0], outs[1]))


def test_phases_cover_backing_and_trials():
    cfg, sim, learner = _setup(["seeds=4"])
    seen = set()
    _run(cfg, sim, learner, 600, lambda t, obs: seen.update(learner.phase.tolist()))
    assert {BACK, TRIAL} <= seen
    for i in range(learner.P):  # one trial record per finished GA generation, numbered 1, 2, ...
        gens = [tr["generation"] for tr in learner.trials if tr["learner"] == i and tr["kind"] == "ga"]
        assert len(gens) >= 1 and gens == list(range(1, len(gens) + 1))
        running = int(learner.phase[i]) == TRIAL  # a generation under trial is counted, not recorded
        assert int(learner.generations[i]) in ((len(gens), len(gens) + 1) if running else (len(gens),))


@pytest.mark.slow
def test_learns_the_right_turn():
    """16 seeds on P1's right-turn corridor (fig 11): at least 80 % escape within 20 000 steps
    (33 simulated minutes). Measured: 14 of 16 (87.5 %), 16 +- 5 GA generations; the other two
    keep solving the corner with memory chunks that fail again just after it."""
    cfg, sim, learner = _setup(["seeds=16"])
    for _ in range(20):
        _run(cfg, sim, learner, 1000)
        if bool((learner.escape_step >= 0).all()):
            break
    assert float((learner.escape_step >= 0).float().mean()) >= 0.8
