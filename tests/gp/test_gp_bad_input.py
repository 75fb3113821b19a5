"""Bad input to the GP modules: a ValueError naming the argument and what is allowed, and the
model left exactly as it was."""

import pytest
import torch

from fuzzyrl.gp import ExactGP, SparseOnlineGP


def _snapshot(module):
    return {k: v.clone() for k, v in module.state_dict().items()}


def _assert_unchanged(module, snap):
    now = module.state_dict()
    assert now.keys() == snap.keys()
    for k, v in snap.items():
        assert torch.equal(now[k], v), k


@pytest.fixture
def gp():
    g = SparseOnlineGP(3, 2, capacity=5, batch_shape=(4,))
    g.insert_sequence(torch.rand(7, 4, 3), torch.rand(7, 4, 2))  # full, some replaced
    return g


@pytest.mark.parametrize("x,y,mask,match", [
    (torch.rand(4, 3), torch.tensor([[0.0, float("nan")]] * 4), None,
     r"y must contain only finite values \(no NaN or inf\)"),
    (torch.tensor([[float("inf"), 0, 0]] * 4), torch.rand(4, 2), None,
     r"x must contain only finite values"),
    (torch.rand(4, 2), torch.rand(4, 2), None,
     r"x must have shape \[4, 3\] \(\[\*batch_shape, input_dim\]\), got \[4, 2\]"),
    (torch.rand(3), torch.rand(4, 2), None, r"x must have shape \[4, 3\]"),
    (torch.rand(4, 3), torch.rand(4), None,
     r"y must have shape \[4, 2\] \(\[\*batch_shape, output_dim\]\), got \[4\]"),
    (torch.rand(4, 3), torch.rand(4, 2), torch.ones(4), r"mask must be a bool tensor"),
    (torch.rand(4, 3), torch.rand(4, 2), torch.ones(3, dtype=torch.bool),
     r"mask must have shape \[4\]"),
])
def test_insert_rejects_bad_input_and_leaves_the_model_unchanged(gp, x, y, mask, match):
    snap = _snapshot(gp)
    with pytest.raises(ValueError, match=match):
        gp.insert(x, y, mask)
    _assert_unchanged(gp, snap)


def test_predict_and_remove_reject_bad_input(gp):
    snap = _snapshot(gp)
    with pytest.raises(ValueError, match=r"x must have shape \[4, N, 3\], got \[4, 3\]"):
        gp.predict(torch.rand(4, 3))
    with pytest.raises(ValueError, match=r"index must satisfy 0 <= index < count"):
        gp.remove(torch.tensor([0, 1, 5, 0]))
    with pytest.raises(ValueError, match=r"index must have shape \[4\]"):
        gp.remove(torch.tensor([0, 1]))
    _assert_unchanged(gp, snap)


@pytest.mark.parametrize("kwargs,match", [
    (dict(capacity=0), r"capacity must be an integer >= 1, got 0"),
    (dict(capacity=-3), r"capacity must be an integer >= 1, got -3"),
    (dict(capacity=2.5), r"capacity must be an integer >= 1, got 2.5"),
    (dict(output_dim=0), r"output_dim must be an integer >= 1, got 0"),
    (dict(lengthscale=0.0), r"lengthscale must be finite and > 0, got 0.0"),
    (dict(lengthscale=float("nan")), r"lengthscale must be finite and > 0"),
    (dict(noise=-0.1), r"noise must be finite and > noise_floor = 1e-06, got -0.1"),
    (dict(dtype=torch.float16), r"dtype must be torch.float32 or torch.float64"),
    (dict(health_every=-1), r"health_every must be an integer >= 0, got -1"),
    (dict(novelty_threshold=-1.0), r"novelty_threshold must be >= 0, got -1.0"),
])
def test_constructor_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SparseOnlineGP(3, **kwargs)


def test_input_dim_rejected():
    with pytest.raises(ValueError, match=r"input_dim must be an integer >= 1, got 0"):
        SparseOnlineGP(0)


def test_setting_a_bad_hyperparameter_leaves_it_unchanged(gp):
    snap = _snapshot(gp)
    with pytest.raises(ValueError, match=r"noise must be finite and > noise_floor"):
        gp.noise = torch.tensor([0.1, 0.1, float("nan"), 0.1])
    with pytest.raises(ValueError, match=r"lengthscale must be finite and > 0"):
        gp.lengthscale = -1.0
    _assert_unchanged(gp, snap)


def test_exact_gp_rejects_bad_training_data():
    gp = ExactGP(2, 1, batch_shape=(2,), dtype=torch.float64)
    gp.set_train_data(torch.rand(2, 5, 2, dtype=torch.float64), torch.rand(2, 5, 1,
                                                                           dtype=torch.float64))
    snap = _snapshot(gp)
    with pytest.raises(ValueError, match=r"x and y must contain only finite values"):
        gp.set_train_data(torch.rand(2, 5, 2), torch.full((2, 5, 1), float("nan")))
    with pytest.raises(ValueError, match=r"y must have shape \[2, 5, 1\]"):
        gp.set_train_data(torch.rand(2, 5, 2), torch.rand(2, 4, 1))
    with pytest.raises(ValueError, match=r"x must have shape \[\*batch_shape=\[2\], N, "
                                         r"input_dim=2\], got \[2, 5, 3\]"):
        gp.set_train_data(torch.rand(2, 5, 3), torch.rand(2, 5, 1))
    with pytest.raises(ValueError, match=r"mask must be a bool tensor of shape \[2, 5\]"):
        gp.set_train_data(torch.rand(2, 5, 2), torch.rand(2, 5, 1), torch.ones(2, 5))
    _assert_unchanged(gp, snap)


@pytest.mark.parametrize("make", ["sogp", "exact"])
def test_nonfinite_query_gives_nan_and_no_gradient(make):
    """Issue 16: a NaN query must not poison the hyperparameters' gradients (no host sync)."""
    torch.manual_seed(0)
    x, y = torch.rand(6, 2), torch.rand(6, 1)
    if make == "sogp":
        gp = SparseOnlineGP(2, 1, capacity=8, dtype=torch.float64)
        gp.insert_sequence(x.double(), y.double())
    else:
        gp = ExactGP(2, 1, dtype=torch.float64)
        gp.set_train_data(x.double()[None].squeeze(0), y.double())
    q = torch.tensor([[0.2, 0.3], [float("nan"), 0.1], [0.5, float("inf")], [0.9, 0.4]], dtype=torch.float64)
    mean, var = gp.predict(q)
    assert torch.isnan(mean[1:3]).all() and torch.isnan(var[1:3]).all()
    ok_mean, ok_var = gp.predict(q[[0, 3]])
    assert torch.equal(mean[[0, 3]], ok_mean) and torch.equal(var[[0, 3]], ok_var)
    loss = mean[[0, 3]].sum() + var[[0, 3]].sum() + 0 * mean.nan_to_num().sum()
    loss.backward()
    grads = [p.grad for p in gp.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
