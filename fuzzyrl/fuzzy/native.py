"""The native CPU backend of :class:`~fuzzyrl.fuzzy.kernel.ControllerKernel`: build, cache, load, call.

Inference only (no gradients): the differentiable path is the torch module. The kernel is
``inference_kernel.c`` next to this file (package data), one type-generic body compiled for
``float`` and ``double`` (``fz_infer_f32``, ``fz_infer_f64``). It reads the same packed controller
as the Warp kernel and processes a batch in blocks of samples with the set, rule and output loops
outside the per-sample loop, so the compiler vectorises every stage (SIMD over samples).

It is compiled on first use with the system C compiler, cached and loaded by
:class:`fuzzyrl.native_build.NativeKernel` (``$CC``, else ``cc``, ``gcc`` or ``clang``; ``-O3
-ffp-contract=off``, plus ``-march=native`` where the compiler takes it; ``$FUZZYRL_CACHE_DIR``,
the file name keyed on source, compiler, flags and machine). It adds ``-fno-trapping-math`` (no floating-point traps are enabled, so
results are unchanged): without it GCC will not turn the centroid loop's compares into vector
min/max, and that loop runs 5-7x slower. Set ``FUZZYRL_FUZZY_NATIVE=0`` to disable it; :func:`native_available`
says whether it loaded (and :func:`native_error` why not). Without a compiler the Warp kernel
and the torch module still work.

A call is described by one :class:`Job` (pointers, sizes, the sample range), so a control loop
can build it once and call the kernel with two arguments (:meth:`NativeLibrary.infer`).
"""

from __future__ import annotations

import ctypes
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import torch

from fuzzyrl.native_build import NativeKernel

__all__ = ["Job", "native_available", "native_error", "library", "block_size", "run_jobs"]

# the C source, shipped as package data (pyproject.toml: [tool.setuptools.package-data])
_KERNEL_FILE = Path(__file__).with_name("inference_kernel.c")
_ENV = "FUZZYRL_FUZZY_NATIVE"
_POOL: ThreadPoolExecutor | None = None
_SCRATCH_BYTES = 32 * 1024  # a block's scratch fits a core's L1 data cache
_MIN_PER_THREAD = 32_768  # samples below which a thread hand-off costs more than it saves


class Job(ctypes.Structure):
    """One kernel call (the C ``fz_job``): the packed controller, the output buffers and the
    samples ``start .. end - 1`` of a ``[P * n_per, I]`` input, in blocks of ``block`` samples."""

    _fields_ = [
        ("ip", ctypes.c_void_p),  # int32 packed header, antecedents, tables
        ("fp", ctypes.c_void_p),  # packed floats, of the call's dtype
        ("out", ctypes.c_void_p),  # [P * n_per, O]
        ("fired", ctypes.c_void_p),  # [P * n_per] int32, or None
        ("scratch", ctypes.c_void_p),  # fz_scratch_len(ip, block) scalars, or None (allocated per call)
        ("n_per", ctypes.c_int64),
        ("start", ctypes.c_int64),
        ("end", ctypes.c_int64),
        ("block", ctypes.c_int64),
    ]


class NativeLibrary:
    """The loaded shared library: ``infer[dtype](x_ptr, job_ptr) -> 0`` (1: out of memory)."""

    def __init__(self, lib: ctypes.CDLL):
        self.lib = lib
        self.infer = {}
        for dtype, name in ((torch.float32, "fz_infer_f32"), (torch.float64, "fz_infer_f64")):
            f = getattr(lib, name)
            f.restype = ctypes.c_int
            f.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
            self.infer[dtype] = f
        self.scratch_len = lib.fz_scratch_len
        self.scratch_len.restype = ctypes.c_int64
        self.scratch_len.argtypes = [ctypes.c_void_p, ctypes.c_int64]


KERNEL = NativeKernel(_KERNEL_FILE, name="fuzzy_inference", env=_ENV, what="fuzzy inference kernel",
                      fallback="the Warp kernel", flags=["-fno-trapping-math"], setup=NativeLibrary)
"""the kernel's build and load state (:class:`fuzzyrl.native_build.NativeKernel`)"""


def native_available(warn: bool = False) -> bool:
    """Whether the native kernel compiled and loaded (compiles it on the first call).

    Set ``FUZZYRL_FUZZY_NATIVE=0`` to disable it. With ``warn``, a failure (other than being
    disabled) is reported once.
    """
    return KERNEL.available(warn)


def native_error() -> str | None:
    """Why the native kernel is not available (None if it loaded or was not tried yet)."""
    return KERNEL.error


def library() -> NativeLibrary:
    """The loaded library; raises ``RuntimeError`` naming the reason when it is unavailable."""
    return KERNEL.library()


def block_size(lib: NativeLibrary, ip: torch.Tensor, dtype: torch.dtype) -> int:
    """Samples per block: as many as keep a block's scratch within ``_SCRATCH_BYTES`` (8 to 256,
    a multiple of 8: whole AVX vectors)."""
    per_sample = int(lib.scratch_len(ip.data_ptr(), 1)) * torch.empty((), dtype=dtype).element_size()
    return max(8, min(256, _SCRATCH_BYTES // per_sample) // 8 * 8)


def _pool(n: int) -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None or _POOL._max_workers < n:
        _POOL = ThreadPoolExecutor(max_workers=n, thread_name_prefix="fuzzyrl-fuzzy")
    return _POOL


def run_jobs(lib: NativeLibrary, x: torch.Tensor, job: Job, total: int) -> None:
    """Run ``job`` over samples ``0 .. total - 1`` of the contiguous CPU input ``x``, split over
    ``torch.get_num_threads()`` threads for large batches (ctypes releases the GIL)."""
    fn = lib.infer[x.dtype]
    xp = x.data_ptr()
    n_threads = max(1, min(torch.get_num_threads(), total // _MIN_PER_THREAD))
    if n_threads == 1:
        job.start, job.end, job.scratch = 0, total, None
        codes = [fn(xp, ctypes.byref(job))]
    else:
        bounds = [total * t // n_threads for t in range(n_threads + 1)]
        jobs = []
        for t in range(n_threads):
            j = Job.from_buffer_copy(job)
            j.start, j.end, j.scratch = bounds[t], bounds[t + 1], None
            jobs.append(j)
        codes = list(_pool(n_threads).map(lambda j: fn(xp, ctypes.byref(j)), jobs))
    if any(codes):
        raise MemoryError("fuzzyrl.fuzzy: the native kernel could not allocate its scratch memory")
