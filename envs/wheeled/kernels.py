"""Warp kernels of the wheeled-robot simulator: one fused step (motion, collision, sensing), reset.

The step stays one kernel on purpose (DESIGN section 3): the sensing pass at the new pose lists
the walls near the robot, and the next step's collision test reads that list; the pose, the
noise keys and the map row are loaded once per thread, and one launch replaces three. Its
helpers live next door: geometry (times of impact, ray hits, box tests) in
:mod:`.kernels_geometry`, the ray clusters and the normal-noise table in :mod:`.kernels_tables`.

Parameters are typed ``wp.struct`` values built once per buffer (by :class:`~.model.Model` and
:class:`~.model.State`), not positional lists: :class:`MapArrays` (walls, goals, exits, starts
of M maps, and each robot's map), :class:`RobotParams` (footprint, wheels, speed limit, motion
noise), :class:`SensorParams` (the ray table, sensors, beacon) and :class:`StateArrays` (every
``[N, ...]`` field of the State).

One thread per robot. A step is:

1. **Motion.** Wheel speeds (clipped to the limit, NaN -> 0, optional keyed Gaussian noise)
   give ``v = (vl + vr) / 2`` and ``w = (vr - vl) / track``. The exact arc over ``dt`` is a turn
   by ``a = w dt`` and a chord of length ``v dt sinc(a / 2)`` along heading ``theta + a / 2``
   (the "rotate, translate, rotate" form of the odometry motion model).
2. **Collision, no tunnelling.** *Disc*: the centre sweeps the chord and stops at the first time
   of impact with any wall's capsule of radius ``r + skin`` (analytic: two offset lines and two
   end circles per wall), so no speed can jump a wall; on contact the whole step is cut to that
   fraction (translation and turn) and the bumper is set. Only the walls that the last sensing
   pass listed as near this very pose are tested when the move is short enough; otherwise all.
   *Rectangle*: rotate by ``a / 2``, translate, rotate by ``a / 2``; each phase has an exact
   time of impact (corners against walls and wall ends against edges, on lines for the
   translation and on circles for the rotations) and the step stops at the first contact. A
   robot already within ``skin`` of a wall may move away from it but not closer.
3. **Sensing** at the new pose: every ray against every wall of the robot's map, walls in the
   outer loop and rays in the inner loop (a loop over local arrays that the compiler
   vectorises), in the body frame. The rays are split into up to four clusters of similar
   direction (P1: front, left, right), each padded to a multiple of 4; a cluster is only tested
   against walls whose bounding box touches the box its rays can reach. A sensor's reading is
   the minimum over its rays, plus keyed noise, clipped to ``[0, max_range]``. The IR beacon
   gives bearing and distance to the goal (optionally blocked by walls).
4. **Bookkeeping**: odometry, bumper, collision count, escape test (goal disc, exit boxes),
   step and tick counters.

Noise is keyed on (seed, robot id, tick, stream) through :func:`fuzzyrl.envs.noise.noise_state`,
so robot ``i`` draws the same numbers in a batch of 8 or of 4096, on CPU or CUDA.

Kernels are specialised at compile time on the footprint and the ray clusters, built on first
use by :func:`step_kernel` and cached (in memory, and by Warp on disk). The CPU runs the
``plain`` build; CUDA runs other builds of the same physics (:data:`VARIANTS`: unrolled ray loops,
the ray table compiled in with one running minimum per sensor, one reciprocal per ray test,
launch bounds), because a GPU keeps the CPU build's per-thread ray arrays in local memory and its
194 registers a thread allow one block per multiprocessor (measured in
``benchmarks/results/gpu_2026-12-21.md``).
"""

from __future__ import annotations

import functools

import warp as wp

from fuzzyrl.warp_util import init

from ..noise import noise_state
from .kernels_geometry import (
    BIG,
    aabb_gap,
    body_frame,
    box_gap,
    capsule_toi,
    far_from,
    four_rays,
    ray_hit,
    ray_hit_rcp,
    rect_rotate_phase,
    rect_translation_toi,
    wrap_pi,
)
from .kernels_tables import MAX_CLUSTERS, table_normal

__all__ = [
    "MapArrays",
    "RobotParams",
    "SensorParams",
    "StateArrays",
    "step_kernel",
    "VARIANTS",
    "parse_variant",
    "bake_table",
    "reset_kernel",
    "STREAM_MOTION",
    "STREAM_SENSE",
    "SKIN",
]

init()

STREAM_MOTION = 0
STREAM_SENSE = 1
STREAM_BEACON = 2
STREAM_SENSE_RESET = 3
STREAM_RESET = 4

SKIN = 1.0e-4
"""Contact distance (m): a move stops this far from a wall, so float round-off cannot cross it."""

_S_MOTION = wp.constant(STREAM_MOTION)
_S_SENSE = wp.constant(STREAM_SENSE)
_S_BEACON = wp.constant(STREAM_BEACON)
_S_SENSE_RESET = wp.constant(STREAM_SENSE_RESET)
_S_RESET = wp.constant(STREAM_RESET)


