r"""Compact forms of fuzzy controllers for export: few ops at batch 1.

An exported program is op-bound where robots run it: one batch-1 call of a TorchScript program in
libtorch costs 3-6 us of CPU per aten op on a busy core (no fuser in this torch build), so a
controller's plain trace -- hundreds of small ops -- is rewritten here into one flat table of
every set and rule, evaluated by a handful of batched ops. :func:`compact` swaps such a table in
for every controller it can (checked against the original on random inputs);
:mod:`fuzzyrl.export` calls it before tracing.

Compact forms (unbatched controllers, piecewise-linear input sets):

* weighted average (height / TSK-0), flat or a :class:`~fuzzyrl.fuzzy.hierarchy.HierarchicalController`
  of weighted-average behaviours;
* singleton COA (flat);
* the Mamdani centroid (flat, max-min or max-product), exact or on a grid
  (:class:`CompactCentroid`).

The exact centroid, re-indexed at export time. The closed form of
:func:`~fuzzyrl.fuzzy.inference.centroid_exact` sums, over the plan's (interval, rank) lines,
:math:`I(M_r) - I(M_{r-1})`, where :math:`I(t)` is the area (moment) of the line's part below
level ``t`` and :math:`M_r` the running maximum of the clip heights of the sets ranked
:math:`\le r`. Both are constant in structure: :math:`M_r` is the max firing strength over the
*union* of the rules concluding in those sets (one gather and one max over a constant table,
few distinct unions), and :math:`I` is a polynomial in ``below = min(t, lo)`` and
``f = clamp((t - lo) / span, 0, 1)``: ``du below + a1 f + a2 f^2`` and
``m0 below + c1 f + c2 f^2 + c3 f^3`` (pieces of one line with the same unions joined: ``I``
is additive along a line). Every (piece, level, power) is one column: one ``addcmul``,
``clamp`` and ``pow`` give all of them, two matrix products (float64: hundreds of signed terms)
each output's area and moment -- 17 tensor ops for a min-t-norm controller instead of ~100.
The grid centroid: the heights by the same gather, the envelope on the controller's own grid by
one ``minimum`` and ``max``, the trapezoid sums by two products.
"""

from __future__ import annotations

import warnings

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["CompactFuzzy", "CompactCentroid", "compact"]


