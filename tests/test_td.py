"""fuzzyrl.td: hand-computed Q / Q(lambda) / SMDP / fuzzy Q values, batched == loop against
the per-step oracle, determinism, off-line replay, bad input."""

import doctest
import subprocess
import sys

import pytest
import torch
from oracles.td_reference import QLambdaReference, fuzzy_q_reference, smdp_return

import fuzzyrl.td as td
from fuzzyrl.rng import KeyedRNG
from fuzzyrl.tabular_q import TabularQ
from fuzzyrl.td import (
    epsilon_greedy,
    fuzzy_q_update,
    fuzzy_q_value,
    is_greedy,
    q_lambda_update,
    q_learning_replay,
    q_learning_update,
    smdp_accumulate,
    td_error,
)

F64 = torch.float64


def _t(*xs, dtype=torch.long):
    return torch.tensor(xs, dtype=dtype)


# The 3-state chain used by the hand-computed tests: s0 -(a=1, r=0)-> s1 -(a=1, r=1)-> s2
# (terminal). S = 3, A = 2, alpha = 0.5, gamma = 0.9, lam = 0.8 (gamma lam = 0.72).
CHAIN = [(0, 1, 0.0, 1, False), (1, 1, 1.0, 2, True)]
ALPHA, GAMMA, LAM = 0.5, 0.9, 0.8


def _chain_step(q, e, step, lam):
    s, a, r, s1, done = step
    args = (_t(s), _t(a), _t(r, dtype=F64), _t(s1), _t(done, dtype=torch.bool))
    if e is None:
        return q_learning_update(q, *args, ALPHA, GAMMA), None
    return q_lambda_update(q, e, *args, ALPHA, GAMMA, lam)


def test_q_learning_chain_hand_computed():
    # episode 1: step 1 delta = 0 + 0.9 * max Q(s1) - Q(s0, 1) = 0            -> no change
    #            step 2 delta = 1 (terminal, no bootstrap) - 0 = 1            -> Q(s1, 1) = 0.5
    # episode 2: step 1 delta = 0 + 0.9 * 0.5 - 0 = 0.45                      -> Q(s0, 1) = 0.225
    #            step 2 delta = 1 - 0.5 = 0.5                                 -> Q(s1, 1) = 0.75
    q = torch.zeros(1, 3, 2, dtype=F64)
    q, _ = _chain_step(q, None, CHAIN[0], 0.0)
    assert q.abs().sum() == 0
    q, _ = _chain_step(q, None, CHAIN[1], 0.0)
    assert q[0, 1, 1] == 0.5 and q.sum() == 0.5
    for step in CHAIN:
        q, _ = _chain_step(q, None, step, 0.0)
    torch.testing.assert_close(q[0], torch.tensor([[0, 0.225], [0, 0.75], [0, 0]], dtype=F64))


def test_q_lambda_chain_hand_computed():
    # episode 1, step 1: delta = 0; e(s0,1) = 1; Q unchanged; e *= 0.72     -> e(s0,1) = 0.72
    #            step 2: delta = 1; e(s1,1) = 1; Q += 0.5 * 1 * e
    #                    -> Q(s0,1) = 0.36, Q(s1,1) = 0.5; terminal        -> e = 0
    # episode 2, step 1: delta = 0 + 0.9 * 0.5 - 0.36 = 0.09; e(s0,1) = 1
    #                    -> Q(s0,1) = 0.36 + 0.045 = 0.405; e(s0,1) = 0.72
    #            step 2: delta = 1 - 0.5 = 0.5; e(s1,1) = 1
    #                    -> Q(s0,1) = 0.405 + 0.5 * 0.5 * 0.72 = 0.585, Q(s1,1) = 0.75
    q = torch.zeros(1, 3, 2, dtype=F64)
    e = torch.zeros_like(q)
    q, e = _chain_step(q, e, CHAIN[0], LAM)
    assert q.abs().sum() == 0
    torch.testing.assert_close(e[0, 0, 1], torch.tensor(0.72, dtype=F64))
    q, e = _chain_step(q, e, CHAIN[1], LAM)
    torch.testing.assert_close(q[0], torch.tensor([[0, 0.36], [0, 0.5], [0, 0]], dtype=F64))
    assert e.abs().sum() == 0
    for step in CHAIN:
        q, e = _chain_step(q, e, step, LAM)
    torch.testing.assert_close(q[0], torch.tensor([[0, 0.585], [0, 0.75], [0, 0]], dtype=F64))
    # lam = 0 reduces to one-step Q-learning
    q0, e0 = torch.zeros(1, 3, 2, dtype=F64), torch.zeros(1, 3, 2, dtype=F64)
    q1 = torch.zeros(1, 3, 2, dtype=F64)
    for step in CHAIN + CHAIN:
        q0, e0 = _chain_step(q0, e0, step, 0.0)
        q1, _ = _chain_step(q1, None, step, 0.0)
    assert torch.equal(q0, q1)


