"""The simulator's functions, and :class:`WheeledSim`, which bundles a Model, State and Control.

Functions (all act in place on ``state`` and return it; masks are bool ``[N]`` or indices):

* :func:`step` ``(model, state, control, dt=None, *, mask=None)``: one control period.
* :func:`reset` ``(model, state, mask=None, *, start="cycle", jitter=(0, 0), poses=None)``:
  new episodes for the masked robots (counters and odometry zeroed, sensors refreshed).
* :func:`set_pose` ``(model, state, pose, mask=None)``: teleport (odometry kept; call
  :func:`mark` to measure from here).
* :func:`sense` ``(model, state, mask=None)``: refresh readings without moving.
* :func:`mark` ``(state, mask=None)``: remember odometry and pose, for
  ``state.distance_since_mark()`` and ``state.displacement_since_mark()``.
* :func:`stagger` ``(state, max_steps, mask=None)``: draw the masked robots' episode step
  counters in ``[0, max_steps)`` (keyed), so that episodes of a fixed length end at different
  steps across the batch.

Reverse driving is just negative wheel speeds. Without noise the motion is exactly reversible:
replaying the executed speeds ``state.wheel`` negated, in reverse order, retraces the path
(for contact-free steps; a step stopped by a contact is cut to a fraction of its arc, see
:mod:`~fuzzyrl.envs.wheeled.kernels`).

>>> sim = WheeledSim("p1_complex", num_robots=4, noise=False)
>>> _ = sim.step(torch.full((4, 2), 0.2))           # 0.2 m/s forward for dt = 0.1 s
>>> [round(float(v), 3) for v in sim.state.odometry]
[0.02, 0.02, 0.02, 0.02]
"""

from __future__ import annotations

import math
import os
import weakref
from collections.abc import Callable, Sequence

import torch
import warp as wp

from .kernels import bake_table, parse_variant, reset_kernel, step_kernel
from .kernels_rays import noise_kernel, noise_tiled_kernel, ray_groups, rays_kernel
from .maps import Map
from .model import Control, Model, State, _as_index, make_state
from .presets import preset as get_preset
from .robot import RobotConfig, SensorLayout

__all__ = [
    "step",
    "sense",
    "reset",
    "set_pose",
    "get_pose",
    "mark",
    "stagger",
    "capture_steps",
    "WheeledSim",
    "START_MODES",
    "ENV_START",
    "ENV_JITTER",
]

START_MODES = {"cycle": 0, "first": 1, "random": 2, "keep": 3}
"""How :func:`reset` picks a start pose: ``robot_id % count``, the first, keyed random, or keep."""

ENV_START = "random"
"""The RL envs' default start mode (``WheeledEnv``, ``WheeledVectorEnv``; the simulator's own
default stays ``"cycle"``): a keyed random start pose of the robot's map per episode."""
ENV_JITTER = (0.05, 0.3)
"""The RL envs' default start jitter: standard deviations of 5 cm (position, per axis) and
0.3 rad (heading). Small enough that a jittered start rarely puts the body on a wall (measured
on 8192 starts per built-in map: 0.07 % on ``p1_tight``, 0.05 % on ``hoffmann_dead_end``, none
elsewhere; (0.1, 0.5) gives 12 % and 8 % there), large enough that robots with the same start
pose and no noise drive apart (17 degrees of heading)."""


def _stream(model: Model):
    """Warp stream of torch's current CUDA stream (so torch and Warp work stay ordered)."""
    if model.device.type != "cuda":
        return None
    return wp.stream_from_torch(torch.cuda.current_stream(model.device))


CUDA_KERNEL_ENV = "FUZZYRL_WHEELED_CUDA_KERNEL"
"""Environment variable naming the step kernel's CUDA build (one of
:data:`~.kernels.VARIANTS`, optionally with launch bounds, e.g. ``baked/128x4``; default: see
:func:`cuda_variant`); the CPU always runs ``plain``."""

BAKED_MAX_RAYS = 64
"""Ray tables of at most this many real rays are compiled into the CUDA kernel (``baked``)."""

_cuda_kernels: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # model -> {env: kernel}


