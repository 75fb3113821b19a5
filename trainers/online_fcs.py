"""P1: an on-line GA fuzzy classifier system learns a hierarchical fuzzy controller that escapes mazes.

P robots, each its own learner (rule bases, STM, LTM, GA state), learn in their own worlds in one
vectorised run: ``fuzzyrl train configs/p1_complex_maze.yaml``. A grid of GA parameters
(``pm x pc x length_factor``) times ``seeds`` makes the population, so P1's parameter sweeps are
one batch too. The learning cycle is :class:`fuzzyrl.algorithms.online_fcs.learner.OnlineFCS`; this file wires it
to the simulator, logs, checkpoints, evaluates, plots and exports.

Why the simulator is stepped directly (:func:`learning_step`), not through a TorchRL ``Collector``
on :class:`~fuzzyrl.envs.WheeledEnv` (the TorchRL env around the same :class:`WheeledSim`):

* the learner is not a policy. Before each command, ``OnlineFCS.react`` runs P1's on-line cycle on
  the last step's events (a collision ends a trial and scores it, picks the next candidate rule
  base, stores or recalls long-term memory, gives a situation up) and puts robots back at their
  situation's start point, SB (``sim.set_pose``): it writes the world's state between steps, which
  a Collector's ``policy(td)`` then ``env.step(td)`` has no place for;
* the commands depend on the learner's phase: while backing up it replays the wheel speeds of its
  short-term memory negated and in reverse, and ``OnlineFCS.record`` stores the speeds the
  simulator executed (``sim.state.wheel``, clipped to the motors), not the action it was given;
* there are no episodes and no resets: a collision starts backing up, where ``WheeledEnv``'s
  maze-escape task terminates the robot and TorchRL would reset it to a start pose; each learner
  stops on its own (escaped, ``stop=first_solve``, ``max_generations``) and then stands still;
* learning happens inside every step, one event at a time, so there is no batch of frames for a
  loss: the TensorDicts a Collector gathers would be built and thrown away.

:func:`evaluate` steps the simulator too: each frozen controller's robot stops at its first contact
or escape and keeps its final state for the success, collision and path numbers (an env would
reset it). TorchRL pieces used: the ``logger`` key mirrors ``metrics.csv`` to a TorchRL logger
(:mod:`fuzzyrl.loggers`); the learned HFLC is a TorchRL policy on ``WheeledEnv`` through
:func:`fuzzyrl.actors.fuzzy_actor` (and ``trainers/ppo.py`` fine-tunes ``p1_hflc`` with a ``Collector``).
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path

import torch
from tqdm import tqdm

from fuzzyrl.algorithms.online_fcs import (
    DONE,
    P1_LEARNED,
    P1_SONARS,
    FCSParams,
    Observation,
    OnlineFCS,
    p1_hflc,
)
from fuzzyrl.algorithms.online_fcs.hflc import set_learned_consequents_
from fuzzyrl.config import ConfigError, check_choice, check_list, check_memory, check_range
from fuzzyrl.loggers import LOGGERS, check_logger
from fuzzyrl.runs import RunDir, atomic_write_text, load_checkpoint, save_checkpoint

from .checks import check_wheeled_map, check_wheeled_maps

PATH_KEYS = ("maps", "eval_maps")
"""keys holding map names or files (a relative file is found beside the preset)"""
EXTEND_KEYS = ("steps",)
"""budget keys ``fuzzyrl train --resume RUN --extend`` may raise"""
LEARNER_BYTES = 3 << 20
"""memory estimate per learner [bytes] (rule bases, STM, LTM, simulator: about 0.5 MB, plus about
2.3 MB of long-term memory since its chunks keep every changed rule, up to all 45)"""
ROBOT_BYTES = 64 << 10
"""memory estimate per evaluation robot [bytes] (simulator state, controller)"""


@dataclass
class Sweep:
    """Values of :class:`FCSParams` fields that differ per learner: the population is their
    product (pm x pc x length_factor) times ``seeds``. An empty list means the ``fcs`` value."""

    pm: list[float] = field(default_factory=list)
    """values of ``fcs.pm`` (P1 fig 12)"""
    pc: list[float] = field(default_factory=list)
    """values of ``fcs.pc`` (P1 fig 12)"""
    length_factor: list[float] = field(default_factory=list)
    """values of ``fcs.length_factor`` (P1 fig 13-16)"""

    def __post_init__(self):
        for v in self.pm:
            check_range("sweep.pm", v, 0.0, 1.0)
        for v in self.pc:
            check_range("sweep.pc", v, 0.0, 1.0)
        for v in self.length_factor:
            check_range("sweep.length_factor", v, 0.0, 100.0, low_open=True)


@dataclass
class Config:
    """P1 on-line learning (experiments 1-5); the learner's parameters are ``fcs``."""

    maps: list[str] = field(default_factory=lambda: ["p1_complex"])
    """built-in map names or map files; learner i learns in maps[i % len(maps)]"""
    seeds: int = 30
    """independent learners per sweep cell"""
    seed: int = 0
    """base seed (noise, GA random streams)"""
    first_learner: int = 0
    """global id of this run's first learner: a run may hold a slice of the grid x seeds
    population (``fuzzyrl sweep`` trials); learner i is in cell i // seeds, and its random
    streams, noise and map follow the id, so it learns the same in any slice"""
    learners: int = 0
    """learners in this run, ids first_learner, first_learner + 1, ... (0: up to the end of the
    population, len(grid) * seeds)"""
    steps: int = 60_000
    """step budget (0.1 s control steps: 60 000 = 100 simulated minutes)"""
    stop: str = "escape"
    """'escape': learn until out of the maze; 'first_solve': until the first situation is solved (fig 12 sweep)"""
    max_generations: int = 0
    """stop a learner after this many GA generations (0: no limit); it then counts as not solved"""
    noise: bool = True
    """sensor and motion noise"""
    start_jitter: list[float] = field(default_factory=lambda: [0.03, 0.05])
    """std of the start pose (m, rad), keyed per learner"""
    initial: str = "forward"
    """initial consequents of OA/LWF/RWF: forward (M, M), left (L, M) or right (M, L)"""
    beacon: bool = True
    """feed the goal beacon's bearing to goal seeking (false: bearing 0, so goal seeking drives
    straight on; Bonarini's corridor task of P1 fig 24 has no goal beacon)"""
    curriculum: bool = False
    """train on a family of maps: a learner that escapes a map goes on, with the same rule bases,
    STM and LTM, from the start of the next map of ``maps`` (learner i starts in maps[i % len(maps)],
    then the next, cyclically) until it escapes ``len(maps)`` maps in a row without a collision (a
    clean lap: it is then done, and counts as a success) or ``steps`` ends. The rule base it escaped
    its last map with is the one evaluated. False (P1): a learner stops at its first escape"""
    curriculum_keep: str = "last"
    """with ``curriculum``, the rule base of a learner that is frozen, evaluated and exported: 'last'
    (the one it escaped its last map with) or 'clean' (the last one that escaped a map without a
    collision; 'last' for a learner that never did)"""
    eval_learners: str = "success"
    """whose rule bases :func:`evaluate` runs: 'success' (the learners that succeeded in training;
    all of them if none did), 'escaped' (escaped at least one map) or 'all'"""
    fcs: FCSParams = field(default_factory=FCSParams)
    """the learner's parameters (``fcs.pm=0.3``, ``fcs.use_ltm=false``, ...)"""
    sweep: Sweep = field(default_factory=Sweep)
    """per-learner values of ``fcs.pm``, ``fcs.pc``, ``fcs.length_factor`` (``sweep.pm=[0.1,0.5]``)"""
    eval_maps: list[str] = field(default_factory=list)
    """maps to evaluate the learned rule bases on after training (experiment 4)"""
    eval_starts: int = 8
    """evaluation runs per learner and map (jittered starts)"""
    eval_steps: int = 6000
    """step limit of one evaluation run"""
    trajectory_learners: int = 4
    """learners whose paths are recorded and drawn"""
    plots: bool = True
    """write the PNG plots at the end of training"""
    export: bool = True
    """export the policy of the first learner that succeeded at the end of training (``fuzzyrl export``
    does it later; many small sweep trials run faster without)"""
    log_every: int = 1000
    """steps between metrics rows"""
    logger: str = "none"
    """TorchRL logger that mirrors metrics.csv (fuzzyrl.loggers): 'none', 'csv' (logs/online_fcs/scalars/,
    exact on resume), 'tensorboard', 'wandb' or 'mlflow'"""
    checkpoint_every: int = 5000
    """steps between checkpoints (resumable)"""
    threads: int = 1
    """torch threads"""
    device: str = "cpu"
    """torch device of the learners and the simulator ('cpu', 'cuda', 'cuda:1')"""

    def __post_init__(self):
        check_range("seeds", self.seeds, 1)
        check_range("seed", self.seed, 0, 2**31 - 1)
        check_range("steps", self.steps, 1)
        check_choice("stop", self.stop, ["escape", "first_solve"])
        check_choice("initial", self.initial, ["forward", "left", "right"])
        check_range("max_generations", self.max_generations, 0)
        check_list("start_jitter", self.start_jitter, 0.0, 10.0, length=2)
        if not self.maps:
            raise ConfigError("maps: [] is empty; give at least one map (a built-in name or a map file)")
        check_range("eval_starts", self.eval_starts, 1)
        check_range("eval_steps", self.eval_steps, 1)
        check_range("trajectory_learners", self.trajectory_learners, 0)
        check_range("log_every", self.log_every, 1)
        check_choice("logger", self.logger, LOGGERS)
        check_choice("eval_learners", self.eval_learners, ["success", "escaped", "all"])
        check_choice("curriculum_keep", self.curriculum_keep, ["last", "clean"])
        if self.curriculum and self.stop != "escape":
            raise ConfigError(f"curriculum: true needs stop: escape (got stop: {self.stop!r}): a learner moves on "
                              "to the next map when it escapes one")
        check_range("checkpoint_every", self.checkpoint_every, 1)
        check_range("threads", self.threads, 1, 1024)
        total = len(self.grid()) * self.seeds
        check_range("first_learner", self.first_learner, 0, total - 1)
        check_range("learners", self.learners, 0, total - self.first_learner)

    def members(self) -> torch.Tensor:
        """``[P]`` global ids of this run's learners."""
        total = len(self.grid()) * self.seeds
        return torch.arange(self.first_learner, self.first_learner + (self.learners or total - self.first_learner))

    def axes(self) -> dict[str, list[float]]:
        """The sweep's values of pm, pc and length_factor (the ``fcs`` value where not swept)."""
        return {k: getattr(self.sweep, k) or [getattr(self.fcs, k)] for k in ("pm", "pc", "length_factor")}

    def grid(self) -> list[tuple[float, float, float]]:
        """(pm, pc, length_factor) of every sweep cell."""
        return list(itertools.product(*self.axes().values()))


