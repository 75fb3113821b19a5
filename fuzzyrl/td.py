"""Tabular TD learning for P independent learners at once: Q-learning, Q(lambda), fuzzy Q.

Every learner p owns a Q-table ``q[p]`` of S states by A actions (and, for Q(lambda), a trace
table ``e[p]`` of the same shape); one call updates all P learners with one transition each,
with gather/scatter and masks, no Python loop over learners, states or actions. The functions
are pure (new tensors out unless ``inplace=True``); :class:`fuzzyrl.tabular_q.TabularQ` only owns
the ``q``/``e`` buffers and calls them. TensorDict policies over a ``TabularQ`` are in
:mod:`fuzzyrl.policies` (TorchRL is not imported here).

Shapes: ``q, e: [P, S, A]``; ``s, a, s_next: [P]`` long; ``r: [P]`` float; ``done: [P]`` bool.
``alpha``, ``gamma``, ``lam`` are floats or ``[P]`` tensors (a hyper-parameter per learner).

Semi-Markov decisions (temporally extended actions). A decision taken in ``s`` may last k >= 1
ticks (P2: until the feature state changes). The update happens when it ends, with

    R = r_1 + gamma r_2 + ... + gamma^(k-1) r_k      (reward discounted *within* the decision;
                                                      :func:`smdp_accumulate` builds it per tick)
    delta = R + gamma^k max_b Q(s_next, b) - Q(s, a)  (no bootstrap where ``done``)

and, for Q(lambda), the traces decay by ``gamma^k lam`` after the update: gamma^k is the true
discount between the two decision points, lam is applied once per *decision* (a per-tick lam^k
would wipe the traces of long behaviours). With k = 1 everything is the ordinary one-step form.

Q(lambda) with replacing traces, per decision (``done`` = terminal, ``truncated`` = time limit):

    e(s, a) = 1                                  (replacing; other pairs keep their trace)
    Q += alpha delta e                           (all pairs)
    e *= gamma^k lam;  e = 0 where done or truncated

That is the *naive* (uncut) Q(lambda) that P2 states and MushroomRL's ``QLambda``
implements. Watkins' Q(lambda) is the option ``greedy_taken``: where the action ``a`` being
updated was not greedy when chosen, the traces of all earlier pairs are cut (set to 0) before
``e(s, a) = 1``, so a TD error never flows back across an exploratory action.

>>> q = torch.zeros(2, 3, 2)                 # P=2 learners, S=3 states, A=2 actions
>>> e = torch.zeros_like(q)
>>> s, a, s1 = torch.tensor([0, 1]), torch.tensor([1, 0]), torch.tensor([1, 2])
>>> r, done = torch.tensor([0.0, 1.0]), torch.tensor([False, True])
>>> q, e = q_lambda_update(q, e, s, a, r, s1, done, alpha=0.5, gamma=0.9, lam=0.8)
>>> q[1]                                     # learner 1: Q(1, 0) += 0.5 * (1 - 0)
tensor([[0.0000, 0.0000],
        [0.5000, 0.0000],
        [0.0000, 0.0000]])
>>> e[0, 0]                                  # learner 0: trace 1, decayed by gamma lam = 0.72
tensor([0.0000, 0.7200])
>>> e[1].abs().sum()                         # learner 1's episode ended: traces cleared
tensor(0.)
"""

from __future__ import annotations

import functools

import torch
from torch import Tensor

__all__ = [
    "epsilon_greedy",
    "fuzzy_q_update",
    "fuzzy_q_value",
    "greedy",
    "is_greedy",
    "q_lambda_update",
    "q_learning_replay",
    "q_learning_update",
    "smdp_accumulate",
    "td_error",
]

Scalar = float | Tensor


# --------------------------------------------------------------------------- validation


def _shape(x: Tensor) -> list[int]:
    return list(x.shape)


