"""P3: Dogged Learning of soccer skills from demonstration, ``runs`` robots in one vectorised run.

``fuzzyrl train p3_approach`` (or ``p3_trap``, ``p3_acquire_state``, ``p3_acquire_hidden``).
Each run (seed) is one robot with its own sparse online GP, its own teacher and its own
presence schedule; all of them step together. A run is a teaching *session* of
``session_steps`` control periods (episodes restart when they end), then an evaluation of the
learner alone (teacher away, the default still there) and of the teacher alone on the same
``eval_episodes`` starts per run.

Per step: the task perceives ``x``; teacher, learner and default propose; the arbitrator picks
the most confident (:mod:`fuzzyrl.algorithms.dogged`); the platform executes it; the learner
learns the demonstrated steps; the presence schedule (or a key, ``presence.mode=keys``) decides
whether the teacher is there next step. Every step's controller and request are counted.

Resume: every ``checkpoint_every`` steps of a scheduled session, ``checkpoints/session.pt``
holds the SOGPs, the presence schedules, the worlds' and the task's state and the session's
counters (the world's random draws are keyed on its own counters, so they continue exactly);
``fuzzyrl train --resume RUN`` continues from there with ``metrics.csv`` cut to that step, and
ends as an uninterrupted run. A session taught at the keyboard (``presence.mode=keys``) and the
trap curve (``eval_after_demos``) have no mid-session checkpoint: they start again.

Results (``results.md``): evaluation success of learner and teacher, demonstrations and
teaching time per session (P3 fig 6), roughness of the executed outputs (mean squared second
difference per step, learner vs teacher on the same starts), and for the trap the success after
1, 2, ... demonstrations (``eval_after_demos``).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field

import torch
from tqdm import tqdm

from fuzzyrl.algorithms.dogged import (
    DoggedLearning,
    DoggedParams,
    KeyPresence,
    PresenceParams,
    PresenceSchedule,
    arbitrate,
    confidences,
)
from fuzzyrl.config import ConfigError, check_choice, check_memory, check_range
from fuzzyrl.envs.legged.p3_tasks import P3Task, P3TaskConfig
from fuzzyrl.envs.legged.p3_world import P3World, P3WorldConfig
from fuzzyrl.loggers import LOGGERS, check_logger
from fuzzyrl.runs import RunDir, atomic_write_text, load_checkpoint, save_checkpoint

PAPER = {  # what P3 reports (qualitative; fig 6's axes are not legible in the text we have)
    "approach": "learned with interactive correction; the learned output is smoother than the teacher's",
    "trap": "learned from only a few examples (one training session)",
    "acquire": "fails unless the Seeking/Trapping state is exposed in inputs and outputs; learned with it",
    "walk": "learned from the open-loop gait teacher; the learned output is smoother and better captures the walk",
}


@dataclass
class Config:
    """A P3 teaching session and its evaluation."""

    task: P3TaskConfig = field(default_factory=P3TaskConfig)
    """the skill (``task.name``), its teacher and outcome (fuzzyrl.envs.legged.p3_tasks)"""
    world: P3WorldConfig = field(default_factory=P3WorldConfig)
    """the skill world: control period, head, camera, trap (fuzzyrl.envs.legged.p3_world)"""
    dogged: DoggedParams = field(default_factory=DoggedParams)
    """learner, confidences, what is learned"""
    presence: PresenceParams = field(default_factory=PresenceParams)
    """when the teacher is present (schedule, or a key)"""
    runs: int = 30
    """independent robots (seeds), each with its own SOGP"""
    first_run: int = 0
    """global id of the first run (keys the world's random streams)"""
    seed: int = 0
    """world seed"""
    session_steps: int = 3600
    """control periods of the teaching session (3600 = 2 simulated minutes at 30 Hz)"""
    eval_episodes: int = 4
    """evaluation episodes per run (learner alone, then teacher alone, same starts)"""
    eval_after_demos: list[int] = field(default_factory=list)
    """trap only: instead of a schedule, demonstrate whole episodes and evaluate after these counts"""
    log_every: int = 150
    """steps between metrics rows"""
    logger: str = "none"
    """TorchRL logger that mirrors metrics.csv (fuzzyrl.loggers): 'none', 'csv' (logs/dogged/scalars/,
    exact on resume; the trap curve's step is its demonstration count), 'tensorboard', 'wandb' or 'mlflow'"""
    checkpoint_every: int = 900
    """steps between session checkpoints (resumable; scheduled presence only)"""
    plots: bool = True
    """write the PNG plots"""
    threads: int = 1
    """torch threads"""
    device: str = "cpu"
    """torch device of the learners and the simulator ('cpu', 'cuda', 'cuda:1')"""

    def __post_init__(self):
        check_range("runs", self.runs, 1, 100000)
        check_range("first_run", self.first_run, 0)
        check_range("session_steps", self.session_steps, 1, 10**8)
        check_range("eval_episodes", self.eval_episodes, 1, 10000)
        check_range("log_every", self.log_every, 1)
        check_choice("logger", self.logger, LOGGERS)
        check_range("checkpoint_every", self.checkpoint_every, 1)
        check_range("seed", self.seed, 0, 2**31 - 1)
        check_range("threads", self.threads, 1, 1024)
        if self.eval_after_demos:
            if self.task.name != "trap":
                raise ConfigError(f"eval_after_demos: only for task.name='trap', got task.name={self.task.name!r}")
            if sorted(set(self.eval_after_demos)) != list(self.eval_after_demos) or self.eval_after_demos[0] < 1:
                raise ConfigError(f"eval_after_demos: needs increasing counts >= 1, got {self.eval_after_demos}")


_TASK_STATE = ("mode", "clock", "good", "last_indicator", "_walk", "_next_mode")
"""the P3Task attributes a session checkpoint holds (the world's are its ``snapshot()``)"""
RUN_BYTES = 8 << 20
"""memory estimate per run [bytes]: its SOGP, world and records (measured 6.5 MB at the defaults)"""


def validate(config: Config) -> None:
    """The runs and the session's records fit :data:`fuzzyrl.config.MEMORY_BUDGET_BYTES`, and the
    logger's package is installed."""
    check_logger("logger", config.logger)
    check_memory("runs", config.runs, RUN_BYTES, fixed_bytes=config.session_steps * 16, what="runs")
    check_memory("session_steps", config.session_steps, 16 + 8 * min(config.runs, 8), fixed_bytes=config.runs * RUN_BYTES,
                 what="steps")


# ---------------------------------------------------------------------------------- world
def make_task(config: Config, robots: int, ids: torch.Tensor, seed_offset: int = 0):
    """A P3World of ``robots`` robots keyed by ``ids [robots]`` and the task on it."""
    world = P3World(robots, config.world, seed=config.seed + seed_offset, robot_ids=ids, device=config.device)
    task = P3Task(world, config.task)
    task.reset()
    return task


def roughness(actions: torch.Tensor, alive: torch.Tensor) -> torch.Tensor:
    """Mean squared second difference per robot: ``actions [T, N, O]``, ``alive [T, N]`` bool
    (steps inside the robot's episode) -> ``[N]`` (NaN without three live steps)."""
    d2 = actions[2:] - 2 * actions[1:-1] + actions[:-2]  # [T-2, N, O]
    ok = (alive[2:] & alive[1:-1] & alive[:-2]).unsqueeze(-1)
    sq = (d2.pow(2) * ok).sum((0, 2))
    n = ok.sum((0, 2)).clamp_min(1)
    return torch.where(ok.sum((0, 2)) > 0, sq / n, torch.full_like(sq, math.nan))


def smooth_dims(task) -> int:
    """Outputs whose smoothness is measured: the motion outputs (not the indicator or state)."""
    return {"approach": 4, "trap": 3, "acquire": 5, "walk": 12}[task.config.name]


# ---------------------------------------------------------------------------------- train
def train(config: Config, run: RunDir) -> dict:
    P = config.runs
    ids = torch.arange(config.first_run, config.first_run + P)
    task = make_task(config, P, ids)
    dl = DoggedLearning(task.input_dim, task.output_dim, P, config.dogged, device=config.device)
    if config.eval_after_demos:
        return train_trap_curve(config, run, task, dl)
    keys = config.presence.mode == "keys"
    pres = KeyPresence(P, config.presence) if keys else PresenceSchedule(P, config.presence, device=config.device)
    counts = torch.zeros(P, 3, dtype=torch.long)
    requests = torch.zeros(P, dtype=torch.long)
    episodes = torch.zeros(P, dtype=torch.long)
    successes = torch.zeros(P, dtype=torch.long)
    teach_curve = []  # (minutes, teacher seconds per run [P])
    strip = torch.zeros(config.session_steps, min(P, 8), dtype=torch.int8)  # who controlled, runs 0..7
    strip_req = torch.zeros(config.session_steps, min(P, 8), dtype=torch.bool)
    start, elapsed = 0, 0.0
    ck = run.checkpoint_path("session")
    metrics = run.metrics(logger=config.logger, exp_name="dogged")
    if ck.is_file() and not keys:  # resume: the session's state at its last checkpoint
        state = load_checkpoint(ck, map_location=config.device)
        start, elapsed = state["step"], state["wall_s"]
        dl.learner.load_state_dict(state["learner"])
        pres.load_state_dict(state["presence"])
        task.world.restore(state["world"])
        for k, v in state["task"].items():
            setattr(task, k, v.clone())
        counts, requests, episodes, successes = (state[k] for k in ("counts", "requests", "episodes", "successes"))
        strip, strip_req = state["strip"], state["strip_req"]
        teach_curve = list(zip(state["curve_minutes"], state["curve_used"].unbind(0)))
        metrics.truncate(lambda row: int(row["step"]) <= start)
        print(f"resumed from step {start}")
    else:  # a fresh start (also after a kill before the first checkpoint)
        metrics.reset()
    dt = config.world.dt
    t0 = time.time() - elapsed
    bar = tqdm(range(start, config.session_steps), desc=f"P3 {config.task.name}", unit="step", mininterval=2.0,
               disable=keys, initial=start, total=config.session_steps)
    t = start - 1
    for t in bar:
        # ALGO LOGIC: perceive, propose, arbitrate, execute, learn
        x = task.observe()
        teacher, default = task.teacher(), task.default()
        rec = dl.step(x, teacher=teacher, present=pres.present, default=default)
        err = task.errant(rec.action, teacher, config.presence.correct_threshold)
        task.apply(rec.action)
        done, success = task.outcome()
        pres.update(rec.request, err)
        # bookkeeping
        counts += torch.nn.functional.one_hot(rec.source, 3)
        requests += rec.request.long()
        episodes += done.long()
        successes += success.long()
        strip[t], strip_req[t] = rec.source[: strip.shape[1]].to(torch.int8), rec.request[: strip.shape[1]]
        if bool(done.any()):
            task.reset(done)
        if (t + 1) % config.log_every == 0 or t + 1 == config.session_steps:
            teach_curve.append(((t + 1) * dt / 60, pres.used.double() * dt))
            row = dict(step=t + 1, session_minutes=(t + 1) * dt / 60,
                       teacher_seconds=float(pres.used.double().mean() * dt),
                       demos=float(pres.demos.double().mean()), requests=float(requests.double().mean()),
                       teacher_frac=float(counts[:, 0].sum() / counts.sum()),
                       learner_frac=float(counts[:, 1].sum() / counts.sum()),
                       default_frac=float(counts[:, 2].sum() / counts.sum()),
                       stored=float(dl.learner.count.double().mean()), episodes=float(episodes.double().mean()),
                       successes=float(successes.double().mean()))
            metrics.write(row)
            bar.set_postfix(teach=f"{row['teacher_seconds']:.0f}s", learner=f"{row['learner_frac']:.2f}")
        if not keys and (t + 1) % config.checkpoint_every == 0 and t + 1 < config.session_steps:
            save_checkpoint(ck, {
                "step": t + 1, "wall_s": time.time() - t0, "learner": dl.learner.state_dict(),
                "presence": pres.state_dict(), "world": task.world.snapshot(),
                "task": {k: getattr(task, k) for k in _TASK_STATE if hasattr(task, k)},
                "counts": counts, "requests": requests, "episodes": episodes, "successes": successes,
                "strip": strip, "strip_req": strip_req, "curve_minutes": [m for m, _ in teach_curve],
                "curve_used": torch.stack([u for _, u in teach_curve]) if teach_curve else torch.zeros(0, P)})
        if keys and pres.quit:
            break
    bar.close()
    metrics.close()
    if keys:
        pres.close()
    steps = t + 1
    session_s = time.time() - t0
    save_checkpoint(run.checkpoint_path(), {"learner": dl.learner.state_dict(), "presence": pres.state_dict(),
                                            "steps": steps})
    dl.frozen = True
    ev_l = evaluate(config, dl, learner=True)
    ev_t = evaluate(config, dl, learner=False)
    summary = {
        "task": config.task.name, "expose_state": config.task.expose_state, "runs": P, "session_steps": steps,
        "session_minutes": steps * dt / 60, "wall_seconds_session": session_s,
        "teacher_seconds": _stats((pres.used.double() * dt).tolist()),
        "demonstrations": _stats(pres.demos.double().tolist()),
        "requests": _stats(requests.double().tolist()),
        "control_fractions": {n: float(counts[:, i].sum() / counts.sum()) for i, n in enumerate(("teacher", "learner", "default"))},
        "session_episodes": _stats(episodes.double().tolist()), "session_successes": _stats(successes.double().tolist()),
        "stored_points": _stats(dl.learner.count.double().tolist()),
        "eval_learner": ev_l, "eval_teacher": ev_t, "paper": PAPER[config.task.name],
        "params": asdict(config.dogged),
    }
    _write(run, config, summary)
    if config.plots:
        plot_session(run, config, teach_curve, strip[:steps], strip_req[:steps])
    return {k: v for k, v in summary.items() if k not in ("params",)}


def train_trap_curve(config: Config, run: RunDir, task, dl: DoggedLearning) -> dict:
    """The trap taught one whole demonstrated episode at a time; the learner evaluated (alone)
    after each count in ``eval_after_demos``."""
    P, T = config.runs, config.task.max_steps
    present = torch.ones(P, dtype=torch.bool)
    curve, k = [], 0
    metrics = run.metrics(logger=config.logger, exp_name="dogged", step="demos")
    metrics.reset()  # no checkpoint before the end: a resumed run starts again
    t0 = time.time()
    for target in config.eval_after_demos:
        while k < target:
            for _ in range(T):
                x = task.observe()
                rec = dl.step(x, teacher=task.teacher(), present=present, default=task.default())
                task.apply(rec.action)
                done, _ = task.outcome()
                if bool(done.any()):
                    task.reset(done)
            k += 1
        dl.frozen = True
        ev = evaluate(config, dl, learner=True)
        dl.frozen = False
        curve.append({"demos": k, **ev})
        metrics.write(dict(demos=k, success=ev["success"]["mean"], stored=float(dl.learner.count.double().mean())))
    metrics.close()
    ev_t = evaluate(config, dl, learner=False)
    need = [next((c["demos"] for c in curve if c["per_run_success"][i] >= 1.0), None) for i in range(P)]
    summary = {
        "task": "trap", "runs": P, "curve": [{k2: v for k2, v in c.items() if k2 != "per_run_success"} for c in curve],
        "demos_to_learn": _stats([n for n in need if n is not None]),
        "learned_runs": sum(n is not None for n in need),
        "teacher_seconds_per_demo": T * config.world.dt, "wall_seconds": time.time() - t0,
        "eval_teacher": ev_t, "eval_learner": curve[-1], "paper": PAPER["trap"], "params": asdict(config.dogged),
    }
    _write(run, config, summary)
    return {k2: v for k2, v in summary.items() if k2 != "params"}


# ---------------------------------------------------------------------------------- evaluation
@torch.no_grad()
def evaluate(config: Config, dl: DoggedLearning, *, learner: bool) -> dict:
    """``eval_episodes`` fresh episodes per run (the same starts for learner and teacher):
    ``learner``: the frozen learner with the default (teacher away); else the teacher alone."""
    P, M = config.runs, config.eval_episodes
    ids = (torch.arange(config.first_run, config.first_run + P).unsqueeze(1) * M + torch.arange(M)).reshape(-1)
    task = make_task(config, P * M, ids, seed_offset=7919)
    N, T = P * M, config.task.max_steps
    O = smooth_dims(task)
    acts = torch.zeros(T, N, O)
    alive_t = torch.zeros(T, N, dtype=torch.bool)
    alive = torch.ones(N, dtype=torch.bool)
    success = torch.zeros(N, dtype=torch.bool)
    length = torch.full((N,), T)
    counts = torch.zeros(N, 3, dtype=torch.long)
    requests = torch.zeros(N, dtype=torch.long)
    absent = torch.zeros(N, dtype=torch.bool)
    for t in range(T):
        x = task.observe()
        teacher, default = task.teacher(), task.default()
        if learner:
            la, lc = dl.learner.propose_many(x.view(P, M, -1))
            outs = torch.stack([teacher, la.reshape(N, -1), default], 1)
            a, src, req = arbitrate(outs, confidences(absent, lc.reshape(N), dl.params.default_confidence))
        else:
            a, src, req = teacher, torch.zeros(N, dtype=torch.long), torch.zeros(N, dtype=torch.bool)
        task.apply(a)
        done, succ = task.outcome()
        acts[t], alive_t[t] = a[:, :O], alive
        counts += torch.nn.functional.one_hot(src, 3) * alive.unsqueeze(1)
        requests += (req & alive).long()
        first = done & alive
        success |= first & succ
        length = torch.where(first, torch.full_like(length, t + 1), length)
        alive &= ~done
        if not bool(alive.any()):
            break
    rough = roughness(acts[: t + 1], alive_t[: t + 1])
    per_run = success.view(P, M).double().mean(1)
    extra = {"tracking": _stats(task.world.tracking().tolist())} if config.task.name == "walk" else {}
    return {**extra, "who": "learner" if learner else "teacher", "episodes": N,
            "success": _stats(per_run.tolist()), "success_rate": float(success.double().mean()),
            "steps_to_success": _stats(length[success].double().tolist()),
            "roughness": _stats(rough[~rough.isnan()].tolist()),
            "control_fractions": {n: float(counts[:, i].sum() / counts.sum().clamp_min(1))
                                  for i, n in enumerate(("teacher", "learner", "default"))},
            "requests_per_episode": float(requests.double().mean()),
            "per_run_success": per_run.tolist()}


# ---------------------------------------------------------------------------------- results
def _stats(values: list[float]) -> dict:
    if not values:
        return {"n": 0, "mean": None, "sd": None}
    v = torch.tensor(values, dtype=torch.float64)
    return {"n": len(values), "mean": float(v.mean()), "sd": float(v.std()) if len(values) > 1 else 0.0}


def _fmt(s: dict, digits: int = 2) -> str:
    return "-" if not s["n"] else f"{s['mean']:.{digits}f} ± {s['sd']:.{digits}f} (n={s['n']})"


def results_table(config: Config, s: dict) -> str:
    name = config.task.name + ("" if config.task.name != "acquire" else f", state {'exposed' if config.task.expose_state else 'hidden'}")
    lines = [f"# P3 Dogged Learning: {name}, {config.runs} runs", "", f"P3: {s['paper']}", "",
             "| quantity | fuzzyrl mean ± sd (n) |", "|---|---|"]
    if "curve" in s:
        for c in s["curve"]:
            lines.append(f"| learner success after {c['demos']} demonstration(s) | {_fmt(c['success'])} |")
        lines += [f"| demonstrations until every eval episode succeeds | {_fmt(s['demos_to_learn'])}; "
                  f"{s['learned_runs']} of {config.runs} runs |",
                  f"| teacher success | {_fmt(s['eval_teacher']['success'])} |",
                  f"| roughness (mean sq. 2nd difference), learner / teacher | "
                  f"{_fmt(s['eval_learner']['roughness'], 5)} / {_fmt(s['eval_teacher']['roughness'], 5)} |"]
        return "\n".join(lines) + "\n"
    el, et = s["eval_learner"], s["eval_teacher"]
    lines += [f"| session [simulated min] | {s['session_minutes']:.2f} |",
              f"| teaching time per session [s] (P3 fig 6) | {_fmt(s['teacher_seconds'], 1)} |",
              f"| demonstrations per session | {_fmt(s['demonstrations'], 1)} |",
              f"| learner requests (steps) | {_fmt(s['requests'], 0)} |",
              "| control, teacher / learner / default | " + " / ".join(f"{v:.2f}" for v in s["control_fractions"].values()) + " |",
              f"| learner success (alone, {config.eval_episodes} episodes per run) | {_fmt(el['success'])} |",
              f"| teacher success (same starts) | {_fmt(et['success'])} |",
              f"| roughness, learner / teacher | {_fmt(el['roughness'], 5)} / {_fmt(et['roughness'], 5)} |",
              *([f"| walk tracking error, learner / teacher | {_fmt(el['tracking'], 3)} / {_fmt(et['tracking'], 3)} |"]
                if "tracking" in el else []),
              f"| eval control learner / default | {el['control_fractions']['learner']:.2f} / {el['control_fractions']['default']:.2f} |"]
    return "\n".join(lines) + "\n"


def _write(run: RunDir, config: Config, summary: dict) -> None:
    atomic_write_text(run.path / "results.json", json.dumps(summary, indent=1, default=float))
    atomic_write_text(run.path / "results.md", results_table(config, summary))


def plot_session(run: RunDir, config: Config, curve, strip, strip_req) -> None:
    """P3 fig 6 (teaching time over the session) and who controlled each step (P3's ear LEDs:
    red teacher, blue learner, green default; requests marked)."""
    from fuzzyrl.plots import _pyplot, save_figure

    plt = _pyplot()
    x = [c[0] for c in curve]
    y = torch.stack([c[1] for c in curve]).numpy()  # [rows, P]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(x, y, color="tab:gray", lw=0.6, alpha=0.6)
    ax.plot(x, y.mean(1), color="tab:red", lw=2, label="mean over runs")
    ax.set_xlabel("session time [simulated min]")
    ax.set_ylabel("total teaching time [s]")
    ax.set_title(f"teaching profile, {config.task.name} (P3 fig 6)")
    ax.legend()
    save_figure(fig, run.plot_path("teaching_profile.png"))
    import numpy as np
    from matplotlib.colors import ListedColormap

    fig, ax = plt.subplots(figsize=(8, 2.6))
    ax.imshow(strip.numpy().T.astype(np.int16), aspect="auto", interpolation="nearest",
              cmap=ListedColormap(["tab:red", "tab:blue", "tab:green"]), vmin=0, vmax=2,
              extent=(0, strip.shape[0] * config.world.dt, strip.shape[1] - 0.5, -0.5))
    tt, rr = strip_req.nonzero(as_tuple=True)
    ax.plot(tt.numpy() * config.world.dt, rr.numpy(), "k|", ms=6, label="demonstration requested")
    ax.set_xlabel("session time [s]")
    ax.set_ylabel("run")
    ax.set_title("controller per step: red teacher, blue learner, green default")
    if len(tt):
        ax.legend(loc="upper right", fontsize=7)
    save_figure(fig, run.plot_path("control_strip.png"))


if __name__ == "__main__":
    import sys

    from fuzzyrl.cli import main

    sys.exit(main(["train", *sys.argv[1:]]))
