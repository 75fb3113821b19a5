"""The flat ``"observation"`` key both env families offer (``flat_observation=True | "only"``).

Pure functions over an env's observation table (rows with ``key`` and per-robot ``shape``): the
column of each key in ``[N, D]``, and the flattening of per-key observations into it. Each env's
``spaces`` module adds its own :func:`flat_bounds` (the rows' bounds are stored differently).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

__all__ = ["flat_mode", "flat_columns", "flatten"]


def flat_mode(flat_observation) -> tuple[bool, bool]:
    """``(flat, keys)`` of an adapter's ``flat_observation`` argument: whether it writes the flat
    ``"observation"`` and whether it keeps the per-key outputs. ``False`` (default): keys only;
    ``True``: both; ``"only"``: the flat key alone (half the bytes a rollout stacks)."""
    if isinstance(flat_observation, str) and flat_observation == "only":
        return True, False
    if isinstance(flat_observation, bool):
        return flat_observation, True
    raise ValueError(f"flat_observation: expected False, True or 'only', got {flat_observation!r}")


def flat_columns(keys: Sequence) -> dict[str, slice]:
    """``{key: slice}``: the columns of each key in the flat observation ``[N, D]`` (the keys'
    order, each flattened row-major); ``D`` is the last slice's ``stop``."""
    out, start = {}, 0
    for k in keys:
        n = math.prod(k.shape)
        out[k.key] = slice(start, start + n)
        start += n
    return out


def flatten(obs: dict[str, torch.Tensor], keys: Sequence) -> torch.Tensor:
    """The flat observation ``[N, D]`` float32 of per-key observations ``{key: [N, *shape]}``:
    each flattened and cast to float32 (bool -> 0.0/1.0), concatenated in the keys' order."""
    n = obs[keys[0].key].shape[0]
    return torch.cat([obs[k.key].reshape(n, -1).to(torch.float32) for k in keys], dim=-1)
