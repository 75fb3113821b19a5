"""P1's on-line GA fuzzy classifier system for ``P`` robots learning side by side.

:class:`OnlineFCS` is a batched state machine. Each learner (robot) is in one phase:

* ``FREE``  -- driving with its hierarchical controller, recording its actions (STM);
* ``BACK``  -- after a collision, replaying the STM in reverse: First Backing (FB) until the front
  is at least ``W`` away and the sides ``X1 = L1 - W``, ``X2 = L2 - W``; then Second Backing (SB)
  a further ``2 x FB``. The SB point is where every trial of this *situation* starts;
* ``TRIAL`` -- driving from the SB point with a candidate rule base: a long-term-memory chunk
  (most recent first) or a GA offspring. A collision ends the trial (its distance is the
  fitness signal); ``W + pi W / 2 + L`` collision-free metres (eq 10) solve the situation;
* ``DONE``  -- escaped (reached the goal or left the maze).

Where P1 leaves a choice or our first reading of it strayed (issue #15), :class:`FCSParams` has
a switch, its default the reading measured best (``benchmarks/results/p1_2026-12-21.md``, and
for ``side_default`` the 30-seed FB/SB sweep of ``benchmarks/results/p1_fbsb_2026-12-22.md``):
``side_default`` (what L1, L2 are), ``ltm_store_changed`` / ``ltm_slots`` (what a chunk holds),
``wrong_turn`` (offspring against the sensor-narrowed direction), ``solve_clear`` (when eq 10's
distance ends a situation) and ``give_up_after`` (a situation nothing solves).

It talks to the world through tensors only (no simulator import): :meth:`react` takes an
:class:`Observation` after each step and returns the robots to teleport back to their SB point
(a real robot would drive back; in simulation the start is restored exactly), :meth:`command`
returns wheel speeds, :meth:`record` stores the executed ones. Every learner has its own
rule bases, STM, LTM and counters in padded tensors, its own random stream
(:class:`~fuzzyrl.rng.KeyedRNG`), and may have its own GA parameters (``pc``, ``pm``), so
parameter sweeps run as one batch. The only Python loop is over time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from fuzzyrl import ga
from fuzzyrl.config import check_choice, check_range
from fuzzyrl.fuzzy.hierarchy import HierarchicalController
from fuzzyrl.rng import KeyedRNG

from . import blame
from .hflc import P1_LEARNED, set_learned_consequents_
from .memory import LongTermMemory

__all__ = ["FCSParams", "PER_LEARNER", "SIDE_DEFAULTS", "WRONG_TURN", "Observation", "OnlineFCS", "FREE", "BACK", "TRIAL", "DONE"]

FREE, BACK, TRIAL, DONE = 0, 1, 2, 3
_FIRED = 1e-6  # a rule "fired" above this strength
SIDE_DEFAULTS = ("diagonal", "length")
"""the choices of :attr:`FCSParams.side_default`"""
WRONG_TURN = ("allow", "mirror", "skip")
"""the choices of :attr:`FCSParams.wrong_turn` (a per-learner value is an index into this)"""


@dataclass
class FCSParams:
    """Learning parameters of :class:`OnlineFCS` (the robot's size comes from the world).

    ``pc``, ``pm``, ``adaptive`` and ``length_factor`` may differ per learner: pass tensors
    ``[P]`` in ``OnlineFCS(per_learner=...)`` (a trainer's parameter sweep).
    """

    side_l1: float | None = None
    """L1 [m] for X1 = L1 - W (default: from ``side_default``)"""
    side_l2: float | None = None
    """L2 [m] for X2 = L2 - W (default: from ``side_default``)"""
    side_default: str = "length"
    """L1 = L2 where not given (a *(choice)*: P1's figure 8 that defines L1, L2 is illegible):
    ``"length"`` = the robot length (X1 = X2 = 0 for a robot as long as it is wide, so the side
    condition of FB never binds; eq 10 = 0.893 m for P1's 25 cm robot), or ``"diagonal"`` =
    sqrt(W^2 + length^2), the reach of the far corner of a W x length body turning about one side
    (X1 = X2 = 0.10 m, eq 10 = 0.996 m; the default from issue #15 until 2026-12-22). L also enters
    eq 10 as max(L1, L2). Measured (``benchmarks/results/p1_fbsb_2026-12-22.md``, 30 seeds per arm):
    generations rise with L (0.25, 0.30, 0.354, 0.45 m); "length" vs "diagonal" 19 vs 14 of 30
    escape the complex maze at 57.8 vs 85.1 generations, and 17 vs 17 of 36 pass the corridors at
    52.2 vs 78.4 (Mann-Whitney p = 0.048 all learners, 0.033 escaped)"""
    stm_size: int = 2000
    """short-term memory: actions kept for backing"""
    ltm_capacity: int = 2000
    """long-term memory chunks per learner"""
    ltm_slots: int = 0
    """rules per chunk at most (0: every learnable rule, 45 in P1's HFLC)"""
    ltm_store_changed: bool = True
    """a chunk holds the rules whose consequents the solved situation changed, as P1 stores them
    (false: the rules the GA wrote to, changed or not, lowest ids first, at most ``ltm_slots``;
    before issue #15, with ``ltm_slots=8``)"""
    use_ltm: bool = True
    """try long-term-memory chunks before the GA (P1 experiment 2 switches it off)"""
    ltm_relapse_tabu: int = 4
    """after a *relapse* (a collision within one eq-10 distance of the last solved situation),
    skip chunks that solved one of the last this-many situations: otherwise a few chunks can take
    turns 'solving' the same corner forever (0: off)"""
    pc: float = 1.0
    """crossover probability, in [0, 1]"""
    pm: float = 0.5
    """mutation probability, in [0, 1]: the base of eq 9, or the fixed rate when adaptive is off"""
    adaptive: bool = True
    """eq 9 adaptive mutation (else the fixed ``pm``)"""
    length_factor: float = 1.0
    """multiplies the robot length in eq 9 (P1 fig 13-16 try 1/3, 1/2, 2)"""
    fitness_constant: float = 1.0
    """Const of eq 5 and 6"""
    fr_iterations: int = 3
    """GA generations with the First Replacement (SB rules) before the Second (FB + SB)"""
    halve_after: int = 6
    """generations without a solution before the situation's distance is halved (repeats)"""
    wrong_turn: str = "skip"
    """offspring that turn against the sensor-narrowed direction (P1 step 7): ``"skip"`` -- not
    tried, as in P1: up to ``turn_draws`` offspring are drawn per replaced rule and the first that
    does not turn the wrong way is used (none: the rule keeps its consequent); ``"mirror"`` --
    left and right swapped (before issue #15); ``"allow"`` -- no narrowing"""
    turn_draws: int = 8
    """offspring drawn per replaced rule with ``wrong_turn="skip"``"""
    solve_clear: bool = False
    """true: a trial solves its situation once it has gone eq 10's distance *and* the robot is
    again as clear as at SB (front >= 2 W, left >= X1, right >= X2: the state eq 10 is derived
    from), or has gone ``solve_cap`` times eq 10's distance. False (P1: eq 10's distance alone):
    a situation often counts as solved mid-turn, yet measured on the complex maze (issue #15)
    true needs more GA generations (91.9 vs 78.1 to escape), though less simulated time"""
    solve_cap: float = 2.0
    """with ``solve_clear``: a trial this many times eq 10's distance long solves anyway"""
    give_up_after: int = 30
    """a situation still unsolved after this many GA generations ends at the next failed trial:
    its rule base is restored and the collision starts a new situation from where it happened
    (backing on from there), since a trial start from which every rule base crashes at once
    never ends otherwise (0: never, as P1 and before issue #15)"""
    min_backing: float = 0.125
    """FB is at least this far back [m] (else a side scrape with a clear front gives FB = 0)"""
    back_speed: float = 0.15
    """reverse speed [m/s] once the STM's recorded actions are used up"""
    max_backing: float = 2.0
    """FB and SB each stop after this many metres of backing [m]"""
    max_backing_steps: int = 1500
    """FB and SB each stop after this many control steps of backing (0: no limit): a robot wedged
    so that it cannot move back never reaches ``max_backing`` (one corridor learner of issue #15's
    runs backed for 100 000 steps); 1500 steps is 2 m at the slowest speed set with room to spare"""

    def __post_init__(self):
        for key in ("side_l1", "side_l2"):
            if getattr(self, key) is not None:
                check_range(f"fcs.{key}", getattr(self, key), 0.0, 10.0)
        check_choice("fcs.side_default", self.side_default, SIDE_DEFAULTS)
        check_range("fcs.stm_size", self.stm_size, 10)
        check_range("fcs.ltm_capacity", self.ltm_capacity, 1)
        check_range("fcs.ltm_slots", self.ltm_slots, 0)
        check_range("fcs.ltm_relapse_tabu", self.ltm_relapse_tabu, 0)
        check_range("fcs.pc", self.pc, 0.0, 1.0)
        check_range("fcs.pm", self.pm, 0.0, 1.0)
        check_range("fcs.length_factor", self.length_factor, 0.0, 100.0, low_open=True)
        check_range("fcs.fr_iterations", self.fr_iterations, 0)
        check_range("fcs.halve_after", self.halve_after, 1)
        check_choice("fcs.wrong_turn", self.wrong_turn, WRONG_TURN)
        check_range("fcs.turn_draws", self.turn_draws, 1, 64)
        check_range("fcs.solve_cap", self.solve_cap, 1.0, 100.0)
        check_range("fcs.give_up_after", self.give_up_after, 0)
        check_range("fcs.min_backing", self.min_backing, 0.0, 10.0)
        check_range("fcs.back_speed", self.back_speed, 0.0, 10.0, low_open=True)
        check_range("fcs.max_backing", self.max_backing, 0.0, 100.0, low_open=True)
        check_range("fcs.max_backing_steps", self.max_backing_steps, 0)


PER_LEARNER = ("pc", "pm", "adaptive", "length_factor", "use_ltm", "side_l1", "side_l2", "ltm_slots", "ltm_store_changed",
               "wrong_turn", "solve_clear", "solve_cap", "give_up_after")
"""The :class:`FCSParams` fields that may be given per learner (``OnlineFCS(per_learner=...)``);
``wrong_turn`` as an index into :data:`WRONG_TURN`."""


def side_reach(side_default: str, width: float, length: float) -> float:
    """L1 = L2 [m] where :class:`FCSParams` leaves them ``None``: the robot ``length`` or the
    ``diagonal`` sqrt(width^2 + length^2) (see :attr:`FCSParams.side_default`)."""
    return {"diagonal": (width * width + length * length) ** 0.5, "length": length}[side_default]


class Observation(NamedTuple):
    """What the learners see after a step (all ``[P, ...]``)."""

    sensors: Tensor
    """``[P, 8]`` LFS, MFS, RFS, LSF, LSB, RSF, RSB [m] and goal bearing [rad, + = right]."""
    bumper: Tensor
    """``[P]`` bool: the last step hit something."""
    escaped: Tensor
    """``[P]`` bool: reached the goal / left the maze."""
    odometry: Tensor
    """``[P]`` path length driven [m] (forward and backward)."""
    pose: Tensor
    """``[P, 3]`` x, y [m], heading [rad]."""


def _per_member(value, n: int, dtype, device) -> Tensor:
    t = torch.as_tensor(value, dtype=dtype, device=device)
    return t.expand(n).clone() if t.dim() == 0 else t.to(dtype).clone()


class OnlineFCS:
    """P learners, each with its own HFLC consequents, STM, LTM and GA state.

    Args:
        hflc: a population :class:`HierarchicalController` with ``batch_shape=(P,)`` (P1's, from
            :func:`~.hflc.p1_hflc`); its learned behaviours' consequents are edited
            in place.
        params: :class:`FCSParams`.
        robot_width, robot_length: the robot's W and length [m] (the world's; eq 9, 10, backing).
        seed: random seed; ``members`` the learners' global ids (their random streams).
        per_learner: ``{field: [P] tensor}`` for the fields in :data:`PER_LEARNER` that differ
            per learner (a parameter sweep in one batch); the others come from ``params``.
    """

    def __init__(
        self,
        hflc: HierarchicalController,
        params: FCSParams,
        *,
        robot_width: float,
        robot_length: float,
        seed: int = 0,
        members: Tensor | None = None,
        per_learner: dict[str, Tensor] | None = None,
    ):
        (P,) = hflc.batch_shape
        per_learner = dict(per_learner or {})
        unknown = set(per_learner) - set(PER_LEARNER)
        if unknown:
            raise ValueError(f"per_learner: {sorted(unknown)} are not among {list(PER_LEARNER)}")
        self.hflc, self.p = hflc, params
        self.width, self.length = float(robot_width), float(robot_length)
        dev = hflc.default.device
        self.device = dev
        self.P = P
        self.R = hflc.num_rules
        members = torch.arange(P, device=dev) if members is None else members.to(dev)
        self.rng = KeyedRNG(seed, members)
        self.learnable = torch.zeros(self.R, dtype=torch.bool, device=dev)
        for name in P1_LEARNED:
            b = hflc.behaviour_names.index(name)
            self.learnable[hflc.rule_offsets[b] : hflc.rule_offsets[b + 1]] = True
        f32 = dict(device=dev, dtype=torch.float32)
        W, length = self.width, self.length
        side = side_reach(params.side_default, W, length)
        value = {k: per_learner.get(k, getattr(params, k)) for k in PER_LEARNER}
        value["side_l1"] = side if value["side_l1"] is None else value["side_l1"]
        value["side_l2"] = side if value["side_l2"] is None else value["side_l2"]
        if "wrong_turn" not in per_learner:
            value["wrong_turn"] = WRONG_TURN.index(params.wrong_turn)
        f, b, i = torch.float32, torch.bool, torch.long
        dtypes = dict(pc=f, pm=f, adaptive=b, length_factor=f, use_ltm=b, side_l1=f, side_l2=f, ltm_slots=i,
                      ltm_store_changed=b, wrong_turn=i, solve_clear=b, solve_cap=f, give_up_after=i)
        for k in PER_LEARNER:  # [P] tensors, one value per learner
            setattr(self, k, _per_member(value[k], P, dtypes[k], dev))
        self.x1, self.x2 = self.side_l1 - W, self.side_l2 - W  # [P] m
        L12 = torch.maximum(self.side_l1, self.side_l2).double()  # eq 10 summed in float64, as a float would be
        self.base_criterion = blame.situation_distance(W, L12).float()  # [P] m
        n_learnable = int(self.learnable.sum())
        # chunk slots per learner (0: every learnable rule); the memory holds the largest
        self.ltm_slots = torch.where(self.ltm_slots > 0, self.ltm_slots.clamp_max(n_learnable), n_learnable)
        slots = int(self.ltm_slots.max())
        z = lambda *s, **kw: torch.zeros(*s, **(f32 | kw))  # noqa: E731
        L = dict(dtype=torch.long)
        self.phase = torch.zeros(P, dtype=torch.long, device=dev)
        # short-term memory (ring buffer of executed wheel speeds)
        self.stm = z(P, params.stm_size, 2)
        self.stm_count = z(P, **L)
        self.stm_head = z(P, **L)
        # backing
        self.back_ptr = z(P, **L)
        self.back_stage = z(P, **L)  # 0: to FB, 1: to SB
        self.back_start = z(P)
        self.fb_dist = z(P)
        self.fb_step = z(P, **L)  # back_ptr when FB was reached
        # situation
        self.fb_sensors = z(P, 8)
        self.sb_sensors = z(P, 8)
        self.sb_pose = z(P, 3)
        self.fb_fired = z(P, self.R, dtype=torch.bool)
        self.sb_fired = z(P, self.R, dtype=torch.bool)
        self.blamed_fb = torch.full((P, 2), -1, device=dev)
        self.blamed_sb = torch.full((P, 2), -1, device=dev)
        self.direction = torch.ones(P, dtype=torch.long, device=dev)
        self.criterion = self.base_criterion.clone()
        self.sit_gen = z(P, **L)
        self.d_old = z(P)
        self.trial_start = z(P)
        self.trial_kind = z(P, **L)  # 0 none, 1 LTM chunk, 2 GA
        self.trial_slot = torch.full((P,), -1, device=dev)
        self.base_cons = self.consequents().clone()
        self.best_cons = self.base_cons.clone()
        self.best_fit = torch.full((P,), -1.0, **f32)
        self.modified = z(P, self.R, dtype=torch.bool)
        self.ltm = LongTermMemory(P, params.ltm_capacity, slots, 2, device=dev)
        self.ltm_queue = torch.full((P, params.ltm_capacity), -1, device=dev)
        self.ltm_pos = z(P, **L)
        # counters P1 reports
        self.initial_cons = self.base_cons.clone()
        self.generations = z(P, **L)
        self.ltm_trials = z(P, **L)
        self.ltm_hits = z(P, **L)
        self.situations = z(P, **L)
        self.solved = z(P, **L)
        self.escape_step = torch.full((P,), -1, device=dev)
        self.solve_odometry = torch.full((P,), -1e9, **f32)
        self.relapse = z(P, dtype=torch.bool)
        self.gave_up = z(P, **L)  # situations ended by give_up_after
        self._odometry = z(P)
        self.steps = 0
        self.trials: list[dict] = []  # one record per finished trial (for curves, fig 22)

    def drive_on(self, mask: Tensor) -> None:
        """The learners in ``mask [P]`` start driving afresh after their robot was moved (its
        odometry restarted, e.g. into a curriculum's next map): free driving, an empty STM, no
        backing, trial or relapse pending. Rule bases, LTM and counters are kept (a trial that had
        just escaped keeps its rule base)."""
        self.phase = torch.where(mask, FREE, self.phase)
        self.stm_count = torch.where(mask, 0, self.stm_count)
        self.back_ptr = torch.where(mask, 0, self.back_ptr)
        self.trial_kind = torch.where(mask, 0, self.trial_kind)
        self.relapse = torch.where(mask, False, self.relapse)
        self.solve_odometry = torch.where(mask, -1e9, self.solve_odometry)  # far from any solve

    # ---------------------------------------------------------------------------- rule bases
    def consequents(self) -> Tensor:
        """``[P, R, 2]`` long: every rule's (left, right) set index (goal seeking included)."""
        return torch.cat([self.hflc.behaviours[n].consequents for n in self.hflc.behaviour_names], dim=1)

    def set_consequents(self, cons: Tensor, mask: Tensor) -> None:
        """Write ``cons [P, R, 2]`` into the learned behaviours for the masked learners."""
        set_learned_consequents_(self.hflc, cons, mask)

    def rules_changed(self) -> dict[str, Tensor]:
        """Per learned behaviour, ``[P]`` rules whose consequents differ from the start."""
        diff = (self.consequents() != self.initial_cons).any(-1)
        out = {}
        for b, name in enumerate(self.hflc.behaviour_names):
            if name in P1_LEARNED:
                out[name] = diff[:, self.hflc.rule_offsets[b] : self.hflc.rule_offsets[b + 1]].sum(-1)
        return out

    # ---------------------------------------------------------------------------- acting
    @torch.no_grad()
    def command(self, sensors: Tensor) -> Tensor:
        """``sensors [P, 8] -> wheel speeds [P, 2]`` m/s for this step (all phases)."""
        drive = self.hflc(sensors.unsqueeze(1)).squeeze(1)
        idx = torch.remainder(self.stm_head - 1 - self.back_ptr, self.p.stm_size)
        replay = -self.stm[torch.arange(self.P, device=self.device), idx]
        # past the recorded actions: keep backing straight (a real robot would do the same)
        replay = torch.where((self.back_ptr < self.stm_count).unsqueeze(-1), replay,
                             torch.full_like(replay, -self.p.back_speed))
        backing = (self.phase == BACK).unsqueeze(-1)
        out = torch.where(backing, replay, drive)
        return torch.where((self.phase == DONE).unsqueeze(-1), torch.zeros_like(out), out)

    @torch.no_grad()
    def record(self, executed: Tensor) -> None:
        """Store the executed speeds ``[P, 2]`` of driving learners; advance backing pointers."""
        driving = (self.phase == FREE) | (self.phase == TRIAL)
        rows = torch.arange(self.P, device=self.device)
        cur = self.stm[rows, self.stm_head]
        self.stm[rows, self.stm_head] = torch.where(driving.unsqueeze(-1), executed, cur)
        self.stm_head = torch.where(driving, (self.stm_head + 1) % self.p.stm_size, self.stm_head)
        self.stm_count = torch.where(driving, (self.stm_count + 1).clamp_max(self.p.stm_size), self.stm_count)
        self.back_ptr = torch.where(self.phase == BACK, self.back_ptr + 1, self.back_ptr)
        self.steps += 1

    # ---------------------------------------------------------------------------- events
    @torch.no_grad()
    def react(self, obs: Observation) -> tuple[Tensor, Tensor]:
        """Handle this step's events. Returns ``(teleport [P] bool, poses [P, 3])``: robots to
        put back at their situation's start (SB) before the next command."""
        P = self.P
        teleport = torch.zeros(P, dtype=torch.bool, device=self.device)
        active = self.phase != DONE
        escaped = obs.escaped & active
        if bool(escaped.any()):
            self.phase = torch.where(escaped, DONE, self.phase)
            self.escape_step = torch.where(escaped, self.steps, self.escape_step)
        self._odometry = obs.odometry
        dist = obs.odometry - self.trial_start  # path length, as P1's average wheel speed x time
        # a trial travelled far enough without a collision (and, with solve_clear, is out of the
        # situation: as clear as at SB, or twice as far): the situation is solved
        out = ~self.solve_clear | self._clear(obs.sensors, 2 * self.width) | (dist >= self.solve_cap * self.criterion)
        solved = (self.phase == TRIAL) & ~obs.bumper & (dist >= self.criterion) & out
        if bool(solved.any()):
            self._solve(solved)
        # a collision while driving freely: a new situation, start backing
        crash = (self.phase == FREE) & obs.bumper
        if bool(crash.any()):
            self._start_backing(crash, obs)
        # a collision during a trial: it failed; next candidate, back to the SB point
        failed = (self.phase == TRIAL) & obs.bumper
        if bool(failed.any()):
            self._log_trials(failed, dist, solved=False)
            # give_up_after: a situation that long unsolved ends; its rule base is restored and
            # this collision starts a new situation here (no teleport)
            give_up = failed & (self.give_up_after > 0) & (self.sit_gen >= self.give_up_after)
            again = failed & ~give_up
            if bool(again.any()):
                self._next_candidate(again, dist)
                teleport |= again
            if bool(give_up.any()):
                self.set_consequents(self.base_cons, give_up)
                self.trial_kind = torch.where(give_up, 0, self.trial_kind)
                self.gave_up += give_up.long()
                self._start_backing(give_up, obs)
        # backing: reached FB, then SB
        if bool((self.phase == BACK).any()):
            started = self._backing(obs)
            if bool(started.any()):
                self.trial_start = torch.where(started, obs.odometry, self.trial_start)
                self.stm_count = torch.where(started, 0, self.stm_count)
        # trials starting at the SB point measure distance from the teleport
        self.trial_start = torch.where(teleport, obs.odometry, self.trial_start)
        self.stm_count = torch.where(teleport, 0, self.stm_count)
        return teleport, self.sb_pose

    def _start_backing(self, mask: Tensor, obs: Observation) -> None:
        relapse = (obs.odometry - self.solve_odometry) < self.base_criterion
        self.relapse = torch.where(mask, relapse, self.relapse)
        self.phase = torch.where(mask, BACK, self.phase)
        self.back_ptr = torch.where(mask, 0, self.back_ptr)
        self.back_stage = torch.where(mask, 0, self.back_stage)
        self.back_start = torch.where(mask, obs.odometry, self.back_start)
        self.situations += mask.long()
        self.sit_gen = torch.where(mask, 0, self.sit_gen)
        self.criterion = torch.where(mask, self.base_criterion, self.criterion)
        self.modified &= ~mask.unsqueeze(-1)
        self.best_fit = torch.where(mask, -1.0, self.best_fit)
        m = mask.view(-1, 1, 1)
        cons = self.consequents()
        self.base_cons = torch.where(m, cons, self.base_cons)
        self.best_cons = torch.where(m, cons, self.best_cons)

    def _backing(self, obs: Observation) -> Tensor:
        """Advance FB/SB detection; returns the learners whose situation starts now."""
        W = self.width
        s = obs.sensors
        backing = self.phase == BACK
        too_far = obs.odometry - self.back_start >= self.p.max_backing
        limit = self.p.max_backing_steps
        if limit:  # a stage that long ends wherever the robot is (wedged: no odometry)
            too_far |= (self.back_stage == 0) & (self.back_ptr >= limit)
        far = obs.odometry - self.back_start >= self.p.min_backing
        # backing into something (beyond the first min_backing metres, where the robot may still
        # be touching what it hit): stop here
        stuck = obs.bumper & far & (self.back_ptr > 0)
        clear = self._clear(s, W)
        at_fb = backing & (self.back_stage == 0) & ((clear & far) | too_far | stuck)
        if bool(at_fb.any()):
            self.fb_sensors = torch.where(at_fb.unsqueeze(-1), s, self.fb_sensors)
            self.fb_dist = torch.where(at_fb, obs.odometry - self.back_start, self.fb_dist)
            self.back_stage = torch.where(at_fb, 1, self.back_stage)
            self.back_start = torch.where(at_fb, obs.odometry, self.back_start)
            self.fb_step = torch.where(at_fb, self.back_ptr, self.fb_step)
        backed = obs.odometry - self.back_start
        stuck = obs.bumper & (backed > 0.02)
        if limit:
            stuck |= self.back_ptr - self.fb_step >= limit
        at_sb = backing & (self.back_stage == 1) & ((backed >= 2 * self.fb_dist) | (backed >= self.p.max_backing) | stuck)
        if bool(at_sb.any()):
            self.sb_sensors = torch.where(at_sb.unsqueeze(-1), s, self.sb_sensors)
            self.sb_pose = torch.where(at_sb.unsqueeze(-1), obs.pose, self.sb_pose)
            self._start_situation(at_sb)
        return at_sb

    def _clear(self, sensors: Tensor, front: float) -> Tensor:
        """``[P]`` bool: the front sonars read at least ``front`` [m], the left ones X1, the right X2."""
        s = sensors
        return (s[:, :3].amin(-1) >= front) & (s[:, 3:5].amin(-1) >= self.x1) & (s[:, 5:7].amin(-1) >= self.x2)

    def _shares(self, sensors: Tensor) -> tuple[Tensor, Tensor]:
        """Shares ``[P, R]`` and fired mask ``[P, R]`` of the current rule bases at ``sensors``."""
        res = self.hflc.infer(sensors.unsqueeze(1))
        share = blame.rule_shares(res.contribution[:, 0], res.output[:, 0])
        return share, res.firing[:, 0] > _FIRED

    def _start_situation(self, mask: Tensor) -> None:
        fb_share, fb_fired = self._shares(self.fb_sensors)
        sb_share, sb_fired = self._shares(self.sb_sensors)
        m1 = mask.unsqueeze(-1)
        self.fb_fired = torch.where(m1, fb_fired, self.fb_fired)
        self.sb_fired = torch.where(m1, sb_fired, self.sb_fired)
        self.blamed_fb = torch.where(m1, blame.blame(fb_share, fb_fired, self.learnable), self.blamed_fb)
        self.blamed_sb = torch.where(m1, blame.blame(sb_share, sb_fired, self.learnable), self.blamed_sb)
        k = [0, 2, 3, 5]  # LFS, RFS, LSF, RSF
        self.direction = torch.where(mask, blame.turn_direction(self.sb_sensors[:, k], self.fb_sensors[:, k]), self.direction)
        if bool(self.use_ltm.any()):
            blamed = torch.cat([self.blamed_fb, self.blamed_sb], -1)
            candidates = self.ltm.matching(blamed, self.consequents()) & self.use_ltm.unsqueeze(-1)
            if self.p.ltm_relapse_tabu > 0:
                recent = (self.ltm.age < self.p.ltm_relapse_tabu) & (self.ltm.frequency > 0)
                candidates &= ~(self.relapse.unsqueeze(-1) & recent)
            queue = self.ltm.queue(candidates)
            self.ltm_queue = torch.where(m1, queue, self.ltm_queue)
        self.ltm_pos = torch.where(mask, 0, self.ltm_pos)
        self.d_old = torch.where(mask, 0.0, self.d_old)
        self.trial_kind = torch.where(mask, 0, self.trial_kind)
        self._next_candidate(mask, torch.zeros(self.P, device=self.device))

    def _next_candidate(self, mask: Tensor, d_new: Tensor) -> None:
        """Pick the next rule base to try for the masked learners and put them in TRIAL."""
        rows = torch.arange(self.P, device=self.device)
        # the LTM chunk just tried: remember the best one as the GA's starting point
        was_ltm = mask & (self.trial_kind == 1)
        better = was_ltm & (d_new > self.best_fit)
        self.best_fit = torch.where(better, d_new, self.best_fit)
        self.best_cons = torch.where(better.view(-1, 1, 1), self.consequents(), self.best_cons)
        # next LTM chunk, if any
        slot = self.ltm_queue[rows, self.ltm_pos.clamp_max(self.p.ltm_capacity - 1)]
        use_ltm = mask & (slot >= 0) & (self.ltm_pos < self.p.ltm_capacity)
        if bool(use_ltm.any()):
            blamed = torch.cat([self.blamed_fb, self.blamed_sb], -1)
            cons = self.ltm.apply(self.base_cons, slot, blamed, use_ltm)
            self.set_consequents(cons, use_ltm)
            self.trial_slot = torch.where(use_ltm, slot, self.trial_slot)
            self.ltm_pos += use_ltm.long()
            self.ltm_trials += use_ltm.long()
        # otherwise a GA generation
        use_ga = mask & ~use_ltm
        if bool(use_ga.any()):
            first = use_ga & (self.trial_kind != 2)
            start_from_best = first & (self.best_fit >= 0)
            self.set_consequents(self.best_cons, start_from_best)
            self._ga_generation(use_ga, first, d_new)
        self.trial_kind = torch.where(use_ltm, 1, torch.where(use_ga, 2, self.trial_kind))
        self.phase = torch.where(mask, TRIAL, self.phase)

    def _ga_generation(self, mask: Tensor, first: Tensor, d_new: Tensor) -> None:
        """One GA generation over the firing rules' consequents (FR, then SR)."""
        P = self.P
        rows = torch.arange(P, device=self.device)
        # Second Replacement after fr_iterations generations, or at once when no learnable rule
        # fired at SB (nothing for the First Replacement to replace)
        second = (self.sit_gen >= self.p.fr_iterations) | (self.blamed_sb[:, 0] < 0)
        sb_share, _ = self._shares(self.sb_sensors)
        fb_share, _ = self._shares(self.fb_sensors)
        share = torch.where(self.sb_fired, sb_share, fb_share)
        pop = (self.sb_fired | (second.unsqueeze(-1) & self.fb_fired)) & self.learnable
        fit = torch.where(
            first.unsqueeze(-1),
            blame.first_fitness(share, self.p.fitness_constant),
            blame.fitness(share, d_new, self.d_old, self.p.fitness_constant),
        )
        # targets: FR replaces the two SB-blamed rules; SR the two FB- and two SB-blamed
        targets = torch.cat([self.blamed_sb, torch.where(second.unsqueeze(-1), self.blamed_fb, -1)], -1)  # [P, 4]
        dup = (targets[:, 2:].unsqueeze(-1) == targets[:, :2].unsqueeze(-2)).any(-1)
        targets[:, 2:] = torch.where(dup, -1, targets[:, 2:])
        # parents by roulette, crossover in pairs, adaptive mutation; G sets of offspring at once
        # (wrong_turn "skip" picks among them; draw 0 is what the other modes use)
        G = self.p.turn_draws if bool((self.wrong_turn == WRONG_TURN.index("skip")).any()) else 1
        parents = ga.roulette(fit, pop, self.rng.uniform((G, 4), mask).reshape(P, G * 4)).reshape(P, G, 4)
        cons = self.consequents()
        code = ga.encode_bits(cons[rows.view(-1, 1, 1), parents], 2)  # [P, G, 4, 4 bits]
        do = self.rng.uniform((G, 2), mask) < self.pc.view(-1, 1, 1)
        point = 1 + (self.rng.uniform((G, 2), mask) * 3).long()
        c1, c2 = ga.one_point_crossover(code[:, :, 0::2], code[:, :, 1::2], do, point)
        kids = torch.stack([c1, c2], 3).reshape(P, G, 4, 4)
        pm_eq9 = ga.adaptive_mutation_rate(d_new, self.d_old, self.length * self.length_factor, 1.0) * self.pm
        pm = torch.where(self.adaptive & ~first, pm_eq9, self.pm)
        kids = ga.bit_flip_mutation(kids, pm.view(-1, 1, 1), self.rng.uniform((G, 4, 4), mask))
        new = ga.decode_bits(kids, 2)  # [P, G, 4, 2] (left, right) set indices 0..3
        # sensor-narrowed search: offspring that turn against the direction
        turn = torch.sign(new[..., 1] - new[..., 0])  # + = right wheel faster = turning left
        wrong = turn * self.direction.view(-1, 1, 1) < 0  # [P, G, 4]
        mode = self.wrong_turn.view(-1, 1)
        mirrored = torch.where(wrong[:, 0].unsqueeze(-1), new[:, 0].flip(-1), new[:, 0])
        first_ok = torch.argmax((~wrong).long(), dim=1)  # [P, 4] the first draw that turns right
        picked = new.gather(1, first_ok.view(P, 1, 4, 1).expand(P, 1, 4, 2)).squeeze(1)
        skip = mode == WRONG_TURN.index("skip")
        untried = skip & wrong.all(1)  # every draw turns the wrong way: the rule keeps its consequent
        new = torch.where((mode == WRONG_TURN.index("mirror")).unsqueeze(-1), mirrored, new[:, 0])
        new = torch.where(skip.unsqueeze(-1), picked, new)
        targets = torch.where(untried, -1, targets)
        ok = mask.unsqueeze(-1) & (targets >= 0)
        pi, ti = torch.nonzero(ok, as_tuple=True)
        cons = cons.clone()
        cons[pi, targets[pi, ti]] = new[pi, ti]
        self.set_consequents(cons, mask)
        self.modified[pi, targets[pi, ti]] = True
        # d_old for the next generation: this trial's distance (the first generation compares
        # with the best LTM chunk's, or 0 when none was tried)
        self.d_old = torch.where(mask, torch.where(first, self.best_fit.clamp_min(0.0), d_new), self.d_old)
        self.sit_gen += mask.long()
        self.generations += mask.long()
        halve = mask & (self.sit_gen % self.p.halve_after == 0)
        self.criterion = torch.where(halve, (self.criterion / 2).clamp_min(self.width), self.criterion)

    def _solve(self, mask: Tensor) -> None:
        dist = torch.where(mask, self.criterion, 0.0)
        self._log_trials(mask, dist, solved=True)
        from_ltm = mask & (self.trial_kind == 1)
        if bool(from_ltm.any()):
            self.ltm.touch(self.trial_slot.clamp_min(0), from_ltm)
            self.ltm_hits += from_ltm.long()
        from_ga = mask & (self.trial_kind == 2)
        from_ga &= self.use_ltm
        if bool(from_ga.any()):
            # the chunk: the rules this situation changed (or, ltm_store_changed off, the rules
            # the GA wrote to), lowest ids first, at most ltm_slots, with their solved consequents
            cons = self.consequents()
            changed = (cons != self.base_cons).any(-1) & self.learnable
            which = torch.where(self.ltm_store_changed.unsqueeze(-1), changed, self.modified)
            S = self.ltm.rules.shape[-1]
            key = torch.where(which, torch.arange(self.R, device=self.device), self.R + 1)
            rules = torch.sort(key, dim=-1).values[:, :S]
            keep = (rules < self.R) & (torch.arange(S, device=self.device) < self.ltm_slots.unsqueeze(-1))
            rules = torch.where(keep, rules, -1)
            rows = torch.arange(self.P, device=self.device).unsqueeze(-1)
            chunk = torch.where((rules >= 0).unsqueeze(-1), cons[rows, rules.clamp_min(0)], 0)
            self.ltm.store(from_ga & (rules >= 0).any(-1), rules, chunk, self.sit_gen.clamp_min(1))
        self.ltm.tick(mask)
        self.solved += mask.long()
        self.solve_odometry = torch.where(mask, self._odometry, self.solve_odometry)
        self.phase = torch.where(mask, FREE, self.phase)
        self.trial_kind = torch.where(mask, 0, self.trial_kind)

    def _log_trials(self, mask: Tensor, dist: Tensor, solved: bool) -> None:
        idx = torch.nonzero(mask).flatten().tolist()
        if not idx:
            return
        d = dist[idx].tolist()
        gen = self.generations[idx].tolist()
        kind = self.trial_kind[idx].tolist()
        sit = self.situations[idx].tolist()
        for k, i in enumerate(idx):
            self.trials.append(dict(step=self.steps, learner=i, situation=sit[k], generation=gen[k],
                                    kind=("ltm", "ga")[kind[k] - 1] if kind[k] else "none",
                                    distance=d[k], solved=solved))

    # ---------------------------------------------------------------------------- state
    def state_dict(self) -> dict:
        """Every tensor of the learners (and their RNG counters), for checkpoints."""
        skip = {"hflc", "p", "rng", "ltm", "trials", "device"}
        out = {k: v for k, v in vars(self).items() if k not in skip and isinstance(v, Tensor)}
        out["steps"] = self.steps
        out["rng"] = self.rng.state_dict()
        out["ltm"] = self.ltm.state_dict()
        out["consequents"] = self.consequents()
        out["trials"] = [list(t.values()) for t in self.trials]
        out["trial_keys"] = list(self.trials[0].keys()) if self.trials else []
        return out

    def load_state_dict(self, state: dict) -> None:
        for k, v in state.items():
            if isinstance(v, Tensor) and k != "consequents":
                setattr(self, k, v.clone())
        self.steps = int(state["steps"])
        self.rng = KeyedRNG.from_state_dict(state["rng"])
        self.ltm.load_state_dict(state["ltm"])
        self.set_consequents(state["consequents"], torch.ones(self.P, dtype=torch.bool, device=self.device))
        keys = state.get("trial_keys", [])
        self.trials = [dict(zip(keys, row)) for row in state.get("trials", [])]
