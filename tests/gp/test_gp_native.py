"""The fused native SOGP insert (fuzzyrl.gp.native) against the torch path, and its fallback."""

import copy

import pytest
import torch

from fuzzyrl.gp import SparseOnlineGP, native
from fuzzyrl.gp import functional as F

F64, F32 = torch.float64, torch.float32

pytestmark = pytest.mark.skipif(not native.native_available(), reason=f"no native kernel: {native.native_error()}")


def _case(seed, p, cap, d, o, dtype, ard=False):
    g = torch.Generator().manual_seed(seed)
    ls = (0.4 + torch.rand(p, d if ard else 1, generator=g, dtype=F64)).to(dtype)
    s2 = (0.05 + 0.2 * torch.rand(p, generator=g, dtype=F64)).to(dtype)
    return g, ls, s2


def _rel(a, b):
    return ((a.double() - b.double()).abs().max() / b.double().abs().max().clamp_min(1e-300)).item()


@pytest.mark.parametrize("p,cap,d,o,ard", [(3, 12, 3, 2, False), (2, 40, 6, 1, True), (1, 7, 1, 3, False),
                                           (5, 33, 6, 2, False), (2, 1, 2, 1, False)])
def test_float64_trajectory_equals_torch(p, cap, d, o, ard):
    """Whole insert sequences below and past capacity (with masks, removals and skips): the same
    decisions, slots and points, the values to 1e-12 of the largest entry."""
    g, ls, s2 = _case(p * 100 + cap, p, cap, d, o, F64, ard)
    st_t, st_n = F.sogp_init(p, cap, d, o, dtype=F64), F.sogp_init(p, cap, d, o, dtype=F64)
    n_replace = n_skip = 0
    for _ in range(4 * cap):
        x, y = 2 * torch.rand(p, d, generator=g, dtype=F64), torch.randn(p, o, generator=g, dtype=F64)
        mask = torch.rand(p, generator=g) < 0.85
        st_t, it = F.sogp_insert(st_t, x, y, ls, s2, mask=mask, backend="torch")
        st_n, inn = F.sogp_insert(st_n, x, y, ls, s2, mask=mask, backend="native")
        for name in ("inserted", "removed", "slot"):
            assert torch.equal(getattr(it, name), getattr(inn, name)), name
        assert _rel(inn.variance, it.variance) < 1e-12
        assert torch.equal(st_n.basis, st_t.basis) and torch.equal(st_n.targets, st_t.targets)
        assert torch.equal(st_n.count, st_t.count)
        assert _rel(st_n.c_inv, st_t.c_inv) < 1e-12 and _rel(st_n.alpha, st_t.alpha) < 1e-12
        n_replace += int((it.removed >= 0).sum())
        n_skip += int((~it.inserted & mask & (st_t.count == cap)).sum())
    assert n_replace > 0 and n_skip > 0  # both branches of eq 11 exercised
    assert torch.equal(st_n.c_inv, st_n.c_inv.transpose(-1, -2))  # exactly symmetric
    for i in range(p):
        n = int(st_n.count[i])
        assert not st_n.c_inv[i, n:].any() and not st_n.c_inv[i, :, n:].any() and not st_n.alpha[i, n:].any()


@pytest.mark.parametrize("cap,o", [(30, 2), (64, 1)])
def test_float32_one_step_equals_torch(cap, o):
    """float32 from the same state each step (so rounding does not compound): the same
    decisions, the values within 2e-5 of the largest entry (measured up to 5e-6: ``Q``'s update
    cancels large terms, so the torch path's and the kernel's summation orders part by ~50 ulp)."""
    p, d = 4, 6
    g, ls, s2 = _case(cap, p, cap, d, o, F32)
    st = F.sogp_init(p, cap, d, o, dtype=F32)
    worst = 0.0
    for t in range(3 * cap):
        x, y = 2 * torch.rand(p, d, generator=g), torch.randn(p, o, generator=g)
        st_t, it = F.sogp_insert(st, x, y, ls, s2, backend="torch")
        st_n, inn = F.sogp_insert(st, x, y, ls, s2, backend="native")
        for name in ("inserted", "removed", "slot"):
            assert torch.equal(getattr(it, name), getattr(inn, name)), (t, name)
        assert torch.equal(st_n.basis, st_t.basis) and torch.equal(st_n.count, st_t.count)
        worst = max(worst, _rel(st_n.c_inv, st_t.c_inv), _rel(st_n.alpha, st_t.alpha),
                    _rel(inn.variance, it.variance))
        st = st_t
    assert worst < 2e-5