class CompactFuzzy(nn.Module):
    r"""A weighted-average fuzzy controller or hierarchy as one flat rule table (see the module
    docstring). Built by :func:`compact`; all tables are buffers.

    Flat controller, inputs ``x [N, I]``:

    .. math:: \mu_t = \mathrm{clamp}(\min(c^r_t + (x_{i_t} - a_t) s^r_t,\; c^f_t + (d_t - x_{i_t}) s^f_t), 0, 1),
       \quad w_r = \top_{t \in r} \mu_t, \quad y = \frac{w Y}{\sum_r w_r}

    Singleton COA (flat): set heights :math:`h_k = \max_{r \to k} w_r` by one gather and a max,
    then :math:`y_o = \sum_k h_k z_k / \sum_k h_k` over output ``o``'s sets by two products.

    Hierarchy: ``x`` is first extended by the context features (minima over sensor groups); the
    behaviour rules of all behaviours share one table; ``w S`` and ``w Y_b`` give every behaviour's
    denominator and numerator at once; context rules (min t-norm) give the behaviour weights
    (max over the rules naming a behaviour), and the fused command is their weighted average.
    Where nothing fires a behaviour (the fusion) returns its default, as the originals do; a
    sample with a NaN or infinite input returns the default, as the originals do.
    """

    def __init__(self, tables: dict[str, Tensor], *, tnorm: str, context_tnorm: str = "min",
                 partition: bool = False):
        super().__init__()
        self.tnorm, self.context_tnorm = tnorm, context_tnorm
        self.hierarchy = "ctx_idx" in tables
        self.singleton = "coa_idx" in tables  # singleton COA (flat controllers only)
        self.coa_width = int(tables.pop("coa_width")) if self.singleton else 0
        self.has_groups = "groups" in tables
        self.has_weights = "rule_w" in tables
        self.has_ctx_weights = "ctx_w" in tables and not bool((tables["ctx_w"] == 1).all())
        # every behaviour (the flat controller) always fires with total strength 1: strong
        # partitions and a full grid, so its weighted average needs no division (see _partition)
        self.partition = bool(partition)
        # no vertical edges: both edges of a set are one line each, c + z s, evaluated in one op
        self.two_lines = not bool((tables["sr"] > 1e29).any() or (tables["sf"] > 1e29).any())
        a, sr, cr, d, sf, cf = (tables.pop(k) for k in ("a", "sr", "cr", "d", "sf", "cf"))
        term_input = tables.pop("term_input")
        self.width = int(term_input.max()) + 1 - (tables["groups"].shape[0] if self.has_groups else 0)
        lo, hi = torch.full((self.width,), -1.0), torch.full((self.width,), 1.0)
        for t in range(term_input.numel()):  # input ranges covered by the sets (for compact's check)
            i = int(term_input[t])
            if i < self.width:
                lo[i], hi[i] = min(float(lo[i]), float(a[t])), max(float(hi[i]), float(d[t]))
        self.probe_range = (lo, hi)
        # the "any" term (always 1) is one more set of input 0 with flat edges at 1
        one, zero = torch.ones(1, dtype=a.dtype), torch.zeros(1, dtype=a.dtype)
        a, d, sr, sf = (torch.cat([t, zero]) for t in (a, d, sr, sf))
        cr, cf = torch.cat([cr, one]), torch.cat([cf, one])
        term_input = torch.cat([term_input, torch.zeros(1, dtype=torch.long)])
        self.num_terms = int(a.numel())
        if self.two_lines:  # rise = (cr - a sr) + z sr, fall = (cf + d sf) - z sf
            tables["line_c"] = torch.cat([cr - a * sr, cf + d * sf])
            tables["line_s"] = torch.cat([sr, -sf])
            tables["line_input"] = torch.cat([term_input, term_input])
        else:
            tables.update(a=a, sr=sr, cr=cr, d=d, sf=sf, cf=cf, term_input=term_input)
        if self.hierarchy:
            bw_idx = tables["bw_idx"]
            self.bw_direct = bw_idx.shape[1] == 1 and not bool((bw_idx >= tables["ctx_idx"].shape[0]).any())
            if self.bw_direct:
                tables["bw_idx"] = bw_idx[:, 0].contiguous()
            self.bw_identity = self.bw_direct and torch.equal(tables["bw_idx"], torch.arange(bw_idx.shape[0]))
        for name, t in tables.items():
            self.register_buffer(name, t)
        self.num_outputs = int(tables["default"].shape[-1])

    @staticmethod
    def _ratio(num: Tensor, den: Tensor, default: Tensor) -> Tensor:
        fired = den > 0
        tiny = torch.finfo(num.dtype).tiny  # num / max(den, tiny) == num / den for every den > 0 in range
        return torch.where(fired, num / den.clamp_min(tiny), default)

    def memberships(self, z: Tensor) -> Tensor:
        """``z [N, I (+ G)] -> mu [N, T + 1]`` (the last term is the constant 1 of "any")."""
        n = z.shape[0]
        if self.two_lines:
            lines = torch.addcmul(self.line_c, z.index_select(1, self.line_input), self.line_s)
            return lines.view(n, 2, self.num_terms).amin(1).clamp(0.0, 1.0)
        zt = z.index_select(1, self.term_input)  # [N, T + 1]
        rise = torch.addcmul(self.cr, zt - self.a, self.sr)
        fall = torch.addcmul(self.cf, self.d - zt, self.sf)
        return torch.minimum(rise, fall).clamp(0.0, 1.0)

    def forward(self, x: Tensor) -> Tensor:
        # A sample with a NaN or infinite entry fires nothing, as in the originals: its output is
        # the default. poison is 0 for a finite sample and NaN otherwise (0 * x is NaN only for a
        # NaN or inf x); added to the final denominator it makes "den > 0" false (2 ops, no where).
        poison = (x * 0).sum(-1, keepdim=True)
        num, den = self._num_den(x)
        if den is None:  # a flat strong partition: the total strength is 1
            return torch.where(poison == 0, num, self.default)
        return self._ratio(num, den + poison, self.default)

    def _num_den(self, x: Tensor) -> tuple[Tensor, Tensor | None]:
        """The final weighted average's numerator ``[N, O]`` and denominator (None: it is 1)."""
        n = x.shape[0]
        z = x
        if self.has_groups:
            g = self.groups
            d = x.index_select(1, g.reshape(-1)).view(n, g.shape[0], g.shape[1]).amin(-1)
            z = torch.cat([x, d], 1)
        mu = self.memberships(z)
        r, k = self.rule_idx.shape
        picked = mu.index_select(1, self.rule_idx.reshape(-1)).view(n, r, k)
        w = picked.prod(-1) if self.tnorm == "product" else picked.amin(-1)
        if self.has_weights:
            w = w * self.rule_w
        if self.singleton:  # h_k = max over the rules concluding in set k; y = sum h z / sum h
            h = F.pad(w, (0, 1)).index_select(1, self.coa_idx).view(n, -1, self.coa_width).amax(-1)
            return h @ self.Z, h @ self.Zs
        if not self.hierarchy:
            return w @ self.Y, None if self.partition else w.sum(-1, keepdim=True)
        rc, kc = self.ctx_idx.shape
        pc = mu.index_select(1, self.ctx_idx.reshape(-1)).view(n, rc, kc)
        wc = pc.amin(-1) if self.context_tnorm == "min" else pc.prod(-1)
        if self.has_ctx_weights:
            wc = wc * self.ctx_w
        if self.bw_identity:  # context rule b names behaviour b
            bw = wc
        elif self.bw_direct:  # one context rule per behaviour
            bw = wc.index_select(1, self.bw_idx)
        else:
            nb, kb = self.bw_idx.shape
            wc = F.pad(wc, (0, 1), value=0.0)
            bw = wc.index_select(1, self.bw_idx.reshape(-1)).view(n, nb, kb).amax(-1)  # [N, NB]
        if self.partition:  # C_b = sum_r w_r y_r; fused = sum_r (BW_b(r) w_r) y_r / sum_b BW_b
            fused = (w * bw.index_select(1, self.rule_behaviour)) @ self.Y
        else:
            nb = bw.shape[1]
            c = self._ratio(w @ self.Yb, w @ self.S, self.beh_default)  # [N, NB * O]
            fused = torch.bmm(bw.unsqueeze(1), c.view(n, nb, self.num_outputs)).squeeze(1)
        return fused, bw.sum(-1, keepdim=True)


