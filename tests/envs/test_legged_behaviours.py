"""Scripted behaviours do what their names say; P0's attacker FSM scores; starts and plays."""

from __future__ import annotations

import math

import pytest
import torch

from fuzzyrl.config import ConfigError
from fuzzyrl.envs.legged import (
    BEHAVIOURS,
    PLAYS,
    STARTS,
    AttackerFSM,
    FSMConfig,
    SoccerSim,
    p0_config,
    p2_config,
)
from fuzzyrl.envs.legged.behaviours import FSM_STATES
from fuzzyrl.envs.legged.ids import Command

GOAL = (2.0, 0.0)  # the target goal on P2's 4 m x 3 m field


def run(name, robot, ball, steps, *, n=1, noise=False, cfg=None):
    """Run behaviour ``name`` for ``steps`` primitive steps; returns the sim and trajectories."""
    sim = SoccerSim(cfg or p2_config(noise=noise), num_fields=n)
    sim.set_state(robot_pose=torch.tensor([robot] * n), ball_pos=torch.tensor([ball] * n))
    beh = torch.full((n,), BEHAVIOURS.index(name))
    sim.start_behaviour()
    poses, balls = [sim.state.pose.clone()], [sim.state.ball_pos.clone()]
    for _ in range(steps):
        sim.act(beh)
        sim.step()
        poses.append(sim.state.pose.clone())
        balls.append(sim.state.ball_pos.clone())
    return sim, torch.stack(poses), torch.stack(balls)


def ang(a):
    return math.remainder(a, 2 * math.pi)


def test_find_ball_turns_in_place_to_face_the_ball():
    sim, poses, _ = run("find_ball", (0.0, 0.0, 0.0), (-1.0, 0.3), 40)
    lm = sim.local_map[0, 0]
    assert lm[3].item() == 1.0 and abs(lm[0].item()) <= 0.25  # found and faced (face_angle 0.2 + a step)
    assert (poses[:, 0, :2] - poses[0, 0, :2]).abs().max().item() < 1e-5  # turned in place


def test_look_for_ball_sweeps_the_head_before_turning():
    cfg = p2_config(noise=False)
    sim, poses, _ = run("look_for_ball", (0.0, 0.0, 0.0), (-1.0, -0.2), 40, cfg=cfg)
    scan = sim.behaviour_config.scan_steps
    assert torch.equal(poses[: scan + 1, 0], poses[:1, 0].expand(scan + 1, 3))  # stands while scanning
    assert sim.local_map[0, 0, 3].item() == 1.0 and abs(sim.local_map[0, 0, 0].item()) <= 0.25


def test_chase_ball_closes_in():
    sim, poses, balls = run("chase_ball", (-1.5, -1.0, 1.0), (0.5, 0.5), 60, n=16, noise=True)
    dist = (balls[..., :2] - poses[..., :2]).norm(dim=-1)  # [T, n]
    assert bool((dist[25] < dist[0] - 1.0).all())
    assert bool((dist.min(0).values < 0.2).all())  # reached the ball (contact at 0.14 m)


def test_approach_ball_stops_close_and_faces_it():
    sim, poses, balls = run("approach_ball", (-1.0, 0.0, 0.0), (0.5, 0.3), 60)
    lm = sim.local_map[0, 0]
    assert 0.14 < lm[1].item() <= 0.3 and abs(lm[0].item()) <= 0.25
    assert (balls[-1, 0] - balls[0, 0]).norm().item() < 1e-6  # did not touch it


