"""The wheeled simulator: kinematics, collisions, sensors, noise, resets, masks, tasks, pictures.

Numbers are worked out in comments; the ray casts are checked against an exact float64
NumPy computation on random segment sets, and the no-tunnelling property with hypothesis.
"""

import math
import subprocess
import sys

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from oracles.wheeled_reference import footprint_overlaps, torch_sense, torch_step

from fuzzyrl.envs.wheeled import (
    Control,
    Map,
    MazeEscapeTask,
    Model,
    RangeSensor,
    SensorLayout,
    WallFollowTask,
    WheeledSim,
    capture_steps,
    make_state,
    p1_layout,
    p1_robot,
    p4_layout,
    p4_robot,
    reset,
    sense,
    step,
)
from fuzzyrl.envs.wheeled.kernels import SKIN

FAR = Map(name="open", segments=[[40.0, -1.0, 40.0, 1.0]], start=[[0.0, 0.0, 0.0]])  # 40 m: out of sensor range
ROOM = Map(
    name="room",
    segments=[[-1, -1, 1, -1], [1, -1, 1, 1], [1, 1, -1, 1], [-1, 1, -1, -1]],
    start=[[0.0, 0.0, 0.0]],
    goal=(0.6, 0.6, 0.1),
)
P4 = p4_layout()
# every test uses one of three kernels (P1 disc + P1 sonars, Pioneer + P4 sensors, and a random
# layout below): each distinct (footprint, ray clusters) pair compiles once, a few seconds cold


def sim_in(m, n=1, **kw):
    kw.setdefault("noise", False)
    return WheeledSim(m, n, **kw)


# ---- kinematics ----------------------------------------------------------------------------


def test_straight_line():
    sim = sim_in(FAR)
    for _ in range(10):  # 0.2 m/s for 10 x 0.1 s = 0.2 m
        sim.step(torch.tensor([[0.2, 0.2]]))
    assert sim.state.pose[0].tolist() == pytest.approx([0.2, 0.0, 0.0], abs=1e-6)
    assert float(sim.state.odometry[0]) == pytest.approx(0.2, abs=1e-6)
    assert float(sim.state.odometry_signed[0]) == pytest.approx(0.2, abs=1e-6)
    assert int(sim.state.step[0]) == 10 and not bool(sim.state.bumper[0])


@pytest.mark.parametrize("robot", [p1_robot(), p4_robot()], ids=["disc", "rect"])
def test_arc_matches_the_hand_computed_circle(robot):
    track = robot.wheel_track
    sim = sim_in(FAR, robot=robot, layout=P4 if robot.footprint == "rect" else None, dt=0.1)
    vl, vr = 0.1, 0.2
    for _ in range(20):
        sim.step(torch.tensor([[vl, vr]]))
    # v = 0.15 m/s, w = 0.1 / track rad/s, radius R = v / w; after t = 2 s the heading is w t
    # and the pose lies on the circle of radius R around (0, R): x = R sin(wt), y = R (1 - cos(wt))
    # (P1: track 0.22 m -> R = 0.33 m, wt = 0.90909 rad, x = 0.26035 m, y = 0.12723 m)
    w = (vr - vl) / track
    R = 0.15 / w
    th = w * 2.0
    assert sim.state.pose[0].tolist() == pytest.approx(
        [R * math.sin(th), R * (1 - math.cos(th)), th], abs=2e-6
    )
    assert float(sim.state.odometry[0]) == pytest.approx(0.15 * 2.0, abs=1e-6)  # arc length


def test_spin_in_place_and_heading_wraps():
    sim = sim_in(FAR)
    for _ in range(40):  # w = 0.2 / 0.22 rad/s for 4 s = 3.6364 rad -> wraps to 3.6364 - 2 pi
        sim.step(torch.tensor([[-0.1, 0.1]]))
    x, y, th = sim.state.pose[0].tolist()
    assert (x, y) == pytest.approx((0.0, 0.0), abs=1e-6)
    assert th == pytest.approx(0.2 / 0.22 * 4.0 - 2 * math.pi, abs=1e-5)
    assert float(sim.state.odometry[0]) == pytest.approx(0.0, abs=1e-7)


def test_commands_are_clipped_and_nan_is_zero():
    sim = sim_in(FAR)
    sim.step(torch.tensor([[5.0, 5.0]]))  # clipped to 0.3 m/s -> 0.03 m
    assert float(sim.state.pose[0, 0]) == pytest.approx(0.03, abs=1e-6)
    sim.step(torch.tensor([[float("nan"), float("nan")]]))
    assert float(sim.state.pose[0, 0]) == pytest.approx(0.03, abs=1e-6)
    assert sim.state.wheel[0].tolist() == [0.0, 0.0]


