"""The fused ``step_and_maybe_reset`` (``fuzzyrl.envs.fast_mdp``) equals TorchRL's own path.

Each check runs the same seeded rollout (or collector) twice: once through the env's fused
``step_and_maybe_reset`` and once through ``EnvBase.step_and_maybe_reset`` (TorchRL's generic
``step`` + ``step_mdp`` + ``maybe_reset``), and compares every entry bit for bit. The rollouts
are short-episode settings so that robots reset inside them.
"""

from __future__ import annotations

import dataclasses
import warnings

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
        env.cuda_graph, env.rollout_chunk = True, 0  # one graph a step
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
    """On CUDA: the rollout replayed from graphs of ``rollout_chunk`` steps (the policy in
    them), the one replayed a graph a step, the launched one and TorchRL's own path are equal,
    entry for entry (same device, same kernels), twice on one env."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    pol = TensorDictModule(_TwoOut(), ["sonar"], ["action", "loc"]) if preset == "p1" else None
    outs = {}
    for mode in ("chunk", "graph", "launch", "generic"):
        env = WheeledEnv(m, num_envs=512, preset=preset, max_steps=23, device="cuda", cuda_graph=mode in ("chunk", "graph"))
        if mode == "graph":
            env.rollout_chunk = 0
        if mode == "generic":
            _generic(env)
        for call in range(2):
            torch.manual_seed(call)
            outs[mode, call] = env.rollout(60, pol, break_when_any_done=False)
        assert ("_rollout_graph" in env.__dict__) == (mode == "chunk")
        assert ("_step_graph" in env.__dict__) == (mode == "graph")
    assert int(outs["generic", 0]["next", "done"].sum()) >= 512
    for call in range(2):
        for mode in ("chunk", "graph", "launch"):
            _assert_same(outs[mode, call], outs["generic", call])


def _stand_in_capture(env):
    """A CUDA capture's effect, on the CPU: nothing the captured function does while capturing
    survives it (the simulator and torch's generator are restored); each replay re-runs it and
    copies its outputs into the captured ones."""

    def capture(fn):
        snap, rng = env.sim.snapshot(), torch.get_rng_state()
        outs = fn()
        env.sim.restore(snap)
        torch.set_rng_state(rng)

        def replay():
            for buf, new in zip(_tensors(outs), _tensors(fn())):
                buf.copy_(new)

        return replay, outs

    return capture


def _plain_policy(td):
    """A policy without in/out keys: every root entry is carried (and padded at resets)."""
    sonar = td.get("sonar")
    td.set("action", (sonar[:, :2] - 0.5).clamp(-0.4, 0.4))
    td.set("loc", sonar.sum(-1, keepdim=True))
    return td


@pytest.mark.parametrize("policy", [None, "extra", "plain"])
@pytest.mark.parametrize("steps", [45, 11])
def test_rollout_graph_plumbing_on_cpu(policy, steps):
    """The rollout graph's plumbing (an eager first step, chunks of ``rollout_chunk`` steps
    through graph-owned ``[K, N, ...]`` buffers, the carried root, the eager remainder and
    TorchRL's last ``env.step``) gives TorchRL's rollout entry for entry, resets inside the
    chunks, twice on one env (the cached graph), with the stand-in capture on the CPU. The
    policies: random actions and a TensorDictModule (their outputs are not carried from step
    to step) and a plain function (everything carried, TorchRL's zero padding at resets)."""
    pol = {None: None, "plain": _plain_policy,
           "extra": TensorDictModule(_TwoOut(), ["sonar"], ["action", "loc"])}[policy]
    env = _wheeled()
    env.cuda_graph, env.rollout_chunk = True, 8
    env._use_graph = lambda: True
    env._capture = _stand_in_capture(env)
    ref = _generic(_wheeled())
    for call in range(2):
        torch.manual_seed(call)
        fast = env.rollout(steps, pol, break_when_any_done=False)
        assert ("_rollout_graph" in env.__dict__) == (steps > 9)
        torch.manual_seed(call)
        generic = ref.rollout(steps, pol, break_when_any_done=False)
        if steps > 17:
            assert int(generic["next", "done"].sum()) >= 24
        assert fast.names == generic.names == [None, "time"]
        _assert_same(fast, generic)
    chunk = env.__dict__["_rollout_graph"][2] if steps > 9 else None
    if chunk is not None:
        assert chunk.K == 8 and chunk.root["sonar"].shape == (9, 24, 7)
        assert ("action" in chunk.carried) == (policy == "plain")


def test_rollout_graph_only_where_it_applies():
    """Other rollouts (stopping at done, a callback, a given tensordict, no graph) take
    TorchRL's own loop."""
    env = _wheeled()
    env.cuda_graph = True
    env._use_graph = lambda: True
    ok = lambda **kw: env._graph_rollout_ok(40, kw.pop("callback", None), kw.pop("auto_reset", True),  # noqa: E731
                                            kw.pop("break_when_any_done", False), kw.pop("tensordict", None), kw)
    assert ok()
    assert not ok(break_when_any_done=None)
    assert not ok(callback=print)
    assert not ok(tensordict=env.reset())
    assert not ok(set_truncated=True)
    assert not ok(out=object())
    assert not env._graph_rollout_ok(5, None, True, False, None, {})  # shorter than a chunk + 2
    env.rollout_chunk = 0
    assert not ok()
    assert not WheeledEnv("p1_complex", num_envs=2, cuda_graph=True)._graph_rollout_ok(40, None, True, False, None, {})


def test_rollout_graph_cut_to_its_memory_budget():
    """A chunk cut to ``rollout_stage_bytes``; below two steps the rollout replays a graph a
    step; both give TorchRL's rollout."""
    for budget, chunked in ((2 * 24 * 200 * 5, True), (100, False)):
        env = _wheeled()
        env.cuda_graph, env.rollout_chunk, env.rollout_stage_bytes = True, 16, budget
        env._use_graph = lambda: True
        env._capture = _stand_in_capture(env)
        torch.manual_seed(0)
        fast = env.rollout(40, break_when_any_done=False)
        assert ("_rollout_graph" in env.__dict__) == chunked
        assert ("_step_graph" in env.__dict__) == (not chunked)
        if chunked:
            assert 2 <= env.__dict__["_rollout_graph"][2].K < 16
        ref = _generic(_wheeled())
        torch.manual_seed(0)
        _assert_same(fast, ref.rollout(40, break_when_any_done=False))


@pytest.mark.parametrize("per_field", [1, 2])
def test_soccer_rollout_graph_plumbing_on_cpu(per_field):
    """The soccer env through the rollout graph's plumbing (stand-in capture): TorchRL's
    rollout entry for entry, with goals and timeouts inside the chunks (its ``_reset`` gives
    ``steps`` 0 to every robot and resets a whole field, so TorchRL's masked where is kept)."""
    cfg = dataclasses.replace(SoccerConfig(), max_steps=13, robots_per_field=per_field)
    make = lambda: SoccerEnv(cfg, num_envs=16)  # noqa: E731
    env = make()
    assert not env._reset_gives_all
    env.cuda_graph, env.rollout_chunk = True, 8
    env._use_graph = lambda: True
    env._capture = _stand_in_capture(env)
    torch.manual_seed(0)
    fast = env.rollout(45, break_when_any_done=False)
    assert "_rollout_graph" in env.__dict__
    torch.manual_seed(0)
    generic = _generic(make()).rollout(45, break_when_any_done=False)
    assert int(generic["next", "done"].sum()) >= 16
    _assert_same(fast, generic)


@pytest.mark.gpu
@pytest.mark.parametrize("level", ["primitive", "behaviour"])
def test_soccer_cuda_graph_rollout_equals_launches(level):
    """On CUDA: the soccer rollout from graphs of ``rollout_chunk`` steps, a graph a step,
    launched and through TorchRL's own path, entry for entry."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    cfg = dataclasses.replace(SoccerConfig(), max_steps=13, behaviour_max_steps=5)
    outs = {}
    for mode in ("chunk", "graph", "launch", "generic"):
        env = SoccerEnv(cfg, num_envs=256, level=level, device="cuda", cuda_graph=mode in ("chunk", "graph"))
        env.rollout_chunk = 16 if mode == "chunk" else 0
        if mode == "generic":
            _generic(env)
        torch.manual_seed(0)
        outs[mode] = env.rollout(40, break_when_any_done=False)
        assert ("_rollout_graph" in env.__dict__) == (mode == "chunk")
    assert int(outs["generic"]["next", "done"].sum()) >= 256
    for mode in ("chunk", "graph", "launch"):
        _assert_same(outs[mode], outs["generic"])


def test_rollout_graph_capture_failure_falls_back_with_a_warning():
    """A policy that cannot be captured: a warning names the failure, the rollout goes on one
    graph a step (the stand-in capture here fails for the rollout graph only) and gives
    TorchRL's entries; the failure is remembered for that policy."""
    env = _wheeled()
    env.cuda_graph, env.rollout_chunk = True, 8
    env._use_graph = lambda: True
    stand_in = _stand_in_capture(env)

    def capture(fn):
        if fn.__name__ == "steps":
            raise RuntimeError("operation not permitted when stream is capturing")
        return stand_in(fn)

    env._capture = capture
    torch.manual_seed(0)
    with pytest.warns(RuntimeWarning, match="rollout graph: capturing 8 steps"):
        fast = env.rollout(40, break_when_any_done=False)
    assert env.__dict__["_rollout_graph"][2] is False and "_step_graph" in env.__dict__
    torch.manual_seed(0)
    _assert_same(fast, _generic(_wheeled()).rollout(40, break_when_any_done=False))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.rollout(20, break_when_any_done=False)  # no second try, no second warning