def test_smdp_discounting_hand_computed():
    # one decision of k = 3 ticks, tick rewards 1, 2, 4, gamma = 0.5:
    #   R = 1 + 0.5 * 2 + 0.25 * 4 = 3; max_b Q(s', b) = 8, gamma^3 = 0.125
    #   delta = 3 + 0.125 * 8 - 0 = 4; alpha = 0.5 -> Q(s, a) = 2
    #   traces decay by gamma^k lam = 0.125 * 0.8 = 0.1 (lam once per decision)
    ret, k = torch.zeros(1, dtype=F64), torch.zeros(1, dtype=torch.long)
    for i, r in enumerate([1.0, 2.0, 4.0]):
        ret, k = smdp_accumulate(ret, k, _t(r, dtype=F64), 0.5, start=_t(i == 0, dtype=torch.bool))
    assert ret.item() == 3.0 == smdp_return([1.0, 2.0, 4.0], 0.5)[0] and k.item() == 3
    # a stale sum from the previous decision is dropped at start
    ret2, k2 = smdp_accumulate(
        _t(9.0, dtype=F64), _t(5), _t(1.0, dtype=F64), 0.5, start=_t(True, dtype=torch.bool)
    )
    assert ret2.item() == 1.0 and k2.item() == 1
    q = torch.zeros(2, 2, 2, dtype=F64)
    q[:, 1, 0] = 8.0
    e = torch.zeros_like(q)
    s, a, s1 = _t(0, 0), _t(1, 1), _t(1, 1)
    r = torch.tensor([3.0, 3.0], dtype=F64)
    done = _t(False, False, dtype=torch.bool)
    k = _t(3, 1)  # learner 1: the same reward in one tick -> delta = 3 + 0.5 * 8 = 7
    torch.testing.assert_close(td_error(q, s, a, r, s1, done, 0.5, k), _t(4.0, 7.0, dtype=F64))
    q2, e2 = q_lambda_update(q, e, s, a, r, s1, done, 0.5, 0.5, 0.8, k)
    torch.testing.assert_close(q2[:, 0, 1], _t(2.0, 3.5, dtype=F64))
    torch.testing.assert_close(e2[:, 0, 1], _t(0.1, 0.4, dtype=F64))
    # int k equals a [P] tensor k
    q3 = q_learning_update(q, s, a, r, s1, done, 0.5, 0.5, 3)
    assert q3[0, 0, 1] == 2.0 == q3[1, 0, 1]


def test_replacing_traces():
    # visits (0,1), (0,0), (0,1) with gamma lam = 0.72 and zero rewards / values:
    #   after 1: e(0,1) = 0.72
    #   after 2: e(0,1) = 0.5184 (decays, not cleared: same state, other action), e(0,0) = 0.72
    #   after 3: e(0,1) = 1 * 0.72 = 0.72 (replaced; accumulating: (1 + 0.5184) * 0.72),
    #            e(0,0) = 0.5184
    q = torch.zeros(1, 2, 2, dtype=F64)
    e = torch.zeros_like(q)
    r, done = torch.zeros(1, dtype=F64), _t(False, dtype=torch.bool)
    expect = [(0.72, 0.0), (0.5184, 0.72), (0.72, 0.5184)]
    for a, (e01, e00) in zip([1, 0, 1], expect):
        q, e = q_lambda_update(q, e, _t(0), _t(a), r, _t(1), done, ALPHA, GAMMA, LAM)
        torch.testing.assert_close(e[0, 0], torch.tensor([e00, e01], dtype=F64))
    # truncation clears the traces but keeps the bootstrap: delta = 0 + 0.9 * 1 = 0.9, step 0.45
    # -> Q(0,1) = 0.45 * e(0,1) = 0.45 * 1, Q(0,0) = 0.45 * 0.5184 = 0.23328
    q[0, 1, 0] = 1.0
    q2, e2 = q_lambda_update(
        q, e, _t(0), _t(1), r, _t(1), done, ALPHA, GAMMA, LAM, truncated=_t(True, dtype=torch.bool)
    )
    assert e2.abs().sum() == 0
    torch.testing.assert_close(q2[0, 0], torch.tensor([0.23328, 0.45], dtype=F64))


