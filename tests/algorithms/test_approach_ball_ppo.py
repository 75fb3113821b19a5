"""P0's PPO ablation: the AB env's return is eq 3 (against the GA's own trial runner), gradients
reach the membership parameters and stay within their seed, a 2-iteration smoke, determinism."""

from __future__ import annotations

import math

import pytest
import torch

from fuzzyrl.algorithms.approach_ball import CANDIDATES, FuzzyQParams, ab_controller, start_cells
from fuzzyrl.algorithms.approach_ball.ppo import (
    ApproachBallEnv,
    PPOParams,
    clip_grad_norm_per_member,
    make_actor,
    train_ppo,
)
from fuzzyrl.config import ConfigError
from fuzzyrl.ga import valid_quadruples
from fuzzyrl.trainers import approach_ball as tr

pytestmark = pytest.mark.filterwarnings("ignore")


def _env(cfg: tr.Config, G: int, E: int, cells: torch.Tensor, *, seed: int = 0) -> ApproachBallEnv:
    from fuzzyrl.envs.legged import SoccerSim, p0_config
    from fuzzyrl.envs.legged.ids import COMMANDS

    scfg = p0_config(noise=cfg.noise, seed=cfg.seed, max_steps=2**30)
    sim = SoccerSim(scfg, num_fields=E * G)
    allc, _ = start_cells(tuple(cfg.rings), cfg.directions, tuple(cfg.headings))
    cand = torch.tensor([COMMANDS.index(c) for c in CANDIDATES])
    return ApproachBallEnv(sim, cand, allc[cells], torch.tensor(cfg.ball), torch.tensor([scfg.field.length / 2, 0.0]),
                           num_seeds=G, steps=cfg.fuzzy_q.steps, payoff=cfg.payoff, jitter=cfg.start_jitter, seed=seed)