def cuda_variant(model: Model) -> str:
    """The CUDA build for this model: :data:`CUDA_KERNEL_ENV` if set, else ``baked_rcp/128x4``
    for a small ray table (P1's 21 rays) and ``split_rcp/128x8`` otherwise (P4's 193).

    Measured (``benchmarks/wheeled_step.py --cuda-kernels ...``): P1 at 16.8 M robots, one H200
    (2026-12-21): ``plain`` 4.6e8, ``baked/128x4`` 1.4e9 (bit-exact arithmetic),
    ``baked_rcp/128x4`` 1.9e9 robot-steps/s (H100, 2026-12-22: 4.55e8 / 1.92e9; ``rays_rcp``
    2.85e8); P4 at 1 M robots, one H100 (2026-12-22): ``plain`` 2.27e7, ``rcp/128x4`` 3.45e7,
    ``rays/128x4`` 6.88e7 (bit-exact), ``rays_rcp/64x8`` 7.34e7, and in a later run ``rays4/64x8``
    9.04e7 (bit-exact), ``rays4_rcp/64x8`` 9.30e7 (``rcp/128x4`` 3.43e7 and ``rays_rcp/64x8``
    7.37e7 in that run); H200, 2026-12-21: ``fast/128x4`` 5.8e7 with fast math, where a grazing
    beam can flip between hit and miss against the CPU. The ``split*`` builds (readings a thread
    per robot and four rays, then the noise, :mod:`~.kernels_rays`), fifth run of 2026-12-22: P4
    at 1 M robots, H100, ``rays4_rcp/64x8`` 9.29e7, ``split_rcp`` 9.67e7, ``split_rcp/128x8``
    9.97e7 (thread-per-robot noise); H200, with the shared-memory noise, 1.04e8 / 1.15e8 /
    1.21e8; H100 again, noise tiles of 31 columns: ``rays4_rcp/64x8`` 9.30e7, ``split_rcp/128x8``
    1.27e8; sixth run, the noise draws of a tile before its stores: 1.31e8 (1.27e8 before, same
    card and command, alternating). P1 at 16.8 M, H200: ``split_rcp/128x4`` 7.6e8 against
    ``baked_rcp/128x4`` 1.88e9.
    """
    env = os.environ.get(CUDA_KERNEL_ENV)
    if env:
        return env
    real = int((model.ray_sensor >= 0).sum())
    return "baked_rcp/128x4" if real <= BAKED_MAX_RAYS else "split_rcp/128x8"


def _variant(model: Model) -> str:
    """The step build this model runs: ``plain`` on the CPU, :func:`cuda_variant` on CUDA
    (looked up once per model and setting of :data:`CUDA_KERNEL_ENV`: no host sync per step)."""
    if model.device.type != "cuda":
        return "plain"
    built = _cuda_kernels.setdefault(model, {})
    key = ("variant", os.environ.get(CUDA_KERNEL_ENV))
    if key not in built:
        built[key] = cuda_variant(model)
    return built[key]


def _kernel(model: Model):
    """The step kernel for this model's footprint, rays and build (see :func:`step_kernel`);
    built once per model and build (no table hashing per step)."""
    variant = _variant(model)
    if variant == "plain":
        return step_kernel(model.robot.footprint, model.clusters)
    built = _cuda_kernels.setdefault(model, {})
    kernel = built.get(variant)
    if kernel is None:
        table = None
        if variant.startswith("baked"):
            S = model.num_sensors
            table = bake_table(
                model.rays.cpu(), model.ray_sensor.cpu(), model.ray_range.cpu(), model.sensor_par[:S, 0].cpu()
            )
        kernel = built[variant] = step_kernel(model.robot.footprint, model.clusters, variant, table)
    return kernel


def _split_sensing(model: Model):
    """For a ``split*`` build: the readings kernel, the noise kernel and the ray groups as Warp
    arrays (see :mod:`~.kernels_rays`), built once per model; else None."""
    name, block, blocks = parse_variant(_variant(model))
    if not name.startswith("split"):
        return None
    built = _cuda_kernels.setdefault(model, {})
    key = ("split", name, block, blocks)
    if key not in built:
        rays, sensors = ray_groups(model.ray_sensor.cpu(), model.num_sensors)
        groups = tuple(wp.from_torch(t.to(model.device), dtype=wp.vec4i) for t in (rays, sensors))
        built[key] = (rays_kernel(name == "split_rcp", block, blocks), noise_kernel, groups)
    return built[key]