def test_watkins_cut():
    # step 1 (0,1) leaves e(0,1) = 0.72; step 2 (1,0) with reward 1 was exploratory: the cut
    # zeroes e(0,1) first, so only Q(1,0) learns (0.5); the naive form also gives Q(0,1) 0.36
    r0, r1 = torch.zeros(1, dtype=F64), torch.ones(1, dtype=F64)
    done = _t(False, dtype=torch.bool)
    out = {}
    for name, g in (("naive", None), ("watkins", _t(False, dtype=torch.bool))):
        q = torch.zeros(1, 3, 2, dtype=F64)
        e = torch.zeros_like(q)
        q, e = q_lambda_update(q, e, _t(0), _t(1), r0, _t(1), done, ALPHA, GAMMA, LAM)
        q, e = q_lambda_update(q, e, _t(1), _t(0), r1, _t(2), done, ALPHA, GAMMA, LAM, 1, g)
        out[name] = q[0]
    torch.testing.assert_close(out["naive"][0, 1], torch.tensor(0.36, dtype=F64))
    assert out["watkins"][0, 1] == 0.0
    assert out["naive"][1, 0] == 0.5 == out["watkins"][1, 0]
    # greedy_taken True never cuts
    q = torch.zeros(1, 3, 2, dtype=F64)
    e = torch.zeros_like(q)
    q, e = q_lambda_update(q, e, _t(0), _t(1), r0, _t(1), done, ALPHA, GAMMA, LAM)
    q, e = q_lambda_update(
        q, e, _t(1), _t(0), r1, _t(2), done, ALPHA, GAMMA, LAM, 1, _t(True, dtype=torch.bool)
    )
    assert torch.equal(q[0], out["naive"])


def _random_stream(P, T, S, A, seed):
    g = torch.Generator().manual_seed(seed)
    return dict(
        s=torch.randint(0, S, (T, P), generator=g),
        a=torch.randint(0, A, (T, P), generator=g),
        r=torch.randn(T, P, generator=g, dtype=F64),
        s_next=torch.randint(0, S, (T, P), generator=g),
        done=torch.rand(T, P, generator=g) < 0.1,
        truncated=torch.rand(T, P, generator=g) < 0.05,
        greedy=torch.rand(T, P, generator=g) < 0.8,
        k=torch.randint(1, 4, (T, P), generator=g),
        mask=torch.rand(T, P, generator=g) < 0.7,
    )


@pytest.mark.parametrize("watkins", [False, True])
def test_batched_equals_loop_and_oracle(watkins):
    """4 learners with their own alpha, gamma, lam, SMDP lengths, masks, truncations: the one
    batched call per step equals each learner alone (P = 1) and the plain per-step oracle."""
    P, T, S, A = 4, 60, 5, 3
    d = _random_stream(P, T, S, A, seed=1)
    alpha = torch.tensor([0.1, 0.5, 1.0, 0.3], dtype=F64)
    gamma = torch.tensor([0.9, 0.0, 1.0, 0.5], dtype=F64)
    lam = torch.tensor([0.9, 0.5, 0.0, 1.0], dtype=F64)
    q = torch.zeros(P, S, A, dtype=F64)
    e = torch.zeros_like(q)
    alone = [(torch.zeros(1, S, A, dtype=F64), torch.zeros(1, S, A, dtype=F64)) for _ in range(P)]
    refs = [
        QLambdaReference(S, A, alpha[p].item(), gamma[p].item(), lam[p].item()) for p in range(P)
    ]
    for t in range(T):
        g = d["greedy"][t] if watkins else None
        args = [d[n][t] for n in ("s", "a", "r", "s_next", "done")]
        q, e = q_lambda_update(
            q,
            e,
            *args,
            alpha,
            gamma,
            lam,
            d["k"][t],
            g,
            truncated=d["truncated"][t],
            mask=d["mask"][t],
        )
        for p in range(P):
            if not d["mask"][t, p]:
                continue
            one = [x[p : p + 1] for x in args]
            qp, ep = alone[p]
            alone[p] = q_lambda_update(
                qp, ep, *one, alpha[p], gamma[p], lam[p], d["k"][t, p : p + 1],
                None if g is None else g[p : p + 1], truncated=d["truncated"][t, p : p + 1],
            )  # fmt: skip
            refs[p].update(
                *(x.item() for x in one), k=d["k"][t, p].item(),
                truncated=d["truncated"][t, p].item(),
                greedy_taken=None if g is None else g[p].item(),
            )  # fmt: skip
    assert torch.equal(q, torch.cat([qp for qp, _ in alone]))
    assert torch.equal(e, torch.cat([ep for _, ep in alone]))
    oracle = torch.tensor([r.Q for r in refs], dtype=F64)
    torch.testing.assert_close(q, oracle, rtol=1e-12, atol=1e-12)
    assert q.abs().sum() > 1.0  # the stream did learn something


