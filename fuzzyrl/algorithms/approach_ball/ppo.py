"""The PPO ablation of P0's GA: the AB controller's input sets tuned by policy gradient through
TorchRL (``Collector``, ``GAE``, ``ClipPPOLoss``, ``ReplayBuffer`` + ``SamplerWithoutReplacement``)
instead of by the GA, on the same task, start cells and simulator-step budget.

* :class:`ApproachBallEnv` -- P0's AB trial as a TorchRL ``EnvBase`` over an injected
  :class:`~fuzzyrl.envs.legged.SoccerSim` (nothing here imports the simulator; the trainer
  builds it as it does for the GA). Batch ``[E, G]``: ``E`` envs of each of ``G`` seeds (robot
  ``e * G + g``). Env ``(e, g)`` always starts at start cell ``cells[e % C]`` with a keyed
  uniform ``+- jitter`` [m]; the ball at ``ball``. Observation ``x [E, G, 3]`` = the AB inputs
  (ball bearing [rad], ball distance [m], goal bearing [rad]) read from the local map, exactly as
  the GA's trials read them, and ``t [E, G, 1]`` the trial's elapsed share (for the critic; the
  FLC never reads it). Action ``[E, G, 1]``: a crisp output on :data:`~.flc.COMMAND_AXIS`.
* **The return is eq 3.** Reward of step ``t``: ``w1 (d_{t-1} - d_t) - w2`` (true ball
  distance), and on the trial's last step (ball reached, or ``steps`` primitive steps) also
  ``w3 f + w4 g + w5 h`` of the final pose; the trial then terminates. The undiscounted episode
  return is therefore exactly the eq 3 payoff the GA maximises for the same trajectory (a test
  checks it against the GA's own trial runner, noise off). PPO's ``gamma`` defaults to 1 for the
  same objective.
* **The command is quantised in the env.** The policy is a Normal over the continuous crisp
  output; the discrete step table cannot execute a continuous command, so the env maps each
  sampled value to the nearest singleton's command, :func:`~.flc.command_from_output` (the FLC's
  own mapping, ``mapping="nearest"``). The log-probability is the Normal's density of the
  continuous sample (the quantisation is part of the environment, as in any discretised
  continuous-control task).
* Autoreset: none inside the env; a robot whose trial ended is placed again (same cell, next
  jitter) by ``reset`` with the ``_reset`` mask, which the collector sends. Every frame is one
  primitive step of one robot inside a trial: frames = simulator steps (the GA counts its live
  robot steps the same way).
* :class:`MemberFLCPolicy` -- the actor's body: ``G`` independent AB controllers
  (``learn_mf=True``, the structured FLC's consequents, fixed) and a log-std per seed; the mean is
  the crisp output (centre of area). :class:`MemberMLP` -- ``G`` independent critics (tanh MLPs
  with their own weights). The member dim is always **batch dim 1**: envs ``[E, G]``, the
  collector's ``[E, G, T]``, and minibatches of ``m`` frame rows ``[m, G]`` (one frame of every
  seed per row), so each seed's controller and critic see only their own frames.
* :func:`train_ppo` -- the recipe, all ``G`` seeds in one batch and one optimiser, kept
  independent: a loss that is a sum over seeds of per-seed terms, advantages normalised per
  seed (``ClipPPOLoss(normalize_advantage=False)``), gradients clipped per seed
  (:func:`clip_grad_norm_per_member`) and Adam (elementwise), so no number crosses from one seed
  to another; the minibatch row indices are shared.

Shapes: ``G`` seeds (independent runs), ``E`` envs per seed, ``T`` frames per env per iteration,
``R`` rules, ``C`` training start cells.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from fuzzyrl.config import ConfigError, check_range
from fuzzyrl.rng import KeyedRNG

from .flc import ab_controller, command_from_output, grid_infer
from .learner import (
    PayoffWeights,
    ball_goal_geometry,
    final_payoff,
    final_terms,
    reached,
    step_payoff,
    wrap_angle,
)

__all__ = [
    "PPOParams",
    "ApproachBallEnv",  # noqa: F822 (defined on first access, see __getattr__)
    "MemberFLCPolicy",
    "MemberMLP",
    "make_actor",
    "make_critic",
    "clip_grad_norm_per_member",
    "train_ppo",
]


@dataclass
class PPOParams:
    """The PPO ablation's settings (config block ``ppo:``)."""

    enabled: bool = False
    """run the ablation after the GA (same structured FLCs, same training starts)"""
    sim_steps: int = 0
    """simulator-step budget per seed (frames); 0: the GA's measured steps per run (the same budget)"""
    envs_per_seed: int = 48
    """E robots per seed side by side (a multiple of the training cells, ga.trials, recommended)"""
    epochs: int = 4
    """passes over each iteration's frames"""
    minibatch: int = 1200
    """frames per seed per gradient step"""
    lr: float = 0.01
    """Adam learning rate (membership parameters, log-std and critic)"""
    gamma: float = 1.0
    """discount (1: the undiscounted eq 3 payoff the GA maximises)"""
    lmbda: float = 0.95
    """GAE lambda"""
    clip: float = 0.2
    """PPO clip epsilon"""
    entropy: float = 0.0
    """entropy bonus coefficient"""
    critic_coef: float = 0.5
    """value loss coefficient"""
    max_grad_norm: float = 1.0
    """gradient norm clip, per seed"""
    init_std: float = 0.5
    """initial std of the Normal over the crisp output (singletons are 1 apart)"""
    hidden: int = 32
    """units per hidden layer of each seed's critic"""

    def __post_init__(self):
        check_range("ppo.sim_steps", self.sim_steps, 0, 10**12)
        check_range("ppo.envs_per_seed", self.envs_per_seed, 1, 10**6)
        check_range("ppo.epochs", self.epochs, 1, 1000)
        check_range("ppo.minibatch", self.minibatch, 1, 10**8)
        check_range("ppo.lr", self.lr, 0.0, 1.0, low_open=True)
        check_range("ppo.gamma", self.gamma, 0.0, 1.0)
        check_range("ppo.lmbda", self.lmbda, 0.0, 1.0)
        check_range("ppo.clip", self.clip, 0.0, 1.0, low_open=True)
        check_range("ppo.entropy", self.entropy, 0.0, 100.0)
        check_range("ppo.critic_coef", self.critic_coef, 0.0, 100.0)
        check_range("ppo.max_grad_norm", self.max_grad_norm, 0.0, 1e6, low_open=True)
        check_range("ppo.init_std", self.init_std, 0.0, 10.0, low_open=True)
        check_range("ppo.hidden", self.hidden, 1, 4096)