def test_reverse_replay_retraces_the_path():
    # P1 backs off by replaying its action memory backwards: without noise and contact the
    # executed speeds, negated and in reverse order, bring the robot back to the start
    sim = sim_in(FAR, n=16)
    g = torch.Generator().manual_seed(1)
    start = sim.get_pose()
    memory = []
    for _ in range(60):
        sim.step(torch.rand(16, 2, generator=g) * 0.6 - 0.3)
        memory.append(sim.state.wheel.clone())
    assert not bool(sim.state.collisions.any())
    assert float((sim.state.pose[:, :2] - start[:, :2]).norm(dim=1).min()) > 0.01
    for w in reversed(memory):
        sim.step(-w)
    err = (sim.state.pose - start).abs()
    err[:, 2] = torch.remainder(err[:, 2] + math.pi, 2 * math.pi) - math.pi
    assert float(err.abs().max()) < 2e-5
    assert float(sim.state.odometry_signed.abs().max()) < 1e-5


# ---- sensors -------------------------------------------------------------------------------


def test_sonar_readings_in_a_square_room():
    sim3 = sim_in(ROOM)  # 2 x 2 m room, robot at the centre facing +x; cones of 3 rays, +-12.5 deg
    r = {n: float(sim3.reading(n)) for n in sim3.model.layout.names}
    # MFS at (0.125, 0) looking +x: the centre ray meets x = 1 after 0.875 m (outer rays: 0.896)
    assert r["MFS"] == pytest.approx(0.875, abs=1e-6)
    # LFS at (0.125 cos 30, 0.125 sin 30) = (0.10825, 0.0625), rays at 17.5/30/42.5 deg: the
    # 17.5 deg ray is shortest, x = 1 after (1 - 0.10825) / cos 17.5 = 0.93503 m
    assert r["LFS"] == pytest.approx(
        (1 - 0.125 * math.cos(math.pi / 6)) / math.cos(math.radians(17.5)), abs=1e-5
    )
    assert r["RFS"] == pytest.approx(r["LFS"], abs=1e-6)
    # side sonars at y = +-0.12 looking +-90 deg: 0.88 m
    for n in ("LSF", "LSB", "RSF", "RSB"):
        assert r[n] == pytest.approx(1 - 0.125 * 0.96, abs=1e-6)
    # beacon: goal (0.6, 0.6) from the origin facing +x: bearing +45 deg, distance 0.8485
    assert sim3.state.beacon[0].tolist() == pytest.approx(
        [math.pi / 4, 0.6 * math.sqrt(2), 1.0], abs=1e-6
    )


def numpy_ranges(segs, layout, pose):
    """Exact float64 readings: every ray against every segment, minimum per sensor."""
    out = np.empty((len(pose), layout.num_sensors))
    a, e = segs[:, :2], segs[:, 2:] - segs[:, :2]
    for i, (x, y, th) in enumerate(pose):
        c, s = math.cos(th), math.sin(th)
        for j, sen in enumerate(layout.sensors):
            o = np.array([x + c * sen.x - s * sen.y, y + s * sen.x + c * sen.y])
            best = sen.max_range
            for ang in sen.ray_angles():
                d = np.array([math.cos(th + ang), math.sin(th + ang)])
                den = d[0] * e[:, 1] - d[1] * e[:, 0]
                h = a - o
                with np.errstate(divide="ignore", invalid="ignore"):
                    t = (h[:, 0] * e[:, 1] - h[:, 1] * e[:, 0]) / den
                    u = (h[:, 0] * d[1] - h[:, 1] * d[0]) / den
                ok = (t >= 0) & (u >= 0) & (u <= 1)
                if ok.any():
                    best = min(best, t[ok].min())
            out[i, j] = best
    return out


def random_layout(rng, n):
    sensors = []
    for j in range(n):
        sensors.append(
            RangeSensor(
                name=f"s{j}",
                x=float(rng.uniform(-0.2, 0.2)),
                y=float(rng.uniform(-0.2, 0.2)),
                angle=float(rng.uniform(-math.pi, math.pi)),
                max_range=float(rng.uniform(1.0, 6.0)),
                cone=float(rng.uniform(0.0, 0.8)),
                rays=int(rng.integers(1, 5)),
            )
        )
    return SensorLayout(sensors=sensors)


