"""P4: an ensemble of Fuzzy ART learners learns right-wall following from scratch.

``runs`` independent ensembles (seeds), each driving its own Pioneer 3-DX in the room, learn in
one vectorised run: ``fuzzyrl train p4_eq18``. The learner is :class:`fuzzyrl.algorithms.tbf_ensemble.ensemble.TbfEnsemble`
(ART states, Tbf tables, U gate, voting, mutation, growing subset); this file wires it to the
simulator, backs the robot up after each mistake, times learning, logs, checkpoints, plots and
evaluates the frozen ensembles (``fuzzyrl eval RUN --map p4_room_unseen``).

Per step and run: scale the laser (177 beams) and the 16 sonars by eq 18 or 19, vote an angular
velocity, drive at a constant 15.24 cm/s for T = 0.3 s; the reward is -1 when the nearest wall on
the right or ahead is outside the distance band (or on a contact), else 0. After a mistake the
robot backs up along its path (:class:`Driver`) to where the reward was not negative, then goes
on. A run has learned after ``learned_minutes`` of driving without a mistake; its learning time
is the simulated time up to the start of that stretch (backing up included).

Choices where P4 is silent are marked (choice) in :class:`Config` and explained in
:mod:`fuzzyrl.algorithms.tbf_ensemble.ensemble`.

Why the simulator is stepped directly (the loop in :func:`train`), not through a TorchRL
``Collector`` on :class:`~fuzzyrl.envs.WheeledEnv` (the TorchRL env around the same
:class:`WheeledSim`, with the same :class:`WallFollowTask` for its reward):

* the ensemble is not a policy: ``TbfEnsemble.observe`` *learns* while it classifies (Fuzzy ART
  categories are created or their weights updated at every step), and ``TbfEnsemble.record``
  learns from the step's reward right after it (Tbf tables, U gate, mutation, the growing voting
  subset), so acting and learning are one step of the learner, not a policy followed by a loss;
* only some robots move each step: a run that is backing up waits (its time is counted) and one
  that has learned stops, so the step is ``sim.step(wheels, mask=deciding)``; TorchRL's
  ``env.step`` steps every robot of the batch;
* a mistake is not the end of an episode: the reward is -1 and :class:`Driver` puts the robot back
  along its own recorded path (``sim.set_pose``), where ``WheeledEnv`` would reset it to a start
  pose; the learner's episodes (a mistake or ``ensemble.episode_steps`` records) are its own;
* learning happens inside every step, so there is no batch of frames for a loss: the TensorDicts
  a Collector gathers would be built and thrown away.

:func:`evaluate` runs the same loop with the ensembles frozen (backing up after a mistake as in
training). TorchRL pieces used: the ``logger`` key mirrors ``metrics.csv`` to a TorchRL logger
(:mod:`fuzzyrl.loggers`). The ensemble is not wrapped as a TorchRL actor (:mod:`fuzzyrl.actors`
says why).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field, replace

import torch
from tqdm import tqdm

from fuzzyrl.algorithms.tbf_ensemble.ensemble import (
    SCALINGS,
    TbfEnsemble,
    TbfEnsembleParams,
    scale_inputs,
)
from fuzzyrl.config import ConfigError, check_choice, check_list, check_memory, check_range
from fuzzyrl.loggers import LOGGERS, check_logger
from fuzzyrl.runs import RunDir, atomic_write_text, load_checkpoint, save_checkpoint

from .checks import check_wheeled_map, check_wheeled_maps

PATH_KEYS = ("map", "eval_maps")
"""keys holding map names or files (a relative file is found beside the preset)"""
EXTEND_KEYS = ("max_minutes",)
"""budget keys ``fuzzyrl train --resume RUN --extend`` may raise"""
LASER_INPUTS = 193
"""input width of the Pioneer preset's laser (for the memory estimate)"""

PATH_STEPS = 256  # forward poses the driver keeps for backing up
PAPER = {"eq18": (14.55, 8.8), "eq19": (6.61, 4.45)}  # P4: learning time, minutes (mean, sd), n = 30