# ---------------------------------------------------------------------------------- env
def __getattr__(name: str):
    """PEP 562: :class:`ApproachBallEnv` is defined on first access, so importing this module
    (the trainer's :class:`PPOParams`) does not import TorchRL."""
    if name == "ApproachBallEnv":
        cls = globals()["ApproachBallEnv"] = _define_env()
        return cls
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _define_env():
    from tensordict import TensorDict, TensorDictBase
    from torchrl.data import Bounded, Composite, Unbounded
    from torchrl.data import Categorical as CategoricalSpec
    from torchrl.envs import EnvBase

    class ApproachBallEnv(EnvBase):
        """P0's approach-ball trials of ``G`` seeds x ``E`` envs on one soccer simulator.

        Args:
            sim: a :class:`~fuzzyrl.envs.legged.SoccerSim` with ``E * G`` fields of one robot
                (robot ``e * G + g`` is env ``(e, g)``).
            commands: ``[A]`` long simulator command ids of :data:`~.flc.CANDIDATES`, in that order.
            cells: ``[C, 3]`` start cells ``(rho [m], phi [rad], psi [rad])``
                (:func:`~.learner.start_cells` rows); env ``(e, g)`` starts at ``cells[e % C]``.
            ball, goal: ``[2]`` ball position and target-goal centre [m].
            num_seeds: ``G``.
            steps: primitive steps per trial at most (P0's trial length, ``fuzzy_q.steps``).
            payoff: eq 3 weights.
            jitter: uniform ``+-`` start-position jitter [m], keyed on (seed, robot, reset count).
            seed: jitter and simulator-noise seed; the simulator's noise is re-keyed on
                ``(seed, full reset count)`` at every full reset.
        """

        def __init__(self, sim, commands: Tensor, cells: Tensor, ball: Tensor, goal: Tensor, *, num_seeds: int,
                     steps: int, payoff: PayoffWeights, jitter: float = 0.0, seed: int = 0):
            G = int(num_seeds)
            if G < 1 or sim.num_robots % G or sim.robots_per_field != 1:
                raise ValueError(f"num_seeds: {G} must divide the simulator's {sim.num_robots} one-robot fields")
            E = sim.num_robots // G
            super().__init__(device=sim.device, batch_size=torch.Size([E, G]))
            dev = sim.device
            self.sim, self.steps, self.w, self.jitter, self.seed_value = sim, int(steps), payoff, float(jitter), int(seed)
            self.commands = commands.to(dev)
            self.ball = torch.as_tensor(ball, dtype=torch.float32, device=dev)
            self.goal = torch.as_tensor(goal, dtype=torch.float32, device=dev)
            cells = torch.as_tensor(cells, dtype=torch.float32)
            rho, phi, psi = cells[torch.arange(E) % cells.shape[0]].unbind(-1)  # [E]
            self._offset = torch.stack([rho * torch.cos(phi), rho * torch.sin(phi)], -1).to(dev)  # [E, 2]
            self._heading = wrap_angle(phi + math.pi + psi).to(dev)  # [E]
            self._rng = KeyedRNG(self.seed_value * 7919 + 3, torch.arange(E * G))
            self._full_resets = 0
            self._t = torch.zeros(E, G, dtype=torch.long, device=dev)
            self._d = torch.zeros(E, G, device=dev)
            self.observation_spec = Composite(
                x=Unbounded(shape=(E, G, 3), device=dev), t=Bounded(0.0, 1.0, shape=(E, G, 1), device=dev),
                shape=(E, G), device=dev)
            self.action_spec = Bounded(-4.5, 3.5, shape=(E, G, 1), device=dev)
            self.reward_spec = Unbounded(shape=(E, G, 1), device=dev)
            self.done_spec = Composite(
                done=CategoricalSpec(2, shape=(E, G, 1), dtype=torch.bool, device=dev),
                terminated=CategoricalSpec(2, shape=(E, G, 1), dtype=torch.bool, device=dev),
                truncated=CategoricalSpec(2, shape=(E, G, 1), dtype=torch.bool, device=dev),
                shape=(E, G), device=dev)

        # ------------------------------------------------------------------ geometry
        def truth(self) -> tuple[Tensor, Tensor, Tensor]:
            """True ball distance [m], ball bearing and goal bearing [rad], each ``[E, G]``."""
            st = self.sim.state
            return tuple(v.view(self.batch_size) for v in ball_goal_geometry(st.pose, st.ball_pos, self.goal))

        def _observation(self) -> dict:
            lm = self.sim.local_map
            x = torch.stack([lm[:, 0, 0], lm[:, 0, 1], lm[:, 1, 0]], -1).view(*self.batch_size, 3)
            return {"x": x.clone(), "t": (self._t.float() / self.steps).unsqueeze(-1)}

        # ------------------------------------------------------------------ core
        def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
            E, G = self.batch_size
            mask = None if tensordict is None else tensordict.get("_reset", None)
            mask = None if mask is None else mask.reshape(E * G).to(torch.bool)
            sim = self.sim
            if mask is None or bool(mask.all()):
                sim.set_seed(self.seed_value * 100003 + self._full_resets, restart=True)
                self._full_resets += 1
                mask = torch.ones(E * G, dtype=torch.bool, device=self.device)
                sim.reset()  # forget the last trial (pending delayed command, head, local map)
            else:
                sim.reset(mask)
            j = (2 * self._rng.uniform((2,), mask=mask.cpu()) - 1).to(self.device) * self.jitter  # [E G, 2]
            xy = (self.ball + self._offset).unsqueeze(1).expand(E, G, 2).reshape(E * G, 2) + j
            pose = torch.cat([xy, self._heading.unsqueeze(1).expand(E, G).reshape(E * G, 1)], -1)
            sim.set_state(robot_pose=pose, ball_pos=self.ball.expand(E * G, 2), mask=mask)
            m = mask.view(E, G)
            self._t = torch.where(m, torch.zeros_like(self._t), self._t)
            self._d = torch.where(m, self.truth()[0], self._d)
            out = self._observation()
            z = torch.zeros(E, G, 1, dtype=torch.bool, device=self.device)
            out.update(done=z, terminated=z.clone(), truncated=z.clone())
            return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=self.device)

        def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
            o = tensordict.get("action")[..., 0]  # [E, G] crisp outputs (the Normal's samples)
            idx = command_from_output(o)  # nearest singleton: the FLC's own mapping
            self.sim.step(self.commands[idx].reshape(-1))
            d, tb, tg = self.truth()
            self._t = self._t + 1
            end = reached(d, tb, self.w) | (self._t >= self.steps)
            r = step_payoff(self._d, d, self.w)
            r = r + torch.where(end, final_payoff(final_terms(d, tb, tg, self.w), self.w), torch.zeros_like(r))
            self._d = d
            out = self._observation()
            out.update(reward=r.unsqueeze(-1), done=end.unsqueeze(-1), terminated=end.unsqueeze(-1),
                       truncated=torch.zeros_like(end).unsqueeze(-1))
            return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=self.device)

        def _set_seed(self, seed: int | None) -> None:
            if seed is not None:
                self.seed_value = int(seed) % 2**31
                self._rng = KeyedRNG(self.seed_value * 7919 + 3, self._rng.members)
                self._full_resets = 0

    ApproachBallEnv.__module__, ApproachBallEnv.__qualname__ = __name__, "ApproachBallEnv"
    return ApproachBallEnv


