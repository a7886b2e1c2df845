"""``fit_model``: one fit, start to finish (the optimiser, the errors, the intervals, a restart where needed).

The steps live in their own modules: the problem and the optimiser in solve.py, the bootstrap in
bootstrap.py, the linearisation check and the profiles in intervals.py, the options in options.py.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..registry import Column, get_model
from .bootstrap import bootstrap_stderr
from .intervals import LowerMinimum, choose_intervals
from .options import MAX_RESTARTS, FitOptions
from .result import FitResult
from .solve import at_optimum, bounds_of, failed, optimise, prepare, result_at, starts_of


def fit_model(
    model: str,
    mass_total_g: ArrayLike,
    mass_apparent_g: ArrayLike,
    delta_g: ArrayLike,
    *,
    density_g_cm3: float,
    diameter_cm: float,
    phi_w_deg: float,
    overload_g: ArrayLike = 0.0,
    dimension: int = 3,
    sigma_g: ArrayLike | None = None,
    options: FitOptions | None = None,
    **settings: Any,
) -> FitResult:
    """Fit ``model`` to the curve (M_t_i, M_e_i, Delta_i) by minimising the paper's E.

    ``sigma_g`` (optional) is each point's standard error, e.g. the ensemble's sem = Delta/sqrt(n):
    the standard errors of the parameters are then computed from it rather than from the scatter of
    the residuals (see models.fitting.solve).  How to fit is ``options`` (a ``FitOptions``: free and fixed
    parameters, starts, bounds, the error floor, the solver's options, the intervals); ``settings`` are
    the same options by name (``fixed=``, ``profile_levels=``, ...), overriding ``options``.  Raises
    ValueError only for invalid input (bad arrays, unknown parameter or option names, bounds that exclude
    the start); a fit that does not converge returns ``success=False`` with a message.
    ``profile_levels``: profile-likelihood intervals at these levels, always.  ``auto_profile_levels``: at
    these levels only where the linearisation check fails (``linearised_trusted`` False: chi^2 off the
    quadratic at +-1 and +-1.96 stderr, or a bound within reach); ``interval_kind`` then says "profile".
    Where the check or a profile finds a chi^2 below the optimum's, the fit restarts from there.
    """
    opts = (options or FitOptions()).with_settings(settings)
    column = Column(density_g_cm3, diameter_cm, phi_w_deg, dimension)
    problem, floor, warnings = prepare(get_model(model), column, mass_total_g, mass_apparent_g, delta_g,
                                       overload_g, sigma_g, opts)
    lo, hi = bounds_of(problem.spec, column, problem.free, opts.bounds or {})
    if not problem.free:
        return result_at(problem, np.zeros(0), None, True, "no free parameters: model evaluated", 1, floor,
                         warnings, None)
    starts = starts_of(problem, opts.start or {}, lo, hi)
    refusal = problem.spec.fit_refusal(column) if problem.spec.fit_refusal else None
    if refusal:
        return failed(problem, np.array(starts[0]), refusal, len(starts), floor, warnings, None)
    n_starts = 0
    for attempt in range(MAX_RESTARTS + 1):
        best, n_run = optimise(problem, starts, lo, hi, opts.tolerance, warnings, two_phase=attempt == 0)
        n_starts += n_run
        if best is None:
            return result_at(problem, np.array(starts[0]), None, False, "every start failed", n_starts, floor,
                             warnings, None)
        boot = (bootstrap_stderr(problem, best.x, lo, hi, opts.bootstrap, opts.seed, opts.tolerance)
                if opts.bootstrap else None)
        result = at_optimum(problem, best, lo, hi, opts, n_starts, floor, warnings, boot)
        try:
            return choose_intervals(problem, best.x, lo, hi, result, opts.profile_levels, opts.auto_profile_levels,
                                    restart=attempt < MAX_RESTARTS, calibration=opts.calibration, seed=opts.seed,
                                    tolerance=opts.tolerance, lr_test_replicates=opts.lr_test_replicates)
        except LowerMinimum as lower:  # the optimiser stopped short of the minimum: go on from the lower point
            starts = [lower.theta]
    raise AssertionError("unreachable: the last attempt does not restart")  # pragma: no cover
