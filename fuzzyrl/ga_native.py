"""The native CPU path of :func:`fuzzyrl.ga.ga_offspring`: one fused C pass per generation.

:func:`ga_offspring_native` has ``ga_offspring``'s signature and result: selection ->
crossover -> mutation -> elitism for all ``G`` populations ``[G, N, L]`` in one call of
``ga_kernel.c`` (package data next to this file), with no intermediate tensors. Supported:
tournament selection (any size), BLX-alpha and arithmetic crossover, Gaussian mutation
(absolute or ``sigma_relative``), bounds, elitism; float32 and float64 genes on the CPU.
Roulette selection, other devices and dtypes, and genes that require grad are not: the function
then returns ``NotImplemented`` (``strict=True``: raises ``ValueError`` saying why) before it
draws a single random number, so the caller can fall back to torch.

Random numbers, per source:

* a :class:`~fuzzyrl.rng.KeyedRNG` (exactly that class): generated inside the kernel, the
  same ``hash_uniform`` bits in the same order as ``ga_offspring`` draws them (selection
  ``[2 pairs, k]``, crossover decision ``[pairs]``, factors ``[pairs, L]`` or ``[pairs]``,
  mutation ``[N - e, L]``: counters ``c .. c + 3``), and the counters advance by 4 as there;
* any other ``uniform(shape)`` source (e.g. one over a ``torch.Generator``): drawn from it with
  the same shapes and order, then fed to the same fused kernel (float32 uniforms; other dtypes
  finish in torch from the drawn numbers).

Exactness against the torch path: selection, crossover decisions and factors, elites, bounds and
the mutation decisions are bit-identical. The mutation normal ``z = sqrt(2) erfinv(v)`` is
correctly rounded to float (Wichura's AS 241 in double), while torch's CPU ``erfinv``
(MKL's VML) is 1 ulp off the correctly rounded float for ~0.03% of values (0 ulp elsewhere),
so a mutated gene can differ by at most ``sigma * 2^-20`` plus one rounding of the gene
(``|z| <= 4.89``, 2 ulp); tests/test_ga_native.py checks this and that almost every gene is
bit-equal. Compiled with ``-ffp-contract=off``: every other operation rounds as torch's does.
NaN/inf genes are refused with ``ga_offspring``'s error, checked inside the kernel (torch's
``isfinite(genes).all()`` alone costs about what the whole kernel does at G = 1024).

Cost (benchmarks/ga_operators.py, sphere(100), N = 50, one thread): about 15 us per population
and generation, of which the bit-exact 64-bit keyed hash (5 500 numbers; AVX2 has no 64-bit
multiply) is ~30%, the normals ~20% and reading / writing the genes most of the rest.

Build: on first use with the system C compiler (``$CC``, else ``cc``, ``gcc`` or ``clang``;
``-O3 -ffp-contract=off -fno-trapping-math -fno-math-errno``, plus ``-march=native`` where the
compiler takes it) by :class:`fuzzyrl.native_build.NativeKernel` into ``$FUZZYRL_CACHE_DIR``,
the file name keyed on source, compiler, flags and machine. The two ``-fno-*`` flags let GCC
vectorise the erfinv's selects and square roots (no floating-point traps are enabled and errno
is not read, so results are unchanged). Set ``FUZZYRL_GA_NATIVE=0`` to disable it;
:func:`native_available` says whether it loaded, and :func:`native_error` why not. Populations
are split over ``torch.get_num_threads()`` threads once a call has enough work (the result does
not depend on the thread count).
"""

from __future__ import annotations

import ctypes
import math
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import torch
from torch import Tensor

from .native_build import NativeKernel
from .rng import KeyedRNG

__all__ = ["native_available", "native_error", "ga_offspring_native", "KERNEL"]

