"""The native CPU path of :func:`fuzzyrl.td.q_lambda_update`: one fused C loop per call.

At P = 1024 learners x 16 x 5 tables one torch Q(lambda) update is ~17 small kernels, and op
overhead, not arithmetic, is its cost. ``td_qlambda.c`` next to this file (package data) does
the whole update in one pass over each learner's table, in the torch path's order of
operations and without fused multiply-adds, so its results are bit-identical to the torch code
(tests/test_td.py checks float32 and float64, with masks, Watkins cuts, truncation, per-learner
hyper-parameters and SMDP lengths).

It is compiled on first use with the system C compiler and cached, with the compiler search and
cache directory of the Fuzzy ART kernel (:mod:`fuzzyrl.art.native`: ``$CC``, else ``cc``,
``gcc`` or ``clang``; ``-O3 -ffp-contract=off``; ``$FUZZYRL_CACHE_DIR``). Set
``FUZZYRL_TD_NATIVE=0`` to disable it; :func:`native_available` says whether it loaded. Without a
compiler everything still works through torch.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import torch
from torch import Tensor

from .art.native import _cache_dir

__all__ = ["native_available", "q_lambda_native_"]

_KERNEL_FILE = Path(__file__).with_name("td_qlambda.c")
_NATIVE: dict = {"lib": None, "error": None, "tried": False}
_LOCK = threading.Lock()
_FLAGS = ["-O3", "-ffp-contract=off", "-fno-strict-aliasing", "-fPIC", "-shared", "-std=gnu99"]


def _compile():
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise RuntimeError("no C compiler found (set CC, or install gcc/clang)")
    src = _KERNEL_FILE.read_text()
    key = hashlib.sha256(
        "\0".join([src, cc, " ".join(_FLAGS), platform.machine(), platform.node()]).encode()
    ).hexdigest()[:16]
    lib_path = _cache_dir() / f"td_qlambda_{key}.so"
    if not lib_path.exists():
        lib_path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=lib_path.parent) as tmp:
            c_file = Path(tmp).absolute() / "td_qlambda.c"  # absolute: the file includes itself
            c_file.write_text(src)
            out = Path(tmp) / "td_qlambda.so"
            errors = []
            for flags in (_FLAGS + ["-march=native"], _FLAGS):  # -march=native where known
                res = subprocess.run([cc, *flags, str(c_file), "-o", str(out)], capture_output=True, text=True)
                if res.returncode == 0:
                    os.replace(out, lib_path)  # atomic: a concurrent build never sees half a file
                    break
                errors.append(res.stderr.strip()[-2000:])
            else:
                raise RuntimeError(f"compiling td_qlambda.c with {cc} failed:\n" + "\n".join(errors))
    lib = ctypes.CDLL(str(lib_path))
    for name, ct in (("td_qlambda_f32", ctypes.c_float), ("td_qlambda_f64", ctypes.c_double)):
        f = getattr(lib, name)
        f.restype = None
        f.argtypes = (
            [ctypes.c_void_p] * 2 + [ctypes.c_int64] * 3 + [ctypes.c_void_p] * 8
            + [ct, ctypes.c_void_p] * 3 + [ctypes.c_int64] * 2
        )  # fmt: skip
    return lib


def native_available() -> bool:
    """Whether the fused kernel compiled and loaded (compiles it on the first call)."""
    with _LOCK:
        if not _NATIVE["tried"]:
            _NATIVE["tried"] = True
            if os.environ.get("FUZZYRL_TD_NATIVE", "1") == "0":
                _NATIVE["error"] = "disabled by FUZZYRL_TD_NATIVE=0"
            else:
                try:
                    _NATIVE["lib"] = _compile()
                except Exception as err:  # no compiler, odd platform: torch still works
                    _NATIVE["error"] = str(err)
        return _NATIVE["lib"] is not None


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
    f = _NATIVE["lib"].td_qlambda_f32 if dt == torch.float32 else _NATIVE["lib"].td_qlambda_f64
    k: list = []  # converted copies, alive until the call returns
    hyper = []
    for x in (alpha, gk, decay):
        if isinstance(x, Tensor):
            hyper += [0.0, _p(k, x.expand(P), dt)]
        else:
            hyper += [x, None]
    f(q.data_ptr(), e.data_ptr(), P, S, A, _p(k, s, _I64), _p(k, a, _I64), _p(k, r, dt), _p(k, s_next, _I64),
      _p(k, done), _p(k, truncated), _p(k, mask), _p(k, greedy_taken), *hyper, 0, 1)  # fmt: skip
