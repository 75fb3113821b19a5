"""P4's ensemble (fuzzyrl.algorithms.tbf_ensemble.ensemble): scalings, partitions, eq 15 voting with the U gate, the U
update, mutation where U > 0, the growing subset, determinism and batched == per-run."""

from __future__ import annotations

import math

import pytest
import torch

from fuzzyrl.algorithms.tbf_ensemble.ensemble import TbfEnsemble, TbfEnsembleParams, scale_inputs
from fuzzyrl.algorithms.tbf_ensemble.voting import (
    ActiveSubset,
    action_segments,
    greedy_policy,
    interval_of,
    mutate_,
    random_partitions,
    segment_intervals,
    select_segment,
    update_gate_,
    vote_counts,
)
from fuzzyrl.art import fuzzy_art_predict
from fuzzyrl.rng import KeyedRNG


def test_scalings_hand_values():
    x = torch.tensor([0.0, 1.0, 1.5, 8.0, 12.0], dtype=torch.float64)
    # eq 18: 1/(1+x) - 1/9 -> 8/9, 1/2 - 1/9 = 0.3889, 1/2.5 - 1/9 = 0.2889, 0, 0 (clipped at 8 m)
    assert scale_inputs(x, "eq18").tolist() == pytest.approx([8 / 9, 0.5 - 1 / 9, 0.4 - 1 / 9, 0.0, 0.0], abs=1e-12)
    # eq 19: (8-x)^2 e^{-x/1.5} / 64 -> 1, 49 e^{-2/3} / 64, 42.25 e^{-1} / 64 = 0.24286, 0, 0
    assert scale_inputs(x, "eq19").tolist() == pytest.approx(
        [1.0, 49 * math.exp(-2 / 3) / 64, 42.25 * math.exp(-1) / 64, 0.0, 0.0], abs=1e-12)
    with pytest.raises(ValueError, match="scaling"):
        scale_inputs(x, "eq20")


def test_partitions_and_interval_of():
    edges = random_partitions(torch.tensor([[0.5, 0.25]]), -1.0, 1.0)  # cuts sorted: -0.5, 0
    assert edges.tolist() == [[-1.0, -0.5, 0.0, 1.0]]
    a = torch.tensor([[-1.0], [-0.5], [-0.01], [0.0], [0.99], [1.0]]).T  # [1, 6]
    # intervals [a_k, b_k): -0.5 belongs to interval 1; the last interval is closed at 1.0
    assert interval_of(edges.unsqueeze(1).expand(1, 6, 4), a).tolist() == [[0, 1, 1, 2, 2, 2]]


def _three_learners():
    # R = 1, N = 3, A = 2 on [0, 1]: cuts 0.5, 0.3, 0.7 -> segments [0,.3) [.3,.5) [.5,.7) [.7,1]
    edges = torch.tensor([[[0.0, 0.5, 1.0], [0.0, 0.3, 1.0], [0.0, 0.7, 1.0]]])
    mids, widths = action_segments(edges)
    return edges, mids, widths, segment_intervals(edges, mids)


def test_segments_constructed():
    edges, mids, widths, seg = _three_learners()
    assert mids[0].tolist() == pytest.approx([0.15, 0.4, 0.6, 0.85])
    assert widths[0].tolist() == pytest.approx([0.3, 0.2, 0.2, 0.3])
    assert seg[0].tolist() == [[0, 0, 1, 1], [0, 1, 1, 1], [0, 0, 0, 1]]