def validate(config: Config) -> None:
    """Everything the run will need, checked before it starts (``fuzzyrl train`` calls this
    before it makes the run directory): training and evaluation maps load, and the learners,
    the recorded paths and the evaluation robots fit :data:`fuzzyrl.config.MEMORY_BUDGET_BYTES`,
    and the logger's package is installed."""
    check_logger("logger", config.logger)
    P = len(config.members())
    K = min(config.trajectory_learners, P)
    check_memory("seeds", P, LEARNER_BYTES, what="learners")
    check_memory("steps", config.steps, K * 1.2, fixed_bytes=P * LEARNER_BYTES, what="steps")
    maps = len(config.maps)  # an evaluation runs P x eval_starts robots on each training map at once
    check_memory("eval_starts", config.eval_starts, P * maps * (ROBOT_BYTES + config.eval_steps / 5 * 8),
                 what="evaluation starts per learner")
    check_wheeled_maps("maps", config.maps, min_count=1)
    check_wheeled_maps("eval_maps", config.eval_maps)


check_map = check_wheeled_map
"""the check of ``fuzzyrl eval RUN --map NAME``"""


# ---------------------------------------------------------------------------------- world
def make_world(config: Config, num: int, maps: list[str], seed: int, members: torch.Tensor | None = None):
    """``num`` P1 robots; robot i is learner ``members[i]`` (its noise and map follow the id, so a
    learner behaves the same alone or in any batch)."""
    from fuzzyrl.envs.wheeled import WheeledSim

    members = torch.arange(num) if members is None else members
    sim = WheeledSim(maps, num_robots=num, preset="p1", seed=seed, noise=config.noise,
                     map_id=members % len(maps), device=config.device)
    sim.state.robot_id.copy_(members.to(sim.state.robot_id))
    sim.reset()
    return sim


