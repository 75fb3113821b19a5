"""The CUDA builds of the simulators' step kernels agree with the CPU build.

Each wheeled build (:data:`~fuzzyrl.envs.wheeled.kernels.VARIANTS`) and each soccer build
(:data:`~fuzzyrl.envs.legged.kernels.CUDA_VARIANTS`) is the same physics; they differ in loop
unrolling, one reciprocal instead of two divisions per ray test, and fast math. The CPU tests
here run every build on the CPU (where ``plain`` and ``unroll`` are bit-identical); the ``gpu``
tests (skipped without CUDA) run each build on CUDA against the CPU ``plain`` build, allowing a
small fraction of robots whose contact history differs by rounding.
"""

from __future__ import annotations

import pytest
import torch

import fuzzyrl.envs.wheeled.sim as wsim
from fuzzyrl.envs.legged import SoccerSim, p0_config
from fuzzyrl.envs.legged import kernels as legged_kernels
from fuzzyrl.envs.legged.sim import CUDA_KERNEL_ENV as SOCCER_ENV
from fuzzyrl.envs.wheeled import WheeledSim
from fuzzyrl.envs.wheeled.kernels import VARIANTS, step_kernel
from fuzzyrl.envs.wheeled.kernels_rays import ray_groups

FIELDS = ("pose", "ranges_buffer", "beacon", "bumper", "escaped", "collisions", "episode")


def _fleet(preset: str, m: str, n: int, steps: int, device: str, variant: str | None, monkeypatch):
    """Drive ``n`` robots with deterministic wheel commands, resetting those that bump or escape."""
    if variant is not None:
        if device == "cpu":  # force this build on the CPU
            monkeypatch.setattr(wsim, "_variant", lambda model: variant)
        else:
            monkeypatch.setenv(wsim.CUDA_KERNEL_ENV, variant)
    sim = WheeledSim(m, n, preset=preset, seed=7, device=device)
    i = torch.arange(n, dtype=torch.float32)
    vmax = sim.model.robot.max_wheel_speed
    for t in range(steps):
        w = torch.stack([torch.sin(0.37 * i + 0.05 * t), torch.cos(0.23 * i + 0.03 * t)], 1) * vmax
        sim.step(w.to(device))
        sim.reset(sim.state.bumper | sim.state.escaped)
    monkeypatch.undo()
    return {f: getattr(sim.state, f).cpu() for f in FIELDS}


def _compare(a: dict, b: dict) -> tuple[float, dict[str, float]]:
    """Fraction of robots whose episode history differs, and the worst difference of the others."""
    same = (a["episode"] == b["episode"]) & (a["collisions"] == b["collisions"])
    worst = {}
    for f in ("pose", "ranges_buffer", "beacon"):
        d = (a[f][same] - b[f][same]).abs()
        if f == "pose":
            d[:, 2] = (torch.remainder(d[:, 2] + torch.pi, 2 * torch.pi) - torch.pi).abs()
        worst[f] = float(d.max()) if d.numel() else 0.0
    return 1.0 - float(same.float().mean()), worst


CASES = [("p1", "p1_complex"), ("p4", "p4_room")]


@pytest.mark.parametrize("preset,m", CASES)
def test_wheeled_builds_agree_on_cpu(preset, m, monkeypatch):
    """On the CPU, ``unroll``, ``baked``, ``rays``, ``rays4`` and ``split`` are bit-identical to ``plain`` (the same
    arithmetic; a minimum per sensor equals the minimum over its rays, in any order);
    ``baked_rcp``, ``rays_rcp`` and ``fast`` agree within float rounding (checked here for
    ``baked_rcp`` and ``rays_rcp``; ``fast`` on CUDA below)."""
    ref = _fleet(preset, m, 128, 30, "cpu", "plain", monkeypatch)
    # each build is a fresh compile (~10 s cold on CI): P4's rectangle gets the baked one only
    for exact in ("unroll", "baked", "rays", "rays4", "split") if preset == "p1" else ("baked", "rays", "rays4", "split"):
        got = _fleet(preset, m, 128, 30, "cpu", exact, monkeypatch)
        assert all(torch.equal(ref[f], got[f]) for f in FIELDS), exact
    for close in ("baked_rcp",) if preset == "p1" else ("rays_rcp", "split_rcp"):
        diverged, worst = _compare(ref, _fleet(preset, m, 128, 30, "cpu", close, monkeypatch))
        assert diverged <= 0.02, close
        assert worst["pose"] <= 1e-4 and worst["beacon"] <= 1e-4, (close, worst)
        assert worst["ranges_buffer"] <= 1e-3, (close, worst)


