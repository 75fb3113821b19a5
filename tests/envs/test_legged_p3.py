"""P3's skill world and tasks (envs/legged/p3_world.py, p3_tasks.py): hand-checked kinematics,
servo, camera and trap; batch-size invariance; the teachers do their tasks; bad input."""

import math

import pytest
import torch

from fuzzyrl.config import ConfigError
from fuzzyrl.envs.legged.p3_tasks import (
    NO_TRAP,
    TRAP,
    UNKNOWN,
    P3Task,
    P3TaskConfig,
    decode_indicator,
)
from fuzzyrl.envs.legged.p3_world import P3World, P3WorldConfig


def _quiet(n=1, **kw):
    w = P3World(n, P3WorldConfig(noise=False, **kw))
    w.reset(task="approach")
    w.pose.zero_()
    w.ball = torch.tensor([[1.0, 0.9]]).repeat(n, 1)  # out of the way
    w.head.zero_()
    return w


def test_walk_top_speeds_hand_values():
    # step table: forward 0.05 m, left 0.03 m, turn_left 15 deg per 0.25 s -> 0.2 m/s, 0.12 m/s, 1.0472 rad/s
    w = _quiet(3)
    walk = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    for _ in range(30):  # 1 s at 30 Hz
        w.step(walk, torch.zeros(3, 3))
    torch.testing.assert_close(w.pose[0], torch.tensor([0.2, 0.0, 0.0]), atol=1e-5, rtol=0)
    torch.testing.assert_close(w.pose[1], torch.tensor([0.0, 0.12, 0.0]), atol=1e-5, rtol=0)
    torch.testing.assert_close(w.pose[2, 2], torch.tensor(math.radians(60.0)), atol=1e-5, rtol=0)
    w.step(torch.tensor([[5.0, 0.0, 0.0]]).repeat(3, 1), torch.zeros(3, 3))  # clipped to 1
    assert float(w.pose[0, 0] - 0.2) == pytest.approx(0.2 / 30, abs=1e-5)


def test_head_servo_rate_and_gain():
    # gain 0.5 of the error, at most 4 rad/s * 1/30 s = 0.1333 rad per period (tilt), 0.2 (mouth)
    w = _quiet()
    w.step(torch.zeros(1, 3), torch.tensor([[0.1, -1.0, 0.7]]))
    torch.testing.assert_close(w.head[0], torch.tensor([0.05, -4.0 / 30, 0.2]), atol=1e-6, rtol=0)
    w.step(torch.zeros(1, 3), torch.tensor([[0.0, 9.0, 0.0]]))  # tilt clipped to its +0.3 limit
    assert float(w.head_cmd[0, 1]) == pytest.approx(0.3)


def test_camera_centred_ball():
    w = _quiet(2)
    w.ball = torch.tensor([[1.0, 0.0], [1.0, 0.3]])
    w.head[:, 1] = -0.2
    w._see(None)
    h, v, s = w.blob().unbind(1)
    assert float(h[0]) == pytest.approx(0.0, abs=1e-6) and float(h[1]) > 0.2  # ball to the left: h > 0
    # s = r / |d| / tan(fov/2); |d| from the camera at (0.08 + 0.06 cos .2, 0, 0.2 - 0.06 sin .2) to (1, 0, 0.04)
    cam = torch.tensor([0.08 + 0.06 * math.cos(0.2), 0.0, 0.2 - 0.06 * math.sin(0.2)])
    d = torch.tensor([1.0, 0.0, 0.04]) - cam
    assert float(s[0]) == pytest.approx(0.04 / float(d.norm()) / math.tan(math.radians(57.6) / 2), rel=1e-5)
    w.pose[:, 2] = math.pi  # looking away: unseen -> (0, 0, 0)
    w._see(None)
    assert torch.equal(w.blob(), torch.zeros(2, 3))