def observe(sim, beacon: bool = True) -> Observation:
    """The learners' view: P1's seven sonars and the goal bearing (P1 sign: + = goal on the right)."""
    s = sim.state
    idx = [sim.model.layout.index(n) for n in P1_SONARS]
    bearing = -s.beacon[:, :1] if beacon else torch.zeros_like(s.beacon[:, :1])
    sensors = torch.cat([s.ranges[:, idx], bearing], dim=-1)
    return Observation(sensors, s.bumper.clone(), s.escaped.clone(), s.odometry.clone(), s.pose.clone())


def learning_step(sim, learner: OnlineFCS, beacon: bool = True) -> Observation:
    """One control step of every learner: react to the last step's events (teleporting robots back
    to their SB point), command, step the world, record. Returns the observation acted on."""
    obs = observe(sim, beacon)
    teleport, poses = learner.react(obs)
    if bool(teleport.any()):
        sim.set_pose(poses[teleport], teleport)
        obs = observe(sim, beacon)
    sim.step(learner.command(obs.sensors))
    learner.record(sim.state.wheel)
    return obs


def jitter_starts(sim, config: Config, seed: int, members: torch.Tensor | None = None) -> None:
    """Keyed Gaussian jitter of the start poses (``start_jitter``), then mark."""
    from fuzzyrl.rng import KeyedRNG

    n = sim.model.num_robots
    pose = sim.get_pose()
    members = torch.arange(n) if members is None else members
    noise = KeyedRNG(seed + 7919, members.to(pose.device)).normal((3,))
    std = torch.tensor([config.start_jitter[0], config.start_jitter[0], config.start_jitter[1]], device=pose.device)
    sim.set_pose(pose + noise * std)
    sim.mark()


def build_learner(config: Config, robot, P: int, members: torch.Tensor | None = None):
    """P1's HFLC for P learners and their :class:`OnlineFCS` (``robot``: the world's
    :class:`RobotConfig`); learner ``members[i]`` gets the parameters of its sweep cell
    (``members // seeds``)."""
    members = torch.arange(P) if members is None else members
    hflc = p1_hflc(batch_shape=(P,), initial=config.initial).to(config.device)
    dev = hflc.default.device  # the learner's tensors live where its controller does
    learner = OnlineFCS(hflc, config.fcs, robot_width=robot.width, robot_length=robot.length, seed=config.seed,
                        members=members.to(dev),
                        per_learner={k: v.to(dev) for k, v in sweep_values(config, members).items()})
    return hflc, learner