@pytest.mark.parametrize("which", ["random", "p1", "p4"])
def test_ray_casts_match_exact_distances_on_random_segments(which):
    rng = np.random.default_rng({"random": 0, "p1": 1, "p4": 2}[which])
    segs = rng.uniform(0, 8, size=(30, 4))
    m = Map(name="random", segments=segs, start=[clearest_point(segs, 0, 8)])
    layout = {"random": random_layout(rng, 12), "p1": p1_layout(), "p4": P4}[which]
    robot = p4_robot() if which == "p4" else p1_robot()
    n = 48
    cand = np.concatenate(
        [rng.uniform(0.5, 7.5, size=(16 * n, 2)), rng.uniform(-math.pi, math.pi, size=(16 * n, 1))], 1
    )
    # set_pose refuses a body on a wall: cast from poses where the body is clear
    clear = ~footprint_overlaps(Model(m, len(cand), robot=robot), torch.tensor(cand, dtype=torch.float32))
    poses = cand[clear.numpy()][:n]
    assert len(poses) == n
    got = {}
    for cull in (True, False):
        sim = WheeledSim(m, n, robot=robot, layout=layout, noise=False, cull=cull)
        sim.set_pose(torch.tensor(poses, dtype=torch.float32))
        got[cull] = sim.state.ranges.clone()
    expected = numpy_ranges(segs, layout, sim.state.pose.double().numpy())
    np.testing.assert_allclose(got[True].numpy(), expected, atol=5e-4, rtol=0)
    assert torch.equal(got[True], got[False])  # culling skips only walls no ray can reach
    ref, _ = torch_sense(sim.model, sim.state.pose)
    np.testing.assert_allclose(ref.numpy(), expected, atol=5e-4, rtol=0)


def test_warp_step_matches_the_plain_torch_step():
    sim = sim_in("p1_complex", n=256)
    g = torch.Generator().manual_seed(2)
    for _ in range(60):
        w = torch.rand(256, 2, generator=g) * 0.8 - 0.2
        p0 = sim.state.pose.clone()
        sim.step(w)
        pose, hit, travel, ranges, beacon = torch_step(sim.model, p0, w)
        assert torch.equal(hit, sim.state.bumper)
        np.testing.assert_allclose(pose.numpy(), sim.state.pose.numpy(), atol=2e-5)
        np.testing.assert_allclose(ranges.numpy(), sim.state.ranges.numpy(), atol=5e-4)
        np.testing.assert_allclose(beacon.numpy(), sim.state.beacon.numpy(), atol=1e-4)
    assert int(sim.state.collisions.sum()) > 50  # the comparison covered contacts


# ---- collisions ------------------------------------------------------------------------------

WALL = Map(name="wall", segments=[[1.0, -5.0, 1.0, 5.0]], start=[[0.5, 0.0, 0.0]])


def test_bumper_stops_the_disc_at_contact():
    sim = sim_in(WALL, dt=2.0)
    sim.step(torch.tensor([[0.3, 0.3]]))  # wants 0.6 m; the gap is 1 - 0.5 - 0.125 = 0.375 m
    s = sim.state
    assert float(s.pose[0, 0]) == pytest.approx(1.0 - 0.125 - SKIN, abs=2e-6)
    assert bool(s.bumper[0]) and int(s.collisions[0]) == 1
    assert float(s.frac[0]) == pytest.approx((0.375 - SKIN) / 0.6, abs=1e-5)
    assert float(s.odometry[0]) == pytest.approx(0.375 - SKIN, abs=2e-6)
    assert s.wheel[0].tolist() == pytest.approx([0.3 * float(s.frac[0])] * 2, abs=1e-6)
    sim.step(torch.tensor([[0.3, 0.3]]))  # pushing on: no motion, still bumped
    assert float(s.pose[0, 0]) == pytest.approx(1.0 - 0.125 - SKIN, abs=2e-6) and bool(s.bumper[0])
    sim.step(torch.tensor([[-0.1, -0.1]]))  # reversing away is free
    assert float(s.pose[0, 0]) == pytest.approx(1.0 - 0.125 - SKIN - 0.2, abs=2e-6) and not bool(
        s.bumper[0]
    )


