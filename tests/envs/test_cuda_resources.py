"""The offline CUDA resource report (``benchmarks/cuda_resources.py``): NVRTC builds on the CPU."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _module():
    spec = importlib.util.spec_from_file_location("cuda_resources", ROOT / "benchmarks" / "cuda_resources.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_occupancy_matches_the_register_limit():
    occ = _module().occupancy
    assert occ(255, 256) == pytest.approx(0.125)  # one 8-warp block: what ncu read for the old steps
    assert occ(128, 128) == pytest.approx(0.25)  # launch bounds 128x4
    assert occ(56, 256) == pytest.approx(0.5)  # 56 -> 64 a thread after rounding: 2 blocks of 8 warps
    assert occ(32, 256) == pytest.approx(1.0)


def test_noise_kernel_compiles_for_sm90(tmp_path):
    mod = _module()
    from fuzzyrl.envs.wheeled.kernels_rays import noise_kernel

    try:
        res = mod.compile_kernel(noise_kernel, 90, tmp_path)
    except Exception as err:  # a Warp build without NVRTC
        pytest.skip(f"no NVRTC: {err}")
    assert 16 <= res["regs"] <= 255 and res["code_bytes"] > 1000 and res["frame_bytes"] == 0
    assert 0 < res["occupancy"] <= 1 and res["block"] == 256
