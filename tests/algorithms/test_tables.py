"""Time-before-failure tables (fuzzyrl.algorithms.tbf_ensemble.tbf): eq 10-13 conversions, eq 16-17, the backward update."""

from __future__ import annotations

import math

import pytest
import torch

from fuzzyrl.algorithms.tbf_ensemble.tbf import (
    backward_tbf,
    backward_update_,
    backward_update_literal_,
    q_from_tbf,
    q_one_step_update_,
    state_tbf,
    tbf_from_q,
)

T = 0.3  # P4's control period (s); 50 T = 15 s


# ------------------------------------------------------------------------------------ eq 10-13
def test_q_tbf_conversions_hand_values():
    # eq 10: Tbf = T -> Q = -e^{-0.3/15} = -e^{-1/50} = -0.980199 (P4 eq 16's failure value)
    assert float(q_from_tbf(torch.tensor(0.3), T)) == pytest.approx(-math.exp(-1 / 50), abs=1e-7)
    # Tbf = 15 s -> -e^{-1}; Tbf = 0 -> -1
    assert float(q_from_tbf(torch.tensor(15.0), T)) == pytest.approx(-0.36787944, abs=1e-7)
    assert float(q_from_tbf(torch.tensor(0.0), T)) == -1.0
    # eq 12: Q = -e^{-2} -> Tbf = -15 ln(e^{-2}) = 30 s; Q = -0.5 -> 15 ln 2 = 10.397 s
    assert float(tbf_from_q(torch.tensor(-math.exp(-2.0), dtype=torch.float64), T)) == pytest.approx(30.0, abs=1e-9)
    assert float(tbf_from_q(torch.tensor(-0.5), T)) == pytest.approx(15 * math.log(2), abs=1e-5)
    # P4's initial range [-1, -0.95] is Tbf in [0, -15 ln 0.95] = [0, 0.7694] s
    lo, hi = tbf_from_q(torch.tensor([-1.0, -0.95], dtype=torch.float64), T)
    assert float(lo) == 0.0 and float(hi) == pytest.approx(-15 * math.log(0.95), abs=1e-9)
    # Q -> 0 is clamped, never inf or nan
    assert torch.isfinite(tbf_from_q(torch.tensor([0.0, -0.0]), T)).all()


def test_round_trip_and_state_tbf():
    tbf = torch.linspace(0, 120, 50, dtype=torch.float64)
    assert torch.allclose(tbf_from_q(q_from_tbf(tbf, T), T), tbf, atol=1e-9)
    # eq 13: the state's Tbf is the best interval's: row [-0.99, -0.5, -0.9] -> 15 ln 2
    q = torch.tensor([[-0.99, -0.5, -0.9], [-1.0, -0.98, -0.97]], dtype=torch.float64)
    v = state_tbf(q, T)
    assert v[0] == pytest.approx(15 * math.log(2), abs=1e-12)
    assert v[1] == pytest.approx(-15 * math.log(0.97), abs=1e-12)


# ------------------------------------------------------------------------------------ eq 16-17
def test_one_step_update_hand_values():
    # 3 learners, K = 2 states, A = 2 intervals.
    q = torch.tensor([[[-0.9, -0.95], [-0.5, -0.8]]] * 3, dtype=torch.float64)
    state, action, nxt = torch.tensor([0, 0, 0]), torch.tensor([0, 1, 0]), torch.tensor([1, 1, 1])
    reward = torch.tensor([-1.0, 0.0, 0.0])
    mask = torch.tensor([True, True, False])
    q_one_step_update_(q, state, action, reward, nxt, beta=0.25, mask=mask)
    # learner 0, r < 0: Q(0, 0) = -e^{-1/50} = -0.98019867
    assert q[0, 0, 0] == pytest.approx(-math.exp(-0.02), abs=1e-12)
    # learner 1, r = 0: delta = 0.25 (e^{-1/50} * max(-0.5, -0.8) - (-0.95)) = 0.25 (-0.4900993 + 0.95)
    #   = 0.1149752 -> Q(0, 1) = -0.8350248
    assert q[1, 0, 1] == pytest.approx(-0.95 + 0.25 * (math.exp(-0.02) * -0.5 + 0.95), abs=1e-12)
    assert q[1, 0, 1] == pytest.approx(-0.8350248, abs=1e-7)
    # everything else unchanged (learner 2 is masked)
    untouched = torch.tensor([[[-0.9, -0.95], [-0.5, -0.8]]], dtype=torch.float64)
    assert torch.equal(q[2], untouched[0])
    assert q[0, 0, 1] == -0.95 and torch.equal(q[0, 1], untouched[0, 1])
    assert q[1, 0, 0] == -0.9