def test_a_pose_written_directly_still_collides():
    # the step tests only the walls listed near the last sensed pose; a pose written straight
    # into the state (no set_pose) must not reuse that list
    sim = sim_in(WALL)
    sim.state.pose[0] = torch.tensor([1.0 - 0.125 - 0.01, 0.0, 0.0])  # 1 cm from the wall, unsensed
    sim.step(torch.tensor([[0.3, 0.3]]))
    assert bool(sim.state.bumper[0]) and float(sim.state.pose[0, 0]) == pytest.approx(
        1 - 0.125 - SKIN, abs=2e-6
    )
    sim.step(torch.tensor([[0.3, 0.3]]))  # now sensed here: the listed walls include the wall
    assert bool(sim.state.bumper[0]) and float(sim.state.pose[0, 0]) == pytest.approx(
        1 - 0.125 - SKIN, abs=2e-6
    )


def test_bumper_stops_the_rectangle_at_contact():
    r = p4_robot()
    sim = sim_in(WALL, robot=r, layout=P4, dt=1.0)
    sim.set_pose(torch.tensor([[0.0, 0.0, 0.0]]))
    sim.step(torch.tensor([[1.0, 1.0]]))  # front face at x + offset + length / 2 stops at the wall
    front = float(sim.state.pose[0, 0]) + r.body_offset + r.length / 2
    assert front == pytest.approx(1.0 - SKIN, abs=2e-6) and bool(sim.state.bumper[0])
    # turning in place 1 cm from the wall: a front corner sweeps into it, so the turn stops short
    sim.set_pose(torch.tensor([[1.0 - r.body_offset - r.length / 2 - 0.01, 0.0, 0.0]]))
    sim.step(torch.tensor([[-1.0, 1.0]]))
    assert bool(sim.state.bumper[0]) and 0 < float(sim.state.pose[0, 2]) < 0.2
    assert not bool(footprint_overlaps(sim.model, sim.state.pose, margin=1e-5).any())


def segments_cross(p, q, segs):
    """Whether the open segment p-q properly crosses any of ``segs`` (float64)."""
    a, b = segs[:, :2], segs[:, 2:]

    def orient(u, v, w):
        return (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (
            w[..., 0] - u[..., 0]
        )

    d1, d2 = orient(a, b, p), orient(a, b, q)
    d3, d4 = orient(p, q, a), orient(p, q, b)
    return bool(((d1 * d2 < 0) & (d3 * d4 < 0)).any())


def clearest_point(segs, lo, hi):
    """The point of a 41 x 41 grid on [lo, hi]^2 farthest from every segment, as a start pose."""
    g = np.linspace(lo, hi, 41)
    pts = np.stack(np.meshgrid(g, g), -1).reshape(-1, 1, 2)
    a, e = segs[None, :, :2], segs[None, :, 2:] - segs[None, :, :2]
    u = np.clip(((pts - a) * e).sum(-1) / (e * e).sum(-1), 0, 1)
    dist = np.linalg.norm(pts - a - u[..., None] * e, axis=-1).min(1)
    x, y = pts[int(dist.argmax()), 0]
    return [float(x), float(y), 0.0]


def random_world(seed, walls=12):
    rng = np.random.default_rng(seed)
    segs = np.concatenate(
        [
            rng.uniform(0, 4, size=(walls, 4)),
            np.array([[0, 0, 4, 0], [4, 0, 4, 4], [4, 4, 0, 4], [0, 4, 0, 0]], float),
        ]
    )
    return Map(name="random", segments=segs, start=[clearest_point(segs, 0.5, 3.5)])


def clear_poses(m, robot, n, rng):
    model = Model(m, 16 * n, robot=robot)
    cand = torch.tensor(
        np.concatenate(
            [rng.uniform(0.4, 3.6, size=(16 * n, 2)), rng.uniform(-3, 3, size=(16 * n, 1))], 1
        ),
        dtype=torch.float32,
    )
    ok = ~footprint_overlaps(model, cand, margin=-0.02)
    assert int(ok.sum()) >= n
    return cand[ok][:n]


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), speed=st.floats(0.5, 20.0), dt=st.floats(0.05, 2.0))
def test_no_tunnelling_disc(seed, speed, dt):
    # any commanded speed, any control period: a disc never crosses or enters a wall
    m = random_world(seed)
    robot = p1_robot(max_wheel_speed=speed)
    rng = np.random.default_rng(seed)
    n = 32
    sim = WheeledSim(m, n, robot=robot, noise=False, dt=dt)
    sim.set_pose(clear_poses(m, robot, n, rng))
    segs = m.segments
    for _ in range(8):
        p0 = sim.state.pose.double().numpy().copy()
        sim.step(torch.tensor(rng.uniform(-speed, speed, size=(n, 2)), dtype=torch.float32))
        p1 = sim.state.pose.double().numpy()
        assert not bool(footprint_overlaps(sim.model, sim.state.pose, margin=1e-4).any())
        for i in range(n):
            assert not segments_cross(p0[i, :2], p1[i, :2], segs)
        moved = np.linalg.norm(p1[:, :2] - p0[:, :2], axis=1)
        assert (sim.state.frac.numpy()[~sim.state.bumper.numpy()] == 1.0).all()
        assert moved.max() <= speed * dt + 1e-4


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), speed=st.floats(0.2, 1.0), dt=st.floats(0.1, 1.0))
def test_no_tunnelling_rectangle(seed, speed, dt):
    # the Pioneer's rectangle along its whole rotate-translate-rotate path stays out of walls
    # (speed * dt <= 1 m keeps each half turn under pi, so the path below is unambiguous)
    m = random_world(seed, walls=8)
    robot = p4_robot(max_wheel_speed=speed)
    rng = np.random.default_rng(seed)
    n = 16
    sim = WheeledSim(m, n, robot=robot, layout=P4, noise=False, dt=dt)
    sim.set_pose(clear_poses(m, robot, n, rng))
    for _ in range(6):
        p0 = sim.state.pose.double().clone()
        w = torch.tensor(rng.uniform(-speed, speed, size=(n, 2)), dtype=torch.float32)
        sim.step(w)
        p1 = sim.state.pose.double()
        half = 0.5 * (w[:, 1] - w[:, 0]).double() / robot.wheel_track * dt
        translated = (p1[:, :2] - p0[:, :2]).norm(dim=1) > 1e-7
        th_mid = torch.where(translated, p0[:, 2] + half, p1[:, 2])
        path = []
        for f in torch.linspace(0, 1, 17, dtype=torch.float64):
            # phase 1 (turn to th_mid at p0), phase 2 (translate at th_mid), phase 3 (turn at p1)
            dth1 = torch.remainder(th_mid - p0[:, 2] + math.pi, 2 * math.pi) - math.pi
            dth3 = torch.remainder(p1[:, 2] - th_mid + math.pi, 2 * math.pi) - math.pi
            path.append(torch.stack([p0[:, 0], p0[:, 1], p0[:, 2] + f * dth1], 1))
            path.append(
                torch.stack(
                    [
                        p0[:, 0] + f * (p1[:, 0] - p0[:, 0]),
                        p0[:, 1] + f * (p1[:, 1] - p0[:, 1]),
                        th_mid,
                    ],
                    1,
                )
            )
            path.append(torch.stack([p1[:, 0], p1[:, 1], th_mid + f * dth3], 1))
        for pose in path:
            assert not bool(footprint_overlaps(sim.model, pose, margin=1e-4).any())