@pytest.mark.parametrize("robot", [(0.0, 0.6, 0.0), (0.9, -0.5, math.pi / 2), (1.0, 0.1, math.pi)])
def test_align_with_goal_gets_behind_the_ball_on_the_goal_line(robot):
    ball = (0.5, 0.0)
    sim, poses, balls = run("align_with_goal", robot, ball, 150)
    q, b = sim.state.pose[0].tolist(), sim.state.ball_pos[0].tolist()
    to_ball = math.atan2(b[1] - q[1], b[0] - q[0])
    to_goal = math.atan2(GOAL[1] - b[1], GOAL[0] - b[0])
    assert abs(ang(to_ball - to_goal)) < 0.25  # robot, ball and goal on one line, in that order
    assert 0.14 < math.dist(q[:2], b) < 0.35
    assert abs(ang(q[2] - to_goal)) < 0.4  # facing the goal
    assert math.dist(b, ball) < 0.1  # the ball stayed (roughly) where it was
    assert sim.features[0, 2].item()  # P2's "robot behind the ball"


def test_kick_ball_scores_from_close_in_front_of_the_goal():
    n = 16
    sim, _, balls = run("kick_ball", (1.3, 0.1, 0.0), (1.5, 0.05), 30, n=n, noise=True)
    assert sim.goal_for_robot().eq(1).float().mean().item() >= 0.9
    speed = (balls[1:] - balls[:-1]).norm(dim=-1) / 0.25
    assert bool((speed.max(0).values > 1.0).all())  # kicked, not pushed (a push is 0.4 m/s)


def test_dribble_ball_walks_the_ball_into_the_goal():
    sim, poses, balls = run("dribble_ball", (0.6, 0.2, 0.0), (0.8, 0.15), 80, n=16, noise=True)
    assert sim.goal_for_robot().eq(1).float().mean().item() >= 0.8
    assert (poses[1:, :, :2] - poses[:-1, :, :2]).norm(dim=-1).max().item() > 0.06  # fast walk


def test_look_for_goal_finds_the_goal_and_keeps_the_ball_close():
    sim, _, _ = run("look_for_goal", (0.0, 0.0, math.pi), (-0.2, 0.0), 40)
    assert sim.local_map[0, 1, 3].item() >= 0.5
    assert sim.local_map[0, 0, 1].item() < 0.4


def test_backward_look_steps_back_then_stands():
    sim, poses, _ = run("backward_look", (0.0, 0.0, 0.0), (1.0, 1.0), 12)
    k = sim.behaviour_config.backward_steps
    assert poses[-1, 0, 0].item() == pytest.approx(-0.04 * k, abs=1e-5)  # backward is 4 cm


def test_every_behaviour_stands_up_after_a_fall():
    cfg = p2_config(noise=False)
    sim = SoccerSim(cfg, num_fields=len(BEHAVIOURS))
    sim.state.fallen.fill_(3)
    sim.act(torch.arange(len(BEHAVIOURS)))
    assert sim.state.cmd.tolist() == [int(Command.STAND_UP)] * len(BEHAVIOURS)


def test_behaviour_level_step_runs_until_the_feature_state_changes():
    sim = SoccerSim(p2_config(), num_fields=64)
    sim.reset(start="play2")
    s0 = sim.feature_state.clone()
    steps = sim.step_behaviour(torch.full((64,), BEHAVIOURS.index("chase_ball")), max_steps=200).clone()
    assert bool((steps >= 1).all()) and bool((steps <= 200).all())
    ended = (sim.feature_state != s0) | sim.terminated() | (steps == 200)
    assert bool(ended.all())
    assert torch.equal(sim.t, steps)  # a fresh episode: t counts exactly those steps


def test_p0_attacker_fsm_scores_from_the_real_robot_scenario():
    # P0 §5: attacker near its own goal, ball at the other side; 100 seeds, 2000-step limit
    sim = SoccerSim(p0_config(), num_fields=100)
    sim.reset(start="p0")
    out = AttackerFSM(sim).run(max_steps=2000)
    rate = out["scored"].float().mean().item()
    steps = out["steps"][out["scored"]].float()
    assert rate >= 0.8, f"scored in {rate:.0%} of 100 seeds"
    assert out["own_goal"].float().mean().item() <= 0.05
    print(f"P0 FSM: scored {rate:.0%}, mean {steps.mean():.0f} / median {steps.median():.0f} primitive steps")


