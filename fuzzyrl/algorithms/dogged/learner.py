r"""P3's learning box: one sparse online GP per robot, and its confidence.

``P`` robots each learn their own mapping ``x [D] -> a [O]`` with a
:class:`fuzzyrl.gp.SparseOnlineGP` (batch_shape ``(P,)``: one call updates or queries every
robot's model). The proposal is the predictive mean; the confidence is taken from the
predictive variance (P3 eq 6) *(choice: P3 says the learner's confidence comes from its
variance but not how)*::

    confidence = 1 - latent variance = k*^T C^-1 k*   in [0, 1]   (k(x, x) = 1, no noise term)

so a query on a stored point (far from the others) has confidence 1 / (1 + s2) ~ 0.91 with
P3's noise 0.1, and one far from every stored point has confidence 0: with P3's default at
10 % the learner controls within roughly one length scale of what it was shown.

>>> import torch
>>> lrn = GPLearner(2, 1, num_models=3, params=LearnerParams(capacity=10, lengthscale=0.5))
>>> a, conf = lrn.propose(torch.zeros(3, 2))
>>> conf.tolist()                                   # nothing learned yet
[0.0, 0.0, 0.0]
>>> _ = lrn.learn(torch.zeros(3, 2), torch.ones(3, 1), mask=torch.tensor([True, False, True]))
>>> a, conf = lrn.propose(torch.zeros(3, 2))
>>> [round(v, 4) for v in conf.tolist()], [round(v, 4) for v in a.squeeze(-1).tolist()]
([0.9091, 0.0, 0.9091], [0.9091, 0.0, 0.9091])
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from fuzzyrl.config import check_choice, check_range
from fuzzyrl.gp import SparseOnlineGP

__all__ = ["LearnerParams", "GPLearner"]


@dataclass
class LearnerParams:
    """The SOGP learner (P3 §III-A: fixed parameters across all experiments)."""

    capacity: int = 900
    """basis points per robot (P3: 900, about 30 s of data)"""
    noise: float = 0.1
    """observation noise variance s2 (P3: 0.1)"""
    lengthscale: float = 0.3
    """RBF width on the normalised inputs (P3's value is not legible) *(choice)*"""
    dtype: str = "float64"
    """'float32' or 'float64' (CPU float64 is the faster insert at S = 900, see fuzzyrl.gp)"""

    def __post_init__(self):
        check_range("capacity", self.capacity, 1, 100000)
        check_range("noise", self.noise, 1e-5, 100.0)
        check_range("lengthscale", self.lengthscale, 1e-4, 1e4)
        check_choice("dtype", self.dtype, ("float32", "float64"))


class GPLearner:
    """``P`` SOGP learners, one per robot.

    Args:
        input_dim: ``D``. output_dim: ``O``. num_models: ``P``. params: :class:`LearnerParams`.
    """

    def __init__(self, input_dim: int, output_dim: int, num_models: int, params: LearnerParams | None = None,
                 device: torch.device | str = "cpu"):
        self.params = p = params or LearnerParams()
        self.gp = SparseOnlineGP(input_dim, output_dim, capacity=p.capacity, batch_shape=(num_models,),
                                 lengthscale=p.lengthscale, noise=p.noise, validate=False,
                                 dtype=getattr(torch, p.dtype), device=device)
        self.input_dim, self.output_dim, self.num_models = input_dim, output_dim, num_models

    def _x(self, x: Tensor) -> Tensor:
        if x.shape != (self.num_models, self.input_dim):
            raise ValueError(f"x must be [{self.num_models}, {self.input_dim}], got {list(x.shape)}")
        return x.to(self.gp.basis.dtype)

    @torch.no_grad()
    def propose(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """``x [P, D]`` -> ``(action [P, O], confidence [P])`` (predictive mean, 1 - latent var)."""
        mean, var = self.gp.predict(self._x(x).unsqueeze(1), include_noise=False)
        return mean.squeeze(1).to(x.dtype), (1.0 - var.squeeze(1)).clamp(0.0, 1.0).to(x.dtype)

    @torch.no_grad()
    def propose_many(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """``x [P, M, D]`` (M queries per model) -> ``(action [P, M, O], confidence [P, M])``."""
        mean, var = self.gp.predict(x.to(self.gp.basis.dtype), include_noise=False)
        return mean.to(x.dtype), (1.0 - var).clamp(0.0, 1.0).to(x.dtype)

    @torch.no_grad()
    def learn(self, x: Tensor, y: Tensor, mask: Tensor | None = None) -> Tensor:
        """Offer the pair ``(x [P, D], y [P, O])`` to the models in ``mask [P]``; returns
        ``[P]`` bool, stored (eq 7-11; past capacity the lowest-score point is dropped)."""
        if y.shape != (self.num_models, self.output_dim):
            raise ValueError(f"y must be [{self.num_models}, {self.output_dim}], got {list(y.shape)}")
        if not bool(torch.isfinite(x).all() & torch.isfinite(y).all()):
            raise ValueError("x and y must be finite (no NaN or inf)")
        return self.gp.insert(self._x(x), y.to(self.gp.basis.dtype), mask).inserted

    @property
    def count(self) -> Tensor:
        """``[P]`` stored points per robot."""
        return self.gp.count

    def state_dict(self) -> dict:
        return self.gp.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.gp.load_state_dict(state)
