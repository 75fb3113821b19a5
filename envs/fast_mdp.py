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

With ``env.cuda_graph = True`` on CUDA each step replays one CUDA graph, and
:meth:`FastStepAndReset.rollout` (``break_when_any_done=False`` from a fresh reset) replays
:attr:`~FastStepAndReset.rollout_chunk` steps at a time from one graph with the policy in it
(:class:`_RolloutChunk`): the host launches a graph and copies a key a chunk instead of doing
TorchRL's per-step work; the entries are the same, entry for entry.

Anything outside that case takes TorchRL's own path, unchanged: a lazily stacked or nested-key
layout, ``"_step"`` partial steps, a preset ``"next"``, ``run_type_checks``, a post-step hook,
native auto-reset, ``env.compile()``, a TensorDict on another device.
"""

from __future__ import annotations

import contextlib
import warnings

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
        """Drop the captured step and rollout graphs; the next steps capture new ones."""
        self.__dict__.pop("_step_graph", None)
        self.__dict__.pop("_step_graph_warm", None)
        self.__dict__.pop("_rollout_graph", None)

    # ---- rollouts as graphs of several steps (cuda_graph=True) ----------------------------
    #: Steps of a rollout replayed from one CUDA graph (``cuda_graph=True``); 0 or 1: one
    #: graph a step, the policy outside it. Each step's entries go to graph-owned buffers
    #: ``[chunk, N, ...]`` (per chunk, one copy a key into the rollout's ``[N, T, ...]``).
    rollout_chunk: int = 32
    #: the most bytes of a rollout graph's buffers (about two steps of entries a step of the
    #: chunk); the chunk is cut to fit, and below 2 steps each step replays its own graph
    rollout_stage_bytes: int = 8 << 30

    def rollout(self, max_steps: int, policy=None, callback=None, *, auto_reset: bool = True,
                break_when_any_done: bool | None = None, tensordict=None, **kwargs) -> TensorDictBase:
        """TorchRL's :meth:`~torchrl.envs.EnvBase.rollout`. With ``cuda_graph=True`` on CUDA, a
        rollout that does not stop at done (``break_when_any_done=False``) from a fresh reset
        (``auto_reset``, no ``tensordict``, ``callback``, ``actions``, ``out``,
        ``set_truncated``, ``storing_device``, ``auto_cast_to_device`` or ``set_state``) replays
        :attr:`rollout_chunk` steps at a time from one CUDA graph, the policy in it (random
        actions without one): one graph launch and a copy a key per chunk instead of TorchRL's
        per-step work. The policy must then be capturable (no host reads, fixed output shapes;
        its parameters are read in place, so an optimiser's updates are seen); if capturing
        fails, a warning says why and the steps run one graph each. The entries are TorchRL's,
        entry for entry; the first step and the last ``< rollout_chunk`` ones run without the
        rollout graph (the last as TorchRL's ``env.step``, so done robots are left for the
        next call to reset, as TorchRL does)."""
        if self._graph_rollout_ok(max_steps, callback, auto_reset, break_when_any_done, tensordict, kwargs):
            return self._graph_rollout(max_steps, policy, bool(kwargs.get("trust_policy", False)))
        return super().rollout(max_steps, policy, callback, auto_reset=auto_reset,
                               break_when_any_done=break_when_any_done, tensordict=tensordict, **kwargs)

    def _graph_rollout_ok(self, max_steps, callback, auto_reset, break_when_any_done, tensordict, kw) -> bool:
        storing = kw.get("storing_device")
        return (
            self._use_graph()
            and int(self.rollout_chunk) > 1
            and max_steps > int(self.rollout_chunk) + 1
            and callback is None
            and auto_reset
            and tensordict is None
            and break_when_any_done is False
            and not kw.get("break_when_all_done")
            and kw.get("actions") is None
            and not kw.get("auto_cast_to_device", False)
            and not kw.get("set_truncated", False)
            and not kw.get("set_state", False)
            and kw.get("out") is None
            and (storing is None or torch.device(storing) == self.device)
            and self._fast_env_ok()
        )

    def _graph_rollout(self, max_steps: int, policy, trust_policy: bool) -> TensorDictBase:
        """The rollout of :meth:`rollout`'s graph case: ``TensorDict [N, T]`` named
        ``(..., "time")``, as TorchRL's ``_rollout_nonstop`` and ``torch.stack`` give it."""
        from torchrl.envs.utils import _make_compatible_policy

        act = self.rand_action
        if policy is not None:
            act = _make_compatible_policy(policy, self.observation_spec, env=self, fast_wrap=True,
                                          trust_policy=trust_policy)
        T, K = int(max_steps), int(self.rollout_chunk)
        root, out, t, chunk = self.reset(), None, 0, None
        while t < T:
            if 0 < t and t + K < T and chunk is not False:
                if chunk is None:
                    chunk = self._rollout_chunk_graph(policy, act, root, out, K)
                if chunk:
                    root = chunk.run(root, out, t)
                    t += K
                    continue
            root.update(act(root))
            if t == T - 1:  # TorchRL's last step: env.step, no reset
                stepped, root = self.step(root), None
            else:  # without a rollout graph, a graph a step
                stepped, root = self._fast_step_and_reset(root, graph=chunk is False)
            if out is None:
                out = stepped.apply(lambda x: x.new_empty((x.shape[0], T, *x.shape[1:])),
                                    batch_size=[*self.batch_size, T])
                step_bytes = sum(x[:, 0].numel() * x.element_size() for x in out.values(True, True))
                K = min(K, int(self.rollout_stage_bytes) // max(2 * step_bytes, 1))
                chunk = False if K < 2 else None
            out[:, t].update_(stepped)
            t += 1
        return out.refine_names(..., "time")

    def _rollout_chunk_graph(self, policy, act, root: TensorDictBase, out: TensorDictBase, K: int):
        """The cached :class:`_RolloutChunk` for ``policy`` and this root layout, captured on
        first use; False (after a warning) where the layout or the capture does not allow one."""
        entries = tuple((k, v.shape, v.dtype) for k, v in root.items(include_nested=True, leaves_only=True))
        layout = (entries, K)
        cached = self.__dict__.get("_rollout_graph")
        if cached is not None and cached[0] is policy and cached[1] == layout:
            return cached[2]
        self.__dict__.pop("_rollout_graph", None)  # free the old graph's buffers first
        if any(is_tensor_collection(v) for v in root.values()):
            chunk = False  # a nested entry: the eager path keeps TorchRL's layout
        else:
            try:
                chunk = _RolloutChunk(self, act, root, out.get("next")[:, 0], K, _write_only(policy))
            except Exception as err:  # noqa: BLE001 -- any capture failure: step without it
                warnings.warn(f"rollout graph: capturing {K} steps with this policy failed ({err!r}); "
                              "the rollout steps one graph at a time", RuntimeWarning, stacklevel=4)
                chunk = False
        self.__dict__["_rollout_graph"] = (policy, layout, chunk)
        return chunk


class _RolloutChunk:
    """``K`` steps of a rollout (policy, fused step, masked reset, the next root) captured as
    one CUDA graph over buffers it owns, a slot a step: ``root[key] [K + 1, N, ...]`` (slot
    ``k`` the root entries of step ``k``, slot ``K`` the root after the last, carried into slot
    0 at the next replay) and ``next[key] [K, N, ...]``: contiguous writes a step, one
    transposing copy a key and chunk into the rollout's ``[N, T, ...]``. (Slots as the second
    dimension, strided writes a step and a block copy a chunk, measured slower on an H200:
    0.27 / 0.42 of the raw step at 65 536 / 1 M robots against 0.32 / 0.63.)"""

    def __init__(self, env, act, root: TensorDictBase, nxt: TensorDictBase, K: int, written=()):
        self.env, self.K = env, K

        def empty(x, n):
            return torch.empty((n, *x.shape), dtype=x.dtype, device=x.device)

        self.root = {key: empty(v, K + 1) for key, v in root.items()}
        self.next = {key: empty(v, K) for key, v in nxt.items()}
        slot = self.slot
        drop, take = env._fast_mdp_plan()
        # entries the policy writes without reading: the carried value would be overwritten;
        # after a masked reset that leaves the others as they were, the root's done flags are
        # all False (the reset robots' by the reset, the others' because they were not done)
        fixed = set(env.done_keys) if env._reset_gives_all else set()
        for key in fixed & set(self.root):
            self.root[key].zero_()
        self.carried = [key for key in self.root if key not in written and key not in fixed]
        pad = any(key not in take for key in self.carried)

        def steps():
            _copy_all([(slot(self.root[key], 0), slot(self.root[key], K)) for key in self.carried])
            for k in range(K):
                views = {key: slot(buf, k) for key, buf in self.root.items()}
                td = TensorDict._new_unsafe(dict(views), batch_size=env.batch_size, device=env.device)
                with env._state_views(env._reset_gives_all):
                    td.update(act(td))
                if set(td.keys()) != set(views):
                    raise KeyError(f"the policy's entries changed: {sorted(set(td.keys()) ^ set(views))}")
                for key, view in views.items():
                    value = td._get_str(key, None)
                    if value is not view:
                        view.copy_(value)

                def record(nxt_vals, k=k):
                    _copy_all([(slot(buf, k), nxt_vals[key]) for key, buf in self.next.items()])

                _, *rest = env._fused_step(td, take, True, record=record, pad=pad)
                new_root = _next_root(td, drop, *rest)
                _copy_all([(slot(self.root[key], k + 1), new_root[key]) for key in self.carried])
            return ()

        self.replay = env._capture(steps)[0]

    @staticmethod
    def slot(buf: torch.Tensor, k) -> torch.Tensor:
        """Slot ``k`` of a buffer, ``[N, ...]``; for a slice of slots ``[N, len, ...]``."""
        return buf[k] if isinstance(k, int) else buf[k].transpose(0, 1)

    def run(self, root: TensorDictBase, out: TensorDictBase, t: int) -> TensorDictBase:
        """Steps ``t .. t + K - 1`` from ``root``: replay, then the entries into ``out[:, t:t+K]``;
        the next root (views of slot ``K``, valid until the next replay)."""
        K, slot = self.K, self.slot
        for key in self.carried:
            carry, value = slot(self.root[key], K), root._get_str(key, None)
            if value.data_ptr() != carry.data_ptr():  # not already the carry slot
                carry.copy_(value)
        self.replay()
        span = slice(t, t + K)
        nxt = out._get_str("next", None)
        for key, buf in self.root.items():
            out._get_str(key, None)[:, span].copy_(slot(buf, slice(0, K)))
        for key, buf in self.next.items():
            nxt._get_str(key, None)[:, span].copy_(slot(buf, slice(0, K)))
        return TensorDict._new_unsafe({key: slot(buf, K) for key, buf in self.root.items()},
                                      batch_size=self.env.batch_size, device=self.env.device)


def _copy_all(pairs) -> None:
    """``dst.copy_(src)`` for each pair: the dense pairs of one dtype and one layout in a single
    ``torch._foreach_copy_`` (one kernel on CUDA instead of one each), the others one by one."""
    groups: dict = {}
    for dst, src in pairs:
        if src.dtype == dst.dtype and src.is_contiguous() and dst.is_contiguous():
            groups.setdefault(dst.dtype, []).append((dst, src))
        else:
            dst.copy_(src)
    for group in groups.values():
        if len(group) == 1:
            group[0][0].copy_(group[0][1])
        else:
            torch._foreach_copy_([d for d, _ in group], [s for _, s in group])


def _write_only(policy) -> frozenset:
    """The root entries ``policy`` writes without reading them (None: TorchRL's random
    actions, ``"action"``); empty where its keys are not known."""
    if policy is None:
        return frozenset({"action"})
    ins, outs = getattr(policy, "in_keys", None), getattr(policy, "out_keys", None)
    if ins is None or outs is None or not all(isinstance(k, str) for k in (*ins, *outs)):
        return frozenset()
    return frozenset(outs) - frozenset(ins)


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