def test_fsm_visits_p0s_sequence_of_states():
    sim = SoccerSim(p0_config(noise=False), num_fields=1)
    sim.set_state(robot_pose=torch.tensor([[-1.2, 0.0, math.pi / 2]]), ball_pos=torch.tensor([[0.8, 0.3]]))
    out = AttackerFSM(sim).run(max_steps=400, record=True)
    seq = [FSM_STATES[s] for s in out["fsm_state"][:, 0].tolist()]
    firsts = [seq.index(s) for s in ("LB", "AB", "AG", "KB")]
    assert firsts == sorted(firsts)  # LB -> AB -> ... AG -> KB (LG is skipped if the goal is known)
    assert out["scored"][0].item()


def test_fsm_transition_table_is_configurable_and_checked():
    # no LG and no BL: AB goes straight to AG when near, and back to LB when the ball is lost
    rows = [["any", "fallen", "SU"], ["SU", "standing", "LB"], ["LB", "ball_seen", "AB"], ["AB", "ball_near", "AG"],
            ["AB", "ball_lost", "LB"], ["AG", "aligned", "KB"], ["AG", "ball_far", "AB"], ["KB", "ball_far", "AB"]]
    sim = SoccerSim(p0_config(), num_fields=32)
    sim.reset(start="p0")
    fsm = AttackerFSM(sim, FSMConfig(transitions=rows))
    out = fsm.run(max_steps=1500, record=True)
    visited = set(out["fsm_state"].flatten().tolist())
    assert FSM_STATES.index("LG") not in visited and FSM_STATES.index("BL") not in visited
    assert out["scored"].float().mean().item() >= 0.5
    with pytest.raises(ConfigError, match="predicate 'ball_gone'"):
        FSMConfig(transitions=[["AB", "ball_gone", "LB"]])
    with pytest.raises(ConfigError, match="state_behaviours"):
        FSMConfig(state_behaviours=["find_ball"])


@pytest.mark.parametrize("field", ["p0", "p2"])
def test_plays_are_placed_in_field_units(field):
    cfg = p0_config(noise=False) if field == "p0" else p2_config(noise=False)
    hl, hw = cfg.field.length / 2, cfg.field.width / 2
    sim = SoccerSim(cfg, num_fields=5)
    names = sorted(PLAYS)
    sim.reset(start=names)
    for k, name in enumerate(names):
        x0, _, y0, _, t0, _ = PLAYS[name].robot
        bx, _, by, _ = PLAYS[name].ball
        x, y, th = sim.state.pose[k].tolist()
        assert [x, y, ang(th - t0)] == pytest.approx([x0 * hl, y0 * hw, 0.0], abs=1e-5)
        assert sim.state.ball_pos[k].tolist() == pytest.approx([bx * hl, by * hw], abs=1e-5)


def test_random_starts_are_seeded_and_inside_their_boxes():
    cfg = p0_config()
    a = SoccerSim(cfg, num_fields=256)
    a.reset(start="p0")
    b = SoccerSim(cfg, num_fields=256)
    b.reset(start="p0")
    assert torch.equal(a.state.pose, b.state.pose) and torch.equal(a.state.ball_pos, b.state.ball_pos)
    x0, x1, y0, y1, _, _ = STARTS["p0"].robot
    x = a.state.pose[:, 0] / 1.5
    assert bool(((x >= x0 - 1e-6) & (x <= x1 + 1e-6)).all())
    assert (a.state.ball_pos[:, 0] / 1.5).min().item() >= STARTS["p0"].ball[0] - 1e-6
    a.reset(start="p0")  # the next episode draws new placements
    assert not torch.equal(a.state.pose, b.state.pose)
    c = SoccerSim(p0_config(seed=1), num_fields=256)
    c.reset(start="p0")
    assert not torch.equal(c.state.pose, b.state.pose)
