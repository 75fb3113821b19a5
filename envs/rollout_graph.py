"""``env.rollout`` as CUDA graphs of many steps, for fuzzyrl's envs (``cuda_graph=True``).

On a GPU, TorchRL's ``rollout`` is bound by the host: for each step it runs the policy, the
env's ``step_and_maybe_reset`` (one CUDA graph a step with :mod:`~fuzzyrl.envs.fast_mdp`) and
its TensorDict bookkeeping, and stacks the steps at the end. :class:`GraphRollout` replays
:attr:`~GraphRollout.rollout_chunk` steps -- the policy (or the random actions), the fused
step, the masked reset, the next root -- from one captured graph (:class:`_RolloutChunk`); each
step's entries go to graph-owned buffers ``[chunk, N, ...]`` and, once a chunk, one copy a key
into the rollout's ``[N, T, ...]``. The entries are TorchRL's, entry for entry (the ``gpu``
tests compare the rollout graph, a graph a step, the launched rollout and TorchRL's own path;
CPU tests run the same plumbing with a stand-in capture). Measured on an H100
(``BENCHMARKS.md``, "GPU", sixth session): the rollout of P1 robots at 0.37-0.39 of the raw
simulator step at 65 536 robots, 0.50 at 262 144, 0.60 at 1 M (a graph a step: 0.20 / 0.26 /
0.22).

Used where :meth:`GraphRollout.rollout` says (a rollout that does not stop at done, from a
fresh reset, without callbacks); anything else is TorchRL's own ``rollout``.
"""

from __future__ import annotations

import warnings

import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection

from .fast_mdp import _next_root

__all__ = ["GraphRollout"]


class GraphRollout:
    """Mixin (before :class:`~fuzzyrl.envs.fast_mdp.FastStepAndReset` in the bases): TorchRL's
    ``rollout`` from CUDA graphs of many steps (see the module docstring)."""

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
                chunk = _RolloutChunk(self, act, root, out.get("next")[:, 0], K, _write_only(policy, self.action_keys))
            except Exception as err:  # noqa: BLE001 -- any capture failure: step without it
                warnings.warn(f"rollout graph: capturing {K} steps with this policy failed ({err!r}); "
                              "the rollout steps one graph at a time", RuntimeWarning, stacklevel=4)
                chunk = False
        self.__dict__["_rollout_graph"] = (policy, layout, chunk)
        return chunk

    def release_graph(self) -> None:
        """Drop the captured step and rollout graphs; the next steps capture new ones."""
        self.__dict__.pop("_rollout_graph", None)
        super().release_graph()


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
    """``dst.copy_(src)`` for each pair: the dense pairs of one dtype in a single
    ``torch._foreach_copy_``, the others one by one. On CUDA the multi-tensor kernel is slower
    than one small copy (9 µs against 1.2 µs at 65 536 rows on an H100: few blocks), but it is
    one graph node instead of several: the rollout graph's wall time fell with it."""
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


def _write_only(policy, action_keys) -> frozenset:
    """The root entries ``policy`` writes without reading them (None: TorchRL's random
    actions, the env's ``action_keys``); empty where its keys are not known."""
    if policy is None:
        return frozenset(action_keys)
    ins, outs = getattr(policy, "in_keys", None), getattr(policy, "out_keys", None)
    if ins is None or outs is None or not all(isinstance(k, str) for k in (*ins, *outs)):
        return frozenset()
    return frozenset(outs) - frozenset(ins)
