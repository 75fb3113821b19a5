r"""Hierarchical fuzzy control: behaviours fused by context rules (P1 eq 2).

Each behaviour is a :class:`~fuzzyrl.fuzzy.controller.FuzzyController` reading some of the sensor
inputs. Context rules (Saffiotti) over derived features -- e.g. ``d1`` = the nearest front
reading -- give each behaviour a weight :math:`BW_b` (the max truth of the context rules that
name it), and the commands are fused by

.. math:: C = \frac{\sum_b BW_b C_b}{\sum_b BW_b}.

For learning (P1 eq 3-4) the controller also reports, for every rule of every behaviour, its
firing strength and its share of the fused output

.. math:: c_{b,r} = \frac{BW_b}{\sum_{b'} BW_{b'}} \cdot \frac{\alpha_r y_r}{\sum_{r' \in b} \alpha_{r'}},
   \qquad \sum_{b,r} c_{b,r} = C,

flattened over behaviours in the order they were given (rule ``r`` of behaviour ``b`` is global
rule ``rule_offsets[b] + r``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import torch
from torch import Tensor, nn

from . import inference
from .controller import FuzzyController
from .membership import MembershipFunctions, Variable, triangle
from .rules import parse_rules

__all__ = ["HierarchicalController", "HierarchicalOutput"]


class HierarchicalOutput(NamedTuple):
    """One step of a hierarchical controller."""

    output: Tensor
    """``[*P, *B, O]`` fused command."""
    behaviour_weights: Tensor
    """``[*P, *B, NB]`` context truth value of each behaviour (BW)."""
    behaviour_outputs: Tensor
    """``[*P, *B, NB, O]`` each behaviour's own command (C_b)."""
    firing: Tensor
    """``[*P, *B, R]`` firing strength of every rule of every behaviour (flattened)."""
    contribution: Tensor
    """``[*P, *B, R, O]`` each rule's share of the fused output (sums to ``output``)."""


