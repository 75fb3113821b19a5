"""The range sensors of the ``split`` step builds: a thread per robot and ray group, then the noise.

The fused step (:mod:`.kernels`) gives one thread a whole robot, which on a GPU means one thread
walks P4's 193 sensors (228 rays) past every wall in sequence, with a few dozen threads per
multiprocessor at its register count. The ``split`` builds move the readings here, in two launches
after the step kernel (which still moves the robot, lists the near walls and reads the beacon):

1. :func:`rays_kernel`, a thread per (robot, group): a *group* is up to four rays that hold the
   whole ray set of up to four sensors (:func:`ray_groups`, built once per ray table). The thread
   loads each wall of the robot's map once, moves it to the body frame, tests its four rays and
   writes the group's sensors' readings, ``min(max range, min over its rays and the walls)``. The
   threads of one robot are neighbours, so a warp reads the pose and walls of one or two robots
   and writes their readings close together (P4, 1 M robots, one H100: 4.1 ms of an 8.2 ms step).
2. the keyed range noise, a thread per robot, sequential per robot because the noise stream is
   (every sensor's draw is the next state of one RNG chain): on CUDA :func:`noise_tiled_kernel`,
   which moves a block of robots' readings through shared memory so that the loads and stores
   are coalesced, on the CPU :data:`noise_kernel`.

The arithmetic is the fused ``plain`` build's, ray-wall test for ray-wall test (the same body-frame
transform, the same test, walls in the same order; walls whose box is past every ray's reach are
skipped here as there, and a minimum does not depend on the order it is taken in), so on the CPU
the ``split`` build equals ``plain`` bit for bit. ``split_rcp`` uses the reciprocal ray test of the
other CUDA builds.
"""

from __future__ import annotations

import functools

import torch
import warp as wp

from ..noise import noise_state
from .kernels import (
    _S_SENSE,
    _S_SENSE_RESET,
    MapArrays,
    SensorParams,
    StateArrays,
    noisy_reading,
    range_noise,
)
from .kernels_geometry import aabb_gap, body_frame, four_rays, ray_hit, ray_hit_rcp
from .kernels_tables import table_normal

__all__ = ["ray_groups", "rays_kernel", "noise_kernel", "noise_tiled_kernel", "GROUP", "NOISE_COLS"]

GROUP = 4
"""Rays a thread of :func:`rays_kernel` tests against each wall it loads."""


