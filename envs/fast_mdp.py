"""``step_and_maybe_reset`` without TorchRL's generic per-step bookkeeping, for fuzzyrl's envs.

TorchRL's ``env.rollout`` and its collectors advance an env through
:meth:`~torchrl.envs.EnvBase.step_and_maybe_reset`: ``step`` (shape checks, partial steps,
preset ``"next"`` entries, done completion), ``step_mdp`` (a walk over key trees) and
``maybe_reset`` (``any_done``, ``reset`` with its checks, a masked ``where``). For a simulator
whose step is one fused kernel that generic work is most of the cost: 350-650 us per step on
one CPU core against 27 us for the simulated step of 16 robots, and on a GPU it is larger than
the whole step of 65 536 robots (``benchmarks/wheeled_step.py``, ``BENCHMARKS.md``).

:class:`FastStepAndReset` is a mixin for an :class:`~torchrl.envs.EnvBase` whose ``_step``
returns every entry of the next step complete and checked by construction (observations,
``reward [N, 1]``, ``done``/``terminated``/``truncated [N, 1]``) and whose ``_reset`` reads the
``"_reset" [N, 1]`` mask and returns the observations and done flags of all robots. Its
``step_and_maybe_reset`` gives the same two TensorDicts as TorchRL's, entry for entry (the
tests compare them over rollouts with resets, extra and nested policy entries, and through a
collector):

* the input gets ``"next"`` = ``_step(tensordict)``;
* the next root is the input without ``"next"``, the done flags, ``"_reset"`` and the reward,
  plus the next observations and done flags (TorchRL's ``step_mdp`` with the action kept, as
  ``EnvBase`` builds it); entries the policy added (``"loc"``, a nested ``"collector"``) go
  along;
* where a robot is done, its entries are those of ``_reset``; entries ``_reset`` does not give
  are zero for it (TorchRL's ``where(..., pad=0)``).

On CUDA the "any robot done?" test, a host sync, is skipped: the masked reset runs every step
(robots outside the mask are untouched, so the values are the same) and the host queues the next
step without waiting for the GPU.

Anything outside that case takes TorchRL's own path, unchanged: a lazily stacked or nested-key
layout, ``"_step"`` partial steps, a preset ``"next"``, ``run_type_checks``, a post-step hook,
native auto-reset, ``env.compile()``, a TensorDict on another device.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection

__all__ = ["FastStepAndReset"]


def _flat_keys(tree: dict) -> tuple[str, ...] | None:
    """The keys of a one-level key tree of ``_StepMDP`` (``{key: None}``); None if nested."""
    if any(sub is not None or not isinstance(key, str) for key, sub in tree.items()):
        return None
    return tuple(tree)


class FastStepAndReset:
    """Mixin (before ``EnvBase`` in the bases): the fused ``step_and_maybe_reset`` above."""

    def _fast_mdp_plan(self) -> tuple[frozenset, tuple[str, ...]] | None:
        """``(keys left out of the next root, keys taken from "next")``, or None when the
        env's key layout needs TorchRL's general path. Cached."""
        plan = self.__dict__.get("_fast_mdp_cached", False)
        if plan is False:
            mdp = self._step_mdp
            drop, take = _flat_keys(mdp.exclude_from_root), _flat_keys(mdp.keys_from_next)
            simple = mdp.keep_other and self.reset_keys == ["_reset"] and self._simple_done
            plan = (frozenset(drop), take) if simple and drop is not None and take is not None else None
            self.__dict__["_fast_mdp_cached"] = plan
        return plan

    def _fast_mdp_ok(self, tensordict: TensorDictBase) -> bool:
        d = self.__dict__
        return (
            type(tensordict) is TensorDict
            and tensordict.batch_size == self.batch_size
            and tensordict.device == self.device
            and not self.run_type_checks
            and self._post_step_mdp_hooks is None
            and not d.get("_torchrl_native_autoreset", False)
            and d.get("_compiled_step_and_maybe_reset") is None
            and "next" not in tensordict.keys()
            and "_step" not in tensordict.keys()
            and self._fast_mdp_plan() is not None
        )

    def _reset_every_step(self) -> bool:
        """Skip the ``done.any()`` host sync and run the masked reset every step (CUDA)."""
        return self.device.type != "cpu"

    def step_and_maybe_reset(
        self, tensordict: TensorDictBase
    ) -> tuple[TensorDictBase, TensorDictBase]:
        """One step and the next root, resetting done robots (see the module docstring)."""
        if not self._fast_mdp_ok(tensordict):
            return super().step_and_maybe_reset(tensordict)
        drop, take = self._fast_mdp_plan()
        nxt = self._step(tensordict)
        tensordict._set_str("next", nxt, validated=True, inplace=False, non_blocking=False)
        root = tensordict.empty()
        for key, value in tensordict.items():
            if key not in drop:
                root._set_str(
                    key,
                    value.copy() if is_tensor_collection(value) else value,
                    validated=True,
                    inplace=False,
                    non_blocking=False,
                )
        for key in take:
            root._set_str(key, nxt._get_str(key, None), validated=True, inplace=False, non_blocking=False)
        done = nxt._get_str("done", None)
        if self._reset_every_step() or bool(done.any()):
            reset = TensorDict._new_unsafe(
                {"_reset": done.clone()}, batch_size=self.batch_size, device=self.device
            )
            _merge_reset(root, self._reset(reset), done.reshape(*self.batch_size, -1).any(-1))
        return tensordict, root


def _merge_reset(root: TensorDictBase, fresh: TensorDictBase, mask: torch.Tensor) -> None:
    """Where ``mask [N]``, ``root``'s entries := ``fresh``'s, in place, as TorchRL's
    ``_update_during_reset`` does, without a host sync: entries only in ``root`` become 0 for
    the masked robots (``where(..., pad=0)``), except when every robot is masked (TorchRL then
    updates, keeping them); entries only in ``fresh`` are added (0 for the others)."""

    def cond(m, x):
        return m.reshape(*m.shape, *([1] * (x.ndim - m.ndim)))

    zero_extra = mask & ~mask.all()
    for key, value in list(root.items()):
        new = fresh._get_str(key, None)
        if new is None:
            out = (
                value.apply(lambda x: x.masked_fill(cond(zero_extra, x), 0))
                if is_tensor_collection(value)
                else value.masked_fill(cond(zero_extra, value), 0)
            )
        else:
            out = torch.where(cond(mask, value), new, value)
        root._set_str(key, out, validated=True, inplace=False, non_blocking=False)
    for key, new in fresh.items():
        if key not in root.keys():
            root._set_str(key, new.masked_fill(~cond(mask, new), 0), validated=True, inplace=False, non_blocking=False)
