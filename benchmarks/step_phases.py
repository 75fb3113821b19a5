"""Time each launch of one simulator step on CUDA: where a split step's time goes.

A step of a ``split`` build is several launches (wheeled: the step kernel, the readings, their
noise; soccer: walk, contacts, sense); this times each one alone, as a CUDA graph of ``--graph``
replays of that launch, and the whole step the same way, on the same state, and prints µs per
launch and robot-steps/s. Each launch alone repeats its own work on the state it finds, which
is how it runs inside the step, so the parts add up to about the whole.

    python benchmarks/step_phases.py --sim wheeled --preset p4 --n 1048576 --builds rays4_rcp/64x8,split_rcp
    python benchmarks/step_phases.py --sim soccer --n 4194304 --builds plain,split
"""

from __future__ import annotations

import argparse
import json
import os

import torch


def _graph_time(launches, stream, reps: int, graph_steps: int) -> float:
    """Seconds per replay of ``launches`` (launched in order), captured ``graph_steps`` times."""
    import warp as wp

    for cmd in launches:
        cmd.launch(stream=stream)
    with wp.ScopedCapture(device=stream.device, stream=stream) as cap:
        for _ in range(graph_steps):
            for cmd in launches:
                cmd.launch(stream=stream)
    wp.capture_launch(cap.graph, stream=stream)
    wp.synchronize_device(stream.device)
    start, end = wp.Event(stream.device, enable_timing=True), wp.Event(stream.device, enable_timing=True)
    best = float("inf")
    for _ in range(3):
        stream.record_event(start)
        for _ in range(reps):
            wp.capture_launch(cap.graph, stream=stream)
        stream.record_event(end)
        wp.synchronize_event(end)
        best = min(best, wp.get_event_elapsed_time(start, end) / 1000.0 / (reps * graph_steps))
    return best


def wheeled_launches(args, build: str):
    import fuzzyrl.envs.wheeled.sim as wsim
    from fuzzyrl.envs.wheeled import Control, WheeledSim

    os.environ[wsim.CUDA_KERNEL_ENV] = build
    sim = WheeledSim(args.map or ("p4_room" if args.preset == "p4" else "p1_complex"), args.n, preset=args.preset, seed=0, device="cuda")
    g = torch.Generator().manual_seed(0)
    ctrl = Control((torch.rand(args.n, 2, generator=g) * 0.35 - 0.05).cuda().contiguous())
    for _ in range(args.warmup):
        sim.step(ctrl.wheels)
    akey, awp = wsim._active(sim.state, None)
    cmds = wsim._record(sim.model, sim.state, ctrl._wp, id(ctrl), akey, awp, sim.model.dt, 1)
    return cmds, sim.model.num_robots


def soccer_launches(args, build: str):
    from fuzzyrl.envs.legged import SoccerSim, p0_config

    sim = SoccerSim(p0_config(), num_fields=args.n, device="cuda")
    sim.reset(start="random")
    cmds = torch.randint(0, 18, (args.n,), device="cuda", dtype=torch.int32)
    sim.state.cmd.copy_(cmds)
    sim._step_cmds = sim.step_launches(build)
    for _ in range(args.warmup):
        sim.step()
    return sim._step_cmds, sim.num_robots


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim", choices=("wheeled", "soccer"), default="wheeled")
    ap.add_argument("--preset", choices=("p1", "p4"), default="p4")
    ap.add_argument("--map", default=None)
    ap.add_argument("--n", type=int, default=1 << 20, help="robots (wheeled) or fields (soccer)")
    ap.add_argument("--builds", default="split_rcp", help="comma-separated CUDA builds")
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--graph", type=int, default=10, help="launches per captured graph")
    ap.add_argument("--reps", type=int, default=5, help="graph replays per timing")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    import warp as wp

    wp.init()
    stream = wp.get_stream("cuda:0")  # the stream the simulators launch on
    rows = []
    for build in [b.strip() for b in args.builds.split(",") if b.strip()]:
        cmds, n = (wheeled_launches if args.sim == "wheeled" else soccer_launches)(args, build)
        row = {"sim": args.sim, "build": build, "n": n, "launches": []}
        for cmd in cmds:
            t = _graph_time([cmd], stream, args.reps, args.graph)
            row["launches"].append({"kernel": cmd.kernel.key, "us": t * 1e6})
        t = _graph_time(list(cmds), stream, args.reps, args.graph)
        row["step_us"] = t * 1e6
        row["robot_steps_per_s"] = n / t
        rows.append(row)
        if not args.json:
            parts = ", ".join(f"{x['kernel'][:40]} {x['us']:.0f} us" for x in row["launches"])
            print(f"{args.sim} {build} n={n}: step {t * 1e6:.0f} us = {n / t:.3g} robot-steps/s ({parts})", flush=True)
    if args.json:
        print(json.dumps({"device": torch.cuda.get_device_name(0), "rows": rows}))


if __name__ == "__main__":
    main()