def _tiled_noise(model: Model) -> bool:
    """Whether a ``split*`` build draws its range noise with
    :func:`~.kernels_rays.noise_tiled_kernel` (CUDA, or a CPU with ``wp.config.enable_cpu_blocks``,
    where a block runs all its lanes) rather than :data:`~.kernels_rays.noise_kernel`."""
    return model.device.type == "cuda" or bool(getattr(wp.config, "enable_cpu_blocks", False))


def _active(state: State, mask) -> tuple[str, wp.array]:
    if mask is None:
        return "all", state._wp["_all"]
    m = torch.as_tensor(mask, device=state.device)
    if m.dtype == torch.bool:
        if m.shape != (state.num_robots,):
            raise ValueError(
                f"mask: expected a bool tensor of shape [{state.num_robots}], got {list(m.shape)}"
            )
        state._mask.copy_(m)
    else:
        state._mask.zero_()
        state._mask[_as_index(m, state.num_robots, state.device)] = True
    return "mask", state._wp["_mask"]


def _record(
    model: Model,
    state: State,
    control_wp,
    control_key,
    active_key: str,
    active_wp,
    dt: float,
    do_move: int,
) -> tuple:
    """The step's launches with these arrays and scalars, recorded once and cached: the step
    kernel, and for a ``split*`` build the readings and their noise (:mod:`~.kernels_rays`)."""
    kernel = _kernel(model)
    key = (id(model), id(kernel), control_key, active_key, float(dt), do_move, model.noise, model.cull)
    cmds = state._launches.get(key)
    if cmds is None:
        inputs = [
            model._wp_maps,
            model._wp_robot,
            model._wp_sensors,
            state._wp_state,
            control_wp,
            active_wp,
            float(dt),
            int(do_move),
            int(model.noise),
            model._wp_ntab,
        ]
        # record_cmd: build the launch without running it; .launch() runs it
        # the build's block size (a build with launch bounds cannot run Warp's default 256)
        cmd = wp.launch(
            kernel,
            dim=model.num_robots,
            inputs=inputs,
            device=model.wp_device,
            block_dim=kernel.module.options.get("block_dim", 256),
            record_cmd=True,
        )
        cmds = (cmd,)
        split = _split_sensing(model)
        if split is not None:
            rays_k, noise_k, (g_rays, g_sensors) = split
            cmds += (
                wp.launch(
                    rays_k,
                    dim=(model.num_robots, g_rays.shape[0]),
                    inputs=[model._wp_maps, model._wp_sensors, state._wp_state, active_wp, g_rays, g_sensors],
                    device=model.wp_device,
                    block_dim=rays_k.module.options.get("block_dim", 256),
                    record_cmd=True,
                ),
            )
            if model.noise:
                noise_inputs = [model._wp_sensors, state._wp_state, active_wp, int(do_move), model._wp_ntab]
                if _tiled_noise(model):
                    block = noise_tiled_kernel().module.options["block_dim"]
                    cmd = wp.launch_tiled(
                        noise_tiled_kernel(),
                        dim=(model.num_robots + block - 1) // block,
                        inputs=[*noise_inputs, state._wp_state.ranges],
                        device=model.wp_device,
                        block_dim=block,
                        record_cmd=True,
                    )
                else:
                    cmd = wp.launch(noise_k, dim=model.num_robots, inputs=noise_inputs, device=model.wp_device, record_cmd=True)
                cmds += (cmd,)
        state._launches[key] = cmds
    return cmds


def _launch(
    model: Model,
    state: State,
    control_wp,
    control_key,
    active_key: str,
    active_wp,
    dt: float,
    do_move: int,
):
    """Run the step's launches (see :func:`_record`) on torch's current stream."""
    stream = _stream(model)
    for cmd in _record(model, state, control_wp, control_key, active_key, active_wp, dt, do_move):
        cmd.launch(stream=stream)


def _check(model: Model, state: State) -> None:
    if state.num_robots != model.num_robots or state.device != model.device:
        raise ValueError(
            f"state has {state.num_robots} robots on {state.device}; model has "
            f"{model.num_robots} on {model.device}"
        )


