"""Weighted fits of the registered models, their intervals, and the comparison of fits to the same points.

* ``options``: ``FitOptions``, how to fit (free/fixed parameters, starts, bounds, floors, intervals);
* ``solve``: ``fit_model``, the optimiser and the errors at its optimum, and ``model_jacobian_g``;
* ``intervals``: the linearisation check, profile-likelihood intervals and the choice between them;
* ``bootstrap``: case-resampling errors, on request;
* ``result``: ``FitResult``, with ``to_dict()`` and ``report()``;
* ``compare``: ``compare_fits``, AIC/BIC and likelihood ratios between fits to the same points.
"""

from .compare import Comparison, compare_fits
from .fit import fit_model
from .options import CALIBRATION_REPLICATES, DEFAULT_FIT_TOLERANCE, LINEARITY_TOLERANCE, TEST_REPLICATES, FitOptions
from .result import FitResult
from .solve import FIT_ERROR_FRACTION, JACOBIAN_ERROR_SHARE, MISFIT_P, model_jacobian_g

__all__ = [
    "CALIBRATION_REPLICATES",
    "DEFAULT_FIT_TOLERANCE",
    "FIT_ERROR_FRACTION",
    "JACOBIAN_ERROR_SHARE",
    "LINEARITY_TOLERANCE",
    "MISFIT_P",
    "TEST_REPLICATES",
    "Comparison",
    "FitOptions",
    "FitResult",
    "compare_fits",
    "fit_model",
    "model_jacobian_g",
]
