r"""The native CPU backend of Fuzzy ART learning: find a C compiler, build, cache, load, call.

The kernel is ``fuzzy_art_kernel.c`` next to this file (package data), one type-generic body
compiled for ``float`` and ``double`` (``art_learn_f32``, ``art_learn_f64``), built, cached and
loaded by :class:`fuzzyrl.native_build.NativeKernel` (system C compiler, ``-O3
-ffp-contract=off``, ``-march=native`` where taken, ``$FUZZYRL_CACHE_DIR``). Set
``FUZZYRL_ART_NATIVE=0`` to disable it; :func:`native_available` says whether it loaded.

The networks are split over ``torch.get_num_threads()`` threads (interleaved, so big and small
ones mix). Per network, the kernel reads a block of up to ``block`` inputs ahead and scores the
block against all categories in one register-tiled SIMD pass (each prototype is read once per
block, not once per input); a multiply by the cached reciprocal :math:`1 / (\alpha + |w_j|)`
screens the categories, and the exact quotient is taken only where the screen cannot rule a
category out (a proven rounding margin). The inputs are then resolved in order, rescoring only
the categories created or changed within the block. Every step is exact, not an approximation:
the result does not depend on ``block`` or on the thread count.

Tensors: ``P`` networks, ``K`` category capacity, ``D = 2M`` complement-coded width, ``B``
inputs. :func:`_learn_native_` takes the flattened, validated arguments of
:func:`fuzzyrl.art.functional.fuzzy_art_learn_` (``weights [P, K, D]``, ``count [P]``, inputs
``[P, B, D]`` or ``[B, D]``, ``rho``, ``beta``, ``alpha [P]``) and updates the state in place.
"""

from __future__ import annotations

import ctypes
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import torch

from ..native_build import NativeKernel

__all__ = ["native_available"]

# the C source, shipped as package data (pyproject.toml: [tool.setuptools.package-data])
_KERNEL_FILE = Path(__file__).with_name("fuzzy_art_kernel.c")

_CREATED, _RESONATED = 1, 2  # flag bits of the kernel's output

_POOL: ThreadPoolExecutor | None = None


def _declare(lib: ctypes.CDLL) -> ctypes.CDLL:
    """Argument types of ``art_learn_f32`` / ``art_learn_f64``."""
    for name in ("art_learn_f32", "art_learn_f64"):
        f = getattr(lib, name)
        f.restype = ctypes.c_int
        f.argtypes = (
            [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64, ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64]
            + [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64]
            + [ctypes.c_void_p] * 4
            + [ctypes.c_int, ctypes.c_int, ctypes.c_int64]
            + [ctypes.c_void_p] * 3
            + [ctypes.c_int64] * 3
        )
    return lib


KERNEL = NativeKernel(_KERNEL_FILE, name="fuzzy_art", env="FUZZYRL_ART_NATIVE", what="Fuzzy ART kernel",
                      fallback="torch", setup=_declare)
"""the kernel's build and load state (:class:`fuzzyrl.native_build.NativeKernel`)"""


def native_available(warn: bool = False) -> bool:
    """Whether the native CPU kernel compiled and loaded (compiles it on the first call).

    Set ``FUZZYRL_ART_NATIVE=0`` to disable it. With ``warn``, a failure is reported once.
    """
    return KERNEL.available(warn)


def _pool(n: int) -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None or _POOL._max_workers < n:
        _POOL = ThreadPoolExecutor(max_workers=n, thread_name_prefix="fuzzyrl-art")
    return _POOL


def _learn_native_(w, n, x, rho, beta, alpha, act, variant, on_full, block):
    """Run the kernel on ``w [P, K, D]``, ``n [P]`` in place; ``x [P, B, D]`` or ``[B, D]``.

    Returns ``category [P, B]``, ``created [P, B]``, ``resonated [P, B]`` and ``err_t [P]``
    (the input at which a full network stopped with ``on_full="error"``, else -1).
    """
    p, k, d = w.shape
    b = x.shape[-2]
    # the kernel wants [P, 2M, K] with the K dim contiguous: FuzzyART stores exactly that
    soa = w.transpose(1, 2)
    work = soa if (soa.stride(2) == 1 and soa.stride(1) >= k) else soa.contiguous()
    ld, wsp = work.stride(1), work.stride(0)
    counts = n if n.is_contiguous() else n.contiguous()
    cat = torch.empty(p, b, dtype=torch.long)
    flags = torch.empty(p, b, dtype=torch.uint8)
    err_t = torch.full((p,), -1, dtype=torch.long)
    act_u8 = None if act is None else act.to(torch.uint8).contiguous()
    xsp = 0 if x.dim() == 2 else b * d
    lib = KERNEL.library()
    fn = lib.art_learn_f32 if w.dtype == torch.float32 else lib.art_learn_f64
    # threads: split the networks (interleaved, so big and small ones mix); small jobs run inline
    nthreads = min(torch.get_num_threads(), p)
    if (
        nthreads > 1
    ):  # below ~1M category-features of work a thread hand-off costs more than it saves
        nthreads = max(1, min(nthreads, 1 + p * b * max(1, int(counts.max())) * d // 1_000_000))

    def run(t0: int) -> int:
        return fn(
            work.data_ptr(),
            wsp,
            ld,
            counts.data_ptr(),
            k,
            d,
            x.data_ptr(),
            xsp,
            b,
            rho.data_ptr(),
            beta.data_ptr(),
            alpha.data_ptr(),
            None if act_u8 is None else act_u8.data_ptr(),
            int(variant == "textbook"),
            int(on_full == "winner"),
            int(block),
            cat.data_ptr(),
            flags.data_ptr(),
            err_t.data_ptr(),
            t0,
            p,
            nthreads,
        )

    if nthreads == 1:
        codes = [run(0)]
    else:
        codes = list(_pool(nthreads).map(run, range(nthreads)))
    if any(codes):
        raise MemoryError("fuzzyrl.art: the native kernel could not allocate its scratch memory")
    if work is not soa:
        soa.copy_(work)
    if counts is not n:
        n.copy_(counts)
    return cat, (flags & _CREATED).bool(), (flags & _RESONATED).bool(), err_t
