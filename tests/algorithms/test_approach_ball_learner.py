"""P0's approach-ball learner: fuzzy Q by hand, controller maths, gene codings, bad input."""

from __future__ import annotations

import math

import pytest
import torch

from fuzzyrl.algorithms.approach_ball import (
    CANDIDATES,
    DEFAULT_SETS,
    P0GAParams,
    PayoffWeights,
    ab_controller,
    ab_variables,
    backup_stage,
    command_from_output,
    crisp_from_firing,
    final_terms,
    fuzzy_q_batch_update,
    gene_scale,
    genes_from_quadruples,
    grid_infer,
    quadruples_from_genes,
    quadruples_of,
    set_quadruples,
    start_cells,
    step_payoff,
)
from fuzzyrl.config import ConfigError
from fuzzyrl.fuzzy.membership import MembershipError
from fuzzyrl.ga import mutate_gaussian, valid_quadruples
from fuzzyrl.td import fuzzy_q_update


def test_fuzzy_q_two_rules_by_hand():
    # q = [[0, 1], [2, 0]] (2 rules x 2 commands); phi = (0.75, 0.25); rule 0 chose command 1,
    # rule 1 command 0; r = 0.5; phi' = (0.5, 0.5); alpha 0.1, gamma 0.9.
    # Q(s, a) = 0.75 * q[0, 1] + 0.25 * q[1, 0] = 0.75 + 0.5 = 1.25
    # V(s')   = 0.5 * max q[0] + 0.5 * max q[1] = 0.5 + 1.0 = 1.5
    # delta   = 0.5 + 0.9 * 1.5 - 1.25 = 0.6
    # q[0, 1] += 0.1 * 0.6 * 0.75 = 0.045 -> 1.045;  q[1, 0] += 0.1 * 0.6 * 0.25 = 0.015 -> 2.015
    q = torch.tensor([[[0.0, 1.0], [2.0, 0.0]]], dtype=torch.float64)
    phi = torch.tensor([[[0.75, 0.25]]], dtype=torch.float64)
    a = torch.tensor([[[1, 0]]])
    r = torch.tensor([[0.5]], dtype=torch.float64)
    phi2 = torch.tensor([[[0.5, 0.5]]], dtype=torch.float64)
    done = torch.tensor([[False]])
    new = fuzzy_q_batch_update(q, phi, a, r, phi2, done, 0.1, 0.9)
    want = torch.tensor([[[0.0, 1.045], [2.015, 0.0]]], dtype=torch.float64)
    torch.testing.assert_close(new, want, rtol=0, atol=1e-12)
    # B = 1 is exactly td.fuzzy_q_update
    torch.testing.assert_close(new, fuzzy_q_update(q[:, :, :], phi[:, 0], a[:, 0], r[:, 0], phi2[:, 0], done[:, 0], 0.1, 0.9))
    # two identical trials: both steps from the same q, summed; a masked third adds nothing
    new2 = fuzzy_q_batch_update(q, phi.expand(1, 3, 2), a.expand(1, 3, 2), r.expand(1, 3), phi2.expand(1, 3, 2),
                                done.expand(1, 3), 0.1, 0.9, mask=torch.tensor([[True, True, False]]))
    torch.testing.assert_close(new2, torch.tensor([[[0.0, 1.09], [2.03, 0.0]]], dtype=torch.float64), rtol=0, atol=1e-12)
    # done: no bootstrap, delta = 0.5 - 1.25 = -0.75
    new3 = fuzzy_q_batch_update(q, phi, a, r, phi2, torch.tensor([[True]]), 0.1, 0.9)
    assert float(new3[0, 0, 1]) == pytest.approx(1.0 - 0.1 * 0.75 * 0.75)


def test_centre_of_area_and_mapping_by_hand():
    # two rules fire 1 and 0.5 with 'forward' (singleton 0) and 'turn_left' (singleton 3):
    # o = (1 * 0 + 0.5 * 3) / 1.5 = 1 -> the nearest singleton is forward_left (1)
    firing = torch.tensor([1.0, 0.5])
    a = torch.tensor([CANDIDATES.index("forward"), CANDIDATES.index("turn_left")])
    o = crisp_from_firing(firing, a)
    assert float(o) == pytest.approx(1.0)
    assert CANDIDATES[int(command_from_output(o))] == "forward_left"
    assert float(crisp_from_firing(torch.zeros(2), a)) == 0.0  # nothing fires: forward


