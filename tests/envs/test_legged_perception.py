"""Head camera and local map B(θ, d, s, CV): geometry, field of view, detection range, certainty
decay, odometry of remembered objects, head control, P2 feature events, noise statistics."""

from __future__ import annotations

import math

import pytest
import torch

from fuzzyrl.envs.legged import COMMANDS, SoccerSim, p0_config, p2_config

FOV = math.radians(57.6)
FOCAL = 88.0 / math.tan(FOV / 2)  # image 176 px wide


def look(sim, robot, ball, pan=0.0):
    """Teleport (all robots) and look once with the head at ``pan``."""
    n = sim.num_robots
    sim.state.pan.fill_(pan)
    sim.set_state(robot_pose=torch.tensor([robot] * n), ball_pos=torch.tensor([ball] * n))


def bearing(robot, point):
    return math.remainder(math.atan2(point[1] - robot[1], point[0] - robot[0]) - robot[2], 2 * math.pi)


def test_records_match_geometry():
    cfg = p0_config(noise=False)
    sim = SoccerSim(cfg, num_fields=1)
    robot, ball = (-0.3, 0.1, 0.2), (0.4, 0.3)
    look(sim, robot, ball)
    lm = sim.local_map[0]
    d = math.dist(robot[:2], ball)
    # ball: a sphere of radius 4 cm, blob area pi (f r / d)^2
    assert lm[0].tolist() == pytest.approx([bearing(robot, ball), d, math.pi * (FOCAL * 0.04 / d) ** 2, 1.0], rel=1e-5, abs=5e-6)
    # target goal (1.5, 0): a 0.6 x 0.3 m mouth seen at incidence cos = |dx| / d
    g = (1.5, 0.0)
    dg = math.dist(robot[:2], g)
    s_goal = (FOCAL * 0.6 * abs(g[0] - robot[0]) / dg**2) * (FOCAL * 0.3 / dg)
    assert lm[1].tolist() == pytest.approx([bearing(robot, g), dg, s_goal, 1.0], rel=1e-5, abs=5e-6)
    # landmark top right at (1.5, 1.1): a cylinder 0.1 m wide, 0.2 m tall
    lmk = (1.5, 1.1)
    dl = math.dist(robot[:2], lmk)
    assert lm[5].tolist() == pytest.approx([bearing(robot, lmk), dl, FOCAL**2 * 0.1 * 0.2 / dl**2, 1.0], rel=1e-5, abs=5e-6)
    # own goal behind the robot: never seen, all zeros
    assert lm[2].tolist() == [0.0, 0.0, 0.0, 0.0]


@pytest.mark.parametrize("pan", [0.0, 0.7, -1.2])
def test_field_of_view_limits(pan):
    sim = SoccerSim(p0_config(noise=False), num_fields=4)
    robot = (-1.0, 0.0, 0.0)
    # ball 0.8 m away at camera-relative bearings just inside / just outside half the FOV
    angles = [pan + FOV / 2 - 0.01, pan + FOV / 2 + 0.01, pan - FOV / 2 + 0.01, pan - FOV / 2 - 0.01]
    balls = [(robot[0] + 0.8 * math.cos(a), 0.8 * math.sin(a)) for a in angles]
    sim.state.pan.fill_(pan)
    sim.set_state(robot_pose=torch.tensor([robot] * 4), ball_pos=torch.tensor(balls))
    assert sim.local_map[:, 0, 3].tolist() == [1.0, 0.0, 1.0, 0.0]


def test_detection_range_follows_the_pixel_threshold():
    # the ball is detected while pi (f r / d)^2 >= min_pixels = 8: d <= f r sqrt(pi / 8)
    d_max = FOCAL * 0.04 * math.sqrt(math.pi / 8)
    assert d_max == pytest.approx(4.01, abs=0.01)
    sim = SoccerSim(p2_config(noise=False), num_fields=2)  # 4 m x 3 m: room for 4.1 m
    robot = (-1.9, -1.4, math.atan2(2.6, 3.5))
    u = (math.cos(robot[2]), math.sin(robot[2]))
    balls = [(robot[0] + (d_max - 0.05) * u[0], robot[1] + (d_max - 0.05) * u[1]), (robot[0] + (d_max + 0.05) * u[0], robot[1] + (d_max + 0.05) * u[1])]
    sim.set_state(robot_pose=torch.tensor([robot] * 2), ball_pos=torch.tensor(balls))
    assert sim.local_map[:, 0, 3].tolist() == [1.0, 0.0]


