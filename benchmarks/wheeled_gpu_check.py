"""Check that the wheeled simulator gives the same results on CUDA as on the CPU.

    python benchmarks/wheeled_gpu_check.py [--robots 4096] [--steps 200] [--device cuda]

Runs the same fleet (P1 robot and sensors, noise on, p1_complex, and the Pioneer with P4's
sensors in p4_room) on the CPU and on the GPU with identical wheel commands and resets, then
compares poses, readings, bumpers and escape flags. The kernels are the same code and the noise
is keyed on (seed, robot, tick), so the two differ only by float rounding (fused multiply-adds,
transcendental implementations); a robot that touches a wall on one device and not on the
other is allowed for a small fraction of robots. Also checks that the captured CUDA graph
(``capture_steps``) gives exactly what the plain launches give. Needs torch and warp only
(no TorchRL). Exit status 0 = agreement.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def _bootstrap() -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from wheeled_step import _bootstrap as boot

    boot()


def run(preset: str, m: str, n: int, steps: int, device: str):
    import torch

    from fuzzyrl.envs.wheeled import WheeledSim

    sim = WheeledSim(m, n, preset=preset, seed=7, device=device)
    i = torch.arange(n, dtype=torch.float32)
    vmax = sim.model.robot.max_wheel_speed
    for t in range(steps):
        w = torch.stack([torch.sin(0.37 * i + 0.05 * t), torch.cos(0.23 * i + 0.03 * t)], 1) * vmax
        sim.step(w.to(device))
        done = sim.state.bumper | sim.state.escaped
        sim.reset(done)
    return {
        f: getattr(sim.state, f).cpu()
        for f in ("pose", "ranges_buffer", "beacon", "bumper", "escaped", "collisions", "episode")
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--device", default="cuda")
    ap.add_argument(
        "--atol", type=float, default=2e-3, help="float tolerance (m, rad) for robots that agree"
    )
    ap.add_argument(
        "--max-diverged",
        type=float,
        default=0.02,
        help="largest fraction of robots allowed to diverge",
    )
    args = ap.parse_args(argv)
    _bootstrap()
    import torch

    from fuzzyrl.envs.wheeled import Control, WheeledSim, capture_steps, step

    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print("no CUDA device: nothing to check (--device cpu runs the same code CPU against CPU)")
        return 1
    ok = True
    for preset, m in (("p1", "p1_complex"), ("p4", "p4_room")):
        t0 = time.perf_counter()
        cpu = run(preset, m, args.robots, args.steps, "cpu")
        gpu = run(preset, m, args.robots, args.steps, args.device)
        # robots whose episode history differs (a contact on one device only) are compared by count
        same = (cpu["episode"] == gpu["episode"]) & (cpu["collisions"] == gpu["collisions"])
        diverged = 1.0 - float(same.float().mean())
        worst = {}
        for f in ("pose", "ranges_buffer", "beacon"):
            d = (cpu[f][same] - gpu[f][same]).abs()
            if f == "pose":
                d[:, 2] = torch.remainder(d[:, 2] + torch.pi, 2 * torch.pi) - torch.pi
                d = d.abs()
            worst[f] = float(d.max()) if d.numel() else 0.0
        good = diverged <= args.max_diverged and all(
            v <= args.atol for k, v in worst.items() if k != "ranges_buffer"
        )
        good = good and worst["ranges_buffer"] <= 10 * args.atol
        ok &= good
        print(
            f"{preset} {m}: {args.robots} robots x {args.steps} steps: diverged {diverged:.4f}, max |cpu - gpu| "
            + ", ".join(f"{k} {v:.2e}" for k, v in worst.items())
            + f"  [{'ok' if good else 'FAIL'}]  ({time.perf_counter() - t0:.1f} s)"
        )
    # CUDA graph replay == plain launches
    a = WheeledSim("p1_complex", args.robots, seed=3, device=args.device)
    b = WheeledSim("p1_complex", args.robots, seed=3, device=args.device)
    ca, cb = Control.zeros(args.robots, args.device), Control.zeros(args.robots, args.device)
    ca.wheels[:] = 0.2
    cb.wheels[:] = 0.2
    graph = capture_steps(b.model, b.state, cb, steps=10)
    for _ in range(10):
        step(a.model, a.state, ca)
    graph()
    if args.device.startswith("cuda"):
        torch.cuda.synchronize()
    same = all(
        torch.equal(getattr(a.state, f), getattr(b.state, f)) for f in a.state.tensor_fields()
    )
    print(f"CUDA graph of 10 steps == 10 launches: {same}")
    ok &= same
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
