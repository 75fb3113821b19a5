"""fuzzyrl: behaviour-based robot learning in PyTorch.

The core (this package) is pure torch: membership functions, rule bases, inference,
controllers, hierarchies, Fuzzy ART, GA operators and tables (the names below are imported on
first access). Simulators live in
:mod:`fuzzyrl.envs` (Warp, TorchRL, Gymnasium; imported lazily) and trainers in
:mod:`fuzzyrl.trainers`.
"""

import importlib

_LAZY = {
    "p1_hflc": "fuzzyrl.algorithms.online_fcs.hflc",
    "FuzzyController": "fuzzyrl.fuzzy.controller",
    "FuzzyOutput": "fuzzyrl.fuzzy.controller",
    "HierarchicalController": "fuzzyrl.fuzzy.hierarchy",
    **dict.fromkeys(["MembershipFunctions", "Term", "Variable", "gaussian", "left_shoulder", "right_shoulder",
                     "singleton", "trapezoid", "triangle"], "fuzzyrl.fuzzy.membership"),
    **dict.fromkeys(["ANY", "RuleBase", "format_rules", "full_grid", "parse_rules"], "fuzzyrl.fuzzy.rules"),
}
"""public name -> module: imported on first access, so ``import fuzzyrl`` (and ``fuzzyrl --help``)
does not load torch until something needs it"""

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


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value  # later lookups skip this function
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
