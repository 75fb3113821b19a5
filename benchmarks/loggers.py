"""TorchRL loggers beside metrics.csv (#14): the cost of the csv mirror, and SIGKILL + resume with it.

1. ``overhead``: :meth:`fuzzyrl.runs.MetricsWriter.write` per row without a logger and with the
   TorchRL ``csv`` mirror (a P1-shaped row of 7 numeric columns, ``--rows`` rows; the logger is
   built before the timing), and :meth:`~fuzzyrl.runs.MetricsWriter.truncate` of all rows to half
   (with the mirror: the scalar files rebuilt).
2. ``resume``: for each trainer named, ``tests/test_resume.py``'s case with ``logger=csv`` added:
   an uninterrupted run and one sent SIGKILL after its first checkpoint, resumed with
   ``fuzzyrl train --resume``; prints the files that differ (wall-time fields excepted, as in the
   test) and the TorchRL scalar files written.

    OMP_NUM_THREADS=1 python benchmarks/loggers.py overhead --rows 2000
    OMP_NUM_THREADS=1 python benchmarks/loggers.py resume approach_ball q_teaching dogged ensemble_tbf online_fcs
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def overhead(rows: int) -> None:
    from fuzzyrl.loggers import MetricsLogger
    from fuzzyrl.runs import MetricsWriter

    def row(i):
        return dict(step=i, sim_minutes=i / 600, escaped=0.25, generations_mean=3.5, situations_mean=1.0,
                    ltm_hits_mean=0.0, solved_mean=0.5)

    for kind in ("none", "csv"):
        with tempfile.TemporaryDirectory() as d:
            d = Path(d)
            m = MetricsWriter(d / "metrics.csv", logger=None if kind == "none" else MetricsLogger("csv", d / "logs", "b"))
            m.write(row(0))  # builds the logger (the torchrl import) outside the timing
            t = time.perf_counter()
            for i in range(1, rows):
                m.write(row(i))
            w = (time.perf_counter() - t) / (rows - 1)
            t = time.perf_counter()
            m.truncate(lambda r: int(r["step"]) <= rows // 2)
            tr = time.perf_counter() - t
            m.close()
        print(f"logger={kind}: write {w * 1e6:.0f} us/row (7 numeric columns); truncate {rows} -> {rows // 2} rows "
              f"{tr * 1e3:.0f} ms")


def resume(trainers: list[str]) -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    import test_resume as tr

    for name in trainers:
        config, overrides, checkpoint = tr.CASES[name]
        overrides = [*overrides, "logger=csv"]
        t0 = time.time()
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d)
            work = tmp / "cwd"
            work.mkdir()
            a = tr._cli("train", config, *overrides, "--runs", str(tmp / "a"), cwd=work)
            b = tr._cli("train", config, *overrides, "--runs", str(tmp / "b"), cwd=work)
            run_b = tr._kill_after_checkpoint(b, tmp / "b", checkpoint)
            tr._finish(a, f"uninterrupted {name}")
            tr._finish(tr._cli("train", "--resume", str(run_b), cwd=work), f"resumed {name}")
            fa, fb = tr._files(tr._only_run(tmp / "a")), tr._files(run_b)
            wall = tr.WALL.get(name, {})
            differ = sorted(set(fa) ^ set(fb))
            for rel in sorted(set(fa) & set(fb)):
                if rel in wall:
                    if wall[rel] is not None and tr._without(fa[rel], rel, wall[rel]) != tr._without(fb[rel], rel, wall[rel]):
                        differ.append(rel)
                elif fa[rel].read_bytes() != fb[rel].read_bytes():
                    differ.append(rel)
            logs = sorted(k for k in fa if k.startswith("logs/"))
            print(f"{name}: {len(fa)} files, {len(logs)} TorchRL scalar files (e.g. {logs[:2]}), differing after "
                  f"SIGKILL + resume: {differ or 'none'} ({time.time() - t0:.0f} s)", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    o = sub.add_parser("overhead")
    o.add_argument("--rows", type=int, default=2000)
    r = sub.add_parser("resume")
    r.add_argument("trainers", nargs="+")
    args = ap.parse_args()
    overhead(args.rows) if args.what == "overhead" else resume(args.trainers)


if __name__ == "__main__":
    main()
