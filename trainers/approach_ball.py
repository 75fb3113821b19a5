"""P0: the approach-ball (AB) behaviour learned on the legged soccer simulator, all runs in one batch.

``fuzzyrl train p0_approach_ball`` (or ``python -m trainers.approach_ball configs/p0_approach_ball.yaml``).

1. Structure learning: ``G = ga.runs`` learners, each with its own fuzzy-Q table ``[R, A]``, run
   ``B = start cells`` trials side by side; backup updating trains the cells of ring 0 (near the
   ball) first, then rings <= 1, then all. Each rule then takes its highest-Q command (P0 fig 5).
2. Parameter learning: per learner one GA run on the input quadruples; the whole population x its
   trial starts (``G x population x trials`` robots) is one :class:`SoccerSim` batch. With
   ``ga.parametrization: raw`` invalid FLCs are given up: never executed (their robots stand,
   their controller is not evaluated) and given the lowest fitness (P0 fig 6's flat start).
3. Evaluation on the same starts (P0 fig 7: final-pose terms before / after), and the learned AB
   in P0's attacker FSM vs the scripted AB on ``fsm_fields`` fields (the FSM is wrapped here: after
   each FSM tick the robots in state AB get the learned controller's command).
4. Ablations (``gradient.enabled``, ``ppo.enabled``): the same sets tuned by back-propagation
   through a differentiable kinematic step, or by PPO (TorchRL) on the simulator with the GA's
   simulator-step budget; ``benchmarks/p0_ablation.py`` tabulates GA vs PPO vs back-prop.

Results: ``results.json``, ``results.md``, ``metrics.csv``, ``plots/p0_fig5.png``,
``p0_fig6.png``, ``p0_fig7.png``; checkpoints after structure learning and every
``checkpoint_every`` generations (a resumed run ends as an uninterrupted one).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field

import torch
from tqdm import tqdm

from fuzzyrl.algorithms.approach_ball import (
    CANDIDATES,
    MAPPINGS,
    FuzzyQParams,
    P0GAParams,
    PayoffWeights,
    ab_controller,
    backup_stage,
    command_from_output,
    gene_bounds,
    gene_scale,
    genes_from_quadruples,
    grid_infer,
    quadruples_from_genes,
    quadruples_of,
    set_quadruples,
    start_cells,
    vote_command,
)
from fuzzyrl.algorithms.approach_ball.gradient import GradientParams, rollout, start_poses
from fuzzyrl.algorithms.approach_ball.ppo import PPOParams
from fuzzyrl.algorithms.approach_ball.trials import Trials
from fuzzyrl.config import ConfigError, check_choice, check_list, check_memory, check_range
from fuzzyrl.ga import (
    RealGAState,
    ga_offspring,
    init_around,
    mask_invalid_fitness,
    valid_quadruples,
)
from fuzzyrl.loggers import LOGGERS, check_logger
from fuzzyrl.rng import KeyedRNG
from fuzzyrl.runs import RunDir, atomic_write_text, load_checkpoint, save_checkpoint

PAPER = {
    "fig5": "after structure learning the robot reaches the ball, not always facing the goal",
    "fig6": "max and mean fitness over 300 generations; flat until ~50 (invalid FLCs given up); mean converges to max",
    "fig7": "after GA tuning, better final positions from the same starts",
    "fsm": "LB -> AB -> LG -> AG -> KB scores from 'attacker near own goal, ball at the other side'",
}


EXTEND_KEYS = ("ga.generations",)
"""budget keys ``fuzzyrl train --resume RUN --extend`` may raise"""
ROBOT_BYTES = 16 << 10
"""memory estimate per simulated robot [bytes] (soccer state, controller, records; measured 12 kB)"""


@dataclass
class Config:
    """P0's AB learning: structure (fuzzy Q + backup updating), then parameters (real GA)."""

    payoff: PayoffWeights = field(default_factory=PayoffWeights)
    """eq 3 weights and final-pose shapes (choice)"""
    fuzzy_q: FuzzyQParams = field(default_factory=FuzzyQParams)
    """structure learning"""
    ga: P0GAParams = field(default_factory=P0GAParams)
    """parameter learning (ga.runs = G learners, one GA run each)"""
    gradient: GradientParams = field(default_factory=GradientParams)
    """the ablation: input sets tuned by back-propagation through a differentiable kinematic step"""
    ppo: PPOParams = field(default_factory=PPOParams)
    """the ablation: input sets tuned by PPO (TorchRL) on the simulator, the GA's starts and step budget"""
    compare_increments: bool = True
    """also run the GA with the increments parametrisation (same seeds, same structured FLCs)"""
    mapping: str = "nearest"
    """crisp output -> command: 'nearest' singleton on the axis, or 'vote' (choice)"""
    ball: list[float] = field(default_factory=lambda: [0.2, 0.0])
    """ball position of every trial [m] (target goal at +x)"""
    rings: list[float] = field(default_factory=lambda: [0.3, 0.55, 0.85])
    """start-cell distances from the ball [m], near first (backup updating order)"""
    directions: int = 8
    """start-cell directions around the ball per ring"""
    headings: list[float] = field(default_factory=lambda: [-0.35, 0.0, 0.35])
    """start headings relative to facing the ball [rad]"""
    start_jitter: float = 0.02
    """uniform +- jitter of each start position [m] (keyed per trial)"""
    figure_cells: list[int] = field(default_factory=lambda: [1, 10, 28, 37, 52, 67])
    """start cells drawn in figs 5 and 7"""
    fsm_fields: int = 1000
    """fields of the attacker-FSM comparison (learned vs scripted AB, same starts)"""
    fsm_steps: int = 1500
    """primitive steps of each FSM episode at most"""
    seed: int = 0
    """seed of everything (noise, exploration, GA)"""
    noise: bool = True
    """simulator noise (P0: Gaussian noise on motion and state variables)"""
    checkpoint_every: int = 10
    """generations between GA checkpoints"""
    logger: str = "none"
    """TorchRL logger that mirrors metrics.csv (fuzzyrl.loggers): 'none', 'csv' (logs/approach_ball/scalars/,
    exact on resume: fuzzy_q/payoff per episode, ga_main/max_fitness per generation, ...), 'tensorboard',
    'wandb' or 'mlflow'"""
    plots: bool = True
    """write the PNG figures"""
    threads: int = 1
    """torch threads"""
    device: str = "cpu"
    """torch device of the learners and the simulator ('cpu', 'cuda', 'cuda:1')"""

    def __post_init__(self):
        check_choice("mapping", self.mapping, MAPPINGS)
        if len(self.ball) != 2:
            raise ConfigError(f"ball: needs (x, y), got {self.ball}")
        if not self.rings or sorted(self.rings) != list(self.rings) or self.rings[0] <= 0:
            raise ConfigError(f"rings: needs increasing distances > 0, got {self.rings}")
        if len(self.fuzzy_q.stage_episodes) != len(self.rings):
            raise ConfigError(f"fuzzy_q.stage_episodes: needs one count per ring ({len(self.rings)}), "
                              f"got {len(self.fuzzy_q.stage_episodes)}")
        check_list("ball", self.ball, -100.0, 100.0, length=2)
        check_list("rings", self.rings, 0.0, 100.0, low_open=True)
        check_list("headings", self.headings, -6.3, 6.3, min_length=1)
        check_range("threads", self.threads, 1, 1024)
        check_range("directions", self.directions, 1, 360)
        check_range("start_jitter", self.start_jitter, 0.0, 0.5)
        check_range("fsm_fields", self.fsm_fields, 0, 10**7)
        check_range("fsm_steps", self.fsm_steps, 1, 10**7)
        check_range("checkpoint_every", self.checkpoint_every, 1)
        check_choice("logger", self.logger, LOGGERS)
        check_range("seed", self.seed, 0, 2**31 - 1)
        n = len(self.rings) * self.directions * len(self.headings)
        for k, c in enumerate(self.figure_cells):
            check_range(f"figure_cells[{k}]", c, 0, n - 1)