class HierarchicalController(nn.Module):
    """Behaviour controllers coordinated by fuzzy context rules.

    Args:
        behaviours: name -> controller (same outputs and ``batch_shape`` for all).
        behaviour_inputs: name -> indices of the sensor vector the behaviour reads, in the
            order of its input variables.
        context_features: derived context inputs, each the *minimum* over a group of sensor
            indices (``[[0, 1, 2], [3, 4], [5, 6]]`` for P1's d1, d2, d3); their variables
            ``context_variables`` carry the sets.
        context_rules: text ``IF d1 IS LOW THEN behaviour IS avoid`` (one output variable
            named ``behaviour`` whose sets are the behaviour names).
        context_tnorm: t-norm of the context rules (``"min"``, Saffiotti's choice).
        default: fused command ``[O]`` where no context rule fires; must be finite.

    A sensor vector with any NaN or +-inf entry is a sample where nothing fires: its fused
    command is ``default``, every weight, firing strength and contribution is 0, and it gives
    zero gradient (as :class:`FuzzyController` does; no host sync).
    """

    def __init__(
        self,
        behaviours: Mapping[str, FuzzyController],
        behaviour_inputs: Mapping[str, Sequence[int]],
        context_features: Sequence[Sequence[int]],
        context_variables: Sequence[Variable],
        context_rules: str,
        *,
        context_tnorm: str = "min",
        default: float | Sequence[float] = 0.0,
    ):
        super().__init__()
        names = list(behaviours)
        if not names:
            raise ValueError("a hierarchical controller needs at least one behaviour")
        if set(behaviour_inputs) != set(names):
            raise ValueError(f"behaviour_inputs must name exactly the behaviours {names}")
        first = behaviours[names[0]]
        for n in names:
            b = behaviours[n]
            if b.batch_shape != first.batch_shape:
                raise ValueError(f"behaviour '{n}' has batch_shape {tuple(b.batch_shape)}, expected {tuple(first.batch_shape)}")
            if b.num_outputs != first.num_outputs:
                raise ValueError(f"behaviour '{n}' has {b.num_outputs} outputs, expected {first.num_outputs}")
            if len(behaviour_inputs[n]) != b.num_inputs:
                raise ValueError(f"behaviour '{n}' reads {b.num_inputs} inputs but {len(behaviour_inputs[n])} indices were given")
        if len(context_features) != len(context_variables):
            raise ValueError("context_features and context_variables must have the same length")
        self.behaviour_names = names
        self.behaviours = nn.ModuleDict({n: behaviours[n] for n in names})
        self.batch_shape = first.batch_shape
        for n in names:
            self.register_buffer(f"_inputs_{n}", torch.as_tensor(list(behaviour_inputs[n]), dtype=torch.long))
        width = max(len(g) for g in context_features)
        groups = torch.tensor([list(g) + [g[0]] * (width - len(g)) for g in context_features], dtype=torch.long)
        self.register_buffer("context_groups", groups)  # [G, width], padded by repetition (min-safe)
        self.context_variables = list(context_variables)
        dtype = first.default.dtype
        self.context_sets = MembershipFunctions(context_variables, batch_shape=self.batch_shape, dtype=dtype)
        target = Variable("behaviour", [triangle(n, k, k, k) for k, n in enumerate(names)])
        ctx = parse_rules(context_rules, context_variables, [target])
        self.register_buffer("context_antecedents", ctx.antecedents)
        self.register_buffer("context_table", inference.rules_by_term(ctx.consequents, len(names)))
        self.register_buffer("context_weights", ctx.weights.to(dtype))
        self.context_tnorm = context_tnorm
        self.register_buffer("default", torch.as_tensor(default, dtype=dtype).expand(first.num_outputs).clone())
        if not bool(torch.isfinite(self.default).all()):
            raise ValueError(f"default: {self.default.tolist()} is not finite in {dtype}; it must be a finite number")
        counts = [behaviours[n].num_rules for n in names]
        self.rule_offsets = [0] + list(torch.tensor(counts).cumsum(0).tolist())
        self.register_buffer(
            "rule_behaviour", torch.repeat_interleave(torch.arange(len(names)), torch.tensor(counts))
        )

    @property
    def num_rules(self) -> int:
        return self.rule_offsets[-1]

    @property
    def num_outputs(self) -> int:
        return self.default.shape[0]

    def behaviour_inputs(self, name: str) -> Tensor:
        return getattr(self, f"_inputs_{name}")

    def context_weights_of(self, x: Tensor) -> Tensor:
        """``x: [*P, *B, I] -> BW [*P, *B, NB]`` (0 for a sample with a non-finite entry)."""
        x, finite = inference.finite_samples(x)
        d = x[..., self.context_groups].amin(-1)  # [*P, *B, G]
        mu = self.context_sets(d)
        w = inference.firing_strength(mu, self.context_antecedents, self.context_weights, self.context_tnorm)
        return torch.where(finite, inference.term_heights(w, self.context_table)[..., 0, :], 0.0)

    def infer(self, x: Tensor) -> HierarchicalOutput:
        """Run every behaviour, weight by context and fuse. ``x: [*P, *B, I]`` sensor vector."""
        bw = self.context_weights_of(x)
        outs, firings, shares = [], [], []
        for name in self.behaviour_names:
            b = self.behaviours[name]
            res = b.infer(x[..., self.behaviour_inputs(name)])
            y = b.rule_outputs().reshape(*b.batch_shape, *([1] * (x.dim() - 1 - len(b.batch_shape))), b.num_rules, b.num_outputs)
            total = res.firing.sum(-1, keepdim=True)
            share = torch.where(total > 0, res.firing / torch.where(total > 0, total, torch.ones_like(total)), torch.zeros_like(total))
            outs.append(res.output)
            firings.append(res.firing)
            shares.append(share.unsqueeze(-1) * y)  # [*P, *B, R_b, O]: rule's part of C_b
        c_b = torch.stack(outs, -2)  # [*P, *B, NB, O]
        fused, fired = inference.weighted_average(bw, c_b, self.default)
        total_bw = bw.sum(-1, keepdim=True)
        frac = torch.where(total_bw > 0, bw / torch.where(total_bw > 0, total_bw, torch.ones_like(total_bw)), torch.zeros_like(bw))
        contribution = torch.cat(
            [shares[k] * frac[..., k, None, None] for k in range(len(self.behaviour_names))], dim=-2
        )
        return HierarchicalOutput(fused, bw, c_b, torch.cat(firings, -1), contribution)

    def forward(self, x: Tensor) -> Tensor:
        """``x: [*P, *B, I] -> [*P, *B, O]`` fused command (without the per-rule bookkeeping)."""
        bw = self.context_weights_of(x)
        c_b = torch.stack([self.behaviours[n](x[..., self.behaviour_inputs(n)]) for n in self.behaviour_names], -2)
        return inference.weighted_average(bw, c_b, self.default)[0]