def test_grid_inference_equals_controller_and_batched_equals_loop():
    g = torch.Generator().manual_seed(0)
    P = 4
    cons = torch.randint(0, len(CANDIDATES), (P, 45), generator=g)
    flc = ab_controller(consequents=cons, batch_shape=(P,))
    q = quadruples_of(flc) + 0.0
    q[1, :, 3] += 0.2  # controllers differ in their sets too (still valid: d grows)
    q[2, :, 0] -= 0.1
    set_quadruples(flc, q)
    x = torch.stack([torch.rand(P, 50, generator=g) * 6 - 3, torch.rand(P, 50, generator=g) * 1.5,
                     torch.rand(P, 50, generator=g) * 6 - 3], -1)
    o, w = grid_infer(flc, x)
    ref = flc.infer(x)
    torch.testing.assert_close(w, ref.firing, rtol=0, atol=0)
    torch.testing.assert_close(o, ref.output[..., 0], rtol=1e-6, atol=1e-6)
    for p in range(P):  # each controller alone
        one = ab_controller(consequents=cons[p])
        set_quadruples(one, q[p])
        o1, w1 = grid_infer(one, x[p])
        torch.testing.assert_close(o1, o[p], rtol=0, atol=0)
        torch.testing.assert_close(w1, w[p], rtol=0, atol=0)


def test_payoff_terms_by_hand():
    w = PayoffWeights(w1=1.0, w2=0.01, reach_distance=0.25, d_scale=0.25)
    # moved 0.05 m closer in one step: 0.05 - 0.01 = 0.04
    assert float(step_payoff(torch.tensor(0.5), torch.tensor(0.45), w)) == pytest.approx(0.04)
    t = final_terms(torch.tensor(0.5), torch.tensor(math.pi / 3), torch.tensor(math.pi), w)
    # f = exp(-(0.5 - 0.25) / 0.25) = e^-1, g = cos(pi/3) = 0.5, h = cos(pi) = -1
    torch.testing.assert_close(t, torch.tensor([math.exp(-1), 0.5, -1.0]))


def test_gene_codings_and_validity():
    flc = ab_controller(batch_shape=(2,))
    q, s = quadruples_of(flc), gene_scale(flc)
    for par in ("raw", "increments"):
        g = genes_from_quadruples(q, s, par)
        assert g.shape == (2, 44)
        torch.testing.assert_close(quadruples_from_genes(g, s, par), q, rtol=0, atol=1e-6)
    # raw genes: one mutation of a triangle's b past its c makes the FLC invalid
    g = genes_from_quadruples(q, s, "raw").clone()
    g[0, 4 * 2 + 1] = g[0, 4 * 2 + 2] + 0.01  # ball_theta 'ahead': b > c
    assert valid_quadruples(quadruples_from_genes(g, s, "raw")).tolist() == [False, True]
    # increments genes with the GA's bounds stay valid under any mutation
    from fuzzyrl.algorithms.approach_ball import gene_bounds

    low, high = gene_bounds(11, "increments")
    gi = genes_from_quadruples(q, s, "increments").unsqueeze(1).expand(2, 64, 44)
    u = torch.rand(2, 64, 44, generator=torch.Generator().manual_seed(1))
    m = mutate_gaussian(gi, u, 1.0, 0.5, low=low, high=high)
    assert bool(valid_quadruples(quadruples_from_genes(m, s, "increments")).all())
    assert not bool(valid_quadruples(quadruples_from_genes(mutate_gaussian(genes_from_quadruples(q, s, "raw").unsqueeze(1)
                                                                           .expand(2, 64, 44), u, 1.0, 0.5), s, "raw")).all())