def test_vote_counting_with_u_gate_constructed():
    edges, mids, widths, seg = _three_learners()
    # learner 0 proposes its interval 1 = [.5, 1]; learner 1 interval 0 = [0, .3); learner 2
    # interval 0 = [0, .7).
    choice = torch.tensor([[1, 0, 0]])
    # no gate: segment votes  [0,.3): L1 + L2 = 2; [.3,.5): L2 = 1; [.5,.7): L0 + L2 = 2; [.7,1]: L0 = 1
    votes = vote_counts(choice, seg, torch.ones(1, 3))
    assert votes[0].tolist() == [2.0, 1.0, 2.0, 1.0]
    # U(learner 1) = 1 discards its vote (eq 15's 1 - U): [1, 1, 2, 1] -> segment 2 (a = 0.6) wins
    gated = vote_counts(choice, seg, torch.tensor([[1.0, 0.0, 1.0]]))
    assert gated[0].tolist() == [1.0, 1.0, 2.0, 1.0]
    u = torch.rand(200, 4)
    assert all(int(select_segment(gated, widths, u[i : i + 1])) == 2 for i in range(200))
    # U = 0.5 halves a vote: [1.5, 1, 2, 1]
    half = vote_counts(choice, seg, torch.tensor([[1.0, 0.5, 1.0]]))
    assert half[0].tolist() == [1.5, 1.0, 2.0, 1.0]
    # every vote discarded: eq 15 ties everywhere; the ungated counts [2, 1, 2, 1] break the tie
    none = vote_counts(choice, seg, torch.zeros(1, 3))
    picks = {int(select_segment(none, widths, torch.rand(1, 4), secondary=votes)) for _ in range(200)}
    assert picks == {0, 2}
    # the ungated tie between segments 0 (width .3) and 2 (width .2) is broken in proportion to width
    picks = torch.stack([select_segment(votes, widths, torch.rand(1, 4)) for _ in range(4000)])
    assert set(picks.flatten().tolist()) == {0, 2}
    assert float((picks == 0).float().mean()) == pytest.approx(0.6, abs=0.03)


def test_ensemble_act_gate_on_and_off():
    for gate in (True, False):
        params = TbfEnsembleParams(learners=3, subset=3, intervals=2, action_range=(0.0, 1.0), capacity=4, gate=gate)
        ens = TbfEnsemble(2, 1, params, period=0.3)
        ens.edges.copy_(torch.tensor([[[0.0, 0.5, 1.0], [0.0, 0.3, 1.0], [0.0, 0.7, 1.0]]]))
        ens.mids, ens.widths = action_segments(ens.edges)
        ens.seg_interval = segment_intervals(ens.edges, ens.mids)
        ens.policy[0, :, 0] = torch.tensor([1, 0, 0])
        ens.gate[0, 1, 0] = 1.0
        states = torch.zeros(1, 3, dtype=torch.long)
        picks = {round(float(ens.act(states, torch.tensor([True]))[0]), 3) for _ in range(100)}
        assert picks == ({0.6} if gate else {0.15, 0.6})


def test_greedy_policy_eq11():
    q = torch.tensor([[[-0.99, -0.5, -0.9], [-0.97, -0.98, -0.96]]])
    assert greedy_policy(q).tolist() == [[1, 2]]


def test_update_gate_near_far_constructed():
    # one learner, 7 states; an episode of 6 records in states 0..5 (d = 5, 4, 3, 2, 1, 0 records
    # to its newest), near = 2, far = 3.
    states = torch.tensor([[0, 1, 2, 3, 4, 5, -1]])
    voted = torch.tensor([[True, False, True, True, True, True, True]])
    for failed, expect in (
        # failed: d >= 3 -> decrease (states 0, 2; 1 did not vote); d = 2 unchanged (3); d < 2 -> increase (4, 5)
        (True, [0.0, 0.5, 0.0, 0.5, 1.0, 1.0, 0.5]),
        # timed out: only the decreases
        (False, [0.0, 0.5, 0.0, 0.5, 0.5, 0.5, 0.5]),
    ):
        gate = torch.full((1, 7), 0.5)
        update_gate_(gate, states, voted, torch.tensor([6]), torch.tensor([failed]), near=2, far=3, up=1.0, down=1.0)
        assert gate[0].tolist() == expect
    # fractional steps accumulate per record: state 0 voted far twice (-0.2 each), then near once (+0.3)
    gate = torch.full((1, 2), 0.5)
    update_gate_(gate, torch.tensor([[0, 0, 1, 0]]), torch.ones(1, 4, dtype=torch.bool), torch.tensor([4]),
                 torch.tensor([True]), near=1, far=2, up=0.3, down=0.2)
    assert gate[0].tolist() == pytest.approx([0.5 - 0.4 + 0.3, 0.5])
    # masked learners are untouched
    gate = torch.full((1, 7), 0.5)
    update_gate_(gate, states, voted, torch.tensor([6]), torch.tensor([True]), near=2, far=3, up=1.0, down=1.0,
                 mask=torch.tensor([False]))
    assert (gate == 0.5).all()


