"""P0's ablation table: the AB controller's input sets tuned by the GA, by PPO and by back-propagation,
10 seeds each, the same simulator-step budget, evaluated on held-out start cells.

``OMP_NUM_THREADS=1 python benchmarks/p0_ablation.py [--config configs/p0_ablation.yaml] [--budget 480000]``

1. Structure learning (fuzzy Q with backup updating) once for ``G = ga.runs`` seeds: every
   method of seed ``g`` starts from seed ``g``'s structured FLC (its consequents and the rule of
   thumb sets) -- not counted in the budget.
2. Each method gets ``budget`` simulator steps per seed (one step = one primitive step of one
   robot inside a trial), all seeds in one vectorised run:

   * GA (raw genes, P0: invalid FLCs given up, and increments): generations until the seed's
     executed steps reach the budget (each seed stops at the first generation that reaches it;
     its best individual then is the result; the batch runs on until every seed has stopped);
   * PPO (:func:`fuzzyrl.trainers.approach_ball.ppo_tuning`): ``ceil(budget / (E T))``
     iterations of ``E`` envs x ``T`` steps per seed, all seeds in one env batch;
   * back-prop (:func:`fuzzyrl.trainers.approach_ball.gradient_tuning`): ``budget // (B T)``
     Adam steps, each a differentiable rollout of the ``B`` training starts x ``T`` steps -- the
     kinematic model's steps, not the simulator's, counted the same way.

   All train on the GA's ``ga.trials`` training cells (:func:`~fuzzyrl.trainers.approach_ball.ga_cells`).
3. Every method's final FLC (and the structured FLC, untuned) is evaluated on the simulator,
   greedy, on the **held-out** start cells (all cells but the training ones), ``--repeats``
   trials per cell with fresh noise and jitter; payoff (eq 3) per seed is the mean over those
   trials; the table gives mean ± sd over seeds.

Writes ``--out`` (markdown) and the same name with ``.json``.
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

OUT = "benchmarks/results/p0_ablation_2026-12-22.md"


class _Rows:
    def write(self, row):
        pass


def ga_to_budget(tr, config, q, parametrization: str, budget: int, max_generations: int) -> dict:
    """The trainer's GA (same fitness, operators, seeds and gene codings as
    ``parameter_learning``), each seed stopped once its executed simulator steps reach ``budget``."""
    from fuzzyrl.algorithms.approach_ball import (
        ab_controller,
        gene_bounds,
        gene_scale,
        genes_from_quadruples,
        quadruples_from_genes,
        quadruples_of,
    )
    from fuzzyrl.ga import RealGAState, ga_offspring, init_around
    from fuzzyrl.rng import KeyedRNG

    ga = config.ga
    G, N, B = ga.runs, ga.population, ga.trials
    cons = q.argmax(-1)
    world = tr.Trials(config, G * N, B)
    flc = ab_controller(consequents=cons.repeat_interleave(N, 0), batch_shape=(G * N,))
    structured = quadruples_of(ab_controller(batch_shape=(G,)))
    scale = gene_scale(flc)
    center = genes_from_quadruples(structured, scale, parametrization)
    low, high = gene_bounds(structured.shape[1], parametrization)
    rng = KeyedRNG(config.seed * 131 + (7 if parametrization == "raw" else 11), torch.arange(G))
    evaluate = tr.ga_fitness_fn(config, world, flc, cons.repeat_interleave(N, 0), scale, parametrization, structured,
                                {"sim_steps": 0})
    t0 = time.perf_counter()
    genes = init_around(center, ga.init_spread, rng.uniform((N, center.shape[-1])), low=low, high=high)
    if ga.include_structured:
        genes[:, 0] = center
    fit, info = evaluate(genes, 0)
    used = info["steps"].sum((1, 2))  # [G]
    state = RealGAState(genes, fit, 0)
    gens = torch.zeros(G, dtype=torch.long)
    hist = [fit.max(-1).values]
    while bool((used < budget).any()) and state.generation < max_generations:
        genes = ga_offspring(state.genes, state.fitness, rng, ga.ga, low=low, high=high)
        fit, info = evaluate(genes, state.generation + 1)
        run = used < budget  # [G] seeds still within their budget take this generation
        used = used + torch.where(run, info["steps"].sum((1, 2)), torch.zeros_like(used))
        gens += run.long()
        state = RealGAState(torch.where(run[:, None, None], genes, state.genes),
                            torch.where(run[:, None], fit, state.fitness), state.generation + 1)
        hist.append(state.fitness.max(-1).values)
    wall = time.perf_counter() - t0
    best = state.genes[torch.arange(G), state.fitness.argmax(-1)]
    return {"quads": quadruples_from_genes(best, scale, parametrization), "sim_steps": used, "generations": gens,
            "wall_s": wall, "train_max_fitness": torch.stack(hist)}


def evaluate(tr, config, quads: torch.Tensor, cons: torch.Tensor, cells: torch.Tensor, repeats: int) -> dict:
    """Greedy trials of each seed's FLC (``quads [G, Q, 4]``) from ``cells``, ``repeats`` times."""
    from fuzzyrl.algorithms.approach_ball import ab_controller, set_quadruples

    G = cons.shape[0]
    flc = ab_controller(consequents=cons, batch_shape=(G,))
    set_quadruples(flc, quads)
    pay, hit, steps = [], [], []
    for k in range(repeats):
        ev = tr.evaluate_controllers(config, flc, cons, cells, key=100 + k)
        pay.append(ev["payoff"])
        hit.append(ev["reached"].double())
        steps.append(ev["steps"].double())
    pay, hit, steps = torch.cat(pay, -1), torch.cat(hit, -1), torch.cat(steps, -1)  # [G, repeats C]
    return {"payoff_per_seed": pay.mean(-1).tolist(), "reached_per_seed": hit.mean(-1).tolist(),
            "steps_per_seed": steps.mean(-1).tolist(), "trials_per_seed": int(pay.shape[-1])}