def step(
    model: Model,
    state: State,
    control: Control | torch.Tensor,
    dt: float | None = None,
    *,
    mask=None,
) -> State:
    """Advance the masked robots (default: all) by one control period of ``dt`` s.

    ``control``: a :class:`Control` (its view is reused) or wheel speeds ``[N, 2]`` m/s (copied
    into a buffer). Motion, collision and sensing run in one kernel; see
    :mod:`~fuzzyrl.envs.wheeled.kernels`. Robots outside ``mask`` are left exactly as they were.
    """
    _check(model, state)
    if isinstance(control, Control):
        cwp, ckey = control._wp, id(control)
    else:
        w = torch.as_tensor(control, device=state.device)
        if w.shape != (state.num_robots, 2):
            raise ValueError(
                f"control: expected wheel speeds of shape [{state.num_robots}, 2], got {list(w.shape)}"
            )
        state._control.copy_(w)
        cwp, ckey = state._wp["_control"], "buffer"
    akey, awp = _active(state, mask)
    _launch(model, state, cwp, ckey, akey, awp, model.dt if dt is None else dt, 1)
    return state


def sense(model: Model, state: State, mask=None) -> State:
    """Recompute readings (ranges, beacon) of the masked robots at their current poses."""
    _check(model, state)
    akey, awp = _active(state, mask)
    _launch(model, state, state._wp["_control"], "buffer", akey, awp, model.dt, 0)
    return state


def reset(
    model: Model,
    state: State,
    mask=None,
    *,
    start: str = "cycle",
    jitter: tuple[float, float] = (0.0, 0.0),
    poses: torch.Tensor | None = None,
) -> State:
    """Start new episodes for the masked robots (default: all); the others are untouched.

    Args:
        start: which start pose of the robot's map: ``"cycle"`` (``robot_id % count``),
            ``"first"``, ``"random"`` (keyed on seed, robot id and episode number) or ``"keep"``.
        jitter: standard deviations (m, rad) of keyed Gaussian noise on the start pose.
        poses: explicit start poses, ``[N, 3]`` or ``[K, 3]`` for the K masked robots; checked
            as :func:`set_pose` checks them.

    Raises:
        ValueError: an unknown ``start``, a ``jitter`` that is not two finite numbers >= 0, or
            explicit ``poses`` that are not finite or put a body on a wall. (The map's own start
            poses were checked when the :class:`Model` was built; jittered poses are not checked,
            which keeps a masked reset inside the step loop free of host syncs.)
    """
    _check(model, state)
    if start not in START_MODES:
        raise ValueError(f"start: {start!r} is not one of {sorted(START_MODES)}")
    try:
        jx, jy = (float(v) for v in jitter)
    except (TypeError, ValueError):
        raise ValueError(f"jitter: expected two standard deviations (m, rad), got {jitter!r}") from None
    if not (math.isfinite(jx) and math.isfinite(jy) and jx >= 0 and jy >= 0):
        raise ValueError(f"jitter: expected two finite standard deviations >= 0 (m, rad), got {jitter!r}")
    akey, awp = _active(state, mask)
    wp.launch(
        reset_kernel,
        dim=model.num_robots,
        inputs=[
            model._wp_maps,
            state._wp_state,
            START_MODES[start if poses is None else "keep"],
            wp.vec2(jx, jy),
            awp,
        ],
        device=model.wp_device,
        stream=_stream(model),
    )
    if poses is None:  # sense the same robots (state._mask is as _active left it)
        _launch(model, state, state._wp["_control"], "buffer", akey, awp, model.dt, 0)
        return state
    sel = None if mask is None else state._mask.clone()
    _write_pose(model, state, poses, sel)
    idx = slice(None) if sel is None else sel
    state.pose[idx, 2] = torch.remainder(state.pose[idx, 2] + torch.pi, 2 * torch.pi) - torch.pi
    state.mark_pose[idx] = state.pose[idx]
    return sense(model, state, sel)


