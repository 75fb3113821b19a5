"""Legged soccer physics: step table, delay, ball friction and bounces, goals, pushes, kicks.

Every expected number is worked out by hand in the comments (P0 field: 3 m x 2 m, so the
side walls are at y = +-1.0, the end walls at x = +-1.5, posts at (+-1.5, +-0.3); ball radius
r = 0.04, robot radius R = 0.1, step time dt = 0.25 s).
"""

from __future__ import annotations

import math

import pytest
import torch

from fuzzyrl.envs.legged import COMMANDS, SoccerSim, p0_config
from fuzzyrl.envs.legged.config import DEFAULT_STEP_TABLE

STAND = COMMANDS.index("stand")
FAR_BALL = (-1.2, 0.85)  # out of the way


def make(n=1, *, noise=False, **cfg):
    c = p0_config(noise=noise)
    for group, values in cfg.items():
        for k, v in values.items():
            setattr(getattr(c, group), k, v)
        getattr(c, group).__post_init__()
    return SoccerSim(c, num_fields=n)


def place(sim, robot, ball, vel=(0.0, 0.0)):
    n = sim.num_robots
    sim.set_state(
        robot_pose=torch.tensor([robot] * n, dtype=torch.float32),
        ball_pos=torch.tensor([ball] * n, dtype=torch.float32),
        ball_vel=torch.tensor([vel] * n, dtype=torch.float32),
    )


def cmd(sim, name):
    sim.step(torch.full((sim.num_robots,), COMMANDS.index(name), dtype=torch.long))


@pytest.mark.parametrize("name", [c for c in COMMANDS if c not in ("kick", "stand", "stand_up")])
def test_step_table_exact_with_one_step_delay(name):
    sim = make()
    th0 = 0.3
    place(sim, (0.0, 0.0, th0), FAR_BALL)
    cmd(sim, name)  # runs the buffered "stand": the robot must not move yet (P0: one-step delay)
    assert torch.allclose(sim.state.pose[0], torch.tensor([0.0, 0.0, th0]), atol=1e-7)
    cmd(sim, "stand")  # now `name` runs
    dx, dy, dth = DEFAULT_STEP_TABLE[COMMANDS.index(name)]
    mid = th0 + dth / 2  # the step is taken along the mid-step heading
    want = torch.tensor([dx * math.cos(mid) - dy * math.sin(mid), dx * math.sin(mid) + dy * math.cos(mid), th0 + dth])
    assert torch.allclose(sim.state.pose[0], want, atol=2e-7)


@pytest.mark.parametrize("delay", [0, 2])
def test_configurable_delay(delay):
    sim = make(robot={"delay": delay})
    place(sim, (0.0, 0.0, 0.0), FAR_BALL)
    x = []
    for k in range(4):
        cmd(sim, "forward" if k == 0 else "stand")
        x.append(sim.state.pose[0, 0].item())
    want = [0.0] * delay + [0.05] * (4 - delay)  # forward (5 cm) runs at step `delay`
    assert x == pytest.approx(want, abs=1e-7)


def test_ball_rolls_with_constant_friction_hand_computed():
    # v0 = 1 m/s, friction a = 0.6 m/s²: after t = 1 s (4 steps) x = v0 t - a t²/2 = 0.7,
    # v = 0.4; it stops at t = v0/a = 1.667 s having rolled v0²/(2a) = 0.8333 m.
    for substeps in (1, 2, 7):
        sim = make(ball={"substeps": substeps})
        place(sim, (-1.2, -0.8, 0.0), (-0.4, 0.0), vel=(1.0, 0.0))
        for _ in range(4):
            cmd(sim, "stand")
        assert sim.state.ball_pos[0, 0].item() == pytest.approx(-0.4 + 0.7, abs=1e-5)
        assert sim.state.ball_vel[0, 0].item() == pytest.approx(0.4, abs=1e-5)
        for _ in range(6):
            cmd(sim, "stand")
        assert sim.state.ball_pos[0, 0].item() == pytest.approx(-0.4 + 1 / 1.2, abs=1e-5)
        assert sim.state.ball_vel[0].abs().max().item() == 0.0


