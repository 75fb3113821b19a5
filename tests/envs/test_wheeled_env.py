"""WheeledEnv (TorchRL) and WheeledVectorEnv / WheeledGymEnv (Gymnasium): checkers, resets, seeds."""

import json

import numpy as np
import pytest
import torch

from fuzzyrl.envs import WheeledEnv, WheeledGymEnv, WheeledVectorEnv
from fuzzyrl.envs.wheeled import MazeEscapeTask, get_map, save_map


@pytest.mark.parametrize(
    "kw",
    [
        dict(map="p1_complex", num_envs=6),
        dict(map="p4_room", num_envs=3, preset="p4"),
        dict(map=["hoffmann", "corridor_083"], num_envs=4, map_id=[0, 1, 0, 1]),
    ],
    ids=["p1", "p4", "two_maps"],
)
def test_check_env_specs(kw):
    from torchrl.envs.utils import check_env_specs

    env = WheeledEnv(**kw)
    check_env_specs(env)
    td = env.rollout(5, break_when_any_done=False)
    assert td.batch_size == torch.Size([kw["num_envs"], 5])
    assert td["next", "reward"].dtype == torch.float32 and td["next", "done"].dtype == torch.bool


def test_observation_keys_and_bounds():
    env = WheeledEnv("p1_complex", num_envs=2)
    td = env.reset()
    assert set(env.observation_spec.keys()) == {"sonar", "beacon", "bumper", "pose", "odometry"}
    assert td["sonar"].shape == (2, 7) and td["beacon"].shape == (2, 3)
    assert env.action_spec.space.high.max().item() == pytest.approx(0.3)
    env4 = WheeledEnv("p4_room", num_envs=1, preset="p4")
    assert env4.reset()["laser"].shape == (1, 177) and env4.reset()["ring"].shape == (1, 16)


def test_partial_reset_through_reset_key():
    # the old defaults (start="cycle", no jitter) stay reachable: robot i restarts at start i % 2
    env = WheeledEnv("p1_complex", num_envs=6, noise=False, start="cycle", jitter=(0.0, 0.0))
    env.reset()
    td = env.rand_step(env.reset())
    for _ in range(10):
        td = env.rand_step(td["next"].exclude("reward"))
    pose = env.sim.state.pose.clone()
    odo = env.sim.state.odometry.clone()
    mask = torch.tensor([True, False, False, True, False, False])
    # as in step_and_maybe_reset: the input carries the current data plus the "_reset" mask
    current = td["next"].exclude("reward")
    current["_reset"] = mask[:, None]
    out = env.reset(current)
    s = env.sim.state
    assert torch.equal(s.pose[~mask], pose[~mask]) and torch.equal(s.odometry[~mask], odo[~mask])
    starts = torch.tensor(get_map("p1_complex").start, dtype=torch.float32)
    assert torch.equal(s.pose[mask], starts[torch.tensor([0, 3]) % 2])
    assert torch.equal(out["pose"], s.pose) and not out["done"].any()


def test_rollout_autoresets_failed_robots_and_truncates():
    env = WheeledEnv("p1_tight", num_envs=16, max_steps=30, seed=1)
    policy_wheels = torch.tensor([0.3, 0.25])  # forward, veering right: soon hits a wall

    def policy(td):
        td["action"] = policy_wheels.expand(16, 2).clone()
        return td

    td = env.rollout(60, policy, break_when_any_done=False)
    term = td["next", "terminated"][..., 0]
    trunc = td["next", "truncated"][..., 0]
    assert bool(term.any())  # contacts end episodes (P1: collision = failure)
    assert bool((td["next", "reward"][..., 0][term] < -0.5).all())
    # an episode never runs past max_steps: truncated exactly at step 30 when nothing hit
    assert not bool((term & trunc).any())
    first_done = (term | trunc).float().argmax(dim=1)
    assert int(first_done.max()) <= 29
    assert int(env.sim.state.episode.min()) >= 2  # every robot was reset at least once


def test_from_a_map_file(tmp_path):
    path = save_map(get_map("hoffmann").with_goal(5.0, 3.0, 0.3), tmp_path / "h.json")
    env = WheeledEnv(str(path), num_envs=2, task=MazeEscapeTask(escape_bonus=5.0))
    assert env.sim.model.maps[0].goal == (5.0, 3.0, 0.3)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"name": "b", "segments": [[0, 0, 1]], "start": [[0, 0, 0]]}))
    from fuzzyrl.envs.wheeled import MapError

    with pytest.raises(MapError, match="segments"):
        WheeledEnv(str(bad), num_envs=1)


def test_seeding_makes_rollouts_reproducible():
    a = WheeledEnv("p1_complex", num_envs=4)
    b = WheeledEnv("p1_complex", num_envs=4)
    a.set_seed(11)
    b.set_seed(11)
    torch.manual_seed(0)
    ra = a.rollout(20, break_when_any_done=False)
    torch.manual_seed(0)
    rb = b.rollout(20, break_when_any_done=False)
    assert torch.equal(ra["next", "sonar"], rb["next", "sonar"]) and torch.equal(
        ra["next", "pose"], rb["next", "pose"]
    )


def test_trajectory_png(tmp_path):
    env = WheeledEnv("p1_complex", num_envs=4)
    td = env.rollout(30, break_when_any_done=False)
    p = env.save_trajectory_png(tmp_path / "traj.png", td, robots=[0, 2])
    assert p.stat().st_size > 10_000


