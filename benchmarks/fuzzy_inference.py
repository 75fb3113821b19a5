"""Fuzzy inference throughput: fuzzyrl vs scikit-fuzzy, simpful and pyfuzzylite, in one run.

The controller is the reference one (tests/data/fuzzy_reference_outputs.json): 2 inputs with 5
triangular sets each, 25 rules (full grid), 1 output with 5 triangular sets. Variants:

* ``height``   -- product t-norm, weighted average of the rules' singleton consequents (TSK-0);
* ``coa``      -- min t-norm, centre of area over max-aggregated singletons;
* ``centroid`` -- Mamdani max-min, centroid over the output universe (fuzzyrl: exact).

fuzzyrl runs as the torch module (eager, differentiable, ``fuzzyrl-torch``) and as
:class:`fuzzyrl.fuzzy.kernel.ControllerKernel` (inference only): its Warp backend
(``fuzzyrl-kernel``) and, on the CPU, its native C backend (``fuzzyrl-native``), on one CPU
thread. At each batch the fuzzyrl paths -- and pyfuzzylite, from batch 1e5, on its capped batch --
are timed in turn over ``--rounds`` rounds (interleaved, so a change in the machine's load hits
them alike) and the median of the rounds is reported; the ``x_pyfuzzylite`` ratio at those batches
uses the pyfuzzylite rate of the same rounds. ``*.step`` rows are the control-loop call at batch
1, timed as loops of 2 000 calls (no per-call timer overhead), in wall-clock and in CPU time
(``cpu_latency_us``: this process's CPU seconds per call, which a busy box does not inflate). Each peer runs its fastest path
(pyfuzzylite and scikit-fuzzy on numpy arrays; simpful per sample). Slow peers are timed on a
capped number of samples and their samples/s used for the ratio at larger batches. Errors are
the max deviation from the exact outputs on the reference's 200 random points. The load average
is recorded before and after.

    python benchmarks/fuzzy_inference.py [--json] [--quick] [--device cuda] [--rounds 3]
    fuzzyrl bench fuzzy
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))  # machine.py, when run by `fuzzyrl bench`

from fuzzy_cases import reference_controller, reference_data  # noqa: E402
from machine import cpu_name, load  # noqa: E402

VARIANTS = {"height": "ts0_prod", "coa": "singleton_coa", "centroid": "mamdani_centroid"}


def timeit(fn, min_time=0.3, max_reps=10_000, warmup=1):
    """Median seconds per call over repeated runs lasting at least ``min_time`` in total."""
    for _ in range(warmup):
        fn()
    times, total = [], 0.0
    while total < min_time and len(times) < max_reps:
        t = time.perf_counter()
        fn()
        dt = time.perf_counter() - t
        times.append(dt)
        total += dt
    return statistics.median(times)


def interleaved(fns, rounds=3, **kw):
    """Median over ``rounds`` of :func:`timeit` for each of ``fns`` (a dict), timed in turn."""
    per = {k: [] for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            per[k].append(timeit(fn, **kw))
    return {k: statistics.median(v) for k, v in per.items()}


def loop_latency(fns, rounds=3, n=2000):
    """Seconds per call of each of ``fns``: loops of ``n`` calls, timed in turn, median of rounds.

    Returns ``{name: (wall, cpu)}``: wall-clock and this process's CPU time per call (the CPU
    time is what one core spends on a call; on a loaded box the wall clock also counts the
    time the process waited for a core)."""
    per = {k: [] for k in fns}
    for fn in fns.values():
        fn()
    for _ in range(rounds):
        for k, fn in fns.items():
            t, c = time.perf_counter(), time.process_time()
            for _ in range(n):
                fn()
            per[k].append(((time.perf_counter() - t) / n, (time.process_time() - c) / n))
    return {k: (statistics.median(a for a, _ in v), statistics.median(b for _, b in v)) for k, v in per.items()}


def inputs(n, gen):
    x = gen.random((n, 2))
    x[:, 1] = 2 * x[:, 1] - 1
    return x


# ----------------------------------------------------------------------------------- peers
def pyfuzzylite_engine(variant):
    import fuzzylite as fl

    d = reference_data()
    eng = fl.Engine(name="bench")
    for spec in d["inputs"]:
        v = fl.InputVariable(name=spec["name"], minimum=spec["range"][0], maximum=spec["range"][1])
        v.terms = [fl.Triangle(t["name"], *t["triangle_abc"]) for t in spec["terms"]]
        eng.input_variables.append(v)
    o = d["output"]
    out = fl.OutputVariable(name=o["name"], minimum=o["range"][0], maximum=o["range"][1])
    if variant == "centroid":
        out.terms = [fl.Triangle(t["name"], *t["triangle_abc"]) for t in o["terms"]]
        out.defuzzifier = fl.Centroid()  # default resolution (1000)
        out.aggregation = fl.Maximum()
        block = fl.RuleBlock(conjunction=fl.Minimum(), implication=fl.Minimum(), activation=fl.General())
    else:
        out.terms = [fl.Constant(t["name"], d["singleton_consequents"][t["name"]]) for t in o["terms"]]
        out.defuzzifier = fl.WeightedAverage()
        # v8 aggregates repeated activations of one term with this operator: max = singleton COA
        out.aggregation = fl.Maximum() if variant == "coa" else None
        tnorm = fl.AlgebraicProduct() if variant == "height" else fl.Minimum()
        block = fl.RuleBlock(conjunction=tnorm, activation=fl.General())
    eng.output_variables.append(out)
    for r in d["rules"]:
        ante = " and ".join(f"{k} is {v}" for k, v in r["if"].items())
        cons = " and ".join(f"{k} is {v}" for k, v in r["then"].items())
        block.rules.append(fl.Rule.create(f"if {ante} then {cons}", eng))
    eng.rule_blocks.append(block)

    def run(x):
        eng.input_variable(0).value = x[:, 0]
        eng.input_variable(1).value = x[:, 1]
        eng.process()
        return np.asarray(eng.output_variable(0).value, dtype=float)

    return run


def skfuzzy_system():
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    d = reference_data()

    def var(spec, cls):
        lo, hi = spec["range"]
        v = cls(np.linspace(lo, hi, 201), spec["name"])
        for t in spec["terms"]:
            v[t["name"]] = fuzz.trimf(v.universe, t["triangle_abc"])
        return v

    a = [var(s, ctrl.Antecedent) for s in d["inputs"]]
    o = var(d["output"], ctrl.Consequent)
    rules = [ctrl.Rule(a[0][r["if"]["distance"]] & a[1][r["if"]["angle"]], o[r["then"]["turn"]]) for r in d["rules"]]
    system = ctrl.ControlSystem(rules)

    def run(x):
        sim = ctrl.ControlSystemSimulation(system)
        sim.input["distance"] = x[:, 0]
        sim.input["angle"] = x[:, 1]
        sim.compute()
        return np.asarray(sim.output["turn"], dtype=float).reshape(-1)

    return run


def simpful_system():
    import simpful as sf

    d = reference_data()
    fs = sf.FuzzySystem(show_banner=False, verbose=False)
    for spec in d["inputs"] + [d["output"]]:
        sets = [sf.FuzzySet(function=sf.Triangular_MF(*t["triangle_abc"]), term=t["name"]) for t in spec["terms"]]
        fs.add_linguistic_variable(spec["name"], sf.LinguisticVariable(sets, universe_of_discourse=spec["range"]))
    fs.add_rules(
        [f"IF (distance IS {r['if']['distance']}) AND (angle IS {r['if']['angle']}) THEN (turn IS {r['then']['turn']})" for r in d["rules"]]
    )

    def run(x):
        out = np.empty(len(x))
        for i, (a, b) in enumerate(x):
            fs.set_variable("distance", float(a))
            fs.set_variable("angle", float(b))
            out[i] = fs.Mamdani_inference(["turn"], subdivisions=1000)["turn"]
        return out

    return run


# ----------------------------------------------------------------------------------- main
GENERAL_MAMDANI = """\
Engine: bell_sigmoid
InputVariable: a
  range: 0.0 1.0
  term: lo Bell 0.0 0.3 2.0
  term: mid Bell 0.5 0.25 2.0
  term: hi Sigmoid 0.7 15.0
