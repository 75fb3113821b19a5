"""P1 on-line learning: wall time and robot-steps/s of experiment 1 with P = 1, 64, 1024 learners.

Each size runs the whole learning loop (simulator step, HFLC, backing, GA, LTM) on the complex
maze for the same number of control steps; the goal is that 64 learners cost no more than 4x the
wall time of one (they share every torch op and kernel launch).

    python benchmarks/p1_learning.py [--sizes 1,64,1024] [--steps 1000] [--json]
    fuzzyrl bench p1
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]


def run(P: int, steps: int, device: str) -> dict:
    from fuzzyrl.config import load_config
    from fuzzyrl.trainers import online_fcs as T

    cfg = load_config(T.Config, {"maps": ["p1_complex"]}, [f"seeds={P}", f"device={device}"])
    sim = T.make_world(cfg, P, cfg.maps, cfg.seed)
    T.jitter_starts(sim, cfg, cfg.seed)
    _, learner = T.build_learner(cfg, sim.model.robot, P)

    def loop(n):
        for _ in range(n):
            T.learning_step(sim, learner, cfg.beacon)

    loop(20)  # warm-up (kernel load, caches)
    t0 = time.perf_counter()
    loop(steps)
    wall = time.perf_counter() - t0
    return dict(learners=P, steps=steps, wall_s=wall, robot_steps_per_s=P * steps / wall,
                generations=int(learner.generations.sum()), situations=int(learner.situations.sum()))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="1,64,1024")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    rows = [run(int(p), args.steps, args.device) for p in args.sizes.split(",")]
    base = next((r for r in rows if r["learners"] == 1), rows[0])
    for r in rows:
        r["wall_vs_1"] = r["wall_s"] / base["wall_s"]
    out = {"date": time.strftime("%Y-%m-%d"), "machine": platform.machine(), "device": args.device,
           "threads": args.threads, "load": os.getloadavg(), "rows": rows}
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print(f"# P1 learning loop, {out['date']}, {args.device}, {args.threads} thread(s), load {out['load'][0]:.1f}")
        print(f"{'learners':>9}{'steps':>7}{'wall s':>9}{'robot-steps/s':>15}{'wall / P=1':>12}{'gens':>7}")
        for r in rows:
            print(f"{r['learners']:>9}{r['steps']:>7}{r['wall_s']:>9.1f}{r['robot_steps_per_s']:>15,.0f}"
                  f"{r['wall_vs_1']:>12.2f}{r['generations']:>7}")
    return out


if __name__ == "__main__":
    main()