def _stats(x: torch.Tensor) -> dict:
    x = x.double().flatten()
    return {"mean": float(x.mean()), "sd": float(x.std()) if x.numel() > 1 else 0.0, "n": int(x.numel())}


# ----------------------------------------------------------------------- structure learning
def structure_learning(config: Config, metrics) -> torch.Tensor:
    """Fuzzy Q with backup updating for ``G`` learners; returns ``q [G, R, A]``."""
    G, fq = config.ga.runs, config.fuzzy_q
    n_cells = len(config.rings) * config.directions * len(config.headings)
    world = Trials(config, G, n_cells)
    flc = ab_controller(batch_shape=(G,))
    R = flc.num_rules
    q = torch.full((G, R, len(CANDIDATES)), float(fq.q_init))
    rng = KeyedRNG(config.seed * 31 + 1, torch.arange(G))
    episode = 0
    for stage, n in enumerate(fq.stage_episodes):
        cell = backup_stage(world.ring, stage, n_cells).expand(G, n_cells)
        for k in tqdm(range(n), desc=f"P0 fuzzy Q, ring <= {stage}", unit="ep", mininterval=2.0):
            world.place(cell, episode, rng_key=episode)
            out = world.run(flc, fq.steps, torch.ones(G, n_cells, dtype=torch.bool), q=q, fq=fq,
                            eps=fq.eps_at(k, n), rng=rng)
            q = out["q"]
            metrics.write(dict(phase="fuzzy_q", stage=stage, episode=episode, generation=-1,
                               payoff=float(out["payoff"].mean()), reached=float(out["reached"].double().mean()),
                               max_fitness=math.nan, mean_fitness=math.nan, valid=math.nan))
            episode += 1
    return q