def test_backup_schedule_near_first():
    cells, ring = start_cells((0.3, 0.55, 0.85), 8, (-0.35, 0.0, 0.35))
    assert cells.shape == (72, 3) and ring.bincount().tolist() == [24, 24, 24]
    assert set(ring[backup_stage(ring, 0, 72)].tolist()) == {0}
    assert set(ring[backup_stage(ring, 1, 72)].tolist()) == {0, 1}
    assert set(ring[backup_stage(ring, 2, 72)].tolist()) == {0, 1, 2}


def test_invalid_user_quadruple_names_variable_set_values():
    sets = {"ball_d": dict(DEFAULT_SETS["ball_d"], mid=(0.2, 0.5, 0.4, 0.65))}
    with pytest.raises(MembershipError, match=r"variable 'ball_d', set 'mid'.*\(0\.2, 0\.5, 0\.4, 0\.65\)"):
        ab_variables(sets)
    with pytest.raises(MembershipError, match="ball_speed"):
        ab_variables({"ball_speed": {}})
    with pytest.raises(MembershipError, match="set 'near'"):
        ab_controller({"ball_d": {"near": (0.0, 0.1, 0.2)}})


def test_ga_settings_out_of_range_name_the_key():
    with pytest.raises(ConfigError, match=r"ga\.population: 1 is not in \[2"):
        P0GAParams(population=1)
    with pytest.raises(ConfigError, match=r"ga\.parametrization"):
        P0GAParams(parametrization="softplus")
    from fuzzyrl.config import load_config
    from fuzzyrl.trainers.approach_ball import Config

    with pytest.raises(ConfigError, match="pc"):
        load_config(Config, {"ga": {"ga": {"pc": 1.5}}})
    with pytest.raises(ConfigError, match=r"ga\.generations"):
        load_config(Config, overrides=["ga.generations=-3"])
    with pytest.raises(ConfigError, match=r"fuzzy_q\.stage_episodes"):
        load_config(Config, {"fuzzy_q": {"stage_episodes": [5, 5]}})


def test_backprop_kinematics_matches_finite_differences():
    from fuzzyrl.algorithms.approach_ball import blend_step, rollout, start_poses

    # blend: o = 0.5 lies half-way between forward (0) and forward_left (1)
    table = torch.zeros(len(CANDIDATES), 3, dtype=torch.float64)
    table[CANDIDATES.index("forward")] = torch.tensor([0.05, 0.0, 0.0])
    table[CANDIDATES.index("forward_left")] = torch.tensor([0.035, 0.025, 0.0])
    torch.testing.assert_close(blend_step(torch.tensor(0.5, dtype=torch.float64), table),
                               torch.tensor([0.0425, 0.0125, 0.0], dtype=torch.float64))
    g = torch.Generator().manual_seed(0)
    table = torch.rand(len(CANDIDATES), 3, generator=g, dtype=torch.float64) * 0.06 - 0.02
    cons = torch.randint(0, len(CANDIDATES), (2, 45), generator=g)
    flc = ab_controller(consequents=cons, batch_shape=(2,), learn_mf=True, dtype=torch.float64)
    cells, _ = start_cells()
    ball = torch.tensor([0.2, 0.0], dtype=torch.float64)
    goal = torch.tensor([1.5, 0.0], dtype=torch.float64)
    # headings +-0.35 (psi = 0 would put the ball bearing exactly on a set's corner)
    pose = start_poses(cells.double(), torch.tensor([[0, 29, 59, 38]] * 2), ball)

    def f():
        return rollout(flc, pose, ball, goal, table, 12, PayoffWeights(), 0.02)[0].sum()

    f().backward()
    grad = flc.input_sets.raw.grad
    assert bool(torch.isfinite(grad).all()) and int((grad != 0).sum()) >= 30
    v = torch.randn(grad.shape, generator=g, dtype=torch.float64)
    eps = 1e-6
    raw = flc.input_sets.raw
    with torch.no_grad():
        raw += eps * v
        fp = f()
        raw -= 2 * eps * v
        fm = f()
        raw += eps * v
    assert float((grad * v).sum()) == pytest.approx(float((fp - fm) / (2 * eps)), rel=1e-5)
