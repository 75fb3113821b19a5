"""fuzzyrl.warp_util: Warp starts quietly (no per-import driver warning on CPU-only machines)."""

import os
import subprocess
import sys

import pytest

from fuzzyrl import warp_util


def test_no_driver_warning_when_a_simulator_starts():
    code = "from fuzzyrl.envs.wheeled.sim import WheeledSim\nWheeledSim('p1_complex', 2).step()\n"
    env = {k: v for k, v in os.environ.items() if k != "FUZZYRL_WARP_VERBOSE"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert "Could not find or load the NVIDIA CUDA driver" not in out.stderr, out.stderr


def test_only_the_driver_line_is_dropped(monkeypatch, capfd):
    def fake_init():
        os.write(2, b"Warp CUDA warning: Could not find or load the NVIDIA CUDA driver. GPU execution will not be available.\n")
        os.write(2, b"Warp error: something real\n")

    monkeypatch.setattr(warp_util.wp, "init", fake_init)
    monkeypatch.setattr(warp_util, "_initialised", False)
    warp_util.init()
    err = capfd.readouterr().err
    assert "something real" in err and "NVIDIA CUDA driver" not in err


def test_init_restores_stderr_when_warp_fails(monkeypatch, capfd):
    def broken_init():
        os.write(2, b"Warp error: why it failed\n")
        raise RuntimeError("no warp here")

    monkeypatch.setattr(warp_util.wp, "init", broken_init)
    monkeypatch.setattr(warp_util, "_initialised", False)
    with pytest.raises(RuntimeError, match="no warp here"):
        warp_util.init()
    os.write(2, b"after\n")
    err = capfd.readouterr().err
    assert "why it failed" in err and "after" in err
    assert not warp_util._initialised
