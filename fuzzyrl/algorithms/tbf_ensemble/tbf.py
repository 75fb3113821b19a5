r"""Time-before-failure utilities (P4 eq 10-17): tabular Q over (state, action interval).

P4 ("Improving Time before a Robot Failure") learns, per learner, a table
:math:`Q(s, A(k))` whose value encodes the expected time before failure :math:`T_{bf}` when the
robot is in state ``s``, executes an action of interval ``A(k)`` and acts greedily thereafter:

.. math::

    Q = -e^{-T_{bf} / 50T}  \quad \text{(eq 10)}, \qquad
    T_{bf}(s, a) = -50 T \ln(-Q(s, A_a))  \quad \text{(eq 12)}, \qquad
    T_{bf}(s) = \max_k T_{bf}(s, A(k))  \quad \text{(eq 13)},

with ``T`` the control period (s). ``Q`` lies in ``(-1, 0)``: -1 is "fails now", 0 "never".

Two updates:

* one step (eq 16-17): :math:`Q(s_t, A_{a_t}) \leftarrow -e^{-1/50}` after a negative reward,
  else :math:`Q \mathrel{+}= \beta_L (e^{-1/50} \max_k Q(s_{t+1}, A(k)) - Q)`;
* episode based (P4 sec. II-C, "second stage"): the robot records ``(s, a)`` until it fails or
  a time limit passes; then, over the ``m + 1`` records, backwards from the newest,
  ``Tbf = T`` at a failure (else ``Tbf(s_newest)``) and
  ``Tbf <- lam (Tbf + T) + (1 - lam) Tbf(s_k)``; the record ``k`` is moved
  :math:`\Delta Q = \beta_L (-e^{-T_{bf}/50T} - Q)`.

Shapes (``DESIGN.md`` §2): tables are ``q [*P, K, A]`` (``P`` learners, flattened or not, ``K``
states = Fuzzy ART categories, ``A`` action intervals); per-learner indices ``[*P]`` long;
episodes ``[*P, H]`` (``H`` records, oldest first). Periods and times are seconds.

About the episode update. P4's loop, read literally, is ``O(m^2)``: it re-runs the backward
sweep for every record, oldest first, *after* updating the records before it, so a state that
recurs in the episode sees its own earlier update. :func:`backward_update_` computes all targets
in one backward sweep from the table as it stood at the end of the episode, then applies the
updates oldest first (repeated ``(s, a)`` pairs compound, as sequential updates do). The two
agree exactly when no state recurs within the episode; :func:`backward_update_literal_` is the
literal transcription (loops; for tests and small cases).

>>> q_from_tbf(torch.tensor(0.3), 0.3)          # failing within one period: -e^{-1/50}
tensor(-0.9802)
>>> round(float(tbf_from_q(q_from_tbf(torch.tensor(12.0), 0.3), 0.3)), 4)
12.0
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = [
    "TBF_SCALE",
    "q_from_tbf",
    "tbf_from_q",
    "state_tbf",
    "q_one_step_update_",
    "backward_tbf",
    "backward_update_",
    "backward_update_literal_",
]

TBF_SCALE = 50.0
"""P4's horizon factor: ``Q = -exp(-Tbf / (TBF_SCALE * T))``."""

_Q_MAX = -1e-30  # Q = 0 means Tbf = inf; clamp just below it so logs stay finite


def q_from_tbf(tbf: Tensor, period: float) -> Tensor:
    """Eq 10: ``Q = -exp(-tbf / (50 T))``.

    Args:
        tbf: ``[...]`` time before failure (s), >= 0.
        period: ``T``, the control period (s).

    Returns:
        ``[...]`` utilities in ``[-1, 0)``.
    """
    return -torch.exp(-tbf / (TBF_SCALE * period))


def tbf_from_q(q: Tensor, period: float) -> Tensor:
    """Eq 12: ``Tbf = -50 T ln(-Q)`` (s); ``Q`` is clamped to ``[-1, -1e-30]`` first."""
    return -TBF_SCALE * period * torch.log(-q.clamp(-1.0, _Q_MAX))


def state_tbf(q: Tensor, period: float) -> Tensor:
    """Eq 13: ``Tbf(s) = max_k Tbf(s, A(k))`` (s) for ``q [..., A] -> [...]``.

    ``Tbf`` grows with ``Q``, so this is ``tbf_from_q(q.max(-1))``.
    """
    return tbf_from_q(q.amax(dim=-1), period)


def _gather(q: Tensor, state: Tensor, action: Tensor) -> Tensor:
    """``q [P, K, A]``, ``state, action [P, ...]`` -> ``q[p, state, action]`` ``[P, ...]``."""
    p, k, a = q.shape
    flat = q.reshape(p, k * a)
    return flat.gather(1, (state * a + action).reshape(p, -1)).reshape(state.shape)


