"""Keyed simulator noise as Warp functions: a robot's noise does not depend on the batch.

:func:`noise_state` gives an RNG state for ``wp.randn``/``wp.randf`` keyed on (seed, robot,
step, stream), so robot 7 of a batch of 4096 sees the same noise as robot 7 of a batch of 8, on
any device.
"""

from __future__ import annotations

import warp as wp

__all__ = ["noise_state", "noise_stream"]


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