def _check_table(name: str, q: Tensor) -> None:
    if not isinstance(q, Tensor) or q.dim() != 3 or not q.is_floating_point():
        got = _shape(q) if isinstance(q, Tensor) else type(q).__name__
        raise ValueError(f"{name} must be a floating [P, S, A] tensor, got {got}")


def _check_vec(name: str, x, shape: list[int], kind: str) -> None:
    """``kind``: 'index' (integer), 'float' or 'bool'."""
    if not isinstance(x, Tensor):
        raise ValueError(f"{name} must be a tensor of shape {shape}, got {type(x).__name__}")
    if _shape(x) != shape:
        raise ValueError(f"{name} must have shape {shape}, got {_shape(x)}")
    ok = {
        "index": not x.is_floating_point() and not x.is_complex() and x.dtype != torch.bool,
        "float": x.is_floating_point(),
        "bool": x.dtype == torch.bool,
    }[kind]
    if not ok:
        want = {"index": "an integer", "float": "a floating", "bool": "a bool"}[kind]
        raise ValueError(f"{name} must be {want} tensor, got dtype {x.dtype}")


def _check_index(name: str, x: Tensor, n: int, what: str) -> None:
    if x.numel() and (int(x.min()) < 0 or int(x.max()) >= n):
        raise ValueError(
            f"{name} must be {what} indices in [0, {n - 1}], got values in "
            f"[{int(x.min())}, {int(x.max())}]"
        )


def _check_range(name: str, x: Scalar, P: int, low: float, high: float, low_open: bool) -> None:
    interval = f"{'(' if low_open else '['}{low:g}, {high:g}]"
    if isinstance(x, Tensor):
        if _shape(x) not in ([], [P]):
            raise ValueError(f"{name} must be a float or a [P] = [{P}] tensor, got {_shape(x)}")
        lo, hi = float(x.min()), float(x.max())
    else:
        lo = hi = float(x)
    ok = (lo > low if low_open else lo >= low) and hi <= high  # False for NaN
    if not ok:
        got = x.tolist() if isinstance(x, Tensor) else x
        raise ValueError(f"{name} must be in {interval}, got {got}")


def _check_k(k, P: int) -> None:
    if isinstance(k, Tensor):
        _check_vec("k", k, [P], "index")
        if k.numel() and int(k.min()) < 1:
            raise ValueError(f"k (decision length in ticks) must be >= 1, got min {int(k.min())}")
    elif isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ValueError(
            f"k (decision length in ticks) must be an int >= 1 or a [P] tensor, got {k!r}"
        )


def _check_transition(q, s, a, r, s_next, done, alpha, gamma, k, mask, shape=None) -> None:
    """Shared checks; ``shape`` is the shape of s, a, ... ([P] by default, [P, T] for replay)."""
    _check_table("q", q)
    P, S, A = q.shape
    shape = [P] if shape is None else shape
    for name, x, kind in (
        ("s", s, "index"),
        ("a", a, "index"),
        ("r", r, "float"),
        ("s_next", s_next, "index"),
        ("done", done, "bool"),
    ):
        _check_vec(name, x, shape, kind)
    if mask is not None:
        _check_vec("mask", mask, shape, "bool")
    if r.numel() and not bool(torch.isfinite(r).all()):  # a NaN reward would spread through the table
        bad = tuple(int(v) for v in torch.nonzero(~torch.isfinite(r))[0])
        raise ValueError(f"r (reward) must be finite, got {float(r[bad])} at index {bad}")
    _check_index("s", s, S, "state")
    _check_index("s_next", s_next, S, "state")
    _check_index("a", a, A, "action")
    _check_range("alpha", alpha, P, 0.0, 1.0, low_open=True)
    _check_range("gamma", gamma, P, 0.0, 1.0, low_open=False)
    if len(shape) == 1:
        _check_k(k, P)
    elif isinstance(k, Tensor):
        _check_vec("k", k, shape, "index")
        if k.numel() and int(k.min()) < 1:
            raise ValueError(f"k (decision length in ticks) must be >= 1, got min {int(k.min())}")
    else:
        _check_k(k, P)