class CompactCentroid(nn.Module):
    r"""A flat centroid (Mamdani) controller as level columns (see the module docstring).
    Built by :func:`compact`; all tables are buffers. Inputs ``x [N, I]``, outputs ``[N, O]``.

    Levels ``t_u = max_{r in U_u} w_r`` over constant unions of rules ``U_u`` ``[N, U]``; columns
    ``g_c = clamp(A_c + t_{u(c)} B_c, lo_c, hi_c) ** p_c`` ``[N, C]``; ``y = (g W^m) / (g W^a)``
    where every output's area ``g W^a`` is positive, else the default.

    Min t-norm, unit rule weights (``fused``): ``w_r = min`` over the rule's edge lines
    ``c + (x_i - x_0) s`` (the memberships before their clamp to [0, 1]: the columns' clamps do
    it), so the levels are ``max_u min_q`` of one ``[N, 2I, L, U]`` block of lines -- gather, one
    ``addcmul``, two reductions. Otherwise the memberships, rule strengths and levels are three
    steps as in :class:`CompactFuzzy`. The lines are the originals' own arithmetic, so the rule
    strengths are bit for bit theirs (a centroid is a ratio of the strengths: a tiny strength
    with a rounding error of its size would move the output).

    Grid (``centroid="grid"``): the levels are the output sets' heights (one union per set);
    ``g = max_k min(MU_k, h_k)`` ``[N, O G]`` on the controller's own grid ``MU [O, K', G]``
    (exact in any precision), then the same two products with the trapezoid weights.

    A sample with a NaN or infinite input gives the default, as the original does: every union
    also holds a "poison" rule whose lines are ``0 + x_i \cdot 0`` (0, or NaN when ``x_i`` is not
    finite), so every level, area and moment of such a sample is NaN and ``area > 0`` is False.
    """

    def __init__(self, tables: dict[str, Tensor], *, fused: bool, tnorm: str, width: int, probe_range,
                 grid: bool = False):
        super().__init__()
        self.fused, self.tnorm, self.width, self.probe_range = bool(fused), tnorm, int(width), probe_range
        self.grid = bool(grid)
        self.shape = [int(v) for v in tables.pop("shape")]  # fused: [2I, L, U]; else [2, T', R', I, L, U]
        self.has_weights = "rule_w" in tables
        for name, t in tables.items():
            self.register_buffer(name, t)
        self.num_outputs = int(self.default.shape[-1])

    def forward(self, x: Tensor) -> Tensor:
        n = x.shape[0]
        lines = torch.addcmul(self.line_c, x.index_select(1, self.line_input) - self.line_x0, self.line_s)
        if self.fused:
            q, lw, u = self.shape
            t = lines.view(n, q, lw, u).amin(1)
            t = t.amax(1) if lw > 1 else t.view(n, u)  # [N, U]
        else:
            _, terms, rules, k, lw, u = self.shape
            mu = lines.view(n, 2, terms).amin(1).clamp(0.0, 1.0)
            picked = mu.index_select(1, self.rule_idx).view(n, rules, k)
            w = picked.prod(-1) if self.tnorm == "product" else picked.amin(-1)
            if self.has_weights:
                w = w * self.rule_w
            t = w.index_select(1, self.lvl_idx)
            t = t.view(n, lw, u).amax(1) if lw > 1 else t  # [N, U]
        if self.grid:  # envelope max_k min(mu_k(grid), h_k) [N, O, G]; the trapezoid sums in the products
            o, k, gp = self.MU.shape
            h = t.clamp_min(0.0).index_select(1, self.set_col).view(n, o, k, 1)
            g = torch.minimum(h, self.MU).amax(2).view(n, o * gp).to(self.Wa.dtype)  # min, max: exact
        else:
            g = torch.addcmul(self.lvl_a, t.index_select(1, self.lvl_col), self.lvl_b)
            g = g.clamp(self.lvl_lo, self.lvl_hi).pow(self.lvl_pow)  # [N, C]
        num, den = g @ self.Wm, g @ self.Wa
        ok = (den.amin(-1, keepdim=True) if self.num_outputs > 1 else den) > 0
        y = torch.where(ok, num / den, self.default)
        return y if y.dtype == x.dtype else y.to(x.dtype)


