"""fuzzyrl.policies: a TabularQ learner driven through TorchRL's GymEnv (CliffWalking) gives
the same Q-table as the plain per-step reference on the same random stream; keyed exploration
is batch-size independent; bad specs are refused."""

import pytest
import torch
from oracles.td_reference import run_cliffwalking
from tensordict import TensorDict
from torchrl.data import Categorical, OneHot
from torchrl.envs import GymEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from fuzzyrl.policies import KeyedEGreedyModule, make_q_policy
from fuzzyrl.rng import KeyedRNG
from fuzzyrl.tabular_q import TabularQ
from fuzzyrl.td import is_greedy

EPISODES, MAX_STEPS = 4, 100
ALPHA, GAMMA, LAM, EPS, SEED = 0.1, 0.9, 0.9, 0.1, 3


def _torchrl_cliffwalking(watkins: bool):
    """On-line Q(lambda) through TorchRL: policy(td) -> env.step(td) -> learner.update."""
    env = GymEnv("CliffWalking-v1", categorical_action_encoding=True)
    S, A = env.observation_spec["observation"].space.n, env.action_spec.space.n
    learner = TabularQ(1, S, A, alpha=ALPHA, gamma=GAMMA, lam=LAM, watkins=watkins,
                       dtype=torch.float64)  # fmt: skip
    policy = make_q_policy(learner, env.action_spec, eps=EPS, rng=KeyedRNG(SEED, torch.arange(1)))
    log = []
    for _ in range(EPISODES):
        td = env.reset()
        learner.reset_traces()
        for t in range(MAX_STEPS):
            td = policy(td)
            greedy = is_greedy(td["action_value"], td["action"]).view(1)
            td = env.step(td)
            s, a = td["observation"].view(1), td["action"].view(1)
            r, s1 = td["next", "reward"].view(1), td["next", "observation"].view(1)
            term = td["next", "terminated"].view(1)
            trunc = torch.tensor([t == MAX_STEPS - 1]) & ~term
            learner.update(s, a, r, s1, term, truncated=trunc, greedy_taken=greedy)
            log.append((s.item(), a.item(), r.item(), s1.item()))
            if term.item():
                break
            td = step_mdp(td)
    return env, learner, policy, log


@pytest.mark.parametrize("watkins", [False, True], ids=["naive", "watkins"])
def test_cliffwalking_torchrl_equals_reference(watkins):
    env, learner, policy, log = _torchrl_cliffwalking(watkins)
    draws = KeyedRNG(SEED, torch.arange(1))

    def uniforms():
        u = draws.uniform((2,))[0]
        return u[0].item(), u[1].item()

    ref, ref_log = run_cliffwalking(EPISODES, MAX_STEPS, ALPHA, GAMMA, LAM, EPS, uniforms, watkins)
    assert log == ref_log  # the same episode stream, step for step
    assert len(log) > 2 * EPISODES and any(r == -100.0 for _, _, r, _ in log)  # cliff falls
    assert torch.equal(learner.q[0], torch.tensor(ref.Q, dtype=torch.float64))
    assert learner.q.abs().sum() > 10.0
    # the learnt greedy policy runs unchanged in env.rollout (DETERMINISTIC: no exploration)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        roll = env.rollout(20, policy, break_when_any_done=True)
    s = 36  # CliffWalking's start
    for step in range(roll.shape[0]):
        assert roll[step]["observation"].item() == s
        assert roll[step]["action"].item() == ref.greedy(s)
        s = roll[step]["next", "observation"].item()


def test_keyed_exploration_is_batch_size_independent():
    S, A, P = 7, 4, 5
    table = TabularQ(P, S, A, alpha=0.1, gamma=0.9)
    table.q.copy_(torch.randn(P, S, A))
    obs = torch.randint(0, S, (50, P))
    batch = make_q_policy(table, Categorical(A), eps=0.5, rng=KeyedRNG(1, torch.arange(P)))
    alone_table = TabularQ(1, S, A, alpha=0.1, gamma=0.9)
    alone_table.q.copy_(table.q[3:4])
    alone = make_q_policy(alone_table, Categorical(A), eps=0.5, rng=KeyedRNG(1, torch.tensor([3])))
    acts, acts3 = [], []
    for t in range(50):
        acts.append(batch(TensorDict({"observation": obs[t]}, [P]))["action"])
        acts3.append(alone(TensorDict({"observation": obs[t, 3:4]}, [1]))["action"])
    acts, acts3 = torch.stack(acts), torch.stack(acts3)
    assert torch.equal(acts[:, 3:4], acts3)
    greedy = table.q[torch.arange(P), obs].argmax(-1)  # [50, P]
    explored = (acts != greedy).float().mean().item()
    assert 0.2 < explored < 0.55  # eps 0.5 x 3/4 of random picks differ = 0.375 expected
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = batch(TensorDict({"observation": obs[0]}, [P]))
    assert torch.equal(td["action"], greedy[0])
    assert torch.equal(td["chosen_action_value"].squeeze(-1), td["action_value"].amax(-1))


def test_one_hot_observations_and_bad_specs():
    table = TabularQ(2, 4, 3, alpha=0.1, gamma=0.9)
    table.q[0, 2, 1] = 1.0
    table.q[1, 3, 2] = 1.0
    policy = make_q_policy(table, Categorical(3), one_hot_obs=True)
    obs = torch.nn.functional.one_hot(torch.tensor([2, 3]), 4)
    assert policy(TensorDict({"observation": obs}, [2]))["action"].tolist() == [1, 2]
    with pytest.raises(ValueError, match="action_spec must be a Categorical spec"):
        make_q_policy(table, OneHot(3))
    with pytest.raises(ValueError, match="eps > 0 needs rng"):
        make_q_policy(table, Categorical(3), eps=0.1)
    with pytest.raises(ValueError, match=r"eps must be in \[0, 1\], got 1.5"):
        KeyedEGreedyModule(1.5, KeyedRNG(0, torch.arange(2)))


def test_docstring_example():
    import doctest

    import fuzzyrl.policies as m

    assert doctest.testmod(m).failed == 0
