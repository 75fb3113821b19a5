"""Real-valued GA operators: fuzzyrl vs EvoTorch, DEAP and PyGAD on sphere(100).

    python benchmarks/ga_operators.py [--json] [--generations 300] [--keyed-generations 20]
                                      [--rounds 3] [--skip-peers]

Workload: minimise sphere(x) = sum x^2 over 100 genes in [-5.12, 5.12], population 50, 300
generations, G independent populations (GA runs); the fitness evaluation is in every timing.
Operators, as far as each peer allows (P0's pc = pm = 0.2):

* fuzzyrl (:func:`fuzzyrl.ga.ga_generation`, one call per generation for all G populations):
  tournament of 2, BLX-0.5 crossover with pc = 0.2 per pair, Gaussian mutation sigma = 0.1 with
  pm = 0.2 per gene, 1 elite, clamped to the bounds. Rows at G = 1, 64, 1024 with uniforms from
  one ``torch.Generator`` (fast; a population's numbers depend on G), and with the batch-size
  independent :class:`fuzzyrl.rng.KeyedRNG` (a counter hash in int64 torch ops, about 10x
  slower per number; at G = 1024 timed over ``--keyed-generations`` and scaled).
  The "best" column of a scaled row is after its timed generations only.
* fuzzyrl native (:func:`fuzzyrl.ga_native.ga_offspring_native`, the fused C kernel, then the
  same torch sphere evaluation): the same operators, rows at G = 1, 64, 1024 with the KeyedRNG
  streams generated inside the kernel (bit for bit those of the KeyedRNG rows) and with the
  torch.Generator uniforms drawn in torch and fed to the kernel. The offspring go into two
  preallocated buffers used in turn (``out=``).

The sphere is one batched matrix product for every row (EvoTorch's included).
* EvoTorch (``evotorch.operators.functional``, batched over G as [G, 50, 100] -- its GA
  operators for many populations): tournament of 2 + simulated binary crossover (eta = 20,
  applied to every pair: EvoTorch's SBX has no crossover probability), the same Gaussian
  mutation written in torch, 1 elite via ``take_best``; rows at G = 1 and 64.
* DEAP: ``algorithms.eaSimple`` with ``selTournament(tournsize=2)``, ``cxBlend(alpha=0.5)``
  with cxpb = 0.2, ``mutGaussian(sigma=0.1, indpb=0.2)`` with mutpb = 1 (so pm is per gene),
  no elitism (eaSimple has none), no bounds; one population (its individuals are Python lists).
* PyGAD: tournament K = 2, ``crossover_type="sbx"`` with crossover_probability = 0.2 (no blend
  crossover in PyGAD), random mutation with probability 0.2 per gene adding U(-0.173, 0.173)
  (std 0.1; PyGAD has no Gaussian mutation), keep_elitism = 1, fitness batched over the
  population (``fitness_batch_size = 50``); one population. Its SBX runs Python loops (about
  1 s per generation here), so it is timed over ``--pygad-generations`` and scaled to 300.

All in one process with ``torch.set_num_threads(1)``; the box's load average is printed with the
results (other processes slow every row alike). The goal: fuzzyrl at G = 1024 in no more time
than EvoTorch at G = 64. For it, fuzzyrl native at G = 1024 and EvoTorch at G = 64 are timed
alternately over ``--rounds`` rounds of the full run (load changes hit both), and the goal
ratio is the median of the per-round ratios (the rows above report the first round).
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from pathlib import Path

import numpy as np
import torch

from fuzzyrl import ga
from fuzzyrl.ga_native import ga_offspring_native, native_available, native_error
from fuzzyrl.rng import KeyedRNG

sys.path.insert(0, str(Path(__file__).resolve().parent))  # machine.py, when run by `fuzzyrl bench`
from machine import cpu_name, load  # noqa: E402

N, L, LOW, HIGH = 50, 100, -5.12, 5.12
PC, PM, SIGMA = 0.2, 0.2, 0.1




def sphere_fitness(x: torch.Tensor) -> torch.Tensor:
    """[G, N, L] -> [G, N], higher is better: minus the sum of squares, as one batched matrix
    product (no [G, N, L] temporary, whose fresh pages cost more than the sum at G = 1024)."""
    G, N, L = x.shape
    return -torch.bmm(x.reshape(G * N, 1, L), x.reshape(G * N, L, 1)).reshape(G, N)


class TorchUniform:
    """``uniform(shape) -> [G, *shape]`` from one torch.Generator (not batch-size independent)."""

    def __init__(self, populations: int, seed: int):
        self.populations = populations
        self.generator = torch.Generator().manual_seed(seed)

    def uniform(self, shape=()):
        return torch.rand((self.populations, *shape), generator=self.generator)


def run_fuzzyrl(populations: int, generations: int, keyed: bool, seed: int = 0) -> tuple:
    """Seconds for ``generations`` and the mean over populations of the best sphere value."""
    rng = KeyedRNG(seed, torch.arange(populations)) if keyed else TorchUniform(populations, seed)
    cfg = ga.RealGAConfig(pc=PC, pm=PM, sigma=SIGMA, selection="tournament", tournament_size=2,
                          crossover="blx", alpha=0.5, elite=1)
    genes = ga.init_around(torch.zeros(L), HIGH, rng.uniform((N, L)))
    state = ga.RealGAState(genes, sphere_fitness(genes), 0)
    t0 = time.perf_counter()
    for _ in range(generations):
        state = ga.ga_generation(state, sphere_fitness, rng, cfg, low=LOW, high=HIGH)
    seconds = time.perf_counter() - t0
    return seconds, float(-state.fitness.amax(-1).mean())


def run_native(populations: int, generations: int, keyed: bool, seed: int = 0) -> tuple:
    """:func:`run_fuzzyrl` with the fused native kernel for the offspring (fitness in torch)."""
    rng = KeyedRNG(seed, torch.arange(populations)) if keyed else TorchUniform(populations, seed)
    cfg = ga.RealGAConfig(pc=PC, pm=PM, sigma=SIGMA, selection="tournament", tournament_size=2,
                          crossover="blx", alpha=0.5, elite=1)
    genes = ga.init_around(torch.zeros(L), HIGH, rng.uniform((N, L)))
    fitness = sphere_fitness(genes)
    buffers = (torch.empty_like(genes), torch.empty_like(genes))  # alternated: no fresh pages
    t0 = time.perf_counter()
    for t in range(generations):
        genes = ga_offspring_native(genes, fitness, rng, cfg, low=LOW, high=HIGH, strict=True,
                                    out=buffers[t % 2])
        fitness = sphere_fitness(genes)
    seconds = time.perf_counter() - t0
    return seconds, float(-fitness.amax(-1).mean())


def run_evotorch(populations: int, generations: int, seed: int = 0) -> tuple[float, float]:
    from evotorch.operators.functional import simulated_binary_cross_over, take_best

    torch.manual_seed(seed)
    pop = torch.rand(populations, N, L) * (HIGH - LOW) + LOW
    costs = -sphere_fitness(pop)
    t0 = time.perf_counter()
    for _ in range(generations):
        kids = simulated_binary_cross_over(pop, costs, eta=20.0, tournament_size=2,
                                           num_children=N, objective_sense="min")[:, : N - 1]
        hit = torch.rand_like(kids) < PM
        kids = torch.where(hit, kids + SIGMA * torch.randn_like(kids), kids).clamp(LOW, HIGH)
        best, best_cost = take_best(pop, costs, objective_sense="min")  # [G, L], [G]
        pop = torch.cat([best.unsqueeze(1), kids], dim=1)
        costs = torch.cat([best_cost.unsqueeze(1), -sphere_fitness(kids)], dim=1)
    seconds = time.perf_counter() - t0
    return seconds, float(costs.amin(-1).mean())


def run_deap(generations: int, seed: int = 0) -> tuple[float, float]:
    from deap import algorithms, base, creator, tools

    random.seed(seed)
    if not hasattr(creator, "FitnessMinGA"):
        creator.create("FitnessMinGA", base.Fitness, weights=(-1.0,))
        creator.create("IndividualGA", list, fitness=creator.FitnessMinGA)
    tb = base.Toolbox()
    tb.register("gene", random.uniform, LOW, HIGH)
    tb.register("individual", tools.initRepeat, creator.IndividualGA, tb.gene, L)
    tb.register("population", tools.initRepeat, list, tb.individual)
    tb.register("evaluate", lambda ind: (sum(v * v for v in ind),))
    tb.register("mate", tools.cxBlend, alpha=0.5)
    tb.register("mutate", tools.mutGaussian, mu=0.0, sigma=SIGMA, indpb=PM)
    tb.register("select", tools.selTournament, tournsize=2)
    pop = tb.population(n=N)
    t0 = time.perf_counter()
    pop, _ = algorithms.eaSimple(pop, tb, cxpb=PC, mutpb=1.0, ngen=generations, verbose=False)
    seconds = time.perf_counter() - t0
    return seconds, min(ind.fitness.values[0] for ind in pop)


def run_pygad(generations: int, seed: int = 0) -> tuple[float, float]:
    import pygad

    half = SIGMA * 3**0.5  # U(-half, half) has std SIGMA
    inst = pygad.GA(
        num_generations=generations, num_parents_mating=N, sol_per_pop=N, num_genes=L,
        fitness_func=lambda _ga, sols, _idx: -(np.asarray(sols) ** 2).sum(-1),
        fitness_batch_size=N, init_range_low=LOW, init_range_high=HIGH,
        gene_space={"low": LOW, "high": HIGH},
        parent_selection_type="tournament", K_tournament=2, keep_elitism=1,
        crossover_type="sbx", crossover_probability=PC,
        mutation_type="random", mutation_probability=PM,
        random_mutation_min_val=-half, random_mutation_max_val=half,
        random_seed=seed, suppress_warnings=True,
    )
    t0 = time.perf_counter()
    inst.run()
    seconds = time.perf_counter() - t0
    return seconds, float(-inst.best_solution(inst.last_generation_fitness)[1])


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--generations", type=int, default=300, help="generations (default 300)")
    ap.add_argument("--keyed-generations", type=int, default=20,
                    help="generations timed for KeyedRNG at G = 1024, scaled up (default 20)")
    ap.add_argument("--pygad-generations", type=int, default=10,
                    help="generations timed for PyGAD (about 1 s each), scaled up (default 10)")
    ap.add_argument("--rounds", type=int, default=3,
                    help="alternating rounds of native G = 1024 / EvoTorch G = 64 (default 3)")
    ap.add_argument("--skip-peers", action="store_true", help="fuzzyrl rows only")
    ap.add_argument("--goal-only", action="store_true",
                    help="only the alternating rounds of native G = 1024 and EvoTorch G = 64")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    T = args.generations
    rows = []

    def add(name, pops, seconds, best, note=""):
        rows.append({"row": name, "populations": pops, "seconds": seconds, "best": best,
                     "note": note})

    full = not args.goal_only
    run_fuzzyrl(2, 3, keyed=False)  # warm-up (first-call overheads)
    for G in (1, 64, 1024) if full else ():
        add("fuzzyrl (torch.Generator)", G, *run_fuzzyrl(G, T, keyed=False))
    for G in (1, 64) if full else ():
        add("fuzzyrl (KeyedRNG)", G, *run_fuzzyrl(G, T, keyed=True))
    Tk = min(args.keyed_generations, T)
    if full:
        s, b = run_fuzzyrl(1024, Tk, keyed=True)
        add("fuzzyrl (KeyedRNG)", 1024, s * T / Tk, b, f"timed over {Tk} generations, x{T / Tk:g}")
    native = native_available()
    goal_rounds = []
    if native:
        run_native(2, 3, keyed=True)
        run_native(2, 3, keyed=False)
    if native and full:
        for G in (1, 64):
            add("fuzzyrl native (KeyedRNG)", G, *run_native(G, T, keyed=True))
        for G in (1, 64, 1024):
            add("fuzzyrl native (torch.Generator)", G, *run_native(G, T, keyed=False))
    if not args.skip_peers:
        run_evotorch(2, 3)
        if full:
            add("EvoTorch functional", 1, *run_evotorch(1, T))
        for r in range(max(1, args.rounds)):  # alternate the two rows of the goal
            evo = run_evotorch(64, T)
            nat = run_native(1024, T, keyed=True) if native else (float("nan"), float("nan"))
            goal_rounds.append({"evotorch_64": evo[0], "native_1024": nat[0], "ratio": nat[0] / evo[0],
                                "load_average": load()})
            if r == 0:
                add("EvoTorch functional", 64, *evo)
                if native:
                    add("fuzzyrl native (KeyedRNG)", 1024, *nat)
    elif native:
        add("fuzzyrl native (KeyedRNG)", 1024, *run_native(1024, T, keyed=True))
    if full and not args.skip_peers:
        add("DEAP eaSimple", 1, *run_deap(T))
        Tp = min(args.pygad_generations, T)
        s, b = run_pygad(Tp)
        add("PyGAD", 1, s * T / Tp, b, f"timed over {Tp} generations, x{T / Tp:g}")

    def secs(name, G):
        return next((r["seconds"] for r in rows if r["row"].startswith(name)
                     and r["populations"] == G), float("nan"))

    evo64 = secs("EvoTorch", 64)
    result = {
        "machine": cpu_name(), "load_average": load(), "torch": torch.__version__,
        "threads": torch.get_num_threads(), "generations": T, "population": N, "genes": L,
        "rows": rows,
        "goal_fuzzyrl_1024_over_evotorch_64": secs("fuzzyrl (torch", 1024) / evo64,
        "native": native if native else f"unavailable: {native_error()}",
        "goal_rounds": goal_rounds,
        "goal_native_1024_over_evotorch_64": (float(np.median([r["ratio"] for r in goal_rounds]))
                                              if goal_rounds else float("nan")),
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return result
    print(f"sphere({L}), population {N}, {T} generations; {result['machine']}, "
          f"torch {result['torch']}, 1 thread; load average {result['load_average']}")
    print(f"{'row':33s} {'G':>5s} {'seconds':>9s} {'s/pop':>8s} {'/EvoTorch G=64':>15s} "
          f"{'best sphere':>12s}")
    for r in rows:
        print(f"{r['row']:33s} {r['populations']:5d} {r['seconds']:9.2f} "
              f"{r['seconds'] / r['populations']:8.4f} {r['seconds'] / evo64:15.2f} "
              f"{r['best']:12.2f}  {r['note']}")
    print(f"goal: fuzzyrl G=1024 / EvoTorch G=64 = "
          f"{result['goal_fuzzyrl_1024_over_evotorch_64']:.2f} (<= 1 meets it)")
    for i, r in enumerate(goal_rounds):
        print(f"round {i}: EvoTorch G=64 {r['evotorch_64']:.2f} s, fuzzyrl native (KeyedRNG) G=1024 "
              f"{r['native_1024']:.2f} s, ratio {r['ratio']:.2f}; load average {r['load_average']}")
    print(f"goal: fuzzyrl native G=1024 / EvoTorch G=64 = "
          f"{result['goal_native_1024_over_evotorch_64']:.2f} (median of {len(goal_rounds)} rounds; "
          f"<= 1 meets it)")
    return result


if __name__ == "__main__":
    main()