def _partition(c) -> bool:
    """True when controller ``c`` fires with total strength exactly 1 for every input: a full
    grid of unit-weight rules (product t-norm) over inputs whose sets form strong partitions of
    the line (a left shoulder, then sets whose rising edge is the previous set's falling edge, a
    right shoulder), since then ``sum_r w_r = prod_i sum_m mu_im = 1``."""
    from .fuzzy import membership as mf

    if c._grid_sizes is None:
        return False
    params, kind, valid = mf.tie(c.input_sets.params, c.input_sets.kind), c.input_sets.kind, c.input_sets.valid
    for i in range(kind.shape[0]):
        m = int(valid[i].sum())
        if m == 0 or not bool(valid[i, :m].all()):
            return False
        order = torch.argsort(mf.peaks(params[i, :m], kind[i, :m]))
        p, k = params[i, :m][order], kind[i, :m][order]
        if m == 1 or int(k[0]) != mf.LEFT_SHOULDER or int(k[-1]) != mf.RIGHT_SHOULDER:
            return False
        if not (bool((p[:-1, 2] == p[1:, 0]).all()) and bool((p[:-1, 3] == p[1:, 1]).all())):
            return False
    return True


def _flat_terms(sets, inputs: list[int]) -> tuple[dict, Tensor]:
    """Valid piecewise-linear sets of ``sets`` (a MembershipFunctions, unbatched): their
    coefficients ``[T]`` each, the sensor index each reads, and the ``[I, M]`` -> term map."""
    coef = sets.coefficients()
    valid = sets.valid
    index = torch.full(valid.shape, -1, dtype=torch.long)
    cols = {k: [] for k in ("a", "sr", "cr", "d", "sf", "cf")}
    term_input = []
    t = 0
    for i in range(valid.shape[0]):
        for m in range(valid.shape[1]):
            if bool(valid[i, m]):
                index[i, m] = t
                for k in cols:
                    cols[k].append(getattr(coef, k)[i, m])
                term_input.append(inputs[i])
                t += 1
    out = {k: torch.stack(v) for k, v in cols.items()}
    out["term_input"] = torch.tensor(term_input, dtype=torch.long)
    return out, index


def _rule_index(antecedents: Tensor, index: Tensor, offset: int, pad: int, width: int) -> Tensor:
    """``[R, width]`` term indices of each rule's antecedents ("any" and padding -> ``pad``)."""
    r, i = antecedents.shape
    out = torch.full((r, width), pad, dtype=torch.long)
    for j in range(i):
        a = antecedents[:, j]
        term = index[j].index_select(0, a.clamp_min(0)) + offset
        out[:, j] = torch.where(a < 0, torch.full_like(term, pad), term)
    return out


def _compactable(c, defuzz: tuple[str, ...] = ("weighted_average",)) -> bool:
    from .fuzzy.controller import FuzzyController

    return (isinstance(c, FuzzyController) and not tuple(c.batch_shape) and c.defuzz in defuzz
            and not c.input_sets.has_gaussian)


def _singleton_tables(c) -> dict[str, Tensor]:
    """Singleton COA as tables: ``coa_idx [O K L]`` the rules concluding in each output set
    (padding -> column ``R``, a rule that never fires), ``Z [O K, O]`` each set's peak in its
    output's column and ``Zs [O K, O]`` ones there, so ``y = (h Z) / (h Zs)`` with ``h`` the
    max-aggregated set heights. Sets no rule names get 0 in both (their peak is never used)."""
    from .fuzzy.inference import rules_by_term

    O, K = c.output_sets.kind.shape
    table = rules_by_term(c.consequents, K)  # [O, K, L]
    used = (table < c.consequents.shape[0]).any(-1).reshape(-1)  # [O K]
    owner = torch.arange(O).repeat_interleave(K)
    Zs = torch.zeros(O * K, O, dtype=c.default.dtype)
    Zs[torch.arange(O * K), owner] = used.to(Zs.dtype)
    peaks = torch.where(used, c.output_sets.peaks().detach().reshape(-1), torch.zeros(()))
    return {"coa_idx": table.reshape(-1).clone(), "Z": Zs * peaks.to(Zs.dtype).unsqueeze(1), "Zs": Zs,
            "coa_width": torch.tensor(table.shape[-1])}


