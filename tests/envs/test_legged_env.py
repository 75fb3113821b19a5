"""SoccerEnv (TorchRL), the Gymnasium adapters, determinism, batch invariance, partial resets,
parity with the torch / NumPy reference steps, rendering, configs, CUDA."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
import torch

from fuzzyrl.config import ConfigError
from fuzzyrl.envs.legged import BEHAVIOURS, COMMANDS, SoccerSim, p0_config, p2_config, preset
from fuzzyrl.envs.legged.config import RobotConfig

cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")


def test_import_fuzzyrl_stays_light():
    code = (
        "import sys, fuzzyrl, fuzzyrl.envs, fuzzyrl.envs.legged\n"
        "from fuzzyrl.envs.legged import SoccerConfig, p2_config\n"
        "bad = [m for m in ('warp', 'torchrl', 'matplotlib', 'gymnasium') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("level", ["primitive", "behaviour"])
@pytest.mark.parametrize("monitor", [True, False])
def test_check_env_specs(level, monitor):
    from torchrl.envs.utils import check_env_specs

    from fuzzyrl.envs import SoccerEnv

    env = SoccerEnv(p2_config(), num_envs=4, level=level, start="play2", monitor=monitor)
    check_env_specs(env)
    td = env.rollout(7, break_when_any_done=False)
    assert td["next", "local_map"].shape == (4, 7, 9, 4)
    assert td["next", "feature_state"].shape == (4, 7, 1)  # [N, T, 1]: a trailing dim like every key
    assert ("next", "monitor") in td.keys(True) if monitor else ("next", "monitor") not in td.keys(True)
    steps = td["next", "steps"]
    if level == "primitive":
        assert bool((steps == 1).all())
    else:  # a behaviour lasts from one primitive step up to its limit
        assert bool((steps >= 1).all()) and bool((steps <= env.sim.config.behaviour_max_steps).all())


def test_partial_reset_only_touches_the_masked_fields():
    from fuzzyrl.envs import SoccerEnv

    env = SoccerEnv(p0_config(), num_envs=6, start="random")
    td = env.reset()
    for _ in range(5):
        td = env.step(td.set("action", env.action_spec.rand()))["next"]
    before = env.sim.get_state()
    t_before = env.sim.t.clone()
    mask = torch.zeros(6, 1, dtype=torch.bool)
    mask[2] = True
    out = env.reset(td.clone().set("_reset", mask))
    after = env.sim.get_state()
    keep = torch.arange(6) != 2
    assert torch.equal(after["robot_pose"][keep], before["robot_pose"][keep])
    assert torch.equal(env.sim.t[keep], t_before[keep]) and env.sim.t[2].item() == 0
    assert not torch.equal(after["robot_pose"][2], before["robot_pose"][2])
    assert torch.equal(out["local_map"][keep], td["local_map"][keep])  # kept, not re-observed


def test_rollouts_are_deterministic_and_seeded():
    from fuzzyrl.envs import SoccerEnv

    def roll(seed):
        env = SoccerEnv(p0_config(), num_envs=8, seed=seed)
        torch.manual_seed(0)  # TorchRL's random actions
        return env.rollout(40, break_when_any_done=False)

    a, b, c = roll(3), roll(3), roll(4)
    for key in (("next", "local_map"), ("next", "monitor"), ("next", "reward")):
        assert torch.equal(a[key], b[key])
        assert not torch.equal(a[key], c[key])


def test_noise_is_batch_size_invariant():
    cfg = p0_config()
    small, big = SoccerSim(cfg, num_fields=8), SoccerSim(cfg, num_fields=64)
    small.reset(start="random")
    big.reset(start="random")
    gen = torch.Generator().manual_seed(0)
    for _ in range(50):
        c = torch.randint(0, len(COMMANDS), (64,), generator=gen)
        small.step(c[:8])
        big.step(c)
    for name in ("pose", "ball_pos", "lmap", "feature", "reward"):
        assert torch.equal(getattr(small.state, name), getattr(big.state, name)[:8]), name


def test_set_seed_restarts_like_a_fresh_sim():
    cfg = p0_config()
    a = SoccerSim(cfg, num_fields=4)
    for _ in range(3):
        a.reset()
        a.step(torch.zeros(4, dtype=torch.long))
    a.set_seed(cfg.seed)
    a.reset()
    b = SoccerSim(cfg, num_fields=4)
    assert torch.equal(a.state.pose, b.state.pose) and torch.equal(a.state.lmap, b.state.lmap)


def test_behaviour_step_equals_the_loop_of_primitive_steps():
    # the fused behaviour-level kernel against act() + step() in Python, noise on
    cfg = p2_config()
    a, b = SoccerSim(cfg, num_fields=16), SoccerSim(cfg, num_fields=16)
    a.reset(start="play5")
    b.reset(start="play5")
    beh = torch.tensor([BEHAVIOURS.index(n) for n in ("find_ball", "chase_ball", "align_with_goal", "dribble_ball")] * 4)
    for _ in range(3):
        steps = a.step_behaviour(beh).clone()
        b.start_behaviour()
        total = torch.zeros(16)
        f0 = b.feature_state.clone()
        for k in range(int(steps.max())):
            live = (b.feature_state == f0) & ~b.terminated() & (k < cfg.behaviour_max_steps)
            b.act(beh)
            snap = b.snapshot()
            b.step()
            # fields whose behaviour ended are frozen in the fused kernel: undo their step
            for f in dataclasses.fields(b.state):
                if f.name in ("cmd", "head_cmd", "beh_steps", "feat0"):
                    continue
                cur, old = getattr(b.state, f.name), getattr(snap, f.name)
                m = live.view(-1, *([1] * (cur.ndim - 1)))
                cur.copy_(torch.where(m, cur, old))
            total += torch.where(live, b.reward, torch.zeros(16))
        assert torch.equal(a.state.pose, b.state.pose)
        assert torch.equal(a.state.lmap, b.state.lmap)
        assert torch.allclose(a.behaviour_reward, total, atol=1e-5)
        assert torch.equal(a.t, b.t)


def test_parity_with_the_torch_and_numpy_reference_steps():
    from oracles.legged_reference import NumpySoccer, TorchSoccer

    n = 256
    sim = SoccerSim(p0_config(noise=False), num_fields=n)
    sim.reset(start="random")
    gen = torch.Generator().manual_seed(1)
    sim.set_state(ball_vel=torch.randn(n, 2, generator=gen) * 1.5, clear_map=False)  # bounces too
    for _ in range(20):
        sim.step(torch.randint(0, len(COMMANDS), (n,), generator=gen))
    for _ in range(5):
        ref, npy = TorchSoccer.from_sim(sim), NumpySoccer.from_sim(sim)
        c = torch.randint(0, len(COMMANDS), (n,), generator=gen)
        sim.step(c)
        ref.step(c)
        npy.step(c.numpy())
        for other in (ref.state_dict(), npy.state_dict()):
            for key in ("pose", "ball_pos", "ball_vel", "monitor", "reward"):
                w, o = getattr(sim.state, key).float(), other[key].float()
                if key == "pose":
                    d = (w - o).abs()
                    d[:, 2] = torch.remainder(d[:, 2] + np.pi, 2 * np.pi) - np.pi
                    assert d.abs().max().item() < 2e-5, key
                else:
                    assert torch.allclose(w, o, atol=2e-5), key
            lw, lo = sim.state.lmap, other["lmap"].float()
            db = (lw[..., 0] - lo[..., 0]).abs()
            assert torch.minimum(db, 2 * np.pi - db).max().item() < 2e-5  # bearing (fast atan2)
            assert torch.allclose(lw[..., 1], lo[..., 1], atol=2e-5)
            assert torch.allclose(lw[..., 2], lo[..., 2], rtol=1e-4)
            assert torch.equal(lw[..., 3] > 0, lo[..., 3] > 0)
            assert torch.equal(sim.state.feature.long(), other["feature"].long())


def test_gymnasium_single_env_passes_check_env():
    from gymnasium.utils.env_checker import check_env

    from fuzzyrl.envs.legged.gym import SoccerGymEnv

    for level in ("primitive", "behaviour"):
        check_env(SoccerGymEnv(level=level, start="play1"), skip_render_check=True)


def test_gymnasium_vector_env_next_step_autoreset_and_reset_mask():
    import gymnasium

    from fuzzyrl.envs.legged.gym import SoccerVectorEnv

    env = SoccerVectorEnv(4, config=p0_config(noise=False), start="play1", seed=0)
    assert env.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    # put robot 1's ball into the goal: that step terminates, the next one resets robot 1 only
    env.sim.set_state(ball_pos=torch.tensor([[1.0, 0.0], [1.6, 0.0], [1.0, 0.0], [1.0, 0.0]]), mask=torch.tensor([False, True, False, False]))
    stand = np.full(4, COMMANDS.index("stand"))
    obs, rew, term, trunc, _ = env.step(stand)
    assert term.tolist() == [False, True, False, False] and rew[1] > 5  # the goal reward
    t_before = env.sim.t.clone()
    obs, rew, term, trunc, _ = env.step(stand)
    assert term.tolist() == [False] * 4 and rew[1] == 0.0 and obs["steps"][1, 0] == 0
    assert env.sim.t[1].item() == 0 and env.sim.t[0].item() == t_before[0].item() + 1
    ep0, t0 = env.sim.state.episode.clone(), env.sim.t.clone()
    env.reset(options={"reset_mask": np.array([False, False, True, False])})
    assert (env.sim.state.episode - ep0).tolist() == [0, 0, 1, 0]
    assert env.sim.t[2].item() == 0 and env.sim.t[3].item() == t0[3].item()
    assert env.observation_space.contains(obs) and env.action_space.contains(stand)


def test_trajectory_png(tmp_path):
    from fuzzyrl.envs.legged import AttackerFSM, save_trajectory_png

    sim = SoccerSim(p0_config(), num_fields=3)
    sim.reset(start="p0")
    out = AttackerFSM(sim).run(max_steps=150, record=True)
    path = save_trajectory_png(tmp_path / "fsm.png", sim.config, out["robot"], out["ball"], title="P0 attacker", labels=["a", "b", "c"])
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_presets_and_config_errors():
    assert (preset("p0").field.length, preset("p0").field.width) == (3.0, 2.0)
    assert (preset("p2").field.length, preset("p2").field.width) == (4.0, 3.0)
    with pytest.raises(ConfigError, match="preset"):
        preset("p9")
    with pytest.raises(ConfigError, match=r"robot.step_table: needs 18 rows"):
        RobotConfig(step_table=[[0.0, 0.0, 0.0]])
    with pytest.raises(ConfigError, match=r"robot.delay: 9 is not in \[0, 8\]"):
        RobotConfig(delay=9)
    with pytest.raises(ValueError, match="num_fields"):
        SoccerSim(p0_config(), num_fields=0)


def test_snapshot_restore_replays_exactly():
    sim = SoccerSim(p0_config(), num_fields=8)
    cmds = torch.randint(0, len(COMMANDS), (10, 8))
    snap = sim.snapshot()
    for c in cmds:
        sim.step(c)
    first = sim.state.clone()
    sim.restore(snap)
    for c in cmds:
        sim.step(c)
    assert torch.equal(sim.state.pose, first.pose) and torch.equal(sim.state.lmap, first.lmap)


@pytest.mark.gpu
@cuda
def test_cuda_matches_cpu_with_keyed_noise():
    cfg = p0_config()
    cpu, gpu = SoccerSim(cfg, num_fields=256), SoccerSim(cfg, num_fields=256, device="cuda")
    cpu.reset(start="random")
    gpu.reset(start="random")
    gen = torch.Generator().manual_seed(0)
    for _ in range(20):
        c = torch.randint(0, len(COMMANDS), (256,), generator=gen)
        cpu.step(c)
        gpu.step(c.cuda())
    torch.cuda.synchronize()
    assert torch.allclose(cpu.state.pose, gpu.state.pose.cpu(), atol=1e-3)
    assert torch.equal(cpu.state.feature, gpu.state.feature.cpu()) or (cpu.state.feature != gpu.state.feature.cpu()).float().mean() < 0.02


@pytest.mark.gpu
@cuda
def test_cuda_env_specs():
    from torchrl.envs.utils import check_env_specs

    from fuzzyrl.envs import SoccerEnv

    check_env_specs(SoccerEnv(num_envs=8, device="cuda"))
    check_env_specs(SoccerEnv(num_envs=8, device="cuda", level="behaviour"))


def test_two_robots_per_field_play_one_against_one():
    from torchrl.envs.utils import check_env_specs

    from fuzzyrl.envs import SoccerEnv
    from fuzzyrl.envs.legged import AttackerFSM

    check_env_specs(SoccerEnv(p2_config(robots_per_field=2), num_envs=6))
    sim = SoccerSim(p2_config(robots_per_field=2), num_fields=32, attack=[1, -1] * 32)
    sim.reset(start="random")
    out = AttackerFSM(sim).run(max_steps=2000)
    goal = sim.goal_for_robot().view(32, 2)
    assert (goal[:, 0] == -goal[:, 1]).all()  # one side's goal is the other's own goal
    assert (goal != 0).float().mean().item() >= 0.9
    assert torch.equal(out["scored"].view(32, 2), goal > 0)
