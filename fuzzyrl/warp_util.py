"""Warp plumbing shared by the simulators: init, device names, torch views, keyed noise.

* :func:`init` initialises Warp once, quietly, with its kernel cache on disk.
* :func:`torch_device` normalises a device (``"cuda"`` -> ``cuda:<current>``), so it compares
  equal to the device of the tensors made on it; :func:`warp_device` maps it to Warp's name.
* :func:`view` makes a zero-copy Warp array of a torch tensor (make it once per buffer, not per
  step: the torch tensor must stay alive and must not be reallocated).
* :func:`noise_state` is a Warp function giving an RNG state keyed on (seed, robot, step,
  stream), so a robot's noise does not depend on the batch size or the device.

Warp is imported here, so ``import fuzzyrl`` never pulls it in; only ``fuzzyrl.envs.*`` do.
"""

from __future__ import annotations

import os

import torch
import warp as wp

__all__ = ["init", "torch_device", "warp_device", "view", "noise_state", "noise_stream"]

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


@wp.func
def noise_stream(seed: wp.int32, robot: wp.int32, step: wp.int32, stream: wp.int32) -> wp.uint32:
    """Mix the key (seed, robot, step, stream) into one 32-bit RNG seed (PCG-style hashing)."""
    h = wp.uint32(seed) * wp.uint32(747796405) + wp.uint32(1013904223)
    h = (h ^ (h >> wp.uint32(16))) * wp.uint32(1664525)
    h = h ^ (wp.uint32(robot) * wp.uint32(1566083941))
    h = (h ^ (h >> wp.uint32(13))) * wp.uint32(668265263)
    h = h ^ (wp.uint32(step) * wp.uint32(374761393))
    h = (h ^ (h >> wp.uint32(15))) * wp.uint32(1103515245)
    h = h ^ (wp.uint32(stream) * wp.uint32(1274126177))
    h = h ^ (h >> wp.uint32(16))
    return h


@wp.func
def noise_state(seed: wp.int32, robot: wp.int32, step: wp.int32, stream: wp.int32) -> wp.uint32:
    """RNG state for ``wp.randn``/``wp.randf``, keyed on (seed, robot, step, stream)."""
    return wp.rand_init(wp.int32(noise_stream(seed, robot, step, stream)))
