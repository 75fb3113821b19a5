"""``FuzzyController``: a batched fuzzy logic controller as an ``nn.Module``.

The module owns the input sets, the output sets, the rule base and its consequents; the maths
is in :mod:`fuzzyrl.fuzzy.inference`. One controller or a population of ``P`` (``batch_shape=(P,)``)
share the rule structure (antecedents) and each own their parameters and consequents.

>>> from fuzzyrl.fuzzy.membership import Variable, triangle
>>> from fuzzyrl.fuzzy.rules import parse_rules
>>> err = Variable("err", [triangle("neg", -2, -1, 0), triangle("pos", 0, 1, 2)], (-1, 1))
>>> out = Variable("u", [triangle("down", -2, -1, 0), triangle("up", 0, 1, 2)], (-1, 1))
>>> rules = parse_rules("IF err IS neg THEN u IS up\\nIF err IS pos THEN u IS down", [err], [out])
>>> flc = FuzzyController([err], [out], rules, tnorm="min", defuzz="weighted_average")
>>> flc(torch.tensor([[-0.5], [0.25]]))
tensor([[ 1.],
        [-1.]])
>>> pop = FuzzyController([err], [out], rules, defuzz="centroid", batch_shape=(64,))
>>> pop(torch.zeros(64, 4096, 1)).shape
torch.Size([64, 4096, 1])
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor, nn

from . import inference
from . import membership as mf
from .membership import MembershipFunctions, Variable
from .rules import RuleBase, full_grid, parse_rules

__all__ = ["FuzzyController", "FuzzyOutput", "DEFUZZIFIERS"]

DEFUZZIFIERS = ("weighted_average", "singleton_coa", "centroid")


class FuzzyOutput(NamedTuple):
    """Everything one inference step computes."""

    output: Tensor
    """``[*P, *B, O]`` crisp outputs."""
    firing: Tensor
    """``[*P, *B, R]`` rule firing strengths (weights applied)."""
    fired: Tensor
    """``[*P, *B]`` bool: at least one rule fired (else ``output`` is the default)."""


class FuzzyController(nn.Module):
    """A fuzzy controller: fuzzify, fire rules, defuzzify.

    Args:
        inputs: input variables with their sets (``I`` of them).
        outputs: output variables (``O``); their sets are needed for named consequents.
        rules: a :class:`RuleBase`, or rule text in the syntax of :mod:`fuzzyrl.fuzzy.rules`.
        tnorm: ``"min"`` (Mamdani, P0) or ``"product"`` (P1).
        defuzz: ``"weighted_average"`` (height / TSK-0 over each rule's consequent value: the
            peak of its output set, or a number), ``"singleton_coa"`` (max-aggregated heights over
            the output sets' peaks) or ``"centroid"`` (Mamdani max-min over continuous output sets).
        centroid: ``"exact"`` (closed form, piecewise-linear output sets) or ``"grid"``.
        resolution: grid points for ``centroid="grid"``.
        default: output(s) ``[O]`` or a scalar used where no rule fires.
        batch_shape: population dims ``P``.
        learn_mf: input sets are learnable (constrained parametrisation).
        learn_output_mf: output sets are learnable.
        learn_consequents: per-rule consequent values are learnable (weighted average only;
            initialised from the named sets' peaks).
        dtype: parameter dtype.

    ``forward(x: [*P, *B, I]) -> [*P, *B, O]``; :meth:`infer` also returns firing strengths and
    the no-rule-fired mask.

    Non-finite values, decided per kind:

    * inputs (defined, not refused -- a check that raises would cost a host sync per step): a
      sample with any NaN or +-inf input fires no rule, so its output is ``default``, its
      ``fired`` is False and it contributes exactly zero gradient to every parameter (one NaN
      sample in a ``learn_mf`` batch cannot poison the others);
    * ``default``, numeric consequents and output ranges (refused at construction): each must be
      finite in ``dtype`` (``1e308`` is inf in float32), else :class:`ValueError` naming it;
    * under ``defuzz="centroid"`` an output set of zero width (a singleton) has no area, so it is
      refused at construction; a learnt set that collapses to zero width later gives ``default``
      with ``fired=False`` (never the default with ``fired=True``).

    Input and output names must differ in more than case (rule text matches them
    case-insensitively, as it does set names).
    """

    def __init__(
        self,
        inputs: Sequence[Variable],
        outputs: Sequence[Variable],
        rules: RuleBase | str,
        *,
        tnorm: str = "product",
        defuzz: str = "weighted_average",
        centroid: str = "exact",
        resolution: int = 1001,
        default: float | Sequence[float] = 0.0,
        batch_shape: Sequence[int] = (),
        learn_mf: bool = False,
        learn_output_mf: bool = False,
        learn_consequents: bool = False,
        dtype: torch.dtype = torch.float32,
    ):
        super().__init__()
        if tnorm not in inference.TNORMS:
            raise ValueError(f"tnorm: {tnorm!r} is not one of {', '.join(map(repr, inference.TNORMS))}")
        if defuzz not in DEFUZZIFIERS:
            raise ValueError(f"defuzz: {defuzz!r} is not one of {', '.join(map(repr, DEFUZZIFIERS))}")
        if centroid not in ("exact", "grid"):
            raise ValueError(f"centroid: {centroid!r} is not one of 'exact', 'grid'")
        if int(resolution) < 2:
            raise ValueError(f"resolution: {resolution} must be at least 2")
        inputs, outputs = list(inputs), list(outputs)
        if not inputs or not outputs:
            raise ValueError("a controller needs at least one input and one output variable")
        for role, variables in (("input", inputs), ("output", outputs)):
            # rule text matches names case-insensitively (as set names): 'x' and 'X' would be one
            names = [v.name.lower() for v in variables]
            dup = sorted({v.name for v in variables if names.count(v.name.lower()) > 1})
            if dup:
                raise ValueError(
                    f"duplicate {role} names {dup}: names are case-insensitive in rule text, so they must differ "
                    "in more than case"
                )
        if isinstance(rules, str):
            rules = parse_rules(rules, inputs, outputs)
        rules.check(inputs, outputs)
        self.inputs, self.outputs = inputs, outputs
        self.tnorm, self.defuzz, self.centroid, self.resolution = tnorm, defuzz, centroid, int(resolution)
        self.batch_shape = torch.Size(batch_shape)
        P = self.batch_shape
        self.input_sets = MembershipFunctions(inputs, batch_shape=P, learnable=learn_mf, dtype=dtype)
        needs_sets = defuzz != "weighted_average" or rules.consequents is not None
        if needs_sets:
            for var in outputs:
                if not var.terms:
                    raise ValueError(f"output '{var.name}' has no sets; {defuzz} with named consequents needs them")
        if defuzz == "centroid":
            for var in outputs:
                if var.range is None:
                    raise ValueError(f"output '{var.name}' needs a range (universe) for the centroid")
                lo, hi = var.range
                for t in var.terms:
                    if t.kind == mf.GAUSSIAN:
                        continue
                    left = lo if t.kind == mf.LEFT_SHOULDER else max(t.params[0], lo)
                    right = hi if t.kind == mf.RIGHT_SHOULDER else min(t.params[3], hi)
                    if right - left <= 0:
                        raise ValueError(
                            f"output '{var.name}', set '{t.name}' {tuple(t.params)}: no area inside the range "
                            f"{var.range} (zero width or outside), so the centroid cannot use it; give it a width "
                            "or use defuzz='singleton_coa'"
                        )
                if centroid == "exact" and any(t.kind == mf.GAUSSIAN for t in var.terms):
                    raise ValueError(
                        f"output '{var.name}' has gaussian sets: use centroid='grid' (exact needs piecewise-linear sets)"
                    )
        self.output_sets = (
            MembershipFunctions(outputs, batch_shape=P, learnable=learn_output_mf, dtype=dtype)
            if all(v.terms for v in outputs)
            else None
        )
        universe = torch.tensor([v.range if v.range is not None else (0.0, 0.0) for v in outputs], dtype=dtype)
        if not bool(torch.isfinite(universe).all()):
            bad = next(v for v, u in zip(outputs, universe) if not bool(torch.isfinite(u).all()))
            raise ValueError(f"output {bad.name!r}: range {bad.range} is not finite in {dtype}")
        self.register_buffer("universe", universe)
        self.register_buffer("antecedents", rules.antecedents.clone())
        self.register_buffer("rule_weights", rules.weights.to(dtype).clone())
        self._unit_weights = bool((rules.weights == 1).all())  # skip the multiply when all are 1
        # product t-norm over a full grid of rules: the weighted average is separable (forward only)
        sizes = [len(v.terms) for v in inputs]
        grid = full_grid(sizes) if all(sizes) else None
        self._grid_sizes = (
            sizes
            if tnorm == "product" and defuzz == "weighted_average" and self._unit_weights
            and grid is not None and torch.equal(rules.antecedents, grid)
            else None
        )
        default = torch.as_tensor(default, dtype=dtype).expand(len(outputs)).clone()
        if not bool(torch.isfinite(default).all()):
            raise ValueError(
                f"default: {default.tolist()} is not finite in {dtype}; the output where no rule fires "
                "must be a finite number (per output)"
            )
        self.register_buffer("default", default)
        if rules.consequents is not None:
            cons = rules.consequents.expand(*P, *rules.consequents.shape[-2:]).clone()
            self.register_buffer("consequents", cons)
        else:
            if defuzz != "weighted_average":
                raise ValueError(f"{defuzz} needs named consequents (output set names), not numbers")
            self.consequents = None
        values = None
        if rules.consequent_values is not None:
            values = rules.consequent_values.to(dtype)
        elif learn_consequents:
            if defuzz != "weighted_average":
                raise ValueError("learn_consequents needs defuzz='weighted_average'")
            values = self._peak_values(self.consequents)
        if values is not None:
            finite = torch.isfinite(values)
            if not bool(finite.all()):
                r, o = (int(v) for v in torch.nonzero(~finite)[0][-2:])
                value = float(rules.consequent_values.reshape(-1, *values.shape[-2:])[0, r, o]) \
                    if rules.consequent_values is not None else float("nan")
                raise ValueError(
                    f"rule {r}, output '{outputs[o].name}': consequent {value!r} is not finite in {dtype}"
                )
            values = values.expand(*P, *values.shape[-2:]).clone()
            if learn_consequents:
                self.consequent_values = nn.Parameter(values)
            else:
                self.register_buffer("consequent_values", values)
        else:
            self.consequent_values = None
        self._cache: dict[str, tuple] = {}

    # ---------------------------------------------------------------------------------------
    @property
    def num_inputs(self) -> int:
        return len(self.inputs)

    @property
    def num_outputs(self) -> int:
        return len(self.outputs)

    @property
    def num_rules(self) -> int:
        return self.antecedents.shape[0]

    def _peak_values(self, consequents: Tensor) -> Tensor:
        """Per-rule consequent values from the named output sets' peaks: ``[*P, R, O]``."""
        pk = self.output_sets.peaks()  # [*P, O, K]
        pk = pk.unsqueeze(-3).expand(*consequents.shape, pk.shape[-1])
        return torch.gather(pk, -1, consequents.unsqueeze(-1)).squeeze(-1)

    def rule_outputs(self) -> Tensor:
        """``[*P, R, O]`` each rule's crisp consequent (weighted average)."""
        if self.consequent_values is not None:
            return self.consequent_values
        sources = (self.consequents, self.output_sets.raw)
        return self._cached("rule_values", sources, lambda: self._peak_values(self.consequents))

    def _cached(self, name: str, sources: Tensor | tuple[Tensor, ...], build):
        """``build()`` memoised on the ``sources``' identity and version (rebuilt after in-place
        edits such as a GA writing consequents; never cached while a source needs gradients)."""
        sources = sources if isinstance(sources, tuple) else (sources,)
        hit = self._cache.get(name)
        if hit is not None and torch.compiler.is_compiling():
            return hit[1]  # tracing (torch.export / compile): the warm-up call filled the cache
        if any(s.requires_grad for s in sources):
            return build()
        key = tuple((s.data_ptr(), s._version, s.device, s.dtype, tuple(s.shape)) for s in sources)
        if hit is not None and hit[0] == key:
            return hit[1]
        value = build()
        self._cache[name] = (key, value)
        return value

    def _centroid_plan(self) -> inference.CentroidPlan:
        sets = self.output_sets
        return self._cached(
            "plan", sets.raw, lambda: inference.centroid_plan(sets.params, sets.kind, sets.valid, self.universe)
        )

    def _term_table(self) -> Tensor:
        k = self.output_sets.kind.shape[-1]
        return self._cached("table", self.consequents, lambda: inference.rules_by_term(self.consequents, k))

    def _apply(self, fn, recurse=True):  # device/dtype moves invalidate the caches
        self._cache = {}
        return super()._apply(fn, recurse)

    # ---------------------------------------------------------------------------------------
    def infer(self, x: Tensor) -> FuzzyOutput:
        """Run the controller and return outputs, firing strengths and the fired mask.

        Args:
            x: ``[*P, *B, I]`` crisp inputs in the input variables' units.
        """
        P = self.batch_shape
        if x.dim() < len(P) + 1 or x.shape[-1] != self.num_inputs or x.shape[: len(P)] != P:
            raise ValueError(
                f"input must be [*batch_shape={tuple(P)}, ..., I={self.num_inputs}], got {tuple(x.shape)}"
            )
        b_shape = x.shape[len(P) : -1]
        x, finite = inference.finite_samples(x.reshape(*P, -1, self.num_inputs))  # [*P, N, I], [*P, N, 1]
        mu = self.input_sets(x)  # [*P, N, I, M]
        w = inference.firing_strength(
            mu, self.antecedents, None if self._unit_weights else self.rule_weights, self.tnorm
        )
        w = torch.where(finite, w, 0.0)  # a non-finite sample fires nothing
        p = len(P)
        if self.defuzz == "weighted_average":
            out, fired = inference.weighted_average(w, self.rule_outputs(), self.default)
        else:
            table = self._term_table()  # [*P, O, K, L]
            table = table.unsqueeze(p) if p else table
            if self.defuzz == "singleton_coa":
                values = self.output_sets.peaks()  # [*P, O, K]
                values = values.unsqueeze(p) if p else values
                out, fired = inference.singleton_coa(w, table, values, self.default)
            else:
                h = inference.term_heights(w, table)  # [*P, N, O, K]
                if self.centroid == "exact":
                    plan = self._centroid_plan()
                    plan = inference.CentroidPlan(*(t.unsqueeze(p) for t in plan))  # [*P, 1, O, ...]
                    out, nonempty = inference.centroid_exact(h, plan, self.default)
                else:
                    params = self.output_sets.params.unsqueeze(p)
                    out, nonempty = inference.centroid_grid(
                        h, params, self.output_sets.kind, self.output_sets.valid, self.universe,
                        self.resolution, self.default,
                    )
                # an envelope of zero area (a learnt output set collapsed to zero width) gives the
                # default: report it as not fired rather than fired with the default
                fired = (w.sum(-1) > 0) & nonempty.all(-1)
                out = torch.where(fired.unsqueeze(-1), out, self.default.expand_as(out))
        return FuzzyOutput(
            out.reshape(*P, *b_shape, self.num_outputs),
            w.reshape(*P, *b_shape, self.num_rules),
            fired.reshape(*P, *b_shape),
        )

    def forward(self, x: Tensor) -> Tensor:
        """``x: [*P, *B, I] -> [*P, *B, O]`` crisp outputs."""
        if self._grid_sizes is None:
            return self.infer(x).output
        P = self.batch_shape
        if x.dim() < len(P) + 1 or x.shape[-1] != self.num_inputs or x.shape[: len(P)] != P:
            return self.infer(x).output  # let infer() raise the error
        b_shape = x.shape[len(P) : -1]
        x, finite = inference.finite_samples(x.reshape(*P, -1, self.num_inputs))
        mu = self.input_sets(x)  # [*P, N, I, M]
        out, _ = inference.grid_weighted_average(mu, self._grid_sizes, self.rule_outputs(), self.default,
                                                 population=len(P) > 0)
        out = torch.where(finite, out, self.default)  # as infer(): default, no gradient
        return out.reshape(*P, *b_shape, self.num_outputs)

    def extra_repr(self) -> str:
        return (
            f"inputs={[v.name for v in self.inputs]}, outputs={[v.name for v in self.outputs]}, "
            f"rules={self.num_rules}, tnorm={self.tnorm!r}, defuzz={self.defuzz!r}, "
            f"batch_shape={tuple(self.batch_shape)}"
        )