@pytest.mark.parametrize("preset,m", CASES)
def test_split_tiled_noise_equals_plain_on_cpu(preset, m, monkeypatch):
    """The CUDA noise of the ``split`` builds (:func:`~fuzzyrl.envs.wheeled.kernels_rays.noise_tiled_kernel`,
    readings staged through shared memory a block of robots at a time) draws what the fused step
    draws, bit for bit: run here on the CPU with ``enable_cpu_blocks`` (every lane of a block
    runs), 200 robots (a partial block) through steps and resets."""
    import warp as wp

    ref = _fleet(preset, m, 200, 20, "cpu", "plain", monkeypatch)
    monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)
    got = _fleet(preset, m, 200, 20, "cpu", "split", monkeypatch)  # _fleet undoes the setting
    assert not wp.config.enable_cpu_blocks
    assert all(torch.equal(ref[f], got[f]) for f in FIELDS)


def test_variant_names_are_checked():
    from fuzzyrl.envs.wheeled.kernels import parse_variant

    assert parse_variant("baked/128x4") == ("baked", 128, 4)
    assert parse_variant("rcp/64") == ("rcp", 64, None)
    with pytest.raises(ValueError, match="not one of"):
        parse_variant("turbo")
    with pytest.raises(ValueError, match="B must be in"):
        parse_variant("baked/16x4")
    with pytest.raises(ValueError, match="not padded to multiples of 4"):
        step_kernel("disc", ((0, 6),), "rays4")


def test_ray_groups_hold_whole_sensors():
    """Every sensor's rays sit in neighbouring slots of one group; unused slots are marked."""
    rs = torch.tensor([2, 2, 2, -1, 0, 1, 3, 3, 3, 4, -1, -1, 5, 5])
    rays, sensors = ray_groups(rs, 6)
    seen = {}
    for g in range(rays.shape[0]):
        for q in range(4):
            j = int(sensors[g, q])
            if j >= 0:
                assert int(rs[int(rays[g, q])]) == j
                seen.setdefault(j, []).append((g, q))
    assert sorted(seen) == list(range(6))
    for j, slots in seen.items():
        assert len({g for g, _ in slots}) == 1, j  # one group
        qs = sorted(q for _, q in slots)
        assert qs == list(range(qs[0], qs[0] + len(qs))), j  # neighbouring slots
        assert len(slots) == int((rs == j).sum())
    assert rays.shape[0] == 3  # 3 + 3 + 2 + 1 + 1 + 1 rays in groups of at most 4
    with pytest.raises(ValueError, match="sensor 1 has 0"):
        ray_groups(torch.tensor([0, 2]), 3)
    with pytest.raises(ValueError, match="sensor 0 has 5"):
        ray_groups(torch.zeros(5, dtype=torch.long), 1)


CUDA_BUILDS = [*VARIANTS, "baked/128x4", "baked_rcp/128x4", "rcp/128x4", "rays_rcp/128x4", "rays_rcp/64x8", "rays4_rcp/64x8", "split_rcp/128x4", "split_rcp/128x8"]


@pytest.mark.gpu
@pytest.mark.parametrize("variant", CUDA_BUILDS)
@pytest.mark.parametrize("preset,m", CASES)
def test_wheeled_cuda_agrees_with_cpu(preset, m, variant, monkeypatch):
    ref = _fleet(preset, m, 2048, 100, "cpu", "plain", monkeypatch)
    got = _fleet(preset, m, 2048, 100, "cuda", variant, monkeypatch)
    diverged, worst = _compare(ref, got)
    assert diverged <= 0.02, (diverged, worst)
    assert worst["pose"] <= 2e-3 and worst["beacon"] <= 2e-3, worst
    assert worst["ranges_buffer"] <= 2e-2, worst


