"""Sparse online GP: hand values, the loop oracle, batched == loop, removal, health, determinism."""

import math

import pytest
import torch
from oracles.sogp_loop import SOGPLoop

from fuzzyrl.gp import SparseOnlineGP
from fuzzyrl.gp import functional as F

F64 = torch.float64


def _hyper(p, lengthscales=None, noise=0.1):
    ls = torch.tensor(lengthscales or [1.0] * p, dtype=F64).reshape(p, 1)
    return ls, torch.full((p,), noise, dtype=F64)


def test_two_point_hand_computed():
    # x = 0 and 1 (D = 1), y = 1 and 1, l = 1, s2 = 0.1:
    #   k12 = exp(-1/2) = 0.6065306597,  C = [[1.1, k12], [k12, 1.1]]
    #   det C = 1.21 - k12^2 = 1.21 - 0.3678794412 = 0.8421205588
    #   C^-1 = [[1.1, -k12], [-k12, 1.1]] / det = [[1.3062175, -0.7202340], [-0.7202340, ...]]
    #   alpha = C^-1 y = (1.1 - k12) / det = 0.4934693403 / 0.8421205588 = 0.5859841980 (each)
    # at x* = 0.5: k* = exp(-1/8) = 0.8824969026 for both points
    #   mean = 2 k* alpha = 2 * 0.8824969026 * 0.5859841980 = 1.0342584794
    #   var  = s2 + 1 - k*^T C^-1 k* = 1.1 - 2 k*^2 (1.1 - k12) / det
    #        = 1.1 - 2 * 0.7788007831 * 0.5859841980 = 1.1 - 0.9127299045 = 0.1872700955
    gp = SparseOnlineGP(1, 1, capacity=4, lengthscale=1.0, noise=0.1, dtype=F64)
    gp.insert(torch.tensor([0.0]), torch.tensor([1.0]))
    gp.insert(torch.tensor([1.0]), torch.tensor([1.0]))
    k12, det = math.exp(-0.5), 1.21 - math.exp(-1.0)
    expect_inv = torch.tensor([[1.1, -k12], [-k12, 1.1]], dtype=F64) / det
    assert torch.allclose(gp.c_inv[:2, :2], expect_inv, atol=1e-14, rtol=0)
    assert gp.c_inv[2:].abs().max() == 0 and gp.c_inv[:, 2:].abs().max() == 0
    assert gp.alpha[:2, 0].tolist() == pytest.approx([0.5859841980] * 2, abs=1e-10)
    mean, var = gp.predict(torch.tensor([[0.5]]))
    assert mean.item() == pytest.approx(1.0342584794, abs=1e-10)
    assert var.item() == pytest.approx(0.1872700955, abs=1e-10)
    latent = gp.predict(torch.tensor([[0.5]]), include_noise=False)[1]
    assert latent.item() == pytest.approx(0.0872700955, abs=1e-10)
    # eq 11: eps_p = 1 / [C^-1]_pp = det / 1.1 = 0.7655641444 for both stored points
    assert gp.novelty_scores()[:2].tolist() == pytest.approx([0.7655641444] * 2, abs=1e-10)
    assert gp.novelty_scores()[2:].isinf().all()


def test_below_capacity_equals_exact_inverse():
    torch.manual_seed(3)
    p, n, d, o = 3, 30, 3, 2
    ls, s2 = _hyper(p, [0.6, 1.0, 1.7])
    x, y = torch.randn(p, n, d, dtype=F64), torch.randn(p, n, o, dtype=F64)
    st = F.sogp_init(p, 40, d, o, dtype=F64)
    for t in range(n):
        st, info = F.sogp_insert(st, x[:, t], y[:, t], ls, s2)
        assert info.inserted.all() and (info.removed == -1).all() and (info.slot == t).all()
    c = F.masked_covariance(x, ls, s2)
    assert (st.c_inv[:, :n, :n] - torch.linalg.inv(c)).abs().max() < 1e-12
    assert (st.alpha[:, :n] - torch.linalg.solve(c, y)).abs().max() < 1e-12
    assert st.count.tolist() == [n] * p