def _check_poses(model: Model, pose: torch.Tensor, robots: torch.Tensor) -> None:
    """Refuse non-finite poses, poses far off the map and bodies on a wall (one host sync).

    ``pose [K, 3]`` float32 for the robots with ids ``robots [K]``. The error names the robot,
    its map and the pose.
    """
    from .maps import MAX_START_CLEARANCE
    from .model import body_overlap

    finite = torch.isfinite(pose).all(-1)
    maps = model.map_id[robots].long()
    hit, clearance, wall = body_overlap(
        model.map_walls[maps], model.map_wall_count[maps], torch.nan_to_num(pose), tuple(model.geom), model.disc
    )
    bad = ~finite | hit | (clearance > MAX_START_CLEARANCE)
    if not bool(bad.any()):
        return
    k = int(torch.nonzero(bad)[0])
    robot, m = int(robots[k]), model.maps[int(maps[k])]
    where = f"pose of robot {robot} (map {m.name!r}): {[round(float(v), 4) for v in pose[k]]}"
    if not bool(finite[k]):
        raise ValueError(f"{where} is not finite (x, y in m and theta in rad must be numbers)")
    if bool(hit[k]):
        raise ValueError(
            f"{where} puts the robot's body on a wall (clearance {float(clearance[k]):.4g} m from the centre to "
            f"segment {int(wall[k])} {[round(float(v), 4) for v in model.map_walls[int(maps[k]), int(wall[k])]]})"
        )
    raise ValueError(
        f"{where} is {float(clearance[k]):.4g} m from the nearest wall (at most {MAX_START_CLEARANCE:g} m: off the map)"
    )


def _write_pose(model: Model, state: State, pose, mask) -> None:
    p = torch.as_tensor(pose, dtype=torch.float32, device=state.device)
    if mask is None:
        if p.shape != (state.num_robots, 3):
            raise ValueError(f"pose: expected shape [{state.num_robots}, 3], got {list(p.shape)}")
        _check_poses(model, p, torch.arange(state.num_robots, device=state.device))
        state.pose.copy_(p)
        return
    idx = _as_index(mask, state.num_robots, state.device)
    k = int(idx.sum()) if idx.dtype == torch.bool else int(idx.numel())
    if p.shape == (state.num_robots, 3) and k != state.num_robots:
        p = p[idx]
    if p.shape != (k, 3):
        raise ValueError(
            f"pose: expected shape [{k}, 3] (one per selected robot) or [{state.num_robots}, 3], got {list(p.shape)}"
        )
    robots = torch.arange(state.num_robots, device=state.device)[idx]
    _check_poses(model, p, robots)
    state.pose[idx] = p


def set_pose(model: Model, state: State, pose, mask=None) -> State:
    """Teleport robots: ``pose [N, 3]`` (or ``[K, 3]`` for the K robots in ``mask``), m and rad.

    Clears bumper and wheel speeds and refreshes the readings; odometry and counters are kept.

    Raises:
        ValueError: a wrong shape, or a pose that is not finite, is farther than
            :data:`~fuzzyrl.envs.wheeled.maps.MAX_START_CLEARANCE` from every wall, or puts the
            robot's body on a wall (exact for disc and rectangle). Nothing is written then. The
            check costs one host sync per call (a teleport, not a step).
    """
    _check(model, state)
    _write_pose(model, state, pose, mask)
    idx = slice(None) if mask is None else _as_index(mask, state.num_robots, state.device)
    state.pose[idx, 2] = torch.remainder(state.pose[idx, 2] + torch.pi, 2 * torch.pi) - torch.pi
    state.bumper[idx] = False
    state.wheel[idx] = 0.0
    state.frac[idx] = 1.0
    return sense(model, state, mask)


def get_pose(state: State, mask=None) -> torch.Tensor:
    """A copy of the poses ``[N, 3]`` (or ``[K, 3]`` for the robots in ``mask``)."""
    if mask is None:
        return state.pose.clone()
    return state.pose[_as_index(mask, state.num_robots, state.device)].clone()


def mark(state: State, mask=None) -> State:
    """Remember the current odometry and pose (all robots, or those in ``mask``)."""
    if mask is None:
        state.mark_odometry.copy_(state.odometry)
        state.mark_pose.copy_(state.pose)
    else:
        idx = _as_index(mask, state.num_robots, state.device)
        state.mark_odometry[idx] = state.odometry[idx]
        state.mark_pose[idx] = state.pose[idx]
    return state


_STAGGER_KEY = 0x57A6
"""The element index of :func:`stagger`'s draws (keeps them apart from other keyed draws)."""


