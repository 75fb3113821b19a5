"""P4: an ensemble of Fuzzy ART learners voting by time-before-failure utility.

* :mod:`.tbf` -- the time-before-failure Q table: conversions, one-step and episode updates;
* :mod:`.voting` -- partitions of the action range, eq 15 with the U gate, the voting subset;
* :mod:`.ensemble` -- input scalings (eq 18, 19) and :class:`TbfEnsemble`.
"""

from .ensemble import SCALINGS, TbfEnsemble, TbfEnsembleParams, scale_inputs

__all__ = ["SCALINGS", "TbfEnsemble", "TbfEnsembleParams", "scale_inputs"]