@pytest.mark.parametrize("substeps", [1, 2])
def test_wall_bounce_hand_computed(substeps):
    # friction 0, restitution 0.6. Ball at y = 0.8 moving (0.5, 1.0) m/s; contact with the top
    # wall at y = 1.0 - r = 0.96 after 0.16 m of its 0.25 m rise; the remaining 0.09 m come back
    # at 0.6 of the normal speed: y = 0.96 - 0.6 * 0.09 = 0.906. The tangential speed is kept:
    # x = 0.5 * 0.25 = 0.125 and v = (0.5, -0.6).
    sim = make(ball={"friction": 0.0, "substeps": substeps})
    place(sim, (-1.2, -0.8, 0.0), (0.0, 0.8), vel=(0.5, 1.0))
    cmd(sim, "stand")
    assert sim.state.ball_pos[0].tolist() == pytest.approx([0.125, 0.906], abs=1e-5)
    assert sim.state.ball_vel[0].tolist() == pytest.approx([0.5, -0.6], abs=1e-5)


def test_post_bounce_and_no_goal():
    # aimed at the centre of the post at (1.5, 0.3) (radius 0.02): contact at x = 1.5 - 0.06
    # after 0.24 m of the 0.25 m step; back by 0.6 * 0.01 m: x = 1.434, v = -0.6 m/s
    sim = make(ball={"friction": 0.0, "substeps": 1})
    place(sim, (-1.2, -0.8, 0.0), (1.2, 0.3), vel=(1.0, 0.0))
    cmd(sim, "stand")
    assert sim.state.ball_pos[0].tolist() == pytest.approx([1.434, 0.3], abs=1e-5)
    assert sim.state.ball_vel[0].tolist() == pytest.approx([-0.6, 0.0], abs=1e-5)
    assert sim.state.goal[0].item() == 0


@pytest.mark.parametrize(
    "y, goal",
    [
        (0.0, 1),  # centre of the mouth
        (0.235, 1),  # clears the post (contact distance 0.06) by 5 mm
        (-0.235, 1),
        (0.3, 0),  # straight into the post
        (0.45, 0),  # into the end wall beside the goal
    ],
)
def test_goal_detection_at_the_posts(y, goal):
    sim = make(ball={"friction": 0.0})
    place(sim, (-1.2, -0.8, 0.0), (1.3, y), vel=(1.0, 0.0))
    for _ in range(4):
        cmd(sim, "stand")
    assert sim.state.goal[0].item() == goal
    assert sim.terminated()[0].item() == bool(goal)


def test_goal_needs_the_whole_ball_over_the_line():
    sim = make()
    place(sim, (-1.2, -0.8, 0.0), (1.52, 0.0))  # centre over the line, ball not (1.52 - 0.04 < 1.5)
    cmd(sim, "stand")
    assert sim.state.goal[0].item() == 0
    place(sim, (-1.2, -0.8, 0.0), (1.55, 0.0))  # 1.55 - 0.04 > 1.5
    cmd(sim, "stand")
    assert sim.state.goal[0].item() == 1
    assert sim.goal_steps()[0].item() == sim.t[0].item() == 2  # the episode step it fell at


def test_own_goal_is_scored_against():
    sim = make()
    place(sim, (-1.2, -0.8, 0.0), (-1.55, 0.0))
    cmd(sim, "stand")
    assert sim.state.goal[0].item() == -1
    assert sim.goal_for_robot()[0].item() == -1
    assert sim.reward[0].item() == pytest.approx(sim.config.rewards.own_goal, abs=0.5)


def test_walking_into_the_ball_pushes_it_hand_computed():
    # fast_forward moves the robot 0.08 m in 0.25 s (0.32 m/s). The ball 0.16 m ahead is then
    # 0.08 m from the robot's centre, inside contact (R + r = 0.14): it is moved to 0.08 + 0.14
    # = 0.22 and leaves at push_gain * 0.32 = 0.384 m/s; it then rolls 0.384 * 0.25 - 0.6 *
    # 0.25² / 2 = 0.07725 m, to x = 0.29725, at 0.384 - 0.15 = 0.234 m/s.
    sim = make()
    place(sim, (0.0, 0.0, 0.0), (0.16, 0.0))
    cmd(sim, "fast_forward")
    cmd(sim, "stand")
    assert sim.state.pose[0, 0].item() == pytest.approx(0.08, abs=1e-6)
    assert sim.state.ball_pos[0].tolist() == pytest.approx([0.29725, 0.0], abs=1e-5)
    assert sim.state.ball_vel[0].tolist() == pytest.approx([0.234, 0.0], abs=1e-5)


def test_kick_in_the_kick_zone_hand_computed():
    # ball 0.181 m away at bearing 0.11 rad: within reach (0.14 + 0.07) and angle (0.45); the
    # kick gives 1.6 m/s along the heading; in the rest of the step the ball rolls
    # 1.6 * 0.25 - 0.6 * 0.25² / 2 = 0.38125 m, to x = 0.56125, at 1.45 m/s.
    sim = make()
    place(sim, (0.0, 0.0, 0.0), (0.18, 0.02))
    cmd(sim, "kick")
    cmd(sim, "stand")
    assert sim.state.ball_pos[0].tolist() == pytest.approx([0.56125, 0.02], abs=1e-5)
    assert sim.state.ball_vel[0].tolist() == pytest.approx([1.45, 0.0], abs=1e-5)


