"""P tabular Q / Q(lambda) learners as a module: :class:`TabularQ` owns the ``[P, S, A]`` tables.

The maths is in :mod:`fuzzyrl.td`; :class:`QLambdaParams` is the parameter set a trainer config
nests.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from .td import (
    Scalar,
    _check_range,
    q_lambda_update,
    q_learning_replay,
    q_learning_update,
)

__all__ = ["QLambdaParams", "TabularQ"]


@dataclass
class QLambdaParams:
    """Parameters of a tabular (SMDP) Q / Q(lambda) learner with epsilon-greedy exploration.

    Defaults are P2's (alpha = 0.1, epsilon = 1 %, lambda = 0.9, gamma = 0.9). ``lam = 0`` is
    one-step Q-learning. A trainer config nests this (``learner: QLambdaParams``) and builds
    the tables with :meth:`TabularQ.from_params`.
    """

    alpha: float = 0.1
    """learning rate, in (0, 1]"""
    gamma: float = 0.9
    """discount per decision, in [0, 1]"""
    lam: float = 0.9
    """eligibility-trace decay per decision, in [0, 1]; 0 = one-step Q-learning"""
    eps: float = 0.01
    """exploration probability of the epsilon-greedy policy, in [0, 1]"""
    watkins: bool = False
    """cut the traces after an exploratory action (Watkins' Q(lambda)); False = naive, P2's form"""
    q_init: float = 0.0
    """initial value of every Q(s, a)"""

    def __post_init__(self):
        from .config import check_range

        check_range("alpha", self.alpha, 0.0, 1.0, low_open=True)
        check_range("gamma", self.gamma, 0.0, 1.0)
        check_range("lam", self.lam, 0.0, 1.0)
        check_range("eps", self.eps, 0.0, 1.0)
        check_range("q_init", self.q_init, -1e9, 1e9)


class TabularQ(nn.Module):
    """P tabular learners: buffers ``q`` and ``e`` of shape ``[P, S, A]`` and their parameters.

    ``forward(s)`` returns action values: ``s`` ``[P]`` (or ``[P, B]``, or ``[]`` when P = 1)
    long -> ``[P, A]`` (``[P, B, A]``, ``[A]``). :meth:`update` applies one decision per
    learner: :func:`q_learning_update` when ``lam == 0``, else :func:`q_lambda_update`
    (``watkins=True`` requires ``greedy_taken``). Buffers are checkpointed with ``state_dict``.

    >>> learner = TabularQ(4, 16, 5, alpha=0.1, gamma=0.9, lam=0.9)
    >>> learner(torch.tensor([0, 1, 2, 3])).shape
    torch.Size([4, 5])
    """

    def __init__(
        self,
        learners: int,
        states: int,
        actions: int,
        *,
        alpha: Scalar,
        gamma: Scalar,
        lam: Scalar = 0.0,
        watkins: bool = False,
        q_init: float = 0.0,
        dtype: torch.dtype = torch.float32,
        device=None,
    ):
        super().__init__()
        for name, v in (("learners", learners), ("states", states), ("actions", actions)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        _check_range("alpha", alpha, learners, 0.0, 1.0, low_open=True)
        _check_range("gamma", gamma, learners, 0.0, 1.0, low_open=False)
        _check_range("lam", lam, learners, 0.0, 1.0, low_open=False)
        self.alpha, self.gamma, self.lam, self.watkins = alpha, gamma, lam, bool(watkins)
        shape = (learners, states, actions)
        self.register_buffer("q", torch.full(shape, float(q_init), dtype=dtype, device=device))
        self.register_buffer("e", torch.zeros(shape, dtype=dtype, device=device))

    @classmethod
    def from_params(cls, learners: int, states: int, actions: int, params: QLambdaParams, **kw) -> TabularQ:
        """P = ``learners`` tables from a :class:`QLambdaParams` (``kw``: dtype, device)."""
        return cls(learners, states, actions, alpha=params.alpha, gamma=params.gamma, lam=params.lam,
                   watkins=params.watkins, q_init=params.q_init, **kw)  # fmt: skip

    @property
    def uses_traces(self) -> bool:
        return isinstance(self.lam, Tensor) or self.lam > 0

    def forward(self, s: Tensor) -> Tensor:
        if s.dim() == 0:
            if self.q.shape[0] != 1:
                raise ValueError(f"an unbatched state needs P = 1 learner, have {self.q.shape[0]}")
            return self.q[0, s]
        P = self.q.shape[0]
        p = torch.arange(P, device=s.device).view(P, *([1] * (s.dim() - 1)))
        return self.q[p, s]

    @torch.no_grad()
    def update(
        self,
        s: Tensor,
        a: Tensor,
        r: Tensor,
        s_next: Tensor,
        done: Tensor,
        k: int | Tensor = 1,
        *,
        greedy_taken: Tensor | None = None,
        truncated: Tensor | None = None,
        mask: Tensor | None = None,
        check: bool = True,
    ) -> None:
        """One decision per learner, in place (arguments as in :func:`q_lambda_update`)."""
        if self.watkins and greedy_taken is None:
            raise ValueError("greedy_taken ([P] bool) is required when watkins=True")
        if not self.uses_traces:
            q_learning_update(
                self.q,
                s,
                a,
                r,
                s_next,
                done,
                self.alpha,
                self.gamma,
                k,
                mask=mask,
                inplace=True,
                check=check,
            )
            return
        q_lambda_update(
            self.q,
            self.e,
            s,
            a,
            r,
            s_next,
            done,
            self.alpha,
            self.gamma,
            self.lam,
            k,
            greedy_taken if self.watkins else None,
            truncated=truncated,
            mask=mask,
            inplace=True,
            check=check,
        )

    @torch.no_grad()
    def replay(
        self,
        s: Tensor,
        a: Tensor,
        r: Tensor,
        s_next: Tensor,
        done: Tensor,
        k: int | Tensor = 1,
        *,
        mask: Tensor | None = None,
        sweeps: int = 1,
        backward: bool = False,
    ) -> None:
        """Off-line Q-learning over ``[P, T]`` recorded decisions (:func:`q_learning_replay`)."""
        q_learning_replay(
            self.q,
            s,
            a,
            r,
            s_next,
            done,
            self.alpha,
            self.gamma,
            k,
            mask=mask,
            sweeps=sweeps,
            backward=backward,
            inplace=True,
        )

    @torch.no_grad()
    def reset_traces(self, mask: Tensor | None = None) -> None:
        """Zero the traces of all learners, or of the ``[P]`` bool ``mask``ed ones."""
        if mask is None:
            self.e.zero_()
        else:
            self.e.mul_(torch.where(mask, 0.0, 1.0).to(self.e.dtype).view(-1, 1, 1))
