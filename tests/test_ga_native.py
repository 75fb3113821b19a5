"""The fused native GA kernel (fuzzyrl.ga_native) against the torch path of fuzzyrl.ga.

Exactness, as the module documents it: everything but the mutation normals is bit-identical
(checked with pm = 0, and on the genes no mutation touched); a mutated gene may differ from
torch by the normal's last bit (torch's CPU erfinv is MKL's, 1 ulp off the correctly rounded
float for ~0.03% of values), i.e. at most sigma * 2^-20 here, and almost every gene is
bit-equal. Shapes: G populations, N individuals, L genes.
"""

import ctypes
import math
import os
import subprocess
import sys

import pytest
import torch

from fuzzyrl import ga
from fuzzyrl import ga_native as gn
from fuzzyrl.rng import KeyedRNG, hash_uniform

INF, NAN = math.inf, math.nan

needs_native = pytest.mark.skipif(not gn.native_available(), reason=f"no native GA kernel: {gn.native_error()}")


def same(a, b):
    """Bitwise equal, NaN == NaN (torch and the kernel may spell NaN differently)."""
    return (a == b) | (a.isnan() & b.isnan())


def problem(G, N, L, dtype, seed=0, specials=False):
    """Genes and fitness with ties, invalid individuals (-inf, NaN), a population with none
    valid, +inf fitness; ``specials`` adds 0 and -0 genes (the non-crossing BLX fix-up)."""
    g = torch.Generator().manual_seed(seed)
    genes = (torch.randn(G, N, L, generator=g) * 3).to(dtype)
    fit = -(genes.double() ** 2).sum(-1).round()  # rounded: ties
    fit[0, : min(2, N)] = -INF
    fit[-1, N // 2] = NAN
    if G > 2:
        fit[1] = -INF  # no valid individual: all count as valid
    if G > 3:
        fit[2, 0] = INF
    if specials:
        genes[:, :, 0] = 0.0
        genes[:, 1::2, -1] = -0.0
    return genes, fit.to(dtype)


def both(genes, fit, cfg, make_rng, low=None, high=None):
    r_torch, r_native = make_rng(), make_rng()
    ref = ga.ga_offspring(genes, fit, r_torch, cfg, low=low, high=high)
    out = gn.ga_offspring_native(genes, fit, r_native, cfg, low=low, high=high, strict=True)
    return ref, out, r_torch, r_native


def assert_parity(ref, out, cfg, genes, low, high):
    """Bit-equal where no mutation could differ; within sigma 2^-20 (+ one rounding) elsewhere."""
    assert out.shape == ref.shape and out.dtype == ref.dtype
    eq = same(ref, out)
    if cfg.pm == 0:
        assert bool(eq.all()), f"{int((~eq).sum())} genes differ with pm = 0"
        return
    e = cfg.elite
    assert bool(eq[:, :e].all()), "elites must be copied exactly"
    sig = torch.as_tensor(cfg.sigma, dtype=torch.float64)
    if cfg.sigma_relative:
        sig = sig * (torch.as_tensor(high, dtype=torch.float64) - torch.as_tensor(low, dtype=torch.float64))
    tol = float(sig.max()) * 2.0**-20
    rtol = 2.0**-22 if genes.dtype == torch.float32 else 2.0**-50
    diff = (ref.double() - out.double()).abs()[~eq]
    assert bool((diff <= tol + rtol * ref.double().abs()[~eq]).all()), f"max diff {float(diff.max())}"
    assert float((~eq).float().mean()) < 2e-3, f"{int((~eq).sum())} of {eq.numel()} genes differ"


CASES = [  # G, N, L, elite, tournament size, crossover, pc, pm, bounds, relative, dtype
    (1, 2, 1, 0, 1, "blx", 0.2, 0.2, False, False, torch.float32),
    (3, 7, 5, 0, 2, "blx", 0.9, 0.5, True, False, torch.float32),  # N - e = 7 odd
    (4, 8, 5, 1, 3, "blx", 1.0, 1.0, True, True, torch.float32),  # N - e = 7 odd, pm = 1
    (5, 50, 100, 1, 2, "blx", 0.2, 0.2, True, False, torch.float32),  # P0's settings
    (5, 50, 100, 3, 4, "arithmetic", 0.7, 0.37, True, False, torch.float32),  # N - e = 47
    (6, 12, 9, 2, 1, "arithmetic", 0.5, 0.0, False, False, torch.float32),
    (4, 9, 7, 3, 2, "blx", 0.6, 0.3, True, True, torch.float64),
    (5, 50, 100, 1, 2, "blx", 0.2, 0.2, True, False, torch.float64),  # 0-dim sigma: float32 sigma z
    (3, 10, 6, 0, 4, "arithmetic", 0.8, 0.9, False, False, torch.float64),
    (2, 200, 3, 1, 2, "blx", 0.5, 0.5, True, False, torch.float32),  # N > 128: merge-sort ranks
]


@needs_native
@pytest.mark.parametrize("G, N, L, elite, k, cx, pc, pm, bounded, relative, dtype", CASES)
@pytest.mark.parametrize("specials", [False, True])
def test_keyed_parity(G, N, L, elite, k, cx, pc, pm, bounded, relative, dtype, specials):
    genes, fit = problem(G, N, L, dtype, seed=G * N + L, specials=specials)
    cfg = ga.RealGAConfig(pc=pc, pm=pm, sigma=0.3, sigma_relative=relative, tournament_size=k,
                          crossover=cx, alpha=0.4, elite=elite)  # fmt: skip
    low = torch.linspace(-4.0, -1.0, L) if bounded else None
    high = 2.5 if bounded else None  # a scalar bound and an [L] bound
    members = torch.arange(G) * 7 + 3
    counters = torch.arange(G) * 5  # different counters per population
    ref, out, rt, rn = both(genes, fit, cfg, lambda: KeyedRNG(11, members, counters), low, high)
    assert_parity(ref, out, cfg, genes, low, high)
    assert torch.equal(rt.counters, rn.counters)  # the native path advanced them by 4 too
    cfg0 = ga.RealGAConfig(pc=pc, pm=0.0, tournament_size=k, crossover=cx, alpha=0.4, elite=elite)
    ref, out, _, _ = both(genes, fit, cfg0, lambda: KeyedRNG(11, members, counters), low, high)
    assert_parity(ref, out, cfg0, genes, low, high)  # bit-exact without the normals


class TorchUniform:
    """A ``uniform(shape)`` source over one torch.Generator (not batch-size independent)."""

    def __init__(self, G, seed, dtype=torch.float32):
        self.G, self.dtype = G, dtype
        self.generator = torch.Generator().manual_seed(seed)

    def uniform(self, shape=()):
        return torch.rand((self.G, *shape), generator=self.generator, dtype=self.dtype)


@needs_native
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_generator_source_parity(dtype):
    genes, fit = problem(4, 20, 13, torch.float32, seed=5, specials=True)
    cfg = ga.RealGAConfig(pc=0.6, pm=0.4, sigma=0.2, tournament_size=3, elite=2)
    ref, out, rt, rn = both(genes, fit, cfg, lambda: TorchUniform(4, 9, dtype), -3.0, 3.0)
    if dtype == torch.float32:  # drawn by the source, fused in the kernel
        assert_parity(ref, out, cfg, genes, -3.0, 3.0)
    else:  # float64 uniforms: the torch operators on the drawn numbers, exactly
        assert bool(same(ref, out).all())
    assert torch.equal(rt.generator.get_state(), rn.generator.get_state())  # same numbers drawn


@needs_native
@pytest.mark.parametrize("G, N, L", [(0, 5, 3), (1, 1, 3), (3, 2, 1)])
def test_degenerate_shapes(G, N, L):
    genes, fit = torch.randn(G, N, L), torch.zeros(G, N)
    cfg = ga.RealGAConfig(elite=0, pm=0.0)
    ref, out, _, _ = both(genes, fit, cfg, lambda: KeyedRNG(0, torch.arange(G)))
    assert torch.equal(ref, out)
    assert gn.ga_offspring_native(torch.zeros(2, 5, 0), torch.zeros(2, 5), KeyedRNG(0, torch.arange(2)),
                                  cfg) is NotImplemented  # L = 0: left to torch  # fmt: skip


@needs_native
def test_population_alone_or_among_others():
    """Batch invariance survives the kernel: population 3 evolves the same alone or among 6."""
    genes, fit = problem(6, 30, 8, torch.float32, seed=2)
    cfg = ga.RealGAConfig(pc=0.5, pm=0.3, elite=1)
    many = gn.ga_offspring_native(genes, fit, KeyedRNG(4, torch.arange(6)), cfg, low=-2.0, high=2.0)
    one = gn.ga_offspring_native(genes[3:4], fit[3:4], KeyedRNG(4, torch.tensor([3])), cfg, low=-2.0, high=2.0)
    assert torch.equal(many[3:4], one)


@needs_native
def test_threads_give_the_same_result():
    genes, fit = problem(96, 50, 100, torch.float32, seed=1)  # 480k genes: two threads
    cfg = ga.RealGAConfig()
    outs = []
    for n in (1, 2):
        torch.set_num_threads(n)
        try:
            outs.append(gn.ga_offspring_native(genes, fit, KeyedRNG(0, torch.arange(96)), cfg, low=-5.0, high=5.0))
        finally:
            torch.set_num_threads(1)
    assert torch.equal(outs[0], outs[1])


@needs_native
def test_streamed_output_and_out_buffer(monkeypatch):
    """Non-temporal output stores (big outputs) and a caller's out= buffer change nothing."""
    genes, fit = problem(5, 21, 9, torch.float64, seed=8, specials=True)
    cfg = ga.RealGAConfig(pc=0.5, pm=0.3, elite=2)
    rng = lambda: KeyedRNG(1, torch.arange(5))  # noqa: E731
    plain = gn.ga_offspring_native(genes, fit, rng(), cfg, low=-2.0, high=2.0)
    monkeypatch.setattr(gn, "_STREAM_BYTES", 0)
    buf = torch.full_like(genes, 7.0)
    out = gn.ga_offspring_native(genes, fit, rng(), cfg, low=-2.0, high=2.0, out=buf)
    assert out is buf and torch.equal(out, plain)
    for bad in (genes, torch.empty(5, 21, 8, dtype=torch.float64), torch.empty_like(genes, dtype=torch.float32),
                torch.empty(5, 9, 21, dtype=torch.float64).transpose(1, 2)):  # fmt: skip
        assert gn.ga_offspring_native(genes, fit, rng(), cfg, out=bad) is NotImplemented  # aliasing, shape,
        # dtype, layout


@needs_native
def test_in_kernel_hash_is_hash_uniform():
    lib = gn.KERNEL.library()
    for seed, member, counter in [(0, 0, 0), (7, 123, 99), (-5, 2**40, 3), (2**62, -1, 2**50)]:
        u = torch.empty(5000)
        lib.ga_hash_fill(u.data_ptr(), seed, member, counter, 17, u.numel())
        ref = hash_uniform(seed, torch.tensor([member]), torch.tensor([counter]), torch.arange(17, 5017))
        assert torch.equal(u, ref)


@needs_native
@pytest.mark.parametrize("pm", [0.2, 0.37])
def test_mutation_normals_against_torch_exhaustive(pm):
    """Every hit uniform (u = k 2^-24 < pm): z = sqrt(2) erfinv(2 u / pm - 1), as torch."""
    k = torch.arange(0, math.ceil(pm * 2**24))
    u = (k.to(torch.float32) * (1.0 / (1 << 24)))
    u = u[u < pm].contiguous()
    ref = torch.erfinv((u * (2.0 / pm) - 1.0).clamp(-1.0 + 1e-6, 1.0 - 1e-6)) * math.sqrt(2.0)
    z = torch.empty_like(u)
    f = ctypes.c_float
    assert gn.KERNEL.library().ga_mutation_z(u.data_ptr(), z.data_ptr(), u.numel(), f(2.0 / pm),
                                           f(-1.0 + 1e-6), f(1.0 - 1e-6), f(math.sqrt(2.0))) == 0  # fmt: skip
    ulps = (z.view(torch.int32) - ref.view(torch.int32)).abs()
    assert int(ulps.max()) <= 2  # the erfinv's last bit, times sqrt(2) in float
    # against the correctly rounded value (torch's float64 erfinv, rounded): the kernel's is it
    exact = (torch.erfinv((u * (2.0 / pm) - 1.0).clamp(-1.0 + 1e-6, 1.0 - 1e-6).double()).float()
             * math.sqrt(2.0))  # fmt: skip
    assert float((z != exact).float().mean()) < 1e-5
    # so it differs from torch's float erfinv only where that one is not correctly rounded
    # (which depends on the CPU torch runs on: 0.57 % of these inputs on an AVX-512 Xeon)
    torch_off = float((ref != exact).float().mean())
    assert float((ulps > 0).float().mean()) <= torch_off + 1e-3


def test_unsupported_returns_notimplemented_before_drawing():
    genes, fit = problem(3, 10, 4, torch.float32)
    rng = KeyedRNG(0, torch.arange(3))
    for cfg, g, r in [
        (ga.RealGAConfig(selection="roulette"), genes, rng),
        (ga.RealGAConfig(), genes.half(), rng),
        (ga.RealGAConfig(), genes.requires_grad_(False).clone().requires_grad_(True), rng),
        (ga.RealGAConfig(), genes, KeyedRNG(0, torch.arange(4))),  # not one row per population
        (ga.RealGAConfig(elite=10), genes, rng),  # elite >= N: the torch path says why
    ]:
        assert gn.ga_offspring_native(g, fit, r, cfg) is NotImplemented
        with pytest.raises(ValueError, match="backend='native'"):
            gn.ga_offspring_native(g, fit, r, cfg, strict=True)
    for low, high in [(NAN, None), (1.0, torch.zeros(4))]:  # NaN bound, low > high
        assert gn.ga_offspring_native(genes, fit, rng, ga.RealGAConfig(), low=low, high=high) is NotImplemented
        assert int(r.counters.abs().sum()) == 0  # nothing drawn


@needs_native
def test_non_finite_genes_refused_like_torch():
    genes, fit = problem(3, 6, 4, torch.float32)
    genes[1, 4, 2], genes[2, 0, 0] = NAN, INF
    for f in (ga.ga_offspring, gn.ga_offspring_native):
        with pytest.raises(ValueError, match=r"population 1, individual 4, gene 2 is nan \(genes must be finite\)"):
            f(genes, fit, KeyedRNG(0, torch.arange(3)), ga.RealGAConfig())
    out = gn.ga_offspring_native(genes, fit, KeyedRNG(0, torch.arange(3)), ga.RealGAConfig(), check_finite=False)
    assert out.shape == genes.shape  # unchecked: NaN is carried along, not an error


def test_disabled_by_environment_variable():
    code = (
        "import torch; from fuzzyrl import ga, ga_native as gn; from fuzzyrl.rng import KeyedRNG\n"
        "assert not gn.native_available() and 'FUZZYRL_GA_NATIVE=0' in gn.native_error()\n"
        "x = torch.zeros(2, 4, 3); f = torch.zeros(2, 4); r = KeyedRNG(0, torch.arange(2))\n"
        "assert gn.ga_offspring_native(x, f, r, ga.RealGAConfig()) is NotImplemented\n"
        "assert ga.ga_offspring(x, f, r, ga.RealGAConfig()).shape == (2, 4, 3)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "FUZZYRL_GA_NATIVE": "0"})