# the C source, shipped as package data (pyproject.toml: "fuzzyrl" = ["*.c"])
_KERNEL_FILE = Path(__file__).with_name("ga_kernel.c")
_ENV = "FUZZYRL_GA_NATIVE"
_POOL: ThreadPoolExecutor | None = None
_MIN_GENES_PER_THREAD = 200_000  # below this a thread hand-off costs more than it saves
_STREAM_BYTES = 8 << 20  # outputs above this bypass the cache (non-temporal stores)
_EPS_V = 1e-6  # as fuzzyrl.ga._EPS_V: mutation clips 2 u / pm - 1 to +-(1 - 1e-6)
_ONE_ROW = "rng.uniform must give one row per population"


class _Job(ctypes.Structure):
    """One kernel call (the C ``ga_job``): populations ``g0 .. g1 - 1``."""

    _fields_ = [
        ("genes", ctypes.c_void_p),  # [G, N, L]
        ("fitness", ctypes.c_void_p),  # [G, N] float64
        ("out", ctypes.c_void_p),  # [G, N, L]
        ("sigma", ctypes.c_void_p),  # [L]
        ("low", ctypes.c_void_p),  # [L] or None
        ("high", ctypes.c_void_p),  # [L] or None
        ("u_sel", ctypes.c_void_p),  # given uniforms (float32), or all None: keyed, in-kernel
        ("u_do", ctypes.c_void_p),
        ("u_x", ctypes.c_void_p),
        ("u_mut", ctypes.c_void_p),
        ("members", ctypes.c_void_p),  # [G] int64, keyed mode
        ("counters", ctypes.c_void_p),  # [G] int64, keyed mode
        ("seed", ctypes.c_int64),
        ("G", ctypes.c_int64),
        ("N", ctypes.c_int64),
        ("L", ctypes.c_int64),
        ("elite", ctypes.c_int64),
        ("tsize", ctypes.c_int64),
        ("arith", ctypes.c_int64),
        ("sigma_f32", ctypes.c_int64),
        ("sigma_same", ctypes.c_int64),
        ("pc", ctypes.c_float),
        ("pm", ctypes.c_float),
        ("blx_scale", ctypes.c_float),
        ("blx_shift", ctypes.c_float),
        ("mut_scale", ctypes.c_float),
        ("v_lo", ctypes.c_float),
        ("v_hi", ctypes.c_float),
        ("sqrt2", ctypes.c_float),
        ("stream", ctypes.c_int64),
        ("check_finite", ctypes.c_int64),
        ("bad", ctypes.c_void_p),  # int64 out: the first non-finite gene, or -1
        ("g0", ctypes.c_int64),
        ("g1", ctypes.c_int64),
    ]


def _declare(lib: ctypes.CDLL) -> ctypes.CDLL:
    for name in ("ga_offspring_f32", "ga_offspring_f64"):
        f = getattr(lib, name)
        f.restype = ctypes.c_int
        f.argtypes = [ctypes.POINTER(_Job)]
    lib.ga_hash_fill.restype = None
    lib.ga_hash_fill.argtypes = [ctypes.c_void_p] + [ctypes.c_int64] * 5
    lib.ga_mutation_z.restype = ctypes.c_int
    lib.ga_mutation_z.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int64] + [ctypes.c_float] * 4
    return lib


KERNEL = NativeKernel(_KERNEL_FILE, name="ga_kernel", env=_ENV, what="GA offspring kernel", fallback="torch",
                      flags=["-fno-trapping-math", "-fno-math-errno"], setup=_declare)
"""the kernel's build and load state (:class:`fuzzyrl.native_build.NativeKernel`)"""


def native_available() -> bool:
    """Whether the fused kernel compiled and loaded (compiles it on the first call)."""
    return KERNEL.available()


def native_error() -> str | None:
    """Why the native kernel is not available (None if it loaded or was not tried yet)."""
    return KERNEL.error


def _pool(n: int) -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None or _POOL._max_workers < n:
        _POOL = ThreadPoolExecutor(max_workers=n, thread_name_prefix="fuzzyrl-ga")
    return _POOL