@dataclass
class Config:
    """P4 experiments 1-4; the learner's parameters are ``ensemble``."""

    map: str = "p4_room"
    """built-in map name or map file to learn in"""
    runs: int = 30
    """independent ensembles (seeds), one robot each"""
    first_run: int = 0
    """global index of the first run (random streams are keyed on it: run i is the same in any batch)"""
    seed: int = 0
    """base seed (learners' random streams, simulator noise)"""
    scaling: str = "eq18"
    """input scaling: 'eq18' or 'eq19'"""
    ensemble: TbfEnsembleParams = field(default_factory=TbfEnsembleParams)
    """the ensemble's parameters (``ensemble.rho=[0.80,0.92]``, ``ensemble.gate=false``, ...);
    its control period is the simulator's (0.3 s for the Pioneer preset)"""
    speed: float = 0.1524
    """constant linear speed (m/s)"""
    band: list[float] = field(default_factory=lambda: [0.25, 1.2])
    """allowed distance (m) from the laser to the nearest wall on the right or ahead (choice: swept
    on 30 runs per arm, benchmarks/results/p4_band_2026-12-22.md and p4_eval_2026-12-22.md; 0.3-1.0
    learns in 17 of 30 runs, 0.25-1.2 in 29; scored at 0.25-1.2, its frozen ensembles are as clean
    in the training room as those trained at 0.3-1.0, and less clean in the unseen room, 15 vs 22
    of 30, not significantly; they do not hold 0.3-1.0)"""
    sector_deg: list[float] = field(default_factory=lambda: [-90.0, 0.0])
    """body angles of the laser beams that measure that distance: right to straight ahead (choice)"""
    contact_is_mistake: bool = True
    """a contact also gives a negative reward"""
    backup_steps: int = 10
    """forward steps undone by backing up after a mistake (>= 1; 1 is the least that makes the
    reward non-negative) (choice)"""
    backup_escalate: int = 5
    """0: every backup undoes ``backup_steps``; n > 0: a mistake within ``2 backup_steps`` forward
    steps of the last restart backs up ``backup_steps`` further than the one before, at most
    ``(1 + n) backup_steps`` (choice: exact backing returns the robot to the same pose every time, and from a pose
    where every action fails it would repeat the same failure forever)"""
    learned_minutes: float = 10.0
    """minutes without a mistake that count as learned"""
    max_minutes: float = 90.0
    """simulated-time budget per run (minutes)"""
    noise: bool = True
    """sensor and motion noise"""
    start_jitter: list[float] = field(default_factory=lambda: [0.05, 0.05])
    """std of the start pose (m, rad), keyed per run"""
    trajectory_runs: int = 4
    """runs whose paths are kept for the plots"""
    eval_minutes: float = 10.0
    """length of a frozen evaluation (minutes)"""
    eval_maps: list[str] = field(default_factory=list)
    """maps to evaluate the frozen ensembles on after training (experiment 4)"""
    plots: bool = True
    """write the PNG plots at the end of training"""
    log_every: int = 100
    """steps between metrics rows"""
    logger: str = "none"
    """TorchRL logger that mirrors metrics.csv (fuzzyrl.loggers): 'none', 'csv' (logs/ensemble_tbf/scalars/,
    exact on resume), 'tensorboard', 'wandb' or 'mlflow'"""
    checkpoint_every: int = 2000
    """steps between checkpoints (resumable)"""
    threads: int = 1
    """torch threads (the ART kernel splits networks over them)"""
    device: str = "cpu"
    """torch device of the learners and the simulator ('cpu', 'cuda', 'cuda:1')"""

    def __post_init__(self):
        check_range("runs", self.runs, 1)
        check_range("first_run", self.first_run, 0)
        check_choice("scaling", self.scaling, SCALINGS)
        check_range("speed", self.speed, 0.0, 1.2, low_open=True)
        check_range("backup_steps", self.backup_steps, 1, 255)
        check_range("backup_escalate", self.backup_escalate, 0, 25)
        if self.backup_steps * (1 + self.backup_escalate) > PATH_STEPS:
            raise ConfigError(f"backup_steps * (1 + backup_escalate) = {self.backup_steps * (1 + self.backup_escalate)}"
                             f" exceeds the {PATH_STEPS} recorded path steps")
        check_range("learned_minutes", self.learned_minutes, 0.0, low_open=True)
        check_range("max_minutes", self.max_minutes, 0.0, low_open=True)
        check_list("band", self.band, 0.0, 100.0, length=2)
        check_list("start_jitter", self.start_jitter, 0.0, 10.0, length=2)
        check_list("sector_deg", self.sector_deg, -180.0, 180.0, length=2)
        if not self.band[0] < self.band[1]:
            raise ConfigError(f"band: {self.band} needs near < far")
        if not self.sector_deg[0] <= self.sector_deg[1]:
            raise ConfigError(f"sector_deg: {self.sector_deg} needs from <= to")
        check_range("seed", self.seed, 0, 2**31 - 1)
        check_range("threads", self.threads, 1, 1024)
        check_range("log_every", self.log_every, 1)
        check_choice("logger", self.logger, LOGGERS)
        check_range("checkpoint_every", self.checkpoint_every, 1)
        check_range("trajectory_runs", self.trajectory_runs, 0)
        check_range("eval_minutes", self.eval_minutes, 0.0, low_open=True)


