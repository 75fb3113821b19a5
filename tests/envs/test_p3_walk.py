"""P3's walk (envs/legged/p3_walk.py and the 'walk' task of p3_tasks.py): hand-checked leg
kinematics and body motion, joint limits, the trot walks and turns and repeats every cycle,
batched == loop, determinism, bad input, and a short learning test (the SOGP learns the gait)."""

import math

import pytest
import torch

from fuzzyrl.algorithms.dogged import DoggedLearning, DoggedParams, LearnerParams
from fuzzyrl.config import ConfigError
from fuzzyrl.envs.legged.p3_tasks import P3Task, P3TaskConfig
from fuzzyrl.envs.legged.p3_walk import (
    P3Walk,
    WalkConfig,
    body_motion,
    foot_positions,
    joint_limits,
    leg_ik,
    stand_angles,
    trot_angles,
)
from fuzzyrl.envs.legged.p3_world import P3World, P3WorldConfig

C = WalkConfig()
L1, L2 = C.upper, C.lower  # 0.07, 0.077
HX, HY = C.hip  # 0.065, 0.0625


def test_foot_positions_hand_values():
    hips = torch.tensor([[HX, HY, 0.0], [HX, -HY, 0.0], [-HX, HY, 0.0], [-HX, -HY, 0.0]])
    q = torch.zeros(4, 3)  # every leg straight down
    torch.testing.assert_close(foot_positions(q, C), hips + torch.tensor([0.0, 0.0, -(L1 + L2)]))
    q = torch.tensor([[0.0, 0.0, math.pi / 2]]).repeat(4, 1)  # knee at 90 deg: lower link horizontal
    # front legs (lower link at q1 + q3): foot l2 ahead of the knee; hind (q1 - q3): l2 behind it
    want = hips + torch.tensor([[L2, 0.0, -L1], [L2, 0.0, -L1], [-L2, 0.0, -L1], [-L2, 0.0, -L1]])
    torch.testing.assert_close(foot_positions(q, C), want, atol=1e-6, rtol=0)
    q = torch.tensor([[math.pi / 2, 0.0, 0.0], [0.0, math.pi / 2, 0.0], [0.0, math.pi / 2, 0.0], [0.0, 0.3, 0.0]])
    f = foot_positions(q, C) - hips
    torch.testing.assert_close(f[0], torch.tensor([L1 + L2, 0.0, 0.0]), atol=1e-6, rtol=0)  # leg swung forward
    torch.testing.assert_close(f[1], torch.tensor([0.0, -(L1 + L2), 0.0]), atol=1e-6, rtol=0)  # right leg out: -y
    torch.testing.assert_close(f[2], torch.tensor([0.0, L1 + L2, 0.0]), atol=1e-6, rtol=0)  # left leg out: +y
    r = L1 + L2  # abductor 0.3 rad: the straight leg rotated outward about the x axis
    torch.testing.assert_close(f[3], torch.tensor([0.0, -r * math.sin(0.3), -r * math.cos(0.3)]), atol=1e-6, rtol=0)


def test_ik_inverts_fk_and_the_stand():
    g = torch.Generator().manual_seed(0)
    # feet below the hips (the walking workspace): rotator +-0.5, abductor -0.2..0.4, knee 0.2..1.4 rad
    q = torch.stack([torch.rand(64, 4, generator=g) * 1.0 - 0.5, torch.rand(64, 4, generator=g) * 0.6 - 0.2,
                     torch.rand(64, 4, generator=g) * 1.2 + 0.2], -1).double()
    torch.testing.assert_close(leg_ik(foot_positions(q, C), C), q, atol=1e-9, rtol=0)
    feet = foot_positions(stand_angles(C), C)
    torch.testing.assert_close(feet[:, 2], torch.full((4,), -C.stand_height), atol=1e-6, rtol=0)
    torch.testing.assert_close(feet[:, 0], torch.tensor([HX, HX, -HX, -HX]), atol=1e-6, rtol=0)