def evaluate_controllers(config: Config, flc, consequents, cells: torch.Tensor, key: int, record=False) -> dict:
    """Greedy trials of ``P`` controllers from the start cells ``cells [C]`` (same starts for all)."""
    P = flc.batch_shape[0]
    world = Trials(config, P, cells.numel())
    world.place(cells.expand(P, -1), episode=10**6 + key, rng_key=10**6 + key)
    out = world.run(flc, config.fuzzy_q.steps, torch.ones(P, cells.numel(), dtype=torch.bool),
                    consequents=consequents, record=record)
    out["ring"] = world.ring[cells]
    return out


# ----------------------------------------------------------------------- parameter learning
def ga_cells(config: Config, B: int) -> torch.Tensor:
    """The ``B`` evaluation cells of every individual: trial b in ring b % rings, directions
    spread evenly over the trials of a ring, heading (b + b // rings) % headings, ``[B]`` long."""
    nr, nd, nh = len(config.rings), config.directions, len(config.headings)
    b = torch.arange(B)
    per_ring = max(1, B // nr)
    return (b % nr) * nd * nh + (((b // nr) * nd) // per_ring % nd) * nh + (b + b // nr) % nh


def ga_fitness_fn(config: Config, world: Trials, flc, consequents, scale, parametrization, structured_q, counter):
    """``evaluate(genes [G, N, L]) -> fitness [G, N]``: invalid FLCs are not executed (-inf)."""
    G, N = config.ga.runs, config.ga.population
    B = config.ga.trials
    cell = ga_cells(config, B).expand(G * N, B)

    def evaluate(genes: torch.Tensor, generation: int) -> tuple[torch.Tensor, dict]:
        quads = quadruples_from_genes(genes, scale, parametrization)  # [G, N, Q, 4]
        valid = valid_quadruples(quads)  # [G, N]
        safe = torch.where(valid[..., None, None], quads, structured_q.view(G, 1, *structured_q.shape[1:]))
        set_quadruples(flc, safe.reshape(G * N, *quads.shape[2:]))
        world.place(cell, episode=generation, rng_key=generation)
        active = valid.reshape(G * N, 1).expand(G * N, B)
        out = world.run(flc, config.fuzzy_q.steps, active, consequents=consequents)
        counter["sim_steps"] += int(out["steps"].sum())
        fit = out["payoff"].mean(-1).view(G, N)
        return mask_invalid_fitness(fit, valid), dict(valid=valid, reached=out["reached"].view(G, N, B),
                                                      steps=out["steps"].view(G, N, B))

    return evaluate


def parameter_learning(config: Config, run: RunDir, q: torch.Tensor, parametrization: str, metrics, tag: str) -> dict:
    """One GA run per learner on the structured FLC's input sets; returns the best genes and curves."""
    ga = config.ga
    G, N, B = ga.runs, ga.population, ga.trials
    consequents = q.argmax(-1)  # [G, R]
    world = Trials(config, G * N, B)
    flc = ab_controller(consequents=consequents.repeat_interleave(N, 0), batch_shape=(G * N,))
    structured = quadruples_of(ab_controller(batch_shape=(G,)))  # [G, Q, 4]
    scale = gene_scale(flc)
    center = genes_from_quadruples(structured, scale, parametrization)  # [G, L]
    low, high = gene_bounds(structured.shape[1], parametrization)
    rng = KeyedRNG(config.seed * 131 + (7 if parametrization == "raw" else 11), torch.arange(G))
    counter = {"sim_steps": 0}
    evaluate = ga_fitness_fn(config, world, flc, consequents.repeat_interleave(N, 0), scale, parametrization, structured, counter)
    ck = run.checkpoint_path(f"ga_{tag}")
    hist_max, hist_mean, hist_valid = [], [], []
    t0 = time.time()
    if ck.is_file():
        s = load_checkpoint(ck)
        state = RealGAState(s["genes"], s["fitness"], int(s["generation"]))
        rng = KeyedRNG.from_state_dict(s["rng"])
        hist_max, hist_mean, hist_valid = list(s["hist_max"]), list(s["hist_mean"]), list(s["hist_valid"])
        counter["sim_steps"] = int(s["sim_steps"])
        t0 -= float(s["wall"])
    else:
        genes = init_around(center, ga.init_spread, rng.uniform((N, center.shape[-1])), low=low, high=high)
        if ga.include_structured:
            genes[:, 0] = center
        fit, info = evaluate(genes, 0)
        state = RealGAState(genes, fit, 0)
        _log(metrics, tag, state, info["valid"], ga, hist_max, hist_mean, hist_valid)
    bar = tqdm(total=ga.generations, initial=state.generation, desc=f"P0 GA ({tag})", unit="gen", mininterval=2.0)
    while state.generation < ga.generations:
        genes = ga_offspring(state.genes, state.fitness, rng, ga.ga, low=low, high=high)
        fit, info = evaluate(genes, state.generation + 1)
        state = RealGAState(genes, fit, state.generation + 1)
        _log(metrics, tag, state, info["valid"], ga, hist_max, hist_mean, hist_valid)
        bar.update(1)
        if state.generation % config.checkpoint_every == 0 or state.generation == ga.generations:
            save_checkpoint(ck, dict(genes=state.genes, fitness=state.fitness, generation=state.generation,
                                     rng=rng.state_dict(), hist_max=torch.stack(hist_max), hist_mean=torch.stack(hist_mean),
                                     hist_valid=torch.stack(hist_valid), sim_steps=counter["sim_steps"],
                                     wall=time.time() - t0))
    bar.close()
    best = state.fitness.argmax(-1)  # [G]
    best_genes = state.genes[torch.arange(G), best]
    return dict(best_quads=quadruples_from_genes(best_genes, scale, parametrization), consequents=consequents,
                hist_max=torch.stack(hist_max), hist_mean=torch.stack(hist_mean), hist_valid=torch.stack(hist_valid),
                sim_steps=counter["sim_steps"], wall=time.time() - t0)


def _log(metrics, tag, state, valid, ga, hist_max, hist_mean, hist_valid):
    fit = torch.where(valid, state.fitness, torch.full_like(state.fitness, ga.fitness_floor))
    hist_max.append(fit.max(-1).values)
    hist_mean.append(fit.mean(-1))
    hist_valid.append(valid.double().mean(-1))
    metrics.write(dict(phase=f"ga_{tag}", stage=-1, episode=-1, generation=state.generation, payoff=math.nan,
                       reached=math.nan, max_fitness=float(hist_max[-1].mean()), mean_fitness=float(hist_mean[-1].mean()),
                       valid=float(hist_valid[-1].mean())))


# ------------------------------------------------------------------------- gradient ablation
def gradient_tuning(config: Config, q: torch.Tensor) -> dict:
    """The ablation: each learner's structured FLC tuned by Adam through the differentiable
    kinematic model (:mod:`fuzzyrl.algorithms.approach_ball.gradient`) on the GA's starts,
    then evaluated on the simulator like the GA's best."""
    from fuzzyrl.envs.legged import p0_config
    from fuzzyrl.envs.legged.ids import COMMANDS

    G, B, T, gp = config.ga.runs, config.ga.trials, config.fuzzy_q.steps, config.gradient
    cons = q.argmax(-1)
    flc = ab_controller(consequents=cons, batch_shape=(G,), learn_mf=True)
    step_table = p0_config().robot.step_table
    table = torch.tensor([step_table[COMMANDS.index(c)] for c in CANDIDATES])
    cells, _ = start_cells(tuple(config.rings), config.directions, tuple(config.headings))
    ball = torch.tensor(config.ball)
    goal = torch.tensor([p0_config().field.length / 2, 0.0])
    pose = start_poses(cells, ga_cells(config, B).expand(G, B), ball)
    opt = torch.optim.Adam([flc.input_sets.raw], lr=gp.lr)
    curve = []
    t0 = time.time()
    for _ in tqdm(range(gp.iterations), desc="P0 back-prop", unit="it", mininterval=2.0):
        payoff, _ = rollout(flc, pose, ball, goal, table, T, config.payoff, gp.tau)
        loss = -payoff.mean(-1).sum()  # each run's mean payoff, runs independent
        opt.zero_grad()
        loss.backward()
        opt.step()
        curve.append(payoff.detach().mean(-1))
    wall = time.time() - t0
    tuned = ab_controller(consequents=cons, batch_shape=(G,))
    set_quadruples(tuned, quadruples_of(flc).detach())
    n_cells = len(config.rings) * config.directions * len(config.headings)
    ev = evaluate_controllers(config, tuned, cons, torch.arange(n_cells), key=1)
    return {"eval": _eval_summary(ev, config), "model_steps_per_run": gp.iterations * B * T, "wall_s": wall,
            "model_payoff_first": _stats(curve[0]) if curve else None,
            "model_payoff_last": _stats(curve[-1]) if curve else None, "quads": quadruples_of(flc).detach().tolist()}


def ppo_tuning(config: Config, q: torch.Tensor, sim_steps: int) -> dict:
    """The ablation by policy gradient: each learner's structured FLC (``learn_mf``) is the mean of
    a Normal over the crisp output, tuned by TorchRL's PPO on the simulator
    (:mod:`fuzzyrl.algorithms.approach_ball.ppo`) from the GA's starts, with ``ppo.sim_steps``
    (0: ``sim_steps``, the GA's) simulator steps per run, all runs side by side; then evaluated
    on the simulator like the GA's best."""
    from fuzzyrl.algorithms.approach_ball.ppo import ApproachBallEnv, train_ppo
    from fuzzyrl.envs.legged import SoccerSim, p0_config
    from fuzzyrl.envs.legged.ids import COMMANDS

    G, pp = config.ga.runs, config.ppo
    cfg = p0_config(noise=config.noise, seed=config.seed, max_steps=2**30)
    sim = SoccerSim(cfg, num_fields=pp.envs_per_seed * G, device=config.device)
    cells, _ = start_cells(tuple(config.rings), config.directions, tuple(config.headings))
    cand = torch.tensor([COMMANDS.index(c) for c in CANDIDATES])
    env = ApproachBallEnv(sim, cand, cells[ga_cells(config, config.ga.trials)], torch.tensor(config.ball),
                          torch.tensor([cfg.field.length / 2, 0.0]), num_seeds=G, steps=config.fuzzy_q.steps,
                          payoff=config.payoff, jitter=config.start_jitter, seed=config.seed)
    cons = q.argmax(-1)
    out = train_ppo(env, cons, pp, pp.sim_steps or sim_steps, seed=config.seed)
    tuned = ab_controller(consequents=cons, batch_shape=(G,))
    set_quadruples(tuned, out["quads"])
    n_cells = len(config.rings) * config.directions * len(config.headings)
    ev = evaluate_controllers(config, tuned, cons, torch.arange(n_cells), key=1)
    return {"eval": _eval_summary(ev, config), "sim_steps_per_run": out["sim_steps"], "iterations": out["iterations"],
            "wall_s": out["wall_s"], "return_first": _stats(out["curve"][0]), "return_last": _stats(out["curve"][-1]),
            "quads": out["quads"].tolist()}


# ------------------------------------------------------------------------------ FSM
def fsm_compare(config: Config, flc, consequents) -> dict:
    """P0's attacker FSM from the 'p0' start on ``fsm_fields`` fields: scripted AB vs learned AB
    (after each FSM tick, robots in state AB take the learned controller's command)."""
    from fuzzyrl.envs.legged import SoccerSim, p0_config
    from fuzzyrl.envs.legged.behaviours import AttackerFSM
    from fuzzyrl.envs.legged.ids import COMMANDS, FSM_STATES

    F = config.fsm_fields
    res = {}
    for name in ("scripted", "learned"):
        sim = SoccerSim(p0_config(noise=config.noise, seed=config.seed + 17), num_fields=F, device=config.device)
        sim.reset(start="p0")
        fsm = AttackerFSM(sim)
        ab = FSM_STATES.index("AB")
        cand = torch.tensor([COMMANDS.index(c) for c in CANDIDATES], device=sim.device)
        for k in range(config.fsm_steps):
            fsm.act()
            if name == "learned":
                lm = sim.local_map
                x = torch.stack([lm[:, 0, 0], lm[:, 0, 1], lm[:, 1, 0]], -1)
                output, firing = grid_infer(flc, x)
                if config.mapping == "vote":
                    idx = vote_command(firing, consequents.expand(F, -1))
                else:
                    idx = command_from_output(output)
                in_ab = fsm.state == ab
                sim.state.cmd.copy_(torch.where(in_ab, cand[idx].to(sim.state.cmd.dtype), sim.state.cmd))
            sim.step()
            if (k + 1) % 50 == 0 and bool((sim.state.goal != 0).all()):
                break
        goal = sim.goal_for_robot()
        steps = sim.goal_steps()
        scored = goal > 0
        res[name] = {"scoring_rate": float(scored.double().mean()), "own_goals": float((goal < 0).double().mean()),
                     "steps_to_score": _stats(steps[scored]) if bool(scored.any()) else None, "fields": F}
    return res


# ------------------------------------------------------------------------------ train
def validate(config: Config) -> None:
    """The robots of the GA (``ga.runs x ga.population x ga.trials``), of the evaluations and of
    the FSM comparison fit :data:`fuzzyrl.config.MEMORY_BUDGET_BYTES`, and the logger's package is installed."""
    check_logger("logger", config.logger)
    ga = config.ga
    cells = len(config.rings) * config.directions * len(config.headings)
    check_memory("ga.population", ga.population, ga.runs * ga.trials * ROBOT_BYTES, what="individuals")
    check_memory("ga.runs", ga.runs, max(ga.population * ga.trials, cells) * ROBOT_BYTES, what="runs")
    check_memory("fsm_fields", config.fsm_fields, 2 * ROBOT_BYTES, what="fields")
    check_memory("ga.generations", ga.generations, ga.runs * 3 * 8 * 2, fixed_bytes=ga.runs * ga.population
                 * ga.trials * ROBOT_BYTES, what="generations")


def _metrics_step(row) -> str:
    """The step of a metrics row for the TorchRL logger: the episode of a structure-learning row,
    the generation of a GA row."""
    return row["episode"] if row["phase"] == "fuzzy_q" else row["generation"]


def _resume_metrics(run: RunDir, m) -> None:
    """``metrics.csv`` (``m``, and its logger) cut to what the checkpoints hold: structure-learning
    rows if its checkpoint is there, then each GA's rows up to its checkpoint's generation (nothing
    at all without a structure checkpoint), so a resumed run writes no row twice."""
    if not run.checkpoint_path("structure").is_file():
        m.reset()
        return
    last = {}
    for tag in ("main", "other"):
        ck = run.checkpoint_path(f"ga_{tag}")
        last[f"ga_{tag}"] = int(load_checkpoint(ck)["generation"]) if ck.is_file() else -1
    m.truncate(lambda row: row["phase"] == "fuzzy_q" or int(row["generation"]) <= last.get(row["phase"], -1))


def train(config: Config, run: RunDir) -> dict:
    torch.manual_seed(config.seed)
    # the TorchRL logger's scalars are <phase>/<column> (the index columns are its steps)
    metrics = run.metrics(logger=config.logger, exp_name="approach_ball", step=_metrics_step, group="phase",
                          skip=("stage", "episode", "generation"))
    _resume_metrics(run, metrics)
    t0 = time.time()
    G = config.ga.runs
    # ALGO LOGIC: structure learning (fuzzy Q, backup updating)
    ck = run.checkpoint_path("structure")
    if ck.is_file():
        q = load_checkpoint(ck)["q"]
    else:
        q = structure_learning(config, metrics)
        save_checkpoint(ck, {"q": q})
    t_struct = time.time() - t0
    consequents = q.argmax(-1)
    n_cells = len(config.rings) * config.directions * len(config.headings)
    all_cells = torch.arange(n_cells)
    fig_cells = torch.tensor(config.figure_cells)
    structured = ab_controller(consequents=consequents, batch_shape=(G,))
    ev_struct = evaluate_controllers(config, structured, consequents, all_cells, key=1)
    fig5 = evaluate_controllers(config, structured, consequents, fig_cells, key=2, record=True)
    # ALGO LOGIC: parameter learning (real GA), raw (P0) and increments
    ga_runs = {config.ga.parametrization: parameter_learning(config, run, q, config.ga.parametrization, metrics, "main")}
    other = "increments" if config.ga.parametrization == "raw" else "raw"
    if config.compare_increments:
        ga_runs[other] = parameter_learning(config, run, q, other, metrics, "other")
    metrics.close()
    main = ga_runs[config.ga.parametrization]
    tuned = ab_controller(consequents=consequents, batch_shape=(G,))
    set_quadruples(tuned, main["best_quads"])
    ev_tuned = evaluate_controllers(config, tuned, consequents, all_cells, key=1)
    fig7 = evaluate_controllers(config, tuned, consequents, fig_cells, key=2, record=True)
    # FSM: the learned AB (run 0's tuned controller) vs the scripted AB
    fsm = {}
    if config.fsm_fields > 0:
        one = ab_controller(consequents=consequents[0])
        set_quadruples(one, main["best_quads"][0])
        fsm = fsm_compare(config, one, consequents[0])
    grad = gradient_tuning(config, q) if config.gradient.enabled else None
    ppo = ppo_tuning(config, q, main["sim_steps"] // G) if config.ppo.enabled else None
    summary = {
        "paper": PAPER,
        "runs": G,
        "population": config.ga.population,
        "generations": config.ga.generations,
        "trials": config.ga.trials,
        "structure": _eval_summary(ev_struct, config),
        "tuned": _eval_summary(ev_tuned, config),
        "ga": {k: _ga_summary(v) for k, v in ga_runs.items()},
        "fsm": fsm,
        "gradient": grad,
        "ppo": ppo,
        "wall_s": {"structure": t_struct, "total": time.time() - t0},
        "config": asdict(config),
    }
    atomic_write_text(run.path / "results.json", json.dumps(summary, indent=1, default=float))
    atomic_write_text(run.path / "results.md", results_table(config, summary))
    if config.plots:
        plot_all(run, config, fig5, fig7, ga_runs)
    return summary


def _eval_summary(ev: dict, config: Config) -> dict:
    ring = ev["ring"]
    out = {"payoff": _stats(ev["payoff"].mean(-1)), "reached": float(ev["reached"].double().mean()),
           "steps": _stats(ev["steps"].double()),
           "final_terms": {n: _stats(ev["terms"][..., k]) for k, n in enumerate(("ball_close", "ball_centred", "facing_goal"))}}
    for k in range(len(config.rings)):
        out[f"reached_ring{k}"] = float(ev["reached"][:, ring == k].double().mean())
    return out


def _ga_summary(r: dict) -> dict:
    hm, ha, hv = r["hist_max"], r["hist_mean"], r["hist_valid"]
    first = [int(torch.nonzero(hm[:, g] > hm[0, g] + 1e-9)[0]) if bool((hm[:, g] > hm[0, g] + 1e-9).any()) else -1
             for g in range(hm.shape[1])]
    return {"final_max": _stats(hm[-1]), "final_mean": _stats(ha[-1]), "initial_max": _stats(hm[0]),
            "initial_mean": _stats(ha[0]), "valid_first_gen": float(hv[0].mean()),
            "valid_final": float(hv[-1].mean()), "generation_max_first_rises": first,
            "sim_steps": r["sim_steps"], "wall_s": r["wall"]}


def _f(s: dict, nd: int = 3) -> str:
    return f"{s['mean']:.{nd}f} ± {s['sd']:.{nd}f} (n={s['n']})"


def results_table(config: Config, s: dict) -> str:
    st, tu = s["structure"], s["tuned"]
    lines = [f"# P0 approach ball: {s['runs']} runs, GA {s['population']} x {s['generations']} generations, "
             f"{s['trials']} trials per individual", "",
             "| quantity | after structure learning | after GA tuning | P0 |", "|---|---|---|---|",
             f"| payoff (eq 3) per trial | {_f(st['payoff'])} | {_f(tu['payoff'])} | (fig 5 / 7) |",
             f"| ball reached, all {len(config.rings) * config.directions * len(config.headings)} cells | "
             f"{st['reached']:.3f} | {tu['reached']:.3f} | reaches the ball |"]
    for k in range(len(config.rings)):
        lines.append(f"| reached, ring {k} ({config.rings[k]} m) | {st[f'reached_ring{k}']:.3f} | {tu[f'reached_ring{k}']:.3f} | |")
    for n in ("ball_close", "ball_centred", "facing_goal"):
        lines.append(f"| final pose: {n} | {_f(st['final_terms'][n])} | {_f(tu['final_terms'][n])} | better after GA |")
    lines.append(f"| steps per trial | {_f(st['steps'], 1)} | {_f(tu['steps'], 1)} | |")
    lines += ["", "| GA | initial max | final max | final mean | valid in gen 0 | max first rises (gen, per run) | sim steps | wall [s] |",
              "|---|---|---|---|---|---|---|---|"]
    for k, g in s["ga"].items():
        lines.append(f"| {k} | {_f(g['initial_max'])} | {_f(g['final_max'])} | {_f(g['final_mean'])} | "
                     f"{g['valid_first_gen']:.3f} | {g['generation_max_first_rises']} | {g['sim_steps']} | {g['wall_s']:.0f} |")
    if s.get("gradient") or s.get("ppo"):
        gr, pp, ga0 = s.get("gradient"), s.get("ppo"), s["ga"][next(iter(s["ga"]))]
        lines += ["", "| tuning (same structured FLCs, same starts) | payoff on the simulator, all cells | reached | steps | wall [s] |",
                  "|---|---|---|---|---|",
                  f"| none (structure learning only) | {_f(st['payoff'])} | {st['reached']:.3f} | - | - |",
                  f"| GA ({next(iter(s['ga']))}) | {_f(tu['payoff'])} | {tu['reached']:.3f} | {ga0['sim_steps'] // s['runs']} simulator steps per run | {ga0['wall_s']:.0f} |"]
        if gr:
            lines.append(f"| back-prop (differentiable kinematics) | {_f(gr['eval']['payoff'])} | {gr['eval']['reached']:.3f} | "
                         f"{gr['model_steps_per_run']} model steps per run | {gr['wall_s']:.0f} |")
        if pp:
            lines.append(f"| PPO (TorchRL, on the simulator) | {_f(pp['eval']['payoff'])} | {pp['eval']['reached']:.3f} | "
                         f"{pp['sim_steps_per_run']} simulator steps per run | {pp['wall_s']:.0f} |")
    if s["fsm"]:
        lines += ["", "| attacker FSM (p0 start) | scoring rate | steps to score | fields |", "|---|---|---|---|"]
        for k, v in s["fsm"].items():
            steps = _f(v["steps_to_score"], 0) if v["steps_to_score"] else "-"
            lines.append(f"| {k} AB | {v['scoring_rate']:.3f} | {steps} | {v['fields']} |")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------ plots
def plot_all(run: RunDir, config: Config, fig5, fig7, ga_runs) -> None:
    from fuzzyrl.plots import _pyplot, save_figure

    plt = _pyplot()
    L, W = 3.0, 2.0
    for name, ev, title in (("p0_fig5.png", fig5, "after structure learning (P0 fig 5)"),
                            ("p0_fig7.png", fig7, "after GA tuning (P0 fig 7)")):
        fig, ax = plt.subplots(figsize=(7, 4.8))
        tr = ev["traj"].view(ev["traj"].shape[0], -1, len(config.figure_cells), 3)[:, 0]  # run 0
        for b in range(tr.shape[1]):
            ax.plot(tr[:, b, 0], tr[:, b, 1], lw=1.2)
            ax.plot(tr[0, b, 0], tr[0, b, 1], "k^", ms=4)
            h = tr[-1, b]
            ax.arrow(float(h[0]), float(h[1]), 0.08 * math.cos(h[2]), 0.08 * math.sin(h[2]), head_width=0.03, color="k")
        ax.add_patch(plt.Circle(tuple(config.ball), 0.04, color="tab:orange"))
        ax.plot([L / 2, L / 2], [-0.3, 0.3], color="gold", lw=4, label="target goal")
        ax.set_xlim(-L / 2, L / 2)
        ax.set_ylim(-W / 2, W / 2)
        ax.set_aspect("equal")
        ax.set_title(f"AB trajectories, run 0, {title}")
        ax.legend(loc="lower left", fontsize=7)
        save_figure(fig, run.plot_path(name))
    fig, axes = plt.subplots(1, len(ga_runs), figsize=(6 * len(ga_runs), 4), squeeze=False)
    for ax, (k, r) in zip(axes[0], ga_runs.items()):
        x = torch.arange(r["hist_max"].shape[0])
        for h, c, lab in ((r["hist_max"], "tab:red", "max"), (r["hist_mean"], "tab:blue", "mean")):
            m, sd = h.mean(1), h.std(1) if h.shape[1] > 1 else torch.zeros(h.shape[0])
            ax.plot(x, m, color=c, label=f"{lab} fitness (mean over {h.shape[1]} runs)")
            ax.fill_between(x, m - sd, m + sd, color=c, alpha=0.2)
        ax.set_xlabel("generation")
        ax.set_ylabel("fitness (eq 3, mean over trials)")
        ax.set_title(f"GA, {k} genes (P0 fig 6)" + (": invalid FLCs given up" if k == "raw" else ""))
        ax.legend(fontsize=7)
    save_figure(fig, run.plot_path("p0_fig6.png"))


if __name__ == "__main__":
    import sys

    from fuzzyrl.cli import main

    sys.exit(main(["train", *sys.argv[1:]]))