# ---- Gymnasium ----------------------------------------------------------------------------------


@pytest.mark.filterwarnings("ignore:.*symmetric and normalized")
@pytest.mark.parametrize(
    "kw", [dict(map="p1_complex"), dict(map="p4_room", preset="p4")], ids=["p1", "p4"]
)
def test_gymnasium_env_checker(kw):
    from gymnasium.utils.env_checker import check_env

    check_env(WheeledGymEnv(**kw), skip_render_check=True)


def test_vector_env_spaces_and_next_step_autoreset():
    from gymnasium.vector import AutoresetMode

    env = WheeledVectorEnv("p1_complex", num_envs=5, max_steps=4, seed=0, start="cycle", jitter=(0, 0))
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, info = env.reset(seed=2)
    assert env.observation_space.contains(obs)
    for _ in range(4):
        obs, rew, term, trunc, info = env.step(np.full((5, 2), 0.1, np.float32))
        assert env.observation_space.contains(obs) and rew.shape == (5,)
    assert trunc.all() and not term.any()  # the 4th step truncates every episode
    assert float(obs["odometry"][0, 0]) == pytest.approx(0.04, abs=2e-3)
    # next step: the action is ignored, the sub-envs restart, reward 0 and flags False
    obs, rew, term, trunc, info = env.step(np.full((5, 2), 0.3, np.float32))
    assert not term.any() and not trunc.any() and (rew == 0).all()
    assert (obs["odometry"] == 0).all()
    starts = get_map("p1_complex").start
    np.testing.assert_allclose(obs["pose"], starts[np.arange(5) % 2], atol=1e-6)
    obs, rew, *_ = env.step(np.full((5, 2), 0.3, np.float32))
    assert (rew > 0).all()  # and then it runs again


def test_vector_env_reset_mask_and_seed():
    env = WheeledVectorEnv("p1_complex", num_envs=4)
    env.reset(seed=7)
    for _ in range(5):
        env.step(np.full((4, 2), 0.2, np.float32))
    before = env.sim.state.pose.clone()
    mask = np.array([False, True, False, False])
    obs, _ = env.reset(options={"reset_mask": mask})
    after = env.sim.state.pose
    assert torch.equal(after[~torch.as_tensor(mask)], before[~torch.as_tensor(mask)])
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.array([1, 0, 0, 0])})

    def episode(seed):
        e = WheeledVectorEnv("p1_complex", num_envs=3)
        out = [e.reset(seed=seed)[0]["sonar"]]
        for t in range(6):
            out.append(e.step(np.full((3, 2), 0.05 * t, np.float32))[0]["sonar"])
        return np.stack(out)

    np.testing.assert_array_equal(episode(5), episode(5))
    assert not np.array_equal(episode(5), episode(6))


def test_vector_env_works_with_gymnasium_wrappers():
    import gymnasium as gym

    env = gym.wrappers.vector.RecordEpisodeStatistics(
        WheeledVectorEnv("p1_complex", num_envs=3, max_steps=3)
    )
    env.reset(seed=0)
    infos = [env.step(np.zeros((3, 2), np.float32))[-1] for _ in range(3)]
    assert "episode" in infos[-1] and infos[-1]["episode"]["l"].tolist() == [3, 3, 3]


def test_readme_example(tmp_path):
    # the 10-line example the README shows
    from fuzzyrl.envs import WheeledEnv

    env = WheeledEnv("p1_complex", num_envs=8, seed=0)
    rollout = env.rollout(200, break_when_any_done=False)  # random wheel speeds
    print(rollout["next", "sonar"].shape)  # [8, 200, 7] metres
    env.save_trajectory_png(tmp_path / "p1_random.png", rollout, robots=4)
    assert rollout["next", "sonar"].shape == (8, 200, 7) and (tmp_path / "p1_random.png").is_file()


@pytest.mark.parametrize("preset", ["p1", "p4"])
def test_rand_action_is_the_spec_sampler(preset):
    """``rand_action``'s shortcut draws the numbers of the action spec's own sampler, into a
    new entry, and in place into a given one while the rollout graph's views are on."""
    env = WheeledEnv("p1_complex" if preset == "p1" else "p4_room", num_envs=64, preset=preset)
    torch.manual_seed(3)
    want = env.action_spec.rand()
    torch.manual_seed(3)
    assert torch.equal(env.rand_action()["action"], want)
    td = env.reset()
    buf = torch.zeros_like(want)
    td.set("action", buf)
    torch.manual_seed(3)
    with env._state_views(True):
        env.rand_action(td)
    assert td.get("action") is buf and torch.equal(buf, want)


@pytest.mark.parametrize("w", [1.0, 0.0, -0.0, 10.0, -1.0, 0.1, 3.0e38, float("inf"), float("-inf"), float("nan")])
def test_task_weights_in_one_kernel_equal_the_product(w):
    """The tasks' ``weight * flag.float()`` as one ``where``: the same float32 bits (signed
    zeros, infinities, NaN) for every weight."""
    from fuzzyrl.envs.wheeled.tasks import _weighted

    flag = torch.rand(512, generator=torch.Generator().manual_seed(0)) < 0.5
    got, want = _weighted(flag, w), w * flag.float()
    assert got.dtype == want.dtype == torch.float32
    assert torch.equal(got.view(torch.int32), want.view(torch.int32))