def test_body_motion_hand_values():
    feet = foot_positions(stand_angles(C), C).unsqueeze(0)  # [1, 4, 3]
    moved = feet - torch.tensor([0.01, 0.0, 0.0])  # every foot 1 cm back in the body frame: body 1 cm forward
    torch.testing.assert_close(body_motion(feet, moved, 0.003), torch.tensor([[0.01, 0.0, 0.0]]), atol=1e-7, rtol=0)
    th = 0.05  # feet rotated by -th about the body centre: the body turned +th
    c, s = math.cos(-th), math.sin(-th)
    rot = torch.stack([c * feet[..., 0] - s * feet[..., 1], s * feet[..., 0] + c * feet[..., 1], feet[..., 2]], -1)
    torch.testing.assert_close(body_motion(feet, rot, 0.003), torch.tensor([[0.0, 0.0, th]]), atol=1e-7, rtol=0)
    # a foot lifted to 2 cm (mean height 1 cm: weight e^-3.3, 1.2 % of the total) moving 5 cm forward
    # shifts the estimate by about 0.6 mm
    lifted = moved.clone()
    lifted[0, 0] += torch.tensor([0.05, 0.0, 0.02])
    assert float(body_motion(feet, lifted, 0.003)[0, 0]) == pytest.approx(0.01, abs=1e-3)


def test_joint_limits_respected_and_nan_holds():
    w = P3Walk(8, WalkConfig(noise=False), seed=0)
    w.reset()
    lo, hi = joint_limits()
    g = torch.Generator().manual_seed(1)
    for _ in range(40):
        w.step((torch.rand(8, 4, 3, generator=g) * 2 - 1) * 10.0)  # up to +-10 rad
        assert bool(((w.q >= lo - 1e-6) & (w.q <= hi + 1e-6)).all())
        assert bool(((w.q_cmd >= lo) & (w.q_cmd <= hi)).all())
    last = w.q_cmd.clone()
    bad = torch.full((8, 12), float("nan"))
    bad[:, 0] = 0.1
    w.step(bad)  # NaN entries hold their joint's last command; the rest move
    assert bool(torch.isfinite(w.q).all() & torch.isfinite(w.pose).all())
    torch.testing.assert_close(w.q_cmd.flatten(1)[:, 1:], last.flatten(1)[:, 1:])
    assert bool((w.q_cmd[:, 0, 0] == 0.1).all())


def _teach(w: P3Walk, steps: int, stick: torch.Tensor) -> None:
    w.set_joystick(stick)
    for k in range(steps):
        w.step(trot_angles(torch.full((w.num_robots,), k), w.commanded_velocity(), w.config, w.dt))


def test_trot_walks_forward_turns_and_stands_in_place():
    w = P3Walk(4, WalkConfig(noise=False, segment_steps=45, settle_steps=16), seed=0)
    _teach(w, 90, torch.tensor([[1.0, 0.0], [-0.5, 0.0], [0.0, 1.0], [0.0, 0.0]]))  # 3 s
    x, y, th = w.pose.unbind(1)
    assert float(x[0]) == pytest.approx(0.2 * 3.0, rel=0.05) and abs(float(y[0])) < 0.01  # 0.2 m/s forward
    assert float(x[1]) == pytest.approx(-0.1 * 3.0, rel=0.05)  # half stick back
    assert abs(math.remainder(float(th[2]) - 1.0472 * 3.0, 2 * math.pi)) < 0.15  # turning on the spot, 1.05 rad/s
    assert float(w.pose[2, :2].norm()) < 0.01
    assert float(w.pose[3].abs().max()) < 1e-3  # trotting in place
    assert bool((w.tracking() < 0.05).all()), w.tracking()  # the teacher tracks its joystick
    assert w.segments.tolist() == [2, 2, 2, 2]
    assert bool((w.off_course() < 0.1).all()), w.off_course()