def test_q_learning_batched_equals_oracle():
    P, T, S, A = 4, 80, 6, 4
    d = _random_stream(P, T, S, A, seed=2)
    q = torch.zeros(P, S, A, dtype=F64)
    refs = [QLambdaReference(S, A, 0.3, 0.9) for _ in range(P)]
    for t in range(T):
        args = [d[n][t] for n in ("s", "a", "r", "s_next", "done")]
        q = q_learning_update(q, *args, 0.3, 0.9, d["k"][t], mask=d["mask"][t])
        for p in range(P):
            if d["mask"][t, p]:
                refs[p].update(*(x[p].item() for x in args), k=d["k"][t, p].item())
    assert torch.equal(q, torch.tensor([r.Q for r in refs], dtype=F64))


def test_float32_and_inplace_match():
    P, T, S, A = 4, 30, 16, 5
    d = _random_stream(P, T, S, A, seed=3)
    q, e = torch.zeros(P, S, A), torch.zeros(P, S, A)
    qi, ei = q.clone(), e.clone()
    for t in range(T):
        args = [d[n][t] for n in ("s", "a", "r", "s_next", "done")]
        args[2] = args[2].float()
        q, e = q_lambda_update(q, e, *args, 0.1, 0.9, 0.9, mask=d["mask"][t])
        out = q_lambda_update(qi, ei, *args, 0.1, 0.9, 0.9, mask=d["mask"][t], inplace=True)
        assert out[0] is qi and out[1] is ei
    assert q.dtype == torch.float32 and torch.equal(q, qi) and torch.equal(e, ei)


def _episode_actions(P, members, steps, eps, seed=11):
    """A short keyed epsilon-greedy + Q(lambda) loop on a random tabular MDP."""
    S, A = 6, 3
    g = torch.Generator().manual_seed(5)
    nxt = torch.randint(0, S, (S, A), generator=g)
    rew = torch.randn(S, A, generator=g)
    learner = TabularQ(P, S, A, alpha=0.2, gamma=0.9, lam=0.8)
    rng = KeyedRNG(seed, members)
    s = torch.zeros(P, dtype=torch.long)
    acts = []
    for _ in range(steps):
        a = epsilon_greedy(learner(s), eps, rng.uniform((2,)))
        s1 = nxt[s, a]
        learner.update(s, a, rew[s, a], s1, s1 == S - 1)
        acts.append(a)
        s = torch.where(s1 == S - 1, 0, s1)
    return torch.stack(acts, 1), learner.q


def test_determinism_and_batch_size_independence():
    a1, q1 = _episode_actions(4, torch.arange(4), 50, 0.3)
    a2, q2 = _episode_actions(4, torch.arange(4), 50, 0.3)
    assert torch.equal(a1, a2) and torch.equal(q1, q2)
    # learner 2 alone (same member id) explores and learns exactly as in the batch of 4
    a3, q3 = _episode_actions(1, torch.tensor([2]), 50, 0.3)
    assert torch.equal(a3[0], a1[2]) and torch.equal(q3[0], q1[2])
    # and the learners of the batch differ from each other (their streams are their own)
    assert not torch.equal(a1[0], a1[1])
    # another seed gives other choices
    a4, _ = _episode_actions(4, torch.arange(4), 50, 0.3, seed=12)
    assert not torch.equal(a4, a1)


def test_epsilon_greedy_values():
    q_s = torch.tensor([[0.0, 2.0, 2.0, 1.0]])  # greedy: action 1 (tie with 2 -> lowest index)
    cases = [((0.5, 0.99), 1), ((0.05, 0.0), 0), ((0.05, 0.99), 3), ((0.05, 0.6), 2)]
    for (u0, u1), want in cases:
        assert epsilon_greedy(q_s, 0.1, torch.tensor([[u0, u1]])).item() == want
    assert epsilon_greedy(q_s, 0.0, torch.tensor([[0.0, 0.0]])).item() == 1
    assert epsilon_greedy(q_s, 1.0, torch.tensor([[0.999, 0.0]])).item() == 0
    assert is_greedy(q_s, _t(2)[None].view(1)).item() and not is_greedy(q_s, _t(3)).item()
    # frequency: eps = 0.4 over 4 actions -> non-greedy 0.4 * 3/4 = 0.3 of 20000 draws
    u = KeyedRNG(3, torch.arange(20000)).uniform((2,))
    a = epsilon_greedy(q_s.expand(20000, 4), 0.4, u)
    assert abs((a != 1).float().mean().item() - 0.3) < 0.01


