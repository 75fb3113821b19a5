"""TensorDict policies over tabular Q-learners, for any discrete TorchRL env.

A policy is ``TensorDictSequential(table, QValueModule, KeyedEGreedyModule)``:

1. a ``TensorDictModule`` around a :class:`fuzzyrl.tabular_q.TabularQ` (or any module mapping long
   state indices ``[P]`` to action values ``[P, A]``): ``observation -> action_value``;
2. TorchRL's ``QValueModule`` (categorical): the greedy ``action`` and ``chosen_action_value``;
3. :class:`KeyedEGreedyModule`: epsilon-greedy over ``action_value`` with per-learner
   counter-based random numbers (:class:`fuzzyrl.rng.KeyedRNG`), so learner p explores the same
   way alone or in a population of 4096, and a plain reference fed the same uniforms makes the
   same choices. Like TorchRL's ``EGreedyModule`` it explores only under
   ``ExplorationType.RANDOM`` (the default), and is greedy under ``set_exploration_type(
   ExplorationType.DETERMINISTIC)``. TorchRL's ``EGreedyModule`` itself draws from torch's
   global generator, whose stream depends on the batch, hence this module.

The action spec must be categorical (``GymEnv(..., categorical_action_encoding=True)``):
``QValueModule``'s one-hot mode marks *every* tied action, and fresh Q-tables are all ties.
One-hot observations are turned into indices with ``one_hot_obs=True``.

TorchRL and TensorDict are imported here, never by ``import fuzzyrl``.

>>> import torch
>>> from torchrl.data import Categorical
>>> from fuzzyrl.rng import KeyedRNG
>>> from fuzzyrl.tabular_q import TabularQ
>>> table = TabularQ(3, 16, 5, alpha=0.1, gamma=0.9)
>>> table.q[:, 2, 4] = 1.0                            # action 4 is greedy in state 2
>>> policy = make_q_policy(table, Categorical(5), eps=0.0, rng=KeyedRNG(0, torch.arange(3)))
>>> from tensordict import TensorDict
>>> td = policy(TensorDict({"observation": torch.tensor([2, 2, 0])}, batch_size=[3]))
>>> td["action"]
tensor([4, 4, 0])
"""

from __future__ import annotations

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import Tensor, nn
from torchrl.data import Categorical, OneHot
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import QValueModule

from .rng import KeyedRNG
from .td import epsilon_greedy

__all__ = ["KeyedEGreedyModule", "StateIndex", "make_q_policy"]


class StateIndex(nn.Module):
    """One-hot observation ``[..., S]`` -> long state index ``[...]`` (argmax)."""

    def forward(self, obs: Tensor) -> Tensor:
        return obs.argmax(-1)


class KeyedEGreedyModule(TensorDictModuleBase):
    """epsilon-greedy over ``action_value`` with one keyed random stream per learner.

    Reads ``action_value`` ``[P, A]`` (``[A]`` for an unbatched env with P = 1) and writes the
    long ``action`` ``[P]`` (``[]``) = :func:`fuzzyrl.td.epsilon_greedy` with
    ``u = rng.uniform((2,))``: each call draws two uniforms per learner (a learner's ``mask``
    is not supported: every call advances every counter, as a step of every env does).

    Args:
        eps: exploration probability in [0, 1], float or ``[P]`` tensor.
        rng: a :class:`KeyedRNG` with one member per learner (P members).
        action_key, action_value_key: tensordict keys.
    """

    def __init__(
        self,
        eps: float | Tensor,
        rng: KeyedRNG,
        *,
        action_key="action",
        action_value_key="action_value",
    ):
        super().__init__()
        if isinstance(eps, Tensor):
            bad = eps.numel() == 0 or float(eps.min()) < 0 or float(eps.max()) > 1
        else:
            bad = not 0.0 <= float(eps) <= 1.0
        if bad:
            raise ValueError(f"eps must be in [0, 1], got {eps}")
        self.eps, self.rng = eps, rng
        self.action_key, self.action_value_key = action_key, action_value_key
        self.in_keys = [action_value_key]
        self.out_keys = [action_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() not in (ExplorationType.RANDOM, None):
            return tensordict
        values = tensordict.get(self.action_value_key)
        P = self.rng.members.shape[0]
        batched = values.reshape(P, -1, values.shape[-1])  # [P, B, A]
        u = self.rng.uniform((batched.shape[1], 2))  # [P, B, 2]
        eps = self.eps.view(P, 1) if isinstance(self.eps, Tensor) else self.eps
        action = epsilon_greedy(batched, eps, u).reshape(values.shape[:-1])
        tensordict.set(self.action_key, action)
        return tensordict


def make_q_policy(
    table: nn.Module,
    action_spec,
    *,
    eps: float | Tensor = 0.0,
    rng: KeyedRNG | None = None,
    in_key="observation",
    one_hot_obs: bool = False,
) -> TensorDictSequential:
    """Greedy / epsilon-greedy TensorDict policy over a Q-table module.

    Args:
        table: maps long states ``[P]`` (``[]`` when P = 1) to action values ``[P, A]``
            (:class:`fuzzyrl.tabular_q.TabularQ`).
        action_spec: the env's categorical action spec (``env.action_spec``).
        eps: exploration probability for :class:`KeyedEGreedyModule` (needs ``rng``).
        rng: per-learner random streams; None gives the greedy policy.
        in_key: the observation key; ``one_hot_obs``: observations are one-hot ``[..., S]``.
    Writes ``action_value`` ``[P, A]``, ``action`` ``[P]`` and ``chosen_action_value``.
    """
    if isinstance(action_spec, OneHot) or not isinstance(action_spec, Categorical):
        raise ValueError(
            "action_spec must be a Categorical spec (build the env with "
            f"categorical_action_encoding=True), got {type(action_spec).__name__}"
        )
    if rng is None and (isinstance(eps, Tensor) or eps != 0.0):
        raise ValueError("eps > 0 needs rng (a KeyedRNG with one member per learner)")
    modules = []
    key = in_key
    if one_hot_obs:
        modules.append(TensorDictModule(StateIndex(), in_keys=[in_key], out_keys=["state_index"]))
        key = "state_index"
    modules.append(TensorDictModule(table, in_keys=[key], out_keys=["action_value"]))
    modules.append(QValueModule(action_space="categorical", spec=action_spec))
    if rng is not None:
        modules.append(KeyedEGreedyModule(eps, rng))
    return TensorDictSequential(*modules)
