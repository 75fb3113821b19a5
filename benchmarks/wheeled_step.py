"""Wheeled robots: robot-steps/s of the Warp step against plain torch, NumPy/Gymnasium and TorchRL.

    fuzzyrl bench wheeled [--json] [--sizes 1,16,256,4096,65536] [--device cpu|cuda] ...
    python benchmarks/wheeled_step.py [same options]

Workload: P1's robot with its sensor set (seven 25-degree sonar cones of ``--rays-per-cone``
rays, minimum taken, plus the IR beacon bearing), noise on, in the ``p1_complex`` maze (39 wall
segments), every robot driving with its own constant random wheel speeds (contacts happen and
are handled by the collision code). One robot-step = motion + swept collision + all sensors.

Peers, in one run:

(a) ``warp``: :func:`fuzzyrl.envs.wheeled.step`, the fused Warp kernel (on CUDA, a CUDA graph
    of ``--graph-steps`` steps is replayed).
(b) ``torch``: the same step in plain vectorised torch (``reference.torch_step``, ``[N, R, W]``
    tensors), skipped when those tensors would exceed ``--torch-max-elements``.
(c) ``numpy``: one ``gymnasium.Env`` per robot in NumPy (``reference.NumpyWheeledEnv``), stepped
    in a Python loop, as a user would otherwise write it; run on at most ``--numpy-max`` robots
    (its robot-steps/s does not depend on N).
(d) ``torchrl``: ``WheeledEnv.rollout`` (random actions from the action spec), TorchRL's own
    loop, through the same kernel and the env's fused ``step_and_maybe_reset``
    (``envs/fast_mdp.py``); ``torchrl_generic`` the same rollout through TorchRL's generic
    ``step_and_maybe_reset`` (the path before it); ``torchrl_graph`` with ``cuda_graph=True``
    (CUDA only: ``--rollout-chunk`` steps, the random actions in them, replayed from one CUDA
    graph, the rollout's length a whole number of chunks plus its eager first and last steps);
    ``torchrl_graph1`` the same with one graph a step (``rollout_chunk=0``, the policy outside).

On CUDA, ``--cuda-kernels plain,baked_rcp/128x4,...`` times several builds of the step kernel in
one run from the same state (``warp[BUILD]`` columns; ``plain`` is the CPU build, the baseline; see
``envs/wheeled/kernels.py`` VARIANTS), and ``--preset p4`` switches to the Pioneer with the
177-beam laser and 16 sonars in ``p4_room`` (the torch peer models the disc robot only).

Ratios: ``a/b``, ``a/c`` and ``d/a``. Timings are the best of ``--repeats`` runs (the box is
shared; the load average is printed). Warp's CPU backend runs a launch on one core, and every
peer here runs on one thread, so each CPU row gives robot-steps per second of wall time and
per CPU-second of the benchmark's thread (``*_cpu_s``: what a per-core figure means when other
processes share the cores). Goals: (a) >= 1e6 robot-steps/s per CPU core at N >= 4096;
(d) >= 50 % of (a); GPU (a) >= 2e9.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # machine.py, when run by `fuzzyrl bench`
from machine import cpu_name, load  # noqa: E402


def _bootstrap() -> None:
    """Make ``fuzzyrl.envs`` importable from a plain checkout (no ``pip install``)."""
    try:
        import fuzzyrl.envs  # noqa: F401

        return
    except ModuleNotFoundError:
        pass
    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root))
    import fuzzyrl  # noqa: F401

    spec = importlib.util.spec_from_file_location(
        "fuzzyrl.envs",
        root / "envs" / "__init__.py",
        submodule_search_locations=[str(root / "envs")],
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules["fuzzyrl.envs"] = mod
    spec.loader.exec_module(mod)




def _best(fn, repeats: int, sync) -> tuple[float, float]:
    """Best wall time and best thread CPU time (s) of ``repeats`` calls of ``fn`` (after a warm-up).

    The CPU time of this thread is what a per-core figure needs on a shared box: Warp's CPU
    launches and the torch/NumPy peers (one torch thread) all run on the calling thread.
    """
    fn()
    sync()
    wall = cpu = float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.thread_time()
        fn()
        sync()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.thread_time() - c0)
    return wall, cpu


def _measure(n, args, peers, layout, noise, device, sync, steps_for):
    """All peers at one robot count ``n``: ``(row, walls, padded rays)``."""
    import torch

    from fuzzyrl.envs.wheeled import Control, WheeledSim, capture_steps, step
    from fuzzyrl.envs.wheeled.sim import CUDA_KERNEL_ENV

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the peers live with the test oracles
    from oracles.wheeled_reference import NumpyWheeledEnv, torch_step

    row = {"N": n}
    sim = WheeledSim(
        args.map,
        n,
        preset=args.preset,
        layout=layout,
        noise=noise,
        cull=not args.no_cull,
        seed=0,
        device=device,
    )
    W = int(sim.model.map_wall_count[0])
    R = sim.model.num_rays
    g = torch.Generator().manual_seed(0)
    wheels = (torch.rand(n, 2, generator=g) * 0.35 - 0.05).to(
        device
    )  # mostly forward, some turning
    ctrl = Control(wheels.clone().contiguous())
    if "warp" in peers:
        variants = [None]
        if device.type == "cuda" and args.cuda_kernels:
            variants = [v.strip() for v in args.cuda_kernels.split(",") if v.strip()]
        start = sim.snapshot()
        for v in variants:  # each CUDA build from the same state, last one reported as "warp"
            if v is not None:
                os.environ[CUDA_KERNEL_ENV] = v
            sim.restore(start)
            probe = _best(lambda: step(sim.model, sim.state, ctrl), 1, sync)[0]
            k = steps_for(n, probe)
            if device.type == "cuda":
                k = max(args.graph_steps, k // args.graph_steps * args.graph_steps)
                run = capture_steps(sim.model, sim.state, ctrl, steps=args.graph_steps)
                reps = k // args.graph_steps

                def fn(run=run, reps=reps):
                    for _ in range(reps):
                        run()
            else:

                def fn(k=k):
                    for _ in range(k):
                        step(sim.model, sim.state, ctrl)

            t, c = _best(fn, args.repeats, sync)
            row["warp"] = n * k / t
            if v is not None:
                row[f"warp[{v}]"] = row["warp"]
            if device.type == "cpu":
                row["warp_cpu_s"] = n * k / c
    disc = sim.model.robot.footprint == "disc"  # the torch peer models the disc only
    if "torch" in peers and disc and n * R * W <= args.torch_max_elements:
        pose = sim.state.pose.clone()
        tg = torch.Generator(device=device).manual_seed(0)

        def one():
            pose.copy_(torch_step(sim.model, pose, wheels, noise=noise, generator=tg)[0])

        kt = steps_for(n, _best(one, 1, sync)[0])
        t, c = _best(lambda: [one() for _ in range(kt)], max(1, args.repeats // 2), sync)
        row["torch"] = n * kt / t
        if device.type == "cpu":
            row["torch_cpu_s"] = n * kt / c
    if "numpy" in peers and device.type == "cpu":
        m = min(n, args.numpy_max)
        envs = [NumpyWheeledEnv(sim.model, seed=i) for i in range(m)]
        for e in envs:
            e.reset()
        acts = wheels[:m].cpu().numpy()

        def np_step():
            for e, a in zip(envs, acts):
                e.step(a)

        kn = steps_for(m, _best(np_step, 1, sync)[0])
        t, c = _best(lambda: [np_step() for _ in range(kn)], max(1, args.repeats // 2), sync)
        row["numpy"] = m * kn / t
        row["numpy_cpu_s"] = m * kn / c
        row["numpy_N"] = m
    for peer in RL_PEERS:
        if peer not in peers or (peer.startswith("torchrl_graph") and device.type != "cuda"):
            continue
        try:
            from fuzzyrl.envs import WheeledEnv
        except ModuleNotFoundError as err:  # e.g. a GPU box with torch + warp only
            row["torchrl_error"] = str(err)
            break
        env = WheeledEnv(
            args.map,
            num_envs=n,
            preset=args.preset,
            layout=layout,
            noise=noise,
            cull=not args.no_cull,
            device=device,
            max_steps=10**9,
            start="cycle",  # the raw-step rows' starts, so the two compare (env default: random + jitter)
            jitter=(0.0, 0.0),
            cuda_graph=peer.startswith("torchrl_graph"),
        )
        env.rollout_chunk = args.rollout_chunk if peer == "torchrl_graph" else 0
        if peer == "torchrl_generic":  # TorchRL's own step + step_mdp + maybe_reset (before fast_mdp)
            from torchrl.envs import EnvBase

            env.step_and_maybe_reset = lambda td, env=env: EnvBase.step_and_maybe_reset(env, td)
        def roll(steps, env=env):
            return lambda: env.rollout(steps, break_when_any_done=False)

        kr = steps_for(n, _best(roll(3), 1, sync)[0] / 3)
        if peer == "torchrl_graph":  # whole chunks between the eager first and last steps
            K = max(args.rollout_chunk, 1)
            kr = 2 + K * max(2, -(-(kr - 2) // K))
        if peer.startswith("torchrl_graph"):  # capture outside the timed runs
            _best(roll(kr), 1, sync)
        t, c = _best(roll(kr), max(1, args.repeats // 2), sync)
        row[peer] = n * kr / t
        if device.type == "cpu":
            row[f"{peer}_cpu_s"] = n * kr / c
    if "warp" in row:
        for p in ("torch", "numpy"):
            if p in row:
                row[f"warp/{p}"] = row["warp"] / row[p]
        for peer in RL_PEERS:
            if peer in row:
                row[f"{peer}/warp"] = row[peer] / row["warp"]
    return row, W, R


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--sizes", default="1,16,256,4096,65536", help="robot counts N, comma separated"
    )
    ap.add_argument("--device", default="cpu", help="cpu or cuda[:k] (default cpu)")
    ap.add_argument(
        "--map", default=None, help="map name or file (default p1_complex; p4_room for --preset p4)"
    )
    ap.add_argument(
        "--preset",
        default="p1",
        help="robot and sensors: p1 (7 sonar cones + beacon) or p4 (177-beam laser + 16 sonars)",
    )
    ap.add_argument(
        "--cuda-kernels",
        default="",
        help="CUDA builds of the step to time in turn, e.g. plain,unroll,fast (default: the "
        "default build); the last one is reported as 'warp'",
    )
    ap.add_argument("--rays-per-cone", type=int, default=3, help="rays per sonar cone (default 3)")
    ap.add_argument(
        "--peers",
        default="warp,torch,numpy,torchrl",
        help="which of warp,torch,numpy,torchrl,torchrl_generic,torchrl_graph,torchrl_graph1 to run "
        "(torchrl_generic: TorchRL's own step_and_maybe_reset, the path before envs/fast_mdp.py; "
        "torchrl_graph: cuda_graph=True, chunks of --rollout-chunk steps a graph; torchrl_graph1: "
        "one graph a step; CUDA only)",
    )
    ap.add_argument("--rollout-chunk", type=int, default=32,
                    help="steps a CUDA graph for torchrl_graph (env.rollout_chunk, default 32)")
    ap.add_argument(
        "--budget", type=float, default=0.3, help="target seconds per timed run (default 0.3)"
    )
    ap.add_argument(
        "--repeats", type=int, default=5, help="timed runs per measurement, best kept (default 5)"
    )
    ap.add_argument(
        "--numpy-max", type=int, default=64, help="most robots for the NumPy peer (default 64)"
    )
    ap.add_argument(
        "--torch-max-elements", type=float, default=3e7, help="largest N*R*W for the torch peer"
    )
    ap.add_argument("--graph-steps", type=int, default=20, help="steps per CUDA graph (default 20)")
    ap.add_argument("--no-cull", action="store_true", help="test every ray against every wall")
    ap.add_argument("--no-noise", action="store_true", help="noise off")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = ap.parse_args(argv)

    _bootstrap()
    import torch

    torch.set_num_threads(args.threads)
    import warp as wp

    from fuzzyrl.envs.wheeled import p1_layout

    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("wheeled_step: --device cuda but torch sees no CUDA device")
    peers = [p.strip() for p in args.peers.split(",") if p.strip()]
    sizes = [int(s) for s in args.sizes.split(",")]
    if args.map is None:
        args.map = "p4_room" if args.preset == "p4" else "p1_complex"
    layout = p1_layout(rays_per_cone=args.rays_per_cone) if args.preset == "p1" else None
    noise = not args.no_noise

    def sync():
        if device.type == "cuda":
            torch.cuda.synchronize(device)
            wp.synchronize_device(str(device) if device.index is not None else "cuda:0")

    def steps_for(n: int, per_step_s: float) -> int:
        return max(3, min(2000, int(args.budget / max(per_step_s, 1e-9))))

    rows = []
    W = R = None
    for n in sizes:
        row, W, R = _measure(n, args, peers, layout, noise, device, sync, steps_for)
        rows.append(row)
        if not args.json:
            print(_fmt(row), flush=True)

    result = {
        "benchmark": "wheeled_step",
        "unit": "robot-steps/s",
        "device": str(device) if device.type == "cpu" else torch.cuda.get_device_name(device),
        "cpu": cpu_name(),
        "cpu_count": os.cpu_count(),
        "load_average": load(),
        "torch_threads": torch.get_num_threads(),
        "warp": wp.__version__,
        "torch": torch.__version__,
        "map": args.map,
        "preset": args.preset,
        "walls": W,
        "sonar_rays_per_cone": args.rays_per_cone,
        "rays_padded": R,
        "noise": noise,
        "cull": not args.no_cull,
        "rows": rows,
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"# {result['device']} ({result['cpu']}, {result['cpu_count']} cores), load {result['load_average']}, "
            f"warp {result['warp']}, torch {result['torch']} x{result['torch_threads']} threads; map {args.map} "
            f"({W} walls), sonar cones of {args.rays_per_cone} rays ({R} padded), noise {noise}"
        )
    return result


RL_PEERS = ("torchrl", "torchrl_generic", "torchrl_graph1", "torchrl_graph")


def _fmt(row: dict) -> str:
    parts = [f"N={row['N']:>8}"]
    for k in ("warp", "torch", "numpy", *RL_PEERS):
        if k in row:
            cpu = f" ({row[k + '_cpu_s']:.3g}/cpu-s)" if k + "_cpu_s" in row else ""
            parts.append(f"{k} {row[k]:.3g}{cpu}")
    for k in row:
        if k.startswith("warp["):
            parts.append(f"{k} {row[k]:.3g}")
    for k in ("warp/torch", "warp/numpy", *(f"{p}/warp" for p in RL_PEERS)):
        if k in row:
            parts.append(f"{k} {row[k]:.3g}")
    if "torchrl_error" in row:
        parts.append(f"torchrl: {row['torchrl_error']}")
    return "  ".join(parts)


if __name__ == "__main__":
    main()