def test_offline_replay():
    # backward replay of the chain carries the terminal reward to s0 in one sweep:
    #   Q(s1,1) = 0.5 * 1 = 0.5, then Q(s0,1) = 0.5 * (0 + 0.9 * 0.5) = 0.225 (forward: 0)
    s, a, r, s1 = (_t(*c).view(1, 2) for c in zip(*[(x[0], x[1], x[2], x[3]) for x in CHAIN]))
    r = r.to(F64)
    done = _t(False, True, dtype=torch.bool).view(1, 2)
    q0 = torch.zeros(1, 3, 2, dtype=F64)
    fwd = q_learning_replay(q0, s, a, r, s1, done, ALPHA, GAMMA)
    bwd = q_learning_replay(q0, s, a, r, s1, done, ALPHA, GAMMA, backward=True)
    assert fwd[0, 0, 1] == 0.0 and fwd[0, 1, 1] == 0.5
    assert bwd[0, 0, 1] == 0.225 and bwd[0, 1, 1] == 0.5
    assert q0.abs().sum() == 0  # not in place by default
    # batched [P, T] lessons of different lengths (mask) == the oracle learner by learner
    P, T, S, A = 4, 25, 5, 3
    d = {n: x.T.contiguous() for n, x in _random_stream(P, T, S, A, seed=4).items()}
    lengths = torch.tensor([25, 10, 0, 17])
    mask = torch.arange(T)[None] < lengths[:, None]
    q = q_learning_replay(
        torch.zeros(P, S, A, dtype=F64), d["s"], d["a"], d["r"], d["s_next"], d["done"],
        0.2, 0.8, d["k"], mask=mask, sweeps=3,
    )  # fmt: skip
    for p in range(P):
        ref = QLambdaReference(S, A, 0.2, 0.8)
        for _ in range(3):
            for t in range(lengths[p]):
                ref.update(*(d[n][p, t].item() for n in ("s", "a", "r", "s_next", "done")),
                           k=d["k"][p, t].item())  # fmt: skip
        assert torch.equal(q[p], torch.tensor(ref.Q, dtype=F64))
    assert q[2].abs().sum() == 0
    learner = TabularQ(P, S, A, alpha=0.2, gamma=0.8, dtype=F64)
    learner.replay(d["s"], d["a"], d["r"], d["s_next"], d["done"], d["k"], mask=mask, sweeps=3)
    assert torch.equal(learner.q, q)


def test_fuzzy_q_two_rules_hand_computed():
    # q = [[1, 2], [3, 0]] (R = 2 rules x A = 2 candidate actions); firing phi = [0.25, 0.75];
    # chosen a_r = [1, 0]: Q = 0.25 * q[0,1] + 0.75 * q[1,0] = 0.25 * 2 + 0.75 * 3 = 2.75
    # next firing [0.5, 0.5]: V = 0.5 * max(1, 2) + 0.5 * max(3, 0) = 2.5
    # r = 1, gamma = 0.5: delta = 1 + 0.5 * 2.5 - 2.75 = -0.5; alpha = 0.2:
    #   q[0,1] += 0.2 * -0.5 * 0.25 = -0.025 -> 1.975
    #   q[1,0] += 0.2 * -0.5 * 0.75 = -0.075 -> 2.925
    q = torch.tensor([[[1.0, 2.0], [3.0, 0.0]]], dtype=F64)
    phi = torch.tensor([[0.25, 0.75]], dtype=F64)
    phi1 = torch.tensor([[0.5, 0.5]], dtype=F64)
    a_rule = torch.tensor([[1, 0]])
    assert fuzzy_q_value(q, phi, a_rule).item() == 2.75
    r, done = torch.tensor([1.0], dtype=F64), _t(False, dtype=torch.bool)
    new = fuzzy_q_update(q, phi, a_rule, r, phi1, done, 0.2, 0.5)
    torch.testing.assert_close(new[0], torch.tensor([[1.0, 1.975], [2.925, 0.0]], dtype=F64))
    # terminal: V = 0 -> delta = 1 - 2.75 = -1.75
    end = fuzzy_q_update(q, phi, a_rule, r, phi1, _t(True, dtype=torch.bool), 0.2, 0.5)
    torch.testing.assert_close(end[0, 0, 1], torch.tensor(2.0 - 0.2 * 1.75 * 0.25, dtype=F64))
    # masked learner unchanged; batch of 4 random learners == the oracle one by one
    assert torch.equal(fuzzy_q_update(q, phi, a_rule, r, phi1, done, 0.2, 0.5, mask=done), q)
    g = torch.Generator().manual_seed(0)
    P, R, A = 4, 5, 3
    qb = torch.randn(P, R, A, generator=g, dtype=F64)
    w, w1 = torch.rand(P, R, generator=g, dtype=F64), torch.rand(P, R, generator=g, dtype=F64)
    ph, ph1 = w / w.sum(-1, keepdim=True), w1 / w1.sum(-1, keepdim=True)
    ar = torch.randint(0, A, (P, R), generator=g)
    rb = torch.randn(P, generator=g, dtype=F64)
    db = _t(False, True, False, False, dtype=torch.bool)
    out = fuzzy_q_update(qb, ph, ar, rb, ph1, db, 0.3, 0.9, 2)
    for p in range(P):
        ref = fuzzy_q_reference(qb[p].tolist(), ph[p].tolist(), ar[p].tolist(), rb[p].item(),
                                ph1[p].tolist(), db[p].item(), 0.3, 0.9, 2)  # fmt: skip
        torch.testing.assert_close(out[p], torch.tensor(ref, dtype=F64), rtol=1e-12, atol=1e-12)


