"""The envs' RL defaults (#14): random jittered starts, staggered step counters, the flat
``"observation"`` key, ``[N, 1]`` trailing dims and realistic bounds, for WheeledEnv / SoccerEnv
and their Gymnasium adapters."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from fuzzyrl.envs import WheeledEnv, WheeledGymEnv, WheeledVectorEnv
from fuzzyrl.envs.wheeled import get_map


def _still(td):
    td["action"] = torch.zeros(td.batch_size[0], 2)  # stand still: no contact, no escape
    return td


# ---- starts ---------------------------------------------------------------------------------


def test_default_starts_are_not_copies_of_two_robots():
    env = WheeledEnv("p1_complex", num_envs=64, noise=False)
    pose = env.reset()["pose"]
    assert torch.unique(pose, dim=0).shape[0] == 64  # every robot its own start (jitter)
    starts = torch.tensor(get_map("p1_complex").start, dtype=torch.float32)
    nearest = torch.cdist(pose[:, :2], starts[:, :2]).argmin(1)
    assert set(nearest.tolist()) == {0, 1}  # both start poses drawn ...
    assert 10 < int((nearest == 0).sum()) < 54  # ... at random, not i % 2
    assert not torch.equal(nearest, torch.arange(64) % 2)
    assert float((pose[:, :2] - starts[nearest, :2]).norm(dim=1).max()) < 0.05 * 6  # jitter 5 cm
    # the old behaviour: two copies of one robot
    old = WheeledEnv("p1_complex", num_envs=64, noise=False, start="cycle", jitter=(0.0, 0.0))
    assert torch.unique(old.reset()["pose"], dim=0).shape[0] == 2


def test_default_starts_diverge_without_noise():
    # noise-free robots with the same policy: the old defaults give 2 distinct trajectories
    def finals(**kw):
        env = WheeledEnv("p1_complex", num_envs=16, noise=False, max_steps=1000, **kw)
        td = env.rollout(30, lambda td: td.set("action", torch.full((16, 2), 0.2)), break_when_any_done=False)
        return td["next", "pose"][:, -1]

    assert torch.unique(finals(start="cycle", jitter=(0.0, 0.0)), dim=0).shape[0] == 2
    assert torch.unique(finals(), dim=0).shape[0] == 16


def test_starts_are_seeded_and_batch_invariant():
    def starts(n, seed, **kw):
        env = WheeledEnv("p1_complex", num_envs=n, seed=seed, stagger=True, max_steps=100, **kw)
        env.reset()
        return env.sim.state.pose.clone(), env.sim.state.step.clone()

    p8, s8 = starts(8, 3)
    p64, s64 = starts(64, 3)
    assert torch.equal(p8, p64[:8]) and torch.equal(s8, s64[:8])  # robot i alone or among 64
    p8b, s8b = starts(8, 3)
    assert torch.equal(p8, p8b) and torch.equal(s8, s8b)  # same seed, same starts
    p8c, s8c = starts(8, 4)
    assert not torch.equal(p8, p8c) and not torch.equal(s8, s8c)
    # set_seed restarts the keyed draws: whatever ran before, the next reset is the same
    def reseeded(before):
        env = WheeledEnv("p1_complex", num_envs=8, seed=0, stagger=True, max_steps=100)
        if before:
            env.rollout(before, break_when_any_done=False)
        env.set_seed(3)
        env.reset()
        return env.sim.state.pose.clone(), env.sim.state.step.clone()

    (pa, sa), (pb, sb) = reseeded(0), reseeded(7)
    assert torch.equal(pa, pb) and torch.equal(sa, sb)


# ---- staggered step counters ------------------------------------------------------------------


def test_stagger_spreads_truncations():
    T = 20
    env = WheeledEnv("p1_complex", num_envs=32, noise=False, max_steps=T, stagger=True)
    td = env.rollout(2 * T, _still, break_when_any_done=False)
    trunc = td["next", "truncated"][..., 0]
    assert not bool(td["next", "terminated"].any())
    first = trunc.float().argmax(1)  # step index of each robot's first truncation
    assert bool(trunc.any(1).all())
    assert len(set(first.tolist())) >= 10 and int(first.min()) < T // 2  # not in lockstep
    # after a reset through "_reset" the counter starts at 0: the second episode is T long
    second = [int(torch.nonzero(row)[1]) - int(torch.nonzero(row)[0]) for row in trunc]
    assert set(second) == {T}
    # without stagger every robot truncates at step T
    env = WheeledEnv("p1_complex", num_envs=32, noise=False, max_steps=T)
    trunc = env.rollout(T, _still, break_when_any_done=False)["next", "truncated"][..., 0]
    assert bool(trunc[:, -1].all()) and not bool(trunc[:, :-1].any())


def test_stagger_in_the_gymnasium_vector_env():
    T = 10
    env = WheeledVectorEnv("p1_complex", num_envs=16, noise=False, max_steps=T, stagger=True)
    env.reset(seed=0)
    first = np.full(16, -1)
    for t in range(T):
        _, _, term, trunc, _ = env.step(np.zeros((16, 2), np.float32))
        first[(first < 0) & trunc] = t
    assert (first >= 0).all() and len(set(first.tolist())) >= 5


# ---- the flat observation ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "kw", [dict(map="p1_complex"), dict(map="p4_room", preset="p4")], ids=["p1", "p4"]
)
def test_flat_observation_is_the_concatenation_within_its_spec(kw):
    from torchrl.envs.utils import check_env_specs

    env = WheeledEnv(num_envs=6, flat_observation=True, max_steps=25, **kw)
    check_env_specs(env)
    td = env.rollout(40, break_when_any_done=False)  # random actions: contacts, resets
    cols = env.observation_columns()
    keys = [k for k in cols]
    assert keys == [k for k in env.observation_spec.keys() if k != "observation"]
    D = next(reversed(cols.values())).stop
    for part in (td, td["next"]):
        flat = part["observation"]
        assert flat.dtype == torch.float32 and flat.shape == (6, 40, D)
        want = torch.cat([part[k].reshape(6, 40, -1).float() for k in keys], -1)
        assert torch.equal(flat, want)
        for k in keys:
            assert torch.equal(flat[..., cols[k]], part[k].reshape(6, 40, -1).float())
        assert env.observation_spec["observation"].is_in(flat[:, 0])
        spec = env.observation_spec["observation"].space
        assert bool(((flat >= spec.low[0]) & (flat <= spec.high[0])).all())
    if kw["map"] == "p1_complex":
        assert cols == {"sonar": slice(0, 7), "beacon": slice(7, 10), "bumper": slice(10, 11),
                        "pose": slice(11, 14), "odometry": slice(14, 15)}
    # off by default
    assert "observation" not in WheeledEnv(num_envs=2, **kw).observation_spec.keys()


@pytest.mark.filterwarnings("ignore:.*symmetric and normalized")
def test_flat_observation_in_the_gymnasium_adapters():
    from gymnasium.utils.env_checker import check_env

    check_env(WheeledGymEnv("p1_complex", flat_observation=True), skip_render_check=True)
    env = WheeledVectorEnv("p1_complex", num_envs=3, flat_observation=True, max_steps=5)
    obs, _ = env.reset(seed=1)
    cols = env.observation_columns()
    assert obs["observation"].shape == (3, 15) and obs["observation"].dtype == np.float32
    for _ in range(6):
        obs, *_ = env.step(np.full((3, 2), 0.3, np.float32))
        assert env.observation_space.contains(obs)
        np.testing.assert_array_equal(obs["observation"][:, cols["sonar"]], obs["sonar"])
        np.testing.assert_array_equal(obs["observation"][:, cols["bumper"]], obs["bumper"].astype(np.float32))


def test_soccer_flat_observation_and_trailing_dims():
    from torchrl.envs.utils import check_env_specs

    from fuzzyrl.envs import SoccerEnv
    from fuzzyrl.envs.legged import p2_config

    for monitor, D in ((True, 47), (False, 40)):
        env = SoccerEnv(p2_config(), num_envs=4, level="behaviour", flat_observation=True, monitor=monitor)
        check_env_specs(env)
        td = env.rollout(6, break_when_any_done=False)
        cols = env.observation_columns()
        keys = list(cols)
        assert td["next", "feature_state"].shape == (4, 6, 1) and td["feature_state"].dtype == torch.int64
        for k in keys:  # every key has a trailing dim
            assert td["next", k].dim() >= 3, k
        flat = td["next", "observation"]
        assert flat.shape == (4, 6, D) and next(reversed(cols.values())).stop == D
        assert torch.equal(flat, torch.cat([td["next", k].reshape(4, 6, -1).float() for k in keys], -1))
        assert torch.equal(flat[..., cols["feature_state"]], td["next", "feature_state"].float())
        lo, hi = (b[0] for b in (env.observation_spec["observation"].space.low,
                                 env.observation_spec["observation"].space.high))
        assert bool(((flat >= lo) & (flat <= hi)).all())


def test_soccer_gymnasium_feature_state_has_a_trailing_dim():
    from gymnasium import spaces

    from fuzzyrl.envs.legged import p0_config
    from fuzzyrl.envs.legged.gym import SoccerGymEnv, SoccerVectorEnv

    vec = SoccerVectorEnv(4, config=p0_config(), seed=0, flat_observation=True)
    assert isinstance(vec.single_observation_space["feature_state"], spaces.MultiDiscrete)
    obs, _ = vec.reset(seed=0)
    assert obs["feature_state"].shape == (4, 1) and obs["observation"].shape == (4, 47)
    for _ in range(3):
        obs, *_ = vec.step(np.zeros(4, np.int64))
        assert vec.observation_space.contains(obs)
        assert (obs["observation"][:, vec.observation_columns()["feature_state"]] == obs["feature_state"]).all()
    one = SoccerGymEnv(config=p0_config(), seed=0)
    o, _ = one.reset(seed=0)
    assert o["feature_state"].shape == (1,) and one.observation_space.contains(o)


# ---- bounds -----------------------------------------------------------------------------------


def test_bounds_are_the_worlds_not_1e6():
    env = WheeledEnv("p1_complex", num_envs=2, max_steps=1000, flat_observation=True)
    high = env.observation_spec["observation"].space.high[0]  # the rows' bounds, concatenated
    cols = env.observation_columns()
    b = get_map("p1_complex").bounds(1.0)
    diag = math.hypot(b[2] - b[0], b[3] - b[1])
    assert float(high[cols["beacon"]][1]) == pytest.approx(diag) and diag < 16
    assert high[cols["pose"]].tolist() == pytest.approx([b[2], b[3], math.pi])
    # the Gymnasium spaces carry the same bounds
    gym_high = WheeledVectorEnv("p1_complex", num_envs=1).single_observation_space["beacon"].high
    assert float(gym_high[1]) == pytest.approx(diag)
    # 1000 steps at the wheel limit 0.3 m/s plus the noise's tail, dt 0.1 s: about 34 m
    odo = float(env.observation_spec["odometry"].space.high[0, 0])  # hard: a Bounded spec
    assert 30.0 < odo < 36.0
    assert float(WheeledEnv("p1_complex", num_envs=1, noise=False).observation_spec["odometry"].space.high) == (
        pytest.approx(30.0, rel=1e-3))

    from fuzzyrl.envs.legged import p0_config
    from fuzzyrl.envs.legged.spaces import observation_keys

    rows = {r.key: r for r in observation_keys(p0_config())}
    assert rows["local_map"].bounds()[1][0, 1] < 10.0  # 2 x the diagonal of P0's 3.4 m x 2.2 m box
    assert rows["monitor"].bounds()[1].tolist()[:2] == pytest.approx([1.7, 1.0])
    assert rows["steps"].bounds()[1][0] == p0_config().behaviour_max_steps


@pytest.mark.parametrize("name", ["p1_complex", "p1_tight", "hoffmann", "corridor_083"])
def test_rollouts_stay_inside_the_bounds(name):
    # random wheel speeds for 150 steps, done robots restarting: every observation in its Box
    env = WheeledVectorEnv(name, num_envs=32, max_steps=60, flat_observation=True)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(150):
        obs, *_ = env.step(rng.uniform(-0.3, 0.3, (32, 2)).astype(np.float32))
        assert env.observation_space.contains(obs)
    # driving straight at full speed for a whole episode stays within the odometry bound
    env = WheeledEnv(name, num_envs=8, max_steps=60, flat_observation=True)
    td = env.rollout(60, lambda td: td.set("action", torch.full((8, 2), 0.3)), break_when_any_done=False)
    assert env.observation_spec["observation"].is_in(td["next", "observation"][:, -1])


def test_flat_observation_only(tmp_path):
    from torchrl.envs.utils import check_env_specs

    from fuzzyrl.envs import SoccerEnv
    from fuzzyrl.envs.legged import p0_config
    from fuzzyrl.envs.legged.gym import SoccerVectorEnv

    both = WheeledEnv("p1_complex", num_envs=4, flat_observation=True)
    only = WheeledEnv("p1_complex", num_envs=4, flat_observation="only")
    assert set(only.observation_spec.keys()) == {"observation"}
    torch.manual_seed(0)
    a = both.rollout(8, break_when_any_done=False)
    torch.manual_seed(0)
    b = only.rollout(8, break_when_any_done=False)
    assert torch.equal(a["next", "observation"], b["next", "observation"]) and ("next", "pose") not in b.keys(True)
    check_env_specs(only)
    assert only.save_trajectory_png(tmp_path / "t.png", b, robots=2).stat().st_size > 10_000
    vec = WheeledVectorEnv("p1_complex", num_envs=2, flat_observation="only")
    obs, _ = vec.reset(seed=0)
    assert list(obs) == ["observation"] and vec.observation_space.contains(obs)
    soccer = SoccerEnv(p0_config(), num_envs=2, flat_observation="only")
    check_env_specs(soccer)
    assert set(soccer.observation_spec.keys()) == {"observation"}
    obs, _ = SoccerVectorEnv(2, config=p0_config(), flat_observation="only").reset(seed=0)
    assert list(obs) == ["observation"] and obs["observation"].shape == (2, 47)
    for bad in ("yes", 1.0, None):
        with pytest.raises(ValueError, match="flat_observation"):
            WheeledEnv("p1_complex", num_envs=1, flat_observation=bad)