def run_bytes(config: Config) -> float:
    """Memory estimate of one run [bytes]: its ensemble (ART weights ``L x K x 2I`` float32
    dominate: 30 MB at the defaults), counted twice for the temporaries of a step."""
    e = config.ensemble
    return 2.0 * e.learners * (e.capacity * (8 * LASER_INPUTS + 12 * e.intervals + 8) + 17 * e.episode_steps)


def validate(config: Config) -> None:
    """Everything the run will need, checked before it starts: the maps load, and the runs and
    the recorded paths fit :data:`fuzzyrl.config.MEMORY_BUDGET_BYTES`, and the logger's package is installed."""
    check_logger("logger", config.logger)
    K = min(config.trajectory_runs, config.runs)
    check_memory("runs", config.runs, run_bytes(config), what="runs")
    check_memory("max_minutes", config.max_minutes, 60 / 0.3 * K * 13, fixed_bytes=config.runs * run_bytes(config),
                 what="minutes")
    check_memory("eval_minutes", config.eval_minutes, 60 / 0.3 * config.runs * 16,
                 fixed_bytes=config.runs * run_bytes(config), what="minutes")
    check_wheeled_map("map", config.map)
    check_wheeled_maps("eval_maps", config.eval_maps)


check_map = check_wheeled_map
"""the check of ``fuzzyrl eval RUN --map NAME``"""


# ---------------------------------------------------------------------------------- world
def make_world(config: Config, map_name: str, seed_offset: int = 0):
    from fuzzyrl.envs.wheeled import WallFollowTask, WheeledSim

    sim = WheeledSim(map_name, num_robots=config.runs, preset="p4", seed=config.seed + seed_offset,
                     noise=config.noise, device=config.device)
    sim.state.robot_id.copy_(torch.arange(config.first_run, config.first_run + config.runs))  # keys noise, starts
    sim.reset(jitter=tuple(config.start_jitter))
    task = WallFollowTask(band=tuple(config.band), sector_deg=tuple(config.sector_deg))
    task.bind(sim.model)
    return sim, task


def observe(sim, config: Config) -> torch.Tensor:
    """``[R, 193]`` scaled inputs: the laser's 177 beams, then the 16 sonars."""
    return scale_inputs(torch.cat([sim.group("laser"), sim.group("ring")], dim=1), config.scaling)


def wheels(omega: torch.Tensor, speed: float, track: float) -> torch.Tensor:
    """``[R, 2]`` wheel speeds (m/s) for linear ``speed`` (m/s) and angular ``omega [R]`` (rad/s)."""
    return torch.stack([speed - omega * track / 2, speed + omega * track / 2], dim=1)


def reward(sim, task, config: Config) -> torch.Tensor:
    """``[R]``: -1 outside the wall-distance band (or on a contact), else 0."""
    r, _ = task.evaluate(sim.model, sim.state)
    if config.contact_is_mistake:
        r = torch.where(sim.state.bumper, torch.full_like(r, -1.0), r)
    return r


class Driver:
    """Per-run driving state: the path to back up along after a mistake, and the clean-time clock.

    Backing up is emulated exactly (no contact or noise can trap it): after a mistake the robot
    is put back along its recorded path to the pose it had ``backup_steps`` forward steps earlier
    (at least to the pose before the failing step, where the reward was not negative) and then
    waits as many steps, the time reversing would take. The path is a stack: a backup pops it.
    With ``backup_escalate``, repeated mistakes soon after a restart back up further each time.
    """

    def __init__(self, R: int, L: int = PATH_STEPS, device: str | torch.device = "cpu"):
        self.path = torch.zeros(R, L, 3, device=device)  # pose before each forward step (ring storage)
        self.head = torch.zeros(R, dtype=torch.long, device=device)
        self.size = torch.zeros(R, dtype=torch.long, device=device)
        self.idle = torch.zeros(R, dtype=torch.long, device=device)  # steps of backing up left
        self.clean = torch.zeros(R, dtype=torch.long, device=device)  # forward steps since the last mistake
        self.repeats = torch.zeros(R, dtype=torch.long, device=device)  # consecutive mistakes soon after a restart
        self.clean_start = torch.zeros(R, dtype=torch.long, device=device)  # step the current clean stretch began
        self.learned_step = torch.full((R,), -1, dtype=torch.long, device=device)  # step learning was certified

    @property
    def backing(self) -> torch.Tensor:
        return self.idle > 0

    def before_step(self, pose: torch.Tensor, deciding: torch.Tensor) -> None:
        L = self.path.shape[1]
        self.path[deciding, self.head[deciding] % L] = pose[deciding]
        self.head += deciding.long()
        self.size = torch.where(deciding, (self.size + 1).clamp_max(L), self.size)

    def after_step(self, t: int, mistake, deciding, alive, sim, config: Config) -> None:
        waited = self.backing & alive
        self.idle -= waited.long()
        resumed = waited & (self.idle == 0)
        self.clean_start = torch.where(resumed, torch.full_like(self.clean_start, t + 1), self.clean_start)
        soon = self.clean < 2 * config.backup_steps  # forward steps since the last mistake, before this one
        self.clean = torch.where(mistake, torch.zeros_like(self.clean), self.clean + (deciding & ~mistake).long())
        if bool(mistake.any()):
            b = config.backup_steps
            self.repeats = torch.where(mistake, torch.where(soon, self.repeats + 1, torch.zeros_like(self.repeats)),
                                       self.repeats)
            reach = b * (1 + self.repeats.clamp_max(config.backup_escalate))
            k = torch.minimum(reach, self.size).clamp_min(1)
            k = torch.where(mistake, k, torch.zeros_like(k))
            self.head -= k
            self.size -= k
            pose = self.path[torch.arange(len(k), device=k.device), self.head % self.path.shape[1]]
            sim.set_pose(pose[mistake], mistake)
            self.idle = torch.where(mistake, k, self.idle)

    def state_dict(self) -> dict:
        return {k: v for k, v in vars(self).items() if isinstance(v, torch.Tensor)}

    def load_state_dict(self, state: dict) -> None:
        for k, v in state.items():
            getattr(self, k).copy_(v)