def test_insert_then_remove_restores_previous_c_inv():
    torch.manual_seed(1)
    p, d, o = 2, 2, 1
    ls, s2 = _hyper(p, [0.8, 1.3])
    st = F.sogp_init(p, 12, d, o, dtype=F64)
    for _ in range(10):
        st, _ = F.sogp_insert(st, torch.randn(p, d, dtype=F64), torch.randn(p, o, dtype=F64),
                              ls, s2)
    before = st
    grown, _ = F.sogp_insert(st, torch.randn(p, d, dtype=F64), torch.randn(p, o, dtype=F64),
                             ls, s2)
    assert grown.count.tolist() == [11, 11]
    back = F.sogp_remove(grown, torch.tensor([10, 10]))  # the point just added
    assert back.count.tolist() == [10, 10]
    assert (back.c_inv - before.c_inv).abs().max() < 1e-12
    assert (back.alpha - before.alpha).abs().max() < 1e-12
    assert torch.equal(back.basis, before.basis) and torch.equal(back.targets, before.targets)
    # removing a middle point: the last point moves into its slot, C^-1 is the exact inverse
    mid = F.sogp_remove(grown, torch.tensor([3, 0]))
    ref = F.sogp_refresh(mid, ls, s2)
    assert (mid.c_inv - ref.c_inv).abs().max() < 1e-12
    assert (mid.alpha - ref.alpha).abs().max() < 1e-12
    assert torch.equal(mid.basis[0, 3], grown.basis[0, 10])
    assert torch.equal(mid.basis[1, 0], grown.basis[1, 10])
    assert mid.basis[:, 10:].abs().max() == 0 and mid.c_inv[:, 10:].abs().max() == 0


def _full_model(seed, cap=6, d=2):
    torch.manual_seed(seed)
    ls, s2 = _hyper(1)
    st = F.sogp_init(1, cap, d, 1, dtype=F64)
    x = torch.rand(cap, d, dtype=F64) * 4
    for t in range(cap):
        st, _ = F.sogp_insert(st, x[t][None], torch.randn(1, 1, dtype=F64), ls, s2)
    return st, ls, s2


def _augmented_scores(st, x, ls, s2):
    # eq 11 on the explicit (S + 1)-point inverse, by dense inversion
    pts = torch.cat([st.basis[0], x], 0)[None]
    return 1.0 / torch.linalg.inv(F.masked_covariance(pts, ls, s2))[0].diagonal()


def test_removal_picks_the_lowest_score():
    st, ls, s2 = _full_model(0)
    # put a near-duplicate of point 4 into slot 2: both then have low scores
    st.basis[0, 2] = st.basis[0, 4] + 1e-3
    st = F.sogp_refresh(st, ls, s2)
    far = torch.tensor([[50.0, 50.0]], dtype=F64)  # novel point: variance 1.1, the highest
    scores = _augmented_scores(st, far, ls, s2)
    assert int(scores.argmin()) in (2, 4)
    new, info = F.sogp_insert(st, far, torch.ones(1, 1, dtype=F64), ls, s2)
    assert info.inserted.item() and info.removed.item() == int(scores.argmin())
    assert info.variance.item() == pytest.approx(1.1, abs=1e-12)
    assert torch.equal(new.basis[0, info.removed.item()], far[0])
    ref = F.sogp_refresh(new, ls, s2)
    assert (new.c_inv - ref.c_inv).abs().max() < 1e-9


def test_new_point_with_lowest_score_is_not_stored():
    # 1-D points 0, 0.02, 2, 4, 6, 8; the new point 0.01 sits between the first two, so it is
    # predicted best by the others (lowest leave-one-out variance): eq 11 drops it again.
    ls, s2 = _hyper(1)
    st = F.sogp_init(1, 6, 1, 1, dtype=F64)
    for v in (0.0, 0.02, 2.0, 4.0, 6.0, 8.0):
        st, _ = F.sogp_insert(st, torch.tensor([[v]], dtype=F64), torch.ones(1, 1, dtype=F64),
                              ls, s2)
    new_x = torch.tensor([[0.01]], dtype=F64)
    scores = _augmented_scores(st, new_x, ls, s2)
    assert int(scores.argmin()) == 6
    new, info = F.sogp_insert(st, new_x, torch.ones(1, 1, dtype=F64), ls, s2)
    assert not info.inserted.item() and info.removed.item() == -1
    assert info.variance.item() == pytest.approx(scores[6].item(), rel=1e-12)
    for a, b in zip(new, st, strict=True):
        assert torch.equal(a, b)


