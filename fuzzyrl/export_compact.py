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
* the exact Mamdani centroid (flat, ``centroid="exact"``): the closed form of
  :func:`~fuzzyrl.fuzzy.inference.centroid_exact` re-indexed at export time. Its plan (elementary
  intervals of the output universes, the lines of the sets on each, ranked high to low) is
  constant; each (interval, rank) line contributes :math:`I(M_r) - I(M_{r-1})`, where the running
  maximum :math:`M_r` of the ranks' clip heights is the max firing strength over the union of
  the rules concluding in the sets ranked :math:`\le r` -- one gather and one max over a constant
  table -- and :math:`I(t)` (area and moment of the line's part below level ``t``) is a
  polynomial in ``below = min(t, lo)`` and ``f = clamp((t - lo) / span, 0, 1)``:
  ``du below + a1 f + a2 f^2`` and ``m0 below + c1 f + c2 f^2 + c3 f^3``. Every (line, level,
  power) is one column of ``[N, C]``: one ``addcmul``, ``clamp`` and ``pow`` give all of them and
  two matrix products sum them into each output's area and moment (about 25 ops instead of ~100).
"""

from __future__ import annotations

import warnings

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["CompactFuzzy", "compact"]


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


def _compact_tables(policy: nn.Module) -> CompactFuzzy | None:
    """The flat rule table of a controller, or None when it has no compact form."""
    from .fuzzy.controller import FuzzyController
    from .fuzzy.hierarchy import HierarchicalController

    if isinstance(policy, FuzzyController):
        if not _compactable(policy, ("weighted_average", "singleton_coa")):
            return None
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


def _probe(c: CompactFuzzy) -> Tensor:
    """Random inputs ``[4096, I]`` over each input's set supports, widened by 20 % each side."""
    lo, hi = c.probe_range
    span = hi - lo
    g = torch.Generator().manual_seed(0)
    return lo - 0.2 * span + 1.4 * span * torch.rand(4096, c.width, generator=g)


def compact(policy: nn.Module, *, check: bool = True, atol: float = 1e-5) -> nn.Module:
    """``policy`` with every compactable fuzzy controller replaced by its :class:`CompactFuzzy`.

    Works on a controller itself or on any module holding controllers (a TensorDict actor):
    submodules are replaced in place, so pass a :func:`snapshot`. With ``check``, each
    replacement is compared with the original on random inputs and kept only if every output
    agrees within ``atol`` (else the original stays, with a warning).
    """
    def swap(m: nn.Module) -> nn.Module:
        c = _compact_tables(m)
        if c is None:
            return m
        if check:
            x = _probe(c).to(c.default.dtype)
            with torch.no_grad():
                err = float((c(x) - m(x)).abs().max())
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