# ---- determinism, batch invariance, resets, masks ----------------------------------------------


def controls(n, t):
    i = torch.arange(n, dtype=torch.float32)
    return torch.stack(
        [0.3 * torch.sin(0.37 * i + 0.11 * t), 0.3 * torch.cos(0.23 * i + 0.07 * t)], 1
    )


def run(n, seed, steps=40, m="p1_complex"):
    sim = WheeledSim(m, n, seed=seed, noise=True)
    for t in range(steps):
        sim.step(controls(n, t))
        sim.reset(sim.state.bumper | sim.state.escaped)
    return sim.state


def test_same_seed_same_trajectories_other_seed_different():
    a, b, c = run(64, seed=5), run(64, seed=5), run(64, seed=6)
    for f in ("pose", "ranges_buffer", "beacon", "odometry", "collisions", "tick", "episode"):
        assert torch.equal(getattr(a, f), getattr(b, f)), f
    assert not torch.equal(a.pose, c.pose)


def test_robot_i_is_the_same_in_a_batch_of_8_and_4096():
    small, big = run(8, seed=3), run(4096, seed=3)
    for f in ("pose", "ranges_buffer", "beacon", "odometry", "bumper", "collisions", "episode"):
        assert torch.equal(getattr(small, f), getattr(big, f)[:8]), f
    assert int(big.collisions.sum() + big.episode.sum()) > 4096  # contacts and resets happened