def _vec(x: Scalar, like: Tensor) -> Scalar:
    return x.to(like.dtype) if isinstance(x, Tensor) else x


def _gamma_k(gamma: Scalar, k, like: Tensor) -> Scalar:
    """gamma^k: a float when both are Python numbers, else a [P] tensor."""
    if isinstance(k, Tensor):
        return torch.pow(
            _vec(gamma, like) if isinstance(gamma, Tensor) else gamma, k.to(like.dtype)
        )
    return _vec(gamma, like) ** k


# --------------------------------------------------------------------------- core maths
#
# The tables are addressed through flat offsets into the contiguous [P, S, A] storage
# (``take`` / ``index_select`` / ``index_fill_``; advanced indexing ``q[p, s, a]`` costs several
# times these). At P = 1024, S x A = 80 one Q(lambda) update is ~17 kernels and op overhead,
# not memory, is its cost (benchmarks/td_qlambda.py). Arithmetic is done in the reference's
# order (tests/oracles/td_reference.py) with no fused multiply-add (``add(alpha=)`` and
# ``addcmul`` use FMA on CPU), so with float hyper-parameters float64 tables agree with the
# plain per-step reference bit for bit.


@functools.lru_cache(maxsize=32)
def _bases(P: int, S: int, A: int, device: torch.device) -> tuple[Tensor, Tensor]:
    """``p S A`` and ``p S`` for p < P (read-only; cached: two fewer ops per update)."""
    return torch.arange(0, P * S * A, S * A, device=device), torch.arange(
        0, P * S, S, device=device
    )


def _index(q: Tensor, s: Tensor, a: Tensor, s_next: Tensor) -> tuple[Tensor, Tensor]:
    """Flat offsets of (p, s, a) in ``q.view(-1)`` and rows of (p, s_next) in ``q.view(-1, A)``."""
    P, S, A = q.shape
    base_sa, base_s = _bases(P, S, A, q.device)
    return torch.add(a, s, alpha=A).add_(base_sa), base_s + s_next


def _td(
    q: Tensor, idx: Tensor, r: Tensor, row_next: Tensor, done: Tensor, gamma: Scalar, k
) -> Tensor:
    """delta = r + gamma^k max_b q[s_next, b] (0 where done) - q[s, a], as a new [P] tensor."""
    v = q.view(-1, q.shape[-1]).index_select(0, row_next).amax(-1).masked_fill_(done, 0.0)
    v.mul_(_gamma_k(gamma, k, q))
    return v.add_(r.to(q.dtype)).sub_(q.view(-1).take(idx))  # (r + gk v) - q_sa


def td_error(
    q: Tensor,
    s: Tensor,
    a: Tensor,
    r: Tensor,
    s_next: Tensor,
    done: Tensor,
    gamma: Scalar,
    k: int | Tensor = 1,
) -> Tensor:
    """SMDP TD error ``R + gamma^k max_b q[s_next, b] (0 where done) - q[s, a]``: ``[P]``.

    ``q: [P, S, A]``, ``s, a, s_next: [P]`` long, ``r: [P]`` the reward of the decision (already
    discounted within it, see :func:`smdp_accumulate`), ``done: [P]`` bool (terminal: no
    bootstrap), ``k``: int or ``[P]`` long, the decision's length in ticks. No validation.
    """
    q = q.contiguous()
    idx, row_next = _index(q, s, a, s_next)
    return _td(q, idx, r, row_next, done, gamma, k)


def _out(x: Tensor, inplace: bool, name: str) -> Tensor:
    if not inplace:
        return x.clone(memory_format=torch.contiguous_format)
    if not x.is_contiguous():
        raise ValueError(f"{name} must be contiguous for inplace=True")
    return x