def _flat(q: Tensor) -> Tensor:
    if q.dim() < 2:
        raise ValueError(f"q must be [*P, K, A], got shape {tuple(q.shape)}")
    try:
        return q.view(-1, *q.shape[-2:])
    except RuntimeError:
        raise ValueError("q's leading (learner) dims must be viewable as one dim") from None


@torch.no_grad()
def q_one_step_update_(
    q: Tensor,
    state: Tensor,
    action: Tensor,
    reward: Tensor,
    next_state: Tensor,
    *,
    beta: float,
    mask: Tensor | None = None,
) -> Tensor:
    r"""Eq 16-17, in place: one transition per learner.

    .. math::

        Q(s, A_a) \leftarrow \begin{cases} -e^{-1/50} & r < 0 \\
        Q(s, A_a) + \beta_L (e^{-1/50} \max_k Q(s', A(k)) - Q(s, A_a)) & \text{otherwise}
        \end{cases}

    Args:
        q: ``[*P, K, A]`` table (updated in place).
        state, action: ``[*P]`` long, the state and the interval of the executed action.
        reward: ``[*P]`` (or broadcastable), the reward of the transition.
        next_state: ``[*P]`` long, ``s'`` (ignored where ``reward < 0``).
        beta: ``beta_L`` in [0, 1].
        mask: ``[*P]`` bool, learners to update (default all); entries with ``state < 0`` or,
            for ``reward >= 0``, ``next_state < 0`` are skipped too.

    Returns:
        ``q``.
    """
    flat = _flat(q)
    p, k, a = flat.shape
    s, act = state.reshape(p).long(), action.reshape(p).long()
    s1 = next_state.reshape(p).long()
    r = torch.as_tensor(reward, device=q.device).expand(state.shape).reshape(p)
    fail = r < 0
    ok = (s >= 0) & (act >= 0) & (fail | (s1 >= 0))
    if mask is not None:
        ok &= mask.reshape(p)
    sc, ac, s1c = s.clamp_min(0), act.clamp_min(0), s1.clamp_min(0)
    cur = _gather(flat, sc, ac)
    qmax_next = flat[torch.arange(p, device=q.device), s1c].amax(-1)
    decay = math.exp(-1.0 / TBF_SCALE)
    new = torch.where(fail, torch.full_like(cur, -decay), cur + beta * (decay * qmax_next - cur))
    idx = (sc * a + ac).unsqueeze(1)
    flat.view(p, k * a).scatter_(1, idx, torch.where(ok, new, cur).unsqueeze(1))
    return q


def backward_tbf(
    v: Tensor,
    length: Tensor,
    failed: Tensor,
    *,
    lam: float,
    period: float,
) -> Tensor:
    r"""The episode's Tbf targets by P4's backward recursion (one sweep).

    Records ``0 .. m`` (``m = length - 1``, oldest first). With ``V_k = Tbf(s_k)`` (eq 13):

    .. math::

        x_m = \begin{cases} T & \text{failed} \\ V_m & \text{otherwise}\end{cases}, \qquad
        x_k = \lambda (x_{k+1} + T) + (1 - \lambda) V_k \quad (k < m).

    Args:
        v: ``[*P, H]`` state Tbf of each record (s); entries at ``k >= length`` are ignored.
        length: ``[*P]`` long, records in the episode (0 allowed: all targets 0).
        failed: ``[*P]`` bool, the newest record's action led to a negative reward.
        lam: ``lambda`` in [0, 1]; period: ``T`` (s).

    Returns:
        ``x [*P, H]`` targets (s); 0 at ``k >= length``.

    Computed in closed form, :math:`\lambda^k x_k = \sum_{i \ge k} \lambda^i c_i` with
    :math:`c_i = \lambda T + (1 - \lambda) V_i` (:math:`c_m = x_m`), as a reverse cumulative sum in
    float64 along each row (so a learner's result does not depend on the batch).
    """
    length = length.to(v.device).expand(v.shape[:-1])
    failed = failed.to(v.device).expand(v.shape[:-1])
    h = v.shape[-1]
    k = torch.arange(h, device=v.device)
    newest = k == (length.unsqueeze(-1) - 1)
    start = torch.where(failed.unsqueeze(-1), torch.full_like(v, period), v)
    c = torch.where(newest, start, lam * period + (1.0 - lam) * v)  # the sweep's inputs
    c = torch.where(k < length.unsqueeze(-1), c, torch.zeros_like(c))
    if lam == 0.0:
        return c
    if h * math.log10(1.0 / lam) < 250:  # closed form: lam^k x_k = sum_{i >= k} lam^i c_i
        w = torch.pow(torch.tensor(lam, dtype=torch.float64, device=v.device), k.to(torch.float64))
        acc = (c.to(torch.float64) * w).flip(-1).cumsum(-1).flip(-1)
        return (acc / w).to(v.dtype)
    out = torch.zeros_like(v)  # very long episodes: the loop (lam^H would underflow)
    x = torch.zeros_like(v[..., 0])
    for j in range(h - 1, -1, -1):
        x = lam * x + c[..., j]
        out[..., j] = x
    return out


