"""fuzzyrl: behaviour-based robot learning in PyTorch.

The core (this package) is pure torch: membership functions, rule bases, inference,
controllers, hierarchies, Fuzzy ART, GA operators and tables. Simulators live in
:mod:`fuzzyrl.envs` (Warp, TorchRL, Gymnasium; imported lazily) and trainers in
:mod:`fuzzyrl.trainers`.
"""

from .algorithms.online_fcs.hflc import p1_hflc
from .fuzzy.controller import FuzzyController, FuzzyOutput
from .fuzzy.hierarchy import HierarchicalController
from .fuzzy.membership import (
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
from .fuzzy.rules import ANY, RuleBase, format_rules, full_grid, parse_rules

__version__ = "0.1.0"

__all__ = [
    "FuzzyController",
    "FuzzyOutput",
    "HierarchicalController",
    "p1_hflc",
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