@pytest.mark.parametrize("ard", [False, True])
def test_at_capacity_matches_the_loop_oracle(ard):
    torch.manual_seed(7)
    p, cap, d, o, steps = 4, 8, 3, 2, 60
    ls = (torch.rand(p, d if ard else 1, dtype=F64) + 0.5)
    s2 = torch.tensor([0.1, 0.1, 0.05, 0.3], dtype=F64)
    x, y = torch.randn(steps, p, d, dtype=F64), torch.randn(steps, p, o, dtype=F64)
    st = F.sogp_init(p, cap, d, o, dtype=F64)
    loops = [SOGPLoop(cap, ls[i], float(s2[i])) for i in range(p)]
    n_skip = n_replace = 0
    for t in range(steps):
        st, info = F.sogp_insert(st, x[t], y[t], ls, s2)
        for i, m in enumerate(loops):
            dropped = m.insert(x[t, i], y[t, i])
            assert info.inserted[i].item() == (dropped != cap)
            assert info.removed[i].item() == (dropped if 0 <= dropped < cap else -1)
            n_skip += dropped == cap
            n_replace += 0 <= dropped < cap
    assert n_skip > 0 and n_replace > 0  # both branches of eq 11 exercised
    xs = torch.randn(p, 5, d, dtype=F64)
    mean, var = F.sogp_predict(st, xs, ls, s2)
    for i, m in enumerate(loops):
        assert torch.equal(st.basis[i], torch.stack(m.X))
        assert (st.c_inv[i] - m.Q).abs().max() < 1e-10
        assert (st.alpha[i] - m.alpha).abs().max() < 1e-10
        m_mean, m_var = m.predict(xs[i])
        assert (mean[i] - m_mean).abs().max() < 1e-10
        assert (var[i] - m_var).abs().max() < 1e-10


def test_batched_equals_loop_four_models():
    torch.manual_seed(2)
    p, cap, d, o, steps = 4, 10, 3, 2, 40
    ls = [0.5, 0.9, 1.4, 2.0]
    x, y = torch.randn(steps, p, d, dtype=F64), torch.randn(steps, p, o, dtype=F64)
    mask = torch.rand(steps, p) < 0.8  # some models skip some steps
    batched = SparseOnlineGP(d, o, capacity=cap, batch_shape=(p,), dtype=F64,
                             lengthscale=torch.tensor(ls, dtype=F64).reshape(p, 1), noise=0.1)
    ins = batched.insert_sequence(x, y, mask)
    for i in range(p):
        one = SparseOnlineGP(d, o, capacity=cap, lengthscale=ls[i], noise=0.1, dtype=F64)
        ins_i = one.insert_sequence(x[:, i], y[:, i], mask[:, i])
        assert torch.equal(ins_i, ins[:, i])
        assert one.count.item() == batched.count[i].item()
        assert torch.equal(one.basis, batched.basis[i])
        assert (one.c_inv - batched.c_inv[i]).abs().max() < 1e-13
        assert (one.alpha - batched.alpha[i]).abs().max() < 1e-13
    assert not ins[~mask].any()


def test_deterministic_and_independent_of_batch_size():
    def run(p, seed=5):
        g = torch.Generator().manual_seed(seed)
        x = torch.randn(50, 8, 2, generator=g)[:, :p]
        y = torch.randn(50, 8, 1, generator=g)[:, :p]
        gp = SparseOnlineGP(2, 1, capacity=12, batch_shape=(p,))
        gp.insert_sequence(x, y)
        return gp

    a, b, c = run(8), run(8), run(3)
    for name in ("basis", "targets", "alpha", "c_inv", "count"):
        assert torch.equal(getattr(a, name), getattr(b, name))
        assert torch.allclose(getattr(a, name)[:3].double(), getattr(c, name).double(),
                              atol=1e-6, rtol=0)
    assert torch.equal(a.basis[:3], c.basis)  # the same points kept