def stagger(state: State, max_steps: int, mask=None) -> State:
    """Set the masked robots' (default: all) episode step counters ``state.step`` to a keyed
    draw in ``[0, max_steps)``: robot i takes ``floor(u * max_steps)`` with ``u`` uniform, a hash
    of (its noise seed, robot id, episode number) (:func:`fuzzyrl.rng.hash_uniform`), so the
    draw does not depend on N or on the other robots, and a new episode draws anew.

    Call it right after :func:`reset`: an env that truncates at ``step >= max_steps`` then ends
    robot i's first episode after ``max_steps - step[i]`` steps (1 to ``max_steps``) instead of
    all at once. Only the counter moves: pose, odometry and noise (keyed on ``tick``) are those
    of the reset.
    """
    from fuzzyrl.rng import hash_uniform

    if int(max_steps) < 1:
        raise ValueError(f"max_steps: expected >= 1, got {max_steps}")
    u = hash_uniform(
        state.seed.to(torch.int64),
        state.robot_id.to(torch.int64),
        state.episode.to(torch.int64),
        torch.tensor(_STAGGER_KEY, dtype=torch.int64, device=state.device),
    )
    draw = (u * int(max_steps)).to(torch.int32).clamp_(0, int(max_steps) - 1)
    if mask is None:
        state.step.copy_(draw)
    else:
        idx = _as_index(mask, state.num_robots, state.device)
        state.step[idx] = draw[idx]
    return state


def capture_steps(
    model: Model, state: State, control: Control, steps: int = 1, dt: float | None = None
) -> Callable[[], None]:
    """A function that runs ``steps`` steps; on CUDA it replays one captured CUDA graph.

    The graph holds the kernel launches only, reading ``control.wheels`` and writing ``state``
    in place, so update the control tensor between replays (not rebinding it). Capturing runs
    nothing. On CPU the function simply loops over :func:`step`. (Checked on CUDA by
    ``benchmarks/wheeled_gpu_check.py``.)
    """
    if model.device.type != "cuda":

        def run_cpu():
            for _ in range(steps):
                step(model, state, control, dt)

        return run_cpu
    dt = model.dt if dt is None else dt
    akey, awp = _active(state, None)
    cmds = _record(model, state, control._wp, id(control), akey, awp, dt, 1)
    for cmd in cmds:
        wp.load_module(cmd.kernel.module, device=model.wp_device)  # compile before capturing
    # capture on a stream of our own (torch's default stream may be the legacy one, which
    # cannot capture); replays are ordered after, and before, torch's current stream
    own = wp.Stream(model.wp_device)
    with wp.ScopedCapture(device=model.wp_device, stream=own) as cap:
        for _ in range(steps):
            for cmd in cmds:
                cmd.launch(stream=own)
    graph = cap.graph

    def run_graph():
        torch_stream = _stream(model)
        own.wait_stream(torch_stream)
        wp.capture_launch(graph, stream=own)
        torch_stream.wait_stream(own)

    return run_graph


