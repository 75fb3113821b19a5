r"""Fuzzy ART: many independent networks learning at once, in preallocated capacity.

Fuzzy ART (Carpenter, Grossberg & Rosen, 1991) quantises inputs in :math:`[0, 1]^M` online into
hyperbox categories: an input, complement coded to :math:`I = (a, 1 - a)`, either resonates with
a category that passes the vigilance test :math:`|I \wedge w_j| / |I| \ge \rho` (and trains it)
or creates a new one. Here ``P`` networks (``batch_shape``, e.g. P4's runs x learners) learn side
by side, each in a fixed capacity of ``K`` categories with a count, never reallocating.

Two variants: ``"p4"`` (Quintia et al., P4) looks at the winner :math:`\arg\max_j T_j` only --
it resonates or a new category is created, with no search through the rest; ``"textbook"``
searches the categories in order of decreasing choice with reset, as artlib's ``FuzzyART`` does.

* :mod:`~fuzzyrl.art.functional` -- the pure batched maths (choice, match, predict, learn) and
  the torch backend; the module docstring there has the equations and the ``on_full`` policy;
* :mod:`~fuzzyrl.art.native` -- the native CPU backend: compiles, caches and calls
  ``fuzzy_art_kernel.c``;
* :mod:`~fuzzyrl.art.module` -- :class:`FuzzyART`, the ``nn.Module`` that owns the state
  (examples there).
"""

from .functional import (
    BACKENDS,
    ON_FULL,
    VARIANTS,
    ARTCapacityError,
    ARTResult,
    category_choice,
    complement_code,
    fuzzy_art_learn_,
    fuzzy_art_predict,
    match_ratio,
)
from .module import FuzzyART
from .native import native_available

__all__ = [
    "VARIANTS",
    "ON_FULL",
    "BACKENDS",
    "ARTCapacityError",
    "ARTResult",
    "complement_code",
    "category_choice",
    "match_ratio",
    "fuzzy_art_predict",
    "fuzzy_art_learn_",
    "native_available",
    "FuzzyART",
]
