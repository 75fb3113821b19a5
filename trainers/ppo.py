"""PPO with TorchRL's own pieces, for a fuzzy, P1-HFLC or MLP actor: ``fuzzyrl train ppo_wheeled_fuzzy``.

The standard TorchRL recipe, read top to bottom: a ``Collector`` gathers ``num_envs x
episode_steps`` frames per iteration from the env (every robot is reset at the start of an
iteration, so an iteration is one episode window per robot and a checkpoint between iterations
resumes exactly), ``GAE`` computes advantages, a ``ReplayBuffer`` with
``SamplerWithoutReplacement`` serves minibatches to ``ClipPPOLoss`` for ``epochs`` passes, and
a TorchRL logger (``logger``: ``csv`` by default, ``logs/ppo/scalars/``; or tensorboard, wandb, mlflow,
none) mirrors the run's ``metrics.csv`` (:mod:`fuzzyrl.loggers`; rebuilt from it on resume).

Envs:

* ``wheeled``: P1's robot (:class:`~fuzzyrl.envs.WheeledEnv`, maze escape: reward = metres driven,
  -1 and the end on a contact, +10 and the end on escape) from random start poses of the map
  with jitter. Actions are wheel speeds (m/s) from a ``TanhNormal`` inside the wheel limit.
* ``soccer``: the legged soccer robot at the primitive level (:class:`~fuzzyrl.envs.SoccerEnv`):
  a ``Categorical`` over the 18 walking commands, logits from the actor.

Actors (the critic is always an MLP):

* ``fuzzy``: a flat fuzzy controller, learnable sets (``learn_mf``) and learnable per-rule
  consequents. Wheeled: LFS, MFS, RFS (LOW/MED/HIGH), LSF, RSF (NEAR/FAR), beacon bearing
  (LEFT/AHEAD/RIGHT), 324 rules, outputs the two wheel speeds, initialised to drive straight at
  0.15 m/s. Soccer: ball bearing (3 sets), ball distance (2), ball confidence (2), target-goal
  bearing (3), 36 rules, one logit per command per rule, initialised to 0 (uniform policy).
* ``p1_hflc``: P1's hierarchical controller, ``p1_hflc(learn_mf=..., learn_consequents=True)``
  (wheeled only).
* ``mlp``: a ``tanh`` MLP of two hidden layers.

Evaluation (``results.json``, ``fuzzyrl eval RUN [--map NAME]``): the deterministic actor, one
episode per robot from ``eval_envs`` fresh random starts: the return, and wheeled the escape and
collision rates, the steps to escape and the distance to the goal at the start and at its closest;
soccer the scored, own-goal and ball-reached rates. The README's comparison is
``benchmarks/ppo_compare.py`` over ``configs/ppo_escape_*.yaml`` (Hoffmann's benchmark, 512-step
episodes: an escape there takes about 400 steps) and ``configs/ppo_soccer_*.yaml``.

The trained deterministic policy is exported (``policy/actor.pt``, TorchScript taking the
concatenated observation keys; ``policy/actor.pt2``, ``torch.export``).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field

import torch
from tqdm import tqdm

from fuzzyrl.config import ConfigError, check_choice, check_list, check_memory, check_range
from fuzzyrl.loggers import LOGGERS, check_logger
from fuzzyrl.runs import RunDir, atomic_write_text, load_checkpoint, save_checkpoint

from .checks import check_wheeled_map

PATH_KEYS = ("map",)
"""keys holding map names or files (a relative file is found beside the preset)"""
EXTEND_KEYS = ("iterations",)
"""budget keys ``fuzzyrl train --resume RUN --extend`` may raise"""
FRAME_BYTES = 4 << 10
"""memory estimate per collected frame [bytes] (observation, next, action, log-prob, advantage in
TensorDicts, the replay buffer's copy)"""


@dataclass
class Config:
    """PPO on the wheeled maze-escape task or the soccer env (primitive level)."""

    env: str = "wheeled"
    """'wheeled' (P1 robot, maze escape from random starts) or 'soccer' (primitive level)"""
    actor: str = "fuzzy"
    """'fuzzy' (flat fuzzy controller), 'p1_hflc' (P1's HFLC, wheeled only) or 'mlp'"""
    map: str = "p1_complex"
    """wheeled: built-in map name or map file"""
    num_envs: int = 32
    """robots (wheeled) or fields (soccer) simulated side by side"""
    episode_steps: int = 256
    """T: control steps per iteration and episode limit (each iteration resets every robot)"""
    start_jitter: list[float] = field(default_factory=lambda: [0.05, 0.30])
    """wheeled: std of the random start pose (m, rad) around the map's start poses (the env's
    default; at (0.10, 0.50) up to 12 % of the starts of a narrow map such as ``p1_tight`` touch a wall)"""
    noise: bool = True
    """wheeled: sensor and motion noise"""
    iterations: int = 40
    """PPO iterations (frames = iterations x num_envs x episode_steps)"""
    epochs: int = 4
    """passes over each batch"""
    minibatch: int = 1024
    """frames per gradient step"""
    lr: float = 3e-3
    """Adam learning rate"""
    gamma: float = 0.99
    """discount"""
    lmbda: float = 0.95
    """GAE lambda"""
    clip: float = 0.2
    """PPO clip epsilon"""
    entropy: float = 1e-3
    """entropy bonus coefficient"""
    critic_coef: float = 0.5
    """value loss coefficient"""
    max_grad_norm: float = 1.0
    """gradient norm clip"""
    init_std: float = 0.5
    """wheeled: initial std of the TanhNormal before squashing"""
    learn_mf: bool = True
    """fuzzy and p1_hflc actors: membership functions are learnable (consequents always are)"""
    hidden: int = 64
    """units per hidden layer of the MLPs (actor 'mlp' and the critic)"""
    eval_envs: int = 64
    """robots (fields) of the final deterministic evaluation, one episode each"""
    seed: int = 0
    """seed of torch (actor sampling, minibatches) and of the simulator"""
    checkpoint_every: int = 5
    """iterations between checkpoints (resumable)"""
    threads: int = 1
    """torch threads"""
    device: str = "cpu"
    """torch device"""
    logger: str = "csv"
    """TorchRL logger mirroring metrics.csv under logs/ppo/: 'csv', 'tensorboard', 'wandb', 'mlflow' or 'none'"""

    def __post_init__(self):
        check_choice("env", self.env, ["wheeled", "soccer"])
        check_choice("logger", self.logger, LOGGERS)
        check_choice("actor", self.actor, ["fuzzy", "mlp", "p1_hflc"])
        if self.env == "soccer" and self.actor == "p1_hflc":
            raise ConfigError("actor: 'p1_hflc' drives the wheeled robot; use 'fuzzy' or 'mlp' with env 'soccer'")
        check_range("num_envs", self.num_envs, 1)
        check_range("episode_steps", self.episode_steps, 2)
        check_list("start_jitter", self.start_jitter, 0.0, 10.0, length=2)
        check_range("iterations", self.iterations, 1)
        check_range("epochs", self.epochs, 1)
        check_range("minibatch", self.minibatch, 1)
        check_range("lr", self.lr, 0.0, 1.0, low_open=True)
        check_range("gamma", self.gamma, 0.0, 1.0)
        check_range("lmbda", self.lmbda, 0.0, 1.0)
        check_range("clip", self.clip, 0.0, 1.0, low_open=True)
        check_range("entropy", self.entropy, 0.0)
        check_range("critic_coef", self.critic_coef, 0.0)
        check_range("max_grad_norm", self.max_grad_norm, 0.0, low_open=True)
        check_range("init_std", self.init_std, 0.0, low_open=True)
        check_range("hidden", self.hidden, 1)
        check_range("eval_envs", self.eval_envs, 1)
        check_range("checkpoint_every", self.checkpoint_every, 1)
        check_range("seed", self.seed, 0, 2**31 - 1)
        check_range("threads", self.threads, 1, 1024)

    @property
    def frames_per_batch(self) -> int:
        return self.num_envs * self.episode_steps


def validate(config: Config) -> None:
    """Everything the run will need, checked before it starts: the map loads (wheeled), and a
    batch of frames and the evaluation fit :data:`fuzzyrl.config.MEMORY_BUDGET_BYTES`."""
    check_memory("num_envs", config.num_envs, config.episode_steps * FRAME_BYTES, what="envs")
    check_memory("episode_steps", config.episode_steps, config.num_envs * FRAME_BYTES, what="steps")
    check_memory("eval_envs", config.eval_envs, config.episode_steps * FRAME_BYTES, what="envs")
    check_memory("hidden", config.hidden, 4 * config.hidden * 2 * 4, what="units")
    if config.env == "wheeled":
        check_wheeled_map("map", config.map)
    check_logger("logger", config.logger)


check_map = check_wheeled_map
"""the check of ``fuzzyrl eval RUN --map NAME``"""


# ---------------------------------------------------------------------------------- env
SOCCER_OBJECTS = 3  # ball, target goal, own goal: the rows of local_map the MLPs read


def make_env(config: Config, num_envs: int, seed: int):
    """The env with ``RewardSum`` (episode returns) and, for soccer, ``local_map`` flattened to [N, 36].

    Start options are passed explicitly (wheeled: a random start pose of the map with
    ``start_jitter``; soccer: the ``"random"`` start box, no jitter), so the envs' defaults may change."""
    from torchrl.envs import FlattenObservation, RewardSum, TransformedEnv

    if config.env == "wheeled":
        from fuzzyrl.envs import WheeledEnv

        env = WheeledEnv(config.map, num_envs, preset="p1", max_steps=config.episode_steps, seed=seed,
                         noise=config.noise, start="random", jitter=tuple(config.start_jitter), device=config.device)
        return TransformedEnv(env, RewardSum())
    from fuzzyrl.envs import SoccerEnv
    from fuzzyrl.envs.legged.config import SoccerConfig

    env = SoccerEnv(SoccerConfig(max_steps=config.episode_steps), num_envs=num_envs, level="primitive",
                    start="random", jitter=0.0, seed=seed, device=config.device)
    return TransformedEnv(env, FlattenObservation(-2, -1, in_keys=["local_map"])).append_transform(RewardSum())


def critic_inputs(config: Config) -> tuple[dict, list[float]]:
    """Observation layout and scaling of the MLPs: sonars / 5 m, bearing / pi and visibility
    (wheeled); ball and goal rows of the local map (theta, d / 3 m, size / 100 px, CV) and the head pan."""
    if config.env == "wheeled":
        return {"sonar": list(range(7)), "beacon": [0, 2]}, [0.2] * 7 + [1 / math.pi, 1.0]
    return ({"local_map": list(range(4 * SOCCER_OBJECTS)), "head_pan": [0]},
            [1.0, 1 / 3, 1 / 100, 1.0] * SOCCER_OBJECTS + [1.0])


# ---------------------------------------------------------------------------------- actors
def fuzzy_controller(config: Config):
    """The flat fuzzy controller of the ``fuzzy`` actor and its observation layout."""
    from fuzzyrl.fuzzy import FuzzyController
    from fuzzyrl.fuzzy.membership import Variable, left_shoulder, right_shoulder, triangle
    from fuzzyrl.fuzzy.rules import RuleBase, full_grid

    def three(name, lo, hi, rng):  # LOW / MED / HIGH with shoulders at lo and hi
        m = 0.5 * (lo + hi)
        return Variable(name, [left_shoulder("LOW", lo, m), triangle("MED", lo, m, hi), right_shoulder("HIGH", m, hi)], rng)

    def two(name, lo, hi, rng):
        return Variable(name, [left_shoulder("LOW", lo, hi), right_shoulder("HIGH", lo, hi)], rng)

    if config.env == "wheeled":
        ins = [three(n, 0.4, 1.0, (0.0, 5.0)) for n in ("LFS", "MFS", "RFS")]
        ins += [two(n, 0.18, 0.36, (0.0, 5.0)) for n in ("LSF", "RSF")]
        ins += [three("bearing", -0.5, 0.5, (-math.pi, math.pi))]
        outs = [Variable("left", [], (-0.3, 0.3)), Variable("right", [], (-0.3, 0.3))]
        layout = {"sonar": [0, 1, 2, 3, 5], "beacon": [0]}
        init = 0.15
    else:
        from fuzzyrl.envs.legged.ids import COMMANDS

        ins = [three("ball_bearing", -0.3, 0.3, (-math.pi, math.pi)), two("ball_distance", 0.2, 0.8, (0.0, 4.0)),
               two("ball_seen", 0.0, 1.0, (0.0, 1.0)), three("goal_bearing", -0.3, 0.3, (-math.pi, math.pi))]
        outs = [Variable(c, [], (-10.0, 10.0)) for c in COMMANDS]
        layout = {"local_map": [0, 1, 3, 4]}
        init = 0.0
    ant = full_grid([len(v.terms) for v in ins])
    rules = RuleBase(ant, consequent_values=torch.full((ant.shape[0], len(outs)), init))
    flc = FuzzyController(ins, outs, rules, tnorm="product", defuzz="weighted_average", default=init,
                          learn_mf=config.learn_mf, learn_consequents=True)
    return flc, layout


def make_actor(config: Config, env):
    """The ``ProbabilisticActor`` of ``config.actor`` for ``env``."""
    from tensordict.nn import TensorDictModule
    from torch.distributions import Categorical
    from torchrl.modules import MLP, ProbabilisticActor, TanhNormal

    from fuzzyrl.actors import (
        ControllerPolicy,
        GaussianHead,
        ObservationInputs,
        fuzzy_probabilistic_actor,
    )

    spec = env.action_spec
    if config.env == "wheeled" and config.actor != "mlp":
        if config.actor == "fuzzy":
            flc, layout = fuzzy_controller(config)
            return fuzzy_probabilistic_actor(flc, layout, spec, init_std=config.init_std)
        from fuzzyrl.algorithms.online_fcs import p1_hflc

        hflc = p1_hflc(learn_mf=config.learn_mf, learn_consequents=True)
        return fuzzy_probabilistic_actor(hflc, {"sonar": list(range(7)), "beacon": [0]}, spec,
                                         init_std=config.init_std, scale=[1.0] * 7 + [-1.0])
    if config.actor == "mlp":
        layout, scale = critic_inputs(config)
        out = 2 if config.env == "wheeled" else int(spec.space.n)
        net = MLP(in_features=len(scale), out_features=out, num_cells=[config.hidden] * 2, activation_class=torch.nn.Tanh)
        body = ControllerPolicy(net, ObservationInputs(layout, scale=scale))
    else:
        flc, layout = fuzzy_controller(config)
        body = ControllerPolicy(flc, ObservationInputs(layout))
    unbatched = spec[0]
    if config.env == "wheeled":  # mlp: the network's output is the pre-squash location
        low, high = unbatched.space.low, unbatched.space.high
        module = TensorDictModule(GaussianHead(body, 2, init_std=config.init_std), in_keys=list(layout),
                                  out_keys=["loc", "scale"])
        return ProbabilisticActor(module, in_keys=["loc", "scale"], spec=unbatched, distribution_class=TanhNormal,
                                  distribution_kwargs={"low": low, "high": high}, return_log_prob=True)
    module = TensorDictModule(body, in_keys=list(layout), out_keys=["logits"])
    return ProbabilisticActor(module, in_keys=["logits"], spec=unbatched, distribution_class=Categorical,
                              return_log_prob=True)


def make_critic(config: Config):
    from torchrl.modules import MLP, ValueOperator

    from fuzzyrl.actors import ControllerPolicy, ObservationInputs

    layout, scale = critic_inputs(config)
    net = MLP(in_features=len(scale), out_features=1, num_cells=[config.hidden] * 2, activation_class=torch.nn.Tanh)
    return ValueOperator(ControllerPolicy(net, ObservationInputs(layout, scale=scale)), in_keys=list(layout))


def _sim_state(env):
    """The wheeled simulator's state tensors (saved with a checkpoint), or {} for soccer."""
    st = env.base_env.sim.state
    return {n: getattr(st, n) for n in st.tensor_fields()} if hasattr(st, "tensor_fields") else {}


def episode_stats(data, env) -> dict:
    """Returns of the episodes that ended in ``data [N, T]`` and how many succeeded: ``escapes``
    (wheeled) or ``goals`` (soccer: the robot's target goal fell)."""
    done = data["next", "done"].squeeze(-1)
    ret = data["next", "episode_reward"].squeeze(-1)[done]
    out = {"episodes": int(done.sum()), "return_mean": float(ret.mean()) if ret.numel() else float("nan")}
    reward = data["next", "reward"].squeeze(-1)
    ended = data["next", "terminated"].squeeze(-1)
    if hasattr(env.base_env, "task"):
        out["escapes"] = int((ended & (reward > env.base_env.task.escape_bonus / 2)).sum())
    else:
        out["goals"] = int((ended & (reward > env.base_env.sim.config.rewards.goal / 2)).sum())
    return out


# ---------------------------------------------------------------------------------- train
def train(config: Config, run: RunDir) -> dict:
    from tensordict.nn import set_composite_lp_aggregate
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE

    set_composite_lp_aggregate(False).set()
    torch.manual_seed(config.seed)
    env = make_env(config, config.num_envs, config.seed)
    actor, critic = make_actor(config, env), make_critic(config)
    with torch.no_grad():  # materialise lazy shapes
        td = env.reset()
        actor(td), critic(td)
    adv = GAE(gamma=config.gamma, lmbda=config.lmbda, value_network=critic, average_gae=False)
    loss_fn = ClipPPOLoss(actor, critic, clip_epsilon=config.clip, entropy_coeff=config.entropy,
                          critic_coeff=config.critic_coef, normalize_advantage=True)
    optim = torch.optim.Adam(loss_fn.parameters(), lr=config.lr)
    start, elapsed = 0, 0.0
    ck = run.checkpoint_path()
    metrics = run.metrics(logger=config.logger, exp_name="ppo", step="frames", skip=("iteration",))
    if ck.is_file():  # resume: modules, optimiser, random state and the simulator's counters
        state = load_checkpoint(ck, map_location=config.device)
        actor.load_state_dict(state["actor"])
        critic.load_state_dict(state["critic"])
        optim.load_state_dict(state["optim"])
        start, elapsed = state["iteration"], state["wall_s"]
        metrics.truncate(lambda row: int(row["iteration"]) <= start)
        print(f"resumed from iteration {start}")
    else:  # a fresh start (also after a kill before the first checkpoint)
        metrics.reset()
    collector = Collector(env, actor, frames_per_batch=config.frames_per_batch,
                          total_frames=(config.iterations - start) * config.frames_per_batch,
                          reset_at_each_iter=True, device=config.device)
    if ck.is_file():
        for name, value in state["sim"].items():
            getattr(env.base_env.sim.state, name).copy_(value)
        torch.set_rng_state(state["rng"])
    buffer = ReplayBuffer(storage=LazyTensorStorage(config.frames_per_batch),
                          sampler=SamplerWithoutReplacement(), batch_size=min(config.minibatch, config.frames_per_batch))
    steps_per_epoch = max(1, config.frames_per_batch // buffer.batch_size)
    bar = tqdm(total=config.iterations, initial=start, desc=f"PPO {config.env}/{config.actor}", unit="it",
               mininterval=2.0)
    t0 = time.perf_counter() - elapsed
    it = start
    for data in collector:
        # ALGO LOGIC: advantages on the [N, T] batch, then epochs of shuffled minibatches
        with torch.no_grad():
            adv(data)
        buffer.empty()
        buffer.extend(data.reshape(-1))
        losses = []
        for _ in range(config.epochs):
            for _ in range(steps_per_epoch):
                batch = buffer.sample()
                parts = loss_fn(batch)
                loss = parts["loss_objective"] + parts["loss_critic"] + parts["loss_entropy"]
                optim.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(loss_fn.parameters(), config.max_grad_norm)
                optim.step()
                losses.append([float(parts[k]) for k in ("loss_objective", "loss_critic", "loss_entropy")])
        collector.update_policy_weights_()
        it += 1
        # LOGGING
        lo = torch.tensor(losses).mean(0).tolist()
        row = dict(iteration=it, frames=it * config.frames_per_batch, wall_s=round(time.perf_counter() - t0, 3),
                   **episode_stats(data, env), reward_per_step=float(data["next", "reward"].mean()),
                   loss_objective=lo[0], loss_critic=lo[1], loss_entropy=lo[2],
                   loss=lo[0] + lo[1] + lo[2])
        metrics.write(row)
        bar.update(1)
        bar.set_postfix(ret=f"{row['return_mean']:.2f}", loss=f"{row['loss']:.3f}")
        if it % config.checkpoint_every == 0 or it == config.iterations:
            save_checkpoint(ck, {"iteration": it, "wall_s": row["wall_s"], "actor": actor.state_dict(),
                                 "critic": critic.state_dict(),
                                 "optim": optim.state_dict(), "rng": torch.get_rng_state(), "sim": _sim_state(env)})
    bar.close()
    collector.shutdown()
    metrics.close()
    summary = {"env": config.env, "actor": config.actor, "map": config.map if config.env == "wheeled" else None,
               "iterations": config.iterations, "frames": config.iterations * config.frames_per_batch,
               "wall_s": float(metrics.read()[-1]["wall_s"]) if metrics.read() else 0.0,
               "parameters": sum(p.numel() for p in actor.parameters()),
               "evaluation": evaluate(run, config)}
    atomic_write_text(run.path / "results.json", json.dumps(summary, indent=1))
    atomic_write_text(run.path / "results.md", results_table(summary))
    plot_learning(run)
    export(run, config)
    return summary


# ---------------------------------------------------------------------------------- results
def results_table(summary: dict) -> str:
    ev = summary["evaluation"]
    lines = [f"# PPO, {summary['env']} env, {summary['actor']} actor", "",
             f"{summary['frames']} frames in {summary['iterations']} iterations, {summary['wall_s']:.0f} s wall, "
             f"{summary['parameters']} actor parameters", "",
             "| deterministic evaluation | value |", "|---|---|",
             f"| episodes | {ev['episodes']} |", f"| return (mean ± sd) | {ev['return_mean']:.2f} ± {ev['return_sd']:.2f} |"]
    if "escape_rate" in ev:
        lines += [f"| escaped | {ev['escape_rate']:.0%} |", f"| collided | {ev['collision_rate']:.0%} |",
                  f"| steps to escape (escaped robots) | {ev['escape_steps']:.0f} |",
                  f"| distance to the goal: start, closest (m) | {ev['goal_start_m']:.2f}, {ev['goal_closest_m']:.2f} |"]
    if "scored_rate" in ev:
        lines += [f"| scored | {ev['scored_rate']:.0%} |", f"| own goals | {ev['own_goal_rate']:.0%} |",
                  f"| steps to a goal (scored) | {ev['goal_steps']:.0f} |",
                  f"| ball reached | {ev['ball_reached_rate']:.0%} |",
                  f"| closest to the ball (m) | {ev['ball_closest_m']:.2f} |"]
    return "\n".join(lines) + "\n"


def plot_learning(run: RunDir) -> None:
    from fuzzyrl.plots import save_curves

    rows = [r for r in run.metrics().read() if r["return_mean"] not in ("nan", "")]
    if rows:
        x = [int(r["frames"]) for r in rows]
        save_curves(run.plot_path("learning_curve.png"), {"episode return": (x, [float(r["return_mean"]) for r in rows])},
                    "frames", "mean return of the episodes ended in the batch", title="PPO")


def _load_actor(run: RunDir, config: Config, env):
    """The checkpoint's actor for ``env``."""
    actor = make_actor(config, env)
    with torch.no_grad():
        actor(env.reset())
    actor.load_state_dict(load_checkpoint(run.checkpoint_path(), map_location=config.device)["actor"])
    return actor


def evaluate(run: RunDir, config: Config, map: str | None = None) -> dict:
    """The checkpoint's actor, deterministic (the controller's own output, the mode for soccer), one
    episode of up to ``episode_steps`` per robot from ``eval_envs`` fresh random starts (seed + 1)."""
    if map is not None:
        config = Config(**{**config.__dict__, "map": map})
    env = make_env(config, config.eval_envs, config.seed + 1)
    return evaluate_policy(config, env, _load_actor(run, config, env))


def _first_episode(td) -> torch.Tensor:
    """``[N, T]`` bool: the steps of a rollout up to and including each robot's first episode end."""
    done = td["next", "done"].squeeze(-1).long()
    return (done.cumsum(1) - done) == 0


def evaluate_policy(config: Config, env, policy=None) -> dict:
    """One episode of up to ``episode_steps`` per robot of ``env`` under ``policy`` (deterministic;
    None: uniform random actions) and what it achieved.

    Wheeled: ``escape_rate``, ``collision_rate``, ``escape_steps`` (mean steps of the escaped
    robots), ``goal_start_m`` and ``goal_closest_m`` (mean distance of the robot's centre from the
    goal disc's centre, or the first exit box's, at the start and at its closest, from the true pose).
    Soccer: ``scored_rate`` (the target goal fell), ``own_goal_rate``, ``goal_steps`` (mean steps to
    a scored goal), ``ball_reached_rate`` (the robot came within kicking reach of the ball: body
    radius + ball radius + ``kick_reach``) and ``ball_closest_m``, from the overhead monitor."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(config.episode_steps, policy, break_when_any_done=False)
    first = _first_episode(td)  # [N, T]
    reward = td["next", "reward"].squeeze(-1) * first
    ret = reward.sum(1)
    out = {"episodes": int(ret.numel()), "return_mean": float(ret.mean()),
           "return_sd": float(ret.std()) if ret.numel() > 1 else 0.0}
    ended = td["next", "terminated"].squeeze(-1) & first
    steps = first.sum(1).float()  # [N] steps of the first episode

    def mean_where(x, m):
        return float(x[m].mean()) if bool(m.any()) else float("nan")

    if config.env == "wheeled":
        sim = env.base_env.sim
        bonus = env.base_env.task.escape_bonus
        escaped = (ended & (reward > bonus / 2)).any(1)
        bumped = (td["next", "bumper"].squeeze(-1) & first).any(1)
        goal = sim.model.goals  # [N, 3]
        exits = sim.model.map_exits[sim.model.map_id.long(), 0]  # [N, 4] first exit box
        target = torch.where(goal[:, 2:] > 0, goal[:, :2], 0.5 * (exits[:, :2] + exits[:, 2:]))
        d = (td["next", "pose"][..., :2] - target[:, None]).norm(dim=-1)  # [N, T]
        d0 = (td["pose"][:, 0, :2] - target).norm(dim=-1)
        out.update(escape_rate=float(escaped.float().mean()), collision_rate=float(bumped.float().mean()),
                   escape_steps=mean_where(steps, escaped), goal_start_m=float(d0.mean()),
                   goal_closest_m=float(torch.where(first, d, torch.inf).amin(1).clamp(max=d0).mean()))
    else:
        cfg = env.base_env.sim.config
        goal_reward = cfg.rewards.goal
        scored = (ended & (reward > goal_reward / 2)).any(1)
        own = (ended & (reward < -goal_reward / 2)).any(1)
        mon = td["next", "monitor"]  # [N, T, 7]: robot x, y, theta, ball x, y, vx, vy
        d = (mon[..., 0:2] - mon[..., 3:5]).norm(dim=-1)
        closest = torch.where(first, d, torch.inf).amin(1)
        reach = cfg.robot.radius + cfg.ball.radius + cfg.robot.kick_reach
        out.update(scored_rate=float(scored.float().mean()), own_goal_rate=float(own.float().mean()),
                   goal_steps=mean_where(steps, scored), ball_reached_rate=float((closest <= reach).float().mean()),
                   ball_closest_m=float(closest.mean()))
    return out


def export(run: RunDir, config: Config) -> list:
    """The deterministic actor as TorchScript (``policy/actor.pt``, any leading batch dims) and
    ``torch.export`` (``policy/actor.pt2``, ``[B, D]``); the input is the actor's observation keys
    concatenated (``policy/actor.json`` lists them)."""
    from fuzzyrl.export import to_exported, to_torchscript

    env = make_env(config, 2, config.seed + 2)
    actor = _load_actor(run, config, env)
    example = env.reset()
    out = [run.policy_path("actor.pt"), run.policy_path("actor.pt2")]
    to_torchscript(actor, out[0], example=example)
    to_exported(actor, out[1], example=example)
    meta = {"in_keys": [str(k) for k in actor.in_keys],
            "widths": [int(example.get(k).reshape(example.batch_size.numel(), -1).shape[-1]) for k in actor.in_keys],
            "out_key": "action", "actor": config.actor, "env": config.env}
    atomic_write_text(run.policy_path("actor.json"), json.dumps(meta, indent=1))
    return out + [run.policy_path("actor.json")]


if __name__ == "__main__":
    import sys

    from fuzzyrl.cli import main

    sys.exit(main(["train", *sys.argv[1:]]))
