"""Legged soccer: robot-steps per second of the primitive step with perception.

Compares, in one run and on the same random walking commands:

* ``warp``    — :class:`fuzzyrl.envs.legged.SoccerSim` (the fused Warp kernel, one launch);
* ``torch``   — :class:`~oracles.legged_reference.TorchSoccer`, the same rules as plain
  vectorised torch (what one writes without Warp);
* ``numpy``   — :class:`~oracles.legged_reference.NumpySoccer`, robot by robot in
  Python/NumPy (a Gymnasium-style env); only up to ``--numpy-max`` robots;
* ``envstep`` — ``SoccerEnv`` stepped through TorchRL's ``rand_step`` + ``step_mdp`` (the env
  adapter's overhead, without keeping a trajectory);
* ``rollout`` — ``SoccerEnv(level="primitive").rollout(T)`` through TorchRL, random actions
  (TorchRL samples them, steps, and stacks the T steps of observations);
* ``rollout_graph`` — the same with ``cuda_graph=True`` (CUDA only): ``--rollout-chunk`` steps,
  the random actions in them, replayed from one CUDA graph (T a whole number of chunks plus
  the eager first and last steps).

Each row reports wall-clock and process-CPU-time rates, best of ``--repeats`` runs; with one
torch thread the CPU-time rate is the per-core rate (the box may be shared: the load average is
printed with the results).

On CUDA, ``--cuda-kernels plain,plain/128x4,unroll/128x4`` times several builds of the step
(``warp[BUILD]``; ``plain`` is the CPU build, see ``envs/legged/kernels.py`` CUDA_VARIANTS).

    python benchmarks/soccer_step.py                       # CPU, N = 1 .. 65536
    python benchmarks/soccer_step.py --device cuda --sizes 1024,65536,1048576,16777216
    fuzzyrl bench soccer --json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import torch


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _timeit(fn, device, budget: float, repeats: int, min_steps: int = 3, max_steps: int = 100000) -> dict:
    """Run fn() for about ``budget`` seconds, ``repeats`` times; seconds per call (wall, cpu),
    best of the repeats (the box may be shared: the best run is the least disturbed one)."""
    fn()
    _sync(device)
    t0 = time.perf_counter()
    fn()
    _sync(device)
    one = max(time.perf_counter() - t0, 1e-7)
    steps = int(min(max(budget / repeats / one, min_steps), max_steps))
    best = None
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            fn()
        _sync(device)
        wall, cpu = (time.perf_counter() - w0) / steps, (time.process_time() - c0) / steps
        if best is None or wall < best[0]:
            best = (wall, min(cpu, best[1]) if best else cpu)
        else:
            best = (best[0], min(cpu, best[1]))
    return {"steps": steps * repeats, "wall_s": best[0], "cpu_s": best[1]}


def bench_size(N: int, args, device: torch.device) -> dict:
    from fuzzyrl.envs.legged import SoccerEnv, SoccerSim, p0_config
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the peers live with the test oracles
    from oracles.legged_reference import NumpySoccer, TorchSoccer

    cfg = p0_config(noise=not args.no_noise)
    row: dict = {"N": N}
    gen = torch.Generator(device="cpu").manual_seed(0)
    cmds = torch.randint(0, 18, (16, N), generator=gen).to(device)
    sim = SoccerSim(cfg, num_fields=N, device=device)
    sim.reset(start="random")
    for k in range(args.warmup):  # steady state: robots spread out, many against walls
        sim.step(cmds[k % 16])
    impls = set(args.impls.split(","))
    counter = {"k": 0}

    def next_cmd():
        counter["k"] += 1
        return cmds[counter["k"] % 16]

    if "warp" in impls:
        from fuzzyrl.envs.legged.sim import CUDA_KERNEL_ENV

        snap = sim.snapshot()
        variants = [None]
        if device.type == "cuda" and args.cuda_kernels:
            variants = [v.strip() for v in args.cuda_kernels.split(",") if v.strip()]
        for v in variants:  # each CUDA build from the same state; the last is reported as "warp"
            if v is not None:
                os.environ[CUDA_KERNEL_ENV] = v
                sim._rebuild()  # re-record the launches with that build
            row["warp"] = _timeit(lambda: sim.step(next_cmd()), device, args.budget, args.repeats)
            if v is not None:
                row[f"warp[{v}]"] = row["warp"]
            sim.restore(snap)
    if "torch" in impls:
        ref = TorchSoccer.from_sim(sim)
        row["torch"] = _timeit(lambda: ref.step(next_cmd()), device, args.budget, args.repeats)
    if "numpy" in impls and device.type == "cpu" and N <= args.numpy_max:
        npy = NumpySoccer.from_sim(sim)
        cn = [c.numpy() for c in cmds]
        row["numpy"] = _timeit(lambda: npy.step(cn[counter["k"] % 16]), device, args.budget, args.repeats, min_steps=1, max_steps=50)
    if "envstep" in impls:
        from torchrl.envs.utils import step_mdp

        env = SoccerEnv(cfg, num_envs=N, device=device, start="random")
        holder = {"td": env.reset()}

        def envstep():
            holder["td"] = step_mdp(env.rand_step(holder["td"]))

        row["envstep"] = _timeit(envstep, device, args.budget, args.repeats)
    if "rollout" in impls:
        env = SoccerEnv(cfg, num_envs=N, device=device, start="random")
        # a rollout keeps every step (root and next): about 400 bytes per robot-step
        T = int(max(2, min(args.rollout_steps, args.rollout_max_bytes // (400 * N))))
        env.rollout(2, break_when_any_done=False)
        t = _timeit(lambda: env.rollout(T, break_when_any_done=False), device, args.budget, args.repeats, min_steps=1, max_steps=20)
        row["rollout"] = {"steps": t["steps"] * T, "wall_s": t["wall_s"] / T, "cpu_s": t["cpu_s"] / T, "T": T}
    if "rollout_graph" in impls and device.type == "cuda":
        env = SoccerEnv(cfg, num_envs=N, device=device, start="random", cuda_graph=True)
        env.rollout_chunk = K = args.rollout_chunk
        T = int(max(2, min(args.rollout_steps, args.rollout_max_bytes // (400 * N))))
        T = 2 + K * max(1, (T - 2) // K)  # whole chunks between the eager first and last steps
        env.rollout(T, break_when_any_done=False)  # compile, capture
        t = _timeit(lambda: env.rollout(T, break_when_any_done=False), device, args.budget, args.repeats, min_steps=1, max_steps=20)
        row["rollout_graph"] = {"steps": t["steps"] * T, "wall_s": t["wall_s"] / T, "cpu_s": t["cpu_s"] / T, "T": T,
                                "chunk": bool(env.__dict__.get("_rollout_graph", (None, None, None))[2])}
    for k in list(row):
        if k != "N" and isinstance(row[k], dict) and "wall_s" in row[k]:
            row[k]["rate_wall"] = N / row[k]["wall_s"]
            row[k]["rate_cpu"] = N / row[k]["cpu_s"]
    return row


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="1,64,1024,4096,16384,65536", help="comma-separated N (fields = robots)")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads (Warp CPU uses one core)")
    p.add_argument("--budget", type=float, default=1.5, help="seconds per implementation and size")
    p.add_argument("--repeats", type=int, default=3, help="timed repeats; the best one is reported")
    p.add_argument("--warmup", type=int, default=100, help="steps before timing")
    p.add_argument("--impls", default="warp,torch,numpy,envstep,rollout", help="which implementations to time")
    p.add_argument("--numpy-max", type=int, default=1024, help="largest N for the per-robot NumPy version")
    p.add_argument("--rollout-steps", type=int, default=100, help="rollout length T (TorchRL stacks it)")
    p.add_argument("--rollout-max-bytes", type=float, default=4e9, help="shorten T so the trajectory fits this")
    p.add_argument("--rollout-chunk", type=int, default=32, help="steps a CUDA graph for rollout_graph (default 32)")
    p.add_argument("--no-noise", action="store_true", help="noise-free world")
    p.add_argument("--cuda-kernels", default="", help="CUDA builds of the step to time in turn, e.g. plain,unroll,fast "
                   "(default: the default build); the last one is reported as 'warp'")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("soccer_step: --device cuda but CUDA is not available")
    rows = [bench_size(int(n), args, device) for n in args.sizes.split(",")]
    info = {
        "benchmark": "soccer_step",
        "device": str(device) if device.type == "cpu" else torch.cuda.get_device_name(device),
        "cpu": platform.processor() or platform.machine(),
        "torch_threads": torch.get_num_threads(),
        "noise": not args.no_noise,
        "thp_mem_alloc": os.environ.get("THP_MEM_ALLOC_ENABLE", "0"),  # huge pages (see fuzzyrl.cli)
        "loadavg": os.getloadavg(),
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "rows": rows,
    }
    if args.json:
        print(json.dumps(info))
        return
    print(f"soccer_step on {info['device']} ({info['cpu']}), torch threads {info['torch_threads']}, noise {info['noise']}, "
          f"THP_MEM_ALLOC_ENABLE={info['thp_mem_alloc']}, load average {' '.join(f'{x:.2f}' for x in info['loadavg'])}")
    print("robot-steps/s in millions, wall clock (process CPU time in brackets)")
    head = (f"{'N':>9} {'warp':>16} {'torch':>16} {'numpy':>16} {'envstep':>16} {'rollout':>16} {'rollout_graph':>16} "
            f"{'warp/torch':>10} {'warp/numpy':>10} {'envstep/warp':>12} {'rollout/warp':>12} {'graph/warp':>10}")
    print(head)
    def cell(r, k):
        return f"{r[k]['rate_wall'] / 1e6:7.3f} ({r[k]['rate_cpu'] / 1e6:6.3f})" if k in r else f"{'-':>16}"

    def ratio(r, a, b):
        return f"{r[a]['rate_wall'] / r[b]['rate_wall']:.2f}" if a in r and b in r else "-"

    for r in rows:
        print(f"{r['N']:>9} {cell(r, 'warp')} {cell(r, 'torch')} {cell(r, 'numpy')} {cell(r, 'envstep')} {cell(r, 'rollout')} "
              f"{cell(r, 'rollout_graph')} {ratio(r, 'warp', 'torch'):>10} {ratio(r, 'warp', 'numpy'):>10} "
              f"{ratio(r, 'envstep', 'warp'):>12} {ratio(r, 'rollout', 'warp'):>12} {ratio(r, 'rollout_graph', 'warp'):>10}")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