# ---------------------------------------------------------------------------------- actor, critic
class MemberFLCPolicy(nn.Module):
    """``x [A, G, ..., 3] -> (loc [A, G, ..., 1], scale [A, G, ..., 1])``: seed ``g``'s AB
    controller's crisp output and its own std.

    Args:
        consequents: ``[G, R]`` long, each seed's rule commands (fixed; the structured FLC's).
        init_std: initial std of the Normal (crisp-output units).
        sets: initial input sets (default the rule-of-thumb :data:`~.flc.DEFAULT_SETS`).
    """

    def __init__(self, consequents: Tensor, *, init_std: float = 0.5, sets=None):
        super().__init__()
        G = consequents.shape[0]
        self.flc = ab_controller(sets, consequents=consequents, batch_shape=(G,), learn_mf=True)
        self.log_std = nn.Parameter(torch.full((G,), math.log(init_std)))

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        o, _ = grid_infer(self.flc, x.movedim(1, 0))  # [G, A, ...]
        loc = o.movedim(0, 1).unsqueeze(-1)  # [A, G, ..., 1]
        std = self.log_std.exp().clamp_min(1e-4)
        return loc, std.view(1, -1, *([1] * (loc.dim() - 2))).expand_as(loc)


class MemberMLP(nn.Module):
    """``G`` independent tanh MLPs, ``[A, G, ..., D] -> [A, G, ..., out]`` (weights ``[G, ...]``)."""

    def __init__(self, G: int, D: int, hidden: int, out: int = 1):
        super().__init__()
        sizes = [D, hidden, hidden, out]
        self.w = nn.ParameterList()
        self.b = nn.ParameterList()
        for i, o in zip(sizes[:-1], sizes[1:]):
            k = 1.0 / math.sqrt(i)  # nn.Linear's init
            self.w.append(nn.Parameter(torch.empty(G, i, o).uniform_(-k, k)))
            self.b.append(nn.Parameter(torch.empty(G, o).uniform_(-k, k)))

    def forward(self, h: Tensor) -> Tensor:
        lead = h.movedim(1, 0).shape[:-1]  # [G, A, ...]
        h = h.movedim(1, 0).reshape(lead[0], -1, h.shape[-1])  # [G, n, D]
        for k, (w, b) in enumerate(zip(self.w, self.b)):
            h = torch.baddbmm(b.unsqueeze(1), h, w)
            if k < len(self.w) - 1:
                h = torch.tanh(h)
        return h.reshape(*lead, h.shape[-1]).movedim(0, 1)


