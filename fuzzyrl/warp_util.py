"""Warp plumbing shared by the Warp inference kernel and the simulators: init, devices, views.

* :func:`init` initialises Warp once, quietly, with its kernel cache on disk. On a machine
  without an NVIDIA driver, Warp's native code prints "Warp CUDA warning: Could not find or load
  the NVIDIA CUDA driver" on every start; that one line is dropped (anything else Warp writes to
  stderr while it starts is passed on). ``FUZZYRL_WARP_VERBOSE=1`` keeps Warp's own output.
* :func:`torch_device` normalises a device (``"cuda"`` -> ``cuda:<current>``), so it compares
  equal to the device of the tensors made on it; :func:`warp_device` maps it to Warp's name.
* :func:`view` makes a zero-copy Warp array of a torch tensor (make it once per buffer, not per
  step: the torch tensor must stay alive and must not be reallocated).
Warp is imported here, so ``import fuzzyrl`` never pulls it in; only the modules that use Warp
(:mod:`fuzzyrl.fuzzy.kernel`, ``fuzzyrl.envs.*``) import this one.
"""

from __future__ import annotations

import os
import sys
import tempfile

import torch
import warp as wp

__all__ = ["init", "torch_device", "warp_device", "view"]

_initialised = False
_NO_DRIVER = "Could not find or load the NVIDIA CUDA driver"


def init() -> None:
    """Initialise Warp once per process, without its banner or the no-CUDA-driver line."""
    global _initialised
    if _initialised:
        return
    if os.environ.get("FUZZYRL_WARP_VERBOSE", "0") == "1":
        wp.init()
    else:
        wp.config.log_level = wp.LOG_WARNING  # no banner, no per-module "load took" lines
        _init_without_driver_warning()
    _initialised = True


def _init_without_driver_warning() -> None:
    """``wp.init()`` with file descriptor 2 captured; every line but the driver warning is echoed.

    The warning is an ``fprintf(stderr, ...)`` in Warp's native library, so only redirecting the
    descriptor (not ``sys.stderr``) catches it."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as captured:
        os.dup2(captured.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            captured.seek(0)
            lines = captured.read().decode(errors="replace").splitlines(keepends=True)
            kept = "".join(line for line in lines if _NO_DRIVER not in line)
            if kept:  # also when wp.init() failed: its own message is part of the error
                sys.stderr.write(kept)
                sys.stderr.flush()


def torch_device(device: torch.device | str) -> torch.device:
    """``device`` with an explicit index for CUDA (``torch.device("cuda") != tensor.device``)."""
    device = torch.device(device)
    if device.type == "cuda" and device.index is None:
        return torch.device("cuda", torch.cuda.current_device())
    return device


def warp_device(device: torch.device | str) -> str:
    """Warp's device name for a torch device (``"cpu"`` or ``"cuda:<index>"``)."""
    device = torch_device(device)
    if device.type == "cuda":
        return f"cuda:{device.index}"
    if device.type != "cpu":
        raise ValueError(f"device: {device} is not supported by the Warp simulators (cpu or cuda)")
    return "cpu"


def view(tensor: torch.Tensor, dtype=None) -> wp.array:
    """A zero-copy Warp array over ``tensor`` (contiguous; ``dtype`` e.g. ``wp.vec3``)."""
    init()
    if not tensor.is_contiguous():
        raise ValueError("view() needs a contiguous tensor")
    return wp.from_torch(tensor, dtype=dtype)
