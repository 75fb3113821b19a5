"""One P0 GA generation on the soccer simulator: G runs x 50 individuals x trials, one batch.

``python benchmarks/p0_generation.py [--runs 1,10] [--trials 24] [--steps 60] [--device cpu]``
prints seconds per generation (offspring + validity check + every valid individual's trials of
``steps`` primitive steps, the AB controller in the loop) and robot-steps per second.
"""

from __future__ import annotations

import argparse
import json
import time

import torch


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", default="1,10")
    ap.add_argument("--population", type=int, default=50)
    ap.add_argument("--trials", type=int, default=24)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    from fuzzyrl.algorithms.approach_ball import FuzzyQParams, P0GAParams
    from fuzzyrl.ga import RealGAConfig
    from fuzzyrl.runs import RunDir
    from fuzzyrl.trainers import approach_ball as tr

    rows = []
    for G in (int(v) for v in a.runs.split(",")):
        cfg = tr.Config(fuzzy_q=FuzzyQParams(steps=a.steps),
                        ga=P0GAParams(ga=RealGAConfig(pc=0.2, pm=0.2, sigma=0.03, elite=1), runs=G,
                                      population=a.population, generations=a.repeats, trials=a.trials),
                        device=a.device, plots=False, fsm_fields=0)
        q = torch.zeros(G, 45, 8)

        class _M:
            def write(self, row):
                pass

        import tempfile

        with tempfile.TemporaryDirectory() as d:
            run = RunDir(d)
            t0 = time.perf_counter()
            r = tr.parameter_learning(cfg, run, q, "increments", _M(), "bench")
            wall = time.perf_counter() - t0
        per_gen = wall / (a.repeats + 1)
        robots = G * a.population * a.trials
        rows.append({"runs": G, "robots": robots, "s_per_generation": per_gen,
                     "robot_steps_per_s": r["sim_steps"] / wall, "device": a.device})
        if not a.json:
            print(f"G={G:3d} robots={robots:6d}  {per_gen:.3f} s/generation  "
                  f"{r['sim_steps'] / wall:.3g} robot-steps/s (executed steps of valid individuals)")
    if a.json:
        print(json.dumps(rows))
    return {"rows": rows}


if __name__ == "__main__":
    main()