def test_certainty_decays_exponentially_when_unseen():
    cfg = p0_config(noise=False)
    sim = SoccerSim(cfg, num_fields=1)
    robot = (0.0, 0.0, 0.0)
    look(sim, robot, (0.5, 0.0))
    assert sim.local_map[0, 0, 3].item() == 1.0
    # the ball disappears behind the robot; the robot keeps looking ahead without moving
    sim.set_state(ball_pos=torch.tensor([[-0.5, 0.0]]), clear_map=False)
    stand = torch.tensor([COMMANDS.index("stand")])
    for k in range(1, 9):
        sim.step(stand, head=2)  # head forward
        cv = sim.local_map[0, 0, 3].item()
        assert cv == pytest.approx(math.exp(-k * cfg.robot.step_time / cfg.perception.cv_tau), rel=1e-5)
        assert sim.local_map[0, 0, :2].tolist() == pytest.approx([0.0, 0.5], abs=1e-6)  # remembered


def test_remembered_objects_move_with_the_robot():
    # turning right 15 deg per step with the head forward: a landmark that leaves the view keeps
    # its (noise-free) true bearing through odometry, with decaying certainty
    sim = SoccerSim(p0_config(noise=False), num_fields=1)
    robot = (0.0, 0.0, 0.3)
    look(sim, robot, (-1.0, -0.8))
    lmk = (1.5, 1.1)  # object 5 at bearing atan2(1.1, 1.5) - 0.3 = 0.33: seen now
    assert sim.local_map[0, 5, 3].item() == 1.0
    turn = torch.tensor([COMMANDS.index("turn_right")])
    for _ in range(5):  # the first step runs the buffered stand (delay): then four turns
        sim.step(turn, head=2)
    pose = sim.state.pose[0].tolist()
    lm = sim.local_map[0, 5]
    assert lm[3].item() == pytest.approx(math.exp(-4 * 0.25 / 1.5), rel=1e-5)  # unseen for 4 steps
    assert lm[0].item() == pytest.approx(bearing(pose, lmk), abs=1e-5)
    assert lm[0].item() == pytest.approx(0.3326 + 4 * math.radians(15), abs=1e-3)
    assert lm[1].item() == pytest.approx(math.dist(pose[:2], lmk), abs=1e-5)


def test_odometry_off_keeps_records_fixed_in_the_robot_frame():
    cfg = p0_config(noise=False)
    cfg.perception.odometry = False
    sim = SoccerSim(cfg, num_fields=1)
    look(sim, (0.0, 0.0, 0.3), (-1.0, -0.8))
    before = sim.local_map[0, 5, :2].clone()
    for _ in range(4):
        sim.step(torch.tensor([COMMANDS.index("turn_right")]), head=2)
    assert torch.allclose(sim.local_map[0, 5, :2], before, atol=1e-6)


def test_head_scans_between_its_limits_and_tracks_the_ball():
    cfg = p0_config(noise=False)
    per = cfg.perception
    sim = SoccerSim(cfg, num_fields=1)
    look(sim, (0.0, 0.0, 0.0), (-1.0, 0.5))  # ball behind: never found, the head scans
    pans = []
    for _ in range(30):
        sim.step(torch.tensor([COMMANDS.index("stand")]), head=1)
        pans.append(sim.head_pan[0].item())
    assert max(pans) == pytest.approx(per.pan_limit) and min(pans) == pytest.approx(-per.pan_limit)
    assert max(abs(b - a) for a, b in zip(pans, pans[1:])) <= per.pan_speed + 1e-6
    # tracking: the head turns (at pan_speed per step) until it points at the ball
    look(sim, (0.0, 0.0, 0.0), (0.6, 0.3))
    for _ in range(6):
        sim.step(torch.tensor([COMMANDS.index("stand")]), head=0)
    assert sim.head_pan[0].item() == pytest.approx(math.atan2(0.3, 0.6), abs=1e-5)