def test_mutation_only_where_u_positive():
    q = torch.tensor([[[-0.9, -0.5], [-0.5, -0.9], [-0.9, -0.5], [-0.5, -0.9]]])  # greedy: 1, 0, 1, 0
    policy = torch.tensor([[0, 1, 1, 1]])
    gate = torch.tensor([[1.0, 0.0, 0.3, 0.0]])
    changed = mutate_(policy, q, gate)
    # state 0: U > 0 and greedy differs -> 1; state 1: U = 0 -> kept though greedy is 0;
    # state 2: U > 0, already greedy; state 3: U = 0 -> kept
    assert policy.tolist() == [[1, 1, 1, 1]]
    assert changed.tolist() == [1]
    policy = torch.tensor([[0, 1, 1, 1]])
    assert mutate_(policy, q, gate, mask=torch.tensor([False])).tolist() == [0]
    assert policy.tolist() == [[0, 1, 1, 1]]


def test_subset_growth():
    rng = KeyedRNG(5, torch.arange(3))
    sub = ActiveSubset.random(rng, num_learners=10, initial=4)
    assert sorted(sub.rank[0].tolist()) == list(range(10))  # a permutation per run
    assert sub.mask.sum(1).tolist() == [4, 4, 4]
    before = sub.mask.clone()
    sub.grow(torch.tensor([True, False, True]), 3)
    assert sub.size.tolist() == [7, 4, 7]
    assert (sub.mask | ~before).all()  # nobody leaves
    assert torch.equal(sub.mask[1], before[1])
    assert sub.mask[0][sub.rank[0] < 7].all() and sub.mask[0].sum() == 7  # the next 3 in join order
    for _ in range(5):
        sub.grow(torch.ones(3, dtype=torch.bool), 3)
    assert sub.size.tolist() == [10, 10, 10]  # capped at N


# ------------------------------------------------------------------------------------ the module
def _params(**kw):
    base = dict(learners=12, subset=4, grow=2, intervals=4, capacity=32, episode_steps=10, gate_near=2, gate_far=4)
    base.update(kw)
    return TbfEnsembleParams(**base)


def _drive(ens: TbfEnsemble, xs, rewards, run_ids):
    """Feed a synthetic stream (inputs [T, R_all, M], rewards [T, R_all]) to ``ens``'s runs."""
    out = []
    mask = torch.ones(ens.P, dtype=torch.bool)
    for t in range(xs.shape[0]):
        s = ens.observe(xs[t, run_ids], mask)
        a, seg = ens.act(s, mask)
        m = ens.record(s, seg, rewards[t, run_ids], mask)
        out.append((s.clone(), a.clone(), m.clone()))
    return out