# ---------------------------------------------------------------------------------- train
def build_learner(config: Config, sim) -> TbfEnsemble:
    """The ensembles for ``sim``'s robots: input width and control period are the world's."""
    return TbfEnsemble(observe(sim, config).shape[1], config.runs, config.ensemble, period=sim.model.dt,
                       seed=config.seed, first_run=config.first_run, device=config.device)


def train(config: Config, run: RunDir) -> dict:
    sim, task = make_world(config, config.map)
    R, T = config.runs, sim.model.dt
    learner = build_learner(config, sim)
    drv = Driver(R, device=config.device)
    steps = int(round(config.max_minutes * 60 / T))
    need = int(round(config.learned_minutes * 60 / T))
    K = min(config.trajectory_runs, R)
    traj = torch.zeros(steps, K, 3)
    traj_mistake = torch.zeros(steps, K, dtype=torch.bool)
    curves = {"mistakes": [], "categories": [], "subset": []}  # per-run values at each log row
    start = 0
    ck = run.checkpoint_path()
    metrics = run.metrics(logger=config.logger, exp_name="ensemble_tbf")
    if ck.is_file():  # resume
        state = load_checkpoint(ck, map_location=config.device)
        learner.load_state_dict(state["learner"])
        drv.load_state_dict(state["driver"])
        for name, value in state["sim"].items():
            getattr(sim.state, name).copy_(value)
        start, curves = state["step"], state["curves"]
        n = min(steps, state["trajectory"].shape[0])  # the budget may have been raised since
        traj[:n], traj_mistake[:n] = state["trajectory"][:n], state["trajectory_mistake"][:n]
        metrics.truncate(lambda row: int(row["step"]) <= start)  # rows a killed run wrote after it
        print(f"resumed from step {start}")
    else:  # a fresh start (also after a kill before the first checkpoint)
        metrics.reset()
    track = sim.model.robot.wheel_track
    bar = tqdm(range(start, steps), desc="P4 learning", unit="step", initial=start, total=steps, mininterval=2.0)
    t = start - 1
    clock = time.perf_counter()
    for t in bar:
        alive = drv.learned_step < 0
        deciding = alive & ~drv.backing
        states = learner.observe(observe(sim, config), deciding)
        omega, seg = learner.act(states, deciding)
        drv.before_step(sim.state.pose, deciding)
        sim.step(wheels(omega, config.speed, track), mask=deciding)
        r = reward(sim, task, config)
        mistake = learner.record(states, seg, r, deciding)
        traj[t] = sim.state.pose[:K]  # the pose reached (before any backing up)
        traj_mistake[t] = mistake[:K]
        drv.after_step(t, mistake, deciding, alive, sim, config)
        learned = alive & (drv.clean >= need)
        drv.learned_step = torch.where(learned, torch.full_like(drv.learned_step, t + 1), drv.learned_step)
        all_done = bool((drv.learned_step >= 0).all())
        if (t + 1) % config.log_every == 0 or all_done or t + 1 == steps:
            act = learner.active
            cats = (learner.categories() * act).sum(1) / act.sum(1)
            curves["mistakes"].append(learner.mistakes.clone())
            curves["categories"].append(cats.float())
            curves["subset"].append(learner.size.clone())
            row = dict(step=t + 1, sim_minutes=(t + 1) * T / 60, learned=float((drv.learned_step >= 0).float().mean()),
                       mistakes_mean=float(learner.mistakes.float().mean()), subset_mean=float(learner.size.float().mean()),
                       categories_mean=float(cats.mean()), mutations_mean=float(learner.mutations.float().mean()),
                       full_learners=int((learner.categories() >= config.ensemble.capacity).sum()))
            metrics.write(row)
            bar.set_postfix(learned=f"{row['learned']:.2f}", mistakes=f"{row['mistakes_mean']:.0f}")
        if (t + 1) % config.checkpoint_every == 0:
            _checkpoint(run, learner, drv, sim, t + 1, traj, traj_mistake, curves)
        if all_done:
            break
    bar.close()
    wall = time.perf_counter() - clock
    metrics.close()
    _checkpoint(run, learner, drv, sim, t + 1, traj, traj_mistake, curves)
    summary = summarize(config, learner, drv, t + 1, T)
    # throughput of this process's learning loop (not of a resumed run's earlier part)
    summary["learning_wall_s"] = wall
    summary["learner_steps_per_s"] = (t + 1 - start) * R * learner.active.shape[1] / max(wall, 1e-9)
    atomic_write_text(run.path / "results.json", json.dumps(summary, indent=1))
    atomic_write_text(run.path / "results.md", results_table(config, summary))
    if config.plots:
        plot_learning(run, config, sim, drv, traj[: t + 1], traj_mistake[: t + 1], curves, summary)
    if config.eval_maps:
        summary["evaluation"] = {m: evaluate(run, config, map=m) for m in config.eval_maps}
        atomic_write_text(run.path / "results.json", json.dumps(summary, indent=1))
        atomic_write_text(run.path / "results.md", results_table(config, summary))
    return {k: v for k, v in summary.items() if k != "per_run"}