def test_partial_reset_leaves_the_other_robots_untouched():
    sim = WheeledSim("p1_complex", 12, seed=1)
    for t in range(25):
        sim.step(controls(12, t))
    before = sim.snapshot()
    mask = torch.arange(12) % 3 == 0
    sim.reset(mask)
    s = sim.state
    for f in s.tensor_fields():
        a, b = getattr(s, f), getattr(before, f)
        assert torch.equal(a[~mask], b[~mask]), f
    starts = sim.model.maps[0].start
    expect = torch.tensor(starts[torch.arange(12)[mask] % len(starts)], dtype=torch.float32)
    assert torch.equal(s.pose[mask], expect)
    assert float(s.odometry[mask].abs().max()) == 0 and int(s.step[mask].max()) == 0
    assert torch.equal(s.episode[mask], before.episode[mask] + 1)
    assert torch.equal(s.tick, before.tick)  # the noise clock runs on


def test_step_mask_freezes_the_other_robots():
    sim = WheeledSim("p1_complex", 6, seed=1)
    before = sim.snapshot()
    mask = torch.tensor([True, False, True, False, False, True])
    sim.step(torch.full((6, 2), 0.2), mask=mask)
    for f in sim.state.tensor_fields():
        assert torch.equal(getattr(sim.state, f)[~mask], getattr(before, f)[~mask]), f
    assert int(sim.state.step[mask].min()) == 1


def test_set_and_get_pose_by_mask_and_index():
    sim = sim_in("p1_complex", n=4)
    sim.step(torch.full((4, 2), 0.2))
    odo = sim.state.odometry.clone()
    target = torch.tensor([[1.2, 5.0, 0.5], [4.4, 0.4, -3.0]])
    sim.set_pose(target, torch.tensor([1, 3]))
    assert torch.equal(sim.get_pose(torch.tensor([1, 3])), target)
    assert torch.equal(sim.state.odometry, odo) and not bool(sim.state.bumper.any())
    fresh = sim_in("p1_complex", n=4)
    fresh.set_pose(sim.get_pose())
    assert torch.equal(fresh.state.ranges, sim.state.ranges)  # teleporting refreshes the sensors
    mask = torch.tensor([True, False, False, False])
    sim.set_pose(torch.tensor([[2.0, 0.4, 3.5]]), mask)  # heading wrapped to [-pi, pi)
    assert sim.get_pose(mask)[0].tolist() == pytest.approx([2.0, 0.4, 3.5 - 2 * math.pi], abs=1e-6)


def test_distance_since_mark():
    sim = sim_in(FAR)
    for _ in range(10):
        sim.step(torch.tensor([[0.2, 0.2]]))
    sim.mark()
    for _ in range(5):  # 0.1 m forward
        sim.step(torch.tensor([[0.2, 0.2]]))
    assert float(sim.distance_since_mark()[0]) == pytest.approx(0.1, abs=1e-6)
    assert float(sim.state.displacement_since_mark()[0]) == pytest.approx(0.1, abs=1e-6)
    for _ in range(5):  # and back: path length 0.2 m, displacement 0
        sim.step(torch.tensor([[-0.2, -0.2]]))
    assert float(sim.distance_since_mark()[0]) == pytest.approx(0.2, abs=1e-6)
    assert float(sim.state.displacement_since_mark()[0]) == pytest.approx(0.0, abs=1e-6)


def test_escaped_by_goal_and_by_exit_box():
    sim = sim_in("hoffmann", n=1)
    sim.set_pose(torch.tensor([[5.3 - 0.35, 2.6, 0.0]]))  # 0.35 m from the goal centre, radius 0.3
    sim.step(torch.tensor([[0.3, 0.3]]))
    assert not bool(sim.state.escaped[0])
    sim.step(torch.tensor([[0.3, 0.3]]))  # 0.29 m away now: inside
    assert bool(sim.state.escaped[0])
    sim.step(torch.tensor([[-0.3, -0.3]]))  # sticky
    assert bool(sim.state.escaped[0])
    sim.reset()
    assert not bool(sim.state.escaped[0])
    exit_sim = sim_in("p1_complex")
    exit_sim.set_pose(torch.tensor([[8.4, 7.1, math.pi / 2]]))  # just below the opening at y = 7.2
    exit_sim.step(torch.tensor([[0.3, 0.3]]))
    exit_sim.step(torch.tensor([[0.3, 0.3]]))
    exit_sim.step(torch.tensor([[0.3, 0.3]]))
    exit_sim.step(torch.tensor([[0.3, 0.3]]))
    assert bool(exit_sim.state.escaped[0]) and not bool(exit_sim.state.bumper[0])