def test_float32_trajectory_tracks_float64_as_torch_does():
    """Over a long float32 run the native path is as close to float64 as the torch path is
    (measured: predictive means 5.7e-6 from float64, torch's 1.2e-5)."""
    p, cap, d, o = 2, 50, 6, 2
    g, ls, s2 = _case(11, p, cap, d, o, F64)
    st64 = F.sogp_init(p, cap, d, o, dtype=F64)
    st_t, st_n = F.sogp_init(p, cap, d, o, dtype=F32), F.sogp_init(p, cap, d, o, dtype=F32)
    for _ in range(3 * cap):
        x, y = 2 * torch.rand(p, d, generator=g, dtype=F64), torch.randn(p, o, generator=g, dtype=F64)
        st64, i64 = F.sogp_insert(st64, x, y, ls, s2, backend="torch")
        st_t, it = F.sogp_insert(st_t, x.float(), y.float(), ls.float(), s2.float(), backend="torch")
        st_n, inn = F.sogp_insert(st_n, x.float(), y.float(), ls.float(), s2.float(), backend="native")
        assert torch.equal(it.inserted, inn.inserted) and torch.equal(i64.inserted, inn.inserted)
    xs = 2 * torch.rand(p, 20, d, generator=g, dtype=F64)
    m64 = F.sogp_predict(st64, xs, ls, s2)[0]
    err_t = (F.sogp_predict(st_t, xs.float(), ls.float(), s2.float())[0].double() - m64).abs().max()
    err_n = (F.sogp_predict(st_n, xs.float(), ls.float(), s2.float())[0].double() - m64).abs().max()
    assert err_n < 1e-4 and err_n < 4 * err_t + 1e-6


def test_module_uses_native_by_default_and_matches_torch(monkeypatch):
    calls = []
    real = native.sogp_insert_native_
    monkeypatch.setattr(native, "sogp_insert_native_", lambda *a: calls.append(1) or real(*a))
    g = torch.Generator().manual_seed(3)
    kw = dict(capacity=15, batch_shape=(3,), lengthscale=0.7, dtype=F64, health_every=7, health_rows=3)
    auto, ref = SparseOnlineGP(2, 2, **kw), SparseOnlineGP(2, 2, backend="torch", **kw)
    x, y = 3 * torch.rand(60, 3, 2, generator=g, dtype=F64), torch.randn(60, 3, 2, generator=g, dtype=F64)
    assert torch.equal(auto.insert_sequence(x, y), ref.insert_sequence(x, y))
    assert len(calls) == 60 and auto.refreshes == ref.refreshes
    for name in ("basis", "targets", "count"):
        assert torch.equal(getattr(auto, name), getattr(ref, name))
    assert _rel(auto.c_inv, ref.c_inv) < 1e-12 and _rel(auto.alpha, ref.alpha) < 1e-12
    xs = 3 * torch.rand(3, 4, 2, generator=g, dtype=F64)
    for a, b in zip(auto.predict(xs), ref.predict(xs), strict=True):
        assert (a - b).abs().max() < 1e-12