def _centroid_pieces(c) -> list[tuple]:
    """The exact centroid's contributions ``(o, union_hi, union_lo, u0, l0, u1, l1)``: a straight
    piece of an output set from ``(u0, l0)`` to ``(u1, l1)`` adds ``I(max_{U_hi} w) - I(max_{U_lo} w)``
    to output ``o``'s area and moment (see the module docstring). From the controller's
    :func:`~fuzzyrl.fuzzy.inference.centroid_plan` in float64: every (interval, rank) line, then
    consecutive pieces of one line with the same unions joined (``I`` is additive along a line)."""
    from .fuzzy import membership as mf
    from .fuzzy.inference import centroid_plan, rules_by_term

    sets = c.output_sets
    params, kind, valid = sets.params.detach().double(), sets.kind, sets.valid
    O, K = kind.shape
    plan = centroid_plan(params, kind, valid, c.universe.double())
    R = c.consequents.shape[0]
    table = rules_by_term(c.consequents, K)  # [O, K, L], padding R
    rules = [[frozenset(int(r) for r in table[o, k] if int(r) < R) for k in range(K)] for o in range(O)]
    du = plan.du[..., 0]
    u0 = plan.m0[..., 0] / du.clamp_min(1e-300) - 0.5 * du  # m0 = (u1^2 - u0^2) / 2 = du (u0 + u1) / 2
    u1 = u0 + du
    # intervals narrower than 1e-9 of the universe (rounding slivers at crossings) add < 1e-9 of it: skipped
    du = torch.where(du > 1e-9 * (c.universe[:, 1:] - c.universe[:, :1]).double(), u1 - u0, torch.zeros_like(du))
    # each set's line on each interval, from two interior points (as centroid_plan)
    q = torch.stack([u0 + 0.25 * du, u0 + 0.75 * du], -1)  # [O, J, 2]
    m = mf.evaluate(q.reshape(O, -1), params.unsqueeze(-3), kind.unsqueeze(-2), valid.unsqueeze(-2),
                    has_gaussian=False).reshape(O, *q.shape[1:], K)  # [O, J, 2, K]
    v0, v1 = (1.5 * m[:, :, 0] - 0.5 * m[:, :, 1]).clamp(0, 1), (1.5 * m[:, :, 1] - 0.5 * m[:, :, 0]).clamp(0, 1)
    order = plan.order.tolist()
    du, u0, u1, v0, v1 = du.tolist(), u0.tolist(), u1.tolist(), v0.tolist(), v1.tolist()
    pieces, open_ = [], {}  # (o, k, unions) -> index of the piece that may be extended
    for o in range(O):
        for j in range(len(order[o])):
            if du[o][j] <= 0:
                continue
            union = frozenset()
            for k in order[o][j]:
                prev, union = union, union | rules[o][k]
                l0, l1 = v0[o][j][k], v1[o][j][k]
                if (l0 <= 0 and l1 <= 0) or union == prev:  # zero line, or I(M) - I(M)
                    continue
                key = (o, k, union, prev)
                i = open_.get(key)
                if i is not None:
                    *_, pu0, pl0, pu1, pl1 = pieces[i]
                    slope, new = (pl1 - pl0) / (pu1 - pu0), (l1 - l0) / (u1[o][j] - u0[o][j])
                    if pu1 == u0[o][j] and abs(pl1 - l0) <= 1e-12 and abs(slope - new) <= 1e-9 * max(1.0, abs(slope)):
                        pieces[i] = (o, union, prev, pu0, pl0, u1[o][j], l1)
                        continue
                open_[key] = len(pieces)
                pieces.append((o, union, prev, u0[o][j], l0, u1[o][j], l1))
    return pieces