def _checkpoint(run, learner, drv, sim, step, traj, traj_mistake, curves) -> None:
    save_checkpoint(run.checkpoint_path(), {
        "step": step, "learner": learner.state_dict(), "driver": drv.state_dict(),
        "sim": {n: getattr(sim.state, n) for n in sim.state.tensor_fields()},
        "trajectory": traj, "trajectory_mistake": traj_mistake, "curves": curves,
    })
    if hasattr(run, "on_checkpoint"):  # a `fuzzyrl sweep` trial: tells Ray Tune
        run.on_checkpoint(step)


# ---------------------------------------------------------------------------------- results
def _stats(values: list[float]) -> dict:
    if not values:
        return {"n": 0, "mean": None, "sd": None, "min": None, "max": None}
    v = torch.tensor(values, dtype=torch.float64)
    return {"n": len(values), "mean": float(v.mean()), "sd": float(v.std()) if len(values) > 1 else 0.0,
            "min": float(v.min()), "max": float(v.max())}


def summarize(config: Config, learner: TbfEnsemble, drv: Driver, steps: int, period: float) -> dict:
    learned = drv.learned_step >= 0
    minutes = drv.clean_start.double() * period / 60
    per_run = [dict(run=config.first_run + i, learned=bool(learned[i]),
                    learning_minutes=float(minutes[i]) if learned[i] else None,
                    mistakes=int(learner.mistakes[i]), subset=int(learner.size[i]),
                    categories_mean=float(learner.categories()[i][learner.active[i]].float().mean()))
               for i in range(config.runs)]
    return {
        "map": config.map, "scaling": config.scaling, "rho": config.ensemble.rho, "gate": config.ensemble.gate,
        "runs": config.runs,
        "steps": steps, "budget_minutes": config.max_minutes, "learned": int(learned.sum()),
        "learning_minutes": _stats([p["learning_minutes"] for p in per_run if p["learned"]]),
        # runs that did not learn counted at the budget: a lower bound on the mean learning time
        "learning_minutes_censored": _stats([p["learning_minutes"] if p["learned"] else config.max_minutes
                                             for p in per_run]),
        "mistakes_to_learn": _stats([p["mistakes"] for p in per_run if p["learned"]]),
        "paper": dict(zip(("mean", "sd"), PAPER.get(config.scaling, (None, None)))),
        "params": {**asdict(config.ensemble), "period": period}, "per_run": per_run,
    }


def _fmt(s: dict, unit: str = "") -> str:
    return "-" if not s["n"] else f"{s['mean']:.2f} ± {s['sd']:.2f}{unit} (n={s['n']})"


