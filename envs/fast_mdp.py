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

With ``env.cuda_graph = True`` on CUDA each step replays one CUDA graph (:meth:`_graph_step`);
:mod:`~fuzzyrl.envs.rollout_graph` replays whole rollouts, many steps a graph.

Anything outside that case takes TorchRL's own path, unchanged: a lazily stacked or nested-key
layout, ``"_step"`` partial steps, a preset ``"next"``, ``run_type_checks``, a post-step hook,
native auto-reset, ``env.compile()``, a TensorDict on another device.
"""

from __future__ import annotations

import contextlib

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

    def _fast_env_ok(self) -> bool:
        """The env's side of :meth:`_fast_mdp_ok` (no TensorDict needed)."""
        d = self.__dict__
        return (
            not self.run_type_checks
            and self._post_step_mdp_hooks is None
            and not d.get("_torchrl_native_autoreset", False)
            and d.get("_compiled_step_and_maybe_reset") is None
            and self._fast_mdp_plan() is not None
        )

    def _fast_mdp_ok(self, tensordict: TensorDictBase) -> bool:
        return (
            type(tensordict) is TensorDict
            and tensordict.batch_size == self.batch_size
            and tensordict.device == self.device
            and "next" not in tensordict.keys()
            and "_step" not in tensordict.keys()
            and self._fast_env_ok()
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
        return self._fast_step_and_reset(tensordict, self._use_graph())

    def _fast_step_and_reset(self, tensordict: TensorDictBase, graph: bool):
        drop, take = self._fast_mdp_plan()
        if graph:
            step = self._graph_step(tensordict)
        else:
            step = self._fused_step(tensordict, take, self._reset_every_step())
        nxt = TensorDict._new_unsafe(step[0], batch_size=self.batch_size, device=self.device)
        tensordict._set_str("next", nxt, validated=True, inplace=False, non_blocking=False)
        root = tensordict.empty()
        for key, value in _next_root(tensordict, drop, *step[1:]).items():
            root._set_str(key, value, validated=True, inplace=False, non_blocking=False)
        return tensordict, root

    #: The env's ``_reset`` gives the entries of every robot, the reset ones' new and the others'
    #: unchanged (it touches no robot outside the mask), its done flags all False; so the next
    #: root's observations and done flags are ``_reset``'s as they are, without TorchRL's masked
    #: ``where`` (and a rollout graph keeps the root's done flags as zeros). While
    #: :meth:`_state_views` is on, ``_step`` and ``_reset`` may give views of the simulator's
    #: state instead of copies (and ``rand_action`` may write the given ``"action"`` in place).
    _reset_gives_all: bool = False

    @contextlib.contextmanager
    def _state_views(self, on: bool):
        """While on, ``self._observe_views`` is True: the env's observations may be views."""
        before = self.__dict__.get("_observe_views", False)
        self.__dict__["_observe_views"] = on
        try:
            yield
        finally:
            self.__dict__["_observe_views"] = before

    def _fused_step(self, tensordict: TensorDictBase, take: tuple[str, ...], every_step: bool,
                    record=None, pad: bool = True):
        """The device work of one step: ``(next entries, next-root entries from "next" with
        the reset robots' values, entries only ``_reset`` gives, reset mask [N] or None,
        mask & ~mask.all() or None)``. With ``every_step`` it never reads a value on the host
        (so a CUDA graph can hold it).

        ``record(next entries)``, when given, is called between the step and the reset; with
        :attr:`_reset_gives_all` the entries are then views of the state that the reset
        overwrites (``record`` copies what it keeps; the returned next entries are stale).
        ``pad=False``: no root entry outside ``_reset``'s needs TorchRL's zero padding for the
        reset robots, so the mask is not built where nothing else needs it (mask None)."""
        views = record is not None and self._reset_gives_all
        with self._state_views(views):
            nxt = dict(self._step(tensordict).items())
        if record is not None:
            record(nxt)
        root_vals = {key: nxt[key] for key in take if key in nxt}
        done = nxt["done"]
        if not (every_step or bool(done.any())):
            return nxt, root_vals, {}, None, None
        reset = TensorDict._new_unsafe({"_reset": done if views else done.clone()},
                                       batch_size=self.batch_size, device=self.device)
        with self._state_views(views):
            fresh = dict(self._reset(reset).items())
        left = list(root_vals)
        if self._reset_gives_all:
            left = [key for key in root_vals if key not in fresh]
            for key in root_vals.keys() - set(left):
                root_vals[key] = fresh.pop(key)
        if not (pad or fresh or left):
            return nxt, root_vals, fresh, None, None
        mask = done.reshape(*self.batch_size, -1).any(-1)
        zero_extra = mask & ~mask.all()  # TorchRL updates instead of padding when all reset
        for key in left:
            value, new = root_vals[key], fresh.pop(key, None)
            root_vals[key] = (
                value.masked_fill(_cond(zero_extra, value), 0)
                if new is None
                else torch.where(_cond(mask, value), new, value)
            )
        return nxt, root_vals, fresh, mask, zero_extra

    def _use_graph(self) -> bool:
        return self.device.type == "cuda" and getattr(self, "cuda_graph", False)

    def _graph_step(self, tensordict: TensorDictBase):
        """:meth:`_fused_step` replayed from a CUDA graph (``env.cuda_graph = True``): one graph
        launch for the step, the task, the masked reset and the observations, then one copy per
        entry out of the graph's buffers. The first call runs eagerly (it compiles and loads
        the kernels), the second captures; ``_step`` then sees the action only. Python numbers
        the step reads (``max_steps``, a task's band, the reset jitter) are fixed in the graph:
        call :meth:`release_graph` after changing them."""
        take = self._fast_mdp_plan()[1]
        captured = self.__dict__.get("_step_graph")
        if captured is None:
            if not self.__dict__.pop("_step_graph_warm", False):
                self.__dict__["_step_graph_warm"] = True
                return self._fused_step(tensordict, take, True)
            static = TensorDict._new_unsafe(
                {"action": tensordict._get_str("action", None).clone()},
                batch_size=self.batch_size,
                device=self.device,
            )
            replay, outs = self._capture(lambda: self._fused_step(static, take, True))
            captured = self.__dict__["_step_graph"] = (replay, static, outs)
        replay, static, (nxt, root_vals, fresh, mask, zero_extra) = captured
        static._get_str("action", None).copy_(tensordict._get_str("action", None))
        replay()
        copy = lambda d: {k: v.clone() for k, v in d.items()}  # noqa: E731
        return copy(nxt), copy(root_vals), copy(fresh), mask.clone(), zero_extra.clone()

    def _capture(self, fn):
        """``(replay, outputs)``: ``fn()``'s device work captured into a CUDA graph (nothing
        runs until ``replay()``); the outputs are the graph's buffers."""
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            outs = fn()
        return graph.replay, outs

    def release_graph(self) -> None:
        """Drop the captured step graph; the next steps capture a new one."""
        self.__dict__.pop("_step_graph", None)
        self.__dict__.pop("_step_graph_warm", None)


def _next_root(tensordict, drop, root_vals, fresh_only, mask, zero_extra) -> dict:
    """The entries of the next root (TorchRL's ``step_mdp`` then ``maybe_reset``), from the
    step's root ``tensordict`` and :meth:`FastStepAndReset._fused_step`'s outputs: the
    policy's (and a collector's) entries carried over, padded with 0 for reset robots where
    ``_reset`` does not give them; the observations and done flags from ``root_vals``; entries
    only ``_reset`` gives, 0 for the robots it did not reset."""
    root = {}
    for key, value in tensordict.items():  # the policy's entries, a collector's ...
        if key in drop or key in root_vals:
            continue
        if mask is not None:  # TorchRL's where(..., pad=0) for entries _reset does not give
            new = fresh_only.get(key)
            if new is not None:
                value = torch.where(_cond(mask, value), new, value)
            elif is_tensor_collection(value):
                value = value.apply(lambda x: x.masked_fill(_cond(zero_extra, x), 0))
            else:
                value = value.masked_fill(_cond(zero_extra, value), 0)
        elif is_tensor_collection(value):
            value = value.copy()
        root[key] = value
    root.update(root_vals)
    for key, new in fresh_only.items():
        if key not in root:
            root[key] = new.masked_fill(~_cond(mask, new), 0)
    return root


def _cond(m: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``m [N]`` shaped to broadcast over ``x [N, ...]``."""
    return m.reshape(*m.shape, *([1] * (x.ndim - m.ndim)))


