"""fuzzyrl.actors: observation layouts, deterministic fuzzy actors on WheeledEnv, the
ProbabilisticActor recipe (rollout, gradients into the membership functions)."""

import pytest
import torch
from tensordict import TensorDict

from fuzzyrl.actors import ObservationInputs, fuzzy_actor, fuzzy_probabilistic_actor
from fuzzyrl.algorithms.online_fcs import p1_hflc
from fuzzyrl.fuzzy import FuzzyController
from fuzzyrl.fuzzy.membership import Variable, left_shoulder, right_shoulder, triangle
from fuzzyrl.fuzzy.rules import RuleBase, full_grid


def small_flc(**kw):
    """Two inputs (front range [m], bearing [rad]), 3 x 3 rules, numeric consequents."""
    front = Variable("front", [left_shoulder("NEAR", 0.3, 0.8), triangle("MID", 0.3, 0.8, 1.3),
                               right_shoulder("FAR", 0.8, 1.3)], (0, 5))
    bearing = Variable("bearing", [left_shoulder("R", -0.5, 0.0), triangle("A", -0.5, 0.0, 0.5),
                                   right_shoulder("L", 0.0, 0.5)], (-3.2, 3.2))
    outs = [Variable("left", [], (-0.3, 0.3)), Variable("right", [], (-0.3, 0.3))]
    g = torch.Generator().manual_seed(3)
    values = 0.05 + 0.2 * torch.rand(9, 2, generator=g)  # distinct consequents: input gradients exist
    return FuzzyController([front, bearing], outs, RuleBase(full_grid([3, 3]), consequent_values=values),
                           tnorm="product", defuzz="weighted_average", **kw)


@pytest.fixture(scope="module")
def env():
    from fuzzyrl.envs import WheeledEnv

    return WheeledEnv("p1_complex", num_envs=6, start="random", jitter=(0.05, 0.3), max_steps=40)


def test_observation_inputs_hand_values():
    # a = [10, 11, 12], b = [20, 21]; layout a[2], a[0], b[1] -> [12, 10, 21]; x * [1, 2, -1] + [0, 1, 0]
    layout = ObservationInputs({"a": [2, 0], "b": [1]}, scale=[1.0, 2.0, -1.0], shift=[0.0, 1.0, 0.0])
    x = layout(torch.tensor([[10.0, 11.0, 12.0]]), torch.tensor([[20.0, 21.0]]))
    assert torch.equal(x, torch.tensor([[12.0, 21.0, -21.0]]))
    assert layout.width == 3
    with pytest.raises(ValueError, match="one per input"):
        ObservationInputs({"a": [0, 1]}, scale=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="sizes"):
        ObservationInputs({"a": None})


def test_width_mismatch_is_a_clear_error():
    with pytest.raises(ValueError, match="reads 2 inputs .front, bearing., the layout gives 3"):
        fuzzy_actor(small_flc(), {"sonar": [0, 1], "beacon": [0]})
    with pytest.raises(ValueError, match="reads 8 inputs"):
        fuzzy_actor(p1_hflc(), {"sonar": list(range(7))})


def test_p1_hflc_actor_rollout_equals_the_controller(env):
    hflc = p1_hflc()
    actor = fuzzy_actor(hflc, {"sonar": list(range(7)), "beacon": [0]}, scale=[1.0] * 7 + [-1.0])
    td = env.rollout(15, actor, break_when_any_done=False)
    assert td["action"].shape == (6, 15, 2)
    x = torch.cat([td["sonar"], -td["beacon"][..., :1]], -1)
    # step by step, as the actor saw them, the controller's outputs bit for bit; all 90 inputs
    # in one batch may round differently in the last bit (torch's vectorised loops split a
    # batch by its size: seen on an AVX-512 CPU)
    per_step = torch.stack([hflc(x[:, t]) for t in range(x.shape[1])], 1)
    torch.testing.assert_close(td["action"], per_step, rtol=0, atol=0)
    torch.testing.assert_close(td["action"], hflc(x), rtol=1e-6, atol=1e-7)


def test_population_controller_maps_robots_to_members():
    # P = 2 members, N = 6 robots: robots 0-2 are member 0, robots 3-5 member 1
    pop = p1_hflc(batch_shape=(2,))
    g = torch.Generator().manual_seed(0)
    for n in pop.behaviour_names[:3]:
        b = pop.behaviours[n]
        b.consequents.copy_(torch.randint(0, 4, b.consequents.shape, generator=g))
    actor = fuzzy_actor(pop, {"obs": None}, sizes={"obs": 8})
    obs = torch.rand(6, 8, generator=g) * 2
    out = actor(TensorDict({"obs": obs}, batch_size=[6]))["action"]
    for m in range(2):
        single = p1_hflc()
        for n in single.behaviour_names:
            single.behaviours[n].consequents.copy_(pop.behaviours[n].consequents[m])
        torch.testing.assert_close(out[3 * m : 3 * m + 3], single(obs[3 * m : 3 * m + 3]))


@pytest.mark.parametrize("head", ["tanh_normal", "normal"])
def test_probabilistic_actor_rollout_and_gradients_reach_the_sets(env, head):
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    flc = small_flc(learn_mf=True, learn_consequents=True)
    actor = fuzzy_probabilistic_actor(flc, {"sonar": [1], "beacon": [0]}, env.action_spec, head=head, init_std=0.2)
    with set_exploration_type(ExplorationType.RANDOM):  # sample (collectors do this themselves)
        td = env.rollout(20, actor, break_when_any_done=False)
    assert td["action"].shape == (6, 20, 2) and td["action_log_prob"].shape == (6, 20)
    assert bool((td["action"].abs() <= 0.3 + 1e-6).all())
    # a policy-gradient surrogate: gradients of log pi(a | s) reach every learnable parameter
    data = td.reshape(-1).select("sonar", "beacon", "action")
    dist = actor.get_dist(data)
    loss = -dist.log_prob(data["action"]).mean()
    loss.backward()
    for name, p in actor.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert float(p.grad.abs().sum()) > 0, f"{name} got a zero gradient"
    names = {n.split(".")[-1] for n, _ in actor.named_parameters()}
    assert {"raw", "consequent_values", "log_std"} <= names
    # deterministic: the controller's own output
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        out = actor(data.clone())["action"]
        x = torch.cat([data["sonar"][:, 1:2], data["beacon"][:, :1]], -1)
        torch.testing.assert_close(out, flc(x).clamp(-0.3 * 0.999, 0.3 * 0.999), atol=2e-5, rtol=0)


def test_probabilistic_actor_refuses_a_population():
    from torchrl.data import Bounded

    with pytest.raises(ValueError, match="unbatched"):
        fuzzy_probabilistic_actor(p1_hflc(batch_shape=(2,)), {"x": None}, Bounded(-1, 1, shape=(2,)), sizes={"x": 8})
    with pytest.raises(ValueError, match="head"):
        fuzzy_probabilistic_actor(p1_hflc(), {"x": None}, Bounded(-1, 1, shape=(2,)), sizes={"x": 8}, head="beta")
