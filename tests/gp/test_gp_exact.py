"""Exact GP and SOGP below capacity vs GPyTorch ExactGP and scikit-learn (float64, 1e-6);
marginal-likelihood gradients; fitting."""

import math

import pytest
import torch

from fuzzyrl.gp import ExactGP, SparseOnlineGP, fit_hyperparameters
from fuzzyrl.gp import functional as F

F64 = torch.float64
TOL = 1e-6


def _data(seed, p=3, n=40, d=3, o=2):
    g = torch.Generator().manual_seed(seed)
    x = 2 * torch.rand(p, n, d, generator=g, dtype=F64)
    y = torch.sin(x.sum(-1, keepdim=True) * torch.arange(1, o + 1, dtype=F64))
    y = y + 0.1 * torch.randn(p, n, o, generator=g, dtype=F64)
    xs = 2 * torch.rand(p, 15, d, generator=g, dtype=F64)
    return x, y, xs


def _sogp(x, y, lengthscale, noise=0.1):
    p, n, d = x.shape
    gp = SparseOnlineGP(d, y.shape[-1], capacity=n + 5, batch_shape=(p,), dtype=F64,
                        lengthscale=lengthscale, noise=noise)
    gp.insert_sequence(x.transpose(0, 1), y.transpose(0, 1))
    assert gp.count.tolist() == [n] * p
    return gp


LENGTHSCALES = torch.tensor([[0.5], [1.0], [2.0]], dtype=F64)


def test_exact_gp_and_sogp_match_gpytorch():
    gpytorch = pytest.importorskip("gpytorch")
    x, y, xs = _data(0)
    exact = ExactGP(3, 2, batch_shape=(3,), lengthscale=LENGTHSCALES, noise=0.1, dtype=F64)
    exact.set_train_data(x, y)
    sogp = _sogp(x, y, LENGTHSCALES)
    ours = {"exact": exact.predict(xs), "sogp": sogp.predict(xs)}

    class Model(gpytorch.models.ExactGP):
        def __init__(self, tx, ty, lik):
            super().__init__(tx, ty, lik)
            self.mean = gpytorch.means.ZeroMean()
            self.cov = gpytorch.kernels.RBFKernel()

        def forward(self, z):
            return gpytorch.distributions.MultivariateNormal(self.mean(z), self.cov(z))

    worst = 0.0
    for p in range(3):
        for o in range(2):
            lik = gpytorch.likelihoods.GaussianLikelihood().double()
            model = Model(x[p], y[p, :, o], lik).double()
            model.cov.lengthscale = LENGTHSCALES[p].item()
            lik.noise = 0.1
            model.eval()
            lik.eval()
            with torch.no_grad(), gpytorch.settings.max_cholesky_size(10_000), \
                    gpytorch.settings.fast_pred_var(False):
                pred = lik(model(xs[p]))
            for mean, var in ours.values():
                worst = max(worst, (mean[p, :, o] - pred.mean).abs().max().item(),
                            (var[p] - pred.variance).abs().max().item())
    assert worst < TOL  # measured 4.0e-9 (GPyTorch's own rounding; sklearn agrees to 6e-14)


def test_exact_gp_and_sogp_match_sklearn():
    sk = pytest.importorskip("sklearn.gaussian_process")
    kernels = pytest.importorskip("sklearn.gaussian_process.kernels")
    x, y, xs = _data(1)
    exact = ExactGP(3, 2, batch_shape=(3,), lengthscale=LENGTHSCALES, noise=0.1, dtype=F64)
    exact.set_train_data(x, y)
    sogp = _sogp(x, y, LENGTHSCALES)
    worst = 0.0
    for p in range(3):
        reg = sk.GaussianProcessRegressor(
            kernel=kernels.RBF(length_scale=LENGTHSCALES[p].item(), length_scale_bounds="fixed"),
            alpha=0.1, optimizer=None, normalize_y=False)
        reg.fit(x[p].numpy(), y[p].numpy())  # multi-output y [N, O]
        mean, std = reg.predict(xs[p].numpy(), return_std=True)
        mean, latent = torch.from_numpy(mean), torch.from_numpy(std).pow(2)  # latent (no s2)
        for model in (exact, sogp):
            m, v = model.predict(xs, include_noise=False)
            worst = max(worst, (m[p] - mean).abs().max().item(),
                        (v[p] - latent[:, 0]).abs().max().item())
        lml = exact.log_marginal_likelihood()[p].item()
        # sklearn sums the log likelihood over the output columns, as we do
        assert lml == pytest.approx(reg.log_marginal_likelihood_value_, abs=TOL)
    assert worst < TOL  # measured 5.6e-14