def test_one_step_update_skips_inactive_learners():
    q = torch.full((2, 3, 2), -0.97)
    before = q.clone()
    q_one_step_update_(q, torch.tensor([-1, 1]), torch.tensor([0, 1]), torch.zeros(2), torch.tensor([0, -1]), beta=0.25)
    assert torch.equal(q, before)  # learner 0 has no state, learner 1 no next state


# ------------------------------------------------------------------------------------ backward recursion
def test_backward_tbf_constructed_episode():
    # 4 records (m = 3), lambda = 0.5, T = 0.3, V = (2, 1, 4, 9), H = 6 (2 unused slots).
    v = torch.tensor([[2.0, 1.0, 4.0, 9.0, 7.0, 7.0]] * 2, dtype=torch.float64)
    length = torch.tensor([4, 4])
    failed = torch.tensor([True, False])
    x = backward_tbf(v, length, failed, lam=0.5, period=T)
    # failed: x3 = T = 0.3; x2 = .5 (.3 + .3) + .5 * 4 = 2.3; x1 = .5 (2.3 + .3) + .5 * 1 = 1.8;
    #         x0 = .5 (1.8 + .3) + .5 * 2 = 2.05
    assert x[0].tolist() == pytest.approx([2.05, 1.8, 2.3, 0.3, 0.0, 0.0], abs=1e-12)
    # timed out: x3 = V3 = 9; x2 = .5 (9.3) + 2 = 6.65; x1 = .5 (6.95) + .5 = 3.975;
    #            x0 = .5 (4.275) + 1 = 3.1375
    assert x[1].tolist() == pytest.approx([3.1375, 3.975, 6.65, 9.0, 0.0, 0.0], abs=1e-12)


def test_backward_tbf_is_consistent_with_true_time_before_failure():
    # If V is the true time before failure ((m - k + 1) T), the recursion returns it unchanged.
    m = 9
    v = torch.tensor([(m - k + 1) * T for k in range(m + 1)], dtype=torch.float64)
    x = backward_tbf(v[None], torch.tensor([m + 1]), torch.tensor([True]), lam=0.5, period=T)
    assert torch.allclose(x[0], v, atol=1e-12)


def _episode_table():
    # One learner, K = 5 states, A = 2 intervals; state k's best Q is -exp(-V_k / 15).
    V = torch.tensor([2.0, 1.0, 4.0, 9.0, 6.0], dtype=torch.float64)
    q = torch.stack([q_from_tbf(V, T), torch.full_like(V, -0.99)], dim=-1)[None]  # [1, 5, 2]
    return V, q


def test_backward_update_distinct_states_hand_values_and_literal():
    V, q = _episode_table()
    states = torch.tensor([[0, 1, 2, 3, -1, -1]])
    actions = torch.tensor([[1, 1, 0, 1, -1, -1]])  # the executed intervals
    length, failed = torch.tensor([4]), torch.tensor([True])
    q_lit = q.clone()
    x = backward_update_(q, states, actions, length, failed, beta=0.25, lam=0.5, period=T)
    assert x[0, :4].tolist() == pytest.approx([2.05, 1.8, 2.3, 0.3], abs=1e-12)
    # record j moves Q(s_j, a_j) by 0.25 (-exp(-x_j / 15) - Q)
    for j, (s, a) in enumerate([(0, 1), (1, 1), (2, 0), (3, 1)]):
        old = -0.99 if a == 1 else float(q_from_tbf(V[s], T))
        target = -math.exp(-x[0, j].item() / 15)
        assert q[0, s, a] == pytest.approx(old + 0.25 * (target - old), abs=1e-12)
    assert q[0, 4].tolist() == pytest.approx([float(q_from_tbf(V[4], T)), -0.99], abs=1e-15)
    # with no recurring state, the one-sweep update is P4's literal O(m^2) loop
    x_lit = backward_update_literal_(q_lit, states, actions, length, failed, beta=0.25, lam=0.5, period=T)
    assert torch.allclose(x_lit[0, :4], x[0, :4], atol=1e-12)
    assert torch.allclose(q_lit, q, atol=1e-12)


