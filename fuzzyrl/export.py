"""Export policies: TorchScript and ``torch.export`` programs that need only torch to run.

A robot's onboard computer, a C++ host through libtorch (``torch::jit::load``), or another Python
process runs the exported file; none of them imports fuzzyrl.

* :func:`to_torchscript` / :func:`load_torchscript`: a TorchScript program saved with
  ``torch.jit.save``. Input ``[*P, *B, I]``: any number of leading batch dims (after the
  population dims ``*P`` of a population controller, which are fixed); the input width ``I`` is
  checked inside the program, with a message naming the expected width. The program is frozen
  (``torch.jit.freeze``: parameters become constants, attribute lookups vanish).
* :func:`to_exported` / :func:`load_exported`: ``torch.export`` with a dynamic batch dim, a
  ``.pt2`` archive. Input ``[*P, B, I]`` (rank fixed: one batch dim after the population dims),
  shapes checked by the program's own guards. :func:`load_exported` never unpickles (see there).

What gets exported is a *snapshot* (:func:`snapshot`): a deep copy with gradients off, in eval
mode. The caller's module keeps its parameters, its ``requires_grad`` flags and its
train/eval mode; later training does not change an exported program.

Policies accepted: any ``nn.Module`` mapping ``[..., I] -> [..., O]`` (``FuzzyController``,
``HierarchicalController`` such as :func:`~fuzzyrl.algorithms.online_fcs.hflc.p1_hflc`, an
MLP), and TensorDict policies (``TensorDictModule``, ``ProbabilisticActor``, a
``TensorDictSequential``): their program takes the ``in_keys`` observations concatenated along
the last dim, in ``in_keys`` order, cast to the example's float dtype (bool and integer
observations as 0/1 and their values), and returns ``out_key`` (default ``"action"``) computed
deterministically (``ExplorationType.DETERMINISTIC``: a ``ProbabilisticActor``'s mode or mean).

Speed where robots run them: fuzzy controllers with weighted-average defuzzification (flat or
hierarchical) or singleton COA (flat), unbatched, with piecewise-linear sets, are first rewritten by :func:`compact` into one
flat rule table: every set of every behaviour and of the context evaluated in one pass, every
rule fired by one gather, behaviours and fusion by two small matrix products -- about 30 ops
instead of several hundred, checked against the original on random inputs before export.

Files are written atomically.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import sys
import warnings
import zipfile
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .runs import atomic_write_bytes

__all__ = [
    "ExportError",
    "snapshot",
    "compact",
    "CompactFuzzy",
    "to_torchscript",
    "load_torchscript",
    "to_exported",
    "load_exported",
]


class ExportError(ValueError):
    """A policy cannot be exported as asked, or a file is refused on load."""


# ---------------------------------------------------------------------------------- snapshot
def snapshot(policy: nn.Module) -> nn.Module:
    """A detached deep copy of ``policy``: gradients off, eval mode; the original is untouched."""
    copy_ = copy.deepcopy(policy)
    for p in copy_.parameters():
        p.requires_grad_(False)
    return copy_.eval()


def _is_td_module(policy) -> bool:
    if "tensordict" not in sys.modules:  # a TensorDict policy implies tensordict was imported
        return False
    from tensordict.nn import TensorDictModuleBase

    return isinstance(policy, TensorDictModuleBase)


# ---------------------------------------------------------------------------------- compact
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


# ---------------------------------------------------------------------------------- programs
class _TensorDictCore(nn.Module):
    """``x [N, D]`` = the in_keys concatenated -> the TensorDict policy's ``out_key`` (deterministic)."""

    def __init__(self, module: nn.Module, keys: list, shapes: list, dtypes: list, out_key):
        super().__init__()
        self.module, self.keys, self.shapes, self.dtypes, self.out_key = module, keys, shapes, dtypes, out_key
        self.widths = [int(torch.Size(s).numel()) for s in shapes]

    def forward(self, x: Tensor) -> Tensor:
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        n = x.shape[0]
        parts = torch.split(x, self.widths, dim=-1)
        data = {k: p.reshape(n, *s).to(dt) for k, p, s, dt in zip(self.keys, parts, self.shapes, self.dtypes)}
        td = TensorDict(data, batch_size=[n])
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return self.module(td).get(self.out_key)


