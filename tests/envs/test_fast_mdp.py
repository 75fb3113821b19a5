"""The fused ``step_and_maybe_reset`` (``fuzzyrl.envs.fast_mdp``) equals TorchRL's own path.

Each check runs the same seeded rollout (or collector) twice: once through the env's fused
``step_and_maybe_reset`` and once through ``EnvBase.step_and_maybe_reset`` (TorchRL's generic
``step`` + ``step_mdp`` + ``maybe_reset``), and compares every entry bit for bit. The rollouts
are short-episode settings so that robots reset inside them.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs import EnvBase

from fuzzyrl.envs import SoccerEnv, WheeledEnv
from fuzzyrl.envs.legged.config import SoccerConfig


def _generic(env):
    """Route ``env.step_and_maybe_reset`` through TorchRL's generic implementation."""
    env.step_and_maybe_reset = lambda td: EnvBase.step_and_maybe_reset(env, td)
    return env


def _assert_same(a, b):
    ka, kb = set(a.keys(True, True)), set(b.keys(True, True))
    assert ka == kb, ka ^ kb
    for k in ka:
        x, y = a.get(k), b.get(k)
        assert x.dtype == y.dtype and x.shape == y.shape, k
        assert torch.equal(x, y), k


def _rollouts(make, steps, policy=None, every_step=False):
    out = []
    for generic in (False, True):
        env = make()
        if generic:
            _generic(env)
        elif every_step:  # the CUDA branch (no done.any() sync), run on the CPU
            env._reset_every_step = lambda: True
        torch.manual_seed(0)
        out.append(env.rollout(steps, policy, break_when_any_done=False))
    return out


def _wheeled():
    return WheeledEnv("p1_complex", num_envs=24, max_steps=17)


class _TwoOut(torch.nn.Module):
    def forward(self, sonar):
        wheels = (sonar[:, :2] - 0.5).clamp(-0.4, 0.4)
        return wheels, sonar.sum(-1, keepdim=True)


@pytest.mark.parametrize("every_step", [False, True], ids=["any_done", "every_step"])
def test_wheeled_rollout_equals_torchrl(every_step):
    fast, generic = _rollouts(_wheeled, 45, every_step=every_step)
    assert int(generic["next", "done"].sum()) >= 24  # robots reset inside the rollout
    _assert_same(fast, generic)


def test_wheeled_policy_with_extra_entries():
    """A policy's own entries ("loc" here) go along to the next root and are 0 after a reset."""
    policy = TensorDictModule(_TwoOut(), ["sonar"], ["action", "loc"])
    fast, generic = _rollouts(_wheeled, 40, policy)
    assert int(generic["next", "done"].sum()) > 0
    _assert_same(fast, generic)


def test_nested_entries_go_along():
    env = _wheeled()
    td = env.rand_action(env.reset())
    td.set(("extra", "count"), torch.arange(24.0)[:, None])
    twin = _generic(_wheeled())
    td2 = twin.rand_action(twin.reset())
    td2.update(td.clone())
    for _ in range(30):
        a, td = env.step_and_maybe_reset(td)
        b, td2 = twin.step_and_maybe_reset(td2)
        _assert_same(a, b)
        _assert_same(td, td2)
        td, td2 = env.rand_action(td), twin.rand_action(td2)
        td2.set("action", td.get("action").clone())


@pytest.mark.parametrize("level", ["primitive", "behaviour"])
def test_soccer_rollout_equals_torchrl(level):
    cfg = dataclasses.replace(SoccerConfig(), max_steps=13, behaviour_max_steps=5)
    steps = 40 if level == "primitive" else 12
    fast, generic = _rollouts(lambda: SoccerEnv(cfg, num_envs=16, level=level), steps)
    assert int(generic["next", "done"].sum()) > 0
    _assert_same(fast, generic)