def results_table(config: Config, summary: dict) -> str:
    mean, sd = PAPER.get(config.scaling, (None, None))
    gate = "with" if config.ensemble.gate else "without"
    rho = list(config.ensemble.rho)
    lines = [f"# P4 ensemble, {config.scaling} scaling, rho {rho}, {gate} U gate, map {config.map}", "",
             f"learned ({config.learned_minutes:g} simulated minutes without a mistake, budget {config.max_minutes:g} min): "
             f"{summary['learned']} of {summary['runs']} runs", "",
             "| quantity | fuzzyrl mean ± sd (n) | P4 |", "|---|---|---|",
             f"| learning time [simulated min] | {_fmt(summary['learning_minutes'])} | "
             f"{f'{mean} ± {sd} (n=30)' if mean and config.ensemble.gate else '-'} |",
             f"| learning time, unlearned runs counted at the budget | {_fmt(summary['learning_minutes_censored'])} | - |",
             f"| mistakes before learning | {_fmt(summary['mistakes_to_learn'])} | - |", ""]
    if "learning_wall_s" in summary:
        lines += [f"Learning loop (this process): {summary['learning_wall_s']:.1f} s wall, "
                  f"{summary['learner_steps_per_s']:.3g} learner-steps/s ({config.device}).", ""]
    for m, ev in summary.get("evaluation", {}).items():
        lines += [f"Frozen ensembles on {m} ({ev['minutes']:g} min each): {ev['clean_runs']} of {ev['runs']} runs "
                  f"without a mistake ({ev['clean_learned_runs']} of the {ev['learned_runs']} that had learned); "
                  f"mistakes per 10 min {_fmt(ev['mistakes_per_10min'])}; "
                  f"minutes to the first mistake {_fmt(ev['minutes_to_first_mistake'])} (runs with one); "
                  f"{ev.get('contacts', '-')} contact steps in {ev.get('runs_with_contact', '-')} runs.", ""]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------- plots
def plot_learning(run: RunDir, config: Config, sim, drv: Driver, traj, traj_mistake, curves, summary: dict) -> None:
    from fuzzyrl.plots import _pyplot, save_curves, save_figure

    plt = _pyplot()
    times = [p["learning_minutes"] for p in summary["per_run"] if p["learned"]]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.hist(times, bins=15, color="tab:blue", alpha=0.8, label=f"fuzzyrl (n={len(times)})")
    if config.scaling in PAPER and config.ensemble.gate:
        ax.axvline(PAPER[config.scaling][0], color="k", ls="--", label="P4 mean")
    ax.set_xlabel("learning time [simulated minutes]")
    ax.set_ylabel("runs")
    ax.legend()
    save_figure(fig, run.plot_path("learning_time_hist.png"))
    if curves["mistakes"]:
        rows = run.metrics().read()
        x = [float(r["sim_minutes"]) for r in rows][-len(curves["mistakes"]):]
        cm = torch.stack(curves["mistakes"]).float().cpu()  # [rows, R]
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        ax.plot(x, cm.numpy(), color="tab:gray", lw=0.6, alpha=0.6)
        ax.plot(x, cm.mean(1).numpy(), color="tab:red", lw=2, label="mean")
        ax.set_xlabel("simulated minutes")
        ax.set_ylabel("cumulative mistakes")
        ax.legend()
        save_figure(fig, run.plot_path("cumulative_mistakes.png"))
        cats = torch.stack(curves["categories"])
        save_curves(run.plot_path("categories.png"),
                    {"ART states per active learner (mean over runs)": (x, cats.mean(1).tolist())}, "simulated minutes",
                    "categories", band={"ART states per active learner (mean over runs)": (
                        (cats.mean(1) - cats.std(1, correction=0)).tolist(), (cats.mean(1) + cats.std(1, correction=0)).tolist())})
        save_curves(run.plot_path("subset.png"), {"voting subset size (mean over runs)": (
            x, torch.stack(curves["subset"]).float().mean(1).tolist())}, "simulated minutes", "learners")
    K = traj.shape[1]
    from fuzzyrl.envs.wheeled.render import draw_map

    fig, ax = plt.subplots(figsize=(7, 6))  # where the mistakes happen, first run's whole path
    draw_map(ax, sim.model.maps[0])
    ax.plot(traj[:, 0, 0].numpy(), traj[:, 0, 1].numpy(), lw=0.5, color="tab:blue", label=f"run {config.first_run} path")
    m = traj_mistake
    for k in range(K):
        ax.plot(traj[m[:, k], k, 0].numpy(), traj[m[:, k], k, 1].numpy(), "x", ms=3, label=f"run {config.first_run + k} mistakes")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("paths while learning and mistake positions")
    save_figure(fig, run.plot_path("mistakes_map.png"))
    need = int(round(config.learned_minutes * 60 / sim.model.dt))
    done = [i for i in range(K) if drv.learned_step[i] >= 0]
    if done:  # P4 fig 7: the last laps (the certifying 10 minutes) of the first learned runs
        segs = torch.stack([traj[int(drv.learned_step[i]) - need: int(drv.learned_step[i]), i] for i in done], 1)
        sim.render_png(run.plot_path("trajectory_last_laps.png"), segs[::2], labels=[f"run {config.first_run + i}" for i in done],
                       title=f"last {config.learned_minutes:g} minutes before learned (P4 fig 7)")