def ray_groups(ray_sensor: torch.Tensor, num_sensors: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Pack the ray table into groups of at most :data:`GROUP` rays that hold whole sensors.

    Args:
        ray_sensor: ``[R]`` int, each ray's sensor index (-1: padding), the model's ray table.
        num_sensors: S, the number of range sensors.

    Returns:
        ``(rays, sensors)``, int32 ``[G, 4]`` each: slot q of group g tests ray ``rays[g, q]`` for
        sensor ``sensors[g, q]``; a sensor's rays take neighbouring slots of one group; unused slots
        have sensor -1 (and repeat a real ray, which is tested and ignored).

    Raises:
        ValueError: a sensor with no ray or more than :data:`GROUP` rays (use a ``rays*`` build).
    """
    rs = [int(v) for v in ray_sensor.tolist()]
    rays_of: list[list[int]] = [[] for _ in range(num_sensors)]
    for r, j in enumerate(rs):
        if j >= 0:
            rays_of[j].append(r)
    counts = [len(v) for v in rays_of]
    bad = [j for j, n in enumerate(counts) if not 1 <= n <= GROUP]
    if bad:
        raise ValueError(
            f"split step builds need 1 to {GROUP} rays per sensor; sensor {bad[0]} has {counts[bad[0]]} "
            "(use a rays4* build for this ray table)"
        )
    groups: list[list[tuple[int, int]]] = [[]]
    # sensors with more rays first, so that single-ray sensors fill the gaps they leave
    for j in sorted(range(num_sensors), key=lambda j: (-counts[j], j)):
        slot = next((g for g in groups if len(g) + counts[j] <= GROUP), None)
        if slot is None:
            groups.append([])
            slot = groups[-1]
        slot.extend((r, j) for r in rays_of[j])
    rays = torch.full((len(groups), GROUP), -1, dtype=torch.int32)
    sensors = torch.full((len(groups), GROUP), -1, dtype=torch.int32)
    for g, members in enumerate(groups):
        for q in range(GROUP):
            r, j = members[min(q, len(members) - 1)]
            rays[g, q] = r
            sensors[g, q] = j if q < len(members) else -1
    return rays, sensors


@functools.cache
def rays_kernel(rcp: bool = False, block: int | None = None, blocks: int | None = None):
    """The readings kernel: launch with ``dim=(N, G)`` (robots, :func:`ray_groups` groups).

    ``rcp``: the reciprocal ray test (:func:`~.kernels_geometry.ray_hit_rcp`); ``block`` /
    ``blocks``: CUDA block size and ``__launch_bounds__`` as for the step kernel's builds.

    Launch inputs: ``maps``, ``sensors``, ``state`` (the step kernel's structs), ``active``
    (``[N]`` bool), ``group_rays`` and ``group_sensors`` (``[G]`` vec4i, :func:`ray_groups`).
    Writes ``state.ranges[i, j]`` (m, before noise) for every sensor j of robot i's groups.
    """
    test4 = four_rays(ray_hit_rcp if rcp else ray_hit)
    options = {"max_unroll": 4, "enable_backward": False}
    kw = {}
    if block is not None:
        options["block_dim"] = block
        kw["launch_bounds"] = block if blocks is None else (block, blocks)

    @wp.kernel(module="unique", module_options=options, **kw)
    def sense_rays(
        maps: MapArrays,
        sensors: SensorParams,
        state: StateArrays,
        active: wp.array(dtype=wp.bool),
        group_rays: wp.array(dtype=wp.vec4i),
        group_sensors: wp.array(dtype=wp.vec4i),
    ):
        i, g = wp.tid()
        if not active[i]:
            return
        m = maps.map_id[i]
        nw = maps.wall_count[m]
        p = state.pose[i]
        x = p[0]
        y = p[1]
        c = wp.cos(p[2])
        s = wp.sin(p[2])
        gr = group_rays[g]
        ra = sensors.rays[gr[0]]
        rb = sensors.rays[gr[1]]
        rc = sensors.rays[gr[2]]
        rd = sensors.rays[gr[3]]
        ba = sensors.ray_range[gr[0]]
        bb = sensors.ray_range[gr[1]]
        bc = sensors.ray_range[gr[2]]
        bd = sensors.ray_range[gr[3]]
        for k in range(nw):
            sg = maps.walls[m, k]
            if aabb_gap(x, y, sg) > sensors.reach:
                continue
            ba, bb, bc, bd = wp.static(test4)(body_frame(sg, x, y, c, s), ra, rb, rc, rd, ba, bb, bc, bd)
        # a sensor's rays are neighbouring slots: fold each run, write it at its last slot
        js = group_sensors[g]
        vb = wp.where(js[1] == js[0], wp.min(ba, bb), bb)
        vc = wp.where(js[2] == js[1], wp.min(vb, bc), bc)
        vd = wp.where(js[3] == js[2], wp.min(vc, bd), bd)
        if js[0] >= 0 and js[0] != js[1]:
            state.ranges[i, js[0]] = wp.min(sensors.par[js[0]][0], ba)
        if js[1] >= 0 and js[1] != js[2]:
            state.ranges[i, js[1]] = wp.min(sensors.par[js[1]][0], vb)
        if js[2] >= 0 and js[2] != js[3]:
            state.ranges[i, js[2]] = wp.min(sensors.par[js[2]][0], vc)
        if js[3] >= 0:
            state.ranges[i, js[3]] = wp.min(sensors.par[js[3]][0], vd)

    return sense_rays


@wp.func
def split_noise_state(i: int, state: StateArrays, do_move: int) -> wp.uint32:
    """Robot i's RNG state for its range noise after the step kernel, keyed as the fused step
    keys it: on the tick of the step (the step kernel has advanced the tick when it moved the
    robot) and the sensing or reset stream."""
    tk = state.tick[i] - wp.where(do_move != 0, 1, 0)
    stream = wp.where(do_move != 0, _S_SENSE, _S_SENSE_RESET)
    return noise_state(state.seed[i], state.robot_id[i], tk, stream)


@wp.kernel(enable_backward=False)
def noise_kernel(
    sensors: SensorParams,
    state: StateArrays,
    active: wp.array(dtype=wp.bool),
    do_move: int,
    ntab: wp.array(dtype=wp.float32),
):
    """The keyed range noise of each active robot's readings (after :func:`rays_kernel`), drawn
    as the fused step draws it (:func:`split_noise_state`), one draw per sensor in sensor order."""
    i = wp.tid()
    if not active[i]:
        return
    range_noise(i, split_noise_state(i, state, do_move), sensors, state, ntab)


NOISE_COLS = 31
"""Sensors a block of :func:`noise_tiled_kernel` stages through shared memory at a time: an odd
number, so that the block's threads, each reading its own row of the shared tile, fall in
different memory banks (a row of 32 floats would put all 32 threads of a warp in one bank)."""


@functools.cache
def noise_tiled_kernel(block: int = 128):
    """:data:`noise_kernel` for CUDA with coalesced memory traffic: a block of ``block`` threads
    takes ``block`` consecutive robots (a thread per robot, its RNG chain in registers, as there)
    and moves their readings through shared memory :data:`NOISE_COLS` sensors at a time, so that
    global loads and stores are whole rows of neighbouring robots. The thread-per-robot kernel
    reads and writes ``ranges[i, j]`` for its own i: at P4's 193 sensors a warp's 32 accesses
    then fall in 32 cache lines 772 B apart (one H100, 1 M robots: 4.45 ms a step, 40 % of it;
    this kernel 2.03 ms; 1.76 ms with each tile's draws made before its stores: ncu read the
    kernel as waiting on its noise-table loads, one after each barrier).

    Launch with ``wp.launch_tiled(..., dim=ceil(N / block), block_dim=block)``, the inputs of
    :data:`noise_kernel` and then ``state.ranges`` (a tile cannot be stored through a struct).
    Same draws and arithmetic as :data:`noise_kernel`; on the CPU, where a block runs one lane
    unless ``wp.config.enable_cpu_blocks`` is set, use that kernel.
    """
    B = block
    C = NOISE_COLS

    @wp.kernel(module="unique", enable_backward=False, module_options={"block_dim": B})
    def noise_tiled(
        sensors: SensorParams,
        state: StateArrays,
        active: wp.array(dtype=wp.bool),
        do_move: int,
        ntab: wp.array(dtype=wp.float32),
        ranges: wp.array2d(dtype=wp.float32),
    ):
        blk, lane = wp.tid()
        i0 = blk * B
        i = i0 + lane
        on = False
        rng = wp.uint32(0)
        if i < ranges.shape[0]:
            on = active[i]
            rng = split_noise_state(i, state, do_move)
        S = sensors.count
        for c0 in range(0, S, C):
            t = wp.tile_load(ranges, shape=(B, C), offset=(i0, c0), storage="shared")
            # the tile's draws first, in sensor order: their table reads overlap (no barrier
            # between them); draws past the last sensor come after every used one
            nz = wp.vector(dtype=float, length=C)
            for q in range(C):
                nz[q] = table_normal(wp.randf(rng), ntab)
            for q in range(C):
                j = c0 + q
                out = float(0.0)
                if on and j < S:
                    out = noisy_reading(t[lane, q], sensors.par[j], nz[q])
                # each thread writes its own row; the scatter syncs the block, so the store below
                # (which copies other threads' rows) sees every write
                wp.tile_scatter_masked(t, lane, q, out, on and j < S)
            wp.tile_store(ranges, t, offset=(i0, c0))

    return noise_tiled
