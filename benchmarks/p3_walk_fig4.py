"""P3 fig 4 for the walk task: one joint's angle over walk cycles, teacher vs learned, and the
sensed angles projected on their first two principal components, from a trained run.

    python benchmarks/p3_walk_fig4.py runs/p3_walk-<time> [--out docs/images/p3_fig4_walk.png]
        [--stick 1 0] [--joint 0] [--robot 0]

Every run's learner (its SOGP from ``checkpoints/last.pt``) and the teacher each drive a fresh
robot from the stand with the joystick held at ``--stick`` (default full forward) for 8 cycles;
the learner runs alone (the default takes over where it is unsure, as in the evaluation). The
plot shows ``--robot``'s ``--joint`` (0 LF rotator, 2 LF knee, ...; 3 x leg + joint) over the
last 2 cycles, commanded and sensed, and the last 3 cycles of sensed angles projected on the
teacher's first two principal components (P3 fig 4's axes). Printed for every run: roughness
(mean squared second difference of the encoded outputs, as the trainer measures it) and the
body velocity over the last 4 cycles against the commanded one.
"""

from __future__ import annotations

import argparse
import json
import sys

import torch

from fuzzyrl.algorithms.dogged import DoggedLearning, arbitrate, confidences
from fuzzyrl.config import load_config
from fuzzyrl.envs.legged.p3_walk import JOINTS, LEGS
from fuzzyrl.runs import RunDir, load_checkpoint
from fuzzyrl.trainers import dogged


@torch.no_grad()
def rollout(cfg, dl: DoggedLearning, stick: torch.Tensor, steps: int, learner: bool) -> dict:
    P = cfg.runs
    task = dogged.make_task(cfg, P, torch.arange(cfg.first_run, cfg.first_run + P), seed_offset=31337)
    task.world.set_joystick(stick.expand(P, 2).clone())
    acts, sensed, cmd, src, pose = [], [], [], [], []
    absent = torch.zeros(P, dtype=torch.bool)
    for _ in range(steps):
        x = task.observe()
        teacher, default = task.teacher(), task.default()
        if learner:
            la, lc = dl.learner.propose(x)
            a, s, _ = arbitrate(torch.stack([teacher, la, default], 1), confidences(absent, lc, dl.params.default_confidence))
        else:
            a, s = teacher, torch.zeros(P, dtype=torch.long)
        task.apply(a)
        acts.append(a)
        sensed.append(task.world.sensed.flatten(1).clone())
        cmd.append(task.world.q_cmd.flatten(1).clone())
        src.append(s)
        pose.append(task.world.pose.clone())
    return {"a": torch.stack(acts), "sensed": torch.stack(sensed), "cmd": torch.stack(cmd), "src": torch.stack(src),
            "pose": torch.stack(pose), "vel": task.world.commanded_velocity(), "dt": task.world.dt,
            "C": cfg.task.walk.cycle_steps}


def body_velocity(r: dict, cycles: int) -> torch.Tensor:
    """``[P, 3]`` mean body-frame velocity over the last ``cycles`` cycles (forward, strafe, turn)."""
    n = cycles * r["C"]
    p0, p1 = r["pose"][-n - 1], r["pose"][-1]
    d = p1[:, :2] - p0[:, :2]
    c, s = torch.cos(p0[:, 2]), torch.sin(p0[:, 2])
    dth = torch.remainder(p1[:, 2] - p0[:, 2] + torch.pi, 2 * torch.pi) - torch.pi
    return torch.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], dth], 1) / (n * r["dt"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run")
    ap.add_argument("--out", default="docs/images/p3_fig4_walk.png")
    ap.add_argument("--stick", type=float, nargs=2, default=[1.0, 0.0])
    ap.add_argument("--joint", type=int, default=0)
    ap.add_argument("--robot", type=int, default=0)
    ap.add_argument("--cycles", type=int, default=8)
    args = ap.parse_args(argv)
    run = RunDir.open(args.run)
    cfg = load_config(dogged.Config, run.config_path)
    if cfg.task.name != "walk":
        raise SystemExit(f"{args.run}: task.name is {cfg.task.name!r}, not 'walk'")
    P = cfg.runs
    dl = DoggedLearning(14, 12, P, cfg.dogged)
    dl.learner.load_state_dict(load_checkpoint(run.checkpoint_path())["learner"])
    dl.frozen = True
    stick = torch.tensor([args.stick])
    C = cfg.task.walk.cycle_steps
    steps = args.cycles * C
    rt = rollout(cfg, dl, stick, steps, learner=False)
    rl = rollout(cfg, dl, stick, steps, learner=True)
    alive = torch.ones(steps - 2 * C, P, dtype=torch.bool)
    rough_t = dogged.roughness(rt["a"][2 * C:], alive)
    rough_l = dogged.roughness(rl["a"][2 * C:], alive)
    vt, vl = body_velocity(rt, 4), body_velocity(rl, 4)
    out = {"stick": args.stick, "commanded": rt["vel"][0].tolist(), "runs": P,
           "roughness_teacher": [float(rough_t.mean()), float(rough_t.std())],
           "roughness_learner": [float(rough_l.mean()), float(rough_l.std())],
           "velocity_teacher": vt.mean(0).tolist(), "velocity_learner": vl.mean(0).tolist(),
           "velocity_learner_sd": vl.std(0).tolist(),
           "learner_smoother": int((rough_l < rough_t).sum()),
           "learner_control": float((rl["src"][2 * C:] == 1).double().mean())}
    print(json.dumps(out, indent=1))

    from fuzzyrl.plots import _pyplot, save_figure

    plt = _pyplot()
    j, i = args.joint, args.robot
    name = f"{LEGS[j // 3]} {JOINTS[j % 3]}"
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.0))
    ax = axes[0]
    t = torch.arange(steps - 2 * C, steps) * rt["dt"]
    for r, who, col in ((rt, "teacher", "tab:red"), (rl, "learned", "tab:blue")):
        ax.plot(t, r["cmd"][-2 * C:, i, j], color=col, lw=1.8, marker=".", label=f"{who}: commanded")
        ax.plot(t, r["sensed"][-2 * C:, i, j], color=col, lw=1.0, ls="--", label=f"{who}: sensed")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{name} angle [rad]")
    ax.set_title(f"{name}, two walk cycles (stick {args.stick[0]:+.1f}, {args.stick[1]:+.1f})")
    ax.legend(fontsize=7)
    ax = axes[1]
    X = rt["sensed"][-3 * C:, i].double()
    mu = X.mean(0)
    _, _, V = torch.linalg.svd(X - mu, full_matrices=False)
    for r, who, col in ((rt, "teacher", "tab:red"), (rl, "learned", "tab:blue")):
        z = (r["sensed"][-3 * C:, i].double() - mu) @ V[:2].T
        ax.plot(z[:, 0], z[:, 1], color=col, marker=".", lw=1.0, label=who)
    ax.set_xlabel("PC 1 of the teacher's sensed angles [rad]")
    ax.set_ylabel("PC 2 [rad]")
    ax.set_title("sensed motor angles, 3 cycles (P3 fig 4's projection)")
    ax.legend(fontsize=8)
    ax.set_aspect("equal", adjustable="datalim")
    save_figure(fig, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
