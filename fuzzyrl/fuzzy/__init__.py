"""Fuzzy logic as batched, differentiable torch modules.

* :mod:`.membership` -- membership functions ``[..., I, M, 4]`` with kind codes, constrained;
* :mod:`.rules` -- rule bases as tensors, full grids, the rule text syntax;
* :mod:`.inference` -- firing strengths, defuzzifiers (height, singleton COA, exact centroid);
* :mod:`.controller` -- :class:`FuzzyController`, one controller or a population;
* :mod:`.hierarchy` -- :class:`HierarchicalController`, behaviours fused by context rules;
* :mod:`.engine` -- :class:`FuzzyEngine`, the general case: every fuzzylite term type
  (:mod:`.terms`), norm and hedge (:mod:`.norms`), Function formulas (:mod:`.function`),
  OR / NOT / parentheses, TSK-1, Tsukamoto, chained outputs, lock-range / lock-previous;
* :mod:`.fll` -- the fuzzylite language (FLL), load and dump (controller or engine);
* :mod:`.fis` -- MATLAB Fuzzy Logic Toolbox ``.fis`` files, load and dump (through FLL);
* :mod:`.kernel` -- a controller compiled into one Warp kernel (imports Warp; not loaded here).
"""

from .controller import FuzzyController, FuzzyOutput
from .engine import FuzzyEngine
from .hierarchy import HierarchicalController, HierarchicalOutput
from .membership import (
    MembershipFunctions,
    Term,
    Variable,
    gaussian,
    left_shoulder,
    right_shoulder,
    singleton,
    trapezoid,
    triangle,
)
from .rules import ANY, RuleBase, format_rules, full_grid, parse_rules

__all__ = [
    "FuzzyController",
    "FuzzyOutput",
    "FuzzyEngine",
    "HierarchicalController",
    "HierarchicalOutput",
    "MembershipFunctions",
    "Term",
    "Variable",
    "gaussian",
    "left_shoulder",
    "right_shoulder",
    "singleton",
    "trapezoid",
    "triangle",
    "ANY",
    "RuleBase",
    "format_rules",
    "full_grid",
    "parse_rules",
]
