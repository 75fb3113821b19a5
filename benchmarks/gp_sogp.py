"""Sparse online GP: fuzzyrl vs GPyTorch (exact GP, refit per point) and a plain torch loop.

    python benchmarks/gp_sogp.py [--capacity 900] [--dim 6] [--outputs 2] [--models 64]
                                 [--dtype float32] [--device cpu] [--json]

P3's setting: RBF kernel (length scale ``--lengthscale``), noise variance 0.1, capacity
``--capacity`` basis points, ``--dim`` inputs, ``--outputs`` outputs. Every model starts full
(``capacity`` random points, inverse by Cholesky), and each timed step offers one new point:
insert (eq 7-10), score (eq 11), remove the lowest. Inputs are uniform in ``[0, 3]^D``.

Rows (time per insert step, median over the timed steps, with the fastest step and the median CPU
time of this thread, which a loaded box inflates less; ratio = peer / fuzzyrl, of the medians):

1. one model: ``SparseOnlineGP.insert`` (input checks on, health check every 256 inserts, as
   shipped: on the CPU the fused native kernel of ``fuzzyrl.gp.native``) vs
   * fuzzyrl's torch path (``backend="torch"``: the same equations as torch ops, what CUDA and
     machines without a C compiler run);
   * plain torch: one model, one point at a time, the textbook way -- grow ``C^-1`` to
     ``(S+1) x (S+1)`` with ``torch.cat``, score, index out the removed row and column;
   * GPyTorch ``ExactGP`` refit per point: ``set_train_data`` on the newest ``S`` points and a
     predictive mean and variance at the new point (Cholesky forced with
     ``max_cholesky_size``; on output 0 only, so a lower bound for ``O`` outputs).
2. ``--models`` models: one batched ``insert`` call vs the torch path, the plain loop over the
   models and GPyTorch in batch mode (``batch_shape=[P]``). The memory floor beside it, on the
   same ``[P, S, S]`` inverses: one read (``sum``), one in-place read and write (``mul_(1)``:
   the least an update of ``C^-1`` must do) and a plain copy into another buffer, with their
   GB/s (one insert reads the upper triangle once for ``Q k`` and reads and writes the matrix
   once for the update: 1.5 reads + 1 write).

``torch.set_num_threads(--threads)`` (default 1). The box's load average is printed: other
processes slow every row alike. ``--device cuda`` runs every row on the GPU (synchronised
timers).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

from fuzzyrl.gp import SparseOnlineGP

sys.path.insert(0, str(Path(__file__).resolve().parent))  # machine.py, when run by `fuzzyrl bench`
from machine import cpu_name, load  # noqa: E402


class PlainSOGP:
    """The textbook single-model SOGP in plain torch (the prototype fuzzyrl replaces)."""

    def __init__(self, x, y, lengthscale, noise):
        self.ls, self.s2, self.cap = lengthscale, noise, x.shape[0]
        self.X, self.Y = x.clone(), y.clone()
        k = torch.exp(-0.5 * torch.cdist(x / lengthscale, x / lengthscale).pow(2))
        self.Q = torch.linalg.inv(k + noise * torch.eye(x.shape[0], dtype=x.dtype,
                                                         device=x.device))

    def insert(self, x, y):
        k = torch.exp(-0.5 * ((self.X - x) / self.ls).pow(2).sum(-1))
        q = self.Q @ k
        gamma = 1.0 / (self.s2 + 1.0 - k @ q)
        m = -gamma * q
        big = self.Q + torch.outer(m, m) / gamma
        self.Q = torch.cat([torch.cat([big, m[:, None]], 1),
                            torch.cat([m, gamma.reshape(1)])[None]], 0)
        self.X = torch.cat([self.X, x[None]])
        self.Y = torch.cat([self.Y, y[None]])
        if self.X.shape[0] > self.cap:
            j = int(torch.argmin(1.0 / self.Q.diagonal()))
            keep = torch.arange(self.X.shape[0], device=x.device) != j
            a = self.Q[keep, j]
            self.Q = self.Q[keep][:, keep] - torch.outer(a, a) / self.Q[j, j]
            self.X, self.Y = self.X[keep], self.Y[keep]


def _sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize()


def _time(step, steps, device) -> tuple[list[float], list[float]]:
    """Wall and CPU (this thread's) seconds of each of ``steps`` calls of ``step(t)``."""
    wall, cpu = [], []
    for t in range(steps):
        _sync(device)
        t0, c0 = time.perf_counter(), time.thread_time()
        step(t)
        _sync(device)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    return wall, cpu


def _gpytorch_model(x, y, lengthscale, noise, batch_shape):
    import gpytorch

    class Model(gpytorch.models.ExactGP):
        def __init__(self, tx, ty, lik):
            super().__init__(tx, ty, lik)
            self.mean = gpytorch.means.ZeroMean(batch_shape=batch_shape)
            self.cov = gpytorch.kernels.RBFKernel(batch_shape=batch_shape)

        def forward(self, z):
            return gpytorch.distributions.MultivariateNormal(self.mean(z), self.cov(z))

    lik = gpytorch.likelihoods.GaussianLikelihood(batch_shape=batch_shape)
    model = Model(x, y, lik).to(device=x.device, dtype=x.dtype)
    model.cov.lengthscale = lengthscale
    lik.noise = noise
    model.eval()
    lik.eval()
    return model, lik


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--capacity", type=int, default=900, help="basis points S (default 900)")
    ap.add_argument("--dim", type=int, default=6, help="input dimension D (default 6)")
    ap.add_argument("--outputs", type=int, default=2, help="outputs O (default 2)")
    ap.add_argument("--models", type=int, default=64, help="models P, batched row (default 64)")
    ap.add_argument("--lengthscale", type=float, default=1.0, help="RBF length scale (1.0)")
    ap.add_argument("--noise", type=float, default=0.1, help="noise variance (P3: 0.1)")
    ap.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    ap.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--steps", type=int, default=400, help="timed steps, one model (400)")
    ap.add_argument("--batch-steps", type=int, default=30, help="timed steps, batched (30)")
    ap.add_argument("--peer-steps", type=int, default=5, help="timed steps, slow peers (5)")
    ap.add_argument("--no-gpytorch", action="store_true", help="skip the GPyTorch rows")
    ap.add_argument("--json", action="store_true", help="print the results as JSON too")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    dtype = getattr(torch, args.dtype)
    s, d, o, p = args.capacity, args.dim, args.outputs, args.models
    ls, s2 = args.lengthscale, args.noise
    gen = torch.Generator().manual_seed(0)
    nsteps = max(args.steps, args.batch_steps, args.peer_steps) + 1

    def data(models):
        x0 = 3 * torch.rand(models, s, d, generator=gen, dtype=dtype)
        y0 = torch.randn(models, s, o, generator=gen, dtype=dtype)
        xs = 3 * torch.rand(nsteps, models, d, generator=gen, dtype=dtype)
        ys = torch.randn(nsteps, models, o, generator=gen, dtype=dtype)
        return x0.to(device), y0.to(device), xs.to(device), ys.to(device)

    def full_gp(models, x0, y0, backend="auto"):
        gp = SparseOnlineGP(d, o, capacity=s, batch_shape=(models,), lengthscale=ls, noise=s2,
                            dtype=dtype, device=device, backend=backend)
        gp.basis.copy_(x0)
        gp.targets.copy_(y0)
        gp.count.fill_(s)
        gp.refresh()
        return gp

    res: dict = {"capacity": s, "dim": d, "outputs": o, "models": p, "dtype": args.dtype,
                 "device": str(device), "threads": args.threads, "torch": torch.__version__,
                 "cpu": cpu_name(), "load_before": load()}
    if device.type == "cuda":
        res["gpu"] = torch.cuda.get_device_name(device)
    else:
        from fuzzyrl.gp import native

        res["native"] = "ok" if native.native_available() else native.native_error()

    # -- 1. one model --------------------------------------------------------------------
    x0, y0, xs, ys = data(1)
    gp = full_gp(1, x0, y0)
    gp.insert(xs[-1], ys[-1])  # warm-up
    t_fz = _time(lambda t: gp.insert(xs[t], ys[t]), args.steps, device)
    rows = {"one_fuzzyrl": t_fz}
    if device.type == "cpu":
        gpt = full_gp(1, x0, y0, "torch")
        gpt.insert(xs[-1], ys[-1])
        rows["one_torchpath"] = _time(lambda t: gpt.insert(xs[t], ys[t]), args.steps, device)
        del gpt
    plain = PlainSOGP(x0[0], y0[0], ls, s2)
    plain.insert(xs[-1, 0], ys[-1, 0])
    t_pl = _time(lambda t: plain.insert(xs[t, 0], ys[t, 0]), args.steps // 4 or 1, device)
    rows["one_plain"] = t_pl
    if not args.no_gpytorch:
        import gpytorch

        window = [x0[0], y0[0, :, 0]]
        model, lik = _gpytorch_model(x0[0], y0[0, :, 0], ls, s2, torch.Size())

        def gpy_step(t):
            window[0] = torch.cat([window[0][1:], xs[t, 0][None]])
            window[1] = torch.cat([window[1][1:], ys[t, 0, :1]])
            model.set_train_data(window[0], window[1], strict=False)
            with torch.no_grad(), gpytorch.settings.max_cholesky_size(10 * s):
                pred = lik(model(xs[t, 0][None]))
                pred.mean, pred.variance  # noqa: B018  (forces the solve)

        gpy_step(0)
        rows["one_gpytorch"] = _time(gpy_step, args.peer_steps, device)

    # -- 2. P models ----------------------------------------------------------------------
    x0, y0, xs, ys = data(p)
    gp = full_gp(p, x0, y0)
    gp.insert(xs[-1], ys[-1])
    rows["batch_fuzzyrl"] = _time(lambda t: gp.insert(xs[t], ys[t]), args.batch_steps, device)
    if device.type == "cpu":
        gpt = full_gp(p, x0, y0, "torch")
        gpt.insert(xs[-1], ys[-1])
        rows["batch_torchpath"] = _time(lambda t: gpt.insert(xs[t], ys[t]), args.batch_steps, device)
        del gpt
    # the memory floor on the same data
    q = gp.c_inv
    other = torch.empty_like(q)
    other.copy_(q)
    rows["floor_read"] = _time(lambda t: q.sum(), args.batch_steps, device)
    rows["floor_inplace"] = _time(lambda t: q.mul_(1.0), args.batch_steps, device)
    rows["floor_copy"] = _time(lambda t: other.copy_(q), args.batch_steps, device)
    other = None  # noqa: F841  (frees the copy)
    plains = [PlainSOGP(x0[i], y0[i], ls, s2) for i in range(p)]

    def plain_step(t):
        for i, m in enumerate(plains):
            m.insert(xs[t, i], ys[t, i])

    rows["batch_plain"] = _time(plain_step, args.peer_steps, device)
    if not args.no_gpytorch:
        window = [x0, y0[..., 0]]
        model, lik = _gpytorch_model(x0, y0[..., 0], ls, s2, torch.Size([p]))

        def gpyb_step(t):
            window[0] = torch.cat([window[0][:, 1:], xs[t][:, None]], 1)
            window[1] = torch.cat([window[1][:, 1:], ys[t][:, None, 0]], 1)
            model.set_train_data(window[0], window[1], strict=False)
            with torch.no_grad(), gpytorch.settings.max_cholesky_size(10 * s):
                pred = lik(model(xs[t][:, None]))
                pred.mean, pred.variance  # noqa: B018

        gpyb_step(0)
        rows["batch_gpytorch"] = _time(gpyb_step, max(1, args.peer_steps // 2), device)

    med = {k: statistics.median(v[0]) * 1e3 for k, v in rows.items()}
    fastest = {k: min(v[0]) * 1e3 for k, v in rows.items()}
    cpu = {k: statistics.median(v[1]) * 1e3 for k, v in rows.items()}
    res["ms_per_insert"] = med
    res["min_ms_per_insert"] = fastest
    res["cpu_ms_per_insert"] = cpu
    res["health_refreshes"] = gp.refreshes
    res["load_after"] = load()

    print(f"SOGP insert at capacity  S={s} D={d} O={o}  {args.dtype}  device={device}"
          f"  threads={args.threads}  torch {torch.__version__}")
    print(f"machine: {res['cpu']}" + (f"  gpu: {res['gpu']}" if "gpu" in res else "")
          + f"  load before/after: {res['load_before']} / {res['load_after']}")
    if "native" in res:
        print(f"native kernel: {res['native']}")
    goal = {"one": 1.0, "batch": 10.0}
    for group, label in (("one", "1 model"), ("batch", f"{p} models")):
        base = med[f"{group}_fuzzyrl"]
        key = f"{group}_fuzzyrl"
        print(f"  {label:>10}  fuzzyrl  {base:10.3f} ms/insert  (min {fastest[key]:.3f}, CPU {cpu[key]:.3f})"
              f"   goal <= {goal[group]:g} ms")
        for peer in ("torchpath", "plain", "gpytorch"):
            key = f"{group}_{peer}"
            if key in med:
                print(f"  {'':>10}  {peer:<9}{med[key]:10.3f} ms/insert  (min {fastest[key]:.3f}, CPU {cpu[key]:.3f})"
                      f"   ratio {med[key] / base:7.1f}x")
    nbytes = p * s * s * torch.empty((), dtype=dtype).element_size()
    res["c_inv_bytes"] = nbytes
    print(f"  memory floor, the {p} inverses ({nbytes / 1e6:.0f} MB):")
    for key, what, moved in (("floor_read", "read (sum)", 1), ("floor_inplace", "read+write in place", 2),
                             ("floor_copy", "copy to another buffer", 2)):
        print(f"  {'':>10}  {what:<23}{med[key]:8.3f} ms  {moved * nbytes / med[key] / 1e6:6.1f} GB/s"
              f"  (min {fastest[key]:.3f}, CPU {cpu[key]:.3f})")
    if args.json:
        print(json.dumps(res, indent=1))
    return res


if __name__ == "__main__":
    main()