@pytest.mark.gpu
@pytest.mark.parametrize("variant", CUDA_BUILDS)
def test_wheeled_cuda_graph_equals_launches(variant, monkeypatch):
    from fuzzyrl.envs.wheeled import Control, capture_steps, step

    monkeypatch.setenv(wsim.CUDA_KERNEL_ENV, variant)
    a = WheeledSim("p1_complex", 1024, seed=3, device="cuda")
    b = WheeledSim("p1_complex", 1024, seed=3, device="cuda")
    ca, cb = Control.zeros(1024, "cuda"), Control.zeros(1024, "cuda")
    ca.wheels[:] = 0.2
    cb.wheels[:] = 0.2
    graph = capture_steps(b.model, b.state, cb, steps=10)
    for _ in range(10):
        step(a.model, a.state, ca)
    graph()
    torch.cuda.synchronize()
    for f in a.state.tensor_fields():
        assert torch.equal(getattr(a.state, f), getattr(b.state, f)), f


def _soccer(device: str, variant: str, steps: int, monkeypatch):
    """256 fields of P0 soccer under the same random walking commands."""
    if device == "cpu":
        sim = SoccerSim(p0_config(), num_fields=256)
        sim._step_cmds = sim.step_launches(variant)
    else:
        monkeypatch.setenv(SOCCER_ENV, variant)
        sim = SoccerSim(p0_config(), num_fields=256, device=device)
        monkeypatch.undo()
    sim.reset(start="random")
    g = torch.Generator().manual_seed(0)
    for _ in range(steps):
        sim.step(torch.randint(0, 18, (256,), generator=g).to(device))
    return sim.state.pose.cpu(), sim.state.ball_pos.cpu()


@pytest.mark.parametrize("variant", ["unroll"])
def test_soccer_builds_agree_on_cpu(variant, monkeypatch):
    ref = _soccer("cpu", "plain", 20, monkeypatch)
    got = _soccer("cpu", variant, 20, monkeypatch)
    # the same physics; float contraction may differ, and a ball's bounce amplifies it
    close = [(a - b).abs().amax(-1) <= 1e-3 for a, b in zip(ref, got)]
    assert float(close[0].float().mean()) >= 0.98 and float(close[1].float().mean()) >= 0.95


@pytest.mark.parametrize("robots_per_field", [1, 2])
def test_soccer_split_equals_plain_on_cpu(robots_per_field):
    """The ``split`` step (walk, contacts, sense as three launches) is the ``plain`` step's
    functions in the same order, so on the CPU every state tensor is equal after 60 noisy steps."""
    from dataclasses import replace

    states = []
    for build in ("plain", "split"):
        sim = SoccerSim(replace(p0_config(), robots_per_field=robots_per_field), num_fields=64)
        sim._step_cmds = sim.step_launches(build)
        sim.reset(start="random")
        g = torch.Generator().manual_seed(0)
        for _ in range(60):
            sim.step(torch.randint(0, 18, (sim.num_robots,), generator=g))
        states.append({k: v.clone() for k, v in vars(sim.state).items() if isinstance(v, torch.Tensor)})
    assert len(states[0]) > 20 and float(states[0]["pose"].abs().sum()) > 0
    for k, v in states[0].items():
        assert torch.equal(v, states[1][k]), k


@pytest.mark.gpu
@pytest.mark.parametrize("variant", [*legged_kernels.CUDA_VARIANTS, "plain/128x4", "split/128x4"])
def test_soccer_cuda_agrees_with_cpu(variant, monkeypatch):
    ref = _soccer("cpu", "plain", 20, monkeypatch)
    got = _soccer("cuda", variant, 20, monkeypatch)
    close = [(a - b).abs().amax(-1) <= 1e-3 for a, b in zip(ref, got)]
    assert float(close[0].float().mean()) >= 0.98, float(close[0].float().mean())
    assert float(close[1].float().mean()) >= 0.95, float(close[1].float().mean())