@pytest.mark.parametrize("dtype,tol", [(torch.float32, 1e-3), (torch.float64, 1e-9)])
def test_health_drift_and_refresh(dtype, tol):
    torch.manual_seed(4)
    gp = SparseOnlineGP(3, 1, capacity=60, lengthscale=0.8, dtype=dtype, health_every=0)
    x, y = 2 * torch.rand(800, 3, dtype=dtype), torch.randn(800, 1, dtype=dtype)
    gp.insert_sequence(x, y)
    assert gp.count.item() == 60
    err = gp.health().item()
    assert err < tol  # |C C^-1 - I| after 740 replacements, no refresh
    rows = gp.health(torch.arange(4)).item()
    assert rows <= err + 1e-12
    mean_before = gp.predict(x[:5])[0]
    gp.refresh()
    assert gp.health().item() <= min(err, tol)
    assert torch.allclose(gp.predict(x[:5])[0], mean_before, atol=50 * tol)


def test_automatic_health_check_refreshes_a_drifted_model():
    torch.manual_seed(6)
    gp = SparseOnlineGP(2, 1, capacity=20, batch_shape=(3,), health_every=5, health_rows=20,
                        dtype=F64)
    gp.insert_sequence(torch.randn(20, 3, 2, dtype=F64), torch.randn(20, 3, 1, dtype=F64))
    assert gp.refreshes == 0
    with torch.no_grad():
        gp.c_inv[1] *= 1.001  # simulate drift in model 1 only
    before = gp.c_inv.clone()
    gp.insert_sequence(torch.randn(5, 3, 2, dtype=F64), torch.randn(5, 3, 1, dtype=F64),
                       torch.zeros(5, 3, dtype=torch.bool))  # masked: no learning, only checks
    assert gp.refreshes == 1
    assert torch.equal(gp.c_inv[0], before[0]) and torch.equal(gp.c_inv[2], before[2])
    assert gp.health()[1].item() < 1e-12


def test_novelty_threshold_skips_known_points():
    gp = SparseOnlineGP(1, 1, capacity=10, novelty_threshold=0.1, dtype=F64)
    assert gp.insert(torch.tensor([0.0]), torch.tensor([1.0])).inserted.item()
    # one stored point at 0: latent variance at 0.01 is 1 - k^2 / (1 + s2),
    # k = exp(-0.01^2 / 2) = 0.99995, so 1 - 0.9999 / 1.1 = 0.09099 < 0.1: skipped
    info = gp.insert(torch.tensor([0.01], dtype=F64), torch.tensor([1.0]))
    assert info.variance.item() - 0.1 == pytest.approx(1 - math.exp(-1e-4) / 1.1, abs=1e-12)
    assert not info.inserted.item() and gp.count.item() == 1
    assert gp.insert(torch.tensor([3.0]), torch.tensor([1.0])).inserted.item()
    assert gp.count.item() == 2


def test_float32_tracks_float64():
    torch.manual_seed(8)
    x, y = torch.rand(300, 6, dtype=F64) * 3, torch.randn(300, 2, dtype=F64)
    g64 = SparseOnlineGP(6, 2, capacity=100, dtype=F64)
    g32 = SparseOnlineGP(6, 2, capacity=100, dtype=torch.float32)
    i64 = g64.insert_sequence(x, y)
    i32 = g32.insert_sequence(x.float(), y.float())
    assert torch.equal(i64, i32)  # the same points kept (no near-ties in this data)
    xs = torch.rand(20, 6, dtype=F64) * 3
    err = (g32.predict(xs.float())[0].double() - g64.predict(xs)[0]).abs().max()
    assert err < 1e-4  # measured 1.2e-6