InputVariable: b
  range: 0.0 1.0
  term: lo Sigmoid 0.3 -15.0
  term: mid Bell 0.5 0.25 2.0
  term: hi Bell 1.0 0.3 2.0
OutputVariable: y
  range: 0.0 1.0
  aggregation: Maximum
  defuzzifier: Centroid 200
  default: nan
  term: lo Bell 0.0 0.25 2.0
  term: mid Bell 0.5 0.2 2.0
  term: hi Sigmoid 0.75 20.0
RuleBlock: rules
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  activation: General
  rule: if a is lo and b is lo then y is lo
  rule: if a is mid or b is mid then y is mid
  rule: if a is hi and b is not lo then y is hi
  rule: if a is lo and b is hi then y is mid
"""
GENERAL_TSK1 = """\
Engine: tsk1
InputVariable: a
  range: 0.0 1.0
  term: lo Bell 0.0 0.4 2.0
  term: hi Bell 1.0 0.4 2.0
InputVariable: b
  range: 0.0 1.0
  term: lo Bell 0.0 0.4 2.0
  term: hi Bell 1.0 0.4 2.0
OutputVariable: y
  range: -5.0 5.0
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  term: f1 Linear 1.0 -2.0 0.5
  term: f2 Linear -0.5 3.0 0.0
  term: f3 Linear 0.2 0.2 0.1
  term: f4 Linear 2.0 1.0 -1.0