@torch.no_grad()
def backward_update_(
    q: Tensor,
    states: Tensor,
    actions: Tensor,
    length: Tensor,
    failed: Tensor,
    *,
    beta: float,
    lam: float,
    period: float,
    mask: Tensor | None = None,
) -> Tensor:
    r"""P4's episode-based update, in place (targets from one sweep; see the module docstring).

    Args:
        q: ``[*P, K, A]`` table.
        states, actions: ``[*P, H]`` long, each record's state and executed interval, oldest
            first; records with ``state < 0`` (the learner was not active yet) take no update
            and contribute ``V = 0`` to the sweep.
        length: ``[*P]`` records in the episode; failed: ``[*P]`` bool (see :func:`backward_tbf`).
        beta: ``beta_L``; lam: ``lambda``; period: ``T`` (s).
        mask: ``[*P]`` bool, learners whose episode ends now (default all).

    Returns:
        ``x [*P, H]``, the Tbf targets used (s).
    """
    flat = _flat(q)
    p, k, a = flat.shape
    h = states.shape[-1]
    s = states.reshape(p, h).long()
    act = actions.reshape(p, h).long()
    n = length.reshape(p).long()
    if mask is not None:
        n = torch.where(mask.reshape(p), n, torch.zeros_like(n))
    valid = (s >= 0) & (act >= 0) & (torch.arange(h, device=q.device) < n.unsqueeze(1))
    sc, ac = s.clamp_min(0), act.clamp_min(0)
    rows = flat[torch.arange(p, device=q.device).unsqueeze(1), sc]  # [P, H, A]
    v = torch.where(valid, state_tbf(rows, period), torch.zeros(()))
    x = backward_tbf(v, n, failed.reshape(p), lam=lam, period=period)
    target = q_from_tbf(x, period)
    # Records update Q oldest first; n updates of one entry compound to
    # Q <- (1 - b)^n Q + sum_j b (1 - b)^(later_j) y_j, later_j = later records of the same pair.
    idx = torch.where(valid, sc * a + ac, torch.full_like(sc, -1))
    same = (idx.unsqueeze(2) == idx.unsqueeze(1)) & valid.unsqueeze(2)  # [P, H, H]
    later = torch.triu(same, diagonal=1).sum(2)
    count = same.sum(2)
    keep = 1.0 - beta
    contrib = torch.where(valid, beta * keep ** later.to(q.dtype) * target, torch.zeros_like(target))
    # records that do not count go to a spare column k * a, so they touch no real entry
    slot = torch.where(valid, idx, torch.full_like(idx, k * a))
    decay = torch.ones(p, k * a + 1, dtype=q.dtype, device=q.device)
    decay.scatter_(1, slot, torch.where(valid, keep ** count.to(q.dtype), torch.ones_like(target)))
    add = torch.zeros(p, k * a + 1, dtype=q.dtype, device=q.device).scatter_add_(1, slot, contrib)
    view = flat.view(p, k * a)
    view.mul_(decay[:, :-1]).add_(add[:, :-1])
    return x.reshape(states.shape)


@torch.no_grad()
def backward_update_literal_(
    q: Tensor,
    states: Tensor,
    actions: Tensor,
    length: Tensor,
    failed: Tensor,
    *,
    beta: float,
    lam: float,
    period: float,
) -> Tensor:
    """P4's episode update exactly as its pseudo-code reads (``O(m^2)``, per learner loops).

    For each record ``j`` from the oldest: sweep from the newest record back to ``j`` with the
    *current* table (so earlier updates are seen), then update record ``j``. Same arguments as
    :func:`backward_update_`; ``q`` is ``[P, K, A]``, ``states``/``actions`` ``[P, H]``.

    Returns:
        ``x [P, H]``, the target each record was moved toward (s).
    """
    p = q.shape[0]
    x_out = torch.zeros(states.shape, dtype=q.dtype)
    for i in range(p):
        m = int(length[i]) - 1
        for j in range(m + 1):
            x = 0.0
            for kk in range(m, j - 1, -1):  # P4's k = 0 .. m-j, i.e. records m down to j
                s = int(states[i, kk])
                vk = float(state_tbf(q[i, s], period)) if s >= 0 else 0.0
                if kk == m:
                    x = period if bool(failed[i]) else vk
                else:
                    x = lam * (x + period) + (1 - lam) * vk
            s, a = int(states[i, j]), int(actions[i, j])
            x_out[i, j] = x
            if s >= 0 and a >= 0:
                cur = q[i, s, a]
                q[i, s, a] = cur + beta * (float(q_from_tbf(torch.tensor(x, dtype=q.dtype), period)) - cur)
    return x_out