def _stream(T=120, R=3, M=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    base = torch.rand(R, M, generator=g)
    walk = (base + 0.15 * torch.randn(T, R, M, generator=g).cumsum(0) / 4).remainder(1.0)
    rewards = -(torch.rand(T, R, generator=g) < 0.08).float()
    return walk, rewards


def test_mistake_grows_the_subset_and_mutates_by_the_rules():
    ens = TbfEnsemble(6, 3, _params(), period=0.3)
    xs, rs = _stream()
    rs[:, 1] = 0.0  # run 1 never fails
    out = _drive(ens, xs, rs, torch.arange(3))
    mistakes = torch.stack([o[2] for o in out]).sum(0)
    assert mistakes[1] == 0 and ens.size[1] == 4
    assert ens.mistakes.tolist() == mistakes.tolist()
    assert ens.size.tolist() == [min(12, 4 + 2 * int(m)) for m in mistakes]
    # right after a mistake, every state with U > 0 of every active learner holds its greedy interval
    ens2 = TbfEnsemble(6, 1, _params(), period=0.3)
    xs2, rs2 = _stream(R=1, seed=3)
    rs2[-1] = -1.0
    _drive(ens2, xs2, rs2, torch.arange(1))
    act = ens2.active[0]
    g = greedy_policy(ens2.q)[0]
    where = (ens2.gate[0] > 0) & act.unsqueeze(1)
    assert where.any()
    assert torch.equal(ens2.policy[0][where], g[where])


def test_determinism_and_batched_equals_per_run():
    xs, rs = _stream(R=3)
    a = _drive(TbfEnsemble(6, 3, _params(), period=0.3, seed=7), xs, rs, torch.arange(3))
    b = _drive(TbfEnsemble(6, 3, _params(), period=0.3, seed=7), xs, rs, torch.arange(3))
    assert all(torch.equal(x[i], y[i]) for x, y in zip(a, b) for i in range(3))
    # run 2 alone (first_run=2) is run 2 of the batch
    solo_ens = TbfEnsemble(6, 1, _params(), period=0.3, seed=7, first_run=2)
    solo = _drive(solo_ens, xs, rs, torch.tensor([2]))
    batch_ens = TbfEnsemble(6, 3, _params(), period=0.3, seed=7)
    batch = _drive(batch_ens, xs, rs, torch.arange(3))
    for (s1, a1, m1), (s3, a3, m3) in zip(solo, batch):
        assert torch.equal(s1[0], s3[2]) and torch.equal(a1[0], a3[2]) and torch.equal(m1[0], m3[2])
    assert torch.equal(solo_ens.q[0], batch_ens.q[2])
    assert torch.equal(solo_ens.policy[0], batch_ens.policy[2])
    assert torch.equal(solo_ens.gate[0], batch_ens.gate[2])
    # a different seed gives a different ensemble
    c = _drive(TbfEnsemble(6, 3, _params(), period=0.3, seed=8), xs, rs, torch.arange(3))
    assert not all(torch.equal(x[1], y[1]) for x, y in zip(a, c))


def test_one_step_mode_runs_and_learns():
    ens = TbfEnsemble(6, 2, _params(q_update="one_step"), period=0.3)
    q0 = ens.q.clone()
    xs, rs = _stream(R=2)
    _drive(ens, xs, rs, torch.arange(2))
    assert not torch.equal(ens.q, q0)
    assert (ens.q < 0).all() and (ens.q >= -1).all()


def test_frozen_states_are_art_predictions_and_nothing_learns():
    ens = TbfEnsemble(6, 2, _params(subset=12), period=0.3)
    xs, rs = _stream(R=2)
    _drive(ens, xs[:80], rs[:80], torch.arange(2))
    snap = {k: v.clone() for k, v in ens.state_dict().items()}
    ens.freeze()
    mask = torch.ones(2, dtype=torch.bool)
    for t in range(80, 120):
        x = xs[t]
        s = ens.observe(x, mask)
        w = ens.art.weights.reshape(-1, *ens.art.weights.shape[-2:])
        coded = torch.cat([x, 1 - x], -1)[:, None, None, :].expand(2, 12, 1, 12).reshape(24, 1, 12)
        ref, _ = fuzzy_art_predict(w, ens.art.count.reshape(-1), coded, ens.art.rho.reshape(-1))
        assert torch.equal(s.reshape(-1), ref[:, 0])
        _, seg = ens.act(s, mask)
        ens.record(s, seg, rs[t], mask)
    for k, v in ens.state_dict().items():
        if k != "tie_counter":
            assert torch.equal(v, snap[k]), k


def test_learns_a_two_situation_task():
    # Two situations that persist for a while (inputs 0.1 or 0.9); the reward is negative unless
    # a < -0.6 in the first and a > 0.6 in the second (each safe set is 20 % of the range).
    # From random policies all 8 ensembles stop making mistakes within 800 steps.
    R = 8
    ens = TbfEnsemble(2, R, TbfEnsembleParams(learners=30, subset=10, intervals=5, capacity=8, action_range=(-1.0, 1.0)), period=0.3)
    g = torch.Generator().manual_seed(0)
    mask = torch.ones(R, dtype=torch.bool)
    sit = torch.zeros(R, dtype=torch.long)
    late = torch.zeros(R)
    for t in range(1100):
        sit = torch.where(torch.rand(R, generator=g) < 0.05, 1 - sit, sit)
        x = torch.stack([torch.where(sit == 0, 0.1, 0.9), torch.full((R,), 0.5)], 1) + 0.01 * torch.rand(R, 2, generator=g)
        s = ens.observe(x, mask)
        a, seg = ens.act(s, mask)
        r = -(((sit == 0) & (a > -0.6)) | ((sit == 1) & (a < 0.6))).float()
        m = ens.record(s, seg, r, mask)
        if t >= 800:
            late += m.float()
    assert late.tolist() == [0.0] * R
    assert int(ens.mistakes.min()) > 0  # they did have to learn


def test_params_validation():
    with pytest.raises(ValueError, match="subset"):
        TbfEnsembleParams(learners=5, subset=6)
    with pytest.raises(ValueError, match="q_init"):
        TbfEnsembleParams(q_init=(-0.9, -1.0))
    with pytest.raises(ValueError, match="q_update"):
        TbfEnsembleParams(q_update="sarsa")