@pytest.mark.parametrize("ball", [(0.3, 0.0), (0.1, 0.12)])  # too far; beside, bearing 0.88 rad
def test_kick_out_of_the_kick_zone_does_nothing(ball):
    sim = make()
    place(sim, (0.0, 0.0, 0.0), ball)
    cmd(sim, "kick")
    cmd(sim, "stand")
    assert sim.state.ball_vel[0].abs().max().item() == 0.0


def test_walls_stop_the_robot():
    sim = make()
    place(sim, (1.0, 0.5, math.pi / 2), FAR_BALL)
    for _ in range(20):
        cmd(sim, "fast_forward")
    assert sim.state.pose[0, 1].item() == pytest.approx(1.0 - 0.1, abs=1e-6)  # y = W/2 - R


def test_a_ball_pinned_against_a_wall_stops_the_robot():
    sim = make()
    place(sim, (0.0, 0.75, math.pi / 2), (0.0, 0.955))
    for _ in range(10):
        cmd(sim, "forward")
    y_ball, y_robot = sim.state.ball_pos[0, 1].item(), sim.state.pose[0, 1].item()
    assert y_ball <= 0.96 + 1e-6  # the ball stays inside the wall
    assert y_ball - y_robot == pytest.approx(0.14, abs=1e-4)  # robot held at contact distance


def test_robots_of_one_field_do_not_overlap():
    c = p0_config(noise=False, robots_per_field=2)
    sim = SoccerSim(c, num_fields=1)
    sim.set_state(robot_pose=torch.tensor([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]), ball_pos=torch.tensor([FAR_BALL]))
    cmd(sim, "stand")
    d = (sim.state.pose[0, :2] - sim.state.pose[1, :2]).norm().item()
    assert d == pytest.approx(0.2, abs=1e-6)  # 2R


def test_falls_blind_the_robot_and_need_stand_up_steps():
    sim = make(robot={"fall_prob": 1.0, "standup_steps": 3}, noise=True)
    place(sim, (0.0, 0.0, 0.0), (0.5, 0.0))
    cmd(sim, "forward")
    assert sim.fallen[0].item()
    sim.set_noise(False)  # no new falls
    for _ in range(10):
        cmd(sim, "forward")
    assert sim.state.pose[0, 0].item() == pytest.approx(0.0, abs=0.02)  # forward does nothing while down
    assert sim.local_map[0, 0, 3].item() < 0.5  # blind: the ball's certainty decays
    for _ in range(3):
        cmd(sim, "stand_up")
    cmd(sim, "stand")  # the last stand_up runs (delay)
    assert not sim.fallen[0].item()


def test_motion_noise_has_the_configured_spread():
    # forward: dx = 0.05, std = rel * |dx| + abs = 0.1 * 0.05 + 0.003 = 0.008 m; dtheta std 0.01
    n = 4000
    sim = make(n, noise=True)
    place(sim, (0.0, 0.0, 0.0), FAR_BALL)
    cmd(sim, "forward")
    cmd(sim, "stand")
    pose = sim.state.pose
    assert pose[:, 0].mean().item() == pytest.approx(0.05, abs=0.0006)
    assert pose[:, 0].std().item() == pytest.approx(0.008, rel=0.06)
    assert pose[:, 2].std().item() == pytest.approx(0.01, rel=0.06)


def test_a_ball_rolling_into_a_standing_robot_bounces_off_it():
    # ball at x = -0.5 rolling at 1 m/s (friction 0) toward a robot at the origin: contact at
    # x = -(R + r) = -0.14 after 0.36 m... it reaches -0.25 after one step and -0.14 during
    # the second (0.11 m of its 0.25 m); it comes back at robot_restitution 0.3:
    # x = -0.14 - 0.3 * 0.14 = -0.182, v = -0.3 m/s
    sim = make(ball={"friction": 0.0, "substeps": 1})
    place(sim, (0.0, 0.0, math.pi), (-0.5, 0.0), vel=(1.0, 0.0))
    cmd(sim, "stand")
    cmd(sim, "stand")
    assert sim.state.ball_pos[0].tolist() == pytest.approx([-0.182, 0.0], abs=1e-5)
    assert sim.state.ball_vel[0].tolist() == pytest.approx([-0.3, 0.0], abs=1e-5)
