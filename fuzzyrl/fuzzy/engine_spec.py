"""The description a :class:`~fuzzyrl.fuzzy.engine.FuzzyEngine` is built from.

Frozen dataclasses for terms, variables, propositions, rules and rule blocks, as
:mod:`.fll_engine` and :mod:`.fis` produce them; :class:`EngineError` for what fuzzyrl cannot
compute.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "TermSpec", "InputSpec", "OutputSpec", "Proposition", "RuleSpec", "BlockSpec", "EngineError",
    "INTEGRAL", "WEIGHTED",
]  # fmt: skip

INTEGRAL = ("Centroid", "Bisector", "MeanOfMaximum", "SmallestOfMaximum", "LargestOfMaximum")
WEIGHTED = ("WeightedAverage", "WeightedSum")


class EngineError(ValueError):
    """An engine description fuzzyrl cannot compute (the message names the feature)."""


# --------------------------------------------------------------------------------------------
# Construction-time description.
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TermSpec:
    """One set: fuzzylite kind name, its parameters (fuzzylite's order), height, formula."""

    name: str
    kind: str
    params: tuple[float, ...] = ()
    height: float = 1.0
    formula: str | None = None


@dataclass(frozen=True)
class InputSpec:
    name: str
    terms: tuple[TermSpec, ...] = ()
    range: tuple[float, float] = (-math.inf, math.inf)
    lock_range: bool = False


@dataclass(frozen=True)
class OutputSpec:
    name: str
    terms: tuple[TermSpec, ...] = ()
    range: tuple[float, float] = (-math.inf, math.inf)
    lock_range: bool = False
    aggregation: str | None = None
    defuzzifier: str = "Centroid"
    resolution: int = 1000
    """points of the midpoint rule (integral defuzzifiers)."""
    weighted_type: str = "Automatic"
    """TakagiSugeno, Tsukamoto or Automatic (weighted defuzzifiers)."""
    default: float = math.nan
    lock_previous: bool = False


@dataclass(frozen=True)
class Proposition:
    """``variable is [hedges] term``: variable index in inputs + outputs (outputs follow the
    inputs), term index (None for ``any``), hedges as written (applied right to left)."""

    variable: int
    term: int | None
    hedges: tuple[str, ...] = ()


@dataclass(frozen=True)
class RuleSpec:
    antecedent: object
    """a :class:`Proposition` or ``("and" | "or", left, right)``."""
    conclusions: tuple[tuple[int, int, tuple[str, ...]], ...]
    """(output index, term index, hedges) per conclusion."""
    weight: float = 1.0


@dataclass(frozen=True)
class BlockSpec:
    rules: tuple[RuleSpec, ...]
    conjunction: str | None = None
    disjunction: str | None = None
    implication: str | None = None