def _bound_shape_ok(bound, L: int) -> bool:
    if bound is None:
        return True
    return tuple(torch.as_tensor(bound).shape) in ((), (1,), (L,))


def _why_not(genes, fitness, rng, config, low, high) -> str | None:
    """Why the native path cannot run these arguments (None: it can). Invalid arguments are
    refused too, so that the torch path reports them in its own words."""
    if not native_available():
        return f"native kernel unavailable ({KERNEL.error})"
    if not isinstance(genes, Tensor) or genes.dim() != 3:
        return "genes: must be a [G, N, L] tensor"
    if genes.device.type != "cpu" or genes.dtype not in (torch.float32, torch.float64):
        return f"genes: CPU float32/float64 only, got {genes.dtype} on {genes.device}"
    if genes.requires_grad:
        return "genes: requires grad (the kernel has no backward)"
    G, N, L = genes.shape
    if L == 0:
        return "genes: L = 0 (nothing for the kernel to do)"
    if not isinstance(fitness, Tensor) or tuple(fitness.shape) != (G, N) or fitness.device.type != "cpu":
        return f"fitness: must be a CPU tensor of shape [G, N] = [{G}, {N}]"
    if not fitness.is_floating_point():
        return f"fitness: floating point only, got {fitness.dtype}"
    if config.selection != "tournament":
        return f"selection: {config.selection!r} (native: 'tournament' only)"
    if config.crossover not in ("blx", "arithmetic"):
        return f"crossover: {config.crossover!r} (native: 'blx' or 'arithmetic')"
    if int(config.tournament_size) < 1:
        return f"tournament_size: must be >= 1, got {config.tournament_size}"
    if not 0 <= int(config.elite) < N:
        return f"elite: must be in [0, N) = [0, {N}), got {int(config.elite)}"
    for bound in (low, high):
        if bound is not None and (not _bound_shape_ok(bound, L) or torch.as_tensor(bound).device.type != "cpu"):
            return "low/high: must be CPU scalars or [L]"
        if bound is not None and bool(torch.isnan(torch.as_tensor(bound)).any()):
            return "low/high: NaN bound"
    if low is not None and high is not None and bool((torch.as_tensor(low) > torch.as_tensor(high)).any()):
        return "low, high: low > high"
    if config.sigma_relative and (low is None or high is None):
        return "sigma_relative: needs both low and high"
    if type(rng) is KeyedRNG:
        m, c = rng.members, rng.counters
        if m.device.type != "cpu" or tuple(m.shape) != (G,) or tuple(c.shape) != (G,):
            return _ONE_ROW + f" (KeyedRNG over {tuple(m.shape)} members, G = {G})"
        if not -(2**63) <= rng.seed < 2**63:
            return f"rng.seed: must fit int64, got {rng.seed}"
    return None


def _sigma_bounds(genes: Tensor, config, low, high) -> tuple[Tensor, bool, Tensor | None, Tensor | None]:
    """``sigma [L]`` as :func:`fuzzyrl.ga.mutate_gaussian` forms it (and whether torch then
    takes ``sigma * z`` in float32: a 0-dim sigma beside float32 ``z``), ``low, high [L]``."""
    dt, L = genes.dtype, genes.shape[-1]
    sig = torch.as_tensor(config.sigma, dtype=dt)
    if bool((sig <= 0).any()):
        raise ValueError(f"sigma: must be > 0, got {config.sigma}")
    if config.sigma_relative:
        width = torch.as_tensor(high, dtype=dt) - torch.as_tensor(low, dtype=dt)
        if not bool(torch.isfinite(width).all()):
            raise ValueError("relative: sigma relative to the gene range needs finite low, high")
        sig = sig * width
    f32 = sig.dim() == 0 and dt == torch.float64
    expand = lambda b: None if b is None else torch.as_tensor(b, dtype=dt).reshape(-1).expand(L).contiguous()  # noqa: E731
    return expand(sig), f32, expand(low), expand(high)