def _prepare(policy, example, out_key):
    """(snapshot core [N, I] -> [N, ...], flat example [*P, 2, I], width, population dims, out tail)."""
    if _is_td_module(policy):
        from tensordict import TensorDictBase

        if not isinstance(example, TensorDictBase):
            raise ExportError("a TensorDict policy needs an example TensorDict (e.g. env.reset())")
        n = example.batch_size.numel()
        ex = example.reshape(n)
        keys = list(dict.fromkeys(policy.in_keys))
        keys = [k for k in keys if k in ex.keys(include_nested=True)]
        shapes = [tuple(ex.get(k).shape[1:]) for k in keys]
        dtypes = [ex.get(k).dtype for k in keys]
        floats = [d for d in dtypes if d.is_floating_point]
        dtype = floats[0] if floats else torch.float32
        flat = torch.cat([ex.get(k).reshape(n, -1).to(dtype) for k in keys], -1)
        if n < 2:
            flat = flat.expand(2, -1).contiguous()
        module = compact(snapshot(policy))
        for m in module.modules():  # TanhNormal's safe tanh is a Python autograd.Function: not traceable
            if getattr(getattr(m, "distribution_class", None), "__name__", "") == "TanhNormal":
                m.distribution_kwargs = {**getattr(m, "distribution_kwargs", {}), "safe_tanh": False}
        core = _TensorDictCore(module, keys, shapes, dtypes, out_key).eval()
        pop: tuple[int, ...] = ()
    else:
        if example is None:
            n_in = getattr(policy, "num_inputs", None)
            if not isinstance(n_in, int):
                n_in = _width_of(policy)
            if n_in is None:
                raise ExportError("give an example input for a policy without num_inputs")
            shape = tuple(getattr(policy, "batch_shape", ())) + (2, n_in)
            dtype = next((b.dtype for b in policy.buffers() if b.is_floating_point()), torch.float32)
            example = torch.rand(shape, dtype=dtype)
        pop = tuple(getattr(policy, "batch_shape", ()))
        if tuple(example.shape[: len(pop)]) != pop:
            raise ExportError(f"example must be [*batch_shape={pop}, ..., I], got {tuple(example.shape)}")
        flat = example.reshape(*pop, -1, example.shape[-1])
        if flat.shape[len(pop)] < 2:  # tracing/export specialise size-1 dims: use at least 2 rows
            flat = flat.expand(*pop, 2, flat.shape[-1]).contiguous()
        core = compact(snapshot(policy))
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        y = core(flat)  # also fills the controllers' caches outside any trace
    tail = list(y.shape[len(pop) + 1 :])
    return core, flat, int(flat.shape[-1]), pop, tail


def _width_of(policy) -> int | None:
    if hasattr(policy, "behaviour_names") and hasattr(policy, "context_groups"):
        top = int(policy.context_groups.max())
        for n in policy.behaviour_names:
            top = max(top, int(policy.behaviour_inputs(n).max()))
        return top + 1
    return None


class _Program(nn.Module):
    """Scripted shell around the traced core: checks the width, flattens any leading dims."""

    def __init__(self, core: nn.Module, width: int, population: list[int], tail: list[int]):
        super().__init__()
        self.core = core
        self.width = width
        self.population = population
        self.tail = tail

    def forward(self, x: Tensor) -> Tensor:
        shape = x.shape
        p = len(self.population)
        if x.dim() < p + 1 or shape[-1] != self.width:
            raise ValueError(
                f"policy input: expected shape [*{self.population}, ..., {self.width}] (last dim = the {self.width} inputs), got {shape}"
            )
        if p > 0 and shape[:p] != self.population:
            raise ValueError(f"policy input: expected leading population dims {self.population}, got {shape}")
        lead = shape[:-1]
        y = self.core(x.reshape(self.population + [-1, self.width]))
        return y.reshape(lead + self.tail)


# real types, not the strings `from __future__ import annotations` makes: TorchScript reads them
_Program.__annotations__ = {"population": list[int], "tail": list[int]}


def to_torchscript(policy: nn.Module, path: str | Path | None = None, example=None, *, freeze: bool = True,
                   out_key="action"):
    """A TorchScript program of a snapshot of ``policy``; saved to ``path`` (atomically) if given.

    Args:
        policy: a controller, any module ``[*P, *B, I] -> [*P, *B, O]``, or a TensorDict policy.
        example: an input ``[*P, B, I]`` (default: random ``[*P, 2, I]``), or for a TensorDict
            policy an example TensorDict (``env.reset()``).
        freeze: ``torch.jit.freeze`` the program (constants folded; faster, not trainable).
        out_key: the key a TensorDict policy's program returns.

    Returns:
        the ``torch.jit.ScriptModule``: input ``[*P, *B, I]`` with any number of ``*B`` dims,
        output ``[*P, *B, *O]``.
    """
    core, flat, width, pop, tail = _prepare(policy, example, out_key)
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(core, (flat,), check_trace=False)
        program = torch.jit.script(_Program(traced, width, list(pop), tail)).eval()
        if freeze:
            program = torch.jit.freeze(program)
    if path is not None:
        buf = io.BytesIO()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.jit.save(program, buf)
        atomic_write_bytes(path, buf.getvalue())
    return program


