r"""``FuzzyART``: ``P`` Fuzzy ART networks as an ``nn.Module`` that owns their state.

The module holds the prototypes, category counts and parameters as buffers and calls the pure
functions of :mod:`fuzzyrl.art.functional` (``STYLE.md`` P2). Shapes: ``P`` networks
(``batch_shape``), ``K`` category capacity, ``M`` raw input width, ``2M`` complement-coded
width, ``B`` inputs per call.

Note on the parametrisation (``STYLE.md`` P4): vigilance, learning rate and choice parameter are
stored raw (``raw_rho``, ...) and read through a transform, but the transform is a clamp to the
valid range rather than a sigmoid: they enter hard thresholds (no gradient to shape), and exact
values matter -- P4's :math:`\beta = 0` and parity with artlib at a given :math:`\rho`.

>>> net = FuzzyART(2, capacity=8, rho=0.8)                    # one P4 network, M = 2
>>> net.learn(torch.tensor([[0.1, 0.1], [0.12, 0.1], [0.9, 0.9]])).category
tensor([0, 0, 1])
>>> pop = FuzzyART(10, capacity=512, batch_shape=(64,), rho=torch.linspace(0.86, 0.92, 64))
>>> pop.learn(torch.rand(100, 10)).category.shape            # the same 100 inputs for all 64
torch.Size([64, 100])
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor, nn

from fuzzyrl.config import MEMORY_BUDGET_BYTES, memory_budget

from .functional import (
    BACKENDS,
    ON_FULL,
    VARIANTS,
    ARTResult,
    _as_param,
    _check_unit,
    complement_code,
    fuzzy_art_learn_,
    fuzzy_art_predict,
)

__all__ = ["FuzzyART", "MEMORY_BUDGET"]

MEMORY_BUDGET = MEMORY_BUDGET_BYTES
"""the default of the most bytes of prototypes one :class:`FuzzyART` may allocate (16 GiB, the trainers'
budget); ``FUZZYRL_MEMORY_BUDGET_GIB`` sets another (:func:`fuzzyrl.config.memory_budget`)"""


class FuzzyART(nn.Module):
    """``P`` independent Fuzzy ART networks (``batch_shape``) with a fixed category capacity.

    Args:
        num_inputs: ``M``, the input dimension before complement coding.
        capacity: ``K``, categories per network (preallocated; see ``on_full``).
        rho: vigilance in [0, 1], a float or ``[*P]`` (P4 draws one per learner).
        beta: learning rate in [0, 1], float or ``[*P]`` (P4: 0; textbook fast learning: 1).
        alpha: choice parameter >= 0, float or ``[*P]`` (P4: 0; textbook: small, e.g. 1e-3).
        batch_shape: the network dims ``P`` (e.g. ``(runs, learners)``).
        variant: ``"p4"`` (winner only: resonate or create) or ``"textbook"`` (search with reset).
        on_full: ``"error"`` or ``"winner"`` at capacity (module docstring).
        backend: ``"auto"``, ``"native"`` or ``"torch"`` (module docstring).
        dtype, device: of the prototypes.

    State (buffers, checkpointed): ``prototypes [*P, 2M, K]`` (stored feature-major so the
    native kernel reads categories contiguously; :attr:`weights` is the ``[*P, K, 2M]`` view),
    ``count [*P]``, and ``raw_rho``, ``raw_beta``, ``raw_alpha [*P]`` read through clamps.

    ``learn(a: [*P, B, M] or [B, M]) -> ARTResult`` learns in order; ``predict`` classifies
    without learning. Inputs are raw ``a`` in [0, 1]; the module complement codes them.
    """

    def __init__(
        self,
        num_inputs: int,
        capacity: int,
        *,
        rho: Tensor | float,
        beta: Tensor | float = 0.0,
        alpha: Tensor | float = 0.0,
        batch_shape: Sequence[int] = (),
        variant: str = "p4",
        on_full: str = "error",
        backend: str = "auto",
        dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
    ):
        super().__init__()
        if int(num_inputs) < 1 or int(capacity) < 1:
            raise ValueError(f"num_inputs and capacity must be >= 1, got {num_inputs}, {capacity}")
        for name, value, allowed in (
            ("variant", variant, VARIANTS),
            ("on_full", on_full, ON_FULL),
            ("backend", backend, BACKENDS),
        ):
            if value not in allowed:
                raise ValueError(f"{name}: {value!r} is not one of {allowed}")
        if not dtype.is_floating_point:
            raise ValueError(f"dtype must be floating point, got {dtype}")
        size = max(1, torch.Size(batch_shape).numel()) * 2 * int(num_inputs) * int(capacity)
        nbytes = size * torch.empty((), dtype=dtype).element_size()
        budget = memory_budget()
        if nbytes > budget:
            raise ValueError(
                f"capacity: {capacity} categories x {2 * int(num_inputs)} weights x {max(1, torch.Size(batch_shape).numel())} "
                f"networks need {nbytes / 2**30:.4g} GiB of prototypes, more than the {budget / 2**30:g} GiB allowed (FUZZYRL_MEMORY_BUDGET_GIB sets another budget)"
            )
        self.num_inputs = int(num_inputs)
        self.capacity = int(capacity)
        self.batch_shape = torch.Size(batch_shape)
        self.variant, self.on_full, self.backend = variant, on_full, backend
        d = 2 * self.num_inputs
        self.register_buffer(
            "prototypes",
            torch.ones(*self.batch_shape, d, self.capacity, dtype=dtype, device=device),
        )
        self.register_buffer(
            "count", torch.zeros(self.batch_shape, dtype=torch.long, device=device)
        )
        for name in ("rho", "beta", "alpha"):
            self.register_buffer(
                f"raw_{name}", torch.zeros(self.batch_shape, dtype=dtype, device=device)
            )
        self.rho, self.beta, self.alpha = rho, beta, alpha

    # constrained parameters: raw buffers, clamped views; setters validate
    def _set(self, name: str, value, lo: float, hi: float) -> None:
        p = max(1, self.batch_shape.numel())
        raw = getattr(self, f"raw_{name}")
        v = _as_param(value, p, raw.dtype, raw.device, name, lo, hi)
        raw.copy_(v.view(self.batch_shape))

    @property
    def rho(self) -> Tensor:
        """``[*P]`` vigilance in [0, 1]."""
        return self.raw_rho.clamp(0.0, 1.0)

    @rho.setter
    def rho(self, value) -> None:
        self._set("rho", value, 0.0, 1.0)

    @property
    def beta(self) -> Tensor:
        """``[*P]`` learning rate in [0, 1]."""
        return self.raw_beta.clamp(0.0, 1.0)

    @beta.setter
    def beta(self, value) -> None:
        self._set("beta", value, 0.0, 1.0)

    @property
    def alpha(self) -> Tensor:
        """``[*P]`` choice parameter >= 0."""
        return self.raw_alpha.clamp_min(0.0)

    @alpha.setter
    def alpha(self, value) -> None:
        self._set("alpha", value, 0.0, math.inf)

    @property
    def weights(self) -> Tensor:
        """``[*P, K, 2M]`` prototypes (a view of :attr:`prototypes`; rows >= count unused)."""
        return self.prototypes.transpose(-1, -2)

    @property
    def mask(self) -> Tensor:
        """``[*P, K]`` bool: category in use."""
        return torch.arange(self.capacity, device=self.count.device) < self.count.unsqueeze(-1)

    def _coded(self, a: Tensor) -> Tensor:
        if a.dim() < 2 or a.shape[-1] != self.num_inputs:
            raise ValueError(
                f"inputs must be [*{tuple(self.batch_shape)}, B, {self.num_inputs}] or "
                f"[B, {self.num_inputs}], got {tuple(a.shape)}"
            )
        return complement_code(a.to(self.prototypes.dtype))

    def learn(self, a: Tensor, *, active: Tensor | None = None, check: bool = True) -> ARTResult:
        """Present inputs ``a [*P, B, M]`` (or ``[B, M]``, the same for every network) in order.

        ``active [*P]`` bool limits learning to some networks. Returns :class:`ARTResult`.
        """
        if check:
            _check_unit(a, "inputs")
        if active is not None and active.shape != self.batch_shape:
            raise ValueError(
                f"active must be [*P] = {tuple(self.batch_shape)}, got {tuple(active.shape)}"
            )
        w = self.weights if self.batch_shape else self.weights.unsqueeze(0)
        n = self.count if self.batch_shape else self.count.unsqueeze(0)
        res = fuzzy_art_learn_(  # the clamped parameters are valid by construction: check=False
            w,
            n,
            self._coded(a),
            self.rho.reshape(-1),
            self.beta.reshape(-1),
            self.alpha.reshape(-1),
            variant=self.variant,
            on_full=self.on_full,
            active=None if active is None else active.reshape(n.shape),
            backend=self.backend,
            check=False,
        )
        if not self.batch_shape:
            res = ARTResult(*(r.squeeze(0) for r in res))
        return res

    forward = learn

    @torch.no_grad()
    def predict(self, a: Tensor, *, check: bool = True) -> tuple[Tensor, Tensor]:
        """Classify ``a [*P, B, M]`` or ``[B, M]`` without learning: ``(category, resonant)``,
        each ``[*P, B]`` (see :func:`fuzzy_art_predict`)."""
        if check:
            _check_unit(a, "inputs")
        w = self.weights if self.batch_shape else self.weights.unsqueeze(0)
        n = self.count if self.batch_shape else self.count.unsqueeze(0)
        cat, res = fuzzy_art_predict(
            w, n, self._coded(a), self.rho.reshape(-1), self.alpha.reshape(-1), variant=self.variant
        )
        if not self.batch_shape:
            cat, res = cat.squeeze(0), res.squeeze(0)
        return cat, res

    @torch.no_grad()
    def reset(self, mask: Tensor | None = None) -> None:
        """Forget all categories of the networks where ``mask [*P]`` is True (all if None)."""
        if mask is None:
            self.count.zero_()
            self.prototypes.fill_(1.0)
            return
        mask = mask.to(device=self.count.device, dtype=torch.bool)
        self.count.masked_fill_(mask, 0)
        self.prototypes.masked_fill_(mask[..., None, None], 1.0)

    def extra_repr(self) -> str:
        return (
            f"num_inputs={self.num_inputs}, capacity={self.capacity}, batch_shape={tuple(self.batch_shape)}, "
            f"variant={self.variant!r}, on_full={self.on_full!r}, backend={self.backend!r}"
        )
