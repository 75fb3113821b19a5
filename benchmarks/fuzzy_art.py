"""Fuzzy ART: fuzzyrl vs artlib (C++ and Python backends), one network and an ensemble.

    fuzzyrl bench art [--json] [--points 20000] [--networks 64] [--device cpu] ...
    python benchmarks/fuzzy_art.py [same options]

Workloads (textbook Fuzzy ART, the variant artlib implements; alpha = 1e-3, beta = 1, uniform
random inputs in [0, 1]^dim, complement coded):

1. one network, ``--points`` x ``--dim`` inputs, rho = ``--rho``: fuzzyrl (float32, native
   kernel at 1 and 2 threads, and float64 to check it finds artlib's categories), artlib's C++
   backend (``artlib.optimized.backends.cpp.FuzzyART``) on all points, artlib's Python backend
   (``artlib.FuzzyART``, numba inner functions) on the first ``--python-points`` only -- it is
   too slow for the full run -- compared with fuzzyrl on the same prefix.
2. ensemble: ``--networks`` networks, each with its own ``--points`` inputs, rho = ``--rho``.
   fuzzyrl learns all of them in one call; artlib must run them one after another, so its C++
   backend is timed on ``--artlib-networks`` of them and its points/s (which does not depend on
   how many it runs) is compared. Also the P4 variant (alpha = beta = 0; no artlib equivalent).

points/s = inputs presented / wall time. The box's load average is printed with the results:
other processes on the machine slow every row, fuzzyrl's and artlib's alike.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # machine.py, when run by `fuzzyrl bench`
from machine import cpu_name, load  # noqa: E402


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=20000, help="inputs per network (default 20000)")
    ap.add_argument("--dim", type=int, default=10, help="input dimension M (default 10)")
    ap.add_argument("--rho", type=float, default=0.9, help="vigilance (default 0.9)")
    ap.add_argument(
        "--networks", type=int, default=64, help="networks in the ensemble (default 64)"
    )
    ap.add_argument(
        "--artlib-networks",
        type=int,
        default=2,
        help="ensemble networks artlib C++ runs (default 2)",
    )
    ap.add_argument(
        "--python-points",
        type=int,
        default=2000,
        help="prefix artlib's Python backend runs (default 2000)",
    )
    ap.add_argument(
        "--device",
        default="cpu",
        help="torch device for fuzzyrl (default cpu; others use the torch backend)",
    )
    ap.add_argument(
        "--threads",
        type=int,
        nargs="*",
        default=[1, 2],
        help="torch thread counts to time (default 1 2)",
    )
    ap.add_argument("--no-artlib", action="store_true", help="time fuzzyrl only")
    ap.add_argument("--no-p4", action="store_true", help="skip the P4-variant ensemble row")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print one JSON dict instead of the table")
    args = ap.parse_args(argv)

    import numpy as np
    import torch

    from fuzzyrl import art

    dev = torch.device(args.device)
    backend = "auto" if dev.type == "cpu" else "torch"
    alpha, beta = 1e-3, 1.0
    n, m = args.points, args.dim
    gen = torch.Generator().manual_seed(args.seed)
    data = torch.rand(args.networks, n, m, generator=gen, dtype=torch.float64)  # [P, N, M]
    one = data[0]  # the single-network stream
    threads_before = torch.get_num_threads()
    if dev.type == "cpu":
        art.native_available(warn=True)  # compile (or load) the kernel outside the timings

    def fuzzyrl_fit(
        x: torch.Tensor, threads: int, *, variant="textbook", dtype=torch.float32, a=alpha, b=beta
    ):
        """Learn x [P, N, M]; returns (seconds, counts [P], categories [P, N], module)."""
        torch.set_num_threads(threads)
        p = x.shape[0]
        net = art.FuzzyART(
            m,
            capacity=x.shape[1],
            batch_shape=(p,),
            rho=args.rho,
            alpha=a,
            beta=b,
            variant=variant,
            backend=backend,
            dtype=dtype,
            device=dev,
        )
        xd = x.to(dev, dtype)
        if dev.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        res = net.learn(xd)
        if dev.type == "cuda":
            torch.cuda.synchronize()
        dt = time.perf_counter() - t0
        return dt, net.count.cpu(), res.category.cpu(), net

    fuzzyrl_fit(data[:2, :256], args.threads[0])  # warm-up (thread pool, allocator): not timed
    rows = []  # (workload, implementation, points, seconds, note)
    out: dict = {
        "machine": {
            "cpu": cpu_name(),
            "cores": os.cpu_count(),
            "python": platform.python_version(),
            "torch": torch.__version__,
            "device": str(dev),
            "load_before": load(),
        },
        "config": {
            "points": n,
            "dim": m,
            "rho": args.rho,
            "alpha": alpha,
            "beta": beta,
            "networks": args.networks,
            "artlib_networks": args.artlib_networks,
            "python_points": args.python_points,
            "seed": args.seed,
        },
    }

    # ---- 1. one network ----
    one_fz = {}
    for th in args.threads:
        dt, cnt, cats, _ = fuzzyrl_fit(one[None], th)
        one_fz[th] = dt
        rows.append(
            ("1 network", f"fuzzyrl float32, {th} thread(s)", n, dt, f"{int(cnt[0])} categories")
        )
    dt64, cnt64, cats64, net64 = fuzzyrl_fit(one[None], args.threads[-1], dtype=torch.float64)
    rows.append(
        (
            "1 network",
            f"fuzzyrl float64, {args.threads[-1]} thread(s)",
            n,
            dt64,
            f"{int(cnt64[0])} categories",
        )
    )
    best_one = min(one_fz.values())
    parity = None
    if not args.no_artlib:
        from artlib import FuzzyART as PyFuzzyART
        from artlib.optimized.backends.cpp.FuzzyART import FuzzyART as CppFuzzyART

        x_cc = np.ascontiguousarray(art.complement_code(one).numpy())
        torch.set_num_threads(threads_before)
        CppFuzzyART(rho=args.rho, alpha=alpha, beta=beta).fit(x_cc[:256])  # warm-up: not timed
        cpp = CppFuzzyART(rho=args.rho, alpha=alpha, beta=beta)
        t0 = time.perf_counter()
        cpp.fit(x_cc)
        dt_cpp = time.perf_counter() - t0
        rows.append(("1 network", "artlib C++", n, dt_cpp, f"{len(cpp.W)} categories"))
        w64 = net64.weights[0, : int(cnt64[0])].cpu().numpy()
        same_w = len(cpp.W) == int(cnt64[0]) and bool(np.array_equal(np.asarray(cpp.W), w64))
        parity = {
            "categories_artlib": len(cpp.W),
            "categories_fuzzyrl_f64": int(cnt64[0]),
            "labels_equal": bool(np.array_equal(cpp.labels_, cats64[0].numpy())),
            "weights_equal": same_w,
        }
        out["one_network_parity_float64_vs_artlib_cpp"] = parity
        out["one_network_speedup_vs_artlib_cpp"] = dt_cpp / best_one

        k = min(args.python_points, n)
        py = PyFuzzyART(rho=args.rho, alpha=alpha, beta=beta)
        py.fit(x_cc[:8])  # numba compiles its inner functions on first use: not timed
        py = PyFuzzyART(rho=args.rho, alpha=alpha, beta=beta)
        t0 = time.perf_counter()
        py.fit(x_cc[:k])
        dt_py = time.perf_counter() - t0
        dt_fz_k, _, _, _ = fuzzyrl_fit(one[None, :k], min(one_fz, key=one_fz.get))
        rows.append(
            (
                f"1 network, first {k}",
                "artlib Python (numba)",
                k,
                dt_py,
                f"{len(py.W)} categories; prefix only",
            )
        )
        rows.append(
            (f"1 network, first {k}", "fuzzyrl float32 (best threads)", k, dt_fz_k, "same prefix")
        )
        out["one_network_prefix_speedup_vs_artlib_python"] = dt_py / dt_fz_k

    # ---- 2. ensemble ----
    ens = {}
    for th in args.threads:
        dt, cnt, _, _ = fuzzyrl_fit(data, th)
        ens[th] = dt
        rows.append(
            (
                f"{args.networks} networks",
                f"fuzzyrl float32, {th} thread(s)",
                args.networks * n,
                dt,
                f"categories mean {cnt.double().mean():.0f}",
            )
        )
    best_ens = min(ens.values())
    if not args.no_p4:
        th = min(ens, key=ens.get)
        dt, cnt, _, _ = fuzzyrl_fit(data, th, variant="p4", a=0.0, b=0.0)
        rows.append(
            (
                f"{args.networks} networks",
                f"fuzzyrl P4 variant, {th} thread(s)",
                args.networks * n,
                dt,
                f"categories mean {cnt.double().mean():.0f}; no artlib equivalent",
            )
        )
    if not args.no_artlib:
        torch.set_num_threads(threads_before)
        q = max(1, min(args.artlib_networks, args.networks))
        t0 = time.perf_counter()
        cats_art = []
        for i in range(q):
            x_cc = np.ascontiguousarray(art.complement_code(data[i]).numpy())
            cats_art.append(len(CppFuzzyART(rho=args.rho, alpha=alpha, beta=beta).fit(x_cc).W))
        dt_art = time.perf_counter() - t0
        rows.append(
            (
                f"{args.networks} networks",
                f"artlib C++, {q} of {args.networks} networks in turn",
                q * n,
                dt_art,
                f"categories mean {sum(cats_art) / q:.0f}; {args.networks} would take ~{dt_art * args.networks / q:.0f} s",
            )
        )
        out["ensemble_speedup_vs_artlib_cpp"] = (args.networks * n / best_ens) / (q * n / dt_art)
    torch.set_num_threads(threads_before)
    out["machine"]["load_after"] = load()

    out["rows"] = [
        {
            "workload": w,
            "implementation": impl,
            "points": pts,
            "seconds": round(dt, 4),
            "points_per_s": round(pts / dt, 1),
            "note": note,
        }
        for w, impl, pts, dt, note in rows
    ]
    if args.json:
        print(json.dumps(out, indent=2))
        return out

    mach = out["machine"]
    print(
        f"Fuzzy ART benchmark: {mach['cpu']}, {mach['cores']} cores, torch {mach['torch']}, device {mach['device']}"
    )
    print(
        f"{m}-D uniform inputs, rho={args.rho}, alpha={alpha}, beta={beta}; load average before {mach['load_before']}, after {mach['load_after']}"
    )
    print()
    wl = max(len(r[0]) for r in rows)
    il = max(len(r[1]) for r in rows)
    print(
        f"{'workload':<{wl}}  {'implementation':<{il}}  {'points':>9}  {'seconds':>9}  {'points/s':>11}  note"
    )
    for w, impl, pts, dt, note in rows:
        print(f"{w:<{wl}}  {impl:<{il}}  {pts:>9}  {dt:>9.3f}  {pts / dt:>11,.0f}  {note}")
    print()
    if parity is not None:
        print(
            f"fuzzyrl (float64) vs artlib C++ on the one-network run: categories {parity['categories_fuzzyrl_f64']} vs "
            f"{parity['categories_artlib']}, labels equal: {parity['labels_equal']}, weights equal: {parity['weights_equal']}"
        )
        print(
            f"speed-up, 1 network, vs artlib C++:                {out['one_network_speedup_vs_artlib_cpp']:.1f}x"
        )
        print(
            f"speed-up, first {min(args.python_points, n)} points, vs artlib Python:    {out['one_network_prefix_speedup_vs_artlib_python']:.1f}x"
            f"   (artlib's Python backend runs only the first {min(args.python_points, n)} points: the full run is too slow)"
        )
        print(
            f"speed-up, {args.networks} networks, vs artlib C++ (points/s):  {out['ensemble_speedup_vs_artlib_cpp']:.1f}x   (goal: >= 100x)"
        )
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
