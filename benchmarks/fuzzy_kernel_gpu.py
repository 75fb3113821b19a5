"""The Warp fuzzy inference kernel's builds on one device: call time vs kernel time, bytes per sample.

For the reference controller (2 inputs x 5 triangles, 25 rules, 1 output; see
``fuzzy_inference.py``) in its three variants (``height``: product + weighted average, ``coa``:
min + singleton COA, ``centroid``: Mamdani max-min, exact centroid), each
:class:`~fuzzyrl.fuzzy.kernel.ControllerKernel` build (``--builds``; see ``kernel.BUILDS``) is
timed at each ``--batches`` size in two ways:

* ``call``: ``kernel(x)`` and a device sync, as a user calls it (allocation of the output, the
  Warp launch from Python, and for the generic build its scratch buffer);
* ``kernel``: the same launch recorded once on preallocated buffers and replayed ``--replays``
  times between two CUDA events (the kernel alone, back to back).

``bytes_per_sample`` is the memory traffic the build must make (inputs read, outputs written,
plus ``fired`` and the scratch buffer written and read back for the generic build);
``GB_per_s`` is that over the kernel time. At batch 1, ``step_us`` is :meth:`step` (copy in,
replay, sync) in a loop of 2 000 calls. The torch module (eager) is timed too with ``--torch``.
Errors: the max deviation from the reference's exact outputs (200 random points) and from the
generic build on the same 1e5 random inputs. With ``--ncu``, each build is launched once at the
largest batch after a warm-up (for ``ncu -k regex:'infer|fuzzy_baked'``), and nothing is timed.

    python benchmarks/fuzzy_kernel_gpu.py --device cuda [--batches 100000,1000000,10000000]
        [--builds generic,static,baked,baked_fast] [--variants height,coa,centroid] [--torch] [--json]

On a tree without the ``build`` argument (an older commit) only its default build is timed, as
``default``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from fuzzy_cases import reference_controller, reference_data  # noqa: E402

VARIANTS = {"height": "ts0_prod", "coa": "singleton_coa", "centroid": "mamdani_centroid"}


def _sync(dev):
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def time_call(fn, dev, min_time=0.3, max_reps=200, warmup=2):
    """Median seconds of ``fn(); sync`` over repeats lasting at least ``min_time``."""
    for _ in range(warmup):
        fn()
        _sync(dev)
    times, total = [], 0.0
    while total < min_time and len(times) < max_reps:
        t = time.perf_counter()
        fn()
        _sync(dev)
        dt = time.perf_counter() - t
        times.append(dt)
        total += dt
    return statistics.median(times)


def time_replays(cmd, stream_fn, dev, replays):
    """Seconds per launch of a recorded Warp launch replayed ``replays`` times back to back."""
    for _ in range(3):
        cmd.launch(stream=stream_fn())
    _sync(dev)
    if dev.type == "cuda":
        start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
        best = float("inf")
        for _ in range(3):
            start.record()
            for _ in range(replays):
                cmd.launch(stream=stream_fn())
            end.record()
            end.synchronize()
            best = min(best, start.elapsed_time(end) / 1e3 / replays)
        return best
    t = time.perf_counter()
    for _ in range(replays):
        cmd.launch()
    return (time.perf_counter() - t) / replays


def inputs(n, gen, dev):
    x = gen.random((n, 2), dtype=np.float32)
    x[:, 1] = 2 * x[:, 1] - 1
    return torch.from_numpy(x).to(dev)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--batches", default="100000,1000000,10000000")
    ap.add_argument("--builds", default="generic,static,baked,baked_fast")
    ap.add_argument("--variants", default="height,coa,centroid")
    ap.add_argument("--replays", type=int, default=20)
    ap.add_argument("--min-time", type=float, default=0.3)
    ap.add_argument("--torch", action="store_true", help="also time the eager torch module")
    ap.add_argument("--ncu", action="store_true", help="one launch per build at the largest batch, untimed")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    import fuzzyrl.fuzzy.kernel as kmod
    from fuzzyrl.fuzzy.kernel import ControllerKernel

    dev = torch.device(args.device)
    has_builds = hasattr(kmod, "BUILDS")
    builds = [b for b in args.builds.split(",") if b] if has_builds else ["default"]
    batches = [int(float(b)) for b in args.batches.split(",")]
    gen = np.random.default_rng(0)
    d = reference_data()
    ref_x = torch.tensor(d["random_check"]["inputs"], dtype=torch.float32, device=dev)
    check_x = inputs(100_000, gen, dev)
    res = {"device": str(dev), "gpu": torch.cuda.get_device_name(dev) if dev.type == "cuda" else None,
           "torch": torch.__version__, "date": time.strftime("%Y-%m-%d %H:%M:%S"), "rows": []}

    def emit(**row):
        res["rows"].append(row)
        if not args.json:
            print(json.dumps(row), flush=True)

    for variant in args.variants.split(","):
        name = VARIANTS[variant]
        module = reference_controller(name).to(dev)
        exact = torch.tensor(d["random_check"]["exact"][name], device=dev)
        kernels, ref_out = {}, None
        for b in builds:
            t = time.perf_counter()
            k = ControllerKernel(module, device=dev, backend="warp", **({} if b == "default" else {"build": b}))
            with torch.no_grad():
                err = (k(ref_x)[:, 0] - exact).abs().max().item()  # the first call compiles
                out = k(check_x)
            _sync(dev)
            ref_out = out if ref_out is None else ref_out
            kernels[b] = k
            emit(variant=variant, build=b, first_call_s=time.perf_counter() - t, max_error=err,
                 max_dev_vs_first_build=(out - ref_out).abs().max().item())
        if args.ncu:
            x = inputs(batches[-1], gen, dev)
            for k in kernels.values():
                k(x)
                _sync(dev)
            continue
        if args.torch:
            for n in batches:
                x = inputs(n, gen, dev)

                def run_torch(x=x, module=module):
                    with torch.no_grad():
                        module(x)

                dt = time_call(run_torch, dev, args.min_time, 50)
                emit(variant=variant, build="torch-module", batch=n, call_samples_per_s=n / dt, call_ms=dt * 1e3)
        for n in batches:
            x = inputs(n, gen, dev)
            for b, k in kernels.items():
                dt = time_call(lambda k=k, x=x: k(x), dev, args.min_time)
                row = dict(variant=variant, build=b, batch=n, call_samples_per_s=n / dt, call_ms=dt * 1e3)
                try:  # the kernel alone: a recorded launch on preallocated buffers
                    generic = getattr(k, "_kernel", None) is None or k._kernel is kmod._infer
                    kw = {} if not has_builds else {"want_fired": generic}
                    cmd, bufs = k._launch(x, n, n, record=True, **kw)
                    kt = time_replays(cmd, k._stream, dev, args.replays)
                    n_in, n_out = k._n_in, k._n_out
                    nbytes = 4 * (n_in + n_out) + ((4 + 8 * k._scratch_per) if generic else 0)
                    row.update(kernel_samples_per_s=n / kt, kernel_ms=kt * 1e3, bytes_per_sample=nbytes,
                               GB_per_s=nbytes * n / kt / 1e9, wrapper_ms=(dt - kt) * 1e3)
                    del cmd, bufs
                except Exception as err:  # an older tree's private API
                    row["kernel"] = f"unavailable ({err})"
                emit(**row)
        for b, k in kernels.items():  # the control-loop call at batch 1
            x1 = inputs(1, gen, dev)
            k.step(x1)
            _sync(dev)
            n_loop = 2000
            t = time.perf_counter()
            for _ in range(n_loop):
                k.step(x1)
                _sync(dev)
            emit(variant=variant, build=b, batch=1, step_us=(time.perf_counter() - t) / n_loop * 1e6)
    if args.json:
        print(json.dumps(res, indent=1))
    return res


if __name__ == "__main__":
    main()
