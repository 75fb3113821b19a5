"""Where a ``WheeledEnv.rollout`` step's time goes on CUDA: torch.profiler tables per robot count.

    python benchmarks/torchrl_rollout_profile.py [65536,1048576] [chunk,graph1,eager]

For each N and mode (``chunk``: ``cuda_graph=True``, ``rollout_chunk`` steps a graph;
``graph1``: one graph a step, ``rollout_chunk=0``; ``eager``: no graph): the rollout's wall time
per step (66 steps = 2 chunks of 32 between the eager first and last step; random actions; P1
sensors in ``p1_complex``), the GPU time and kernel count a step from the profiler, and its table
of a 66-step rollout sorted by CUDA time (and, for N <= 65 536, by host time). A diagnostic for
``BENCHMARKS.md`` "GPU", not a benchmark of record (the profiler adds host time).
"""

from __future__ import annotations

import sys
import time

import torch
from torch.profiler import ProfilerActivity, profile

STEPS = 66


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if not torch.cuda.is_available():
        raise SystemExit("torchrl_rollout_profile: needs a CUDA device")
    from fuzzyrl.envs import WheeledEnv

    sizes = [int(a) for a in (argv[0] if argv else "65536,1048576").split(",")]
    modes = (argv[1] if len(argv) > 1 else "chunk,graph1,eager").split(",")
    for n in sizes:
        for mode in modes:
            env = WheeledEnv("p1_complex", num_envs=n, device="cuda", max_steps=10**9, start="cycle",
                             jitter=(0.0, 0.0), cuda_graph=mode != "eager")
            env.rollout_chunk = 32 if mode == "chunk" else 0
            env.rollout(STEPS, break_when_any_done=False)  # compile, capture
            torch.cuda.synchronize()
            t0 = time.perf_counter()
            td = env.rollout(STEPS, break_when_any_done=False)
            torch.cuda.synchronize()
            dt = (time.perf_counter() - t0) / STEPS
            resets = float(td["next", "done"].float().sum()) / STEPS
            with profile(activities=[ProfilerActivity.CPU, ProfilerActivity.CUDA]) as prof:
                env.rollout(STEPS, break_when_any_done=False)
                torch.cuda.synchronize()
            kernels = [e for e in prof.events() if e.device_type == torch.autograd.DeviceType.CUDA]
            gpu_us = sum(e.device_time for e in kernels) / STEPS
            print(f"N={n} {mode}: rollout {dt * 1e6:.0f} us/step = {n / dt:.3g} robot-steps/s; "
                  f"GPU {gpu_us:.0f} us and {len(kernels) / STEPS:.1f} kernels a step (profiled); "
                  f"resets/step {resets:.0f}", flush=True)
            table = prof.key_averages()
            print(table.table(sort_by="cuda_time_total", row_limit=14, max_name_column_width=60), flush=True)
            if n <= 65536:
                print(table.table(sort_by="self_cpu_time_total", row_limit=12, max_name_column_width=60), flush=True)
            del env, td
            torch.cuda.empty_cache()


if __name__ == "__main__":
    main()