class _CriticInputs(nn.Module):
    def __init__(self, net: MemberMLP):
        super().__init__()
        self.net = net
        self.register_buffer("scale", torch.tensor([1 / math.pi, 1.0, 1 / math.pi]))

    def forward(self, x: Tensor, t: Tensor) -> Tensor:
        return self.net(torch.cat([x * self.scale, t], -1))


def make_actor(consequents: Tensor, params: PPOParams, sets=None):
    """The ``ProbabilisticActor``: ``IndependentNormal(loc = FLC output, scale)`` over ``action``."""
    from tensordict.nn import TensorDictModule
    from torchrl.modules import IndependentNormal, ProbabilisticActor

    module = TensorDictModule(MemberFLCPolicy(consequents, init_std=params.init_std, sets=sets), in_keys=["x"],
                              out_keys=["loc", "scale"])
    return ProbabilisticActor(module, in_keys=["loc", "scale"], distribution_class=IndependentNormal,
                              return_log_prob=True)


def make_critic(G: int, params: PPOParams):
    """``G`` critics reading ``x`` (bearings / pi, distance) and ``t``."""
    from torchrl.modules import ValueOperator

    return ValueOperator(_CriticInputs(MemberMLP(G, 4, params.hidden)), in_keys=["x", "t"])


def clip_grad_norm_per_member(parameters, max_norm: float) -> Tensor:
    """Scale each seed's gradients (slice ``[g]`` of every parameter, all ``[G, ...]``) so that
    seed ``g``'s total norm is at most ``max_norm``; returns the ``[G]`` norms before clipping."""
    grads = [p.grad for p in parameters if p.grad is not None]
    norm = torch.stack([g.reshape(g.shape[0], -1).pow(2).sum(1) for g in grads]).sum(0).sqrt()  # [G]
    f = (max_norm / (norm + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(f.view(-1, *([1] * (g.dim() - 1))))
    return norm


# ---------------------------------------------------------------------------------- train
def train_ppo(env: ApproachBallEnv, consequents: Tensor, params: PPOParams, sim_steps: int, *,  # noqa: F821
              seed: int = 0, log=None) -> dict:
    """PPO on ``env`` for ``G`` seeds side by side, ``ceil(sim_steps / (E T))`` iterations of
    ``E x T`` frames per seed (``T`` = the env's trial length).

    Args:
        env: the AB env, batch ``[E, G]``.
        consequents: ``[G, R]`` each seed's structured rule commands.
        sim_steps: the per-seed simulator-step budget (frames).
        seed: torch's seed (actor sampling, critic init, minibatches).
        log: optional ``callable(dict)`` per iteration.

    Returns:
        ``quads [G, Q, 4]`` (the tuned input sets, physical units), ``sim_steps`` per seed
        (frames), ``iterations``, ``wall_s``, ``curve`` ``[iterations, G]`` (mean return of the
        trials that ended in each iteration, per seed) and ``actor`` (the trained module).
    """
    from tensordict.nn import set_composite_lp_aggregate
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE

    from .flc import quadruples_of

    E, G = env.batch_size
    if consequents.shape[0] != G:
        raise ConfigError(f"consequents: {consequents.shape[0]} seeds, the env has {G}")
    T = env.steps
    frames = E * T  # per seed per iteration
    iterations = max(1, math.ceil(sim_steps / frames))
    set_composite_lp_aggregate(False).set()
    torch.manual_seed(seed)
    actor, critic = make_actor(consequents, params), make_critic(G, params)
    adv = GAE(gamma=params.gamma, lmbda=params.lmbda, value_network=critic, average_gae=False)
    loss_fn = ClipPPOLoss(actor, critic, clip_epsilon=params.clip, entropy_coeff=params.entropy,
                          critic_coeff=params.critic_coef, normalize_advantage=False)
    optim = torch.optim.Adam(loss_fn.parameters(), lr=params.lr)
    collector = Collector(env, actor, frames_per_batch=frames * G, total_frames=iterations * frames * G,
                          reset_at_each_iter=True, device=env.device, auto_register_policy_transforms=False)
    mb = min(params.minibatch, frames)
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames), sampler=SamplerWithoutReplacement(), batch_size=mb)
    steps_per_epoch = max(1, frames // mb)
    curve = []
    t0 = time.perf_counter()
    for it, data in enumerate(collector):  # data [E, G, T]
        # ALGO LOGIC: per-seed GAE and advantage normalisation, then shuffled rows [mb, G]
        with torch.no_grad():
            adv(data)
            a = data["advantage"]
            dims = [d for d in range(a.dim()) if d != 1]
            data["advantage"] = (a - a.mean(dims, keepdim=True)) / a.std(dims, keepdim=True).clamp_min(1e-8)
        rows = data.permute(0, 2, 1).contiguous().reshape(frames, G)  # [E T, G]: one frame of every seed per row
        buffer.empty()
        buffer.extend(rows)
        for _ in range(params.epochs):
            for _ in range(steps_per_epoch):
                parts = loss_fn(buffer.sample())
                loss = parts["loss_objective"] + parts["loss_critic"] + parts.get("loss_entropy", 0.0)
                optim.zero_grad()
                loss.backward()
                clip_grad_norm_per_member(loss_fn.parameters(), params.max_grad_norm)
                optim.step()
        collector.update_policy_weights_()
        # LOGGING: mean eq 3 return of the trials that ended in this window, per seed
        done = data["next", "done"].squeeze(-1)  # [E, G, T]
        ret = _episode_returns(data["next", "reward"].squeeze(-1), done)
        curve.append(ret)
        if log is not None:
            log(dict(iteration=it + 1, frames_per_seed=(it + 1) * frames, return_mean=float(ret.nanmean()),
                     std=float(actor.module[0].module.log_std.detach().exp().mean()), wall_s=time.perf_counter() - t0))
    wall = time.perf_counter() - t0
    collector.shutdown()
    quads = quadruples_of(actor.module[0].module.flc).detach()
    return dict(quads=quads, sim_steps=iterations * frames, iterations=iterations, wall_s=wall,
                curve=torch.stack(curve), actor=actor)


def _episode_returns(reward: Tensor, done: Tensor) -> Tensor:
    """``[G]`` mean return of the trials that ended in the window (``reward``, ``done``
    ``[E, G, T]``; every env's first trial starts with the window, so each ended trial is whole)."""
    acc = torch.zeros(reward.shape[:2])
    tot = torch.zeros(reward.shape[:2])
    for t in range(reward.shape[-1]):  # T steps, logging only
        acc = acc + reward[..., t]
        tot = tot + torch.where(done[..., t], acc, torch.zeros_like(acc))
        acc = torch.where(done[..., t], torch.zeros_like(acc), acc)
    n = done.sum((0, 2)).double()
    return torch.where(n > 0, tot.sum(0).double() / n.clamp_min(1), torch.full_like(n, float("nan")))
