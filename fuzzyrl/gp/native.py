"""The native CPU path of :func:`fuzzyrl.gp.functional.sogp_insert`: one fused C pass per insert.

At capacity ``S = 900`` one torch insert is ~60 small ops (~290 aten calls) and three passes
over ``C^-1`` (``Q k``, then two rank-1 ``addcmul_`` on AMD, or one rank-2 ``baddbmm``).
``sogp_kernel.c`` next to this file (package data) does kernel vector, ``q = Q k`` (reading
only the upper triangle: ``Q`` is symmetric), prediction, eq-11 scores, the keep/drop
decision, and the folded remove-and-insert rank-2 update (one read and one write of the stored
block) per model, with no intermediate tensors; see the C file for the equations.

Exactness against the torch path: the same equations, decisions and slots; the values differ
by rounding only (dot products summed in a different order, libm ``exp`` against torch's, and
the rank-2 update as ``Q + c1 (a_i a_j) + g (u_i u_j)``, which keeps ``Q`` exactly symmetric,
against torch's ``(Q + (c1 a_i) a_j) + (g u_i) u_j``). tests/gp/test_gp_native.py checks
float64 to 1e-12 and float32 to 2e-5 (relative to the largest ``|C^-1|`` entry) over inserts
below and at capacity, and that the keep/drop decisions are identical.

It is compiled on first use with the system C compiler and cached by
:class:`fuzzyrl.native_build.NativeKernel` (``$CC``, else ``cc``, ``gcc`` or ``clang``; ``-O3
-ffp-contract=off``, ``-march=native`` where taken; ``$FUZZYRL_CACHE_DIR``). Set
``FUZZYRL_GP_NATIVE=0`` to disable it; :func:`native_available` says whether it loaded and
:func:`native_error` why not. Without a compiler everything still works through torch. Models
are split over ``torch.get_num_threads()`` threads once a call has enough work (the result does
not depend on the thread count).
"""

from __future__ import annotations

import ctypes
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import torch
from torch import Tensor

from ..native_build import NativeKernel

__all__ = ["native_available", "native_error", "unsupported", "sogp_insert_native_", "predict_unsupported",
           "sogp_predict_native", "hugepage_zeros", "KERNEL"]

# the C source, shipped as package data (pyproject.toml: [tool.setuptools.package-data])
_KERNEL_FILE = Path(__file__).with_name("sogp_kernel.c")
_ENV = "FUZZYRL_GP_NATIVE"
_POOL: ThreadPoolExecutor | None = None
_MIN_ENTRIES_PER_THREAD = 4_000_000  # C^-1 entries below which a thread hand-off costs more than it saves
PREDICT_MAX_QUERIES = 32
"""most queries per model the native prediction takes (above, torch's matrix product is faster)"""


def _declare(lib: ctypes.CDLL) -> ctypes.CDLL:
    for name in ("sogp_insert_f32", "sogp_insert_f64"):
        f = getattr(lib, name)
        f.restype = ctypes.c_int
        f.argtypes = (
            [ctypes.c_void_p] * 5 + [ctypes.c_int64] * 4
            + [ctypes.c_void_p] * 3 + [ctypes.c_int64] + [ctypes.c_void_p] * 2 + [ctypes.c_double]
            + [ctypes.c_void_p] * 4 + [ctypes.c_int64] * 2
        )  # fmt: skip
    for name in ("sogp_predict_f32", "sogp_predict_f64"):
        f = getattr(lib, name)
        f.restype = ctypes.c_int
        f.argtypes = (
            [ctypes.c_void_p] * 4 + [ctypes.c_int64] * 4 + [ctypes.c_void_p, ctypes.c_int64]
            + [ctypes.c_void_p, ctypes.c_int64, ctypes.c_void_p, ctypes.c_int]
            + [ctypes.c_void_p] * 2 + [ctypes.c_int64] * 2
        )  # fmt: skip
    return lib


KERNEL = NativeKernel(_KERNEL_FILE, name="sogp_kernel", env=_ENV, what="SOGP insert kernel",
                      fallback="torch", setup=_declare)
"""the kernel's build and load state (:class:`fuzzyrl.native_build.NativeKernel`)"""


def native_available(warn: bool = False) -> bool:
    """Whether the fused kernel compiled and loaded (compiles it on the first call).

    Set ``FUZZYRL_GP_NATIVE=0`` to disable it. With ``warn``, a failure (other than being
    disabled) is reported once.
    """
    return KERNEL.available(warn)