def _centroid_columns(c) -> tuple[list[frozenset], dict[str, Tensor]]:
    """The exact centroid's level unions and columns (see the module docstring and
    :class:`CompactCentroid`), in float64: ``lvl_col [C]`` the union each column reads,
    ``lvl_a, lvl_b, lvl_lo, lvl_hi, lvl_pow [C]`` its affine map, clamp and power, ``Wa, Wm
    [C, O]`` its signed area and moment coefficients. Columns that are always 0 are dropped (a
    level over an empty union is 0 and ``I(0) = 0``; ``below`` of a piece starting at 0; the
    powers of a flat piece's ``f``) and equal ones merged."""
    O = c.num_outputs
    cols: dict[tuple, list[float]] = {}  # (union, a, b, lo, hi, power) -> [area per output, moment per output]

    def add(union, key, o, wa, wm):
        if union and (wa != 0.0 or wm != 0.0):
            acc = cols.setdefault((union, *key), [0.0] * (2 * O))
            acc[o] += wa
            acc[O + o] += wm

    for o, hi_u, lo_u, u0, l0, u1, l1 in _centroid_pieces(c):
        d, lo, span = u1 - u0, min(l0, l1), abs(l1 - l0)
        m0 = 0.5 * (u1 * u1 - u0 * u0)
        # superlevel set {line > tau}: rising pieces keep [p, u1], p = u0 + d f; falling ones [u0, p], p = u1 - d f
        q2, q3 = (-u0 * d, -d * d / 3.0) if l1 > l0 else (-u1 * d, d * d / 3.0)
        for sign, union in ((1.0, hi_u), (-1.0, lo_u)):
            if lo > 0:  # below = min(t, lo): area d below, moment m0 below
                add(union, (0.0, 1.0, 0.0, lo, 1.0), o, sign * d, sign * m0)
            if span > 0:  # f = clamp((t - lo) / span, 0, 1): area d span (f - f^2 / 2), moment (span / 2)(2 m0 f + q2 f^2 + q3 f^3)
                fa, fb = -lo / span, 1.0 / span
                add(union, (fa, fb, 0.0, 1.0, 1.0), o, sign * d * span, sign * span * m0)
                add(union, (fa, fb, 0.0, 1.0, 2.0), o, -sign * 0.5 * d * span, sign * 0.5 * span * q2)
                add(union, (fa, fb, 0.0, 1.0, 3.0), o, 0.0, sign * 0.5 * span * q3)
    if not cols:  # nothing can ever fire: one column that is always 0 (every output gets the default)
        cols[(frozenset([0]), 0.0, 0.0, 0.0, 0.0, 1.0)] = [0.0] * (2 * O)
    keys = sorted(cols, key=lambda k: (sorted(k[0]), k[1:]))
    unions = sorted({k[0] for k in keys}, key=sorted)
    where = {u: i for i, u in enumerate(unions)}
    col = torch.tensor([k[1:] for k in keys], dtype=torch.float64)
    wts = torch.tensor([cols[k] for k in keys], dtype=torch.float64)
    return unions, {"lvl_col": torch.tensor([where[k[0]] for k in keys], dtype=torch.long),
                    **{name: col[:, i] for i, name in enumerate(("lvl_a", "lvl_b", "lvl_lo", "lvl_hi", "lvl_pow"))},
                    "Wa": wts[:, :O], "Wm": wts[:, O:]}


def _grid_columns(c) -> tuple[list[frozenset], dict[str, Tensor]]:
    """The grid centroid's tables (``centroid="grid"``, any output set shape): the union of each
    used output set's rules, ``set_col [O K']`` the union each (output, set) reads, ``MU [O, K',
    G]`` the sets on the controller's own grid (computed as it does; unused slots repeat a set
    of the same output), ``Wa, Wm [O G, O]`` the trapezoid weights and weight x grid point."""
    from .fuzzy import membership as mf
    from .fuzzy.inference import rules_by_term

    sets = c.output_sets
    O, K = sets.kind.shape
    R = c.consequents.shape[0]
    table = rules_by_term(c.consequents, K)
    dtype = c.default.dtype
    steps = torch.linspace(0.0, 1.0, c.resolution, dtype=dtype)
    universe = c.universe.to(dtype)
    grid = universe[:, :1] + (universe[:, 1:] - universe[:, :1]) * steps  # [O, G], as centroid_grid
    mu = mf.evaluate(grid, sets.params.detach().unsqueeze(-3), sets.kind.unsqueeze(-2), sets.valid.unsqueeze(-2))
    used = [[k for k in range(K) if bool((table[o, k] < R).any()) and bool(sets.valid[o, k])] for o in range(O)]
    width = max(max(len(u) for u in used), 1)
    unions, slots, rows = [], [], []
    for o in range(O):
        ks = used[o] or [None]
        for k in ks + [ks[0]] * (width - len(ks)):
            if k is None:  # an output no rule names: a set that is 0 everywhere (its area is 0: the default)
                u, row = frozenset([0]), torch.zeros(grid.shape[1], dtype=dtype)
            else:
                u, row = frozenset(int(r) for r in table[o, k] if int(r) < R), mu[o, :, k]
            if u not in unions:
                unions.append(u)
            slots.append(unions.index(u))
            rows.append(row)
    wts = torch.ones(c.resolution, dtype=torch.float64)
    wts[0] = wts[-1] = 0.5
    G = grid.shape[1]
    Wa, Wm = torch.zeros(O * G, O, dtype=torch.float64), torch.zeros(O * G, O, dtype=torch.float64)
    for o in range(O):
        Wa[o * G:(o + 1) * G, o] = wts
        Wm[o * G:(o + 1) * G, o] = wts * grid[o].double()
    return unions, {"set_col": torch.tensor(slots, dtype=torch.long),
                    "MU": torch.stack(rows).reshape(O, width, G),
                    "Wa": Wa, "Wm": Wm}


