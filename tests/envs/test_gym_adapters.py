"""The Gymnasium side of both simulators: registered ids, and actions checked before they run."""

import subprocess
import sys

import numpy as np
import pytest


def test_ids_registered_by_importing_fuzzyrl_envs_after_gymnasium():
    code = (
        "import gymnasium, fuzzyrl.envs, sys\n"
        "ids = [i for i in gymnasium.registry if i.startswith('fuzzyrl/')]\n"
        "assert sorted(ids) == ['fuzzyrl/Soccer-v0', 'fuzzyrl/Wheeled-v0'], ids\n"
        "assert not {'warp', 'torchrl'} & set(sys.modules), 'registration must stay light'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_module_prefixed_id_needs_no_import():
    code = (
        "import gymnasium\n"
        "env = gymnasium.make('fuzzyrl.envs:fuzzyrl/Wheeled-v0', map='p1_complex', max_steps=5)\n"
        "obs, _ = env.reset(seed=3)\n"
        "assert 'pose' in obs\n"
        "vec = gymnasium.make_vec('fuzzyrl/Wheeled-v0', num_envs=3, map='p1_complex')\n"
        "obs, _ = vec.reset(seed=1)\n"
        "assert obs['pose'].shape == (3, 3), obs['pose'].shape\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.fixture(scope="module")
def wheeled():
    from fuzzyrl.envs.wheeled.gym import WheeledVectorEnv

    env = WheeledVectorEnv("p1_complex", num_envs=4, max_steps=10)
    env.reset(seed=0)
    return env


@pytest.mark.parametrize(
    "action, match",
    [
        (np.zeros(8), r"expected shape \(4, 2\).*got \(8,\)"),
        (np.zeros((2, 4)), r"expected shape \(4, 2\).*got \(2, 4\)"),
        (np.zeros((4, 3)), r"got \(4, 3\)"),
        (np.array([[0.1, 0.1]] * 3 + [[np.nan, 0.0]]), r"must be finite, got nan for env 3"),
        (np.array([[0.1, np.inf]] * 4), r"must be finite, got inf for env 0"),
    ],
)
def test_wheeled_vector_env_refuses_bad_actions(wheeled, action, match):
    before = wheeled.sim.get_pose().clone()
    with pytest.raises(ValueError, match=match):
        wheeled.step(action)
    assert (wheeled.sim.get_pose() == before).all(), "a refused action must not move any robot"


def test_wheeled_speeds_past_the_limit_are_clipped(wheeled):
    vmax = wheeled.sim.model.robot.max_wheel_speed
    wheeled.reset(seed=0)
    a = wheeled.sim.get_pose().clone()
    wheeled.step(np.full((4, 2), 1e6, dtype=np.float32))
    fast = (wheeled.sim.get_pose()[:, :2] - a[:, :2]).norm(dim=1)
    wheeled.reset(seed=0)
    wheeled.step(np.full((4, 2), vmax, dtype=np.float32))
    limit = (wheeled.sim.get_pose()[:, :2] - a[:, :2]).norm(dim=1)
    assert np.allclose(fast.numpy(), limit.numpy(), atol=1e-6) and (limit > 0).all()


def test_wheeled_single_env_refuses_bad_action():
    from fuzzyrl.envs.wheeled.gym import WheeledGymEnv

    env = WheeledGymEnv("p1_complex", max_steps=5)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"expected shape \(1, 2\).*got \(3,\)"):
        env.step(np.zeros(3))
    env.step(np.zeros(2))


@pytest.mark.parametrize(
    "action, match",
    [
        (np.zeros(8, dtype=np.int64), r"expected shape \(4,\).*got \(8,\)"),
        (np.array([0, 1, 2, 99]), r"must be in \[0, \d+\), got \[99\]"),
        (np.array([0, -1, 0, 0]), r"got \[-1\]"),
        (np.array([0.0, 1.5, 0.0, 0.0]), r"expected integer commands"),
        (np.array([0.0, np.nan, 0.0, 0.0]), r"expected integer commands"),
    ],
)
def test_soccer_vector_env_refuses_bad_actions(action, match):
    from fuzzyrl.envs.legged.gym import discrete_actions

    with pytest.raises(ValueError, match=match):
        discrete_actions(action, 4, 8)


def test_soccer_vector_env_checks_actions_before_stepping():
    from fuzzyrl.envs.legged.gym import SoccerVectorEnv

    env = SoccerVectorEnv(num_envs=2, seed=0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"expected shape \(2,\)"):
        env.step(np.zeros(4, dtype=np.int64))
    obs, reward, term, trunc, _ = env.step(np.array([0.0, 1.0]))  # integral floats are commands
    assert reward.shape == (2,)


def test_ids_registered_when_gymnasium_is_imported_after_fuzzyrl_envs():
    code = (
        "import sys, fuzzyrl.envs\n"
        "assert 'gymnasium' not in sys.modules, 'import fuzzyrl.envs must not import gymnasium'\n"
        "import gymnasium\n"
        "assert 'fuzzyrl/Wheeled-v0' in gymnasium.registry and 'fuzzyrl/Soccer-v0' in gymnasium.registry\n"
        "import gymnasium.spaces\n"  # the hook is gone after the first import
        "assert not [f for f in sys.meta_path if type(f).__name__ == '_GymnasiumHook']\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_probing_for_gymnasium_does_not_use_up_the_hook():
    code = (
        "import importlib.util, sys, fuzzyrl.envs\n"
        "assert importlib.util.find_spec('gymnasium') is not None\n"  # what TorchRL does on import
        "assert 'gymnasium' not in sys.modules\n"
        "import gymnasium\n"
        "assert 'fuzzyrl/Wheeled-v0' in gymnasium.registry\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)



def test_soccer_env_takes_num_envs_and_the_old_num_fields_with_a_warning():
    from fuzzyrl.envs.legged import SoccerEnv
    from fuzzyrl.envs.legged.config import SoccerConfig

    assert SoccerEnv(num_envs=4).batch_size == (4,)
    two = SoccerConfig(robots_per_field=2)
    assert SoccerEnv(two, num_envs=6).sim.num_fields == 3
    with pytest.warns(FutureWarning, match="num_fields=F\\) is deprecated"):
        assert SoccerEnv(num_fields=3).batch_size == (3,)
    with pytest.raises(ValueError, match="num_envs: 5 must be a positive multiple of robots_per_field=2"):
        SoccerEnv(two, num_envs=5)
    with pytest.raises(ValueError, match="not both"):
        SoccerEnv(num_envs=2, num_fields=2)
