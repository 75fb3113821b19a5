"""P2: robots that learn to plan over soccer behaviours with Q(lambda), bootstrapped by teaching.

``learners`` independent Q-tables (seeds), each with its own fields, go through P2's protocol in
one vectorised run (``fuzzyrl train p2_teaching``):

1. teaching: 5 lessons, one per play; the teacher picks the behaviour at every decision; at the
   end of each lesson, off-line Q-learning on its decisions (:func:`fuzzyrl.td.q_learning_replay`);
2. 30 greedy demonstration trials (6 per play);
3. 30 autonomous episodes (6 rounds of play1..play5), epsilon-greedy, on-line Q(lambda) at
   every feature-state change (:class:`fuzzyrl.tabular_q.TabularQ`);
4. 30 greedy trials.

The learner steps the TorchRL env ``SoccerEnv(level="behaviour")`` through TensorDict policies
(:func:`fuzzyrl.policies.make_q_policy`): one env step is one decision, a behaviour run until the
feature state changes. Lessons run side by side (the teacher does not read Q), and so do the
trials of phases 2 and 4 (Q is frozen): learner p's trial j is field ``p * trials + j``.

Metrics go to ``metrics.csv`` through :class:`fuzzyrl.runs.MetricsWriter`, one row per unit,
which a resumed run cuts to its checkpoint; ``logger=csv`` (or another TorchRL logger) mirrors
them, their step the unit (:mod:`fuzzyrl.loggers`: TorchRL's ``CSVLogger`` only appends, so its
files are rebuilt from ``metrics.csv`` on resume and hold no duplicated rows). Checkpoints are
written after every unit (teaching, each demonstration block, each autonomous episode); each
unit reseeds the simulator and exploration from (seed, unit), so a resumed run ends with the
same tables and results as an uninterrupted one.

``fuzzyrl teach`` (:mod:`.teach`): a person teaches at the terminal (the field drawn as text, one
key per behaviour); the lessons are saved to a JSON file that ``lessons=FILE`` replays for every
learner (:func:`read_lessons`).
Choices where P2 is silent are marked (choice) in :class:`Config`.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from torch import nn
from tqdm import tqdm

from fuzzyrl.config import ConfigError, check_choice, check_memory, check_range
from fuzzyrl.envs.legged.config import RewardConfig
from fuzzyrl.loggers import LOGGERS, check_logger
from fuzzyrl.runs import RunDir, atomic_write_text, load_checkpoint, save_checkpoint
from fuzzyrl.tabular_q import QLambdaParams, TabularQ
from fuzzyrl.td import greedy, q_learning_replay

PLAYS = ("play1", "play2", "play3", "play4", "play5")
NAMES = ("FB", "CB", "AG", "KB", "DB")  # P2's behaviours, the env's action order
S, A = 16, 5
LESSON_FORMAT = "fuzzyrl-p2-lessons"


def _default_rewards() -> RewardConfig:
    return RewardConfig(goal=10.0, own_goal=-10.0, distance=1.0, angle=0.1, dense="progress", step=-0.005)


@dataclass
class Config:
    """P2's four-phase protocol; the learner's parameters are ``learner``."""

    learners: int = 30
    """independent learners (seeds) going through the whole protocol side by side"""
    seed: int = 0
    """base seed (simulator noise, starts, exploration)"""
    learner: QLambdaParams = field(default_factory=QLambdaParams)
    """Q(lambda) parameters (P2: alpha 0.1, eps 0.01, lam 0.9, gamma 0.9); ``learner.lam=0`` is one-step Q"""
    teaching: bool = True
    """run phase 1 (False: the no-teaching ablation, phase 3 from zero Q)"""
    lessons: str = ""
    """a lesson file from ``teach_main`` to replay instead of the scripted teacher (every learner gets its decisions)"""
    teacher: list[int] = field(default_factory=lambda: [0] * 8 + [1, 1, 1, 1, 2, 2, 2, 3])
    """scripted coach: behaviour per feature state 8 p1 + 4 p2 + 2 p3 + p4 (0 FB 1 CB 2 AG 3 KB 4 DB):
    ball unseen FB, seen but far CB, near AG, near + behind + aligned KB (choice)"""
    teacher_mistakes: float = 0.0
    """probability the coach picks a uniformly random behaviour instead (P2: a teacher may err) (choice)"""
    replay_sweeps: int = 1
    """passes of off-line Q-learning over a lesson at its end (choice)"""
    replay_backward: bool = False
    """replay a lesson last decision first (carries the goal reward back in one sweep) (choice)"""
    trials_per_play: int = 6
    """trials per play in phases 2 and 4, and rounds of phase 3 (P2: 6)"""
    max_steps: int = 2000
    """episode limit in primitive steps (P2: 2000)"""
    fail_steps: int = 1500
    """a trial not scored within this many steps is a failure (P2 fig 17: 1500)"""
    smdp_discount: bool = False
    """discount by gamma^k over a decision's k primitive steps (False: gamma per decision, P2's
    update once per feature-state change) (choice)"""
    rewards: RewardConfig = field(default_factory=_default_rewards)
    """task reward (goal, monitor) and dense sub-task terms (robot-ball distance from the monitor,
    on-board ball bearing), as progress per step, plus a per-step cost so faster scoring pays (choice)"""
    behaviour_max_steps: int = 100
    """a decision ends after this many primitive steps even if the feature state holds"""
    noise: bool = True
    """motion, kick and perception noise"""
    q_states: list[int] = field(default_factory=list)
    """the two feature states of the Q-value plot (fig 13); empty: the two whose taught greedy choice was overtaken most often"""
    stop_after: int = 0
    """(testing) stop after this many checkpointed units, as a killed run would; 0 = run to the end"""
    plots: bool = True
    """write the PNG plots"""
    logger: str = "none"
    """TorchRL logger that mirrors metrics.csv, step = unit (fuzzyrl.loggers): 'none', 'csv'
    (logs/q_teaching/scalars/, exact on resume), 'tensorboard', 'wandb' or 'mlflow'"""
    threads: int = 1
    """torch threads"""
    device: str = "cpu"
    """torch / simulator device"""

    def __post_init__(self):
        check_range("learners", self.learners, 1)
        check_range("seed", self.seed, 0, 2**31 - 1)
        if len(self.teacher) != S or any(not 0 <= int(a) < A for a in self.teacher):
            raise ConfigError(f"teacher: needs {S} behaviour ids in [0, {A - 1}], got {self.teacher}")
        check_range("teacher_mistakes", self.teacher_mistakes, 0.0, 1.0)
        check_range("replay_sweeps", self.replay_sweeps, 1, 1000)
        check_range("trials_per_play", self.trials_per_play, 1, 1000)
        check_range("max_steps", self.max_steps, 1, 10**7)
        check_range("fail_steps", self.fail_steps, 1, self.max_steps)
        check_range("behaviour_max_steps", self.behaviour_max_steps, 1, 10**6)
        for s in self.q_states:
            check_range("q_states[]", s, 0, S - 1)
        check_range("stop_after", self.stop_after, 0)
        check_choice("logger", self.logger, LOGGERS)
        check_range("threads", self.threads, 1, 1024)

    def world(self):
        from fuzzyrl.envs.legged import p2_config

        return p2_config(rewards=self.rewards, max_steps=self.max_steps, noise=self.noise,
                         behaviour_max_steps=self.behaviour_max_steps, seed=self.seed)

    def fingerprint(self) -> dict:
        """What a lesson depends on: its file must come from a world with these values."""
        return {"field": "p2", "max_steps": self.max_steps, "behaviour_max_steps": self.behaviour_max_steps,
                "rewards": asdict(self.rewards), "behaviours": list(NAMES), "plays": list(PLAYS)}


PATH_KEYS = ("lessons",)
"""keys holding files (a relative lesson file is found beside the preset)"""
LEARNER_BYTES = 256 << 10
"""memory estimate per learner [bytes]: its Q table and records, and its 5 x trials_per_play
fields (measured about 35 kB at the defaults)"""


def validate(config: Config) -> None:
    """Everything the run will need, checked before it starts: the lesson file (if any) reads and
    fits the world, the learners fit :data:`fuzzyrl.config.MEMORY_BUDGET_BYTES`, and the logger's
    package is installed."""
    check_logger("logger", config.logger)
    check_memory("learners", config.learners, LEARNER_BYTES * config.trials_per_play / 6, what="learners")
    check_memory("trials_per_play", config.trials_per_play, config.learners * LEARNER_BYTES / 6, what="trials")
    if config.lessons:
        try:
            read_lessons(config.lessons, config)
        except LessonError as err:
            raise ConfigError(f"lessons: {err}") from None


# ---------------------------------------------------------------------------------- env, policies
def make_env(config: Config, starts: list[str]):
    from fuzzyrl.envs import SoccerEnv

    world = config.world()
    return SoccerEnv(world, num_envs=len(starts) * world.robots_per_field, level="behaviour", start=starts,
                     monitor=True, device=config.device)


class FieldTable(nn.Module):
    """Action values of N = P * B fields from P tables: field i belongs to learner i // B."""

    def __init__(self, table: TabularQ, per: int):
        super().__init__()
        self.table, self.per = table, per

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return self.table(s.view(-1, self.per)).reshape(s.shape[0], -1)


