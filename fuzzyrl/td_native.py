"""The native CPU path of :func:`fuzzyrl.td.q_lambda_update`: one fused C loop per call.

At P = 1024 learners x 16 x 5 tables one torch Q(lambda) update is ~17 small kernels, and op
overhead, not arithmetic, is its cost. ``td_qlambda.c`` next to this file (package data) does
the whole update in one pass over each learner's table, in the torch path's order of
operations and without fused multiply-adds, so its results are bit-identical to the torch code
(tests/test_td.py checks float32 and float64, with masks, Watkins cuts, truncation, per-learner
hyper-parameters and SMDP lengths).

It is compiled on first use with the system C compiler and cached by
:class:`fuzzyrl.native_build.NativeKernel` (``$CC``, else ``cc``, ``gcc`` or ``clang``; ``-O3
-ffp-contract=off``; ``$FUZZYRL_CACHE_DIR``). Set
``FUZZYRL_TD_NATIVE=0`` to disable it; :func:`native_available` says whether it loaded. Without a
compiler everything still works through torch.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import torch
from torch import Tensor

from .native_build import NativeKernel

__all__ = ["native_available", "q_lambda_native_", "KERNEL"]


def _declare(lib: ctypes.CDLL) -> ctypes.CDLL:
    for name, ct in (("td_qlambda_f32", ctypes.c_float), ("td_qlambda_f64", ctypes.c_double)):
        f = getattr(lib, name)
        f.restype = None
        f.argtypes = (
            [ctypes.c_void_p] * 2 + [ctypes.c_int64] * 3 + [ctypes.c_void_p] * 8
            + [ct, ctypes.c_void_p] * 3 + [ctypes.c_int64] * 2
        )  # fmt: skip
    return lib


KERNEL = NativeKernel(Path(__file__).with_name("td_qlambda.c"), name="td_qlambda", env="FUZZYRL_TD_NATIVE",
                      what="Q(lambda) kernel", fallback="torch", setup=_declare)
"""the kernel's build and load state (:class:`fuzzyrl.native_build.NativeKernel`)"""


def native_available() -> bool:
    """Whether the fused kernel compiled and loaded (compiles it on the first call)."""
    return KERNEL.available()


def _p(keep: list, x: Tensor | None, dtype: torch.dtype | None = None) -> int | None:
    """Data pointer of ``x`` as a contiguous tensor of ``dtype`` (bool is read as uint8)."""
    if x is None:
        return None
    if dtype is not None and x.dtype != dtype:
        x = x.to(dtype)
    if not x.is_contiguous():
        x = x.contiguous()
    keep.append(x)  # alive until the call returns
    return x.data_ptr()


_I64 = torch.int64


def q_lambda_native_(q, e, s, a, r, s_next, done, alpha, gk, decay, greedy_taken, truncated, mask) -> None:
    """Update contiguous CPU ``q, e [P, S, A]`` (float32/float64) in place.

    ``s, a, s_next [P]`` integer; ``r [P]``; ``done, greedy_taken, truncated, mask [P]`` bool or
    None; ``alpha``, ``gk`` (gamma^k) and ``decay`` (gamma^k lam) Python floats or ``[P]``
    tensors, computed by the caller exactly as the torch path computes them.
    """
    P, S, A = q.shape
    dt = q.dtype
    lib = KERNEL.library()
    f = lib.td_qlambda_f32 if dt == torch.float32 else lib.td_qlambda_f64
    k: list = []  # converted copies, alive until the call returns
    hyper = []
    for x in (alpha, gk, decay):
        if isinstance(x, Tensor):
            hyper += [0.0, _p(k, x.expand(P), dt)]
        else:
            hyper += [x, None]
    f(q.data_ptr(), e.data_ptr(), P, S, A, _p(k, s, _I64), _p(k, a, _I64), _p(k, r, dt), _p(k, s_next, _I64),
      _p(k, done), _p(k, truncated), _p(k, mask), _p(k, greedy_taken), *hyper, 0, 1)  # fmt: skip