def test_off_course_and_errant():
    # standing still (the default) under a full-forward stick is off course by 1 once the segment has
    # settled, and the task calls it errant; before settle_steps nothing is judged
    task = P3Task(P3World(2, P3WorldConfig()), P3TaskConfig(name="walk", max_steps=10**6))
    task.reset()
    task.world.set_joystick(torch.tensor([[1.0, 0.0], [0.0, 0.0]]))
    for t in range(40):
        if t == 5:
            assert task.world.off_course().tolist() == [0.0, 0.0]
        task.apply(task.default())
    assert task.world.off_course()[0].item() == pytest.approx(1.0, abs=1e-3)
    assert task.world.off_course()[1].item() < 1e-3
    assert task.errant(task.default(), task.teacher(), 0.3).tolist() == [True, False]


def test_teacher_is_periodic_and_open_loop():
    vel = torch.tensor([[0.2, 0.0, 0.3], [0.0, 0.0, -1.0], [-0.1, 0.05, 0.0]])
    for k in range(16):
        a = trot_angles(torch.full((3,), k), vel, C)
        assert torch.equal(a, trot_angles(torch.full((3,), k + 16), vel, C))  # the exact same angles each cycle
        assert torch.equal(a, trot_angles(torch.full((3,), k + 160), vel, C))
    # on the task: the teacher's output is the same each cycle, whatever the sensed angles do
    task = P3Task(P3World(2, P3WorldConfig()), P3TaskConfig(name="walk", max_steps=10**6))
    task.reset()
    task.world.set_joystick(torch.tensor([[0.7, -0.3], [0.0, 1.0]]))
    outs = []
    for t in range(48):
        outs.append(task.teacher())
        task.apply(task.default() if t % 5 == 0 else outs[-1])  # the default sometimes: sensing differs
    assert torch.equal(outs[3], outs[19]) and torch.equal(outs[3], outs[35])
    assert not torch.equal(outs[3], outs[4])


def _rollout(task: P3Task, steps: int) -> list[torch.Tensor]:
    rec = []
    for t in range(steps):
        x = task.observe()
        task.apply(task.teacher() if t % 30 < 20 else task.default())
        done, ok = task.outcome()
        if bool(done.any()):
            task.reset(done)
        rec += [x, task.world.pose.clone(), done, ok]
    return rec


def _task(n: int, ids=None, seed: int = 3) -> P3Task:
    cfg = P3TaskConfig(name="walk", max_steps=70, walk=WalkConfig(segment_steps=25, settle_steps=5))
    task = P3Task(P3World(n, P3WorldConfig(), seed=seed, robot_ids=ids), cfg)
    task.reset()
    return task


def test_batched_equals_loop_and_determinism():
    batched = _rollout(_task(4), 100)
    loops = [_rollout(_task(1, torch.tensor([i])), 100) for i in range(4)]
    for k, b in enumerate(batched):  # equal up to float reduction order (the body fit sums over feet)
        torch.testing.assert_close(b, torch.cat([lp[k] for lp in loops]), atol=1e-5, rtol=1e-5, msg=str(k))
    again = _rollout(_task(4), 100)
    assert all(torch.equal(a, b) for a, b in zip(batched, again))
    other = _rollout(_task(4, seed=4), 100)  # another seed: other joystick sequences
    assert not torch.equal(batched[0][:, 12:], other[0][:, 12:])


def test_scheduled_joystick_levels_and_segments():
    w = P3Walk(16, WalkConfig(stick_levels=3, segment_steps=10, settle_steps=2, noise=False), seed=5)
    w.reset()
    seen = []
    for _ in range(40):
        seen.append(w.stick.clone())
        w.step(w.q_cmd)
    s = torch.stack(seen)  # [40, 16, 2]
    assert set(s.unique().tolist()) == {-1.0, 0.0, 1.0}
    assert torch.equal(s[0], s[9]) and not torch.equal(s[9], s[10])  # held for a segment, then redrawn
    w.set_joystick(torch.full((16, 2), 0.5))  # a person takes the stick: the schedule stops
    for _ in range(20):
        w.step(w.q_cmd)
    assert bool((w.stick == 0.5).all())
    w.set_joystick(None)
    assert set(w.stick.unique().tolist()) <= {-1.0, 0.0, 1.0}