def _consequents(G: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(3)
    return torch.randint(0, len(CANDIDATES), (G, 45), generator=g)


def test_env_return_is_the_eq3_payoff_of_the_ga_trial():
    # noise off and no jitter: the env's first trial from each cell, driven by the FLC's own output
    # (the actor's deterministic mode), must collect exactly the payoff Trials.run (the GA's
    # fitness) gives the same controller from the same cell.
    cfg = tr.Config(noise=False, start_jitter=0.0, fuzzy_q=FuzzyQParams(steps=30), fsm_fields=0, plots=False)
    G, B = 2, 6
    cells = tr.ga_cells(cfg, B)
    cons = _consequents(G)
    world = tr.Trials(cfg, G, B)
    world.place(cells.expand(G, B), episode=0, rng_key=0)
    ref = world.run(ab_controller(consequents=cons, batch_shape=(G,)), cfg.fuzzy_q.steps,
                    torch.ones(G, B, dtype=torch.bool))  # payoff [G, B]

    from torchrl.envs.utils import ExplorationType, set_exploration_type

    env = _env(cfg, G, B, cells)
    actor = make_actor(cons, PPOParams())
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(cfg.fuzzy_q.steps, actor, break_when_any_done=False)  # [E, G, T]
    done = td["next", "done"].squeeze(-1)
    first = (done.long().cumsum(-1) - done.long()) == 0  # up to and including the first end
    ret = (td["next", "reward"].squeeze(-1) * first).sum(-1)  # [E, G]
    assert bool(done.any(-1).all())  # every trial ended (reached or the step limit)
    torch.testing.assert_close(ret.T, ref["payoff"], rtol=0, atol=1e-5)
    assert torch.equal(first.sum(-1).T, ref["steps"])  # the same trial lengths
    assert ref["reached"].any() and not ref["reached"].all()  # both kinds of end are covered


def test_env_return_is_eq3_recomputed_from_the_poses():
    # with noise on: the summed rewards equal eq 3 recomputed from the recorded true poses
    cfg = tr.Config(fuzzy_q=FuzzyQParams(steps=12), fsm_fields=0, plots=False)
    G, E = 2, 3
    env = _env(cfg, G, E, tr.ga_cells(cfg, E))
    env.reset()
    w = cfg.payoff
    d0 = env.truth()[0]
    total = torch.zeros(E, G)
    expect = torch.zeros(E, G)
    alive = torch.ones(E, G, dtype=torch.bool)
    g = torch.Generator().manual_seed(1)
    for t in range(cfg.fuzzy_q.steps):
        a = torch.rand(E, G, 1, generator=g) * 7 - 4
        td = env.step(_td(env, a))["next"]
        d, tb, tg = env.truth()
        r = w.w1 * (d0 - d) - w.w2
        end = ((d <= w.reach_distance) & (tb.abs() <= w.reach_angle)) | (t == cfg.fuzzy_q.steps - 1)
        fin = w.w3 * torch.exp(-(d - w.reach_distance).clamp_min(0) / w.d_scale) + w.w4 * torch.cos(tb) + w.w5 * torch.cos(tg)
        expect += torch.where(alive, r + torch.where(end, fin, 0.0), 0.0)
        total += torch.where(alive, td["reward"].squeeze(-1), 0.0)
        assert torch.equal(td["done"].squeeze(-1) & alive, end & alive)
        alive &= ~end
        d0 = d
        if not bool(alive.any()):
            break
    torch.testing.assert_close(total, expect, rtol=0, atol=1e-5)


def _td(env, action):
    from tensordict import TensorDict

    return TensorDict({"action": action}, batch_size=env.batch_size)


def test_gradients_reach_the_membership_parameters_of_their_own_seed_only():
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE

    from fuzzyrl.algorithms.approach_ball.ppo import make_critic

    cfg = tr.Config(fuzzy_q=FuzzyQParams(steps=15), fsm_fields=0, plots=False)
    G, E = 2, 4
    env = _env(cfg, G, E, tr.ga_cells(cfg, E))
    cons = _consequents(G)
    p = PPOParams()
    actor, critic = make_actor(cons, p), make_critic(G, p)
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        data = env.rollout(15, actor, break_when_any_done=False)  # [E, G, T]
        GAE(gamma=1.0, lmbda=0.95, value_network=critic)(data)
    loss_fn = ClipPPOLoss(actor, critic, normalize_advantage=False)
    rows = data.permute(0, 2, 1).contiguous().reshape(-1, G)
    raw = actor.module[0].module.flc.input_sets.raw
    parts = loss_fn(rows)
    (parts["loss_objective"] + parts["loss_critic"]).backward()
    assert raw.grad is not None
    assert bool((raw.grad.flatten(1).abs().sum(1) > 0).all())  # every seed's sets get a gradient
    # only seed 1's frames carry an advantage: seed 0's parameters get no gradient at all
    for q in loss_fn.parameters():
        q.grad = None
    rows["advantage"][:, 0] = 0.0
    loss_fn(rows)["loss_objective"].backward()
    assert float(raw.grad[0].abs().sum()) == 0.0
    assert float(raw.grad[1].abs().sum()) > 0.0


def test_clip_grad_norm_per_member_by_hand():
    # seed 0: grads (3, 4) -> norm 5 -> scaled to 1; seed 1: (0.3, 0.4) -> norm 0.5, kept
    a = torch.zeros(2, 1, requires_grad=True)
    b = torch.zeros(2, requires_grad=True)
    a.grad = torch.tensor([[3.0], [0.3]])
    b.grad = torch.tensor([4.0, 0.4])
    n = clip_grad_norm_per_member([a, b], 1.0)
    torch.testing.assert_close(n, torch.tensor([5.0, 0.5]))
    torch.testing.assert_close(a.grad, torch.tensor([[0.6], [0.3]]), rtol=0, atol=1e-5)
    torch.testing.assert_close(b.grad, torch.tensor([0.8, 0.4]), rtol=0, atol=1e-5)


def _smoke(seed: int = 0) -> dict:
    cfg = tr.Config(fuzzy_q=FuzzyQParams(steps=10), fsm_fields=0, plots=False)
    G, E = 2, 6
    env = _env(cfg, G, E, tr.ga_cells(cfg, E), seed=seed)
    p = PPOParams(envs_per_seed=E, minibatch=20, epochs=2)
    return train_ppo(env, _consequents(G), p, 2 * E * 10, seed=seed)


def test_two_iteration_smoke_and_determinism():
    a = _smoke()
    assert a["iterations"] == 2 and a["sim_steps"] == 2 * 6 * 10
    assert a["curve"].shape == (2, 2) and bool(torch.isfinite(a["curve"]).all())
    assert a["quads"].shape == (2, 11, 4)
    assert bool(valid_quadruples(a["quads"]).all())
    structured = ab_controller(batch_shape=(2,))
    from fuzzyrl.algorithms.approach_ball import quadruples_of

    assert not torch.equal(a["quads"], quadruples_of(structured))  # the sets moved
    b = _smoke()
    assert torch.equal(a["quads"], b["quads"]) and torch.equal(a["curve"], b["curve"])
    c = _smoke(seed=1)
    assert not torch.equal(a["quads"], c["quads"])


def test_bad_settings_name_the_key():
    with pytest.raises(ConfigError, match="ppo.lr"):
        PPOParams(lr=0.0)
    with pytest.raises(ConfigError, match="ppo.gamma"):
        PPOParams(gamma=1.5)
    with pytest.raises(ConfigError, match="ppo.envs_per_seed"):
        PPOParams(envs_per_seed=0)
    assert math.isclose(PPOParams().gamma, 1.0)  # the undiscounted eq 3 by default


def test_trainer_hook_runs_ppo_with_the_given_budget():
    import json

    from fuzzyrl.algorithms.approach_ball import P0GAParams
    from fuzzyrl.config import load_config

    cfg = tr.Config(fuzzy_q=FuzzyQParams(steps=10), ga=P0GAParams(runs=2, population=4, generations=1, trials=3),
                    ppo=PPOParams(enabled=True, envs_per_seed=3, minibatch=10, epochs=1), fsm_fields=0, plots=False)
    out = tr.ppo_tuning(cfg, torch.randn(2, 45, len(CANDIDATES)), sim_steps=2 * 3 * 10)
    assert out["iterations"] == 2 and out["sim_steps_per_run"] == 60
    assert 0.0 <= out["eval"]["reached"] <= 1.0 and out["eval"]["payoff"]["n"] == 2
    assert bool(valid_quadruples(torch.tensor(out["quads"])).all())
    json.dumps(out)  # results.json holds it
    with pytest.raises(ConfigError, match="ppo.clip"):
        load_config(tr.Config, {"ppo": {"clip": 0.0}})