# ---- parameters -----------------------------------------------------------------------------


@wp.struct
class MapArrays:
    """M maps, padded to the largest (rows past a map's count are unused), and each robot's map."""

    walls: wp.array2d(dtype=wp.vec4)  # [M, W] wall segments (x0, y0, x1, y1), m
    wall_count: wp.array(dtype=wp.int32)  # [M]
    goals: wp.array(dtype=wp.vec3)  # [M] goal disc (x, y, radius), m; radius 0: no goal
    exits: wp.array2d(dtype=wp.vec4)  # [M, E] exit boxes (xmin, ymin, xmax, ymax), m
    exit_count: wp.array(dtype=wp.int32)  # [M]
    starts: wp.array2d(dtype=wp.vec3)  # [M, S] start poses (x, y, theta), m, rad
    start_count: wp.array(dtype=wp.int32)  # [M]
    map_id: wp.array(dtype=wp.int32)  # [N] the map each robot is in


@wp.struct
class RobotParams:
    """The robot's footprint, wheels and motion noise (the same for all N robots)."""

    geom: wp.vec4  # disc (r, 0, 0, r); rect (half length, half width, body offset, reach); m
    track: float  # wheel track, m
    vmax: float  # wheel speed limit, m/s
    wheel_noise: wp.vec2  # wheel speed noise: (absolute m/s, relative to |speed|)
    skin: float  # contact distance, m (SKIN)
    near_r: float  # radius within which sensing lists walls for the next collision test, m


@wp.struct
class SensorParams:
    """The ray table (clusters padded to multiples of 4), the range sensors and the beacon."""

    rays: wp.array(dtype=wp.vec4)  # [R] body-frame origin (x, y) and direction (cos, sin)
    ray_range: wp.array(dtype=wp.float32)  # [R] max range of the ray's sensor, m (0: padding)
    ray_sensor: wp.array(dtype=wp.int32)  # [R] sensor index of each ray, -1 for padding
    par: wp.array(dtype=wp.vec3)  # [S] per sensor: (max range m, noise abs m, noise rel)
    count: int  # S, range sensors
    covers: wp.array(dtype=wp.vec4)  # [4] body-frame box each ray cluster can reach, m
    reach: float  # walls whose box is farther than this (m) are not seen by any ray
    beacon_on: int  # 1: the layout has the IR beacon
    beacon_noise: float  # bearing noise, rad
    beacon_occlusion: int  # 1: walls block the beacon


@wp.struct
class StateArrays:
    """Every time-varying ``[N, ...]`` field of :class:`~fuzzyrl.envs.wheeled.model.State`."""

    pose: wp.array(dtype=wp.vec3)  # x, y, theta; m, rad
    wheel: wp.array(dtype=wp.vec2)  # executed wheel speeds, m/s
    odometry: wp.array(dtype=wp.float32)  # m
    odometry_signed: wp.array(dtype=wp.float32)  # m
    mark_odometry: wp.array(dtype=wp.float32)  # m
    mark_pose: wp.array(dtype=wp.vec3)
    bumper: wp.array(dtype=wp.bool)
    collisions: wp.array(dtype=wp.int32)
    escaped: wp.array(dtype=wp.bool)
    step: wp.array(dtype=wp.int32)  # steps this episode
    tick: wp.array(dtype=wp.int32)  # steps since creation (noise key)
    episode: wp.array(dtype=wp.int32)  # episodes started (reset noise key)
    seed: wp.array(dtype=wp.int32)
    robot_id: wp.array(dtype=wp.int32)
    frac: wp.array(dtype=wp.float32)
    ranges: wp.array2d(dtype=wp.float32)  # [N, max(S, 1)] readings, m
    beacon: wp.array(dtype=wp.vec3)  # bearing rad, distance m, visible
    near: wp.array(dtype=wp.int64)  # bit k: wall k was near the pose of the last sensing pass
    near_at: wp.array(dtype=wp.vec3)  # that pose (x, y) and map id


# ---- the step kernel ------------------------------------------------------------------------

DISC = 0
RECT = 1


