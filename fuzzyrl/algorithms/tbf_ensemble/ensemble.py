r"""P4's ensemble of Fuzzy ART learners voting for action intervals (Quintia et al.).

``P`` independent ensembles (runs, seeds) of ``L`` learners each, in one batch. Learner ``l``
of run ``r`` has its own Fuzzy ART network (its states ``s^l``, vigilance drawn per learner), its
own random partition ``A^l`` of the action range into ``A`` intervals, a time-before-failure
table ``Q^l [K, A]`` (:mod:`fuzzyrl.algorithms.tbf_ensemble.tbf`), a control policy ``pi^l [K]`` (an interval per
state) and a gate ``U^l [K]`` in [0, 1]. Per step:

1. every active learner classifies the input (its ART learns; new states get the policy that
   is greedy in their initial random ``Q``, eq 14);
2. the learners vote (eq 15): action ``a`` gets :math:`\sum_l [a \in \pi^l(s^l)] (1 - U^l(s^l))`
   and the robot executes the most voted action (:func:`vote_counts`, :func:`select_segment`);
3. records ``(s^l, A^l_{a_t})`` are kept until a negative reward or ``H`` records; then the
   episode's Tbf update (:func:`fuzzyrl.algorithms.tbf_ensemble.tbf.backward_update_`) and the gate update
   (:func:`update_gate_`) run, and after a mistake each policy is mutated to its greedy choice
   where ``U > 0`` (:func:`mutate_`) and the voting subset grows (:class:`ActiveSubset`).

Dimension letters: ``P`` runs, ``L`` learners per run, ``K`` ART capacity, ``A`` intervals per
learner, ``E = L (A - 1) + 1`` elementary segments of the action range (the pieces cut by every
learner's interval edges: the vote is constant on each), ``H`` records per episode, ``I`` inputs.
The executed action is the midpoint of the winning segment; ties are broken at random with
probability proportional to the segment's width (uniform over the argmax set of eq 15).

Choices where P4 is silent (values in :class:`TbfEnsembleParams`, each marked *(choice)*):

* sizes: ``L = 100`` learners, an initial subset of 20 that grows by 5 after each mistake;
  learners outside the subset neither vote nor learn (P4: new learners "start learning from the
  moment they are incorporated"); ``A = 3`` intervals from uniform random cuts of
  ``[-0.8, 0.8]`` rad/s;
* the executed action is the midpoint of the most voted segment; ties go first to the count
  without the gate (so when ``U`` discards every vote, the policies still decide rather than a
  coin -- without this a run can lock in a state where every learner is gated and none can
  ever be ungated), then to a random segment with probability proportional to its width;
* ``U`` lives in [0, 1] (P4 defines it as {0, 1} but speaks of increasing and decreasing it):
  ``+1`` for the learners whose policy contained the executed action in the last 10 records
  before a failure (the stretch the robot backs up over), ``-0.5`` for those that did so 20 or
  more records before the end of an episode; the vote weight is ``1 - U`` (eq 15), and after a
  mistake every state with ``U > 0`` of an active learner takes the greedy interval;
* an episode ends at a negative reward or after 100 records (30 s); its targets come from one
  backward sweep (see :mod:`fuzzyrl.algorithms.tbf_ensemble.tbf` for how that differs from P4's literal loop);
* ``Q`` of every (state, interval) of the ART capacity is drawn in [-1, -0.95] at construction,
  so a new state's policy is greedy in random values (eq 14).

All randomness is keyed (:class:`fuzzyrl.rng.KeyedRNG`) on the global run and learner index, so
run ``i`` is the same alone or in a batch of 30.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from fuzzyrl.art import FuzzyART, fuzzy_art_learn_, fuzzy_art_predict
from fuzzyrl.config import ConfigError, check_choice, check_range
from fuzzyrl.rng import KeyedRNG

from .tbf import backward_update_, q_one_step_update_
from .voting import (
    ActiveSubset,
    action_segments,
    greedy_policy,
    mutate_,
    random_partitions,
    segment_intervals,
    select_segment,
    update_gate_,
    vote_counts,
)

__all__ = [
    "SCALINGS",
    "scale_inputs",
    "TbfEnsembleParams",
    "TbfEnsemble",
]

SCALINGS = ("eq18", "eq19")


def scale_inputs(x: Tensor, scaling: str, max_range: float = 8.0) -> Tensor:
    r"""P4's range scalings from ``[0, 8]`` m to ``[0, 1)``.

    ``"eq18"``: :math:`I = 1 / (1 + x) - 1/9`; ``"eq19"``: :math:`I = (8 - x)^2 e^{-x/1.5} / 64`.

    Args:
        x: ``[...]`` ranges (m); clipped to ``[0, max_range]`` first.
        scaling: ``"eq18"`` or ``"eq19"``.

    Returns:
        ``[...]`` in [0, 1].
    """
    x = x.clamp(0.0, max_range)
    if scaling == "eq18":
        return (1.0 / (1.0 + x) - 1.0 / 9.0).clamp(0.0, 1.0)
    if scaling == "eq19":
        return ((8.0 - x) ** 2 * torch.exp(-x / 1.5) / 64.0).clamp(0.0, 1.0)
    raise ValueError(f"scaling: {scaling!r} is not one of {SCALINGS}")


# ------------------------------------------------------------------------------ action intervals
# ------------------------------------------------------------------------------ the learner
@dataclass
class TbfEnsembleParams:
    """Hyper-parameters of :class:`TbfEnsemble`. *(choice)* marks values P4 does not give."""

    learners: int = 100
    """``L``, learners per ensemble (P4 calls it N) *(choice)*"""
    subset: int = 20
    """learners in the initial voting subset (P4's M < N) *(choice)*"""
    grow: int = 5
    """learners added to the subset after each mistake *(choice: P4 says "some")*"""
    intervals: int = 3
    """``A``, action intervals per learner *(choice: in 24 trial runs with eq 19, 3 intervals
    learned within 45 simulated minutes in 15, 5 intervals in 9)*"""
    action_range: tuple[float, float] = (-0.8, 0.8)
    """the action space (angular velocity, rad/s) *(choice)*"""
    capacity: int = 192
    """``K``, ART categories per learner; when full, inputs go to the winner (``on_full="winner"``)"""
    rho: tuple[float, float] = (0.86, 0.92)
    """vigilance range, drawn uniformly per learner (P4: eq 18 0.86-0.92, eq 19 0.80-0.92)"""
    art_beta: float = 0.0
    """ART learning rate (P4: 0)"""
    beta_l: float = 0.25
    """``beta_L``, Q learning rate (P4: 0.25)"""
    lam: float = 0.5
    """``lambda`` of the backward Tbf recursion (P4: 0.5)"""
    q_init: tuple[float, float] = (-1.0, -0.95)
    """initial Q range (P4: [-1, -0.95])"""
    q_update: str = "episode"
    """``"episode"`` (P4's backward update, used in its experiments) or ``"one_step"`` (eq 16-17)"""
    episode_steps: int = 100
    """``H``, the maximum records of an episode before the update runs without a failure *(choice)*"""
    gate: bool = True
    """use ``U`` in the vote (eq 15); False: every active learner votes with weight 1 (``U`` still
    drives mutation)"""
    gate_near: int = 10
    """records before a failure whose voters get ``U`` increased *(choice: the stretch the robot
    backs up over)*"""
    gate_far: int = 20
    """records from the episode's end beyond which voters get ``U`` decreased *(choice)*"""
    gate_up: float = 1.0
    """``U`` increase (1: binary, ``U`` in {0, 1} as P4 defines it)"""
    gate_down: float = 0.5
    """``U`` decrease *(choice)*"""

    def __post_init__(self):
        check_range("ensemble.learners", self.learners, 2)
        check_range("ensemble.subset", self.subset, 1, self.learners)
        check_range("ensemble.grow", self.grow, 0)
        check_range("ensemble.intervals", self.intervals, 2)
        check_range("ensemble.capacity", self.capacity, 1)
        check_range("ensemble.art_beta", self.art_beta, 0.0, 1.0)
        check_range("ensemble.beta_l", self.beta_l, 0.0, 1.0, low_open=True)
        check_range("ensemble.lam", self.lam, 0.0, 1.0)
        check_range("ensemble.episode_steps", self.episode_steps, 1)
        check_range("ensemble.gate_up", self.gate_up, 0.0, 1.0)
        check_range("ensemble.gate_down", self.gate_down, 0.0, 1.0)
        for key in ("action_range", "rho", "q_init"):
            for v in getattr(self, key):
                check_range(f"ensemble.{key}", v)  # finite numbers
        lo, hi = self.action_range
        if not hi > lo:
            raise ConfigError(f"ensemble.action_range: expected (low, high) with high > low, got {list(self.action_range)}")
        if not (0 <= self.rho[0] <= self.rho[1] <= 1):
            raise ConfigError(f"ensemble.rho: expected 0 <= low <= high <= 1, got {list(self.rho)}")
        if not (-1 <= self.q_init[0] <= self.q_init[1] < 0):
            raise ConfigError(f"ensemble.q_init: expected -1 <= low <= high < 0, got {list(self.q_init)}")
        check_choice("ensemble.q_update", self.q_update, ["episode", "one_step"])
        if not (0 <= self.gate_near <= self.gate_far):
            raise ConfigError(f"ensemble.gate_near, ensemble.gate_far: expected 0 <= near <= far, "
                              f"got {self.gate_near}, {self.gate_far}")


class TbfEnsemble(nn.Module):
    """``P`` ensembles of ``L`` P4 learners (state as buffers; the maths in the functions above).

    Args:
        num_inputs: ``I``, scaled sensor inputs in [0, 1].
        runs: ``P``.
        params: :class:`TbfEnsembleParams`.
        period: ``T``, the control period [s] of the world the ensemble drives (P4: 0.3).
        seed: base seed; first_run: global index of run 0 (keys the random streams, so a run
            is the same in any batch).

    Per step: ``states = observe(x, mask)``, ``action, seg = act(states, mask)``, then after
    the simulator step ``mistake = record(states, seg, reward, mask)``. :meth:`freeze` stops
    all learning (for evaluation).
    """

    def __init__(self, num_inputs: int, runs: int, params: TbfEnsembleParams, *, period: float, seed: int = 0,
                 first_run: int = 0, device: str | torch.device = "cpu"):
        super().__init__()
        p = self.params = params
        self.period = float(period)  # T [s], the world's control period (P4: 0.3)
        P, L, K, A, H = runs, p.learners, p.capacity, p.intervals, p.episode_steps
        self.P, self.L = P, L
        self.seed, self.first_run = int(seed), int(first_run)
        run_ids = torch.arange(first_run, first_run + P, device=device)
        learner_ids = (run_ids.unsqueeze(1) * L + torch.arange(L, device=device)).reshape(-1)
        lrng = KeyedRNG(4 * self.seed + 1, learner_ids)
        rho = p.rho[0] + (p.rho[1] - p.rho[0]) * lrng.uniform()
        self.art = FuzzyART(num_inputs, K, rho=rho.view(P, L), beta=p.art_beta, batch_shape=(P, L),
                            on_full="winner", device=device)
        self.register_buffer("edges", random_partitions(lrng.uniform((A - 1,)).view(P, L, A - 1), *p.action_range))
        q0 = p.q_init[0] + (p.q_init[1] - p.q_init[0]) * lrng.uniform((K, A))
        self.register_buffer("q", q0.view(P, L, K, A))
        self.register_buffer("gate", torch.zeros(P, L, K, device=device))
        self.register_buffer("policy", greedy_policy(self.q))  # eq 14
        sub = ActiveSubset.random(KeyedRNG(4 * self.seed + 2, run_ids), L, p.subset)
        self.register_buffer("rank", sub.rank)
        self.register_buffer("size", sub.size)
        self.register_buffer("tie_counter", torch.zeros(P, dtype=torch.long, device=device))
        self.register_buffer("ep_state", torch.full((P, L, H), -1, dtype=torch.long, device=device))
        self.register_buffer("ep_action", torch.full((P, L, H), -1, dtype=torch.long, device=device))
        self.register_buffer("ep_voted", torch.zeros(P, L, H, dtype=torch.bool, device=device))
        self.register_buffer("ep_len", torch.zeros(P, dtype=torch.long, device=device))
        self.register_buffer("pending", torch.zeros(P, dtype=torch.bool, device=device))  # one-step mode
        self.register_buffer("mistakes", torch.zeros(P, dtype=torch.long, device=device))
        self.register_buffer("mutations", torch.zeros(P, dtype=torch.long, device=device))
        self._run_ids = run_ids
        mids, widths = action_segments(self.edges)
        self.mids, self.widths = mids, widths
        self.seg_interval = segment_intervals(self.edges, mids)  # [P, L, E] (derived, not saved)
        self.register_buffer("prev_state", torch.full((P, L), -1, dtype=torch.long, device=device))
        self.register_buffer("prev_action", torch.full((P, L), -1, dtype=torch.long, device=device))
        self._frozen: tuple[Tensor, Tensor] | None = None
        self._choice = torch.zeros(P, L, dtype=torch.long, device=device)

    # ---- views
    @property
    def subset(self) -> ActiveSubset:
        return ActiveSubset(self.rank, self.size)

    @property
    def active(self) -> Tensor:
        """``[P, L]`` bool: learners in the voting subset."""
        return self.rank < self.size.unsqueeze(1)

    @property
    def frozen(self) -> bool:
        return self._frozen is not None

    def freeze(self) -> None:
        """Stop learning: ART classifies without creating states; Q, U, policies, subset fixed."""
        w = self.art.weights.detach().reshape(-1, *self.art.weights.shape[-2:])
        kmax = max(1, int(self.art.count.max()))
        scratch = w[:, :kmax].clone()
        used = torch.arange(kmax, device=w.device) < self.art.count.reshape(-1, 1)
        scratch[~used] = 1.0  # activation 0.5 for every input: never beats a real category in practice
        # stored feature-major (the native kernel reads categories contiguously), viewed [PL, K, 2I] (P·L networks flattened)
        scratch = scratch.transpose(1, 2).contiguous().transpose(1, 2)
        self._frozen = (scratch, torch.full((w.shape[0],), kmax, dtype=torch.long, device=w.device))

    # ---- one step
    @torch.no_grad()
    def observe(self, x: Tensor, mask: Tensor) -> Tensor:
        """Classify ``x [P, I]`` (scaled, in [0, 1]) for the runs in ``mask [P]``.

        Returns ``states [P, L]`` long, -1 for learners outside the subset or masked runs. In
        ``"one_step"`` mode the pending transition of each run is updated with these states.
        """
        act = self.active & mask.unsqueeze(1)
        if self._frozen is None:
            cat = self.art.learn(x[:, None, None, :], active=act, check=False).category[..., 0]
        else:
            cat = self._frozen_states(x, act)
        if self.params.q_update == "one_step" and self._frozen is None:
            upd = (self.pending & mask).unsqueeze(1) & act
            q = self.q.view(-1, *self.q.shape[-2:])
            q_one_step_update_(q, self.prev_state.reshape(-1), self.prev_action.reshape(-1),
                               torch.zeros(()), cat.reshape(-1), beta=self.params.beta_l, mask=upd.reshape(-1))
            self.pending &= ~mask
        return torch.where(act, cat, torch.full_like(cat, -1))

    def _frozen_states(self, x: Tensor, act: Tensor) -> Tensor:
        w, full = self._frozen
        coded = torch.cat([x, 1 - x], dim=-1)[:, None, :].expand(-1, self.L, -1).reshape(-1, 1, w.shape[-1])
        flat_act = act.reshape(-1)
        cat = fuzzy_art_learn_(w, full.clone(), coded, self.art.rho.reshape(-1), 0.0, on_full="winner",
                               active=flat_act, check=False).category[:, 0]
        stray = flat_act & (cat >= self.art.count.reshape(-1))  # an all-ones filler row won: redo exactly
        if bool(stray.any()):
            idx = torch.nonzero(stray).flatten()
            wf = self.art.weights.reshape(-1, *self.art.weights.shape[-2:])
            c, _ = fuzzy_art_predict(wf[idx], self.art.count.reshape(-1)[idx], coded[idx], self.art.rho.reshape(-1)[idx])
            cat[idx] = c[:, 0]
        return cat.view(self.P, self.L)

    @torch.no_grad()
    def act(self, states: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
        """Vote (eq 15). ``states [P, L]`` from :meth:`observe`; ``mask [P]`` runs deciding now.

        Returns ``action [P]`` (the winning segment's midpoint, in ``action_range`` units) and
        ``seg [P]`` long (its index; feed it to :meth:`record`).
        """
        valid = states >= 0
        s = states.clamp_min(0).unsqueeze(-1)
        choice = self.policy.gather(2, s).squeeze(-1)
        plain = valid.to(self.q.dtype)
        u = KeyedRNG(4 * self.seed + 3, self._run_ids, self.tie_counter).uniform((self.widths.shape[1],), mask)
        self.tie_counter.add_(mask.long())
        plain_votes = vote_counts(choice, self.seg_interval, plain)
        if self.params.gate:  # eq 15; ties (e.g. every vote discarded) go to the ungated count
            weight = plain * (1.0 - self.gate.gather(2, s).squeeze(-1))
            votes = vote_counts(choice, self.seg_interval, weight)
            seg = select_segment(votes, self.widths, u, secondary=plain_votes)
        else:
            seg = select_segment(plain_votes, self.widths, u)
        self._choice = choice
        return self.mids.gather(1, seg.unsqueeze(1)).squeeze(1), seg

    @torch.no_grad()
    def record(self, states: Tensor, seg: Tensor, reward: Tensor, mask: Tensor) -> Tensor:
        """Store the step of the runs in ``mask [P]`` (reward ``[P]`` of the executed action) and,
        where an episode ends (a negative reward or ``H`` records), learn from it.

        Returns ``mistake [P]`` bool (``mask & reward < 0``).
        """
        mistake = mask & (reward < 0)
        if self._frozen is not None:
            return mistake
        executed = self.seg_interval.gather(2, seg.view(-1, 1, 1).expand(-1, self.L, 1)).squeeze(-1)  # [P, L]
        valid = states >= 0
        voted = valid & (self._choice == executed)
        col = self.ep_len.clamp_max(self.params.episode_steps - 1).view(-1, 1, 1).expand(-1, self.L, 1)
        m3 = mask.view(-1, 1, 1)
        self.ep_state.scatter_(2, col, torch.where(m3, states.unsqueeze(-1), self.ep_state.gather(2, col)))
        self.ep_action.scatter_(2, col, torch.where(m3, executed.unsqueeze(-1), self.ep_action.gather(2, col)))
        self.ep_voted.scatter_(2, col, torch.where(m3, voted.unsqueeze(-1), self.ep_voted.gather(2, col)))
        self.ep_len.add_(mask.long())
        if self.params.q_update == "one_step":
            self._one_step_record(states, executed, reward, mask)
        ended = mistake | (mask & (self.ep_len >= self.params.episode_steps))
        if bool(ended.any()):
            self._end_episode(ended, mistake)
        return mistake

    def _one_step_record(self, states, executed, reward, mask) -> None:
        fail = mask & (reward < 0)
        q = self.q.view(-1, *self.q.shape[-2:])
        upd = fail.unsqueeze(1) & (states >= 0)
        q_one_step_update_(q, states.reshape(-1), executed.reshape(-1), torch.full((), -1.0).expand(q.shape[0]),
                           states.reshape(-1), beta=self.params.beta_l, mask=upd.reshape(-1))
        keep = mask.unsqueeze(1)
        self.prev_state.copy_(torch.where(keep, states, self.prev_state))
        self.prev_action.copy_(torch.where(keep, executed, self.prev_action))
        self.pending |= mask & ~fail

    def _end_episode(self, ended: Tensor, mistake: Tensor) -> None:
        """Learn from the episodes of the runs in ``ended [P]`` (only their rows are touched)."""
        p, L, H = self.params, self.L, self.params.episode_steps
        runs = torch.nonzero(ended).flatten()
        n_ended = runs.numel()
        q = self.q.index_select(0, runs).view(n_ended * L, *self.q.shape[-2:])
        gate = self.gate.index_select(0, runs).view(n_ended * L, -1)
        policy = self.policy.index_select(0, runs).view(n_ended * L, -1)
        states = self.ep_state.index_select(0, runs).view(n_ended * L, H)
        actions = self.ep_action.index_select(0, runs).view(n_ended * L, H)
        voted = self.ep_voted.index_select(0, runs).view(n_ended * L, H)
        lm = self.active.index_select(0, runs).reshape(-1)  # learners in the subset
        length = self.ep_len.index_select(0, runs).unsqueeze(1).expand(n_ended, L).reshape(-1)
        fail_run = mistake.index_select(0, runs)
        failed = fail_run.unsqueeze(1).expand(n_ended, L).reshape(-1)
        if p.q_update == "episode":
            backward_update_(q, states, actions, length, failed, beta=p.beta_l, lam=p.lam, period=self.period, mask=lm)
        update_gate_(gate, states, voted, length, failed, near=p.gate_near, far=p.gate_far, up=p.gate_up,
                     down=p.gate_down, mask=lm)
        changed = mutate_(policy, q, gate, lm & failed)  # after a mistake: pi <- pi* where U > 0
        self.q.index_copy_(0, runs, q.view(n_ended, L, *q.shape[-2:]))
        self.gate.index_copy_(0, runs, gate.view(n_ended, L, -1))
        self.policy.index_copy_(0, runs, policy.view(n_ended, L, -1))
        self.mutations.index_add_(0, runs, changed.view(n_ended, L).sum(1))
        self.mistakes.add_(mistake.long())
        self.subset.grow(mistake, p.grow)
        self.ep_len.masked_fill_(ended, 0)
        self.ep_state.masked_fill_(ended.view(-1, 1, 1), -1)
        self.ep_action.masked_fill_(ended.view(-1, 1, 1), -1)
        self.ep_voted.masked_fill_(ended.view(-1, 1, 1), False)

    # ---- bookkeeping
    def categories(self) -> Tensor:
        """``[P, L]`` long: states created by each learner's ART."""
        return self.art.count

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        out = super().load_state_dict(state_dict, strict=strict, assign=assign)
        self._frozen = None
        return out