class Teacher(nn.Module):
    """The scripted coach: a behaviour per feature state, with an optional error rate."""

    def __init__(self, table: list[int], mistakes: float = 0.0, rng=None):
        super().__init__()
        self.register_buffer("table", torch.tensor(table, dtype=torch.long))
        self.mistakes, self.rng = mistakes, rng

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        a = self.table[s.squeeze(-1)]  # feature_state [N, 1] -> behaviour [N]
        if self.mistakes > 0:
            u = self.rng.uniform((2,)).view(-1, 2)
            a = torch.where(u[:, 0] < self.mistakes, (u[:, 1] * A).long().clamp_max(A - 1), a)
        return a


def _seed(config: Config, unit: int) -> int:
    return (config.seed * 1_000_003 + unit * 7919 + 17) % 2**31


def run_episodes(env, policy, config: Config, unit: int, learner: TabularQ | None = None, online: bool = False):
    """Reset every field, run ``policy`` until all episodes end; optionally learn on-line.

    Returns per-field ``steps``, ``reward`` (sum over the episode), ``scored`` (bool) and the
    decision records ``s, a, r, s1, done, k, valid`` (``[N, T]``, for off-line replay).
    """
    env.set_seed(_seed(config, unit))
    td = env.reset()
    N = td.batch_size[0]
    steps = torch.zeros(N, dtype=torch.long)
    reward = torch.zeros(N, dtype=torch.float64)
    active = torch.ones(N, dtype=torch.bool)
    rec = []
    while bool(active.any()):
        td = policy(td)
        s, a = td["feature_state"].squeeze(-1), td["action"]
        greedy_taken = None
        if online and learner.watkins:
            greedy_taken = td["action_value"].gather(-1, a.unsqueeze(-1)).squeeze(-1) == td["action_value"].amax(-1)
        nxt = env.step(td)["next"]
        k = nxt["steps"].squeeze(-1)
        r, s1 = nxt["reward"].squeeze(-1), nxt["feature_state"].squeeze(-1)
        term, trunc = nxt["terminated"].squeeze(-1), nxt["truncated"].squeeze(-1)
        if online:  # P2: Q(lambda) update at each feature-state change
            learner.update(s, a, r, s1, term, k if config.smdp_discount else 1, greedy_taken=greedy_taken,
                           truncated=trunc, mask=active, check=False)
        else:
            rec.append(torch.stack([s, a, s1, term.long(), k, active.long()], 1))
            rec.append(r.double().unsqueeze(1))
        steps += torch.where(active, k, 0)
        reward += torch.where(active, r.double(), 0.0)
        active = active & ~nxt["done"].squeeze(-1)
        td = nxt
    out = {"steps": steps, "reward": reward, "scored": td["terminated"].squeeze(-1).clone()}
    if rec:
        ints = torch.stack(rec[0::2], 1)  # [N, T, 6]
        out.update(s=ints[..., 0], a=ints[..., 1], s1=ints[..., 2], done=ints[..., 3].bool(), k=ints[..., 4],
                   valid=ints[..., 5].bool(), r=torch.cat(rec[1::2], 1))
    return out