@pytest.mark.parametrize(
    "robot, ball, state",
    [
        ((0.0, 0.0, math.pi), (0.8, 0.2), 0),  # ball behind the robot: not found
        ((-1.0, 0.5, 0.0), (0.2, 0.6), 8),  # found, 1.2 m away: not near, not "behind"
        ((0.0, 0.0, math.pi / 2), (0.0, 0.25), 12),  # found and near, goal to the side
        ((0.2, 0.0, 0.0), (1.0, 0.0), 10),  # behind the ball on the ball-goal line, 0.8 m away
        ((0.6, 0.0, 0.0), (1.0, 0.0), 11),  # behind and aligned at 0.4 m, not yet near (0.3 m)
        ((0.0, 0.15, -0.5), (0.25, 0.0), 14),  # near, roughly behind (0.5 rad), not aligned
        ((0.75, 0.0, 0.0), (1.0, 0.0), 15),  # near, behind and aligned: ready to kick
    ],
)
def test_p2_feature_events_on_constructed_poses(robot, ball, state):
    sim = SoccerSim(p0_config(noise=False), num_fields=1)
    look(sim, robot, ball)
    assert sim.feature_state[0].item() == state
    bits = [(state >> 3) & 1, (state >> 2) & 1, (state >> 1) & 1, state & 1]
    assert sim.features[0].tolist() == [bool(b) for b in bits]


def test_measurement_noise_is_gaussian_with_the_configured_spread():
    cfg = p0_config()
    n = 8000
    sim = SoccerSim(cfg, num_fields=n)
    robot, ball = (0.0, 0.0, 0.0), (0.8, 0.0)
    look(sim, robot, ball)
    lm = sim.local_map[:, 0]
    assert bool((lm[:, 3] == 1).all())
    err_b = lm[:, 0] / cfg.perception.bearing_noise  # true bearing 0
    err_d = (lm[:, 1] / 0.8 - 1) / cfg.perception.distance_noise
    for z in (err_b, err_d):
        assert z.mean().abs().item() < 0.05 and z.std().item() == pytest.approx(1.0, abs=0.03)
        zs = z.sort().values.double()
        cdf = 0.5 * (1 + torch.erf(zs / math.sqrt(2)))
        ks = (cdf - torch.arange(1, n + 1, dtype=torch.float64) / n).abs().max().item()
        assert ks < 0.02  # 5 % critical value at n = 8000 is 0.015
    # robots 0..7 see different noise, and the same noise in a batch of 8
    small = SoccerSim(cfg, num_fields=8)
    look(small, robot, ball)
    assert torch.equal(small.local_map, sim.local_map[:8])
    assert len(set(small.local_map[:, 0, 0].tolist())) == 8


def test_long_unseen_objects_are_forgotten():
    # CV = exp(-k dt / tau) drops below forget_cv = 1e-3 after k = ceil(ln(1e3) / (0.25 / 1.5)) = 42
    cfg = p0_config(noise=False)
    sim = SoccerSim(cfg, num_fields=1)
    look(sim, (0.0, 0.0, 0.0), (0.5, 0.0))
    sim.set_state(ball_pos=torch.tensor([[-0.5, 0.0]]), clear_map=False)
    stand = torch.tensor([COMMANDS.index("stand")])
    k_forget = math.ceil(math.log(1 / cfg.perception.forget_cv) / (cfg.robot.step_time / cfg.perception.cv_tau))
    for k in range(1, k_forget + 1):
        sim.step(stand, head=2)
        if k == k_forget - 1:
            assert sim.local_map[0, 0, 3].item() > 0
    assert sim.local_map[0, 0].tolist() == [0.0, 0.0, 0.0, 0.0]
