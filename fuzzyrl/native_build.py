"""Native CPU kernels: a C file shipped as package data, compiled on first use, cached, loaded.

Each native backend (Fuzzy ART learning, fuzzy inference, Q(lambda), the GA's offspring) is one
C file next to its Python module and one :class:`NativeKernel` describing it. On first use the
kernel is compiled with the system C compiler (``$CC``, else ``cc``, ``gcc`` or ``clang``) with
``-O3 -ffp-contract=off -fno-strict-aliasing`` (no fused multiply-adds: results round like the
torch code's) plus the kernel's own flags, and ``-march=native`` where the compiler takes it; the
shared library goes to :func:`cache_dir` under a name keyed on the source, compiler, flags and
machine (so an edited source or another compiler builds anew), written atomically so concurrent
processes never load half a file, and loaded with ``ctypes``. An environment variable per kernel
(``FUZZYRL_ART_NATIVE=0`` etc.) disables it. Any failure (no compiler, a compile error) is kept
as the reason and the caller falls back to its torch or Warp path.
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
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["BASE_FLAGS", "NativeKernel", "cache_dir", "find_compiler"]

BASE_FLAGS = ("-O3", "-ffp-contract=off", "-fno-strict-aliasing", "-fPIC", "-shared", "-std=gnu99")


def cache_dir() -> Path:
    """``$FUZZYRL_CACHE_DIR``, else ``$XDG_CACHE_HOME/fuzzyrl``, else ``~/.cache/fuzzyrl``."""
    root = os.environ.get("FUZZYRL_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "fuzzyrl"
    )
    return Path(root)


def find_compiler() -> str:
    """The C compiler to use; ``RuntimeError`` if there is none."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise RuntimeError("no C compiler found (set CC, or install gcc/clang)")
    return cc


class NativeKernel:
    """One C kernel: how to build it, and its load state (built once per process).

    Args:
        source: the C file (package data).
        name: stem of the cached library's file name.
        env: the variable that disables it when set to ``0``.
        what: what it is, for messages ("Fuzzy ART kernel").
        fallback: what runs without it, for the warning ("torch").
        flags: compiler flags beyond :data:`BASE_FLAGS`.
        setup: ``ctypes.CDLL -> object`` run once after loading (declare argtypes, wrap);
            :meth:`library` returns its result.
    """

    def __init__(self, source: Path, *, name: str, env: str, what: str, fallback: str,
                 flags: Sequence[str] = (), setup: Callable[[ctypes.CDLL], Any] | None = None):
        self.source, self.name, self.env, self.what, self.fallback = Path(source), name, env, what, fallback
        self.flags = [*BASE_FLAGS, *flags]
        self.setup = setup
        self._lock = threading.Lock()
        self.reset()

    def reset(self) -> None:
        """Forget the outcome, so the next call tries again (tests; a changed ``$CC``)."""
        self._lib: Any = None
        self._error: str | None = None
        self._tried = False
        self._warned = False

    def build(self) -> Path:
        """Compile (or find in the cache) the shared library; its path."""
        cc = find_compiler()
        src = self.source.read_text()
        key = hashlib.sha256("\0".join([src, cc, " ".join(self.flags), platform.machine(), platform.processor(),
                                        platform.node()]).encode()).hexdigest()[:16]
        lib_path = cache_dir() / f"{self.name}_{key}.so"
        if lib_path.exists():
            return lib_path
        lib_path.parent.mkdir(parents=True, exist_ok=True)
        errors = []
        with tempfile.TemporaryDirectory(dir=lib_path.parent) as tmp:
            c_file = Path(tmp).absolute() / self.source.name  # absolute: a kernel may include itself
            c_file.write_text(src)
            out = Path(tmp) / f"{self.name}.so"
            for flags in ([*self.flags, "-march=native"], self.flags):  # -march=native where known
                res = subprocess.run([cc, *flags, str(c_file), "-o", str(out), "-lm"], capture_output=True, text=True)
                if res.returncode == 0:
                    os.replace(out, lib_path)  # atomic: a concurrent build never sees half a file
                    return lib_path
                errors.append(res.stderr.strip()[-2000:])
        raise RuntimeError(f"compiling {self.source.name} with {cc} failed:\n" + "\n".join(errors))

    def available(self, warn: bool = False) -> bool:
        """Whether the kernel built and loaded (builds it on the first call). With ``warn``, a
        failure other than being disabled is reported once."""
        with self._lock:
            if not self._tried:
                self._tried = True
                if os.environ.get(self.env, "1") == "0":
                    self._error = f"disabled by {self.env}=0"
                else:
                    try:
                        lib = ctypes.CDLL(str(self.build()))
                        self._lib = self.setup(lib) if self.setup is not None else lib
                    except Exception as err:  # no compiler, odd platform: the fallback still works
                        self._error = str(err)
            if self._lib is None and warn and not self._warned:
                self._warned = True
                if not self._error.startswith("disabled"):
                    warnings.warn(f"fuzzyrl: native {self.what} unavailable, using {self.fallback} ({self._error})",
                                  stacklevel=3)
            return self._lib is not None

    @property
    def error(self) -> str | None:
        """Why it is unavailable (None if it loaded or was not tried yet)."""
        return self._error

    def library(self) -> Any:
        """The loaded library (after ``setup``); ``RuntimeError`` naming the reason otherwise."""
        if self._lib is not None:  # the hot path: no lock once loaded
            return self._lib
        if not self.available():
            raise RuntimeError(f"the native {self.what} is unavailable: {self._error}")
        return self._lib