def test_each_robot_in_its_own_map():
    sim = sim_in(["hoffmann", "p1_tight"], n=4, map_id=[0, 1, 1, 0])
    pose = torch.tensor([[1.0, 2.0, 0.3], [0.3, 0.3, 0.0], [1.0, 0.3, 0.0], [3.0, 3.0, 2.0]])
    sim.set_pose(pose)
    for k, name in enumerate(["hoffmann", "p1_tight", "p1_tight", "hoffmann"]):
        one = sim_in(name)
        one.set_pose(pose[k : k + 1])
        assert torch.equal(one.state.ranges[0], sim.state.ranges[k]), k
        assert torch.equal(one.state.beacon[0], sim.state.beacon[k]), k
    assert sim.model.walls.shape[0] == 4 and sim.model.wall_count.tolist() == [10, 20, 20, 10]


def test_noise_free_mode_and_noise_statistics():
    n = 4096
    exact = sim_in(ROOM, n=n)
    assert bool((exact.reading("MFS") == 0.875).all())
    noisy = WheeledSim(ROOM, n, noise=True, seed=0)
    mfs = noisy.reading("MFS").double()
    sigma = 0.01 + 0.01 * 0.875  # noise_abs + noise_rel * reading
    assert float(mfs.mean()) == pytest.approx(0.875, abs=4 * sigma / math.sqrt(n))
    assert float(mfs.std()) == pytest.approx(sigma, rel=0.06)
    # wheel noise: 0.005 + 0.02 * |v| m/s per wheel; after one 0.1 s step at 0.2 m/s the x spread
    # is 0.1 s * sd(mean of two wheels) = 0.1 * 0.009 / sqrt(2)
    noisy.step(torch.full((n, 2), 0.2))
    sx = float(noisy.state.pose[:, 0].double().std())
    assert sx == pytest.approx(0.1 * (0.005 + 0.02 * 0.2) / math.sqrt(2), rel=0.08)


def test_beacon_occlusion():
    wall = Map(name="w", segments=[[0.5, -1, 0.5, 1]], start=[[0, 0, 0]], goal=(1.0, 0.0, 0.1))
    lay = p1_layout(beacon_occlusion=True)
    sim = sim_in(wall, layout=lay)
    assert sim.state.beacon[0].tolist() == pytest.approx([0.0, 1.0, 0.0], abs=1e-6)  # hidden
    sim.set_pose(
        torch.tensor([[0.0, 3.0, 0.0]])
    )  # the line of sight passes x = 0.5 at y = 1.5: clear
    assert sim.state.beacon[0].tolist() == pytest.approx(
        [math.atan2(-3.0, 1.0), math.hypot(1.0, 3.0), 1.0], abs=1e-6
    )


def test_reset_start_modes():
    a = WheeledSim("p1_complex", 64, seed=2, start="random")
    b = WheeledSim("p1_complex", 64, seed=2, start="random")
    assert torch.equal(a.state.pose, b.state.pose)
    starts = torch.tensor(a.model.maps[0].start, dtype=torch.float32)
    picks = (a.state.pose[:, None, :] == starts[None]).all(-1)
    assert (
        bool(picks.any(1).all())
        and bool(picks.all(0).logical_not().all())
        and bool(picks.any(0).all())
    )
    first = WheeledSim("p1_complex", 8, start="first")
    assert torch.equal(first.state.pose, starts[0].expand(8, 3))
    jit = WheeledSim("p1_complex", 8, start="first")
    jit.reset(jitter=(0.05, 0.1))
    assert 0 < float((jit.state.pose - starts[0]).abs().max()) < 0.5


# ---- tasks -------------------------------------------------------------------------------------


def test_maze_escape_task_rewards():
    task = MazeEscapeTask()
    sim = sim_in(WALL, n=2, dt=1.0)
    sim.set_pose(torch.tensor([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0]]))
    sim.step(torch.tensor([[0.2, 0.2], [0.3, 0.3]]))
    r, term = task.evaluate(sim.model, sim.state)
    # robot 0 drives 0.2 m freely; robot 1 drives 1 - 0.6 - 0.125 - skin m and touches: -1, done
    assert r.tolist() == pytest.approx([0.2, 0.275 - SKIN - 1.0], abs=1e-5)
    assert term.tolist() == [False, True]
    esc = sim_in("hoffmann")
    esc.set_pose(torch.tensor([[5.3 - 0.32, 2.6, 0.0]]))
    esc.step(torch.tensor([[0.3, 0.3]]))
    r, term = task.evaluate(esc.model, esc.state)
    assert float(r[0]) == pytest.approx(0.03 + 10.0, abs=1e-5) and bool(term[0])