def test_collector_batches_equal():
    from torchrl.collectors import Collector

    policy = TensorDictModule(_TwoOut(), ["sonar"], ["action", "loc"])
    batches = []
    for generic in (False, True):
        env = _wheeled()
        if generic:
            _generic(env)
        torch.manual_seed(0)
        col = Collector(env, policy, frames_per_batch=24 * 20, total_frames=24 * 40)
        batches.append([b.clone() for b in col])
        col.shutdown()
    for a, b in zip(*batches):
        _assert_same(a, b)


def test_general_cases_take_torchrl_path(monkeypatch):
    """Type checks, a preset "next" entry or a lazy stack: TorchRL's own path runs."""
    env = _wheeled()
    td = env.rand_action(env.reset())
    assert env._fast_mdp_ok(td)
    calls = []
    monkeypatch.setattr(EnvBase, "step_and_maybe_reset", lambda self, t: calls.append(1) or (t, t))
    env.run_type_checks = True
    env.step_and_maybe_reset(td)
    env.run_type_checks = False
    preset = td.clone()
    preset.set(("next", "reward"), torch.zeros(24, 1))
    env.step_and_maybe_reset(preset)
    env.step_and_maybe_reset(torch.stack(list(td.unbind(0)), 0).to_lazystack(0))
    assert len(calls) == 3
    monkeypatch.undo()
    assert isinstance(env.step_and_maybe_reset(td)[1], TensorDict)


def _tensors(outs):
    for part in outs:
        yield from part.values() if isinstance(part, dict) else [part]


@pytest.mark.parametrize("policy", [None, "extra"])
def test_graph_step_buffers_on_cpu(policy):
    """The CUDA-graph path's plumbing (the first step eager, then the static action buffer and
    copies out of the graph's outputs), with a stand-in capture that re-runs the step at each
    replay and leaves the state as it found it while capturing, as a CUDA capture does."""

    def make():
        env = _wheeled()
        env.cuda_graph = True
        env._use_graph = lambda: True

        def capture(fn):
            snap = env.sim.snapshot()
            outs = fn()
            env.sim.restore(snap)

            def replay():
                for buf, new in zip(_tensors(outs), _tensors(fn())):
                    buf.copy_(new)

            return replay, outs

        env._capture = capture
        return env

    pol = TensorDictModule(_TwoOut(), ["sonar"], ["action", "loc"]) if policy else None
    fast = []
    for _ in range(2):
        env = make()
        torch.manual_seed(0)
        fast.append(env.rollout(45, pol, break_when_any_done=False))
        assert "_step_graph" in env.__dict__
    env = _generic(_wheeled())
    torch.manual_seed(0)
    generic = env.rollout(45, pol, break_when_any_done=False)
    assert int(generic["next", "done"].sum()) >= 24
    _assert_same(fast[0], generic)
    _assert_same(fast[1], generic)


def test_cuda_graph_is_opt_in():
    assert WheeledEnv("p1_complex", num_envs=2).cuda_graph is False
    assert not WheeledEnv("p1_complex", num_envs=2, cuda_graph=True)._use_graph()  # CPU


@pytest.mark.gpu
@pytest.mark.parametrize("preset,m", [("p1", "p1_complex"), ("p4", "p4_room")])
def test_cuda_graph_rollout_equals_launches(preset, m):
    """On CUDA: the graph-replayed rollout equals the launched one and TorchRL's own path,
    entry for entry (same device, same kernels)."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    pol = TensorDictModule(_TwoOut(), ["sonar"], ["action", "loc"]) if preset == "p1" else None
    outs = []
    for mode in ("graph", "launch", "generic"):
        env = WheeledEnv(m, num_envs=512, preset=preset, max_steps=23, device="cuda", cuda_graph=mode == "graph")
        if mode == "generic":
            _generic(env)
        torch.manual_seed(0)
        outs.append(env.rollout(60, pol, break_when_any_done=False))
        if mode == "graph":
            assert "_step_graph" in env.__dict__
    assert int(outs[2]["next", "done"].sum()) >= 512
    _assert_same(outs[0], outs[1])
    _assert_same(outs[1], outs[2])