def test_thread_split_changes_nothing(monkeypatch):
    p, cap, d, o = 6, 20, 3, 1
    g, ls, s2 = _case(5, p, cap, d, o, F64)
    xs, ys = torch.rand(50, p, d, generator=g, dtype=F64), torch.randn(50, p, o, generator=g, dtype=F64)

    def run(threads):
        st = F.sogp_init(p, cap, d, o, dtype=F64)
        old = torch.get_num_threads()
        torch.set_num_threads(threads)
        try:
            for t in range(50):
                st, _ = F.sogp_insert(st, xs[t], ys[t], ls, s2, backend="native")
        finally:
            torch.set_num_threads(old)
        return st

    one = run(1)
    monkeypatch.setattr(native, "_MIN_ENTRIES_PER_THREAD", 1)
    three = run(3)
    for a, b in zip(one, three, strict=True):
        assert torch.equal(a, b)


def test_backend_choice_and_refusals():
    st = F.sogp_init(2, 5, 2, 1, dtype=F64)
    x, y = torch.zeros(2, 2, dtype=F64), torch.zeros(2, 1, dtype=F64)
    ls, s2 = torch.ones(2, 1, dtype=F64), torch.full((2,), 0.1, dtype=F64)
    with pytest.raises(ValueError, match="backend: must be 'auto', 'torch' or 'native', got 'fast'"):
        F.sogp_insert(st, x, y, ls, s2, backend="fast")
    with pytest.raises(ValueError, match="backend must be 'auto', 'torch' or 'native'"):
        SparseOnlineGP(2, capacity=4, backend="c")
    with pytest.raises(ValueError, match="backend='native' cannot run this insert: mixed dtypes"):
        F.sogp_insert(st, x.float(), y, ls, s2, backend="native")
    with pytest.raises(ValueError, match="requires grad"):
        F.sogp_insert(st, x, y, ls.requires_grad_(), s2, backend="native")
    lsv = torch.ones(2, 2, dtype=F64)[:, :1]  # a non-contiguous lengthscale is copied, fine
    _, info = F.sogp_insert(st, x, y, lsv, s2, backend="native")
    assert info.inserted.all()
    big = F.sogp_init(2, 5, 2, 1, dtype=F64)
    strided = F.SOGPState(big.basis, big.targets, big.alpha, big.c_inv.transpose(1, 2), big.count)
    with pytest.raises(ValueError, match="not contiguous"):
        F.sogp_insert(strided, x, y, ls.detach(), s2, backend="native", inplace=True)
    _, info = F.sogp_insert(strided, x, y, ls.detach(), s2, inplace=True)  # auto: torch
    assert info.inserted.all()


def fresh_kernel():
    """A copy of the kernel's build state that has not been tried yet (the loaded one is kept)."""
    k = copy.copy(native.KERNEL)
    k.reset()
    return k


@pytest.mark.parametrize("env", [{"FUZZYRL_GP_NATIVE": "0"}, {"CC": "/nonexistent/cc"}], ids=["disabled", "no-compiler"])
def test_fallback_without_native(tmp_path, monkeypatch, env):
    """Disabled by the env var, or no working compiler (and an empty cache): auto runs torch with
    the torch path's results bit for bit, native raises naming the reason."""
    monkeypatch.setattr(native, "KERNEL", fresh_kernel())
    monkeypatch.setenv("FUZZYRL_CACHE_DIR", str(tmp_path))
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    disabled = "FUZZYRL_GP_NATIVE" in env
    g = torch.Generator().manual_seed(9)
    x, y = torch.rand(30, 2, 3, generator=g, dtype=F64), torch.randn(30, 2, 1, generator=g, dtype=F64)
    auto = SparseOnlineGP(3, 1, capacity=10, batch_shape=(2,), dtype=F64)
    ref = SparseOnlineGP(3, 1, capacity=10, batch_shape=(2,), dtype=F64, backend="torch")
    if disabled:
        auto.insert_sequence(x, y)
    else:
        with pytest.warns(UserWarning, match="native SOGP insert kernel unavailable, using torch"):
            auto.insert_sequence(x, y)
    ref.insert_sequence(x, y)
    assert not native.native_available()
    for name in ("basis", "targets", "alpha", "c_inv", "count"):
        assert torch.equal(getattr(auto, name), getattr(ref, name))
    reason = "disabled by FUZZYRL_GP_NATIVE=0" if disabled else "nonexistent"
    gp = SparseOnlineGP(3, 1, capacity=10, batch_shape=(2,), dtype=F64, backend="native")
    with pytest.raises(RuntimeError, match=f"native SOGP insert kernel is unavailable: .*{reason}"):
        gp.insert(x[0], y[0])
    assert gp.count.tolist() == [0, 0]