RuleBlock: rules
  conjunction: AlgebraicProduct
  implication: none
  activation: General
  rule: if a is lo and b is lo then y is f1
  rule: if a is lo and b is hi then y is f2
  rule: if a is hi and b is lo then y is f3
  rule: if a is hi and b is hi then y is f4
"""


def _skfuzzy_bell_sigmoid():
    """scikit-fuzzy's ControlSystem for GENERAL_MAMDANI (gbellmf / sigmf, 200-point universe)."""
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    u = np.linspace(0.0, 1.0, 201)
    a, b = ctrl.Antecedent(u, "a"), ctrl.Antecedent(u, "b")
    y = ctrl.Consequent((np.arange(200) + 0.5) / 200, "y")
    a["lo"], a["mid"], a["hi"] = fuzz.gbellmf(u, 0.3, 2, 0), fuzz.gbellmf(u, 0.25, 2, 0.5), fuzz.sigmf(u, 0.7, 15)
    b["lo"], b["mid"], b["hi"] = fuzz.sigmf(u, 0.3, -15), fuzz.gbellmf(u, 0.25, 2, 0.5), fuzz.gbellmf(u, 0.3, 2, 1.0)
    uy = y.universe
    y["lo"], y["mid"], y["hi"] = fuzz.gbellmf(uy, 0.25, 2, 0), fuzz.gbellmf(uy, 0.2, 2, 0.5), fuzz.sigmf(uy, 0.75, 20)
    rules = [ctrl.Rule(a["lo"] & b["lo"], y["lo"]), ctrl.Rule(a["mid"] | b["mid"], y["mid"]),
             ctrl.Rule(a["hi"] & ~b["lo"], y["hi"]), ctrl.Rule(a["lo"] & b["hi"], y["mid"])]
    sim = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))

    def run(x):
        out = np.empty(len(x))
        for k, (va, vb) in enumerate(x):
            sim.input["a"], sim.input["b"] = va, vb
            sim.compute()
            out[k] = sim.output["y"]
        return out

    return run