def _overlaps(out: Tensor, genes: Tensor) -> bool:
    """Whether contiguous ``out`` overlaps the storage of ``genes`` (conservative for views)."""
    o0 = out.data_ptr()
    o1 = o0 + out.numel() * out.element_size()
    g0 = genes.untyped_storage().data_ptr()
    g1 = g0 + genes.untyped_storage().nbytes()
    return o0 < g1 and g0 < o1


def _draw(rng, G: int, shape: tuple[int, ...]) -> Tensor:
    u = rng.uniform(shape)
    if tuple(u.shape) != (G, *shape):
        raise ValueError(f"rng: shape {tuple(u.shape)} must be {(G, *shape)} ({_ONE_ROW})")
    return u


def _torch_from(genes, fitness, config, low, high, u_sel, u_do, u_x, u_mut) -> Tensor:
    """ga_offspring's torch operators on uniforms already drawn (a source of non-float32)."""
    from . import ga

    G, N, L = genes.shape
    K = N - int(config.elite)
    P = (K + 1) // 2
    idx = ga.select_tournament(fitness, u_sel)
    parents = genes.gather(1, idx.unsqueeze(-1).expand(G, 2 * P, L))
    a, b = parents[:, :P], parents[:, P:]
    do = u_do < config.pc
    if config.crossover == "blx":
        c1, c2 = ga.crossover_blx(a, b, do, u_x, config.alpha)
    else:
        c1, c2 = ga.crossover_arithmetic(a, b, do, u_x)
    children = torch.cat([c1, c2], dim=1)[:, :K]
    children = ga.mutate_gaussian(
        children, u_mut, config.pm, config.sigma, low=low, high=high, relative=config.sigma_relative
    )
    return ga.elitism(genes, fitness, children, int(config.elite))