@pytest.mark.parametrize("dtype,tol", [(F64, 1e-12), (F32, 2e-5)])
def test_native_prediction_equals_torch(dtype, tol):
    p, cap, d, o = 3, 40, 4, 2
    g, ls, s2 = _case(21, p, cap, d, o, dtype, ard=True)
    st = F.sogp_init(p, cap, d, o, dtype=dtype)
    for t in range(55):  # past capacity, one model lagging (masked half the time)
        mask = torch.tensor([True, True, t % 2 == 0])
        st, _ = F.sogp_insert(st, 2 * torch.rand(p, d, generator=g, dtype=dtype),
                              torch.randn(p, o, generator=g, dtype=dtype), ls, s2, mask=mask)
    for n in (1, 5, native.PREDICT_MAX_QUERIES):
        xq = 2 * torch.rand(p, n, d, generator=g, dtype=dtype)
        for noise in (True, False):
            ref = F.sogp_predict(st, xq, ls, s2, include_noise=noise, backend="torch")
            got = F.sogp_predict(st, xq, ls, s2, include_noise=noise, backend="native")
            assert got[0].shape == ref[0].shape and got[1].shape == ref[1].shape
            assert (got[0] - ref[0]).abs().max() < tol and (got[1] - ref[1]).abs().max() < tol
    empty = F.sogp_init(2, 5, d, o, dtype=dtype)  # no points: mean 0, variance 1 (+ s2)
    mean, var = F.sogp_predict(empty, torch.zeros(2, 3, d, dtype=dtype), ls[:2], s2[:2], backend="native")
    assert not mean.any() and torch.equal(var, (1 + s2[:2, None]).expand(2, 3))


def test_prediction_backend_choice(monkeypatch):
    calls = []
    real = native.sogp_predict_native
    monkeypatch.setattr(native, "sogp_predict_native", lambda *a: calls.append(1) or real(*a))
    gp = SparseOnlineGP(2, 1, capacity=10, batch_shape=(2,), dtype=F64)
    gp.insert_sequence(torch.rand(12, 2, 2, dtype=F64), torch.randn(12, 2, 1, dtype=F64))
    with torch.no_grad():
        gp.predict(torch.rand(2, 3, 2, dtype=F64))  # few queries, no grad: native
        gp.predict(torch.rand(2, native.PREDICT_MAX_QUERIES + 1, 2, dtype=F64))  # many: torch
    assert len(calls) == 1
    mean = gp.predict(torch.rand(2, 3, 2, dtype=F64))[0]  # hyperparameters require grad: torch
    mean.sum().backward()
    assert len(calls) == 1 and gp.raw_lengthscale.grad is not None
    with pytest.raises(ValueError, match="backend='native' cannot run this prediction: x shape"):
        F.sogp_predict(gp.state(), torch.rand(2, 40, 2, dtype=F64), *(t.detach() for t in gp._flat()),
                       backend="native")


def test_hugepage_zeros_is_plain_zeros():
    t = native.hugepage_zeros(5, 700, 700, dtype=F32)
    assert t.shape == (5, 700, 700) and t.dtype == F32 and t.is_contiguous() and not t.any()
    assert not native.hugepage_zeros(3, dtype=F64).any()