def general_rows(n: int) -> dict:
    """Bell/Sigmoid Mamdani (Centroid 200) and TSK-1 (Linear) FuzzyEngines against pyfuzzylite
    (same FLL) and scikit-fuzzy (Mamdani only; it has no TSK), at batch ``n`` on one core; and
    each engine as a population of 64 (``batch_shape=(64,)``, ``[64, n / 64, 2]`` inputs).

    Before / after the hot-path rework (one run, interleaved, load 6.4 on 2 shared cores):
    Mamdani 5.6e4-6.3e4 -> 2.6e5-2.8e5 samples/s (0.64-0.74x -> 2.8x pyfuzzylite), TSK-1
    4.5e5-5.1e5 -> 0.9e6-1.3e6 (0.68-0.82x -> 1.4-1.8x)."""
    import fuzzylite as fl

    from fuzzyrl.fuzzy.fll import load_fll

    gen = np.random.default_rng(0)
    x = gen.uniform(0.05, 0.95, (n, 2))
    rows = []
    for name, text in (("bell_sigmoid_mamdani", GENERAL_MAMDANI), ("tsk1_linear", GENERAL_TSK1)):
        eng = load_fll(text, dtype=torch.float64, engine="general")
        xt = torch.tensor(x)
        with torch.no_grad():
            ours = eng(xt).numpy()[:, 0]
            dt = timeit(lambda eng=eng, xt=xt: eng(xt), min_time=1.0, max_reps=5)
        py = fl.FllImporter().from_string(text)
        cap = min(n, 10_000)

        def run_py(xs, py=py):
            py.input_values = xs
            py.process()
            return np.asarray(py.output_values).reshape(-1)

        ref = run_py(x[:cap])
        err = float(np.nanmax(np.abs(ours[:cap] - ref)))
        dt_py = timeit(lambda run_py=run_py, cap=cap: run_py(x[:cap]), min_time=1.0, max_reps=3)
        row = dict(impl="fuzzyrl-engine", variant=name, batch=n, samples_per_s=n / dt,
                   pyfuzzylite_per_s=cap / dt_py, x_pyfuzzylite=(n / dt) / (cap / dt_py), max_error_vs_pyfuzzylite=err)
        if name == "bell_sigmoid_mamdani":
            try:
                sk = _skfuzzy_bell_sigmoid()
                m = 300
                dt_sk = timeit(lambda sk=sk, m=m: sk(x[:m]), min_time=1.0, max_reps=2)
                row.update(skfuzzy_per_s=m / dt_sk, x_skfuzzy=(n / dt) / (m / dt_sk),
                           max_error_vs_skfuzzy=float(np.nanmax(np.abs(sk(x[:50]) - ours[:50]))))
            except Exception as err_:  # a missing peer is reported, not fatal
                row["skfuzzy"] = f"unavailable ({err_})"
        rows.append(row)
        print(json.dumps(row))
        # a population: P = 64 engines (each its own sets) x B rows, one call, no loop over P
        pop = load_fll(text, dtype=torch.float64, engine="general", batch_shape=(64,))
        b = max(1, n // 64)
        xp = torch.tensor(gen.uniform(0.05, 0.95, (64, b, 2)))
        with torch.no_grad():
            dt_pop = timeit(lambda pop=pop, xp=xp: pop(xp), min_time=1.0, max_reps=5)
        row = dict(impl="fuzzyrl-engine P=64", variant=name, batch=64 * b, samples_per_s=64 * b / dt_pop)
        rows.append(row)
        print(json.dumps(row))
    return {"rows": rows}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="small batches and caps (a smoke run)")
    ap.add_argument("--device", default="cpu", help="cpu or cuda (GPU: fuzzyrl only, batches up to 1e7)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (the goals are per CPU core)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved timing rounds per batch (median reported)")
    ap.add_argument("--general", action="store_true",
                    help="only the general-engine rows: Bell/Sigmoid Mamdani and TSK-1 at batch 1e5")
    args = ap.parse_args(argv)
    if args.general:
        torch.set_num_threads(args.threads)
        return general_rows(100_000 if not args.quick else 2_000)
    torch.set_num_threads(args.threads)
    warnings.filterwarnings("ignore")
    gen = np.random.default_rng(0)
    d = reference_data()
    ref_x = np.array(d["random_check"]["inputs"])
    batches = [1, 1000, 100_000, 1_000_000] if not args.quick else [1, 1000, 10_000]
    caps = {"pyfuzzylite": 100_000, "pyfuzzylite-centroid": 10_000, "scikit-fuzzy": 10_000, "simpful": 40}
    if args.quick:
        caps = {k: min(v, 1000) for k, v in caps.items()} | {"simpful": 5}
    dev = torch.device(args.device)
    from fuzzyrl.fuzzy import native
    from fuzzyrl.fuzzy.kernel import ControllerKernel

    results = {"machine": platform.node(), "cpu": cpu_name(), "torch": torch.__version__,
               "threads": args.threads, "device": str(dev), "date": time.strftime("%Y-%m-%d"),
               "load_average": load(), "rows": []}
    use_native = dev.type == "cpu" and native.native_available()
    if dev.type == "cpu" and not use_native:
        print(f"fuzzyrl-native: unavailable ({native.native_error()})", file=sys.stderr)
    if dev.type == "cuda":
        results["gpu"] = torch.cuda.get_device_name(dev)

    def add(**row):
        results["rows"].append(row)

    peers = {}
    if dev.type == "cpu":
        for variant in VARIANTS:
            try:
                peers[("pyfuzzylite", variant)] = pyfuzzylite_engine(variant)
            except Exception as err:  # a missing peer is reported, not fatal
                print(f"pyfuzzylite {variant}: unavailable ({err})", file=sys.stderr)
        for name, make in (("scikit-fuzzy", skfuzzy_system), ("simpful", simpful_system)):
            try:
                peers[(name, "centroid")] = make()
            except Exception as err:
                print(f"{name}: unavailable ({err})", file=sys.stderr)

    # peers: accuracy, throughput on a capped batch, latency at batch 1
    peer_rate = {}
    for (name, variant), run in peers.items():
        exact = np.array(d["random_check"]["exact"][VARIANTS[variant]])
        n_err = 200 if name != "simpful" else 20
        err = float(np.abs(run(ref_x[:n_err]) - exact[:n_err]).max())
        cap = caps["pyfuzzylite-centroid" if (name == "pyfuzzylite" and variant == "centroid") else name]
        x = inputs(cap, gen)
        dt = timeit(lambda run=run, x=x: run(x), min_time=0.5, max_reps=5)
        lat = timeit(lambda run=run, x=x: run(x[:1]), min_time=0.2, max_reps=200)
        peer_rate[(name, variant)] = cap / dt
        add(impl=name, variant=variant, batch=cap, samples_per_s=cap / dt, latency_us=lat * 1e6, max_error=err)

    # fuzzyrl: per batch, every path (and pyfuzzylite from 1e5) timed in turn, median of rounds
    rounds = args.rounds if not args.quick else 1
    for variant, ref_name in VARIANTS.items():
        exact = torch.tensor(d["random_check"]["exact"][ref_name])
        module = reference_controller(ref_name).to(dev)
        impls = {"fuzzyrl-torch": module, "fuzzyrl-kernel": ControllerKernel(module, device=dev, backend="warp")}
        if use_native:
            impls["fuzzyrl-native"] = ControllerKernel(module, device=dev, backend="native")
        xr = torch.tensor(ref_x, dtype=torch.float32, device=dev)
        with torch.no_grad():
            errs = {impl: (fn(xr)[:, 0].cpu() - exact).abs().max().item() for impl, fn in impls.items()}
        py = peers.get(("pyfuzzylite", variant))
        py_cap = caps["pyfuzzylite-centroid" if variant == "centroid" else "pyfuzzylite"]
        bl = batches if dev.type == "cpu" else [1, 100_000, 1_000_000, 10_000_000]
        for b in bl:
            x = torch.tensor(inputs(b, gen), dtype=torch.float32, device=dev)
            fns = {}
            for impl, fn in impls.items():
                def call(fn=fn, x=x):
                    with torch.no_grad():
                        fn(x)
                    if dev.type == "cuda":
                        torch.cuda.synchronize()

                fns[impl] = call
            n_py = min(b, py_cap)
            if py is not None and b >= 100_000:
                x_py = inputs(n_py, gen)
                fns["pyfuzzylite"] = lambda py=py, x_py=x_py: py(x_py)
            dts = interleaved(fns, rounds, min_time=0.3 if b < 100_000 else 1.0, max_reps=2000 if b == 1 else 20)
            py_rate = n_py / dts.pop("pyfuzzylite") if "pyfuzzylite" in dts else None
            for impl, dt in dts.items():
                row = dict(impl=impl, variant=variant, batch=b, samples_per_s=b / dt, max_error=errs[impl])
                if b == 1:
                    row["latency_us"] = dt * 1e6
                for (pname, pvar), rate in peer_rate.items():
                    if pvar == variant and b >= 1000:
                        rate = py_rate if (pname == "pyfuzzylite" and py_rate is not None) else rate
                        row[f"x_{pname}"] = (b / dt) / rate
                if py_rate is not None:
                    row["pyfuzzylite_per_s"] = py_rate  # measured in the same rounds
                add(**row)
            if b == 1:  # the control-loop call: no no_grad, no copy out, loops of 2000 calls
                steps = {}
                for impl, fn in impls.items():
                    if impl == "fuzzyrl-torch":
                        continue

                    def step(x=x, kernel=fn):
                        kernel.step(x)
                        if dev.type == "cuda":
                            torch.cuda.synchronize()

                    steps[impl + ".step"] = step
                for impl, (dt, cpu) in loop_latency(steps, rounds).items():
                    add(impl=impl, variant=variant, batch=1, samples_per_s=1 / dt, latency_us=dt * 1e6,
                        cpu_latency_us=cpu * 1e6, max_error=errs[impl[: -len(".step")]])
        # population: P = 64 controllers x B = 4096 inputs
        pop = reference_controller(ref_name, batch_shape=(64,)).to(dev)
        pimpls = {"fuzzyrl-torch": pop, "fuzzyrl-kernel": ControllerKernel(pop, device=dev, backend="warp")}
        if use_native:
            pimpls["fuzzyrl-native"] = ControllerKernel(pop, device=dev, backend="native")
        xp = torch.tensor(inputs(64 * 4096, gen), dtype=torch.float32, device=dev).reshape(64, 4096, 2)
        fns = {}
        for impl, fn in pimpls.items():
            def call(fn=fn, xp=xp):
                with torch.no_grad():
                    fn(xp)
                if dev.type == "cuda":
                    torch.cuda.synchronize()

            fns[impl] = call
        for impl, dt in interleaved(fns, rounds, min_time=1.0, max_reps=20).items():
            add(impl=impl + " P=64", variant=variant, batch=64 * 4096, samples_per_s=64 * 4096 / dt)

    results["load_after"] = load()
    if args.json:
        print(json.dumps(results, indent=1))
    else:
        print(f"# fuzzy inference, {results['date']}, {results['cpu']}, torch {results['torch']}, "
              f"{args.threads} thread(s), device {results['device']}" + (f" ({results['gpu']})" if "gpu" in results else "")
              + f", load average {results['load_average']} before, {results['load_after']} after")
        print(f"{'impl':<24}{'variant':<10}{'batch':>10}{'samples/s':>14}{'latency us':>20}{'max err':>10}  ratios")
        for r in results["rows"]:
            ratios = "  ".join(f"{k[2:]} {v:,.0f}x" for k, v in r.items() if k.startswith("x_"))
            lat = f"{r['latency_us']:.1f}" if "latency_us" in r else ""
            lat += f" ({r['cpu_latency_us']:.1f} cpu)" if "cpu_latency_us" in r else ""
            err = f"{r['max_error']:.1e}" if "max_error" in r else ""
            print(f"{r['impl']:<24}{r['variant']:<10}{r['batch']:>10,}{r['samples_per_s']:>14,.0f}{lat:>20}{err:>10}  {ratios}")
    return results


if __name__ == "__main__":
    main()