def ga_offspring_native(
    genes: Tensor,
    fitness: Tensor,
    rng,
    config,
    *,
    low: Tensor | None = None,
    high: Tensor | None = None,
    strict: bool = False,
    check_finite: bool = True,
    out: Tensor | None = None,
) -> Tensor:
    """:func:`fuzzyrl.ga.ga_offspring` in one fused native pass (see the module docstring).

    Args:
        genes: ``[G, N, L]`` float32/float64 CPU; fitness: ``[G, N]`` (higher is better, -inf
            or NaN invalid). rng: ``uniform(shape) -> [G, *shape]``; a
            :class:`~fuzzyrl.rng.KeyedRNG` is generated in-kernel (counters + 4).
        config: :class:`fuzzyrl.ga.RealGAConfig`. low, high: ``[L]`` or scalar gene bounds.
        strict: raise ``ValueError`` instead of returning ``NotImplemented`` when the native
            path cannot run these arguments.
        check_finite: refuse NaN/inf genes with ga_offspring's ``ValueError``, checked inside
            the kernel (no extra pass over the genes, no host sync).
        out: optional contiguous ``[G, N, L]`` buffer of the genes' dtype to write the result
            into (not overlapping ``genes``). A loop that alternates two buffers saves the
            page faults of a fresh 20 MB tensor per generation (G = 1024, N = 50, L = 100:
            most of the call's time on a busy VM); the caller must then not keep old genes.

    Returns:
        ``[G, N, L]``: the ``e`` elites, then the children; or ``NotImplemented`` (nothing was
        drawn from ``rng``).
    """
    reason = _why_not(genes, fitness, rng, config, low, high)
    if reason is None and out is not None:
        if not isinstance(out, Tensor) or out.shape != genes.shape or out.dtype != genes.dtype \
                or out.device.type != "cpu" or not out.is_contiguous():
            reason = f"out: must be a contiguous CPU {genes.dtype} tensor of shape {tuple(genes.shape)}"
        elif _overlaps(out, genes):
            reason = "out: must not overlap genes"
    if reason is not None:
        if strict:
            raise ValueError(f"backend='native': {reason}")
        return NotImplemented
    G, N, L = genes.shape
    e, k = int(config.elite), int(config.tournament_size)
    K = N - e
    P = (K + 1) // 2
    arith = config.crossover == "arithmetic"
    sig, sig_f32, lo, hi = _sigma_bounds(genes, config, low, high)
    keyed = type(rng) is KeyedRNG
    u = [None] * 4
    if not keyed:
        u = [_draw(rng, G, (2 * P, k)), _draw(rng, G, (P,)), _draw(rng, G, (P,) if arith else (P, L)),
             _draw(rng, G, (K, L))]  # fmt: skip
        if any(x.dtype != torch.float32 or x.device.type != "cpu" for x in u):
            return _torch_from(genes, fitness, config, low, high, *u)
        u = [x.contiguous() for x in u]
    x = genes.contiguous()
    fit = fitness.to(torch.float64).contiguous()
    out = torch.empty_like(x) if out is None else out
    members = rng.members.contiguous() if keyed else None
    counters = rng.counters.contiguous() if keyed else None
    ptr = lambda t: None if t is None else t.data_ptr()  # noqa: E731
    pm = float(config.pm)
    base = dict(
        genes=x.data_ptr(), fitness=fit.data_ptr(), out=out.data_ptr(), sigma=sig.data_ptr(),
        low=ptr(lo), high=ptr(hi), u_sel=ptr(u[0]), u_do=ptr(u[1]), u_x=ptr(u[2]), u_mut=ptr(u[3]),
        members=ptr(members), counters=ptr(counters), seed=rng.seed if keyed else 0,
        G=G, N=N, L=L, elite=e, tsize=k, arith=int(arith), sigma_f32=int(sig_f32),
        sigma_same=int(L == 0 or bool((sig == sig[0]).all())),
        pc=float(config.pc), pm=pm, blx_scale=1.0 + 2.0 * float(config.alpha), blx_shift=float(config.alpha),
        mut_scale=2.0 / pm if pm > 0 else 0.0, v_lo=-1.0 + _EPS_V, v_hi=1.0 - _EPS_V, sqrt2=math.sqrt(2.0),
    )  # fmt: skip
    lib = KERNEL.library()
    fn = lib.ga_offspring_f32 if x.dtype == torch.float32 else lib.ga_offspring_f64
    nthreads = max(1, min(torch.get_num_threads(), G, G * N * L // _MIN_GENES_PER_THREAD))
    bounds = [(G * t // nthreads, G * (t + 1) // nthreads) for t in range(nthreads)]
    bad = torch.full((nthreads,), -1, dtype=torch.int64)
    stream = int(x.numel() * x.element_size() > _STREAM_BYTES)
    jobs = [_Job(**base, stream=stream, check_finite=int(check_finite), bad=bad.data_ptr() + 8 * t, g0=g0, g1=g1)
            for t, (g0, g1) in enumerate(bounds)]  # fmt: skip
    if nthreads == 1:
        codes = [fn(ctypes.byref(jobs[0]))]
    else:
        codes = list(_pool(nthreads).map(lambda j: fn(ctypes.byref(j)), jobs))
    if any(codes):
        raise MemoryError("fuzzyrl.ga: the native kernel could not allocate its scratch memory")
    hit = bad[bad >= 0]
    if hit.numel():  # the first non-finite gene in [G, N, L] order, as ga_offspring reports it
        i = int(hit[0])
        g, n, gene = i // (N * L), i // L % N, i % L
        raise ValueError(f"genes: population {g}, individual {n}, gene {gene} is {float(x[g, n, gene])} "
                         "(genes must be finite)")
    if keyed:
        rng.counters += 4  # the four draws of ga_offspring
    return out