def test_wall_follow_task_band():
    task = WallFollowTask(band=(0.35, 0.75))
    sim = sim_in("p4_room", n=3, preset="p4")
    task.bind(sim.model)
    # heading +x along the bottom wall y = 0: the right-pointing beams read the height y
    sim.set_pose(torch.tensor([[3.0, 0.5, 0.0], [3.0, 1.0, 0.0], [3.0, 0.3, 0.0]]))
    assert task.wall_distance(sim.model, sim.state).tolist() == pytest.approx(
        [0.5, 1.0, 0.3], abs=1e-5
    )
    r, term = task.evaluate(sim.model, sim.state)
    assert r.tolist() == [0.0, -1.0, -1.0] and not bool(term.any())
    with pytest.raises(ValueError, match="not a sensor group"):
        WallFollowTask(group="laser").bind(sim_in("p1_complex").model)


# ---- API odds and ends ---------------------------------------------------------------------------


def test_functional_api_and_cpu_capture():
    model = Model("p1_complex", 8, robot=p1_robot(), layout=p1_layout(), dt=0.1, noise=False)
    state = make_state(model, seed=0)
    reset(model, state)
    ctrl = Control.zeros(8)
    ctrl.wheels[:] = 0.1
    step(model, state, ctrl)
    run3 = capture_steps(model, state, ctrl, steps=3)  # CPU: a loop over step()
    run3()
    assert state.step.tolist() == [4] * 8
    assert float(state.odometry[0]) == pytest.approx(0.04, abs=1e-6)
    ranges = state.ranges.clone()
    sense(model, state)
    assert torch.equal(ranges, state.ranges)
    with pytest.raises(ValueError, match="wheel speeds of shape"):
        step(model, state, torch.zeros(3, 2))
    with pytest.raises(ValueError, match="start"):
        reset(model, state, start="anywhere")


def test_import_fuzzyrl_does_not_import_warp_or_torchrl():
    code = (
        "import sys, fuzzyrl, fuzzyrl.envs; "
        "assert not {'warp', 'torchrl', 'gymnasium', 'matplotlib'} & set(sys.modules), sorted(sys.modules)"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_png_and_gif(tmp_path):
    sim = WheeledSim("p1_complex", 3, seed=0)
    traj = sim.rollout(lambda s: torch.full((3, 2), 0.2), 30)["pose"]
    png = sim.render_png(tmp_path / "t.png", traj)
    assert png.stat().st_size > 10_000
    from fuzzyrl.envs.wheeled import render_gif

    gif = render_gif(tmp_path / "t.gif", sim.model.maps[0], traj, every=10)
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")


@pytest.mark.gpu
def test_cpu_and_cuda_agree():
    out = {}
    for dev in ("cpu", "cuda"):
        sim = WheeledSim("p1_complex", 512, seed=4, device=dev)
        for t in range(30):
            sim.step(controls(512, t).to(dev))
            sim.reset(sim.state.bumper | sim.state.escaped)
        out[dev] = {
            f: getattr(sim.state, f).cpu()
            for f in ("pose", "ranges_buffer", "bumper", "collisions")
        }
    for f in out["cpu"]:
        if out["cpu"][f].dtype.is_floating_point:
            torch.testing.assert_close(out["cuda"][f], out["cpu"][f], atol=1e-3, rtol=0)
        else:
            assert (out["cuda"][f] != out["cpu"][f]).float().mean() < 0.01, f


@pytest.mark.parametrize("robot", [p1_robot(), p4_robot()], ids=["disc", "rect"])
def test_body_overlap_matches_the_exact_footprint_oracle(robot):
    """The start / teleport check (model.body_overlap) agrees with the oracle on 4000 random poses
    in a random world (about half of them touching a wall)."""
    from fuzzyrl.envs.wheeled.model import body_overlap

    m = random_world(3)
    rng = np.random.default_rng(4)
    n = 4000
    pose = torch.tensor(
        np.concatenate([rng.uniform(0, 4, size=(n, 2)), rng.uniform(-3.2, 3.2, size=(n, 1))], 1),
        dtype=torch.float32,
    )
    model = Model(m, n, robot=robot)
    hit, clearance, _ = body_overlap(model.walls, model.wall_count, pose, tuple(model.geom), model.disc)
    want = footprint_overlaps(model, pose)
    assert 0.2 < float(want.float().mean()) < 0.95
    assert int((hit != want).sum()) <= 2  # float32 rounding at exact contact
    assert float(clearance.min()) >= 0