def q_learning_update(
    q: Tensor,
    s: Tensor,
    a: Tensor,
    r: Tensor,
    s_next: Tensor,
    done: Tensor,
    alpha: Scalar,
    gamma: Scalar,
    k: int | Tensor = 1,
    *,
    mask: Tensor | None = None,
    inplace: bool = False,
    check: bool = True,
) -> Tensor:
    """One-step (SMDP) Q-learning for P learners: ``q[p, s, a] += alpha delta``. Returns ``q``.

    Args:
        q: ``[P, S, A]`` Q-tables (floating).
        s, a: ``[P]`` long, the state where the decision was taken and the action (behaviour).
        r: ``[P]`` float, the decision's reward ``r_1 + gamma r_2 + ... + gamma^(k-1) r_k``.
        s_next: ``[P]`` long, the state where the decision ended.
        done: ``[P]`` bool, ``s_next`` is terminal (no bootstrap).
        alpha: learning rate in (0, 1]; gamma: discount in [0, 1] (floats or ``[P]``).
        k: int or ``[P]`` long >= 1, ticks the decision took (bootstrap discount gamma^k).
        mask: ``[P]`` bool, learners whose decision ended now (others unchanged); None = all.
        inplace: update ``q`` (contiguous) in place and return it.
        check: validate shapes, dtypes, index and parameter ranges (a few host syncs; pass
            False in a hot loop once the inputs are known to be right).
    """
    if check:
        _check_transition(q, s, a, r, s_next, done, alpha, gamma, k, mask)
    out = _out(q, inplace, "q")
    idx, row_next = _index(out, s, a, s_next)
    step = _td(out, idx, r, row_next, done, gamma, k).mul_(_vec(alpha, out))
    if mask is not None:
        step.masked_fill_(~mask, 0.0)
    flat = out.view(-1)
    flat.index_copy_(0, idx, flat.take(idx).add_(step))  # q_sa + alpha delta
    return out


_NATIVE_OK: list[bool] = []  # [available], filled on first use


def _use_native(q: Tensor, s: Tensor, native: bool | None) -> bool:
    """Whether this call goes to the fused C kernel (see ``native`` in :func:`q_lambda_update`)."""
    fits = q.device.type == "cpu" and s.device.type == "cpu" and q.dtype in (torch.float32, torch.float64)
    if not _NATIVE_OK:
        from .td_native import native_available

        _NATIVE_OK.append(native_available())
    if native:
        if not fits:
            raise ValueError(f"native=True needs float32/float64 CPU tables, got {q.dtype} on {q.device}")
        if not _NATIVE_OK[0]:
            from .td_native import KERNEL

            raise RuntimeError(f"native=True but the fused Q(lambda) kernel is unavailable: {KERNEL.error}")
    return fits and _NATIVE_OK[0]