def test_tabular_q_module():
    P, S, A = 3, 4, 2
    m = TabularQ(P, S, A, alpha=0.5, gamma=0.9, lam=0.8, dtype=F64)
    s, a, s1 = _t(0, 1, 2), _t(1, 0, 1), _t(1, 2, 3)
    r, done = torch.tensor([0.0, 1.0, 2.0], dtype=F64), _t(False, False, True, dtype=torch.bool)
    q, e = q_lambda_update(m.q, m.e, s, a, r, s1, done, 0.5, 0.9, 0.8)
    m.update(s, a, r, s1, done)
    assert torch.equal(m.q, q) and torch.equal(m.e, e)
    assert m(s).shape == (P, A) and torch.equal(m(s), q[torch.arange(P), s])
    assert m(torch.zeros(P, 5, dtype=torch.long)).shape == (P, 5, A)
    m.reset_traces(_t(True, False, False, dtype=torch.bool))
    assert m.e[0].abs().sum() == 0 and torch.equal(m.e[1], e[1])
    m2 = TabularQ(P, S, A, alpha=0.5, gamma=0.9, lam=0.8, dtype=F64)
    m2.load_state_dict(m.state_dict())
    assert torch.equal(m2.q, m.q) and torch.equal(m2.e, m.e)
    assert TabularQ(1, S, A, alpha=0.5, gamma=0.9)(_t(2)[0]).shape == (A,)
    with pytest.raises(ValueError, match="greedy_taken"):
        TabularQ(P, S, A, alpha=0.5, gamma=0.9, lam=0.8, watkins=True).update(
            s, a, r.float(), s1, done
        )


def _args(P=4, S=16, A=5):
    return dict(
        q=torch.zeros(P, S, A),
        e=torch.zeros(P, S, A),
        s=torch.zeros(P, dtype=torch.long),
        a=torch.zeros(P, dtype=torch.long),
        r=torch.zeros(P),
        s_next=torch.zeros(P, dtype=torch.long),
        done=torch.zeros(P, dtype=torch.bool),
        alpha=0.1,
        gamma=0.9,
        lam=0.9,
    )


BAD = [
    ("q", torch.zeros(16, 5), r"q must be a floating \[P, S, A\] tensor, got \[16, 5\]"),
    ("q", torch.zeros(4, 16, 5, dtype=torch.long), r"q must be a floating \[P, S, A\]"),
    ("e", torch.zeros(4, 16, 4), r"e must have q's shape \[4, 16, 5\]"),
    ("s", torch.zeros(3, dtype=torch.long), r"s must have shape \[4\], got \[3\]"),
    ("s", torch.zeros(4), r"s must be an integer tensor"),
    ("r", torch.zeros(4, 1), r"r must have shape \[4\], got \[4, 1\]"),
    ("done", torch.zeros(4), r"done must be a bool tensor"),
    (
        "s",
        torch.tensor([0, 16, 0, 0]),
        r"s must be state indices in \[0, 15\], got values in \[0, 16\]",
    ),
    ("s_next", torch.tensor([0, -1, 0, 0]), r"s_next must be state indices in \[0, 15\]"),
    ("a", torch.tensor([0, 5, 0, 0]), r"a must be action indices in \[0, 4\]"),
    ("alpha", 0.0, r"alpha must be in \(0, 1\], got 0.0"),
    ("alpha", 1.5, r"alpha must be in \(0, 1\], got 1.5"),
    ("alpha", float("nan"), r"alpha must be in \(0, 1\]"),
    ("alpha", torch.tensor([0.1, 0.1, 2.0, 0.1]), r"alpha must be in \(0, 1\]"),
    ("alpha", torch.tensor([0.1, 0.1]), r"alpha must be a float or a \[P\] = \[4\] tensor"),
    ("gamma", -0.1, r"gamma must be in \[0, 1\], got -0.1"),
    ("gamma", 1.01, r"gamma must be in \[0, 1\]"),
    ("lam", 2.0, r"lam must be in \[0, 1\], got 2.0"),
    ("lam", -0.5, r"lam must be in \[0, 1\]"),
    ("k", 0, r"k \(decision length in ticks\) must be an int >= 1"),
    ("k", torch.tensor([1, 0, 2, 1]), r"k \(decision length in ticks\) must be >= 1"),
    ("k", torch.ones(4), r"k must be an integer tensor"),
    ("mask", torch.ones(4), r"mask must be a bool tensor"),
    ("greedy_taken", torch.ones(3, dtype=torch.bool), r"greedy_taken must have shape \[4\]"),
    ("truncated", torch.ones(4), r"truncated must be a bool tensor"),
]