def sweep_values(config: Config, members: torch.Tensor) -> dict[str, torch.Tensor]:
    """``{"pm", "pc", "length_factor": [P]}``: each learner's GA parameters, from its sweep cell
    ``members // seeds``."""
    grid = config.grid()
    cells = [grid[c] for c in (members // config.seeds).tolist()]
    return {k: torch.tensor([cell[j] for cell in cells]) for j, k in enumerate(("pm", "pc", "length_factor"))}


# ---------------------------------------------------------------------------------- train
def train(config: Config, run: RunDir) -> dict:
    members = config.members()
    P = len(members)
    sim = make_world(config, P, config.maps, config.seed, members)
    jitter_starts(sim, config, config.seed, members)
    hflc, learner = build_learner(config, sim.model.robot, P, members)
    cur = curriculum_start(config, learner, members) if config.curriculum else None
    start_step, traj = 0, []
    ck = run.checkpoint_path()
    metrics = run.metrics(logger=config.logger, exp_name="online_fcs")
    if ck.is_file():  # resume
        state = load_checkpoint(ck, map_location=config.device)
        learner.load_state_dict(state["learner"])
        if cur is not None:
            cur = {k: v.to(config.device) for k, v in state["curriculum"].items()}
            sim.model.map_id.copy_(cur["map"].to(sim.model.map_id))
        for name, value in state["sim"].items():
            getattr(sim.state, name).copy_(value)
        start_step, traj = state["step"], list(state["trajectory"].unbind(0)) if state["trajectory"].numel() else []
        metrics.truncate(lambda row: int(row["step"]) <= start_step)  # rows after the checkpoint
        print(f"resumed from step {start_step}")
    else:  # a fresh start (also after a kill before the first checkpoint): no rows from before
        metrics.reset()
    K = min(config.trajectory_learners, P)
    first_solve = config.stop == "first_solve"
    bar = tqdm(range(start_step, config.steps), desc="P1 learning", unit="step", initial=start_step, total=config.steps,
               mininterval=2.0)
    t = start_step - 1  # (a run resumed at its end writes the same last step again)
    for t in bar:
        learning_step(sim, learner, config.beacon)
        if cur is not None:
            curriculum_step(config, sim, learner, cur)
        if t % 10 == 0:
            traj.append(sim.state.pose[:K].clone())
        if first_solve:  # the sweep: a learner is done once its first situation is solved
            learner.phase = torch.where(learner.solved > 0, DONE, learner.phase)
        if config.max_generations:
            learner.phase = torch.where(learner.generations >= config.max_generations, DONE, learner.phase)
        done = learner.phase == DONE
        if (t + 1) % config.log_every == 0 or bool(done.all()):
            row = dict(step=t + 1, sim_minutes=(t + 1) * sim.model.dt / 60,
                       escaped=float(learner.escape_step.ge(0).float().mean()),
                       generations_mean=float(learner.generations.float().mean()),
                       situations_mean=float(learner.situations.float().mean()),
                       ltm_hits_mean=float(learner.ltm_hits.float().mean()),
                       solved_mean=float(learner.solved.float().mean()))
            metrics.write(row)
            bar.set_postfix(escaped=f"{row['escaped']:.2f}", gens=f"{row['generations_mean']:.1f}")
        if (t + 1) % config.checkpoint_every == 0:
            _checkpoint(run, learner, sim, t + 1, traj, cur)
        if bool(done.all()):
            break
    bar.close()
    metrics.close()
    _checkpoint(run, learner, sim, t + 1, traj, cur)
    summary = summarize(config, learner, t + 1, cur)
    atomic_write_text(run.path / "results.json", json.dumps(summary, indent=1))
    atomic_write_text(run.path / "trials.json", json.dumps(learner.trials))
    atomic_write_text(run.path / "results.md", results_table(summary))
    if config.plots:
        plot_learning(run, config, learner, sim, torch.stack(traj) if traj else None)
        if len(summary["cells"]) > 1:
            plot_sweep(run, config, summary)
    if config.eval_maps:
        summary["evaluation"] = {m: evaluate(run, config, map=m) for m in config.eval_maps}
        atomic_write_text(run.path / "results.json", json.dumps(summary, indent=1))
    if config.export:
        export(run, config)
    return {k: v for k, v in summary.items() if k != "learners"}


def _checkpoint(run: RunDir, learner: OnlineFCS, sim, step: int, traj: list, cur: dict | None = None) -> None:
    save_checkpoint(run.checkpoint_path(), {
        "step": step,
        "learner": learner.state_dict(),
        "sim": {n: getattr(sim.state, n) for n in sim.state.tensor_fields()},
        "trajectory": torch.stack(traj) if traj else torch.zeros(0),
        **({"curriculum": cur} if cur is not None else {}),
    })
    if hasattr(run, "on_checkpoint"):  # a `fuzzyrl sweep` trial: tells Ray Tune
        run.on_checkpoint(step)


# ---------------------------------------------------------------------------------- curriculum
def curriculum_start(config: Config, learner: OnlineFCS, members: torch.Tensor) -> dict:
    """The per-learner state of ``curriculum: true`` (all ``[P]`` unless said):

    ``map`` index into ``maps`` of the map the learner is in; ``escapes`` maps escaped so far;
    ``streak`` escapes in a row without a collision; ``entry`` the learner's situation count when it
    entered its map (no new situation by the escape = a clean escape); ``seen`` its last escape
    step as last seen (the learner overwrites ``escape_step`` at each escape); ``consequents
    [P, R, 2]`` the rule base it escaped its last map with (its initial one until then);
    ``clean_escapes`` and ``clean_consequents [P, R, 2]`` the same for escapes without a collision;
    ``done`` a clean lap (``len(maps)`` clean escapes in a row)."""
    dev = learner.device
    zeros = lambda: torch.zeros(learner.P, dtype=torch.long, device=dev)  # noqa: E731
    return dict(map=(members % len(config.maps)).to(dev), escapes=zeros(), streak=zeros(), entry=learner.situations.clone(),
                seen=learner.escape_step.clone(), consequents=learner.consequents().clone(), clean_escapes=zeros(),
                clean_consequents=learner.consequents().clone(), done=torch.zeros(learner.P, dtype=torch.bool, device=dev))


def curriculum_step(config: Config, sim, learner: OnlineFCS, cur: dict) -> None:
    """After a learning step: the learners that escaped their map in it count the escape; unless
    that made a clean lap, they go on from the (jittered) start of their next map, driving freely
    with an empty STM and the rule bases, LTM and counters they have (``cur`` is updated in place)."""
    escaped = learner.escape_step != cur["seen"]
    if not bool(escaped.any()):
        return
    cur["seen"] = learner.escape_step.clone()
    clean = learner.situations == cur["entry"]
    cur["escapes"] += escaped.long()
    cur["streak"] = torch.where(escaped, torch.where(clean, cur["streak"] + 1, 0), cur["streak"])
    cur["consequents"] = torch.where(escaped.view(-1, 1, 1), learner.consequents(), cur["consequents"])
    cur["clean_escapes"] += (escaped & clean).long()
    cur["clean_consequents"] = torch.where((escaped & clean).view(-1, 1, 1), learner.consequents(), cur["clean_consequents"])
    cur["done"] |= escaped & (cur["streak"] >= len(config.maps))
    move = escaped & ~cur["done"]
    if not bool(move.any()):
        return
    cur["map"] = torch.where(move, (cur["map"] + 1) % len(config.maps), cur["map"])
    moved = move.to(sim.model.map_id.device)
    sim.model.map_id[moved] = cur["map"][move].to(sim.model.map_id)  # the kernels read map_id in place
    sim.reset(moved, jitter=tuple(config.start_jitter))  # the next map's start; odometry restarts at 0
    learner.drive_on(move)
    cur["entry"] = torch.where(move, learner.situations, cur["entry"])


# ---------------------------------------------------------------------------------- results
def _stats(values: list[float]) -> dict:
    if not values:
        return {"n": 0, "mean": None, "sd": None, "min": None, "max": None}
    t = torch.tensor(values, dtype=torch.float64)
    sd = float(t.std()) if len(values) > 1 else 0.0
    return {"n": len(values), "mean": float(t.mean()), "sd": sd, "min": float(t.min()), "max": float(t.max())}


def summarize(config: Config, learner: OnlineFCS, steps: int, cur: dict | None = None) -> dict:
    """``results.json``: totals, per-cell and per-learner numbers. A learner's ``escape_minutes``
    is the simulated time of its (last) escape, or ``None`` (JSON null) if it never escaped; its
    ``gave_up`` counts the situations it ended unsolved after ``fcs.give_up_after`` generations
    (the total ``gave_up`` is over all learners, the other totals over those that succeeded).
    With ``cur`` (``curriculum: true``) success is a clean lap, and each learner has its maps
    escaped, clean escapes in a row and the map it ended in."""
    changed = learner.rules_changed()
    escaped = learner.escape_step >= 0
    ok = escaped if config.stop == "escape" else learner.solved > 0
    if cur is not None:
        ok = cur["done"].clone()
    if config.max_generations:
        ok &= learner.generations < config.max_generations
    gens = learner.generations.tolist()
    ids = config.members().tolist()
    cells = []
    for c, (pm, pc, lf) in enumerate(config.grid()):  # the cells this run holds learners of
        mine = [i for i, m in enumerate(ids) if m // config.seeds == c]
        if not mine:
            continue
        g = [gens[i] for i in mine if bool(ok[i])]
        cells.append(dict(pm=pm, pc=pc, length_factor=lf, solved=len(g), of=len(mine), generations=_stats(g)))
    learners = [dict(learner=ids[i], success=bool(ok[i]), escaped=bool(escaped[i]), generations=gens[i],
                     ltm_hits=int(learner.ltm_hits[i]), ltm_trials=int(learner.ltm_trials[i]),
                     situations=int(learner.situations[i]), gave_up=int(learner.gave_up[i]),
                     escape_minutes=float(learner.escape_step[i]) * 0.1 / 60 if bool(escaped[i]) else None,
                     **{f"rules_{n}": int(changed[n][i]) for n in changed},
                     **({} if cur is None else dict(maps_escaped=int(cur["escapes"][i]), clean_escapes=int(cur["clean_escapes"][i]),
                                                    clean_streak=int(cur["streak"][i]), map=config.maps[int(cur["map"][i])])))
                for i in range(learner.P)]
    good = [x for x in learners if x["success"]]
    return {
        "maps": config.maps, "stop": config.stop, "learners_total": learner.P, "steps": steps,
        "success_rate": len(good) / learner.P,
        "generations": _stats([x["generations"] for x in good]),
        **{f"rules_{n}": _stats([x[f"rules_{n}"] for x in good]) for n in changed},
        "ltm_hits": _stats([x["ltm_hits"] for x in good]),
        "gave_up": _stats([x["gave_up"] for x in learners]),
        "escape_minutes": _stats([x["escape_minutes"] for x in good if x["escaped"]]),
        "cells": cells, "learners": learners,
        **({} if cur is None else {"curriculum": dict(
            clean_laps=int(cur["done"].sum()), maps_escaped=_stats([x["maps_escaped"] for x in learners]),
            clean_escapes=_stats([x["clean_escapes"] for x in learners]),
            escaped_any=sum(x["maps_escaped"] > 0 for x in learners))}),
    }


def _fmt(s: dict) -> str:
    return "-" if not s["n"] else f"{s['mean']:.1f} ± {s['sd']:.1f} (n={s['n']})"


def results_table(summary: dict) -> str:
    lines = [f"# P1 on-line FCS on {', '.join(summary['maps'])}", "",
             f"success: {summary['success_rate']:.0%} of {summary['learners_total']} learners "
             f"({summary['stop']}) in {summary['steps']} steps", "",
             "| quantity | mean ± sd (n) |", "|---|---|",
             f"| GA generations | {_fmt(summary['generations'])} |"]
    for n in P1_LEARNED:
        lines.append(f"| rules changed, {n} | {_fmt(summary['rules_' + n])} |")
    lines += [f"| LTM hits | {_fmt(summary['ltm_hits'])} |",
              f"| situations given up (fcs.give_up_after), all learners | {_fmt(summary['gave_up'])} |",
              f"| simulated minutes to escape | {_fmt(summary['escape_minutes'])} |", ""]
    if "curriculum" in summary:
        c = summary["curriculum"]
        lines += [f"curriculum over {len(summary['maps'])} maps: {c['clean_laps']} of {summary['learners_total']} learners "
                  f"made a clean lap, {c['escaped_any']} escaped at least one map; maps escaped per learner "
                  f"{_fmt(c['maps_escaped'])}", ""]
    if summary["learners_total"] <= 40:
        lines += ["| learner | success | GA generations | situations | given up | LTM hits | OA / LWF / RWF rules changed |",
                  "|---|---|---|---|---|---|---|"]
        for x in summary["learners"]:
            lines.append(f"| {x['learner']} | {'yes' if x['success'] else 'no'} | {x['generations']} | {x['situations']} | "
                         f"{x['gave_up']} | {x['ltm_hits']} | {x['rules_obstacle_avoidance']} / {x['rules_left_wall_following']} / "
                         f"{x['rules_right_wall_following']} |")
        lines.append("")
    if len(summary["cells"]) > 1:
        lines += ["| pm | pc | length factor | solved | generations |", "|---|---|---|---|---|"]
        for c in summary["cells"]:
            lines.append(f"| {c['pm']} | {c['pc']} | {c['length_factor']} | {c['solved']}/{c['of']} | {_fmt(c['generations'])} |")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------- plots
def plot_sweep(run: RunDir, config: Config, summary: dict) -> None:
    """P1 fig 12 (generations against pc, one line per pm) and fig 13 (against the length factor):
    the mean over the seeds that solved, and the share that solved."""
    from fuzzyrl.plots import save_curves

    cells = summary["cells"]

    def line(key_x, fixed):
        pts = sorted((c[key_x], c) for c in cells if all(c[k] == v for k, v in fixed.items()))
        xs = [x for x, _ in pts]
        gens = [c["generations"]["mean"] if c["generations"]["n"] else float("nan") for _, c in pts]
        return xs, gens, [c["solved"] / c["of"] for _, c in pts]

    axes = config.axes()
    if len(axes["pc"]) > 1:
        curves, solved = {}, {}
        for pm in axes["pm"]:
            xs, gens, share = line("pc", {"pm": pm, "length_factor": axes["length_factor"][0]})
            curves[f"pm {pm}"] = (xs, gens)
            solved[f"pm {pm}"] = (xs, share)
        save_curves(run.plot_path("sweep_pm_pc.png"), curves, "crossover probability pc",
                    "GA generations to pass the turn (solved seeds)", title="P1 fig 12")
        save_curves(run.plot_path("sweep_pm_pc_solved.png"), solved, "crossover probability pc",
                    "share of seeds that passed the turn")
    if len(axes["length_factor"]) > 1:
        xs, gens, share = line("length_factor", {"pm": axes["pm"][0], "pc": axes["pc"][0]})
        save_curves(run.plot_path("sweep_length_factor.png"), {"generations": (xs, gens), "share solved": (xs, share)},
                    "robot-length factor in eq 9", "", title="P1 fig 13")


def plot_learning(run: RunDir, config: Config, learner: OnlineFCS, sim, traj) -> None:
    from fuzzyrl.plots import save_control_surfaces, save_curves

    rows = run.metrics().read()
    if rows:
        x = [float(r["sim_minutes"]) for r in rows]
        save_curves(run.plot_path("learning_curve.png"),
                    {"fraction escaped": (x, [float(r["escaped"]) for r in rows]),
                     "situations solved / 10": (x, [float(r["solved_mean"]) / 10 for r in rows])},
                    "simulated minutes", "", title="P1 on-line learning")
        save_curves(run.plot_path("generations.png"), {"mean GA generations": (x, [float(r["generations_mean"]) for r in rows])},
                    "simulated minutes", "generations")
    # fig 22: distance moved per trial against the generation, for the first learner
    trials = [tr for tr in learner.trials if tr["learner"] == 0]
    if trials:
        save_curves(run.plot_path("distance_per_generation.png"),
                    {"learner 0": ([tr["generation"] for tr in trials], [tr["distance"] for tr in trials])},
                    "GA generation", "distance moved in the trial [m]", title="distance improvement (P1 fig 22)")
    if traj is not None:
        sim.render_png(run.plot_path("trajectories_learning.png"), traj[:, : min(4, traj.shape[1])],
                       title="paths while learning")
    # control surfaces of the learned obstacle avoidance (P1 fig 20), learner 0
    oa = learner.hflc.behaviours["obstacle_avoidance"]

    def oa0(x, wheel):
        full = x.unsqueeze(0).expand(learner.P, *x.shape)
        return oa(full)[0][..., wheel : wheel + 1]

    base = torch.tensor([2.0, 2.0, 2.0])
    sonar = (0.0, 1.5)
    save_control_surfaces(run.plot_path("surfaces_obstacle_avoidance.png"), [
        dict(policy=lambda x: oa0(x, 0), base=base, axes=(0, 2), ranges=(sonar, sonar), labels=("LFS [m]", "RFS [m]"),
             output_label="left [m/s]", title="learned OA, left wheel (MFS 2 m)"),
        dict(policy=lambda x: oa0(x, 1), base=base, axes=(0, 2), ranges=(sonar, sonar), labels=("LFS [m]", "RFS [m]"),
             output_label="right [m/s]", title="learned OA, right wheel (MFS 2 m)"),
        dict(policy=lambda x: oa0(x, 0), base=base, axes=(1, 2), ranges=(sonar, sonar), labels=("MFS [m]", "RFS [m]"),
             output_label="left [m/s]", title="learned OA, left wheel (LFS 2 m)"),
    ], title="learned obstacle avoidance, learner 0")


# ---------------------------------------------------------------------------------- sweeps
# What `fuzzyrl sweep` (fuzzyrl/sweep.py) needs to split this trainer's population over trials.
SWEEP_SEEDS = "seeds"
"""the key ``--seeds`` sets: learners per cell"""
SWEEP_AXES = {"fcs.pm": "sweep.pm", "fcs.pc": "sweep.pc", "fcs.length_factor": "sweep.length_factor"}
"""grid keys one run varies per learner: a sweep folds them into the ``sweep`` lists (one population)"""
SWEEP_METRIC = ("generations_solved", "GA generations (seeds that solved)")
"""the per-learner number a sweep plots, and its axis label"""


def sweep_population(config: Config) -> int:
    """Learners of the run ``config`` describes (the population a sweep splits into trials)."""
    return len(config.members())


def sweep_slice(config: Config, offset: int, count: int) -> list[str]:
    """Overrides that make a run of learners ``offset .. offset + count - 1`` of ``config``'s."""
    return [f"first_learner={config.first_learner + offset}", f"learners={count}"]


def sweep_rows(config: Config, results: dict) -> list[dict]:
    """One row per learner of a run's ``results.json``: its global id, cell and numbers."""
    grid = config.grid()
    rows = []
    for x in results["learners"]:
        pm, pc, lf = grid[x["learner"] // config.seeds]
        rows.append(dict(id=x["learner"], cell={"fcs.pm": pm, "fcs.pc": pc, "fcs.length_factor": lf},
                         success=x["success"], generations_solved=x["generations"] if x["success"] else None,
                         generations=x["generations"], situations=x["situations"], ltm_hits=x["ltm_hits"],
                         gave_up=x.get("gave_up"),
                         escape_minutes=x["escape_minutes"] if x["escaped"] else None))
    return rows


# ---------------------------------------------------------------------------------- eval / export
def evaluate(run: RunDir, config: Config, map: str | None = None) -> dict:
    """Frozen learned controllers on ``map`` (default: the training maps), ``eval_starts`` runs
    each from jittered starts: success (escaped with no collision), collisions, distance, and path
    repeatability (share of runs whose path stays within W/2 on average of the learner's medoid
    run). The learners that succeeded in training are evaluated (all of them if none did)."""
    cons, ok, escaped = _learned(config, load_checkpoint(run.checkpoint_path(), map_location=config.device))
    if config.eval_learners == "escaped":
        ok = escaped
    chosen = torch.nonzero(ok).flatten()
    if config.eval_learners == "all" or not bool(ok.any()):
        chosen = torch.arange(cons.shape[0], device=cons.device)
    cons = cons[chosen]
    P = cons.shape[0]
    S = config.eval_starts
    maps = [map] if map else config.maps
    n = P * S * len(maps)
    sim = make_world(config, n, maps, config.seed + 1)
    jitter_starts(sim, config, config.seed + 1)
    hflc = p1_hflc(batch_shape=(n,), initial=config.initial).to(config.device)
    member = torch.arange(n) // (S * len(maps))  # which learner each robot runs
    set_learned_consequents_(hflc, cons[member])
    alive = torch.ones(n, dtype=torch.bool)
    paths = []
    with torch.no_grad():
        for t in range(config.eval_steps):
            obs = observe(sim, config.beacon)
            cmd = hflc(obs.sensors.unsqueeze(1)).squeeze(1) * alive.unsqueeze(-1)
            sim.step(cmd)
            alive &= ~sim.state.bumper & ~sim.state.escaped
            if t % 5 == 0:
                paths.append(sim.state.pose[:, :2].clone())
            if not bool(alive.any()):
                break
    success = sim.state.escaped & (sim.state.collisions == 0)
    path = torch.stack(paths)  # [T, n, 2]
    repeat = _repeatability(path, member, sim.model.robot.width / 2)
    result = {
        "map": ",".join(maps), "runs": n, "learners": P, "learner_ids": chosen.tolist(),
        "success_rate": float(success.float().mean()),
        "collision_rate": float((sim.state.collisions > 0).float().mean()),
        "mean_distance_m": float(sim.state.odometry.mean()),
        "repeatability": repeat,
        "learner_success_rate": success.reshape(P, S * len(maps)).float().mean(-1).tolist(),
    }
    tag = (map or "train").replace("/", "_").replace(".json", "")
    sim.render_png(run.plot_path(f"eval_{Path(tag).name}.png"), path.new_zeros(0) if path.numel() == 0 else
                   torch.cat([path[:, : min(S, n)], torch.zeros(path.shape[0], min(S, n), 1)], -1),
                   title=f"learned controller of learner {int(chosen[0])}, {S} starts")
    if P > 1 and len(maps) == 1 and path.numel():  # where each learner's first run ends (up to 40)
        first = path[:, : min(P, 40) * S : S]
        sim.render_png(run.plot_path(f"eval_{Path(tag).name}_learners.png"),
                       torch.cat([first, torch.zeros(first.shape[0], first.shape[1], 1)], -1),
                       title=f"first start of each of {first.shape[1]} learners")
    return result


def _learned(config: Config, ck: dict) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A checkpoint's learned rule bases ``[P, R, 2]``, which succeeded in training ``[P]`` and
    which escaped a map ``[P]``. With a curriculum: the rule base ``curriculum_keep`` names, and a
    clean lap as success."""
    if "curriculum" in ck:
        cur = ck["curriculum"]
        cons = cur["consequents"]
        if config.curriculum_keep == "clean":
            cons = torch.where((cur["clean_escapes"] > 0).view(-1, 1, 1), cur["clean_consequents"], cons)
        return cons, cur["done"], cur["escapes"] > 0
    state = ck["learner"]
    escaped = state["escape_step"] >= 0
    return state["consequents"], escaped if config.stop == "escape" else state["solved"] > 0, escaped


def _repeatability(path: torch.Tensor, member: torch.Tensor, tol: float) -> float:
    """Share of runs whose path keeps within ``tol`` [m] on average of its learner's medoid run.

    ``path [T, n, 2]``; for runs a, b the distance is the mean over a's points of the nearest of
    b's (paths subsampled to <= 200 points); the medoid minimises the sum over the other runs.
    """
    stride = max(1, path.shape[0] // 200)
    pts_all = path[::stride]
    ok = []
    for m in member.unique().tolist():  # per learner, in evaluation (not a hot path)
        runs = torch.nonzero(member == m).flatten()
        pts = pts_all[:, runs].transpose(0, 1)  # [S, T, 2]
        S, T, _ = pts.shape
        a = pts.unsqueeze(1).expand(S, S, T, 2).reshape(S * S, T, 2)
        b = pts.unsqueeze(0).expand(S, S, T, 2).reshape(S * S, T, 2)
        nn = torch.cdist(a, b).amin(-1).mean(-1).reshape(S, S)  # run a -> run b
        medoid = torch.argmin(nn.sum(-1))
        ok.append((nn[:, medoid] < tol).float())
    return float(torch.cat(ok).mean()) if ok else 0.0


def export(run: RunDir, config: Config) -> list[Path]:
    """The HFLC of the first learner that succeeded (else learner 0): TorchScript, torch.export,
    and FLL of each behaviour, under ``policy/``."""
    from fuzzyrl.export import to_exported, to_torchscript
    from fuzzyrl.fuzzy.fll import dump_fll

    cons, ok, _ = _learned(config, load_checkpoint(run.checkpoint_path(), map_location="cpu"))
    i = int(torch.nonzero(ok).flatten()[0]) if bool(ok.any()) else 0
    learned = p1_hflc(batch_shape=(1,), initial=config.initial)
    set_learned_consequents_(learned, cons[i : i + 1])
    hflc = p1_hflc(initial=config.initial)  # unbatched, for export
    for name in hflc.behaviour_names:
        hflc.behaviours[name].consequents.copy_(learned.behaviours[name].consequents[0])
    example = torch.tensor([[1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.0]])
    out = [run.policy_path(f"hflc_learner{i}.pt"), run.policy_path(f"hflc_learner{i}.pt2")]
    to_torchscript(hflc, out[0], example=example)
    to_exported(hflc, out[1], example=example.expand(2, 8).contiguous())
    for name in hflc.behaviour_names:
        p = run.policy_path(f"{name}_learner{i}.fll")
        atomic_write_text(p, dump_fll(hflc.behaviours[name], name=name))
        out.append(p)
    return out


if __name__ == "__main__":
    import sys

    from fuzzyrl.cli import main

    sys.exit(main(["train", *sys.argv[1:]]))