def q_lambda_update(
    q: Tensor,
    e: Tensor,
    s: Tensor,
    a: Tensor,
    r: Tensor,
    s_next: Tensor,
    done: Tensor,
    alpha: Scalar,
    gamma: Scalar,
    lam: Scalar,
    k: int | Tensor = 1,
    greedy_taken: Tensor | None = None,
    *,
    truncated: Tensor | None = None,
    mask: Tensor | None = None,
    inplace: bool = False,
    check: bool = True,
    native: bool | None = None,
) -> tuple[Tensor, Tensor]:
    """On-line (SMDP) Q(lambda) with replacing traces for P learners. Returns ``(q, e)``.

    Per learner (see the module docstring): ``delta`` as in :func:`td_error`; traces cut where
    ``greedy_taken`` is False (Watkins); ``e(s, a) = 1``; ``Q += alpha delta e``;
    ``e *= gamma^k lam``; ``e = 0`` where ``done`` or ``truncated``. The returned ``e`` is ready
    for the next decision.

    Args:
        q, e: ``[P, S, A]`` Q-tables and eligibility traces (same shape and dtype).
        s, a, r, s_next, done, alpha, gamma, k, mask: as in :func:`q_learning_update`.
        lam: trace decay in [0, 1] per decision (float or ``[P]``).
        greedy_taken: ``[P]`` bool or None. None (default): naive Q(lambda), P2's form, never
            cut. Given: Watkins' Q(lambda); False means ``a`` was exploratory when chosen (use
            :func:`is_greedy` on the values it was chosen from), which cuts earlier traces.
        truncated: ``[P]`` bool, the episode ended by a time limit: bootstrap kept, traces
            cleared. None = no truncation.
        inplace: update ``q`` and ``e`` (contiguous) in place.
        check: validate as :func:`q_learning_update` does, plus e, lam, greedy_taken, truncated.
        native: None (default): on CPU with float32/float64 tables use the fused C kernel of
            :mod:`fuzzyrl.td_native` when it compiled (bit-identical to torch, ~4x faster at
            P = 1024), else torch; False: always torch; True: the kernel (error if unavailable).
    """
    if check:
        _check_transition(q, s, a, r, s_next, done, alpha, gamma, k, mask)
        P = q.shape[0]
        if not isinstance(e, Tensor) or e.shape != q.shape or e.dtype != q.dtype:
            got = (_shape(e), e.dtype) if isinstance(e, Tensor) else type(e).__name__
            raise ValueError(f"e must have q's shape {_shape(q)} and dtype {q.dtype}, got {got}")
        _check_range("lam", lam, P, 0.0, 1.0, low_open=False)
        if greedy_taken is not None:
            _check_vec("greedy_taken", greedy_taken, [P], "bool")
        if truncated is not None:
            _check_vec("truncated", truncated, [P], "bool")
    P = q.shape[0]
    out_q, out_e = _out(q, inplace, "q"), _out(e, inplace, "e")
    if native is not False and _use_native(out_q, s, native):
        from .td_native import q_lambda_native_

        gk = _gamma_k(gamma, k, q)
        decay = gk * _vec(lam, q)  # float or [P]; the kernel zeroes it where done / truncated
        q_lambda_native_(out_q, out_e, s, a, r, s_next, done, _vec(alpha, q), gk, decay,
                         greedy_taken, truncated, mask)  # fmt: skip
        return out_q, out_e
    idx, row_next = _index(out_q, s, a, s_next)
    step = _td(out_q, idx, r, row_next, done, gamma, k).mul_(_vec(alpha, q))
    # trace decay after the update: gamma^k lam, 0 at the end of an episode
    ended = done if truncated is None else done | truncated
    decay = _gamma_k(gamma, k, q) * _vec(lam, q)  # float or [P]
    if isinstance(decay, Tensor):
        decay = decay.masked_fill(ended, 0.0)
    else:
        decay = torch.full((P,), decay, dtype=q.dtype, device=q.device).masked_fill_(ended, 0.0)
    if greedy_taken is not None:  # Watkins: cut before e(s, a) = 1
        cut = ~greedy_taken if mask is None else mask & ~greedy_taken
        out_e.masked_fill_(cut.view(P, 1, 1), 0.0)
    flat_e = out_e.view(-1)
    if mask is None:
        flat_e.index_fill_(0, idx, 1.0)
    else:
        step.masked_fill_(~mask, 0.0)
        flat_e.index_copy_(0, idx, flat_e.take(idx).masked_fill_(mask, 1.0))
        decay = decay.masked_fill(~mask, 1.0)
    # q + e (alpha delta), then e (gamma^k lam): the reference's order, no FMA
    out_q.add_(out_e * step.view(P, 1, 1))
    out_e.mul_(decay.view(P, 1, 1))
    return out_q, out_e