def test_trap_only_in_the_chin_zone_and_mouth_propped():
    w = _quiet(2)
    w.ball = torch.tensor([[0.17, 0.0], [0.30, 0.0]])  # in the zone [0.12, 0.22], and out
    for _ in range(30):
        w.step(torch.zeros(2, 3), torch.tensor([[0.0, -1.3, 0.0]]).repeat(2, 1))
    assert w.trapped.tolist() == [True, False]
    assert float(w.head[0, 2]) == pytest.approx(0.4) and float(w.head[1, 2]) == pytest.approx(0.0, abs=1e-6)
    assert torch.equal(w.blob(), torch.zeros(2, 3))  # under the chin / below the view
    for _ in range(10):  # the held ball walks with the robot
        w.step(torch.tensor([[1.0, 0.0, 0.0]]).repeat(2, 1), torch.tensor([[0.0, -1.3, 0.0]]).repeat(2, 1))
    rel = w.ball[0] - w.pose[0, :2]
    assert 0.12 - 1e-4 <= float(rel[0]) <= 0.22 and bool(w.trapped[0])
    for _ in range(15):  # raising the head lets it go
        w.step(torch.zeros(2, 3), torch.zeros(2, 3))
    assert not bool(w.trapped[0])


def test_reset_is_batch_size_invariant_and_keyed():
    a = P3World(6, seed=4)
    a.reset(task="acquire")
    b = P3World(2, seed=4, robot_ids=torch.tensor([4, 5]))
    b.reset(task="acquire")
    assert torch.equal(a.pose[4:], b.pose) and torch.equal(a.ball[4:], b.ball)
    walk = torch.tensor([[0.7, 0.1, -0.3]])
    for _ in range(5):
        a.step(walk.repeat(6, 1), torch.zeros(6, 3))
        b.step(walk.repeat(2, 1), torch.zeros(2, 3))
    assert torch.equal(a.pose[4:], b.pose) and torch.equal(a.blob()[4:], b.blob())
    a.reset(torch.tensor([True, False, False, False, False, False]), task="acquire")
    assert a.episode.tolist() == [2, 1, 1, 1, 1, 1] and torch.equal(a.pose[4:], b.pose)


@pytest.mark.parametrize("name, steps, want", [("approach", 450, 0.85), ("trap", 45, 1.0), ("acquire", 450, 0.85)])
def test_teachers_do_their_tasks(name, steps, want):
    task = P3Task(P3World(8, seed=2), P3TaskConfig(name=name, max_steps=steps))
    task.reset()
    ok = torch.zeros(8, dtype=torch.bool)
    ended = torch.zeros(8, dtype=torch.bool)
    for _ in range(steps):
        task.apply(task.teacher())
        done, success = task.outcome()
        ok |= done & success & ~ended
        ended |= done
        if bool(ended.all()):
            break
    assert float(ok.float().mean()) >= want
    if name == "trap":  # both kinds of start occur, and the indicator told them apart
        assert 0 < int(task.world.trappable.sum()) < 8


def test_task_shapes_and_exposed_state_round_trip():
    for name, expose, d, o in [("approach", True, 3, 4), ("trap", True, 3, 4), ("acquire", True, 6, 7), ("acquire", False, 5, 6)]:
        task = P3Task(P3World(3), P3TaskConfig(name=name, expose_state=expose))
        task.reset()
        assert (task.input_dim, task.output_dim) == (d, o)
        assert task.observe().shape == (3, d) and task.teacher().shape == (3, o) and task.default().shape == (3, o)
    task = P3Task(P3World(2), P3TaskConfig(name="acquire"))
    task.reset()
    a = task.default()
    a[:, 6] = torch.tensor([1.0, -1.0])  # the executed output's state goes out into the world ...
    task.apply(a)
    assert task.observe()[:, 5].tolist() == [1.0, -1.0]  # ... and is read back


def test_indicator_decoding():
    assert decode_indicator(torch.tensor([0.9, 0.2, -0.7, 0.5])).tolist() == [TRAP, UNKNOWN, NO_TRAP, UNKNOWN]


def test_bad_input():
    with pytest.raises(ValueError, match="num_robots"):
        P3World(0)
    w = P3World(2)
    with pytest.raises(ValueError, match=r"\[2, 3\]"):
        w.step(torch.zeros(3, 3), torch.zeros(2, 3))
    with pytest.raises(ConfigError, match="task"):
        w.reset(task="dribble")
    with pytest.raises(ConfigError, match="name"):
        P3TaskConfig(name="walk_on_hands")
    with pytest.raises(ConfigError, match="release_tilt"):
        P3WorldConfig(trap_tilt=-1.0, release_tilt=-1.2)
    with pytest.raises(ConfigError, match="chin_zone"):
        P3WorldConfig(chin_zone=[0.1, 0.2])