def _compact_centroid(c) -> CompactCentroid:
    """:class:`CompactCentroid` of a flat exact-centroid controller ``c``."""
    terms, index = _flat_terms(c.input_sets, list(range(c.num_inputs)))
    I, T, R = c.num_inputs, terms["term_input"].numel(), c.num_rules
    dtype = c.default.dtype
    grid = c.centroid == "grid"
    unions, tables = _grid_columns(c) if grid else _centroid_columns(c)
    unions = [sorted(u) + [R] for u in unions]  # R: the poison rule, in every union
    lw = max(len(u) for u in unions)
    lvl = torch.tensor([u + [u[0]] * (lw - len(u)) for u in unions], dtype=torch.long).t()  # [L, U]
    # term lines: rise (x0 a, slope sr, offset cr), fall (x0 d, slope -sf, offset cf); then "any"
    # (always 1) and one poison term per input (0 + x_i * 0)
    x0 = torch.cat([terms["a"], terms["d"]]).double()
    sl = torch.cat([terms["sr"], -terms["sf"]]).double()
    off = torch.cat([terms["cr"], terms["cf"]]).double()
    inp = torch.cat([terms["term_input"], terms["term_input"]])
    ANY, POISON = T, T + 1  # term ids (poison of input i: POISON + i)
    rule_terms = _rule_index(c.antecedents, index, 0, ANY, I)  # [R, I], "any" -> ANY
    rule_terms = torch.cat([rule_terms, POISON + torch.arange(I).unsqueeze(0)])  # [R + 1, I]
    n_terms = T + 1 + I

    def line(term: Tensor, side: int) -> tuple[Tensor, ...]:
        """(input, x0, slope, offset) of side 0 (rise) / 1 (fall) of each term id in ``term``."""
        flat = term.reshape(-1)
        real = flat < T
        safe = torch.where(real, flat, 0) + side * T
        is_any = (flat == ANY).double()
        i = torch.where(real, inp[safe], torch.where(flat == ANY, 0, flat - POISON))
        zero = torch.zeros_like(is_any)
        return tuple(v.reshape(term.shape) for v in (
            i, torch.where(real, x0[safe], zero), torch.where(real, sl[safe], zero), torch.where(real, off[safe], is_any)))

    fused = c.tnorm == "min" and c._unit_weights
    if fused:  # lines of every (slot q = 2 antecedent + side, union member, union): [2I, L, U]
        per = rule_terms[lvl]  # [L, U, I] term ids
        parts = [line(per[..., j], side) for j in range(I) for side in (0, 1)]
        i, a, s, o = (torch.stack([p[k] for p in parts]) for k in range(4))
        out = {"line_input": i.reshape(-1), "line_x0": a.reshape(-1), "line_s": s.reshape(-1), "line_c": o.reshape(-1),
               "shape": torch.tensor([2 * I, lw, len(unions)])}
    else:
        ids = torch.arange(n_terms)
        parts = [line(ids, side) for side in (0, 1)]
        i, a, s, o = (torch.cat([p[k] for p in parts]) for k in range(4))
        out = {"line_input": i, "line_x0": a, "line_s": s, "line_c": o, "rule_idx": rule_terms.reshape(-1),
               "lvl_idx": lvl.reshape(-1), "shape": torch.tensor([2, n_terms, R + 1, I, lw, len(unions)])}
        if not c._unit_weights:
            out["rule_w"] = torch.cat([c.rule_weights, torch.ones(1, dtype=c.rule_weights.dtype)])
    out = {k: v.to(dtype).contiguous() if v.is_floating_point() else v.contiguous() for k, v in out.items()}
    # the columns and their sums in float64 (addcmul promotes the levels): the area and moment are
    # sums of hundreds of signed terms, in float32 off by a few 1e-6 of the universe where the
    # original is off by 1e-6; one cast back at the end
    out.update({k: v.contiguous() for k, v in tables.items()}, default=c.default.clone())
    lo, hi = torch.full((I,), -1.0), torch.full((I,), 1.0)
    for t in range(T):  # input ranges covered by the sets (for compact's check)
        j = int(terms["term_input"][t])
        lo[j], hi[j] = min(float(lo[j]), float(terms["a"][t])), max(float(hi[j]), float(terms["d"][t]))
    return CompactCentroid(out, fused=fused, tnorm=c.tnorm, width=I, probe_range=(lo, hi), grid=grid)