def q_learning_replay(
    q: Tensor,
    s: Tensor,
    a: Tensor,
    r: Tensor,
    s_next: Tensor,
    done: Tensor,
    alpha: Scalar,
    gamma: Scalar,
    k: int | Tensor = 1,
    *,
    mask: Tensor | None = None,
    sweeps: int = 1,
    backward: bool = False,
    inplace: bool = False,
    check: bool = True,
) -> Tensor:
    """Off-line one-step Q-learning over recorded transitions, all P learners at once.

    P2's end-of-lesson update: the lesson's decisions are replayed through
    :func:`q_learning_update`, ``sweeps`` times, in time order (or reversed with ``backward``,
    which carries a final reward back through a whole lesson in one sweep).

    Args:
        q: ``[P, S, A]``.
        s, a, s_next: ``[P, T]`` long; r: ``[P, T]`` float; done: ``[P, T]`` bool.
        k: int or ``[P, T]`` long decision lengths.
        mask: ``[P, T]`` bool, valid transitions (lessons of different lengths padded to T).
        alpha, gamma: as in :func:`q_learning_update`.
        sweeps: passes over the data (>= 1).
    Returns ``q`` after the replay.
    """
    if check:
        if not isinstance(s, Tensor) or s.dim() != 2:
            raise ValueError(
                f"s must have shape [P, T], got {_shape(s) if isinstance(s, Tensor) else s}"
            )
        _check_transition(
            q, s, a, r, s_next, done, alpha, gamma, k, mask, shape=[q.shape[0], s.shape[1]]
        )
        if isinstance(sweeps, bool) or not isinstance(sweeps, int) or sweeps < 1:
            raise ValueError(f"sweeps must be an int >= 1, got {sweeps!r}")
    out = q if inplace else q.clone()
    T = s.shape[1]
    order = range(T - 1, -1, -1) if backward else range(T)
    for _ in range(sweeps):
        for t in order:
            kt = k[:, t] if isinstance(k, Tensor) else k
            mt = None if mask is None else mask[:, t]
            q_learning_update(
                out,
                s[:, t],
                a[:, t],
                r[:, t],
                s_next[:, t],
                done[:, t],
                alpha,
                gamma,
                kt,
                mask=mt,
                inplace=True,
                check=False,
            )
    return out