@pytest.mark.parametrize(
    "name, value, message", BAD, ids=[f"{b[0]}-{i}" for i, b in enumerate(BAD)]
)
def test_bad_input(name, value, message):
    kw = _args()
    kw[name] = value
    with pytest.raises(ValueError, match=message):
        q_lambda_update(**kw)
    if name not in ("e", "lam", "greedy_taken", "truncated"):
        kw.pop("e"), kw.pop("lam")
        for extra in ("greedy_taken", "truncated"):
            kw.pop(extra, None)
        with pytest.raises(ValueError, match=message):
            q_learning_update(**kw)


def test_bad_input_other_entry_points():
    with pytest.raises(ValueError, match=r"alpha must be in \(0, 1\], got 2"):
        TabularQ(2, 3, 4, alpha=2, gamma=0.9)
    with pytest.raises(ValueError, match=r"lam must be in \[0, 1\]"):
        TabularQ(2, 3, 4, alpha=0.1, gamma=0.9, lam=1.5)
    with pytest.raises(ValueError, match=r"states must be an int >= 1, got 0"):
        TabularQ(2, 0, 4, alpha=0.1, gamma=0.9)
    with pytest.raises(ValueError, match=r"eps must be in \[0, 1\], got 1.5"):
        epsilon_greedy(torch.zeros(2, 3), 1.5, torch.zeros(2, 2))
    with pytest.raises(ValueError, match=r"u must have shape \[..., 2\] = \[2, 2\]"):
        epsilon_greedy(torch.zeros(2, 3), 0.1, torch.zeros(2))
    kw = {n: v.view(4, 1).expand(4, 6).contiguous() for n, v in _args().items()
          if n in ("s", "a", "r", "s_next", "done")}  # fmt: skip
    with pytest.raises(ValueError, match=r"mask must have shape \[4, 6\]"):
        q_learning_replay(
            torch.zeros(4, 16, 5), **kw, alpha=0.1, gamma=0.9, mask=torch.ones(4, dtype=torch.bool)
        )
    with pytest.raises(ValueError, match=r"sweeps must be an int >= 1, got 0"):
        q_learning_replay(torch.zeros(4, 16, 5), **kw, alpha=0.1, gamma=0.9, sweeps=0)
    with pytest.raises(ValueError, match=r"s must have shape \[P, T\]"):
        q_learning_replay(torch.zeros(4, 16, 5), **{**kw, "s": kw["s"][:, 0]}, alpha=0.1, gamma=0.9)
    q, phi, ar = torch.zeros(1, 2, 3), torch.full((1, 2), 0.5), torch.zeros(1, 2, dtype=torch.long)
    r, done = torch.zeros(1), torch.zeros(1, dtype=torch.bool)
    with pytest.raises(ValueError, match=r"a_rule must be action indices in \[0, 2\]"):
        fuzzy_q_update(q, phi, ar + 3, r, phi, done, 0.1, 0.9)
    with pytest.raises(ValueError, match=r"phi_next must have shape \[1, 2\]"):
        fuzzy_q_update(q, phi, ar, r, phi[:, :1], done, 0.1, 0.9)
    with pytest.raises(ValueError, match=r"gamma must be in \[0, 1\]"):
        fuzzy_q_update(q, phi, ar, r, phi, done, 0.1, 1.5)