def _compact_tables(policy: nn.Module) -> nn.Module | None:
    """The flat rule table of a controller, or None when it has no compact form."""
    from .fuzzy.controller import FuzzyController
    from .fuzzy.hierarchy import HierarchicalController

    if isinstance(policy, FuzzyController):
        if not _compactable(policy, ("weighted_average", "singleton_coa", "centroid")):
            return None
        if policy.defuzz == "centroid":
            if policy.centroid == "exact" and policy.output_sets.has_gaussian:
                return None
            return _compact_centroid(policy)
        terms, index = _flat_terms(policy.input_sets, list(range(policy.num_inputs)))
        T = terms["term_input"].numel()
        tables = dict(terms, rule_idx=_rule_index(policy.antecedents, index, 0, T, policy.num_inputs),
                      default=policy.default.clone())
        if policy.defuzz == "singleton_coa":
            tables.update(_singleton_tables(policy))
        else:
            tables["Y"] = policy.rule_outputs().detach().clone()
        if not policy._unit_weights:
            tables["rule_w"] = policy.rule_weights.clone()
        return CompactFuzzy(tables, tnorm=policy.tnorm,
                            partition=policy.defuzz == "weighted_average" and _partition(policy))
    if not isinstance(policy, HierarchicalController) or tuple(policy.batch_shape):
        return None
    behaviours = [policy.behaviours[n] for n in policy.behaviour_names]
    if not all(_compactable(b) for b in behaviours) or len({b.tnorm for b in behaviours}) != 1:
        return None
    if policy.context_sets.has_gaussian:
        return None
    width = max(int(policy.context_groups.max()), *(int(policy.behaviour_inputs(n).max()) for n in policy.behaviour_names)) + 1
    G = policy.context_groups.shape[0]
    parts, indices = [], []
    for name, b in zip(policy.behaviour_names, behaviours):
        p, idx = _flat_terms(b.input_sets, policy.behaviour_inputs(name).tolist())
        parts.append(p)
        indices.append(idx)
    p, idx = _flat_terms(policy.context_sets, [width + g for g in range(G)])
    parts.append(p)
    indices.append(idx)
    tables = {k: torch.cat([q[k] for q in parts]) for k in parts[0]}
    T = tables["term_input"].numel()
    offsets = torch.tensor([0] + [q["term_input"].numel() for q in parts]).cumsum(0).tolist()
    k = max(b.num_inputs for b in behaviours)
    rule_idx = torch.cat([_rule_index(b.antecedents, indices[j], offsets[j], T, k) for j, b in enumerate(behaviours)])
    O, NB = policy.num_outputs, len(behaviours)
    R = rule_idx.shape[0]
    Yb, S = torch.zeros(R, NB * O), torch.zeros(R, NB * O)
    for j, b in enumerate(behaviours):
        lo, hi = policy.rule_offsets[j], policy.rule_offsets[j + 1]
        Yb[lo:hi, j * O:(j + 1) * O] = b.rule_outputs().detach()
        S[lo:hi, j * O:(j + 1) * O] = 1.0
    tables.update(rule_idx=rule_idx, Yb=Yb.to(policy.default.dtype), S=S.to(policy.default.dtype),
                  beh_default=torch.cat([b.default for b in behaviours]).clone(), default=policy.default.clone(),
                  groups=policy.context_groups.clone(),
                  ctx_idx=_rule_index(policy.context_antecedents, indices[-1], offsets[-2], T, policy.context_antecedents.shape[1]),
                  ctx_w=policy.context_weights.clone(), bw_idx=policy.context_table[0].clone())
    if not all(b._unit_weights for b in behaviours):
        tables["rule_w"] = torch.cat([b.rule_weights for b in behaviours])
    tables.update(Y=torch.cat([b.rule_outputs().detach() for b in behaviours]).to(policy.default.dtype),
                  rule_behaviour=policy.rule_behaviour.clone())
    return CompactFuzzy(tables, tnorm=behaviours[0].tnorm, context_tnorm=policy.context_tnorm,
                        partition=all(_partition(b) for b in behaviours))


def _probe(c: CompactFuzzy | CompactCentroid) -> Tensor:
    """Random inputs ``[4096, I]`` over each input's set supports, widened by 20 % each side."""
    lo, hi = c.probe_range
    span = hi - lo
    g = torch.Generator().manual_seed(0)
    return lo - 0.2 * span + 1.4 * span * torch.rand(4096, c.width, generator=g)


def compact(policy: nn.Module, *, check: bool = True, atol: float = 1e-5) -> nn.Module:
    """``policy`` with every compactable fuzzy controller replaced by its :class:`CompactFuzzy`
    (or :class:`CompactCentroid`).

    Works on a controller itself or on any module holding controllers (a TensorDict actor):
    submodules are replaced in place, so pass a :func:`snapshot`. With ``check``, each
    replacement is compared with the original on random inputs and kept only if every output
    agrees within ``atol`` times ``max(1, |output|)`` (else the original stays, with a warning).
    """
    def swap(m: nn.Module) -> nn.Module:
        c = _compact_tables(m)
        if c is None:
            return m
        if check:
            x = _probe(c).to(c.default.dtype)
            with torch.no_grad():
                want = m(x)
                err = float(((c(x) - want).abs() / want.abs().clamp_min(1.0)).max())
            if not err <= atol:
                warnings.warn(f"compact: {type(m).__name__} differs by {err:.3g} > {atol:g}; exporting it as it is",
                              stacklevel=3)
                return m
        return c

    top = swap(policy)
    if top is not policy:
        return top
    for name, child in list(policy.named_children()):
        new = compact(child, check=check, atol=atol)
        if new is not child:
            setattr(policy, name, new)
    return policy