def test_walk_task_shapes_and_encoding():
    task = _task(3)
    assert (task.input_dim, task.output_dim) == (14, 12)
    x = task.observe()
    assert x.shape == (3, 14) and bool((x[:, 12:].abs() <= 1).all())
    assert task.default().abs().max() == 0  # the stand
    torch.testing.assert_close(task._decode(task._encode(task.world.q)), task.world.q)
    assert task.world.snapshot().keys() >= {"q", "pose", "stick"}


def test_bad_input():
    w = P3Walk(2)
    with pytest.raises(ValueError, match=r"stick: the joystick must be \[2, 2\]"):
        w.set_joystick(torch.zeros(2, 3))
    with pytest.raises(ValueError, match="stick: the joystick must be finite"):
        w.set_joystick(torch.tensor([[0.0, float("nan")], [0.0, 0.0]]))
    with pytest.raises(ValueError, match="stick"):
        w.commanded_velocity(torch.zeros(2, 1))
    with pytest.raises(ValueError, match=r"q_cmd: must be \[2, 4, 3\] or \[2, 12\]"):
        w.step(torch.zeros(2, 11))
    with pytest.raises(ValueError, match="velocity"):
        trot_angles(torch.zeros(2), torch.zeros(2, 2), C)
    with pytest.raises(ConfigError, match="axes"):
        WalkConfig(axes=["forward", "forward"])
    with pytest.raises(ConfigError, match="axes"):
        WalkConfig(axes=["forward", "jump"])
    with pytest.raises(ConfigError, match="cycle_steps"):
        WalkConfig(cycle_steps=15)
    with pytest.raises(ConfigError, match="stick_levels"):
        WalkConfig(stick_levels=1)
    with pytest.raises(ConfigError, match="stand_height"):
        WalkConfig(stand_height=0.2)
    with pytest.raises(ConfigError, match="name"):
        P3TaskConfig(name="run")
    with pytest.raises(ValueError, match="num_robots"):
        P3Walk(0)
    # the joystick axes can be chosen: forward + strafe moves sideways
    w = P3Walk(1, WalkConfig(axes=["forward", "strafe"], noise=False))
    _teach(w, 60, torch.tensor([[0.0, 1.0]]))
    assert float(w.pose[0, 1]) == pytest.approx(0.12 * 2.0, rel=0.1) and abs(float(w.pose[0, 2])) < 0.01


def test_walk_learned_from_a_short_demonstration():
    # 3 robots, each shown one joystick for 200 steps (6.7 s of teaching, SOGP capacity 200); the learner
    # alone, started from the stand, must then walk that gait: it controls every step, its tracking error
    # (normalised velocity RMS) is below 0.06, and its outputs are smoother than the teacher's
    task = P3Task(P3World(3, P3WorldConfig(), seed=0), P3TaskConfig(name="walk", max_steps=10**6))
    task.reset()
    task.world.set_joystick(torch.tensor([[1.0, 0.0], [0.0, -1.0], [0.5, 0.6]]))
    dl = DoggedLearning(14, 12, 3, DoggedParams(learner=LearnerParams(capacity=200)))
    present, absent = torch.ones(3, dtype=torch.bool), torch.zeros(3, dtype=torch.bool)
    taught = []
    for _ in range(200):
        r = dl.step(task.observe(), teacher=task.teacher(), present=present, default=task.default())
        task.apply(r.action)
        taught.append(r.action)
    dl.frozen = True
    task.reset()
    out, src = [], []
    for _ in range(180):
        r = dl.step(task.observe(), teacher=task.teacher(), present=absent, default=task.default())
        task.apply(r.action)
        out.append(r.action)
        src.append(r.source)
    assert bool((torch.stack(src) == 1).all())
    assert bool((task.world.tracking() < 0.06).all()), task.world.tracking()
    rough = lambda a: (a[2:] - 2 * a[1:-1] + a[:-2]).pow(2).mean()  # noqa: E731
    assert float(rough(torch.stack(out[60:]))) < float(rough(torch.stack(taught[60:])))