def native_error() -> str | None:
    """Why the native kernel is not available (None if it loaded or was not tried yet)."""
    return KERNEL.error


def _pool(n: int) -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None or _POOL._max_workers < n:
        _POOL = ThreadPoolExecutor(max_workers=n, thread_name_prefix="fuzzyrl-gp")
    return _POOL


def unsupported(state, x: Tensor, y: Tensor, lengthscale: Tensor, noise: Tensor,
                mask: Tensor | None) -> str | None:
    """Why the native kernel cannot run this insert (None: it can). Checked before anything
    is touched, so the caller can fall back to torch."""
    basis, targets, alpha, c_inv, count = state
    dt = c_inv.dtype
    if dt not in (torch.float32, torch.float64):
        return f"dtype {dt} (float32 or float64 only)"
    tensors = (basis, targets, alpha, c_inv, x, y, lengthscale, noise)
    if any(t.device.type != "cpu" for t in (*tensors, count)) or (mask is not None and mask.device.type != "cpu"):
        return "a tensor is not on the CPU"
    if any(t.dtype != dt for t in tensors):
        return f"mixed dtypes (all of state, x, y, lengthscale, noise must be {dt})"
    if count.dtype != torch.int64:
        return f"count dtype {count.dtype} (int64 only)"
    if torch.is_grad_enabled() and any(t.requires_grad for t in tensors):
        return "a tensor requires grad (the native update is not differentiable)"
    p, s, d = basis.shape
    if lengthscale.dim() != 2 or lengthscale.shape[-1] not in (1, d) or lengthscale.shape[0] not in (1, p):
        return f"lengthscale shape {list(lengthscale.shape)} (not [P, 1] or [P, D])"
    if x.shape != (p, d) or y.shape != (p, targets.shape[-1]) or c_inv.shape != (p, s, s):
        return "shapes do not match the state"
    return None


def sogp_insert_native_(state, x: Tensor, y: Tensor, lengthscale: Tensor, noise: Tensor,
                        mask: Tensor | None, novelty_threshold: float):
    """Insert ``x [P, D]``, ``y [P, O]`` into ``state`` in place (its tensors contiguous, CPU,
    one dtype; see :func:`unsupported`). Returns ``(inserted, removed, slot, variance)``, ``[P]``
    each, as :class:`~fuzzyrl.gp.functional.SOGPInsertInfo`'s fields."""
    basis, targets, alpha, c_inv, count = state
    p, s, d = basis.shape
    o = targets.shape[-1]
    dt = c_inv.dtype
    if not all(t.is_contiguous() for t in state):
        raise ValueError("the native SOGP insert updates the state in place: its tensors must be contiguous")
    x, y = x.contiguous(), y.contiguous()
    ls = lengthscale.expand(p, lengthscale.shape[-1]).contiguous()
    s2 = noise.expand(p).contiguous()
    m = None if mask is None else mask.reshape(p).to(torch.uint8).contiguous()
    inserted = torch.empty(p, dtype=torch.bool)
    removed = torch.empty(p, dtype=torch.int64)
    slot = torch.empty(p, dtype=torch.int64)
    variance = torch.empty(p, dtype=dt)
    lib = KERNEL.library()
    fn = lib.sogp_insert_f32 if dt == torch.float32 else lib.sogp_insert_f64
    args = (basis.data_ptr(), targets.data_ptr(), alpha.data_ptr(), c_inv.data_ptr(), count.data_ptr(), p, s, d, o,
            x.data_ptr(), y.data_ptr(), ls.data_ptr(), ls.shape[-1], s2.data_ptr(),
            None if m is None else m.data_ptr(), float(novelty_threshold),
            inserted.data_ptr(), removed.data_ptr(), slot.data_ptr(), variance.data_ptr())  # fmt: skip
    nthreads = _threads(p, s)
    if nthreads == 1:
        codes = [fn(*args, 0, 1)]
    else:  # ctypes releases the GIL; models interleaved over the threads
        codes = list(_pool(nthreads).map(lambda t: fn(*args, t, nthreads), range(nthreads)))
    if any(codes):
        raise MemoryError("fuzzyrl.gp: the native SOGP kernel could not allocate its scratch memory")
    return inserted, removed, slot, variance