def load_torchscript(path: str | Path, map_location: str | torch.device = "cpu"):
    """Load a program saved by :func:`to_torchscript` (TorchScript's own loader: it rebuilds only
    TorchScript types and tensors, never arbitrary Python objects)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"TorchScript program not found: {path}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return torch.jit.load(str(path), map_location=map_location)
        except RuntimeError as err:  # not a TorchScript archive (e.g. a plain torch.save or pickle file)
            first = " ".join(str(err).strip().splitlines()[0].split())[:200]
            raise ExportError(f"{path}: not a TorchScript program ({first})") from None


class _Exported(nn.Module):
    def __init__(self, core: nn.Module):
        super().__init__()
        self.core = core

    def forward(self, x: Tensor) -> Tensor:
        return self.core(x)


def to_exported(policy: nn.Module, path: str | Path | None = None, example=None, *, out_key="action"):
    """``torch.export`` a snapshot of ``policy`` with a dynamic batch dim; save a ``.pt2`` if ``path``.

    Input ``[*P, B, I]``: the population dims (if any), one batch dim of any size, the inputs
    (for a TensorDict policy: the in_keys concatenated). Run it as ``program.module()(x)``.

    Returns:
        the ``torch.export.ExportedProgram``.
    """
    core, flat, width, pop, tail = _prepare(policy, example, out_key)
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        batch = torch.export.Dim("batch", min=1)
        program = torch.export.export(_Exported(core), (flat,), dynamic_shapes={"x": {len(pop): batch}}, strict=False)
    if path is not None:
        buf = io.BytesIO()
        torch.export.save(program, buf)
        atomic_write_bytes(path, buf.getvalue())
    return program


# ---------------------------------------------------------------------------------- safe load
def _check_pt2(path: Path) -> None:
    """Refuse a ``.pt2`` whose loading would unpickle anything (see :func:`load_exported`)."""
    from torch.export.pt2_archive import constants as C

    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as err:
        raise ExportError(f"{path}: not a torch.export archive ({err})") from None
    with zf:
        names = zf.namelist()
        root = names[0].split("/")[0] + "/" if names else ""
        rel = {n[len(root):]: n for n in names if n.startswith(root)}
        if C.ARCHIVE_VERSION_PATH not in rel:
            raise ExportError(f"{path}: refused: not a current torch.export archive (older formats load through pickle)")
        for r in rel:
            if r.startswith(C.AOTINDUCTOR_DIR):
                raise ExportError(f"{path}: refused: holds compiled AOTInductor code")
            if r.startswith((C.WEIGHTS_DIR, C.CONSTANTS_DIR)) and r.endswith(".pt"):
                raise ExportError(f"{path}: refused: legacy pickled weights or constants ({r})")
        for r, full in rel.items():
            if r.endswith(".json") and ("config" in Path(r).name):
                cfg = json.loads(zf.read(full))
                for fqn, meta in cfg.get("config", {}).items():
                    if meta.get("use_pickle") or not str(meta.get("path_name", "")).startswith(
                            (C.TENSOR_CONSTANT_FILENAME_PREFIX, "weight")):
                        raise ExportError(f"{path}: refused: entry {fqn!r} is stored as a pickled object")
            if r.startswith(C.SAMPLE_INPUTS_FILENAME_FORMAT.split("{}")[0]):
                data = zf.read(full)
                if data:
                    try:
                        torch.load(io.BytesIO(data), weights_only=True)
                    except Exception as err:
                        raise ExportError(f"{path}: refused: sample inputs are not plain tensors ({err})") from None


@contextlib.contextmanager
def _no_unpickling():
    """Inside: ``torch.load`` is forced to ``weights_only=True`` and ``pickle.loads`` of
    torch.export's loader raises (defence in depth behind :func:`_check_pt2`)."""
    import torch.export.pt2_archive._package as pkg

    real_load, real_pickle = torch.load, pkg.pickle

    def safe_load(*args, **kwargs):
        kwargs["weights_only"] = True
        return real_load(*args, **kwargs)

    class _Refuse:
        def __getattr__(self, name):
            def refuse(*a, **k):
                raise ExportError("refused: the archive asks to unpickle an object")

            return refuse

    torch.load, pkg.pickle = safe_load, _Refuse()
    try:
        yield
    finally:
        torch.load, pkg.pickle = real_load, real_pickle


def load_exported(path: str | Path):
    """Load a program saved by :func:`to_exported`; call it as ``program.module()(x)``.

    ``torch.export.load`` (torch 2.13) can run code from the file: pickled weights and constants
    go through ``torch.load(weights_only=False)``, opaque constants through ``pickle.loads``,
    the sample inputs fall back to ``weights_only=False`` when the safe load fails, and archives
    of the older format load through pickle. This loader first checks the archive (current
    format only, no pickled entries, no AOTInductor code, sample inputs loadable with
    ``weights_only=True``), refusing with :class:`ExportError` otherwise, then loads with
    ``torch.load`` forced to ``weights_only=True`` and pickling disabled.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"exported program not found: {path}")
    _check_pt2(path)
    with _no_unpickling():
        return torch.export.load(str(path))