VARIANTS = (
    "plain", "unroll", "rcp", "fast", "baked", "baked_rcp", "rays", "rays_rcp", "rays4", "rays4_rcp", "split", "split_rcp"
)
"""Builds of the step kernel (the same physics). ``plain``: the CPU build (ray loops kept as
loops over per-thread arrays, which the C++ compiler vectorises; exact divisions). For CUDA, where
such arrays live in slow local memory: ``unroll`` unrolls the ray loops (up to 64 trips) and reads
the ray table with warp-uniform loads; ``rcp`` adds one reciprocal per ray-wall test instead of
two divisions (:func:`~.kernels_geometry.ray_hit_rcp`); ``fast`` adds CUDA fast math
(approximate division, sqrt, sin, cos). ``baked`` compiles the ray table into the kernel (origins
and directions become immediates, padding rays vanish) and keeps one running minimum per *sensor*
rather than per ray, in registers, written once (exact: a minimum does not depend on the order);
``baked_rcp`` adds the reciprocal. ``baked*`` needs the ``table`` argument. ``rays`` turns the
sensing loops round for large ray tables (P4's 193 sensors): a first pass over the walls keeps
one bit per wall and ray cluster (the box test), then each ray, in the outer loop, takes its
running minimum over the walls in a register and folds it into its sensor's reading, so no
per-ray array is kept (in local memory on a GPU, 0.9 kB a thread for P4); the same arithmetic
per ray-wall test, so ``rays`` equals ``plain`` bit for bit; ``rays_rcp`` adds the reciprocal.
``rays4`` / ``rays4_rcp`` take four rays at a time (clusters are padded to multiples of four):
one wall load and transform serve four independent minima. ``split`` / ``split_rcp`` take the
range sensors out of this kernel: it moves the robot, lists the near walls and reads the beacon,
and :mod:`.kernels_rays` adds two launches, one thread per robot and group of four rays (the
rays of up to four whole sensors) for the readings, then one thread per robot for their noise
(``split`` equals ``plain`` bit for bit on the CPU).

A build may be suffixed ``/B`` or ``/BxK`` (e.g. ``baked/128x4``): CUDA blocks of B threads and
``__launch_bounds__(B, K)``, which caps the registers so that K blocks fit on a multiprocessor
(the default, 256 threads and no bound, lets a 190-register kernel run one block, 12 % occupancy).
"""


@wp.func
def noisy_reading(val: float, sp: wp.vec3, nz: float) -> float:
    """A reading ``val`` (m) plus the standard normal ``nz`` scaled by its sensor's noise ``sp`` =
    (max range, abs, rel), clipped to ``[0, max range]``; a reading at its max range (nothing seen)
    stays."""
    noisy = wp.clamp(val + (sp[1] + sp[2] * val) * nz, 0.0, sp[0])
    return wp.where(val < sp[0], noisy, val)


@wp.func
def range_noise(i: int, rng: wp.uint32, sensors: SensorParams, state: StateArrays, ntab: wp.array(dtype=wp.float32)):
    """Robot i's readings (``state.ranges[i]``, m) plus keyed Gaussian noise, clipped to
    ``[0, max range]``; a reading at its max range (nothing seen) stays. One draw of ``rng`` per
    sensor, in sensor order."""
    for j in range(sensors.count):
        sp = sensors.par[j]
        state.ranges[i, j] = noisy_reading(state.ranges[i, j], sp, table_normal(wp.randf(rng), ntab))


def parse_variant(variant: str) -> tuple[str, int | None, int | None]:
    """``"baked/128x4"`` -> ``("baked", 128, 4)``; ``"fast"`` -> ``("fast", None, None)``."""
    name, _, bounds = variant.partition("/")
    if name not in VARIANTS:
        raise ValueError(f"variant: {name!r} is not one of {VARIANTS} (optionally /B or /BxK)")
    if not bounds:
        return name, None, None
    b, _, k = bounds.partition("x")
    try:
        block, blocks = int(b), (int(k) if k else None)
    except ValueError:
        raise ValueError(f"variant: {variant!r}: expected NAME/B or NAME/BxK with integers") from None
    if not 32 <= block <= 1024 or (blocks is not None and not 1 <= blocks <= 32):
        raise ValueError(f"variant: {variant!r}: B must be in [32, 1024] and K in [1, 32]")
    return name, block, blocks