# ---------------------------------------------------------------------------------- sweeps
# What `fuzzyrl sweep` (fuzzyrl/sweep.py) needs to split this trainer's runs over trials.
SWEEP_SEEDS = "runs"
"""the key ``--seeds`` sets: independent ensembles"""
SWEEP_AXES: dict[str, str] = {}
"""no parameter varies per run inside one batch: every other grid key makes its own population"""
SWEEP_METRIC = ("learning_minutes", "learning time [simulated min] (runs that learned)")
"""the per-run number a sweep plots, and its axis label"""


def sweep_population(config: Config) -> int:
    """Runs of the batch ``config`` describes (what a sweep splits into trials)."""
    return config.runs


def sweep_slice(config: Config, offset: int, count: int) -> list[str]:
    """Overrides that make a batch of runs ``offset .. offset + count - 1`` of ``config``'s."""
    return [f"first_run={config.first_run + offset}", f"runs={count}"]


def sweep_rows(config: Config, results: dict) -> list[dict]:
    """One row per run of a ``results.json``: its global id and numbers (one cell per config)."""
    return [dict(id=p["run"], cell={}, learned=p["learned"], learning_minutes=p["learning_minutes"],
                 mistakes=p["mistakes"], subset=p["subset"], categories_mean=p["categories_mean"])
            for p in results["per_run"]]


# ---------------------------------------------------------------------------------- evaluation
def evaluate(run: RunDir, config: Config, map: str | None = None, band: list[float] | None = None) -> dict:
    """The frozen ensembles (no ART, Q, U, policy or subset changes) drive ``eval_minutes`` in
    ``map`` (default: the training map), backing up after each mistake as in training.

    ``band`` scores the drive with another mistake detector than the run's ``band`` (a wider
    training band is also an easier detector, so ensembles trained at different bands compare
    only under one); its result file is ``eval_<map>_band<near>-<far>.json``."""
    map_name = map or config.map
    other = band is not None and [float(b) for b in band] != [float(b) for b in config.band]
    if other:
        config = replace(config, band=[float(b) for b in band])  # validated as the config key is
    state = load_checkpoint(run.checkpoint_path(), map_location=config.device)
    sim, task = make_world(config, map_name, seed_offset=1)
    learner = build_learner(config, sim)
    learner.load_state_dict(state["learner"])
    learner.freeze()
    learned = state["driver"]["learned_step"] >= 0
    drv = Driver(config.runs, device=config.device)
    T = sim.model.dt
    steps = int(round(config.eval_minutes * 60 / T))
    first = torch.full((config.runs,), -1, dtype=torch.long)
    K = min(config.trajectory_runs, config.runs)
    traj = torch.zeros(steps, K, 3)
    alive = torch.ones(config.runs, dtype=torch.bool)
    mistakes = torch.zeros(config.runs, dtype=torch.long)
    contacts = torch.zeros(config.runs, dtype=torch.long)  # steps ending in a contact (a mistake or not)
    for t in tqdm(range(steps), desc=f"P4 eval {map_name}", unit="step", mininterval=2.0):
        deciding = ~drv.backing
        states = learner.observe(observe(sim, config), deciding)
        omega, seg = learner.act(states, deciding)
        drv.before_step(sim.state.pose, deciding)
        sim.step(wheels(omega, config.speed, sim.model.robot.wheel_track), mask=deciding)
        r = reward(sim, task, config)
        mistake = learner.record(states, seg, r, deciding)
        mistakes += mistake.long()
        contacts += (deciding & sim.state.bumper).long()
        first = torch.where(mistake & (first < 0), torch.full_like(first, t), first)
        drv.after_step(t, mistake, deciding, alive, sim, config)
        traj[t] = sim.state.pose[:K]
    per10 = (mistakes.double() * 10 / config.eval_minutes).tolist()
    result = {"map": map_name, "band": list(config.band), "runs": config.runs, "minutes": config.eval_minutes,
              "clean_runs": int((mistakes == 0).sum()), "learned_runs": int(learned.sum()),
              "clean_learned_runs": int(((mistakes == 0) & learned).sum()), "mistakes_per_10min": _stats(per10),
              "minutes_to_first_mistake": _stats([float(f) * T / 60 for f in first.tolist() if f >= 0]),
              "contacts": int(contacts.sum()), "runs_with_contact": int((contacts > 0).sum()),
              "per_run_mistakes": mistakes.tolist(), "per_run_contacts": contacts.tolist()}
    tag = map_name.replace("/", "_").replace(".json", "") + (f"_band{config.band[0]:g}-{config.band[1]:g}" if other else "")
    sim.render_png(run.plot_path(f"eval_{tag}.png"), traj[::2], labels=[f"run {config.first_run + i}" for i in range(K)],
                   title=f"frozen ensembles in {map_name}, {config.eval_minutes:g} min")
    atomic_write_text(run.path / f"eval_{tag}.json", json.dumps(result, indent=1))
    return result