def test_docstring_examples():
    result = doctest.testmod(td, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0 and result.attempted >= 8


def test_import_is_torch_only():
    code = (
        "import fuzzyrl.td, sys; "
        "bad = [m for m in ('torchrl', 'tensordict', 'warp') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --------------------------------------------------------------------------- native kernel

needs_native = pytest.mark.skipif(
    not __import__("fuzzyrl.td_native", fromlist=["x"]).native_available(),
    reason="no C compiler: the fused Q(lambda) kernel is unavailable (torch path still tested)",
)


@needs_native
@pytest.mark.parametrize("dtype", [torch.float32, F64])
@pytest.mark.parametrize(
    "k_tensor, masked, watkins, truncated, per_learner",
    [(0, 0, 0, 0, 0), (1, 0, 0, 0, 0), (0, 1, 0, 0, 0), (0, 0, 1, 0, 0), (0, 0, 0, 1, 0),
     (0, 0, 0, 0, 1), (1, 1, 1, 1, 1)],
)  # fmt: skip
def test_native_bit_identical_to_torch(dtype, k_tensor, masked, watkins, truncated, per_learner):
    # 25 decisions of 37 learners from random tables, every option of q_lambda_update: the fused
    # C kernel and the torch code must agree bit for bit (same order of operations, no FMA)
    g = torch.Generator().manual_seed(7)
    P, S, A = 37, 16, 5
    q = torch.randn(P, S, A, generator=g, dtype=dtype)
    e = torch.rand(P, S, A, generator=g, dtype=dtype)
    qt, et = q.clone(), e.clone()
    for _ in range(25):
        s, a, s1 = (torch.randint(0, n, (P,), generator=g) for n in (S, A, S))
        r = torch.randn(P, generator=g, dtype=dtype)
        done = torch.rand(P, generator=g) < 0.1
        k = torch.randint(1, 6, (P,), generator=g) if k_tensor else 3
        kw = {}
        if masked:
            kw["mask"] = torch.rand(P, generator=g) < 0.7
        if truncated:
            kw["truncated"] = torch.rand(P, generator=g) < 0.1
        greedy = (torch.rand(P, generator=g) < 0.8) if watkins else None
        hp = [torch.rand(P, generator=g) * 0.5 + 0.01, torch.rand(P, generator=g),
              torch.rand(P, generator=g)] if per_learner else [0.1, 0.9, 0.9]  # fmt: skip
        q_lambda_update(q, e, s, a, r, s1, done, *hp, k, greedy, inplace=True, native=True, **kw)
        q_lambda_update(qt, et, s, a, r, s1, done, *hp, k, greedy, inplace=True, native=False, **kw)
    assert torch.equal(q, qt) and torch.equal(e, et)
    assert q.abs().sum() > 0 and not torch.equal(q, torch.zeros_like(q))


@needs_native
def test_native_is_the_cpu_default_and_nan_propagates():
    # the chain of the hand-computed tests goes through the kernel by default (TabularQ too),
    # and a NaN in the next state's row propagates as torch.amax does
    learner = TabularQ(1, 3, 2, alpha=ALPHA, gamma=GAMMA, lam=LAM, dtype=F64)
    for _ in range(2):
        for s, a, r, s1, done in CHAIN:
            learner.update(_t(s), _t(a), _t(r, dtype=F64), _t(s1), _t(done, dtype=torch.bool))
    q = torch.zeros(1, 3, 2, dtype=F64)
    e = torch.zeros_like(q)
    for _ in range(2):
        for step in CHAIN:
            q, e = _chain_step(q, e, step, LAM)
    assert torch.equal(learner.q, q)
    qn = torch.tensor([[[0.0, 0.0], [float("nan"), 1.0]]])
    outs = [q_lambda_update(qn, torch.zeros_like(qn), _t(0), _t(0), _t(0.0, dtype=torch.float32),
                            _t(1), _t(False, dtype=torch.bool), 0.5, 0.9, 0.8, native=native)
            for native in (True, False)]  # fmt: skip
    assert torch.isnan(outs[0][0]).all()  # 0 x NaN: every entry of the table is NaN in both
    for a, b in zip(*outs):
        torch.testing.assert_close(a, b, rtol=0, atol=0, equal_nan=True)


def test_native_disabled_falls_back_and_bad_requests():
    code = (
        "import torch; from fuzzyrl.td import q_lambda_update; import fuzzyrl.td_native as n\n"
        "assert not n.native_available(), n.KERNEL.error\n"
        "q = torch.zeros(2, 3, 2); o = torch.tensor([0, 1])\n"
        "q1, _ = q_lambda_update(q, q.clone(), o, o, torch.ones(2), o, o > 5, 0.5, 0.9, 0.8)\n"
        "assert float(q1.sum()) == 1.0\n"
        "try:\n"
        "    q_lambda_update(q, q.clone(), o, o, torch.ones(2), o, o > 5, 0.5, 0.9, 0.8, native=True)\n"
        "except RuntimeError as err:\n"
        "    assert 'FUZZYRL_TD_NATIVE=0' in str(err)\n"
        "else:\n"
        "    raise SystemExit('native=True did not fail')\n"
    )
    import os

    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "FUZZYRL_TD_NATIVE": "0"})
    q = torch.zeros(2, 3, 2, dtype=torch.float16)
    o = torch.tensor([0, 1])
    with pytest.raises(ValueError, match="native=True needs float32/float64 CPU tables"):
        q_lambda_update(q, q.clone(), o, o, torch.ones(2, dtype=torch.float16), o, o > 5, 0.5, 0.9, 0.8,
                        native=True)  # fmt: skip
    out, _ = q_lambda_update(q, q.clone(), o, o, torch.ones(2, dtype=torch.float16), o, o > 5, 0.5, 0.9, 0.8)
    assert float(out.sum()) == 1.0  # float16 tables take the torch path