@functools.cache
def step_kernel(
    footprint: str,
    clusters: tuple[tuple[int, int], ...],
    variant: str = "plain",
    table: tuple | None = None,
):
    """The fused step kernel for ``footprint`` ("disc" or "rect") and a ray table split into
    ``clusters``: up to 4 ``(start, end)`` ranges of rays, each tested only against walls that
    touch its bounding box (see :func:`~.kernels_tables.ray_clusters`). ``variant``: one of
    :data:`VARIANTS`, optionally with launch bounds (see there); ``plain`` on the CPU.

    ``table`` (for ``baked*``): ``(rays, ray_sensor, ray_range, par0)`` as tuples of floats
    (``rays`` of ``(ox, oy, dx, dy)`` rows, the model's ``[R, 4]`` ray table; ``par0`` each sensor's
    max range), see :func:`bake_table`.

    Launch inputs: ``maps``, ``robot``, ``sensors``, ``state`` (the structs above), ``control``
    (``[N]`` wheel speeds, m/s), ``active`` (``[N]`` bool: the robots to advance),
    ``dt`` (s), ``do_move`` (0: sense only), ``noise_on`` (0: no noise) and ``ntab`` (the normal
    table of :func:`~.kernels_tables.normal_table`).
    """
    if not 1 <= len(clusters) <= MAX_CLUSTERS:
        raise ValueError(f"clusters: expected 1 to {MAX_CLUSTERS} ray ranges, got {len(clusters)}")
    name, block, blocks = parse_variant(variant)
    foot = {"disc": DISC, "rect": RECT}[footprint]
    local_table = name == "plain"  # copy the ray table into per-thread arrays
    baked = name.startswith("baked")
    rays_outer = name.startswith("rays")
    rays4 = name.startswith("rays4")
    split = name.startswith("split")
    ray_test = ray_hit_rcp if name in ("rcp", "fast", "baked_rcp", "rays_rcp", "rays4_rcp", "split_rcp") else ray_hit
    test4 = four_rays(ray_test)
    options = {"max_unroll": 1}
    if name != "plain":
        options = {"max_unroll": 64, "fast_math": name == "fast"}
    if rays_outer or split:
        # the ray loop stays a loop (unrolled, P4's 57 groups of four rays made 198 kB of
        # code, more than a multiprocessor's instruction cache); the four rays of a group unroll
        options["max_unroll"] = 4
    kernel_kw = {}
    if block is not None:
        options["block_dim"] = block
        kernel_kw["launch_bounds"] = block if blocks is None else (block, blocks)
    R = clusters[-1][1]
    if rays4 and any(a % 4 or b % 4 for a, b in clusters):
        raise ValueError(f"variant {variant!r}: the ray clusters {clusters} are not padded to multiples of 4")
    G = len(clusters)
    padded = list(clusters) + [(R, R)] * (MAX_CLUSTERS - G)
    (c0s, c0e), (c1s, c1e), (c2s, c2e), (c3s, c3e) = padded
    vec_r = wp.types.vector(length=R, dtype=wp.float32)
    # baked: per cluster, the real rays as (sensor, ox, oy, dx, dy); each sensor's start value
    B0, B1, B2, B3, INIT, S = [], [], [], [], [0.0], 1
    if baked:
        if table is None:
            raise ValueError(f"variant {variant!r} needs the ray table (see bake_table)")
        rays, ray_sensor, ray_range, par0 = table
        S = max(1, len(par0))
        INIT = [float(v) for v in par0] or [0.0]
        lists = []
        for a, b in padded:
            lists.append([(ray_sensor[r], *rays[r]) for r in range(a, b) if ray_sensor[r] >= 0])
            for r in range(a, b):
                if ray_sensor[r] >= 0:
                    INIT[ray_sensor[r]] = min(INIT[ray_sensor[r]], ray_range[r])
        B0, B1, B2, B3 = lists
    nr0, nr1, nr2, nr3 = len(B0), len(B1), len(B2), len(B3)
    vec_s = wp.types.vector(length=S, dtype=wp.float32)

    @wp.kernel(module="unique", enable_backward=False, module_options=options, **kernel_kw)
    def step(
        maps: MapArrays,
        robot: RobotParams,
        sensors: SensorParams,
        state: StateArrays,
        control: wp.array(dtype=wp.vec2),
        active: wp.array(dtype=wp.bool),
        dt: float,
        do_move: int,
        noise_on: int,
        ntab: wp.array(dtype=wp.float32),
    ):
        i = wp.tid()
        if not active[i]:
            return
        m = maps.map_id[i]
        nw = maps.wall_count[m]
        p = state.pose[i]
        x = p[0]
        y = p[1]
        th = p[2]
        rid = state.robot_id[i]
        sd = state.seed[i]
        tk = state.tick[i]

        # ---- 1-2: motion and collision ----
        if do_move != 0:
            u = control[i]
            vl = wp.where(wp.isnan(u[0]), 0.0, wp.clamp(u[0], -robot.vmax, robot.vmax))
            vr = wp.where(wp.isnan(u[1]), 0.0, wp.clamp(u[1], -robot.vmax, robot.vmax))
            if noise_on != 0:
                st = noise_state(sd, rid, tk, _S_MOTION)
                n1 = table_normal(wp.randf(st), ntab)
                n2 = table_normal(wp.randf(st), ntab)
                vl = vl + (robot.wheel_noise[0] + robot.wheel_noise[1] * wp.abs(vl)) * n1
                vr = vr + (robot.wheel_noise[0] + robot.wheel_noise[1] * wp.abs(vr)) * n2
            v = 0.5 * (vl + vr)
            turn = (vr - vl) / robot.track * dt
            half = 0.5 * turn
            small = wp.abs(half) < 1.0e-4
            sinc = wp.where(
                small, 1.0 - half * half / 6.0, wp.sin(half) / wp.where(small, 1.0, half)
            )
            chord = v * dt * sinc
            heading = th + half
            d = wp.vec2(chord * wp.cos(heading), chord * wp.sin(heading))
            g = float(1.0)
            hit = False
            if wp.static(foot == DISC):
                rad = robot.geom[0] + robot.skin
                reach_c = rad + wp.abs(chord)
                p0 = wp.vec2(x, y)
                toi = float(BIG)
                # the last sensing pass listed the walls near this very pose (bit k = wall k);
                # if nothing moved the robot since and the move fits the listing radius, only
                # those walls can be hit; otherwise test them all
                na = state.near_at[i]
                listed = (
                    (nw <= 64)
                    and (na[0] == x)
                    and (na[1] == y)
                    and (na[2] == float(m))
                    and (reach_c <= robot.near_r)
                )
                if listed:
                    bits = state.near[i]
                    while bits != wp.int64(0):
                        low = bits & (-bits)
                        k = int(wp.bit_count(low - wp.int64(1)))
                        bits = bits ^ low
                        sg = maps.walls[m, k]
                        toi = wp.min(
                            toi,
                            capsule_toi(p0, d, wp.vec2(sg[0], sg[1]), wp.vec2(sg[2], sg[3]), rad),
                        )
                else:
                    for k in range(nw):
                        sg = maps.walls[m, k]
                        if far_from(x, y, sg, reach_c):
                            continue
                        toi = wp.min(
                            toi,
                            capsule_toi(p0, d, wp.vec2(sg[0], sg[1]), wp.vec2(sg[2], sg[3]), rad),
                        )
                hit = toi <= 1.0
                g = wp.where(hit, toi, 1.0)
                x = x + g * d[0]
                y = y + g * d[1]
                th = th + g * turn
                travel = g * v * dt
            else:
                # rotate half, translate the chord, rotate half; stop at the first contact
                g1 = rect_rotate_phase(maps.walls, m, nw, x, y, th, half, robot.geom, robot.skin)
                th = th + g1 * half
                g2 = float(0.0)
                g3 = float(0.0)
                if g1 >= 1.0:
                    reach_t = robot.geom[3] + robot.skin + wp.abs(chord)
                    toi = float(BIG)
                    for k in range(nw):
                        sg = maps.walls[m, k]
                        if far_from(x, y, sg, reach_t):
                            continue
                        toi = wp.min(
                            toi,
                            rect_translation_toi(
                                x,
                                y,
                                th,
                                robot.geom[0],
                                robot.geom[1],
                                robot.geom[2],
                                d,
                                wp.vec2(sg[0], sg[1]),
                                wp.vec2(sg[2], sg[3]),
                                robot.skin,
                            ),
                        )
                    g2 = wp.where(toi <= 1.0, toi, 1.0)
                    x = x + g2 * d[0]
                    y = y + g2 * d[1]
                    if toi > 1.0:
                        g3 = rect_rotate_phase(
                            maps.walls, m, nw, x, y, th, half, robot.geom, robot.skin
                        )
                        th = th + g3 * half
                hit = (g1 < 1.0) or (g2 < 1.0) or (g3 < 1.0)
                g = (g1 + g2 + g3) / 3.0
                travel = g2 * v * dt
            # escape test: goal disc or exit boxes (sticky until reset)
            esc = state.escaped[i]
            gl = maps.goals[m]
            dgx = x - gl[0]
            dgy = y - gl[1]
            esc = esc or ((gl[2] > 0.0) and (dgx * dgx + dgy * dgy <= gl[2] * gl[2]))
            for e in range(maps.exit_count[m]):
                eb = maps.exits[m, e]
                esc = esc or ((x >= eb[0]) and (x <= eb[2]) and (y >= eb[1]) and (y <= eb[3]))
            state.escaped[i] = esc
            state.bumper[i] = hit
            state.collisions[i] = state.collisions[i] + wp.where(hit, 1, 0)
            state.frac[i] = g
            state.wheel[i] = wp.vec2(vl * g, vr * g)
            state.odometry[i] = state.odometry[i] + wp.abs(travel)
            state.odometry_signed[i] = state.odometry_signed[i] + travel
            state.step[i] = state.step[i] + 1
            state.tick[i] = tk + 1
            th = wrap_pi(th)
            state.pose[i] = wp.vec3(x, y, th)

        # ---- 3: sensing at the new pose (in the body frame, where the ray table lives) ----
        c = wp.cos(th)
        s = wp.sin(th)
        if wp.static(split):
            # the readings are the next two launches' (kernels_rays); here only the near list
            nbits = wp.int64(0)
            for k in range(nw):
                gap = aabb_gap(x, y, maps.walls[m, k])
                nbits = nbits | wp.where(
                    (gap <= robot.near_r) and (k < 64), wp.int64(1) << wp.int64(k), wp.int64(0)
                )
            state.near[i] = nbits
            state.near_at[i] = wp.vec3(x, y, float(m))
        elif wp.static(baked):
            # one running minimum per sensor, over the rays compiled into the kernel
            sb = vec_s()
            for j in range(S):
                sb[j] = wp.static(INIT[j])
            nbits = wp.int64(0)
            for k in range(nw):
                sg = maps.walls[m, k]
                gap = aabb_gap(x, y, sg)
                nbits = nbits | wp.where(
                    (gap <= robot.near_r) and (k < 64), wp.int64(1) << wp.int64(k), wp.int64(0)
                )
                if gap > sensors.reach:
                    continue
                qx = sg[0] - x
                qy = sg[1] - y
                ax = c * qx + s * qy
                ay = c * qy - s * qx
                qx = sg[2] - x
                qy = sg[3] - y
                bx = c * qx + s * qy
                by = c * qy - s * qx
                lox = wp.min(ax, bx)
                hix = wp.max(ax, bx)
                loy = wp.min(ay, by)
                hiy = wp.max(ay, by)
                ex = bx - ax
                ey = by - ay
                if wp.static(nr0 > 0):
                    if box_gap(lox, hix, loy, hiy, sensors.covers[0]) <= 0.0:
                        for q in range(nr0):
                            jj = wp.static(B0[q][0])
                            sb[jj] = wp.static(ray_test)(
                                sb[jj], ax - wp.static(B0[q][1]), ay - wp.static(B0[q][2]),
                                ex, ey, wp.static(B0[q][3]), wp.static(B0[q][4]),
                            )
                if wp.static(nr1 > 0):
                    if box_gap(lox, hix, loy, hiy, sensors.covers[1]) <= 0.0:
                        for q in range(nr1):
                            jj = wp.static(B1[q][0])
                            sb[jj] = wp.static(ray_test)(
                                sb[jj], ax - wp.static(B1[q][1]), ay - wp.static(B1[q][2]),
                                ex, ey, wp.static(B1[q][3]), wp.static(B1[q][4]),
                            )
                if wp.static(nr2 > 0):
                    if box_gap(lox, hix, loy, hiy, sensors.covers[2]) <= 0.0:
                        for q in range(nr2):
                            jj = wp.static(B2[q][0])
                            sb[jj] = wp.static(ray_test)(
                                sb[jj], ax - wp.static(B2[q][1]), ay - wp.static(B2[q][2]),
                                ex, ey, wp.static(B2[q][3]), wp.static(B2[q][4]),
                            )
                if wp.static(nr3 > 0):
                    if box_gap(lox, hix, loy, hiy, sensors.covers[3]) <= 0.0:
                        for q in range(nr3):
                            jj = wp.static(B3[q][0])
                            sb[jj] = wp.static(ray_test)(
                                sb[jj], ax - wp.static(B3[q][1]), ay - wp.static(B3[q][2]),
                                ex, ey, wp.static(B3[q][3]), wp.static(B3[q][4]),
                            )
            state.near[i] = nbits
            state.near_at[i] = wp.vec3(x, y, float(m))
            if noise_on != 0:
                st2 = noise_state(sd, rid, tk, wp.where(do_move != 0, _S_SENSE, _S_SENSE_RESET))
                for j in range(S):
                    state.ranges[i, j] = noisy_reading(sb[j], sensors.par[j], table_normal(wp.randf(st2), ntab))
            else:
                for j in range(S):
                    state.ranges[i, j] = sb[j]
        else:
            if wp.static(rays_outer):
                # pass 1, walls: the near list and, per ray cluster, one bit per wall its box meets
                # (walls past the 64th have no bit and are always tested: culling never changes a hit)
                nbits = wp.int64(0)
                cm0 = wp.int64(0)
                cm1 = wp.int64(0)
                cm2 = wp.int64(0)
                cm3 = wp.int64(0)
                for k in range(nw):
                    sg = maps.walls[m, k]
                    gap = aabb_gap(x, y, sg)
                    bit = wp.where(k < 64, wp.int64(1) << wp.int64(k), wp.int64(0))
                    nbits = nbits | wp.where(gap <= robot.near_r, bit, wp.int64(0))
                    if gap > sensors.reach:
                        continue
                    wb = body_frame(sg, x, y, c, s)
                    lox = wp.min(wb[0], wb[2])
                    hix = wp.max(wb[0], wb[2])
                    loy = wp.min(wb[1], wb[3])
                    hiy = wp.max(wb[1], wb[3])
                    if box_gap(lox, hix, loy, hiy, sensors.covers[0]) <= 0.0:
                        cm0 = cm0 | bit
                    if wp.static(G >= 2):
                        if box_gap(lox, hix, loy, hiy, sensors.covers[1]) <= 0.0:
                            cm1 = cm1 | bit
                    if wp.static(G >= 3):
                        if box_gap(lox, hix, loy, hiy, sensors.covers[2]) <= 0.0:
                            cm2 = cm2 | bit
                    if wp.static(G >= 4):
                        if box_gap(lox, hix, loy, hiy, sensors.covers[3]) <= 0.0:
                            cm3 = cm3 | bit
                state.near[i] = nbits
                state.near_at[i] = wp.vec3(x, y, float(m))
                for j in range(sensors.count):
                    state.ranges[i, j] = sensors.par[j][0]
                # pass 2, rays: each ray's running minimum over the walls its cluster meets
                if wp.static(rays4):
                    for r4 in range(R // 4):
                        r = r4 * 4
                        cm = cm3
                        if r < c0e:
                            cm = cm0
                        elif r < c1e:
                            cm = cm1
                        elif r < c2e:
                            cm = cm2
                        ra = sensors.rays[r]
                        rb = sensors.rays[r + 1]
                        rc = sensors.rays[r + 2]
                        rd = sensors.rays[r + 3]
                        ba = sensors.ray_range[r]
                        bb = sensors.ray_range[r + 1]
                        bc = sensors.ray_range[r + 2]
                        bd = sensors.ray_range[r + 3]
                        for k in range(nw):
                            if k < 64:
                                if ((cm >> wp.int64(k)) & wp.int64(1)) == wp.int64(0):
                                    continue
                            sg = maps.walls[m, k]
                            if k >= 64:
                                if aabb_gap(x, y, sg) > sensors.reach:
                                    continue
                            wb = body_frame(sg, x, y, c, s)
                            ba, bb, bc, bd = wp.static(test4)(wb, ra, rb, rc, rd, ba, bb, bc, bd)
                        for q in range(4):
                            j = sensors.ray_sensor[r + q]
                            if j >= 0:
                                bq = ba
                                if q == 1:
                                    bq = bb
                                elif q == 2:
                                    bq = bc
                                elif q == 3:
                                    bq = bd
                                state.ranges[i, j] = wp.min(state.ranges[i, j], bq)
                for r in range(wp.static(0 if rays4 else R)):
                    j = sensors.ray_sensor[r]
                    if j < 0:
                        continue
                    cm = cm3
                    if r < c0e:
                        cm = cm0
                    elif r < c1e:
                        cm = cm1
                    elif r < c2e:
                        cm = cm2
                    ry = sensors.rays[r]
                    b = sensors.ray_range[r]
                    for k in range(nw):
                        if k < 64:
                            if ((cm >> wp.int64(k)) & wp.int64(1)) == wp.int64(0):
                                continue
                        sg = maps.walls[m, k]
                        if k >= 64:
                            if aabb_gap(x, y, sg) > sensors.reach:
                                continue
                        wb = body_frame(sg, x, y, c, s)
                        b = wp.static(ray_test)(b, wb[0] - ry[0], wb[1] - ry[1], wb[2] - wb[0], wb[3] - wb[1], ry[2], ry[3])
                    state.ranges[i, j] = wp.min(state.ranges[i, j], b)
            else:
                best = vec_r()
                if wp.static(local_table):
                    ox = vec_r()
                    oy = vec_r()
                    dx = vec_r()
                    dy = vec_r()
                    for r in range(R):
                        ry = sensors.rays[r]
                        ox[r] = ry[0]
                        oy[r] = ry[1]
                        dx[r] = ry[2]
                        dy[r] = ry[3]
                        best[r] = sensors.ray_range[r]
                else:
                    for r in range(R):
                        best[r] = sensors.ray_range[r]
                nbits = wp.int64(0)
                for k in range(nw):
                    sg = maps.walls[m, k]
                    gap = aabb_gap(x, y, sg)
                    nbits = nbits | wp.where(
                        (gap <= robot.near_r) and (k < 64), wp.int64(1) << wp.int64(k), wp.int64(0)
                    )
                    if gap > sensors.reach:  # cheap world-frame test first
                        continue
                    # wall ends in the body frame
                    qx = sg[0] - x
                    qy = sg[1] - y
                    ax = c * qx + s * qy
                    ay = c * qy - s * qx
                    qx = sg[2] - x
                    qy = sg[3] - y
                    bx = c * qx + s * qy
                    by = c * qy - s * qx
                    lox = wp.min(ax, bx)
                    hix = wp.max(ax, bx)
                    loy = wp.min(ay, by)
                    hiy = wp.max(ay, by)
                    ex = bx - ax
                    ey = by - ay
                    # each cluster of rays only meets walls that touch the box its rays can reach
                    if wp.static(G >= 1):
                        if box_gap(lox, hix, loy, hiy, sensors.covers[0]) <= 0.0:
                            for r in range(c0s, c0e):
                                if wp.static(local_table):
                                    best[r] = ray_hit(best[r], ax - ox[r], ay - oy[r], ex, ey, dx[r], dy[r])
                                else:
                                    ry = sensors.rays[r]
                                    best[r] = wp.static(ray_test)(best[r], ax - ry[0], ay - ry[1], ex, ey, ry[2], ry[3])
                    if wp.static(G >= 2):
                        if box_gap(lox, hix, loy, hiy, sensors.covers[1]) <= 0.0:
                            for r in range(c1s, c1e):
                                if wp.static(local_table):
                                    best[r] = ray_hit(best[r], ax - ox[r], ay - oy[r], ex, ey, dx[r], dy[r])
                                else:
                                    ry = sensors.rays[r]
                                    best[r] = wp.static(ray_test)(best[r], ax - ry[0], ay - ry[1], ex, ey, ry[2], ry[3])
                    if wp.static(G >= 3):
                        if box_gap(lox, hix, loy, hiy, sensors.covers[2]) <= 0.0:
                            for r in range(c2s, c2e):
                                if wp.static(local_table):
                                    best[r] = ray_hit(best[r], ax - ox[r], ay - oy[r], ex, ey, dx[r], dy[r])
                                else:
                                    ry = sensors.rays[r]
                                    best[r] = wp.static(ray_test)(best[r], ax - ry[0], ay - ry[1], ex, ey, ry[2], ry[3])
                    if wp.static(G >= 4):
                        if box_gap(lox, hix, loy, hiy, sensors.covers[3]) <= 0.0:
                            for r in range(c3s, c3e):
                                if wp.static(local_table):
                                    best[r] = ray_hit(best[r], ax - ox[r], ay - oy[r], ex, ey, dx[r], dy[r])
                                else:
                                    ry = sensors.rays[r]
                                    best[r] = wp.static(ray_test)(best[r], ax - ry[0], ay - ry[1], ex, ey, ry[2], ry[3])
                state.near[i] = nbits
                state.near_at[i] = wp.vec3(x, y, float(m))
                for j in range(sensors.count):
                    state.ranges[i, j] = sensors.par[j][0]
                for r in range(R):
                    j = sensors.ray_sensor[r]
                    if j >= 0:
                        state.ranges[i, j] = wp.min(state.ranges[i, j], best[r])
            if noise_on != 0:
                range_noise(i, noise_state(sd, rid, tk, wp.where(do_move != 0, _S_SENSE, _S_SENSE_RESET)), sensors, state, ntab)
        if sensors.beacon_on != 0:
            gl2 = maps.goals[m]
            gx = gl2[0] - x
            gy = gl2[1] - y
            dist = wp.sqrt(gx * gx + gy * gy)
            bearing = wrap_pi(wp.atan2(gy, gx) - th)
            if noise_on != 0:
                st3 = noise_state(sd, rid, tk, _S_BEACON)
                bearing = wrap_pi(
                    bearing + sensors.beacon_noise * table_normal(wp.randf(st3), ntab)
                )
            vis = float(1.0)
            if sensors.beacon_occlusion != 0:
                bdx = gx / wp.max(dist, 1.0e-9)
                bdy = gy / wp.max(dist, 1.0e-9)
                for k in range(nw):
                    sg = maps.walls[m, k]
                    ex = sg[2] - sg[0]
                    ey = sg[3] - sg[1]
                    hx = sg[0] - x
                    hy = sg[1] - y
                    den = bdx * ey - bdy * ex
                    t = (hx * ey - hy * ex) / den
                    uu = (hx * bdy - hy * bdx) / den
                    if (t >= 0.0) and (t < dist) and (uu >= 0.0) and (uu <= 1.0):
                        vis = 0.0
            state.beacon[i] = wp.where(
                gl2[2] > 0.0, wp.vec3(bearing, dist, vis), wp.vec3(0.0, 0.0, 0.0)
            )

    return step


def bake_table(rays, ray_sensor, ray_range, par0) -> tuple:
    """The ``table`` argument of :func:`step_kernel` from a model's ``rays [R, 4]``,
    ``ray_sensor [R]``, ``ray_range [R]`` and ``sensor_par[:, 0] [S]`` tensors (exact float32
    values as Python floats, so the compiled constants equal the arrays' values)."""
    return (
        tuple(tuple(float(v) for v in row) for row in rays.tolist()),
        tuple(int(j) for j in ray_sensor.tolist()),
        tuple(float(v) for v in ray_range.tolist()),
        tuple(float(v) for v in par0.tolist()),
    )


@wp.kernel(enable_backward=False)
def reset_kernel(
    maps: MapArrays,
    state: StateArrays,
    mode: int,
    jitter: wp.vec2,
    mask: wp.array(dtype=wp.bool),
):
    """Start a new episode for the robots in ``mask``.

    ``mode``: 0 = start pose ``robot_id % count``, 1 = the first start pose, 2 = a start pose
    drawn at random (keyed on seed, robot id and episode), 3 = keep the current pose.
    ``jitter``: standard deviations of Gaussian noise on the start position (m) and heading (rad).
    """
    i = wp.tid()
    if not mask[i]:
        return
    ep = state.episode[i] + 1
    state.episode[i] = ep
    m = maps.map_id[i]
    ns = maps.start_count[m]
    st = noise_state(state.seed[i], state.robot_id[i], ep, _S_RESET)
    pick = wp.min(int(wp.randf(st) * float(ns)), ns - 1)
    k = state.robot_id[i] % ns
    if mode == 1:
        k = 0
    if mode == 2:
        k = pick
    p = maps.starts[m, k]
    if mode == 3:
        p = state.pose[i]
    jx = wp.randn(st) * jitter[0]
    jy = wp.randn(st) * jitter[0]
    jt = wp.randn(st) * jitter[1]
    p = wp.vec3(p[0] + jx, p[1] + jy, wrap_pi(p[2] + jt))
    state.pose[i] = p
    state.wheel[i] = wp.vec2(0.0, 0.0)
    state.odometry[i] = 0.0
    state.odometry_signed[i] = 0.0
    state.mark_odometry[i] = 0.0
    state.mark_pose[i] = p
    state.bumper[i] = False
    state.collisions[i] = 0
    state.escaped[i] = False
    state.step[i] = 0
    state.frac[i] = 1.0
