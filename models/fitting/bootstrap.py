"""Case-resampling bootstrap of a fit's parameter errors (a check on the Jacobian's, on request)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .solve import Problem


def bootstrap_stderr(problem: Problem, best: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
                     n_boot: int, seed: int | None, tolerance: float) -> dict[str, float]:
    """The standard deviation of each free parameter over ``n_boot`` refits to points drawn with
    replacement (each refit starts from ``best``); 0 with fewer than two replicates."""
    rng = np.random.default_rng(seed)
    n = problem.m_t.size
    samples = []
    for _ in range(int(n_boot)):
        idx = rng.integers(0, n, n)
        from scipy.optimize import least_squares  # here: a fit on the table never needs it
        sol = least_squares(problem.residuals, best, args=(idx,), bounds=(lo, hi), x_scale="jac",
                            method="trf", xtol=tolerance, ftol=tolerance, gtol=tolerance)
        samples.append(sol.x)
    arr = np.array(samples)
    return {name: float(np.std(arr[:, i], ddof=1)) if len(samples) > 1 else 0.0 for i, name in enumerate(problem.free)}
