r"""GP hyperparameters stored raw behind a positivity constraint (GPyTorch's idiom).

The RBF length scale ``l`` and the noise variance ``s2`` must be positive. They are stored as
unconstrained ``raw_lengthscale`` and ``raw_noise`` parameters and read through softplus::

    lengthscale = softplus(raw_lengthscale)                 [*P, 1] or [*P, D] (ARD)
    noise       = softplus(raw_noise) + noise_floor         [*P]

so a gradient step on the raw values (marginal-likelihood fitting) can never make them invalid.
Assigning the property (``gp.noise = 0.1``) inverts the transform.

>>> import torch
>>> h = GPHyperparameters(3, batch_shape=(2,), lengthscale=0.5, noise=0.1, dtype=torch.float64)
>>> h.lengthscale.shape, h.noise.shape, round(h.noise[0].item(), 12)
(torch.Size([2, 1]), torch.Size([2]), 0.1)
>>> h.lengthscale = torch.tensor([[1.0], [2.0]])
>>> h.lengthscale.squeeze(-1).tolist()
[1.0, 2.0]
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["GPHyperparameters", "softplus_inverse"]


def softplus_inverse(y: Tensor) -> Tensor:
    """Inverse of softplus for ``y > 0`` (any shape): ``y + log(1 - exp(-y))``."""
    return y + torch.log(-torch.expm1(-y))


class GPHyperparameters(nn.Module):
    """Length scale and noise of ``P`` GPs (``batch_shape = (*P,)``), stored raw.

    Args:
        input_dim: ``D``, the input dimension.
        batch_shape: ``(*P,)`` leading shape of the models (``()`` for one model).
        lengthscale: initial length scale ``l > 0`` (float or tensor broadcastable to
            ``[*P, 1]`` / ``[*P, D]``).
        noise: initial noise variance ``s2 > noise_floor``.
        ard: one length scale per input (``[*P, D]``) instead of a shared one (``[*P, 1]``).
        noise_floor: lower bound added to the softplus of ``raw_noise``.
    """

    def __init__(self, input_dim: int, *, batch_shape=(), lengthscale=1.0, noise=0.1,
                 ard: bool = False, noise_floor: float = 1e-6,
                 dtype: torch.dtype = torch.float32, device=None) -> None:
        super().__init__()
        if isinstance(batch_shape, int):
            batch_shape = (batch_shape,)
        if not isinstance(input_dim, int) or input_dim < 1:
            raise ValueError(f"input_dim must be an integer >= 1, got {input_dim!r}")
        self.batch_shape = torch.Size(batch_shape)
        self.input_dim = input_dim
        self.ard = bool(ard)
        self.noise_floor = float(noise_floor)
        n_ls = input_dim if ard else 1
        z = dict(dtype=dtype, device=device)
        self.raw_lengthscale = nn.Parameter(torch.zeros((*self.batch_shape, n_ls), **z))
        self.raw_noise = nn.Parameter(torch.zeros(self.batch_shape, **z))
        self.initialize(lengthscale=lengthscale, noise=noise)

    @property
    def lengthscale(self) -> Tensor:
        """RBF length scale, ``[*P, 1]`` (or ``[*P, D]`` with ARD), > 0."""
        return F.softplus(self.raw_lengthscale)

    @lengthscale.setter
    def lengthscale(self, value) -> None:
        self.initialize(lengthscale=value)

    @property
    def noise(self) -> Tensor:
        """Observation noise variance ``s2``, ``[*P]``, > ``noise_floor``."""
        return F.softplus(self.raw_noise) + self.noise_floor

    @noise.setter
    def noise(self, value) -> None:
        self.initialize(noise=value)

    @torch.no_grad()
    def initialize(self, *, lengthscale=None, noise=None) -> GPHyperparameters:
        """Set the constrained values (inverting the transforms); returns ``self``."""
        if lengthscale is not None:
            ls = torch.as_tensor(lengthscale, dtype=self.raw_lengthscale.dtype,
                                 device=self.raw_lengthscale.device)
            if not torch.isfinite(ls).all() or (ls <= 0).any():
                raise ValueError(f"lengthscale must be finite and > 0, got {lengthscale!r}")
            self.raw_lengthscale.copy_(softplus_inverse(ls).expand_as(self.raw_lengthscale))
        if noise is not None:
            s2 = torch.as_tensor(noise, dtype=self.raw_noise.dtype, device=self.raw_noise.device)
            if not torch.isfinite(s2).all() or (s2 <= self.noise_floor).any():
                raise ValueError(
                    f"noise must be finite and > noise_floor = {self.noise_floor}, got {noise!r}")
            self.raw_noise.copy_(softplus_inverse(s2 - self.noise_floor).expand_as(self.raw_noise))
        return self

    def _flat(self) -> tuple[Tensor, Tensor]:
        """(lengthscale ``[P, L]``, noise ``[P]``) with the batch shape flattened to one ``P``."""
        return (self.lengthscale.reshape(-1, self.raw_lengthscale.shape[-1]),
                self.noise.reshape(-1))
