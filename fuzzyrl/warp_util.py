"""Warp plumbing shared by the Warp inference kernel and the simulators: init, devices, views.

* :func:`init` initialises Warp once, quietly, with its kernel cache on disk.
* :func:`torch_device` normalises a device (``"cuda"`` -> ``cuda:<current>``), so it compares
  equal to the device of the tensors made on it; :func:`warp_device` maps it to Warp's name.
* :func:`view` makes a zero-copy Warp array of a torch tensor (make it once per buffer, not per
  step: the torch tensor must stay alive and must not be reallocated).
Warp is imported here, so ``import fuzzyrl`` never pulls it in; only the modules that use Warp
(:mod:`fuzzyrl.fuzzy.kernel`, ``fuzzyrl.envs.*``) import this one.
"""

from __future__ import annotations

import os

import torch
import warp as wp

__all__ = ["init", "torch_device", "warp_device", "view"]

_initialised = False


def init() -> None:
    """Initialise Warp once per process, without its banner."""
    global _initialised
    if _initialised:
        return
    if os.environ.get("FUZZYRL_WARP_VERBOSE", "0") != "1":
        wp.config.log_level = wp.LOG_WARNING  # no banner, no per-module "load took" lines
    wp.init()
    _initialised = True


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
