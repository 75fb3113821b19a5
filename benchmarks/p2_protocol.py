"""Wall time of P2's whole four-phase protocol (trainers/q_teaching.py) for 30 learners in one run.

    python benchmarks/p2_protocol.py [--json] [--learners 30] [--config configs/p2_teaching.yaml]
                                     [--single] [key=value ...]

Runs ``train`` on the preset (plots off) in a temporary run directory and reports the wall and
process CPU time of the whole protocol (5 lessons, 30 + 30 greedy trials, 30 autonomous
episodes per learner), the primitive simulator steps and decisions it took, and the load of the
(shared) machine. With ``--single`` it also runs one learner alone (``learners=1``) and reports
``learners x`` that time against the batched run: what running the learners one after another
would cost, and the ratio of primitive simulator steps per second (learner 0's episodes need not
be as long as the average learner's). ``torch.set_num_threads(1)``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))  # machine.py, when run by `fuzzyrl bench`
from machine import load  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]



def timed_run(config_path: str, overrides: list[str]) -> dict:
    from fuzzyrl.config import load_config
    from fuzzyrl.runs import RunDir
    from fuzzyrl.trainers.q_teaching import Config, train

    config = load_config(Config, config_path, ["plots=false", *overrides])
    with tempfile.TemporaryDirectory() as tmp:
        run = RunDir.create("bench", root=tmp)
        t0, c0 = time.perf_counter(), time.process_time()
        summary = train(config, run)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        rec = torch.load(run.checkpoint_path(), weights_only=True)["records"]
    steps = sum(int(rec[f"{ph}_steps"].sum()) for ph in ("before", "online", "after")) + int(rec["lesson_steps"].sum())
    return {"learners": config.learners, "wall_s": wall, "cpu_s": cpu, "primitive_steps": steps,
            "phase4_scored": summary["after"]["scored"]}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "p2_teaching.yaml"))
    ap.add_argument("--learners", type=int, default=30)
    ap.add_argument("--single", action="store_true", help="also time one learner alone")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    load0 = load()
    rows = [timed_run(args.config, [f"learners={args.learners}", *args.overrides])]
    if args.single:
        rows.append(timed_run(args.config, ["learners=1", *args.overrides]))
    result = {"benchmark": "p2_protocol", "config": Path(args.config).name, "machine": platform.processor() or platform.machine(),
              "torch": torch.__version__, "load_before": load0, "load_after": load(), "rows": rows}
    if args.single:
        result["sequential_estimate_s"] = rows[1]["wall_s"] * args.learners
        result["batched_speedup"] = result["sequential_estimate_s"] / rows[0]["wall_s"]
        # learner 0 alone is learner 0 of the batch (same noise, same exploration), but its episodes
        # may be shorter or longer than the average learner's: compare primitive steps per second too
        result["throughput_ratio"] = (rows[0]["primitive_steps"] / rows[0]["wall_s"]) / (
            rows[1]["primitive_steps"] / rows[1]["wall_s"])
    if args.json:
        print(json.dumps(result))
        return result
    print(f"P2 protocol ({result['config']}), torch {torch.__version__}, 1 thread; load {load0} -> {result['load_after']}")
    for r in rows:
        print(f"  {r['learners']:3d} learners: wall {r['wall_s']:7.1f} s  CPU {r['cpu_s']:7.1f} s  "
              f"{r['primitive_steps']:,} primitive steps ({r['primitive_steps'] / r['wall_s']:,.0f}/s wall)  "
              f"phase-4 scored {r['phase4_scored']:.3f}")
    if args.single:
        print(f"  {args.learners} x one learner alone: {result['sequential_estimate_s']:.0f} s; batched run "
              f"{result['batched_speedup']:.1f}x faster; primitive steps per second {result['throughput_ratio']:.1f}x")
    return result


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