# ---------------------------------------------------------------------------------- lessons
class LessonError(ValueError):
    """A lesson file is malformed or was recorded in another world."""


def read_lessons(path: str | Path, config: Config) -> list[dict]:
    """The lessons of a file written by :func:`teach_main`, checked against ``config``'s world."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise LessonError(f"lesson file not found: {path}") from None
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError, ValueError) as err:
        raise LessonError(f"{path}: not a lesson file (invalid JSON: {' '.join(str(err).split())[:200]})") from None
    except OSError as err:
        raise LessonError(f"{path}: cannot read the lesson file ({err.strerror})") from None
    if not isinstance(data, dict) or data.get("format") != LESSON_FORMAT:
        raise LessonError(f"{path}: not a lesson file (no 'format': '{LESSON_FORMAT}')")
    want = config.fingerprint()
    got = data.get("world", {})
    diff = sorted(k for k in want if got.get(k) != want[k])
    if diff:
        raise LessonError(f"{path}: recorded in another world; differs in {', '.join(diff)} "
                          f"(file: {[got.get(k) for k in diff]}, config: {[want[k] for k in diff]})")
    lessons = data.get("lessons")
    if not isinstance(lessons, list) or not lessons:
        raise LessonError(f"{path}: 'lessons' must be a non-empty list")
    for i, lesson in enumerate(lessons):
        dec = lesson.get("decisions") if isinstance(lesson, dict) else None
        if not isinstance(dec, list) or not dec:
            raise LessonError(f"{path}: lesson {i}: 'decisions' must be a non-empty list")
        for j, d in enumerate(dec):
            ok = (isinstance(d, list) and len(d) == 6
                  and all(isinstance(x, int) and not isinstance(x, bool) for x in (d[0], d[1], d[3], d[4], d[5]))
                  and isinstance(d[2], (int, float)) and not isinstance(d[2], bool) and math.isfinite(d[2])
                  and 0 <= d[0] < S and 0 <= d[1] < A and 0 <= d[3] < S and d[4] in (0, 1) and 0 <= d[5] <= 10**7)
            if not ok:
                raise LessonError(f"{path}: lesson {i}, decision {j}: expected [s 0..15, a 0..4, finite reward, "
                                  f"s_next 0..15, done 0/1, steps 0..10^7] (integers but the reward), got {d!r}")
    return lessons


def lesson_tensors(lesson: dict, P: int) -> dict:
    """A file lesson as ``[P, T]`` decision tensors (the same decisions for every learner)."""
    d = torch.tensor([x[:2] + x[3:] for x in lesson["decisions"]], dtype=torch.long)
    r = torch.tensor([x[2] for x in lesson["decisions"]], dtype=torch.float64)
    e = lambda x: x.unsqueeze(0).expand(P, -1).contiguous()  # noqa: E731
    return dict(s=e(d[:, 0]), a=e(d[:, 1]), s1=e(d[:, 2]), done=e(d[:, 3].bool()), k=e(d[:, 4].clamp_min(1)),
                r=e(r), valid=e(torch.ones_like(d[:, 0], dtype=torch.bool)))


# ---------------------------------------------------------------------------------- train
def train(config: Config, run: RunDir) -> dict:
    from tensordict.nn import TensorDictModule

    from fuzzyrl.policies import make_q_policy
    from fuzzyrl.rng import KeyedRNG

    P, B, nplay = config.learners, config.trials_per_play, len(PLAYS)
    lesson_files = read_lessons(config.lessons, config) if config.lessons else None  # before touching the run
    learner = TabularQ.from_params(P, S, A, config.learner, dtype=torch.float32, device=config.device)
    members = torch.arange(P)
    E = nplay * B  # autonomous episodes (and trials per demonstration block)
    rec = {"lesson_steps": torch.zeros(P, nplay, dtype=torch.long), "lesson_scored": torch.zeros(P, nplay, dtype=torch.bool),
           "q_hist": torch.zeros(nplay + E, P, S, A), "policy_changes": torch.zeros(P, E, dtype=torch.long)}
    for ph in ("before", "online", "after"):
        rec[f"{ph}_steps"] = torch.zeros(P, E, dtype=torch.long)
        rec[f"{ph}_reward"] = torch.zeros(P, E, dtype=torch.float64)
        rec[f"{ph}_scored"] = torch.zeros(P, E, dtype=torch.bool)
    unit = 0
    ck = run.checkpoint_path()
    metrics = run.metrics(logger=config.logger, exp_name="q_teaching", step="unit", skip=("episode",))
    if ck.is_file():  # resume
        state = load_checkpoint(ck, map_location=config.device)
        learner.load_state_dict(state["learner"])
        rec, unit = state["records"], state["unit"]
        metrics.truncate(lambda row: int(row["unit"]) <= unit)
        print(f"resumed after unit {unit}")
    else:  # a fresh start (also after a kill before the first checkpoint)
        metrics.reset()
    units = 3 + E
    bar = tqdm(total=units, initial=unit, desc="P2 protocol", unit="unit", mininterval=2.0)

    def done_unit(row: dict) -> bool:
        nonlocal unit
        unit += 1
        metrics.write({"unit": unit, **row})  # the row first: a kill before the checkpoint loses it on resume
        save_checkpoint(ck, {"unit": unit, "learner": learner.state_dict(), "records": rec})
        bar.update(1)
        return config.stop_after and unit >= config.stop_after

    # (trial j of a block of E trials plays PLAYS[j // B]; phase 3 episode i plays PLAYS[i % 5])
    demo_starts = [PLAYS[j // B] for _ in range(P) for j in range(E)]
    # --- phase 1: teaching, 5 lessons side by side, off-line Q-learning at the end of each
    if unit < 1:
        if config.teaching:
            if lesson_files is None:
                env = make_env(config, [p for _ in range(P) for p in PLAYS])
                rng = KeyedRNG(_seed(config, 0), torch.arange(P * nplay))
                teacher = TensorDictModule(Teacher(config.teacher, config.teacher_mistakes, rng),
                                           in_keys=["feature_state"], out_keys=["action"])
                out = run_episodes(env, teacher, config, 0)
                lessons = [{k: v.view(P, nplay, *v.shape[1:])[:, j] for k, v in out.items()} for j in range(nplay)]
            else:
                lessons = [lesson_tensors(lesson, P) for lesson in lesson_files]
            for j, les in enumerate(lessons):  # lesson j ends: off-line Q-learning on its decisions
                q_learning_replay(learner.q, les["s"], les["a"], les["r"].float(), les["s1"], les["done"],
                                  config.learner.alpha, config.learner.gamma,
                                  les["k"].clamp_min(1) if config.smdp_discount else 1, mask=les["valid"],
                                  sweeps=config.replay_sweeps, backward=config.replay_backward, inplace=True)
                rec["q_hist"][min(j, nplay - 1):nplay] = learner.q  # Q after lesson j (fig 13)
                if j < nplay and "steps" in les:
                    rec["lesson_steps"][:, j], rec["lesson_scored"][:, j] = les["steps"], les["scored"]
        if done_unit(dict(phase="teach", episode=0, play="all", reward=0.0,
                          steps=float(rec["lesson_steps"].float().mean()), scored=float(rec["lesson_scored"].float().mean()),
                          policy_changes=0.0)):
            return {"stopped_after_unit": unit}
    # --- phases 2 and 4: greedy trials, Q frozen, all trials of all learners side by side
    def demo(phase: str, u: int) -> dict:
        env = make_env(config, demo_starts)
        policy = make_q_policy(FieldTable(learner, E), env.action_spec_unbatched, in_key="feature_state")
        out = run_episodes(env, policy, config, u)
        for k in ("steps", "reward", "scored"):
            rec[f"{phase}_{k}"] = out[k].view(P, E)
        return dict(phase=phase, episode=0, play="all", reward=float(out["reward"].mean()),
                    steps=float(out["steps"].float().mean()), scored=float(out["scored"].float().mean()), policy_changes=0.0)

    if unit < 2 and done_unit(demo("before", 1)):
        return {"stopped_after_unit": unit}
    # --- phase 3: autonomous learning, 6 rounds of play1..play5, epsilon-greedy, on-line Q(lambda)
    env = None
    for i in range(E):
        if unit >= 2 + i + 1:
            continue
        play = PLAYS[i % nplay]
        if env is None:
            env = make_env(config, [play] * P)
        env.start = play
        rng = KeyedRNG(_seed(config, 2 + i), members)
        policy = make_q_policy(FieldTable(learner, 1), env.action_spec_unbatched, eps=config.learner.eps, rng=rng,
                               in_key="feature_state")
        before = greedy(learner.q)
        learner.reset_traces()
        out = run_episodes(env, policy, config, 2 + i, learner=learner, online=True)
        rec["online_steps"][:, i], rec["online_reward"][:, i], rec["online_scored"][:, i] = (
            out["steps"], out["reward"], out["scored"])
        rec["policy_changes"][:, i] = (greedy(learner.q) != before).sum(-1)
        rec["q_hist"][nplay + i] = learner.q
        row = dict(phase="online", episode=i + 1, play=play, reward=float(out["reward"].mean()),
                   steps=float(out["steps"].float().mean()), scored=float(out["scored"].float().mean()),
                   policy_changes=float(rec["policy_changes"][:, i].float().mean()))
        bar.set_postfix(ep=i + 1, steps=f"{row['steps']:.0f}", scored=f"{row['scored']:.2f}")
        if done_unit(row):
            return {"stopped_after_unit": unit}
    if unit < units:
        done_unit(demo("after", 2 + E))
    bar.close()
    metrics.close()
    summary = summarize(config, rec)
    atomic_write_text(run.path / "results.json", json.dumps(summary, indent=1))
    atomic_write_text(run.path / "results.md", results_table(config, summary))
    if config.plots:
        plot_results(run, config, rec, summary)
    export(run, config)
    return {k: v for k, v in summary.items() if k not in ("per_learner", "q_hist")}


# ---------------------------------------------------------------------------------- results
def _ms(x: torch.Tensor) -> dict:
    x = x.double().flatten()
    return {"mean": float(x.mean()), "sd": float(x.std()) if x.numel() > 1 else 0.0, "n": x.numel()}


def _overtaken(rec: dict, nplay: int) -> torch.Tensor:
    """``[P, S]`` bool: the greedy choice after teaching was a taught one (its Q > 0) and another
    behaviour is greedy at the end (P2 fig 13: CB overtaken by DB / FB)."""
    taught, final = rec["q_hist"][nplay - 1], rec["q_hist"][-1]
    return (taught.amax(-1) > 0) & (greedy(taught) != greedy(final))


def _overtaken_states(rec: dict, nplay: int) -> list[int]:
    """The two states where a taught choice was overtaken for the most learners (ties: where the
    greedy choice changed for the most learners)."""
    taught, final = rec["q_hist"][nplay - 1], rec["q_hist"][-1]
    score = _overtaken(rec, nplay).sum(0).double() * 1000 + (greedy(taught) != greedy(final)).sum(0)
    return torch.argsort(score, descending=True, stable=True)[:2].tolist()


def summarize(config: Config, rec: dict) -> dict:
    P, B, nplay = config.learners, config.trials_per_play, len(PLAYS)
    out = {"learners": P, "teaching": config.teaching, "lam": config.learner.lam, "lessons": (config.lessons or "scripted") if config.teaching else "none"}
    fail = lambda ph: ~rec[f"{ph}_scored"] | (rec[f"{ph}_steps"] > config.fail_steps)  # noqa: E731
    for ph in ("before", "after"):
        per_play = {}
        for j, play in enumerate(PLAYS):
            sl = slice(j * B, (j + 1) * B)
            per_play[play] = {"steps": _ms(rec[f"{ph}_steps"][:, sl]), "reward": _ms(rec[f"{ph}_reward"][:, sl]),
                              "scored": float(rec[f"{ph}_scored"][:, sl].float().mean()),
                              "failures": int(fail(ph)[:, sl].sum()),
                              "failures_per_learner": float(fail(ph)[:, sl].sum(1).float().mean())}
        out[ph] = {"steps": _ms(rec[f"{ph}_steps"]), "reward": _ms(rec[f"{ph}_reward"]),
                   "scored": float(rec[f"{ph}_scored"].float().mean()), "failures": int(fail(ph).sum()),
                   "per_play": per_play}
    steps = rec["online_steps"].double()  # [P, E], episode i = round i // 5, play i % 5
    rounds = steps.view(P, B, nplay)
    out["online"] = {
        "reward_per_episode": rec["online_reward"].mean(0).tolist(),
        "steps_per_episode": steps.mean(0).tolist(),
        "scored_per_episode": rec["online_scored"].float().mean(0).tolist(),
        "policy_changes_per_episode": rec["policy_changes"].float().mean(0).tolist(),
        "round_steps_mean": rounds.mean((0, 2)).tolist(),
        "round_steps_sd": rounds.permute(1, 0, 2).reshape(B, -1).std(1).tolist() if P * nplay > 1 else [0.0] * B,
        "scored": float(rec["online_scored"].float().mean()),
    }
    out["lessons_scored"] = float(rec["lesson_scored"].float().mean()) if config.teaching else None
    out["q_states"] = list(config.q_states) or _overtaken_states(rec, nplay)
    over = _overtaken(rec, nplay)
    out["taught_choice_overtaken"] = {"learner_states": int(over.sum()), "learners": int(over.any(1).sum()),
                                      "per_state": over.sum(0).tolist()}
    taught, final = greedy(rec["q_hist"][nplay - 1]), greedy(rec["q_hist"][-1])
    out["policy"] = {"after_teaching_learner0": [NAMES[a] for a in taught[0].tolist()],
                     "final_learner0": [NAMES[a] for a in final[0].tolist()],
                     "final_majority": [NAMES[int(torch.mode(final[:, s]).values)] for s in range(S)]}
    out["play1_scored_after"] = out["after"]["per_play"]["play1"]["scored"]
    return out


def _f(s: dict, d: int = 0) -> str:
    return f"{s['mean']:.{d}f} ± {s['sd']:.{d}f}"


def results_table(config: Config, summary: dict) -> str:
    on = summary["online"]
    title = "teaching + Q(lambda)" if config.teaching else "no teaching (phase 3 from zero Q)"
    if config.learner.lam == 0:
        title += ", one-step Q"
    lines = [f"# P2, {title}: {summary['learners']} learners, lam {config.learner.lam:g}, lessons: {summary['lessons']}", "",
             "| play | steps after teaching (ph 2) | steps after learning (ph 4) | reward ph 2 | reward ph 4 | "
             f"failures ph 2 | failures ph 4 (not scored in {config.fail_steps} steps, of {summary['learners'] * config.trials_per_play}) |",
             "|---|---|---|---|---|---|---|"]
    for play in PLAYS:
        b, a = summary["before"]["per_play"][play], summary["after"]["per_play"][play]
        lines.append(f"| {play} | {_f(b['steps'])} | {_f(a['steps'])} | {_f(b['reward'], 2)} | {_f(a['reward'], 2)} | "
                     f"{b['failures']} | {a['failures']} |")
    b, a = summary["before"], summary["after"]
    lines += [f"| all | {_f(b['steps'])} | {_f(a['steps'])} | {_f(b['reward'], 2)} | {_f(a['reward'], 2)} | "
              f"{b['failures']} | {a['failures']} |", "",
              f"scored: phase 2 {b['scored']:.3f}, phase 3 {on['scored']:.3f}, phase 4 {a['scored']:.3f}"
              + (f", lessons {summary['lessons_scored']:.3f}" if summary["lessons_scored"] is not None else ""), "",
              "phase 3 (autonomous), mean over learners per round of play1..play5: steps "
              + ", ".join(f"{m:.0f} ± {s:.0f}" for m, s in zip(on["round_steps_mean"], on["round_steps_sd"])), "",
              "reward per episode, first / last round: "
              f"{sum(on['reward_per_episode'][:5]) / 5:.2f} / {sum(on['reward_per_episode'][-5:]) / 5:.2f}; policy changes "
              f"per episode, first / last round: {sum(on['policy_changes_per_episode'][:5]) / 5:.2f} / "
              f"{sum(on['policy_changes_per_episode'][-5:]) / 5:.2f}", "",
              f"taught greedy choices overtaken during phase 3 (fig 13): {summary['taught_choice_overtaken']['learner_states']} "
              f"(learner, state) pairs, in {summary['taught_choice_overtaken']['learners']} of {summary['learners']} learners; "
              f"plotted states {summary['q_states']}", "",
              "greedy policy by feature state 0..15 (p1 p2 p3 p4 bits), majority of learners at the end: "
              + " ".join(summary["policy"]["final_majority"]), ""]
    return "\n".join(lines)


def plot_results(run: RunDir, config: Config, rec: dict, summary: dict) -> None:
    from fuzzyrl.plots import _pyplot, save_curves, save_figure

    plt = _pyplot()
    P, B, nplay = config.learners, config.trials_per_play, len(PLAYS)
    E = B * nplay
    # fig 11: reward per episode through phase 3, then the phase-4 trials (in the same round order)
    after = rec["after_reward"].view(P, nplay, B).transpose(1, 2).reshape(P, E)
    r = torch.cat([rec["online_reward"], after], 1)
    m, sd = r.mean(0), r.std(0) if P > 1 else torch.zeros(2 * E)
    x = list(range(1, 2 * E + 1))
    rm = m.view(-1, nplay).mean(1)  # per round of play1..play5
    xr = [nplay * k + (nplay + 1) / 2 for k in range(rm.numel())]
    save_curves(run.plot_path("p2_fig11_reward.png"), {"mean reward per episode": (x, m.tolist()),
                "mean per round of 5 plays": (xr, rm.tolist())}, f"episode (1-{E} phase 3, {E + 1}-{2 * E} phase 4)",
                "reward", "P2 fig 11", band={"mean reward per episode": ((m - sd).tolist(), (m + sd).tolist())})
    save_curves(run.plot_path("p2_fig12_policy_changes.png"), {"greedy actions changed": (
        list(range(1, E + 1)), rec["policy_changes"].float().mean(0).tolist())}, "phase 3 episode", "states (mean over learners)",
        "P2 fig 12: policy changes per episode")
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    over = _overtaken(rec, nplay)
    for ax, s in zip(axes, summary["q_states"]):
        p = int(over[:, s].nonzero()[0]) if bool(over[:, s].any()) else 0  # a learner whose taught choice lost
        q = rec["q_hist"][:, p, s]  # [35, A]
        for a in range(A):
            ax.plot(range(1, q.shape[0] + 1), q[:, a].tolist(), label=NAMES[a])
        ax.axvline(nplay + 0.5, color="k", ls=":", lw=1)
        ax.set_title(f"state {s} = {s:04b}, learner {p}" + (" (taught choice overtaken)" if over[p, s] else ""))
        ax.set_xlabel("episode (1-5 lessons, 6-35 phase 3)")
        ax.set_ylabel("Q")
        ax.legend(fontsize=8)
    save_figure(fig, run.plot_path("p2_fig13_q_values.png"))
    on = summary["online"]
    fig, ax = plt.subplots(figsize=(6.4, 4))
    ax.errorbar(range(1, B + 1), on["round_steps_mean"], yerr=on["round_steps_sd"], capsize=4, marker="o")
    ax.set_xlabel("round (play1..play5)")
    ax.set_ylabel("primitive steps per episode")
    ax.set_title("P2 fig 14: steps per round of phase 3 (mean ± sd)")
    save_figure(fig, run.plot_path("p2_fig14_round_steps.png"))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    xs = torch.arange(nplay).float()
    for ax, (key, label) in zip(axes, (("steps", "steps per trial"), ("reward", "reward per trial"), ("failures", "failures"))):
        for off, ph, name in ((-0.2, "before", "after teaching (phase 2)"), (0.2, "after", "after learning (phase 4)")):
            pp = summary[ph]["per_play"]
            vals = [pp[p][key] if key == "failures" else pp[p][key]["mean"] for p in PLAYS]
            err = None if key == "failures" else [pp[p][key]["sd"] for p in PLAYS]
            ax.bar((xs + off).tolist(), vals, width=0.4, yerr=err, capsize=3, label=name)
        ax.set_xticks(xs.tolist(), list(PLAYS))
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
    axes[0].set_title("P2 fig 15")
    axes[1].set_title("P2 fig 16")
    axes[2].set_title(f"P2 fig 17: not scored within {config.fail_steps} steps")
    save_figure(fig, run.plot_path("p2_fig15_17_per_play.png"))


# ---------------------------------------------------------------------------------- eval, export
def evaluate(run: RunDir, config: Config, map: str | None = None) -> dict:
    """Greedy trials of the final tables (phase 4 again, with fresh simulator noise); ``map``
    is unused (P2 has one field)."""
    from fuzzyrl.policies import make_q_policy

    state = load_checkpoint(run.checkpoint_path(), map_location=config.device)
    P, E = config.learners, config.trials_per_play * len(PLAYS)
    learner = TabularQ.from_params(P, S, A, config.learner)
    learner.load_state_dict(state["learner"])
    env = make_env(config, [PLAYS[j // config.trials_per_play] for _ in range(P) for j in range(E)])
    out = run_episodes(env, make_q_policy(FieldTable(learner, E), env.action_spec_unbatched, in_key="feature_state"), config, 10**6)
    res = {"trials": P * E, "scored": float(out["scored"].float().mean()), "steps": _ms(out["steps"]),
           "reward": _ms(out["reward"]), "per_play_scored": {p: float(out["scored"].view(P, E)[:, j * config.trials_per_play:
                                                                (j + 1) * config.trials_per_play].float().mean()) for j, p in enumerate(PLAYS)}}
    atomic_write_text(run.path / "eval.json", json.dumps(res, indent=1))
    return res


class GreedyPolicy(nn.Module):
    """Feature state ``[N]`` long -> behaviour ``[N]`` long from one learned Q-table."""

    def __init__(self, q: torch.Tensor):
        super().__init__()
        self.register_buffer("q", q.clone())

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return torch.argmax(self.q[s], dim=-1)


def export(run: RunDir, config: Config) -> list[Path]:
    """Every learner's Q-table (``q_tables.pt``, weights-only loadable), the greedy policies as
    JSON, and learner 0's greedy policy as TorchScript."""
    from fuzzyrl.export import to_torchscript

    q = load_checkpoint(run.checkpoint_path())["learner"]["q"]
    paths = [save_checkpoint(run.policy_path("q_tables.pt"), {"q": q, "behaviours": list(NAMES)})]
    pol = {"behaviours": list(NAMES), "greedy": [[NAMES[a] for a in row] for row in greedy(q).tolist()]}
    paths.append(atomic_write_text(run.policy_path("greedy_policies.json"), json.dumps(pol)))
    paths.append(run.policy_path("greedy_learner0.pt"))
    to_torchscript(GreedyPolicy(q[0]), paths[-1], example=torch.arange(S))
    return paths


if __name__ == "__main__":
    from fuzzyrl.cli import main

    sys.exit(main(["train", *sys.argv[1:]]))
