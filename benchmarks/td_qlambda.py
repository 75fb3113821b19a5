"""Tabular Q(lambda): fuzzyrl (all learners in one call) vs a per-learner NumPy loop and
MushroomRL's ``QLambda``, on the same transition stream.

    python benchmarks/td_qlambda.py [--json] [--learners 1024] [--states 16] [--actions 5] ...

Workload: P = ``--learners`` independent learners, S x A tables, on-line Q(lambda) with
replacing traces in the naive (uncut) form that P2 states and MushroomRL implements; alpha =
0.1, gamma = 0.9, lam = 0.9. The stream is random: every learner gets one transition per step
(uniform s, a, s_next; normal r; terminal with probability 0.05, which clears the traces).

Rows (updates/s = learner transitions applied per second, by wall time and by process CPU
time; the box is shared, and CPU time leaves out the time spent waiting for a core):

* ``fuzzyrl`` -- :func:`fuzzyrl.td.q_lambda_update` in place on ``[P, S, A]`` tensors, float32
  and float64, with input validation off (``check=False``, the hot-loop setting) and on; the
  ``native`` rows go through the fused C kernel (:mod:`fuzzyrl.td_native`, the CPU default when
  it compiles; bit-identical to torch), the ``torch`` rows force ``native=False``;
* ``numpy loop`` -- the textbook update per learner, each learner its own ``[S, A]`` float64
  arrays, a Python loop over learners (what one writes without batching);
* ``mushroom-rl`` -- one ``mushroom_rl.algorithms.value.QLambda(trace="replacing")`` agent per
  learner, ``agent._update(s, a, r, s_next, absorbing)`` per transition (its own per-step entry
  point, without the ``Core`` / dataset machinery around it, which would only add time) and
  ``agent.e.reset()`` at terminal transitions. Optional: skipped with a message if missing.
  MushroomRL 1.10 imports ``cv2`` and ``pygame`` for its environments' rendering at package
  import; the tabular code never uses them, so empty stand-ins are put in ``sys.modules`` when
  they are not installed.

The slow peers run ``--peer-steps`` steps (their rate does not depend on how many); all three
start from zero tables on the same stream and their Q-tables are compared after those steps
(max |difference| printed). ``torch.set_num_threads(--threads)``, default 1.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from fuzzyrl.td import q_lambda_update
from fuzzyrl.td_native import native_available

sys.path.insert(0, str(Path(__file__).resolve().parent))  # machine.py, when run by `fuzzyrl bench`
from machine import cpu_name, load  # noqa: E402

ALPHA, GAMMA, LAM = 0.1, 0.9, 0.9




def make_stream(P: int, S: int, A: int, T: int, seed: int = 0) -> dict[str, np.ndarray]:
    """``[T, P]`` arrays: s, a, s_next (int64), r (float64), done (bool)."""
    g = np.random.default_rng(seed)
    return dict(
        s=g.integers(0, S, (T, P)),
        a=g.integers(0, A, (T, P)),
        r=g.standard_normal((T, P)),
        s_next=g.integers(0, S, (T, P)),
        done=g.random((T, P)) < 0.05,
    )


class FuzzyrlRunner:
    """fuzzyrl on the stream, resumable: ``run(n)`` times the next ``n`` steps."""

    def __init__(self, stream, P, S, A, dtype, check, device="cpu", native=None):
        d = {k: torch.as_tensor(v, device=device) for k, v in stream.items()}
        d["r"] = d["r"].to(dtype)
        self.cols = [
            [d[n][t] for n in ("s", "a", "r", "s_next", "done")] for t in range(len(stream["s"]))
        ]
        self.q = torch.zeros(P, S, A, dtype=dtype, device=device)
        self.e = torch.zeros_like(self.q)
        self.check, self.device, self.t, self.native = check, device, 0, native

    def run(self, n: int) -> tuple[float, float]:
        q, e, check, cols, native = self.q, self.e, self.check, self.cols, self.native
        t0, c0 = time.perf_counter(), time.process_time()
        for t in range(self.t, self.t + n):
            q_lambda_update(q, e, *cols[t], ALPHA, GAMMA, LAM, inplace=True, check=check, native=native)
        if self.device != "cpu":
            torch.cuda.synchronize()
        self.t += n
        return time.perf_counter() - t0, time.process_time() - c0


class NumpyRunner:
    """The textbook update per learner, each with its own [S, A] float64 arrays."""

    def __init__(self, stream, P, S, A):
        self.Q = [np.zeros((S, A)) for _ in range(P)]
        self.E = [np.zeros((S, A)) for _ in range(P)]
        self.cols = [stream[n].tolist() for n in ("s", "a", "r", "s_next", "done")]
        self.P, self.t = P, 0

    def run(self, n: int) -> tuple[float, float]:
        Q, E, P = self.Q, self.E, self.P
        s_, a_, r_, s1_, d_ = self.cols
        decay = GAMMA * LAM
        t0, c0 = time.perf_counter(), time.process_time()
        for t in range(self.t, self.t + n):
            st, at, rt, s1t, dt = s_[t], a_[t], r_[t], s1_[t], d_[t]
            for p in range(P):
                q, e, s, a = Q[p], E[p], st[p], at[p]
                v = 0.0 if dt[p] else q[s1t[p]].max()
                delta = rt[p] + GAMMA * v - q[s, a]
                e[s, a] = 1.0
                q += (ALPHA * delta) * e
                if dt[p]:
                    e[:] = 0.0
                else:
                    e *= decay
        self.t += n
        return time.perf_counter() - t0, time.process_time() - c0

    def table(self) -> np.ndarray:
        return np.stack(self.Q)


def import_mushroom():
    """``(QLambda, MDPInfo, Discrete, EpsGreedy, Parameter, version)`` or a reason string."""
    import importlib.util
    import types

    if importlib.util.find_spec("mushroom_rl") is None:
        return "mushroom-rl not installed (pip install --no-deps mushroom-rl)"
    for name in ("cv2", "pygame"):  # rendering-only imports of mushroom_rl.environments
        if importlib.util.find_spec(name) is None:
            stub = types.ModuleType(name)
            stub.__getattr__ = lambda attr, _n=name: _Stub()  # cv2.ocl.setUseOpenCL(False) etc.
            sys.modules[name] = stub
    try:
        import mushroom_rl
        from mushroom_rl.algorithms.value import QLambda
        from mushroom_rl.core import MDPInfo
        from mushroom_rl.policy import EpsGreedy
        from mushroom_rl.utils.parameters import Parameter
        from mushroom_rl.utils.spaces import Discrete
    except Exception as exc:  # noqa: BLE001 - any import failure means: skip the row
        return f"mushroom-rl import failed: {type(exc).__name__}: {exc}"
    return QLambda, MDPInfo, Discrete, EpsGreedy, Parameter, mushroom_rl.__version__


class _Stub:
    """Absorbs any attribute access or call (stand-in for cv2 / pygame at import time)."""

    def __getattr__(self, name):
        return _Stub()

    def __call__(self, *args, **kwargs):
        return _Stub()


class MushroomRunner:
    """One ``QLambda(trace="replacing")`` agent per learner, ``_update`` per transition."""

    def __init__(self, mr, stream, P, S, A):
        QLambda, MDPInfo, Discrete, EpsGreedy, Parameter, _ = mr
        info = MDPInfo(Discrete(S), Discrete(A), GAMMA, 2000)
        self.agents = [
            QLambda(info, EpsGreedy(Parameter(0.01)), Parameter(ALPHA), LAM, trace="replacing")
            for _ in range(P)
        ]
        self.s, self.a = stream["s"][:, :, None], stream["a"][:, :, None]  # its [1] arrays
        self.s1, self.r = stream["s_next"][:, :, None], stream["r"].tolist()
        self.d, self.P, self.t = stream["done"].tolist(), P, 0

    def run(self, n: int) -> tuple[float, float]:
        agents, s_, a_, s1_, r_, d_ = self.agents, self.s, self.a, self.s1, self.r, self.d
        t0, c0 = time.perf_counter(), time.process_time()
        for t in range(self.t, self.t + n):
            for p in range(self.P):
                ag = agents[p]
                ag._update(s_[t, p], a_[t, p], r_[t][p], s1_[t, p], d_[t][p])
                if d_[t][p]:
                    ag.e.reset()
        self.t += n
        return time.perf_counter() - t0, time.process_time() - c0

    def table(self) -> np.ndarray:
        return np.stack([ag.Q.table for ag in self.agents])


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--learners", type=int, default=1024, help="P (default 1024)")
    ap.add_argument("--states", type=int, default=16, help="S (default 16)")
    ap.add_argument("--actions", type=int, default=5, help="A (default 5)")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds (default 5)")
    ap.add_argument("--steps", type=int, default=300, help="fuzzyrl steps per round (default 300)")
    ap.add_argument(
        "--peer-steps", type=int, default=4, help="numpy / mushroom steps per round (default 4)"
    )
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--device", default="cpu", help="torch device for fuzzyrl (default cpu)")
    ap.add_argument("--json", action="store_true", help="print one JSON dict")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    P, S, A = args.learners, args.states, args.actions
    stream = make_stream(P, S, A, args.rounds * max(args.steps, args.peer_steps) + 20)

    native = args.device == "cpu" and native_available()
    runners = {}
    for dt, tag in ((torch.float32, "float32"), (torch.float64, "float64")):
        if native:
            runners[f"fuzzyrl {tag} native"] = (
                FuzzyrlRunner(stream, P, S, A, dt, False, args.device, native=True), 1)
        runners[f"fuzzyrl {tag} torch"] = (
            FuzzyrlRunner(stream, P, S, A, dt, False, args.device, native=False), 1)
    runners["fuzzyrl float32, check=True"] = (
        FuzzyrlRunner(stream, P, S, A, torch.float32, True, args.device), 1)
    runners["numpy loop (float64)"] = (NumpyRunner(stream, P, S, A), 0)  # fmt: skip
    mr = import_mushroom()
    skipped = mr if isinstance(mr, str) else None
    if skipped is None:
        runners[f"mushroom-rl {mr[-1]} QLambda"] = (MushroomRunner(mr, stream, P, S, A), 0)
    for runner, ours in runners.values():  # warm-up, then every table starts from zero
        if ours:
            runner.run(20)
            runner.q.zero_(), runner.e.zero_()
            runner.t = 0
    # interleaved rounds: every implementation runs in every round, so load changes on the
    # (shared) machine hit all of them; the ratio is taken per round, the median reported. Wall
    # time and process CPU time are both kept: on a loaded box CPU time leaves out the time
    # the process waited for a core.
    rates = {name: {"wall": [], "cpu": []} for name in runners}
    for _ in range(args.rounds):
        for name, (runner, ours) in runners.items():
            n = args.steps if ours else args.peer_steps
            wall, cpu = runner.run(n)
            rates[name]["wall"].append(P * n / wall)
            rates[name]["cpu"].append(P * n / max(cpu, 1e-9))
    peers = [n for n, (_, ours) in runners.items() if not ours]
    rows = []
    for name, (runner, ours) in runners.items():
        row = dict(impl=name, steps=runner.t)
        for clock in ("wall", "cpu"):
            row[f"updates_per_s_{clock}"] = float(np.median(rates[name][clock]))
            if ours:
                row[f"ratios_{clock}"] = {
                    peer: float(
                        np.median([a / b for a, b in zip(rates[name][clock], rates[peer][clock])])
                    )
                    for peer in peers
                }
        rows.append(row)
    # correctness: fuzzyrl float64 over the peers' steps == their tables
    check_run = FuzzyrlRunner(stream, P, S, A, torch.float64, False, native=False)
    check_run.run(args.rounds * args.peer_steps)
    ref = check_run.q.cpu().numpy()
    diffs = {n: float(np.abs(runners[n][0].table() - ref).max()) for n in peers}
    same = {}  # the fused kernel and torch after the same stream and steps: identical tables
    if native:
        for tag in ("float32", "float64"):
            a, b = runners[f"fuzzyrl {tag} native"][0], runners[f"fuzzyrl {tag} torch"][0]
            same[tag] = bool(torch.equal(a.q, b.q) and torch.equal(a.e, b.e))
    result = dict(
        benchmark="td_qlambda",
        machine=cpu_name(),
        load=load(),
        threads=args.threads,
        device=args.device,
        torch=torch.__version__,
        numpy=np.__version__,
        P=P,
        S=S,
        A=A,
        rounds=args.rounds,
        rows=rows,
        max_abs_q_difference_vs_fuzzyrl_float64=diffs,
        mushroom_skipped=skipped,
        native=native,
        native_equals_torch=same,
    )
    if args.json:
        print(json.dumps(result))
        return result
    print(
        f"Q(lambda), P={P} learners x S={S} x A={A}; {result['machine']}; torch "
        f"{torch.__version__}, {args.threads} thread(s), device {args.device}; numpy "
        f"{np.__version__}; {args.rounds} interleaved rounds, medians; load {result['load']}"
    )
    print(
        f"{'impl':28s} {'steps':>6s} {'updates/s wall':>15s} {'updates/s CPU':>14s}"
        "  ratios wall | CPU (median of rounds)"
    )
    for r in rows:
        ratios = " | ".join(
            "  ".join(f"{v:,.0f}x {k.split(' ')[0]}" for k, v in r.get(f"ratios_{c}", {}).items())
            for c in ("wall", "cpu")
        )
        print(
            f"{r['impl']:28s} {r['steps']:6d} {r['updates_per_s_wall']:15,.0f} "
            f"{r['updates_per_s_cpu']:14,.0f}  {ratios if ratios != ' | ' else ''}"
        )
    if skipped:
        print(f"mushroom-rl row skipped: {skipped}")
    for k, v in diffs.items():
        n = args.rounds * args.peer_steps
        print(f"max |Q({k}) - Q(fuzzyrl float64)| after {n} steps: {v:.1e}")
    for k, v in same.items():
        print(f"fuzzyrl {k}: native tables == torch tables after {runners[f'fuzzyrl {k} torch'][0].t} steps: {v}")
    return result


if __name__ == "__main__":
    main()