def _threads(p: int, s: int) -> int:
    return max(1, min(torch.get_num_threads(), p, p * s * s // _MIN_ENTRIES_PER_THREAD))


def predict_unsupported(state, x: Tensor, lengthscale: Tensor, noise: Tensor) -> str | None:
    """Why the native prediction cannot run (None: it can): as :func:`unsupported`, and at most
    :data:`PREDICT_MAX_QUERIES` queries per model."""
    basis, _, alpha, c_inv, count = state
    dt = c_inv.dtype
    if dt not in (torch.float32, torch.float64):
        return f"dtype {dt} (float32 or float64 only)"
    tensors = (basis, alpha, c_inv, x, lengthscale, noise)
    if any(t.device.type != "cpu" for t in (*tensors, count)):
        return "a tensor is not on the CPU"
    if any(t.dtype != dt for t in tensors) or count.dtype != torch.int64:
        return "mixed dtypes"
    if torch.is_grad_enabled() and any(t.requires_grad for t in tensors):
        return "a tensor requires grad (the native prediction is not differentiable)"
    p, s, d = basis.shape
    if x.dim() != 3 or x.shape[0] != p or x.shape[-1] != d or x.shape[1] > PREDICT_MAX_QUERIES:
        return f"x shape {list(x.shape)} (not [P, N <= {PREDICT_MAX_QUERIES}, D])"
    if lengthscale.dim() != 2 or lengthscale.shape[-1] not in (1, d) or lengthscale.shape[0] not in (1, p):
        return f"lengthscale shape {list(lengthscale.shape)} (not [P, 1] or [P, D])"
    return None


def sogp_predict_native(state, x: Tensor, lengthscale: Tensor, noise: Tensor,
                        include_noise: bool = True) -> tuple[Tensor, Tensor]:
    """``(mean [P, N, O], var [P, N])`` at ``x [P, N, D]`` (see :func:`predict_unsupported`),
    reading the upper triangle of each ``C^-1`` once."""
    basis, _, alpha, c_inv, count = state
    p, s, d = basis.shape
    o, n = alpha.shape[-1], x.shape[1]
    dt = c_inv.dtype
    basis, alpha, c_inv, count = (t.contiguous() for t in (basis, alpha, c_inv, count))
    x = x.contiguous()
    ls = lengthscale.expand(p, lengthscale.shape[-1]).contiguous()
    s2 = noise.expand(p).contiguous()
    mean = torch.empty(p, n, o, dtype=dt)
    var = torch.empty(p, n, dtype=dt)
    lib = KERNEL.library()
    fn = lib.sogp_predict_f32 if dt == torch.float32 else lib.sogp_predict_f64
    args = (basis.data_ptr(), alpha.data_ptr(), c_inv.data_ptr(), count.data_ptr(), p, s, d, o, x.data_ptr(), n,
            ls.data_ptr(), ls.shape[-1], s2.data_ptr(), int(include_noise), mean.data_ptr(), var.data_ptr())
    nthreads = _threads(p, s)
    if nthreads == 1:
        codes = [fn(*args, 0, 1)]
    else:
        codes = list(_pool(nthreads).map(lambda t: fn(*args, t, nthreads), range(nthreads)))
    if any(codes):
        raise MemoryError("fuzzyrl.gp: the native SOGP kernel could not allocate its scratch memory")
    return mean, var


_HUGE = 2 << 20  # a transparent huge page (x86-64, most aarch64 kernels)
_MADV_HUGEPAGE = 14
_libc = None


def hugepage_zeros(*shape: int, dtype: torch.dtype) -> Tensor:
    """A zero CPU tensor whose 2 MiB-aligned interior is advised into transparent huge pages
    (Linux ``madvise(MADV_HUGEPAGE)`` before the first touch; elsewhere, or where the kernel
    refuses, plain ``torch.zeros``). The inserts and predictions of many models stream every
    ``C^-1`` once per call, and with 4 KiB pages a good part of that time is TLB misses
    (measured on a 2-core KVM guest: an in-place pass over 64 x 900 x 900 float32 15 ms with 4
    KiB pages, 11-13 ms with huge pages). Advice only: the values and the layout are the same."""
    global _libc
    t = torch.empty(*shape, dtype=dtype)
    nbytes = t.numel() * t.element_size()
    if sys.platform.startswith("linux") and nbytes >= 4 * _HUGE:
        try:
            if _libc is None:
                _libc = ctypes.CDLL(None, use_errno=True)
                _libc.madvise.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
            lo = (t.data_ptr() + _HUGE - 1) & ~(_HUGE - 1)
            hi = (t.data_ptr() + nbytes) & ~(_HUGE - 1)
            if hi > lo:
                _libc.madvise(lo, hi - lo, _MADV_HUGEPAGE)  # a refusal (-1) changes nothing
        except (OSError, AttributeError):
            pass
    return t.zero_()
