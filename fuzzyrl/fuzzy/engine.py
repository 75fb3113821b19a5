r"""``FuzzyEngine``: everything a fuzzylite engine computes, batched and differentiable.

One module, one compiled program (over 600 lines because compiling and running it share the
program's layout); its description types are in :mod:`.engine_spec` and its batched pieces
(hedges, the midpoint-rule defuzzifiers, lock-previous, the set transforms) in :mod:`.engine_ops`.

:class:`~fuzzyrl.fuzzy.controller.FuzzyController` is the fast, learnable core (min/product
conjunctions, exact centroid, TSK-0). A ``FuzzyEngine`` is the general case, built by
:func:`~fuzzyrl.fuzzy.fll.load_fll` for engines outside that core:

* every fuzzylite term type (:mod:`.terms`), with heights; Linear (TSK-1) and Function
  (:mod:`.function`) consequents;
* rule antecedents with ``and``, ``or``, parentheses and hedges (``not very somewhat seldom
  extremely any``), consequent hedges, rule weights, one conjunction / disjunction /
  implication per rule block, all of fuzzylite's t-norms and s-norms (:mod:`.norms`);
* chained engines: a condition on an *output* variable reads that output term's aggregated
  activation degree from the rules before it (evaluated in "waves" of rules that do not read
  what an earlier rule of the same wave concludes -- one wave unless the engine is chained);
* per-output defuzzifiers: Centroid, Bisector, MeanOfMaximum, SmallestOfMaximum,
  LargestOfMaximum (fuzzylite's midpoint rule on ``resolution`` points of the range: the
  same numbers fuzzylite computes), WeightedAverage / WeightedSum of type TakagiSugeno,
  Tsukamoto or Automatic;
* ``lock-range`` on inputs (clamp) and outputs (clip), ``default``, and ``lock-previous``
  as a declared buffer ``previous [O]``: a NaN output takes the last non-NaN one, along the
  flattened batch in order (fuzzylite's vectorised semantics) and across calls.

Shapes: ``x [*P, ..., I]`` -> ``[*P, ..., O]``: ``P`` is the population (``batch_shape``,
empty by default), the other leading dims are flattened to ``N`` rows per member. Sets of all
``V = I + O`` variables live in one ``params [*P, V, M, K]`` tensor (read through the
constrained transform of ``raw_params`` when learnable) with ``kind [V, M]`` codes shared by the
population and ``height [*P, V, M]`` (:mod:`.terms`). NaN is returned where fuzzylite returns
NaN (nothing fired and ``default: nan``); gradients stay finite there (safe denominators).

Cost (``benchmarks/fuzzy_inference.py --general``, one core, batch 1e5, float64): the
aggregated output set ``[P, N, G]`` of a Mamdani output dominates; without gradients it is
folded term by term, in place, in row tiles of 2^17 values that stay in cache.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import torch
from torch import Tensor, nn

from . import norms, terms
from .engine_ops import (
    _START,
    _TRANSFORMS,
    _apply_hedges,
    _fold_max_tnorm,
    integral_defuzzify,
    lock_previous,
    params_from_raw,
    raw_from_params,
)
from .engine_spec import (
    INTEGRAL,
    WEIGHTED,
    BlockSpec,
    EngineError,
    InputSpec,
    OutputSpec,
    Proposition,
    RuleSpec,
    TermSpec,
)
from .function import Formula, parse_formula
from .inference import finite_samples

__all__ = [
    "TermSpec", "InputSpec", "OutputSpec", "Proposition", "RuleSpec", "BlockSpec",
    "FuzzyEngine", "EngineError", "INTEGRAL", "WEIGHTED", "integral_defuzzify", "lock_previous",
]  # fmt: skip

# --------------------------------------------------------------------------------------------
# The module.
# --------------------------------------------------------------------------------------------


@dataclass
class _Program:
    """The antecedents of all rules compiled for level-by-level evaluation."""

    atoms: list[Proposition] = field(default_factory=list)
    levels: list[list[tuple[str, str, int, int]]] = field(default_factory=list)
    roots: list[int] = field(default_factory=list)


class FuzzyEngine(nn.Module):
    """A general fuzzylite engine as an ``nn.Module`` (module doc).

    Args:
        inputs, outputs: variable descriptions (:class:`InputSpec`, :class:`OutputSpec`).
        blocks: rule blocks in order (:class:`BlockSpec`).
        learnable: make the set parameters an ``nn.Parameter`` (``raw_params``).
        dtype: parameter dtype (``torch.float64`` matches fuzzylite to rounding).
        batch_shape: ``P``, a population of independent engines of the same structure (each
            its own set parameters and heights, lock-previous state); inputs ``[*P, B, I]``.
        parametrization: ``"constrained"`` (the default when learnable; P4): ``raw_params``
            maps to valid sets whatever its value -- Triangle / Trapezoid / PiShape breakpoints
            as the start plus softplus increments, Gaussian / Cosine / Spike widths and the
            Bell width and slope and GaussianProduct deviations through a softplus (gaps and
            widths below 1e-6 are stored as 1e-6; sets with an infinite foot or of other
            kinds are stored as they are); ``"raw"`` (the default otherwise): ``raw_params``
            are the parameters.

    ``forward(x: [*P, ..., I]) -> [*P, ..., O]``; ``params`` reads (and assigns) the
    constrained parameters ``[*P, V, M, K]``.
    """

    def __init__(
        self,
        inputs: Sequence[InputSpec],
        outputs: Sequence[OutputSpec],
        blocks: Sequence[BlockSpec],
        *,
        learnable: bool = False,
        dtype: torch.dtype = torch.float32,
        batch_shape: Sequence[int] = (),
        parametrization: str | None = None,
    ):
        super().__init__()
        self.batch_shape = torch.Size(batch_shape)
        if parametrization is None:
            parametrization = "constrained" if learnable else "raw"
        if parametrization not in ("constrained", "raw"):
            raise EngineError(f"parametrization {parametrization!r} is not one of 'constrained', 'raw'")
        self.parametrization = parametrization
        self.inputs, self.outputs, self.blocks = list(inputs), list(outputs), list(blocks)
        if not self.inputs or not self.outputs:
            raise EngineError("an engine needs at least one input and one output variable")
        n_in = len(self.inputs)
        variables = [*self.inputs, *self.outputs]
        m = max(1, max(len(v.terms) for v in variables))
        k = 4
        for v in variables:
            for t in v.terms:
                k = max(k, len(t.params))
        params = torch.zeros(len(variables), m, k, dtype=torch.float64)
        kind = torch.full((len(variables), m), -1, dtype=torch.long)
        height = torch.zeros(len(variables), m, dtype=torch.float64)
        self._formulas: dict[tuple[int, int], Formula] = {}
        for i, v in enumerate(variables):
            for j, t in enumerate(v.terms):
                if t.kind not in terms.KINDS:
                    raise EngineError(f"term '{t.name}': kind {t.kind!r} is not one of {', '.join(terms.KINDS)}")
                vals = list(t.params)
                if t.kind == "Discrete":  # pad by repeating the last point
                    while len(vals) < k:
                        vals += vals[-2:]
                params[i, j, : len(vals)] = torch.tensor(vals, dtype=torch.float64)
                kind[i, j] = terms.kind_code(t.kind)
                height[i, j] = t.height
                if t.kind == "Function":
                    self._formulas[(i, j)] = parse_formula(t.formula or "")
                if t.kind == "Linear" and len(t.params) not in (n_in, n_in + 1):
                    raise EngineError(
                        f"term '{t.name}' (Linear): expected {n_in} coefficients (+1 constant), got {len(t.params)}"
                    )
        transform = torch.zeros(params.shape, dtype=torch.long)
        for i, v in enumerate(variables):
            for j, t in enumerate(v.terms):
                codes = _TRANSFORMS.get(t.kind)
                vals = params[i, j, : len(codes)] if codes else None
                if codes and torch.isfinite(vals).all() and bool((torch.diff(vals) >= 0).all() or codes[0] != _START):
                    transform[i, j, : len(codes)] = torch.tensor(codes)
        self.register_buffer("transform", transform)
        P = self.batch_shape
        raw = params.to(dtype) if parametrization == "raw" else raw_from_params(params, transform).to(dtype)
        raw = raw.expand(*P, *raw.shape).clone()
        if learnable:
            self.raw_params = nn.Parameter(raw)
        else:
            self.register_buffer("raw_params", raw)
        self.register_buffer("kind", kind)
        self.register_buffer("height", height.to(dtype).expand(*P, *height.shape).clone())
        ranges = torch.tensor([list(v.range) for v in variables], dtype=dtype)
        self.register_buffer("ranges", ranges)
        self.register_buffer("previous", torch.full((*P, len(self.outputs)), math.nan, dtype=dtype))
        self._compile()

    @property
    def params(self) -> Tensor:
        """``[*P, V, M, K]`` set parameters in fuzzylite's order (differentiable in ``raw_params``)."""
        if self.parametrization == "raw":
            return self.raw_params
        return params_from_raw(self.raw_params, self.transform)

    @params.setter
    def params(self, value: Tensor) -> None:
        """Set the parameters (inverting the constrained transform)."""
        value = torch.as_tensor(value, dtype=self.raw_params.dtype, device=self.raw_params.device)
        raw = value if self.parametrization == "raw" else raw_from_params(value, self.transform)
        with torch.no_grad():
            self.raw_params.copy_(raw.expand_as(self.raw_params))

    # ---------------------------------------------------------------------------------------
    @property
    def num_inputs(self) -> int:
        return len(self.inputs)

    @property
    def num_outputs(self) -> int:
        return len(self.outputs)

    @property
    def num_rules(self) -> int:
        return len(self._rule_weights)

    def reset(self) -> None:
        """Forget the lock-previous state (fuzzylite's ``restart``)."""
        self.previous.fill_(math.nan)

    def _compile(self) -> None:
        n_in = self.num_inputs
        prog = _Program()
        atom_id: dict[Proposition, int] = {}
        nodes: list[tuple[int, str, str, int, int]] = []  # (level, op, norm, left, right) by temp id

        def visit(node, block: BlockSpec) -> tuple[str, int, int]:  # -> (kind, id, level)
            if isinstance(node, Proposition):
                if node.term is None and (not node.hedges or node.hedges[-1] != "any"):
                    raise EngineError("a proposition without a term needs the hedge 'any'")
                if node.variable >= n_in and node.term is not None:
                    o = node.variable - n_in
                    if not self.outputs[o].terms:
                        raise EngineError(f"output '{self.outputs[o].name}' has no terms")
                if node not in atom_id:
                    atom_id[node] = len(prog.atoms)
                    prog.atoms.append(node)
                return ("atom", atom_id[node], 0)
            op, left, right = node
            norm = block.conjunction if op == "and" else block.disjunction
            if norm is None:
                which = "conjunction" if op == "and" else "disjunction"
                raise EngineError(f"a rule uses '{op}' but its block has '{which}: none'")
            lk, li, ll = visit(left, block)
            rk, ri, rl = visit(right, block)
            level = max(ll, rl) + 1
            nodes.append((level, op, norm, (lk, li), (rk, ri)))
            return ("node", len(nodes) - 1, level)

        roots: list[tuple[str, int]] = []
        weights, rule_block = [], []
        conclusions: list[tuple[int, int, int, tuple[str, ...]]] = []  # (rule, output, term, hedges)
        implications: list[str | None] = []
        for b, block in enumerate(self.blocks):
            for rule in block.rules:
                kind_, idx, _ = visit(rule.antecedent, block)
                r = len(roots)
                roots.append((kind_, idx))
                weights.append(rule.weight)
                rule_block.append(b)
                for o, t, hs in rule.conclusions:
                    conclusions.append((r, o, t, tuple(hs)))
                    implications.append(block.implication)
        if not roots:
            raise EngineError("no rules")
        # number the nodes level by level: atoms first, then each level's nodes
        order = sorted(range(len(nodes)), key=lambda j: nodes[j][0])
        a = len(prog.atoms)
        new_id = {j: a + pos for pos, j in enumerate(order)}

        def ref(x):
            return x[1] if x[0] == "atom" else new_id[x[1]]

        for j in order:
            level, op, norm, left, right = nodes[j]
            while len(prog.levels) < level:
                prog.levels.append([])
            prog.levels[level - 1].append((op, norm, ref(left), ref(right)))
        prog.roots = [ref(x) for x in roots]
        self._program = prog
        self._rule_weights = weights
        self._conclusions = conclusions
        self.register_buffer("rule_weights", torch.tensor(weights, dtype=self.params.dtype))
        # groups: (output, term) pairs concluded, with the conclusions that feed each
        groups: dict[tuple[int, int], list[int]] = {}
        for c, (_, o, t, _) in enumerate(conclusions):
            groups.setdefault((o, t), []).append(c)
        self._groups = list(groups)
        width = max(len(v) for v in groups.values())
        table = [g + [len(conclusions)] * (width - len(g)) for g in groups.values()]
        self.register_buffer("_group_table", torch.tensor(table, dtype=torch.long))
        # waves: cut where a rule reads an output term concluded earlier in the same wave
        waves, concluded = [0], set()
        for r in range(len(roots)):
            reads = self._reads(r)
            if reads & concluded:
                waves.append(r)
                concluded = set()
            concluded |= {(o, t) for (rr, o, t, _) in conclusions if rr == r}
        waves.append(len(roots))
        self._waves = [(waves[w], waves[w + 1]) for w in range(len(waves) - 1)]
        # per output: implication (integral) and weighted type; checks
        self._out_conclusions: list[list[int]] = [[] for _ in self.outputs]
        for c, (_, o, _, _) in enumerate(conclusions):
            self._out_conclusions[o].append(c)
        self._weighted_type: list[str] = []
        for o, out in enumerate(self.outputs):
            v = n_in + o
            used = {t for (_, oo, t, _) in conclusions if oo == o}
            kinds = {out.terms[t].kind for t in used}
            if out.defuzzifier in INTEGRAL:
                imps = {implications[c] for c in self._out_conclusions[o]}
                if None in imps:
                    raise EngineError(f"output '{out.name}': {out.defuzzifier} needs an implication (the block has 'implication: none')")
                if len(imps) > 1:
                    raise EngineError(f"output '{out.name}': rule blocks with different implications ({sorted(imps)}) conclude it")
                bad = kinds & {"Linear"}
                if bad:
                    raise EngineError(f"output '{out.name}': {out.defuzzifier} over a Linear term is not defined")
                for t in used:
                    f = self._formulas.get((v, t))
                    if f is not None and f.names - {"x"}:
                        raise EngineError(
                            f"output '{out.name}': Function term '{out.terms[t].name}' of an integral "
                            f"defuzzifier may only use x, got {sorted(f.names)}"
                        )
                if out.aggregation is None:
                    raise EngineError(f"output '{out.name}': {out.defuzzifier} needs an aggregation")
                if not all(math.isfinite(r) for r in out.range):
                    raise EngineError(f"output '{out.name}': {out.defuzzifier} needs a finite range")
                self._weighted_type.append("")
            elif out.defuzzifier in WEIGHTED:
                wt = out.weighted_type
                if wt == "Automatic":
                    types = set()
                    for kd in kinds:
                        if kd in ("Constant", "Linear", "Function"):
                            types.add("TakagiSugeno")
                        elif kd in terms.MONOTONIC:
                            types.add("Tsukamoto")
                        else:
                            types.add("Automatic")
                    if len(types) > 1:
                        raise EngineError(
                            f"output '{out.name}': WeightedAverage cannot infer one type from terms {sorted(kinds)}"
                        )
                    wt = types.pop() if types else "Automatic"
                if wt == "Tsukamoto":
                    bad = kinds - set(terms.MONOTONIC)
                    if bad:
                        raise EngineError(f"output '{out.name}': Tsukamoto needs monotonic terms, got {sorted(bad)}")
                self._weighted_type.append(wt)
                names = {v_.name: q for q, v_ in enumerate([*self.inputs, *self.outputs])}
                for t in used:
                    f = self._formulas.get((v, t))
                    if f is None:
                        continue
                    for nm in f.names - {"x"}:
                        q = names.get(nm)
                        if q is None:
                            raise EngineError(f"Function term '{out.terms[t].name}': unknown variable {nm!r}")
                        if q >= n_in and q - n_in >= o:
                            raise EngineError(
                                f"Function term '{out.terms[t].name}' of output '{out.name}' reads output "
                                f"'{nm}', which is defuzzified after it (only earlier outputs can be read)"
                            )
            else:
                raise EngineError(f"output '{out.name}': defuzzifier {out.defuzzifier!r} is not one of "
                                  f"{', '.join(INTEGRAL + WEIGHTED)}")  # fmt: skip
        for i, inp in enumerate(self.inputs):
            for j, t in enumerate(inp.terms):
                if t.kind == "Linear":
                    raise EngineError(f"input '{inp.name}': a Linear term is a consequent, not an input set")
                f = self._formulas.get((i, j))
                if f is not None:
                    known = {v.name for v in self.inputs} | {"x"}
                    if f.names - known:
                        raise EngineError(f"input '{inp.name}': Function term '{t.name}' may only read x and inputs")
        for a in prog.atoms:
            if a.variable < n_in and a.term is not None and self.kind[a.variable, a.term] == terms.kind_code("Linear"):
                raise EngineError("a condition on a Linear term")
        self._prepare()

    def _reads(self, r: int) -> set[tuple[int, int]]:
        """(output, term) pairs that rule ``r``'s antecedent reads."""
        prog, n_in = self._program, self.num_inputs
        out, stack = set(), [prog.roots[r]]
        a = len(prog.atoms)
        flat = [node for level in prog.levels for node in level]
        while stack:
            j = stack.pop()
            if j < a:
                p = prog.atoms[j]
                if p.variable >= n_in and p.term is not None:
                    out.add((p.variable - n_in, p.term))
            else:
                _, _, left, right = flat[j - a]
                stack += [left, right]
        return out

    # ---------------------------------------------------------------------------------------
    # Index tensors, built once: the hot path below has no Python loop over rules, atoms or
    # conclusions (only over the few distinct hedge chains, norms and term kinds).
    def _prepare(self) -> None:
        prog, n_in = self._program, self.num_inputs
        m = self.kind.shape[1]
        group_index = {g: q for q, g in enumerate(self._groups)}
        n_groups = len(self._groups)
        src = []  # per atom: position in cat([mu.flatten(-2), groups, pad0, nan])
        n_mu = n_in * m
        for p in prog.atoms:
            if p.term is None:
                src.append(n_mu + n_groups + 1)
            elif p.variable < n_in:
                src.append(p.variable * m + p.term)
            else:
                q = group_index.get((p.variable - n_in, p.term))
                src.append(n_mu + (q if q is not None else n_groups))
        self._chained = any(p.variable >= n_in for p in prog.atoms)
        self._has_any = any(p.term is None for p in prog.atoms)
        self.register_buffer("_atom_src", torch.tensor(src, dtype=torch.long), persistent=False)
        hedge_sets = sorted({p.hedges for p in prog.atoms if p.hedges})
        self._atom_hedges = [(h, torch.tensor([p.hedges == h for p in prog.atoms])) for h in hedge_sets]
        self._levels = []
        for level in prog.levels:
            combos = sorted({(op, nm) for op, nm, _, _ in level})
            masks = [(op, nm, torch.tensor([(t[0], t[1]) == (op, nm) for t in level])) for op, nm in combos]
            self._levels.append((torch.tensor([t[2] for t in level]), torch.tensor([t[3] for t in level]), masks))
        self.register_buffer("_roots", torch.tensor(prog.roots, dtype=torch.long), persistent=False)
        self.register_buffer("_conc_rule", torch.tensor([c[0] for c in self._conclusions]), persistent=False)
        conc_hedges = sorted({c[3] for c in self._conclusions if c[3]})
        self._conc_hedges = [(h, torch.tensor([c[3] == h for c in self._conclusions])) for h in conc_hedges]
        self._wave_masks = [torch.tensor([lo <= c[0] < hi for c in self._conclusions]) for lo, hi in self._waves]
        outs = [self.outputs[o] for o, _ in self._groups]
        names = [o.aggregation or "UnboundedSum" for o in outs]
        self._agg_masks = [(nm, torch.tensor([n == nm for n in names])) for nm in sorted(set(names))]
        self._out_groups = [[g for g, (oo, _) in enumerate(self._groups) if oo == o] for o in range(self.num_outputs)]
        self._in_lock = torch.tensor([v.lock_range for v in self.inputs])
        # identity gathers skipped (each a full copy of [rows, P', N]): rules whose roots are
        # the last level's nodes in order, one conclusion per rule, one per concluded term
        n_nodes = sum(len(lv) for lv in prog.levels)
        last = len(prog.atoms) + n_nodes - (len(prog.levels[-1]) if prog.levels else 0)
        self._roots_are_last_level = bool(prog.levels) and prog.roots == list(range(last, last + len(prog.levels[-1])))
        self._conc_identity = [c[0] for c in self._conclusions] == list(range(len(prog.roots)))
        self._groups_identity = self._group_table.shape[1] == 1 and self._group_table[:, 0].tolist() == list(
            range(len(self._conclusions)))
        self._unit_weights = all(w == 1.0 for w in self._rule_weights)

    def _flat(self, t: Tensor, tail: int) -> Tensor:
        """A ``[*P, ...tail dims]`` tensor as ``[P', 1, ...tail]`` (P' = prod(P), 1 without P)."""
        lead = t.shape[: t.dim() - tail]
        return t.reshape(math.prod(lead) if lead else 1, 1, *t.shape[t.dim() - tail :])

    # Layout: the hot path keeps the dim it picks from first -- memberships [I * M, P', N],
    # atom / node / rule / conclusion degrees [A | R | C, P', N] -- so that every gather is an
    # ``index_select`` of whole contiguous rows and every per-rule mask is ``[L, 1, 1]``.
    def _input_memberships(self, xt: Tensor, params: Tensor, height: Tensor) -> Tensor:
        """``xt [I, P', N]`` -> ``[I * M, P', N]`` (Function input sets from their formulas).
        ``params [P', 1, V, M, K]``, ``height [P', 1, V, M]``."""
        n_in = self.num_inputs
        pt = params[:, 0, :n_in].permute(1, 2, 0, 3).unsqueeze(-2)  # [I, M, P', 1, K]
        ht = height[:, 0, :n_in].permute(1, 2, 0).unsqueeze(-1)  # [I, M, P', 1]
        mu = terms.evaluate_broadcast(xt[:, None], pt, self.kind[:n_in, :, None, None], ht)  # [I, M, P', N]
        for (i, j), f in self._formulas.items():
            if i < n_in:
                env = {v.name: xt[q] for q, v in enumerate(self.inputs)}
                env["x"] = xt[i]
                val = f(env).expand(xt.shape[1:]).to(mu.dtype)
                mask = torch.zeros(mu.shape[:2], dtype=torch.bool, device=xt.device)
                mask[i, j] = True
                mu = torch.where(mask[:, :, None, None], val, mu)
        return mu.reshape(-1, *mu.shape[2:])

    def _group_degrees(self, d: Tensor) -> Tensor:
        """``d [C, P', N]`` conclusion degrees -> ``[G, P', N]`` per concluded (output, term),
        folded with the output's aggregation (UnboundedSum where it has none, as fuzzylite)."""
        table = self._group_table
        if self._groups_identity:
            return d
        if table.shape[1] == 1:  # each (output, term) concluded once: no fold
            return d.index_select(0, table[:, 0])
        padded = torch.cat([d, torch.zeros_like(d[:1])], 0)
        picked = padded.index_select(0, table.flatten()).view(*table.shape, *d.shape[1:])  # [G, L, P', N]
        res = None
        for name, mask in self._agg_masks:
            val = norms.snorm_reduce(name, picked, 1)
            res = val if res is None else torch.where(mask.to(d.device)[:, None, None], val, res)
        return res

    def _firing(self, flat: Tensor) -> Tensor:
        """Conclusion degrees ``[C, P', N]`` from input memberships ``[I * M, P', N]``."""
        dev = flat.device
        d = None
        for w_i in range(len(self._waves)):
            source = flat
            if self._chained or self._has_any:
                lead = flat.shape[1:]
                groups = (self._group_degrees(d) if d is not None
                          else torch.zeros(len(self._groups), *lead, dtype=flat.dtype, device=dev))  # fmt: skip
                pad = torch.zeros(1, *lead, dtype=flat.dtype, device=dev)
                source = torch.cat([flat, groups, pad, torch.full_like(pad, math.nan)], 0)
            table = source.index_select(0, self._atom_src)  # [A, P', N]
            for hedges, mask in self._atom_hedges:
                table = torch.where(mask.to(dev)[:, None, None], _apply_hedges(hedges, table), table)
            out = None
            for k, (left_idx, right_idx, masks) in enumerate(self._levels):
                left, right = table.index_select(0, left_idx.to(dev)), table.index_select(0, right_idx.to(dev))
                out = None
                for op, nm, mask in masks:
                    val = norms.tnorm(nm, left, right) if op == "and" else norms.snorm(nm, left, right)
                    out = val if out is None else torch.where(mask.to(dev)[:, None, None], val, out)
                if k + 1 < len(self._levels) or not self._roots_are_last_level:
                    table = torch.cat([table, out], 0)
            w = out if self._roots_are_last_level else table.index_select(0, self._roots)  # [R, P', N]
            if not self._unit_weights:
                w = w * self.rule_weights[:, None, None]
            new = w if self._conc_identity else w.index_select(0, self._conc_rule)  # [C, P', N]
            for hedges, mask in self._conc_hedges:
                new = torch.where(mask.to(dev)[:, None, None], _apply_hedges(hedges, new), new)
            if len(self._waves) > 1:  # later waves' conclusions are 0 until their wave runs
                keep = torch.zeros_like(new) if d is None else d
                new = torch.where(self._wave_masks[w_i].to(dev)[:, None, None], new, keep)
            d = new
        return d

    def _integral(self, o: int, d: Tensor, params: Tensor, height: Tensor) -> Tensor:
        out = self.outputs[o]
        v = self.num_inputs + o
        lo, hi = out.range
        res = int(out.resolution)
        dev = d.device
        cs = self._out_conclusions[o]
        if not cs:
            return torch.full(d.shape[1:], math.nan, dtype=d.dtype, device=dev)
        grid = lo + (torch.arange(res, dtype=d.dtype, device=dev) + 0.5) * ((hi - lo) / res)
        # the output's sets on the grid: [P', G, M] -> [P', M, G]
        mu = terms.evaluate(grid[None, :, None], params[:, :, v : v + 1], self.kind[v : v + 1], height[:, :, v : v + 1])[:, :, 0]
        for (vv, j), f in self._formulas.items():
            if vv == v:
                col = f({"x": grid}).expand(res).to(mu.dtype)
                mu = torch.where(torch.arange(mu.shape[-1], device=dev) == j, col[:, None], mu)
        mu = mu.transpose(-1, -2)
        imp = self.blocks[self._block_of(self._conclusions[cs[0]][0])].implication
        agg, name = out.aggregation, out.defuzzifier
        if agg == "Maximum":
            # t-norms are monotone, so max_c T(d_c, mu_k) = T(max_{c -> k} d_c, mu_k): group
            # first, then fold the K' concluded terms into one [P', N, G] buffer
            q = self._out_groups[o]
            a = self._group_degrees(d).index_select(0, torch.tensor(q, device=dev))  # [K', P', N]
            sets = mu[:, [self._groups[g][1] for g in q]]  # [P', K', G]

            def run(a_: Tensor) -> Tensor:
                return integral_defuzzify(name, _fold_max_tnorm(imp, a_, sets), grid)
        else:
            a = d.index_select(0, torch.tensor(cs, device=dev))  # [C', P', N]
            sets = mu[:, [self._conclusions[c][2] for c in cs]].transpose(0, 1)[:, :, None]  # [C', P', 1, G]

            def run(a_: Tensor) -> Tensor:
                y = norms.snorm_reduce(agg, norms.tnorm(imp, a_[..., None], sets), 0)
                return integral_defuzzify(name, y, grid)

        # Row tiles when nothing needs a gradient: the aggregated set [P', N, G] is the cost of
        # a Mamdani engine, and a tile of 2^17 values (1 MiB in float64, the L2 of the
        # benchmark machine) stays in cache. Each tile is one vectorised pass over all its rows
        # and grid points; the tile count is N / rows, not N.
        n = a.shape[-1]
        rows = max(1, (1 << 17) // (res * a.shape[1]))
        if n <= rows or (torch.is_grad_enabled() and (a.requires_grad or sets.requires_grad)):
            return run(a)
        return torch.cat([run(a[..., i : i + rows]) for i in range(0, n, rows)], -1)

    def _block_of(self, r: int) -> int:
        count = 0
        for b, block in enumerate(self.blocks):
            count += len(block.rules)
            if r < count:
                return b
        raise IndexError(r)

    def _weighted(self, o: int, d: Tensor, env: dict[str, Tensor], params: Tensor, height: Tensor) -> Tensor:
        out = self.outputs[o]
        v = self.num_inputs + o
        q = self._out_groups[o]
        dev = d.device
        if not q:
            return torch.full(d.shape[1:], math.nan, dtype=d.dtype, device=dev)
        g = self._group_degrees(d)
        if q != list(range(len(self._groups))):
            g = g.index_select(0, torch.tensor(q, device=dev))  # [K', P', N]
        t_idx = [self._groups[gg][1] for gg in q]
        p = params[:, 0, v, t_idx]  # [P', K', K]
        pk = p.transpose(0, 1)[:, :, None]  # [K', P', 1, K]
        kd = self.kind[v, t_idx][:, None, None]  # [K', 1, 1]
        hk = height[:, 0, v, t_idx].T[:, :, None]  # [K', P', 1]
        wt = self._weighted_type[o]
        if wt == "Tsukamoto":
            z = terms.tsukamoto(g, pk, kd, hk)
        else:
            lin = kd == terms.kind_code("Linear")
            n_in = self.num_inputs

            def linear() -> Tensor:  # z_k = x . c_k + k_k: one batched matmul -> [K', P', N]
                x = env["__inputs__"]  # [P', N, I]
                return (p[..., :n_in] @ x.transpose(-1, -2)).transpose(0, 1) + p[..., n_in].T[:, :, None]

            if bool(lin.all()):  # TSK-1
                z = linear()
            else:
                z = terms.evaluate_broadcast(g, pk, kd, hk)  # term.membership(w)
                if bool(lin.any()):
                    z = torch.where(lin, linear(), z)
            for col, t in enumerate(t_idx):
                f = self._formulas.get((v, t))
                if f is not None:
                    val = f({**env, "x": g[col]}).expand(g.shape[1:]).to(z.dtype)
                    z = torch.where((torch.arange(len(t_idx), device=dev) == col)[:, None, None], val, z)
        den = g.sum(0)
        ok = den != 0
        val = (g * z).sum(0) / torch.where(ok, den, 1.0)
        if out.defuzzifier == "WeightedSum":
            val = val * den
        return torch.where(ok, val, math.nan)

    def forward(self, x: Tensor, *, update_state: bool = True) -> Tensor:
        """``x: [*P, ..., I] -> [*P, ..., O]`` (each member's rows flattened in order for
        lock-previous).

        ``update_state``: store each member's last row of outputs in ``previous [*P, O]``
        (lock-previous outputs).

        A row with any NaN or +-inf input is a row where nothing fires: every output is NaN
        before ``default`` and lock-previous apply (so it is the output's ``default``, or
        NaN where the file says ``default: nan``, as fuzzylite), and it gives zero gradient to
        every parameter (the row is evaluated at 0 and masked; no host sync).
        """
        if x.shape[-1] != self.num_inputs:
            raise ValueError(f"input must be [..., I={self.num_inputs}], got {tuple(x.shape)}")
        P = self.batch_shape
        if len(P) and tuple(x.shape[: len(P)]) != tuple(P):
            raise ValueError(f"input must be [*P={tuple(P)}, ..., I], got {tuple(x.shape)}")
        lead = x.shape[:-1]
        n_p = math.prod(P) if len(P) else 1
        x = x.reshape(n_p, -1, self.num_inputs).to(self.raw_params.dtype)
        x, finite = finite_samples(x)  # a row with NaN / +-inf: no output, no gradient
        params = self._flat(self.params, 3)  # [P', 1, V, M, K]
        height = self._flat(self.height, 2)  # [P', 1, V, M]
        n_in = self.num_inputs
        lock = self._in_lock.to(x.device)
        if bool(lock.any()):
            clipped = torch.minimum(torch.maximum(x, self.ranges[:n_in, 0]), self.ranges[:n_in, 1])
            x = torch.where(lock & ~torch.isnan(x), clipped, x)
        xt = x.permute(2, 0, 1).contiguous()  # [I, P', N]
        d = self._firing(self._input_memberships(xt, params, height))
        env = {v.name: xt[i] for i, v in enumerate(self.inputs)}
        env["__inputs__"] = x
        previous = self.previous.reshape(n_p, self.num_outputs)
        values = []
        for o, out in enumerate(self.outputs):
            if out.defuzzifier in INTEGRAL:
                y = self._integral(o, d, params, height)
            else:
                y = self._weighted(o, d, env, params, height)
            y = torch.where(finite[..., 0], y, math.nan)
            if out.lock_previous:
                y = lock_previous(y[..., None], previous[:, o : o + 1])[..., 0]
            if not math.isnan(out.default):
                y = torch.where(torch.isnan(y), torch.full_like(y, out.default), y)
            if out.lock_range:
                lo, hi = out.range
                y = torch.where(torch.isnan(y), y, y.clamp(lo, hi))
            env[out.name] = y
            values.append(y)
        y = torch.stack(values, -1)  # [P', N, O]
        if update_state and y.shape[1] > 0:
            with torch.no_grad():
                self.previous.copy_(y[:, -1].detach().reshape(self.previous.shape))
        return y.reshape(*lead, self.num_outputs)

    def extra_repr(self) -> str:
        return (
            f"inputs={[v.name for v in self.inputs]}, outputs={[v.name for v in self.outputs]}, "
            f"rules={self.num_rules}, waves={len(self._waves)}"
        )
