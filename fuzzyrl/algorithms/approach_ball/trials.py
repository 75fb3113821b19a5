"""P0's world for learning: ``P`` controllers x ``B`` trials from P0's start cells on one
:class:`~fuzzyrl.envs.legged.SoccerSim`, run until each trial reaches the ball (eq 3 payoff), with
fuzzy Q-learning of the rule consequents or with fixed consequents (the GA's fitness).

The trainer's config (``fuzzyrl.trainers.approach_ball.Config``) says where the trials start and how
they are scored: ``noise``, ``seed``, ``device``, ``rings``, ``directions``, ``headings``, ``ball``,
``start_jitter``, ``payoff``, ``mapping``.
"""

from __future__ import annotations

import math
from typing import Any

import torch

from fuzzyrl.rng import KeyedRNG

from .flc import CANDIDATES, command_from_output, crisp_from_firing, grid_infer, vote_command
from .learner import (
    ball_goal_geometry,
    final_payoff,
    final_terms,
    fuzzy_q_batch_update,
    normalised_firing,
    reached,
    select_rule_actions,
    start_cells,
    step_payoff,
)

__all__ = ["Trials"]


class Trials:
    """``P`` controllers x ``B`` trials on one SoccerSim (robot i = controller i // B)."""

    def __init__(self, config: Any, P: int, B: int, robot_ids_offset: int = 0):
        from fuzzyrl.envs.legged import SoccerSim, p0_config
        from fuzzyrl.envs.legged.ids import COMMANDS, Command

        self.config, self.P, self.B, self.id_offset = config, P, B, int(robot_ids_offset)
        cfg = p0_config(noise=config.noise, seed=config.seed, max_steps=2**30)
        self.sim = SoccerSim(cfg, num_fields=P * B, device=config.device, id_offset=robot_ids_offset)
        self.cand = torch.tensor([COMMANDS.index(c) for c in CANDIDATES], device=self.sim.device)
        self.stand = int(Command.STAND)
        self.goal = torch.tensor([cfg.field.length / 2, 0.0], device=self.sim.device)
        self.cells, self.ring = start_cells(tuple(config.rings), config.directions, tuple(config.headings))

    def place(self, cell: torch.Tensor, episode: int, rng_key: int) -> None:
        """Put trial (p, b) at start cell ``cell [P, B]``; noise re-keyed on (seed, episode)."""
        sim, c = self.sim, self.cells[cell]  # [P, B, 3]
        rho, phi, psi = c.unbind(-1)
        ball = torch.tensor(self.config.ball)
        ids = torch.arange(self.P * self.B) + self.id_offset
        j = KeyedRNG(self.config.seed * 7919 + rng_key, ids).uniform((2,))
        j = (2 * j - 1).view(self.P, self.B, 2) * self.config.start_jitter
        x = ball[0] + rho * torch.cos(phi) + j[..., 0]
        y = ball[1] + rho * torch.sin(phi) + j[..., 1]
        heading = torch.remainder(phi + math.pi + psi + math.pi, 2 * math.pi) - math.pi
        pose = torch.stack([x, y, heading], -1).reshape(-1, 3)
        sim.set_seed(self.config.seed * 100003 + episode, restart=True)
        sim.reset()  # forget the last trial (pending delayed command, head, local map)
        sim.set_state(robot_pose=pose, ball_pos=ball.expand(self.P * self.B, 2))

    def inputs(self) -> torch.Tensor:
        """``[P, B, 3]`` (ball bearing, ball distance, goal bearing) from the local maps."""
        lm = self.sim.local_map
        return torch.stack([lm[:, 0, 0], lm[:, 0, 1], lm[:, 1, 0]], -1).view(self.P, self.B, 3)

    def truth(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """True ball distance, ball bearing and goal bearing, each ``[P, B]`` (for the payoff)."""
        st = self.sim.state
        return tuple(v.view(self.P, self.B) for v in ball_goal_geometry(st.pose, st.ball_pos, self.goal))

    def command(self, firing, output, a_rule, mapping: str) -> torch.Tensor:
        """Candidate index ``[P, B]`` from the firing ``[P, B, R]``: the controller's own crisp
        output (``a_rule`` None) or the centre of area of per-trial rule commands (fuzzy Q)."""
        if mapping == "vote":
            return vote_command(firing, a_rule)
        o = output if a_rule is None else crisp_from_firing(firing, a_rule)
        return command_from_output(o)

    def run(self, flc, steps: int, active: torch.Tensor, *, consequents=None, q=None, fq=None,
            eps: float = 0.0, rng=None, record: bool = False) -> dict:
        """Run every active trial until the ball is reached or ``steps`` (inactive: never executed).

        ``consequents [P, R]`` (long): the greedy rule commands (``flc`` fires the rules).
        With ``q [P, R, A]`` and ``fq``: fuzzy Q-learning, epsilon-greedy per rule per step;
        returns the updated ``q``.
        """
        P, B, w, mapping = self.P, self.B, self.config.payoff, self.config.mapping
        done = ~active
        payoff = torch.zeros(P, B)
        n_steps = torch.zeros(P, B, dtype=torch.long)
        d_prev = self.truth()[0]
        prev = None  # (phi, a_rule, r, done, mask) of the last transition, waiting for phi'
        traj = [self.sim.state.pose.clone()] if record else None
        for t in range(steps):
            x = self.inputs()
            output, firing = grid_infer(flc, x)
            if q is not None:
                phi = normalised_firing(firing)
                if prev is not None:
                    q = fuzzy_q_batch_update(q, prev[0], prev[1], prev[2], phi, prev[3], fq.alpha, fq.gamma, prev[4])
                a_rule = select_rule_actions(q, eps, rng.uniform((B, q.shape[1], 2)))
            else:
                a_rule = None if consequents is None else consequents.unsqueeze(1).expand(P, B, -1)
                if mapping == "nearest":
                    a_rule = None
            idx = self.command(firing, output, a_rule, mapping)
            cmd = torch.where(done, torch.full_like(idx, -1), self.cand[idx])
            cmd = torch.where(cmd < 0, torch.full_like(cmd, self.stand), cmd)
            self.sim.step(cmd.reshape(-1))
            d, tb, tg = self.truth()
            live = ~done
            r = torch.where(live, step_payoff(d_prev, d, w), torch.zeros_like(d))
            n_steps += live.long()
            end = live & (reached(d, tb, w) | (t == steps - 1))
            terms = final_terms(d, tb, tg, w)
            r = r + torch.where(end, final_payoff(terms, w), torch.zeros_like(r))
            payoff += r
            if q is not None:
                prev = (phi, a_rule, r, end, live)
            done = done | end
            d_prev = d
            if record:
                traj.append(self.sim.state.pose.clone())
            if bool(done.all()):
                break
        if q is not None and prev is not None:
            q = fuzzy_q_batch_update(q, prev[0], prev[1], prev[2], prev[0], prev[3], fq.alpha, fq.gamma, prev[4])
        d, tb, tg = self.truth()
        out = dict(payoff=payoff, steps=n_steps, reached=reached(d, tb, w) & active, terms=final_terms(d, tb, tg, w), q=q)
        if record:
            out["traj"] = torch.stack(traj)  # [T+1, N, 3]
        return out