def smdp_accumulate(
    ret: Tensor, k: Tensor, r: Tensor, gamma: Scalar, *, start: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """Add one tick's reward to the running decision reward: ``ret += gamma^k r; k += 1``.

    ``ret: [P]`` float, the discounted reward of the current decision so far; ``k: [P]`` long,
    its ticks so far; ``r: [P]`` this tick's reward; ``start: [P]`` bool, a new decision began
    at this tick (its sum restarts: ``ret = r, k = 1``). When a decision ends, pass ``ret`` and
    ``k`` to the update as ``r`` and ``k``. Returns ``(ret, k)``.
    """
    if start is not None:
        ret = torch.where(start, 0.0, ret)
        k = torch.where(start, 0, k)
    g = torch.pow(_vec(gamma, ret) if isinstance(gamma, Tensor) else gamma, k.to(ret.dtype))
    return ret + g * r.to(ret.dtype), k + 1


# --------------------------------------------------------------------------- action selection


def greedy(q_s: Tensor) -> Tensor:
    """``q_s: [..., A]`` -> ``[...]`` long argmax (ties: the lowest action index)."""
    return torch.argmax(q_s, dim=-1)


def is_greedy(q_s: Tensor, a: Tensor) -> Tensor:
    """``[...]`` bool: action ``a`` ``[...]`` ties the maximum of ``q_s`` ``[..., A]``."""
    return q_s.gather(-1, a.unsqueeze(-1)).squeeze(-1) == q_s.amax(-1)


def epsilon_greedy(q_s: Tensor, eps: Scalar, u: Tensor) -> Tensor:
    """epsilon-greedy choice from uniforms: ``[...]`` long actions.

    ``q_s: [..., A]`` action values; ``eps``: exploration probability in [0, 1], float or
    ``[...]``; ``u: [..., 2]`` uniforms in [0, 1) (e.g. ``KeyedRNG(seed, members).uniform((2,))``
    so each learner's choices do not depend on the batch): explore where ``u[..., 0] < eps``, then
    take action ``floor(u[..., 1] A)`` (uniform over all A, the greedy one included); else the
    greedy action (ties: the lowest index). Computed in float64 so a float reference agrees.
    """
    if not isinstance(u, Tensor) or _shape(u) != _shape(q_s)[:-1] + [2]:
        raise ValueError(
            f"u must have shape [..., 2] = {_shape(q_s)[:-1] + [2]}, got "
            f"{_shape(u) if isinstance(u, Tensor) else type(u).__name__}"
        )
    e = eps.double() if isinstance(eps, Tensor) else float(eps)
    if not isinstance(eps, Tensor) and not 0.0 <= e <= 1.0:
        raise ValueError(f"eps must be in [0, 1], got {eps}")
    A = q_s.shape[-1]
    u = u.double()
    rand = (u[..., 1] * A).floor().long().clamp_max(A - 1)
    return torch.where(u[..., 0] < e, rand, greedy(q_s))


# --------------------------------------------------------------------------- fuzzy Q


def fuzzy_q_value(q: Tensor, phi: Tensor, a_rule: Tensor) -> Tensor:
    """Global Q of a fuzzy Q-learner: ``sum_r phi_r q[r, a_r]``, ``[P]``.

    ``q: [P, R, A]`` each rule's candidate-action values; ``phi: [P, R]`` normalised firing
    (rows sum to 1); ``a_rule: [P, R]`` long, each rule's chosen action.
    """
    return (phi * q.gather(-1, a_rule.unsqueeze(-1)).squeeze(-1)).sum(-1)


def fuzzy_q_update(
    q: Tensor,
    phi: Tensor,
    a_rule: Tensor,
    r: Tensor,
    phi_next: Tensor,
    done: Tensor,
    alpha: Scalar,
    gamma: Scalar,
    k: int | Tensor = 1,
    *,
    mask: Tensor | None = None,
    check: bool = True,
) -> Tensor:
    """Firing-weighted (fuzzy) Q-learning step (Glorennec / Jouffe): returns the new ``q``.

        Q(s, a)  = sum_r phi_r q[r, a_r]
        V(s')    = sum_r phi'_r max_b q[r, b]
        delta    = r + gamma^k V(s') (0 where done) - Q(s, a)
        q[r, a_r] += alpha delta phi_r          (every rule, in proportion to its firing)

    Args:
        q: ``[P, R, A]`` rule-action values.
        phi, phi_next: ``[P, R]`` normalised firing at s and at s' (rows sum to 1).
        a_rule: ``[P, R]`` long, the action each rule chose (e.g. :func:`epsilon_greedy` on q).
        r: ``[P]``; done: ``[P]`` bool; alpha, gamma, k, mask as in :func:`q_learning_update`.
    """
    if check:
        _check_table("q", q)
        P, R, A = q.shape
        _check_vec("phi", phi, [P, R], "float")
        _check_vec("phi_next", phi_next, [P, R], "float")
        _check_vec("a_rule", a_rule, [P, R], "index")
        _check_index("a_rule", a_rule, A, "action")
        _check_vec("r", r, [P], "float")
        _check_vec("done", done, [P], "bool")
        if mask is not None:
            _check_vec("mask", mask, [P], "bool")
        _check_range("alpha", alpha, P, 0.0, 1.0, low_open=True)
        _check_range("gamma", gamma, P, 0.0, 1.0, low_open=False)
        _check_k(k, P)
    v_next = torch.where(done, 0.0, (phi_next.to(q.dtype) * q.amax(-1)).sum(-1))
    delta = (
        r.to(q.dtype) + _gamma_k(gamma, k, q) * v_next - fuzzy_q_value(q, phi.to(q.dtype), a_rule)
    )
    step = _vec(alpha, q) * delta
    if mask is not None:
        step = torch.where(mask, step, 0.0)
    src = (step.unsqueeze(-1) * phi.to(q.dtype)).unsqueeze(-1)  # [P, R, 1]: alpha delta phi_r
    return q.scatter_add(-1, a_rule.unsqueeze(-1), src)