# ---------------------------------------------------------------------------------- export
class FrozenEnsemblePolicy(torch.nn.Module):
    """The frozen ensembles as a pure map ``ranges [P, 193]`` (laser 177 then sonars 16, metres)
    ``-> wheel speeds [P, 2]`` (m/s): scale (eq 18/19), classify each active learner's input
    without learning, vote (eq 15, gated as configured), drive the winning segment's midpoint at
    ``speed``. Vote ties go to the widest tied segment (the live ensemble breaks them with a keyed
    random draw, so exported and live runs can differ on exact ties)."""

    def __init__(self, learner: TbfEnsemble, config: Config, track: float):
        super().__init__()
        self.scaling, self.speed, self.track, self.gate_on = config.scaling, config.speed, track, config.ensemble.gate
        P, L = learner.P, learner.L  # runs, learners per run
        self.P, self.L = P, L
        art = learner.art
        kmax = max(1, int(art.count.max()))
        self.register_buffer("weights", art.weights.detach()[..., :kmax, :].reshape(P * L, kmax, -1).clone())
        self.register_buffer("count", art.count.reshape(-1).clone())
        self.register_buffer("rho", art.rho.reshape(-1).clone())
        self.register_buffer("active", learner.active.clone())
        self.register_buffer("policy", learner.policy.clone())
        self.register_buffer("gate", learner.gate.clone())
        self.register_buffer("seg_interval", learner.seg_interval.clone())
        self.register_buffer("widths", learner.widths.clone())
        self.register_buffer("mids", learner.mids.clone())

    def forward(self, ranges: torch.Tensor) -> torch.Tensor:
        from fuzzyrl.algorithms.tbf_ensemble.voting import select_segment, vote_counts
        from fuzzyrl.art.functional import fuzzy_art_predict

        x = scale_inputs(ranges, self.scaling)  # [P, I]
        coded = torch.cat([x, 1 - x], -1).unsqueeze(1).expand(self.P, self.L, -1).reshape(self.P * self.L, 1, -1)
        cat, _ = fuzzy_art_predict(self.weights, self.count, coded, self.rho)
        states = torch.where(self.active, cat[:, 0].view(self.P, self.L),
                             torch.full_like(self.active, -1, dtype=torch.long))
        valid = states >= 0
        s = states.clamp_min(0).unsqueeze(-1)
        choice = self.policy.gather(2, s).squeeze(-1)
        plain = valid.to(self.widths.dtype)
        u = torch.full_like(self.widths, 0.5)  # deterministic tie-break: the widest tied segment
        plain_votes = vote_counts(choice, self.seg_interval, plain)
        if self.gate_on:
            weight = plain * (1.0 - self.gate.gather(2, s).squeeze(-1))
            seg = select_segment(vote_counts(choice, self.seg_interval, weight), self.widths, u, secondary=plain_votes)
        else:
            seg = select_segment(plain_votes, self.widths, u)
        omega = self.mids.gather(1, seg.unsqueeze(1)).squeeze(1)
        return wheels(omega, self.speed, self.track)


def export(run: RunDir, config: Config) -> list:
    """The frozen ensembles of every run (:class:`FrozenEnsemblePolicy`) as TorchScript
    ``policy/ensembles.pt``: input ``[P, 193]`` ranges (laser 177 then the 16 sonars, metres),
    output ``[P, 2]`` wheel speeds; ``P`` (= ``runs``) is fixed. No ``torch.export`` file: the
    ART search has data-dependent shapes that ``torch.export`` refuses."""
    from fuzzyrl.export import to_torchscript

    cpu = replace(config, device="cpu")
    state = load_checkpoint(run.checkpoint_path(), map_location="cpu")
    sim, _ = make_world(cpu, config.map)
    learner = build_learner(cpu, sim)
    learner.load_state_dict(state["learner"])
    learner.freeze()
    policy = FrozenEnsemblePolicy(learner, config, sim.model.robot.wheel_track)
    example = torch.cat([sim.group("laser"), sim.group("ring")], dim=1)
    out = [run.policy_path("ensembles.pt")]
    to_torchscript(policy, out[0], example=example)
    return out


if __name__ == "__main__":
    import sys

    from fuzzyrl.cli import main

    sys.exit(main(["train", *sys.argv[1:]]))
