"""Gaussian processes, many models at once: sparse online GP (P3's learner) and exact GP.

* :class:`SparseOnlineGP` -- Csato & Opper's sparse online GP with the partitioned-inverse
  update, capacity ``S`` and eq-11 removal; ``P`` models in ``[P, S, ...]`` buffers.
* :class:`ExactGP` -- exact GP regression (Cholesky), same kernel, for small data and parity.
* :mod:`fuzzyrl.gp.functional` -- the maths as pure batched functions.
* :func:`fit_hyperparameters` -- optional marginal-likelihood fitting of ``raw_lengthscale`` and
  ``raw_noise``.

Pure torch: no GPyTorch or scikit-learn at import (they are test and benchmark peers only).
"""

from .exact import ExactGP
from .fit import fit_hyperparameters
from .functional import (
    SOGPInsertInfo,
    SOGPState,
    exact_gp_predict,
    gp_log_marginal_likelihood,
    novelty_scores,
    rbf,
    sogp_health,
    sogp_init,
    sogp_insert,
    sogp_predict,
    sogp_refresh,
    sogp_remove,
)
from .hyperparameters import GPHyperparameters
from .sogp import SparseOnlineGP

__all__ = [
    "SparseOnlineGP",
    "ExactGP",
    "GPHyperparameters",
    "fit_hyperparameters",
    "SOGPState",
    "SOGPInsertInfo",
    "rbf",
    "exact_gp_predict",
    "gp_log_marginal_likelihood",
    "sogp_init",
    "sogp_insert",
    "sogp_remove",
    "sogp_predict",
    "sogp_refresh",
    "sogp_health",
    "novelty_scores",
]
