"""Where a ``WheeledEnv.rollout`` step's time goes on CUDA: torch.profiler tables per robot count.

    python benchmarks/torchrl_rollout_profile.py [65536,1048576]

For each N, with and without ``cuda_graph``: the rollout's wall time per step (40 steps, random
actions, P1 sensors in ``p1_complex``), then the profiler's table of a 20-step rollout sorted by
CUDA time (and, for N <= 65 536, by host time). A diagnostic for ``BENCHMARKS.md`` "GPU", not a
benchmark of record (the profiler adds host time).
"""

from __future__ import annotations

import sys
import time

import torch
from torch.profiler import ProfilerActivity, profile


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if not torch.cuda.is_available():
        raise SystemExit("torchrl_rollout_profile: needs a CUDA device")
    from fuzzyrl.envs import WheeledEnv

    for n in [int(a) for a in (argv[0] if argv else "65536,1048576").split(",")]:
        for graph in (True, False):
            env = WheeledEnv("p1_complex", num_envs=n, device="cuda", max_steps=10**9, start="cycle",
                             jitter=(0.0, 0.0), cuda_graph=graph)
            env.rollout(5, break_when_any_done=False)
            torch.cuda.synchronize()
            t0 = time.perf_counter()
            td = env.rollout(40, break_when_any_done=False)
            torch.cuda.synchronize()
            dt = (time.perf_counter() - t0) / 40
            resets = float(td["next", "done"].float().sum()) / 40
            print(f"N={n} graph={graph} rollout {dt * 1e6:.0f} us/step = {n / dt:.3g} robot-steps/s; "
                  f"resets/step {resets:.0f}", flush=True)
            with profile(activities=[ProfilerActivity.CPU, ProfilerActivity.CUDA]) as prof:
                env.rollout(20, break_when_any_done=False)
                torch.cuda.synchronize()
            table = prof.key_averages()
            print(table.table(sort_by="cuda_time_total", row_limit=12, max_name_column_width=60), flush=True)
            if n <= 65536:
                print(table.table(sort_by="self_cpu_time_total", row_limit=15, max_name_column_width=60), flush=True)
            del env, td
            torch.cuda.empty_cache()


if __name__ == "__main__":
    main()