def test_log_marginal_likelihood_hand_computed():
    # one point x = 0, y = 2, s2 = 0.1: C = 1.1, log p = -y^2 / (2 C) - log(C) / 2 - log(2 pi) / 2
    #   = -4 / 2.2 - 0.0476550899 - 0.9189385332 = -1.8181818182 - 0.9665936231 = -2.7847754413
    gp = ExactGP(1, 1, noise=0.1, dtype=F64)
    gp.set_train_data(torch.zeros(1, 1, dtype=F64), torch.full((1, 1), 2.0, dtype=F64))
    assert gp.log_marginal_likelihood().item() == pytest.approx(-2.7847754413, abs=1e-9)
    assert -4 / 2.2 - 0.5 * math.log(1.1) - 0.5 * math.log(2 * math.pi) == pytest.approx(
        -2.7847754413, abs=1e-9)


def test_exact_gp_mask_equals_unpadded_and_batched_equals_loop():
    x, y, xs = _data(2, p=2, n=12)
    mask = torch.ones(2, 12, dtype=torch.bool)
    mask[1, 7:] = False  # model 1 has only 7 points; the padding holds garbage
    x_pad, y_pad = x.clone(), y.clone()
    x_pad[1, 7:], y_pad[1, 7:] = 99.0, -5.0
    gp = ExactGP(3, 2, batch_shape=(2,), lengthscale=0.8, dtype=F64)
    gp.set_train_data(x_pad, y_pad, mask)
    mean, var = gp.predict(xs)
    lml = gp.log_marginal_likelihood()
    for p, n in ((0, 12), (1, 7)):
        one = ExactGP(3, 2, lengthscale=0.8, dtype=F64)
        one.set_train_data(x[p, :n], y[p, :n])
        m1, v1 = one.predict(xs[p])
        assert (m1 - mean[p]).abs().max() < 1e-12 and (v1 - var[p]).abs().max() < 1e-12
        assert one.log_marginal_likelihood().item() == pytest.approx(lml[p].item(), abs=1e-10)


def test_sogp_marginal_likelihood_equals_exact_on_its_basis():
    x, y, _ = _data(3, n=20)
    sogp = _sogp(x, y, LENGTHSCALES)
    exact = ExactGP(3, 2, batch_shape=(3,), lengthscale=LENGTHSCALES, dtype=F64)
    exact.set_train_data(x, y)
    assert torch.allclose(sogp.log_marginal_likelihood(), exact.log_marginal_likelihood(),
                          atol=1e-10, rtol=0)


@pytest.mark.parametrize("cls", ["exact", "sogp"])
def test_every_raw_parameter_gets_a_finite_nonzero_gradient(cls):
    x, y, _ = _data(4, n=15)
    if cls == "exact":
        gp = ExactGP(3, 2, batch_shape=(3,), lengthscale=LENGTHSCALES, ard=True, dtype=F64)
        gp.set_train_data(x, y)
    else:
        gp = _sogp(x, y, 1.3)
    gp.log_marginal_likelihood().sum().backward()
    for name in ("raw_lengthscale", "raw_noise"):
        grad = getattr(gp, name).grad
        assert grad is not None and torch.isfinite(grad).all() and (grad != 0).all(), name


def test_log_marginal_likelihood_gradcheck():
    x, y, _ = _data(5, p=2, n=6, d=2, o=1)
    ls = torch.tensor([[0.7, 1.2], [1.5, 0.9]], dtype=F64, requires_grad=True)
    s2 = torch.tensor([0.1, 0.3], dtype=F64, requires_grad=True)
    mask = torch.tensor([[True] * 6, [True] * 4 + [False] * 2])
    assert torch.autograd.gradcheck(
        lambda a, b: F.gp_log_marginal_likelihood(x, y, a, b, mask), (ls, s2))


def test_fitting_raises_the_likelihood_and_refreshes_the_sogp():
    x, y, xs = _data(6, p=2, n=30)
    sogp = _sogp(x[:2], y[:2], torch.tensor([[4.0], [0.2]], dtype=F64), noise=0.5)
    before = sogp.log_marginal_likelihood()
    losses = fit_hyperparameters(sogp, steps=40, lr=0.1)
    after = sogp.log_marginal_likelihood()
    assert (after > before + 1.0).all() and losses[-1] < losses[0]
    assert sogp.health().max() < 1e-10  # C^-1 recomputed for the new hyperparameters
    exact = ExactGP(3, 2, batch_shape=(2,), dtype=F64,
                    lengthscale=sogp.lengthscale.detach(), noise=sogp.noise.detach())
    exact.set_train_data(x[:2], y[:2])
    assert (exact.predict(xs[:2])[0] - sogp.predict(xs[:2])[0]).abs().max() < 1e-9