class WheeledSim:
    """N robots in one or more maps: a :class:`Model`, a :class:`State` and a :class:`Control`.

    Args:
        maps: built-in map name(s), file path(s) or :class:`Map` (see
            :func:`~fuzzyrl.envs.wheeled.maps.builtin_maps`).
        num_robots: N.
        preset: ``"p1"`` (25 cm robot, 7 sonars + beacon, dt 0.1 s) or ``"p4"`` (Pioneer 3-DX,
            laser + 16 sonars, dt 0.3 s), see :mod:`~fuzzyrl.envs.wheeled.presets`; ``robot``,
            ``layout`` and ``dt`` replace its parts (kept as ``sim.preset``).
        seed: noise seed (int or ``[N]``).
        noise: ``False`` for a noise-free world.
        start: how :meth:`reset` picks start poses (see :func:`reset`).
        map_id, cull, device: see :class:`Model`.

    The robots are reset on construction. Typical use::

        sim = WheeledSim("p1_complex", num_robots=1024, seed=0)
        for t in range(500):
            sim.step(policy(sim.state))                   # wheel speeds [N, 2], m/s
            sim.reset(sim.state.bumper | sim.state.escaped)
    """

    def __init__(
        self,
        maps: Map | str | Sequence[Map | str] = "p1_complex",
        num_robots: int = 1,
        *,
        preset: str = "p1",
        robot: RobotConfig | None = None,
        layout: SensorLayout | None = None,
        dt: float | None = None,
        seed: int | torch.Tensor = 0,
        noise: bool = True,
        start: str = "cycle",
        map_id=None,
        cull: bool = True,
        device: str | torch.device = "cpu",
    ):
        p = get_preset(preset)
        self.preset = p
        self.model = Model(
            maps,
            num_robots,
            robot=robot if robot is not None else p.robot(),
            layout=layout if layout is not None else p.layout(),
            dt=dt if dt is not None else p.dt,
            map_id=map_id,
            noise=noise,
            cull=cull,
            device=device,
        )
        self.state = make_state(self.model, seed=seed)
        self.control = Control.zeros(num_robots, device=self.model.device)
        self.start = start
        self.reset()

    # ---- dynamics ---------------------------------------------------------------------
    def step(
        self, wheels: torch.Tensor | None = None, *, mask=None, dt: float | None = None
    ) -> State:
        """One step with wheel speeds ``[N, 2]`` (m/s; None: reuse ``self.control``)."""
        if wheels is not None:
            self.control.wheels.copy_(torch.as_tensor(wheels, device=self.model.device))
        return step(self.model, self.state, self.control, dt, mask=mask)

    def reset(self, mask=None, *, poses=None, start: str | None = None, jitter=(0.0, 0.0)) -> State:
        """New episodes for the masked robots (see :func:`reset`)."""
        return reset(
            self.model, self.state, mask, start=start or self.start, jitter=jitter, poses=poses
        )

    def set_pose(self, pose, mask=None) -> State:
        """Teleport (see :func:`set_pose`)."""
        return set_pose(self.model, self.state, pose, mask)

    def get_pose(self, mask=None) -> torch.Tensor:
        return get_pose(self.state, mask)

    def mark(self, mask=None) -> State:
        return mark(self.state, mask)

    def distance_since_mark(self) -> torch.Tensor:
        return self.state.distance_since_mark()

    def snapshot(self) -> State:
        """A copy of the whole state (restore it with :meth:`restore`)."""
        return self.state.clone()

    def restore(self, snapshot: State, mask=None) -> State:
        """Copy a snapshot back (all robots or the masked ones)."""
        return self.state.copy_(snapshot, mask)

    # ---- readings ---------------------------------------------------------------------
    def reading(self, name: str) -> torch.Tensor:
        """``[N]`` readings of one sensor (m), e.g. ``sim.reading("MFS")``."""
        return self.state.ranges[:, self.model.layout.index(name)]

    def group(self, name: str) -> torch.Tensor:
        """``[N, k]`` readings of a sensor group (``"sonar"``, ``"laser"``, ``"ring"``)."""
        groups = self.model.layout.groups()
        if name not in groups:
            raise KeyError(f"no sensor group {name!r} (have: {', '.join(groups)})")
        return self.state.ranges[:, groups[name]]

    # ---- rollouts and pictures -----------------------------------------------------------
    def rollout(
        self, policy: Callable[[State], torch.Tensor], steps: int, *, reset_done: bool = False
    ) -> dict[str, torch.Tensor]:
        """Run ``policy(state) -> wheels [N, 2]`` for ``steps`` steps; returns ``[T, N, ...]``
        stacks of ``pose``, ``ranges``, ``bumper``, ``escaped`` and ``wheel`` (after each step).
        With ``reset_done``, robots that bumped or escaped start a new episode."""
        out: dict[str, list[torch.Tensor]] = {
            k: [] for k in ("pose", "ranges", "bumper", "escaped", "wheel")
        }
        for _ in range(steps):
            self.step(policy(self.state))
            for k in out:
                out[k].append(getattr(self.state, k).clone())
            if reset_done:
                done = self.state.bumper | self.state.escaped
                if bool(done.any()):
                    self.reset(done)
        return {k: torch.stack(v) for k, v in out.items()}

    def render_png(self, path, trajectories=None, *, map_index: int = 0, **kw):
        """PNG of map ``map_index`` with ``trajectories [T, K, 3]`` (see :func:`render_png`)."""
        from .render import render_png

        kw.setdefault("robot_radius", self.model.robot.width / 2)
        return render_png(path, self.model.maps[map_index], trajectories, **kw)

    def __repr__(self) -> str:
        return f"WheeledSim({self.model!r})"