def test_backward_update_recurring_state_compounds_and_differs_from_literal():
    # states (0, 0), both interval 1, failed: one sweep with V0 = 2 s:
    #   x1 = T = 0.3, x0 = .5 (0.6) + .5 * 2 = 1.3; then Q(0, 1) is moved twice, oldest first.
    V, q = _episode_table()
    q_lit = q.clone()
    args = (torch.tensor([[0, 0]]), torch.tensor([[1, 1]]), torch.tensor([2]), torch.tensor([True]))
    x = backward_update_(q, *args, beta=0.25, lam=0.5, period=T)
    assert x[0].tolist() == pytest.approx([1.3, 0.3], abs=1e-12)
    q1 = -0.99 + 0.25 * (-math.exp(-1.3 / 15) + 0.99)
    q2 = q1 + 0.25 * (-math.exp(-0.3 / 15) - q1)
    assert q[0, 0, 1] == pytest.approx(q2, abs=1e-12)
    # the literal loop is identical here: its second sweep starts at the failure record (x = T),
    # which does not read V; the two differ only when a later record's V sees an earlier update
    backward_update_literal_(q_lit, *args, beta=0.25, lam=0.5, period=T)
    assert q_lit[0, 0, 1] == pytest.approx(q2, abs=1e-12)


def test_backward_update_literal_sees_its_own_updates():
    # states (0, 1, 0), timed out (so the sweep starts at V(s_2) = V(0)). The one sweep uses
    # V0 = 2 s for every record: x2 = 2, x1 = .5 (2.3) + .5 V1 = 1.65, x0 = .5 (1.95) + .5 V0 = 1.975.
    # The literal loop updates record 0 (state 0) first, so its later sweeps read a changed V0:
    # the tables differ, slightly.
    V, q = _episode_table()
    q_lit = q.clone()
    args = (torch.tensor([[0, 1, 0]]), torch.tensor([[0, 0, 1]]), torch.tensor([3]), torch.tensor([False]))
    x = backward_update_(q, *args, beta=0.25, lam=0.5, period=T)
    assert x[0].tolist() == pytest.approx([1.975, 1.65, 2.0], abs=1e-12)
    backward_update_literal_(q_lit, *args, beta=0.25, lam=0.5, period=T)
    assert not torch.allclose(q, q_lit, atol=1e-9)
    assert torch.allclose(q, q_lit, atol=1e-2)


def _random_episodes(seed, P, K, A, H, max_length):
    """Random tables ``q [P, K, A]`` and episodes (states with -1 for inactive records, lengths
    in ``[0, max_length]``, failure flags)."""
    g = torch.Generator().manual_seed(seed)
    q = -0.95 - 0.05 * torch.rand(P, K, A, generator=g, dtype=torch.float64)
    states = torch.randint(-1, K, (P, H), generator=g)
    actions = torch.randint(0, A, (P, H), generator=g)
    length = torch.randint(0, max_length + 1, (P,), generator=g)
    failed = torch.rand(P, generator=g) < 0.5
    return q, states, actions, length, failed


def test_backward_update_batched_equals_per_learner_and_mask():
    P = 6
    q, states, actions, length, failed = _random_episodes(1, P, 4, 3, 8, max_length=8)
    mask = torch.tensor([True, True, False, True, True, True])
    qb = q.clone()
    xb = backward_update_(qb, states, actions, length, failed, beta=0.25, lam=0.5, period=T, mask=mask)
    for i in range(P):
        qi = q[i : i + 1].clone()
        xi = backward_update_(qi, states[i : i + 1], actions[i : i + 1], length[i : i + 1], failed[i : i + 1],
                              beta=0.25, lam=0.5, period=T, mask=mask[i : i + 1])
        assert torch.equal(qi[0], qb[i])
        if mask[i]:
            assert torch.equal(xi[0], xb[i])
    assert torch.equal(qb[2], q[2])  # masked learner untouched


def test_backward_update_padded_episodes_equal_sequential_updates():
    # short episodes (length < H) and inactive records (state -1) must touch no entry; in
    # particular not (state 0, interval 0), where the padding's indices are clamped to
    P = 16
    q, states, actions, length, failed = _random_episodes(3, P, 3, 3, 12, max_length=11)
    qb = q.clone()
    x = backward_update_(qb, states, actions, length, failed, beta=0.25, lam=0.5, period=T)
    ref = q.clone()
    y = q_from_tbf(x, T)
    for i in range(P):
        for j in range(int(length[i])):  # oldest first, one record at a time
            s, a = int(states[i, j]), int(actions[i, j])
            if s >= 0:
                ref[i, s, a] += 0.25 * (y[i, j] - ref[i, s, a])
    assert torch.allclose(qb, ref, atol=1e-12, rtol=0)
    assert bool(((qb >= -1) & (qb < 0)).all())