def _ms(v) -> tuple[float, float]:
    t = torch.as_tensor(v, dtype=torch.float64)
    return float(t.mean()), float(t.std()) if t.numel() > 1 else 0.0


def table(res: dict) -> str:
    h = res["held_out"]
    lines = [f"| method ({res['seeds']} seeds, one vectorised run each) | simulator steps per seed | payoff, held-out starts (eq 3) | "
             "reached, held-out | payoff, training starts | wall [s] |", "|---|---|---|---|---|---|"]
    for name, r in res["methods"].items():
        ps = _ms(r["held_out"]["payoff_per_seed"])
        rs = _ms(r["held_out"]["reached_per_seed"])
        pt = _ms(r["train"]["payoff_per_seed"])
        st = r.get("sim_steps_per_seed")
        steps = "-" if st is None else (f"{_ms(st)[0]:,.0f} ± {_ms(st)[1]:,.0f}" if len(set(st)) > 1 else f"{st[0]:,}")
        extra = f" ({r['note']})" if r.get("note") else ""
        wall = "-" if r.get("wall_s") is None else f"{r['wall_s']:.0f}"
        lines.append(f"| {name}{extra} | {steps} | {ps[0]:.3f} ± {ps[1]:.3f} | {rs[0]:.3f} ± {rs[1]:.3f} | "
                     f"{pt[0]:.3f} ± {pt[1]:.3f} | {wall} |")
    return (f"Held-out: {h['cells']} start cells x {h['repeats']} trials per seed (noise on), not the {res['train_cells']} "
            f"training cells; budget {res['budget']:,} simulator steps per seed; ± is the sd over the "
            f"{res['seeds']} seeds.\n\n" + "\n".join(lines) + "\n")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/p0_ablation.yaml")
    ap.add_argument("--budget", type=int, default=0, help="simulator steps per seed (0: the config's ppo.sim_steps)")
    ap.add_argument("--repeats", type=int, default=5, help="evaluation trials per held-out cell")
    ap.add_argument("--max-generations", type=int, default=600)
    ap.add_argument("--out", default=OUT)
    ap.add_argument("overrides", nargs="*", help="config key=value overrides")
    a = ap.parse_args(argv)
    from fuzzyrl.config import load_config
    from fuzzyrl.trainers import approach_ball as tr

    config = load_config(tr.Config, a.config, a.overrides)
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    G, B, T = config.ga.runs, config.ga.trials, config.fuzzy_q.steps
    budget = a.budget or config.ppo.sim_steps
    if budget <= 0:
        raise SystemExit("--budget: needs a number of simulator steps per seed (or ppo.sim_steps in the config)")
    n_cells = len(config.rings) * config.directions * len(config.headings)
    train_cells = tr.ga_cells(config, B)
    held = torch.tensor([c for c in range(n_cells) if c not in set(train_cells.tolist())])
    t_all = time.perf_counter()
    t0 = time.perf_counter()
    q = tr.structure_learning(config, _Rows())
    t_struct = time.perf_counter() - t0
    cons = q.argmax(-1)
    from fuzzyrl.algorithms.approach_ball import ab_controller, quadruples_of

    methods = {}

    def add(name, quads, **info):
        methods[name] = {"held_out": evaluate(tr, config, quads, cons, held, a.repeats),
                         "train": evaluate(tr, config, quads, cons, train_cells, a.repeats), **info}
        print(name, {k: v for k, v in methods[name].items() if k not in ("held_out", "train")}, flush=True)

    add("structured (no tuning)", quadruples_of(ab_controller(batch_shape=(G,))))
    for p in ("raw", "increments"):
        r = ga_to_budget(tr, config, q, p, budget, a.max_generations)
        add(f"GA, {p} genes", r["quads"], sim_steps_per_seed=r["sim_steps"].tolist(), wall_s=r["wall_s"],
            generations_per_seed=r["generations"].tolist(),
            note="P0: invalid FLCs given up" if p == "raw" else "cannot be invalid")
    config.ppo.sim_steps = budget
    pp = tr.ppo_tuning(config, q, budget)
    add("PPO (TorchRL, on the simulator)", torch.tensor(pp["quads"]), sim_steps_per_seed=[pp["sim_steps_per_run"]] * G,
        wall_s=pp["wall_s"], iterations=pp["iterations"], return_first=pp["return_first"], return_last=pp["return_last"],
        note=f"{pp['iterations']} iterations of {config.ppo.envs_per_seed} envs x {T} steps")
    config.gradient.iterations = budget // (B * T)
    gr = tr.gradient_tuning(config, q)
    add("back-prop (differentiable kinematic model)", torch.tensor(gr["quads"]),
        sim_steps_per_seed=[gr["model_steps_per_run"]] * G, wall_s=gr["wall_s"],
        model_payoff_first=gr["model_payoff_first"], model_payoff_last=gr["model_payoff_last"],
        note=f"{config.gradient.iterations} Adam steps x {B} starts x {T} steps of the model, not the simulator")
    res = {"budget": budget, "seeds": G, "train_cells": B, "held_out": {"cells": int(held.numel()), "repeats": a.repeats},
           "structure_learning_wall_s": t_struct, "total_wall_s": time.perf_counter() - t_all, "methods": methods,
           "config": a.config, "overrides": a.overrides, "machine": platform.processor() or platform.machine()}
    load = os.getloadavg()
    res["load_after"] = list(load)
    md = (f"# P0 ablation: GA vs PPO vs back-propagation ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())})\n\n"
          f"`OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', '-')} python benchmarks/p0_ablation.py "
          f"{' '.join(sys.argv[1:] if argv is None else argv)}`; {res['machine']}, {os.cpu_count()} cores, load average "
          f"at the end {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1 / 5 / 15 min); structure learning "
          f"{t_struct:.0f} s (shared, not in the budget), total {res['total_wall_s']:.0f} s.\n\n" + table(res))
    print(md)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    from fuzzyrl.runs import atomic_write_text

    atomic_write_text(out.with_suffix(".json"), json.dumps(res, indent=1))
    if out.suffix == ".md":
        atomic_write_text(out, md)
    return res


if __name__ == "__main__":
    main()
