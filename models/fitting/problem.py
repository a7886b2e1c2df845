"""The fitting problem: the points, their errors, the parameters free and held, and the weighted residuals.

A ``Problem`` is what every part of the package works on: the optimiser (solve), the intervals, the
bootstrap.  Its residuals are (M_e_i - model_i) / sigma_i / sqrt(N) (sigma_i, the points' standard
errors when known, else the Delta_i), so that the optimiser's cost is chi^2 / (2 N).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..registry import Column, ModelSpec, Options
from .options import MISFIT_P


@dataclass(frozen=True)
class Problem:
    """The points (floored Delta_i, optional sigma_i), the model, its free and held parameters and options."""

    spec: ModelSpec
    column: Column
    m_t: NDArray[np.float64]
    m_e: NDArray[np.float64]
    delta: NDArray[np.float64]  # floored
    q: NDArray[np.float64]
    free: tuple[str, ...]
    fixed: dict[str, float]
    options: Options
    sigma: NDArray[np.float64] | None = None  # standard error of each point (floored), for the errors

    def params(self, theta: NDArray[np.float64]) -> dict[str, float]:
        """Every parameter by name: the held ones and ``theta`` for the free ones."""
        return {**self.fixed, **dict(zip(self.free, (float(v) for v in theta)))}

    def model(self, theta: NDArray[np.float64], idx: NDArray[np.int64] | None = None):
        """The model at ``theta`` at every point (or the points ``idx``)."""
        sel = slice(None) if idx is None else idx
        canonical = self.spec.normalise(self.params(theta), self.column)
        return self.spec.evaluate(canonical, self.column, self.m_t[sel], self.q[sel], self.options)

    def residuals(self, theta: NDArray[np.float64], idx: NDArray[np.int64] | None = None) -> NDArray[np.float64]:
        """(M_e_i - model_i) / sigma_i / sqrt(N); 1e6 everywhere where the model cannot be evaluated."""
        sel = slice(None) if idx is None else idx
        try:
            values = self.model(theta, idx).mass_apparent_g
        except ValueError:  # outside the admissible domain (the bounds keep the optimiser out)
            return np.full(self.m_t[sel].size, 1e6)
        return (self.m_e[sel] - values) / self.weight_error[sel] / math.sqrt(self.m_t[sel].size)

    @property
    def weight_error(self) -> NDArray[np.float64]:
        """The error each residual is divided by in the objective: sigma_i when known, else Delta_i."""
        return self.delta if self.sigma is None else self.sigma
    def chi2(self, theta: NDArray[np.float64]) -> float:
        """sum_i ((M_e_i - model_i) / sigma_i)^2 at ``theta`` (the residuals carry 1/sqrt(N))."""
        return float(self.m_t.size * np.sum(self.residuals(theta) ** 2))


def with_values(theta: NDArray[np.float64], idx: list[int], values: NDArray[np.float64]) -> NDArray[np.float64]:
    """``theta`` with the entries ``idx`` replaced by ``values``."""
    out = theta.copy()
    out[idx] = values
    return out


def misfit_scale(problem: Problem, values: NDArray[np.float64]) -> tuple[float, str]:
    """With known sigma_i, a chi-square far above its degrees of freedom (p < MISFIT_P) means the model
    does not follow the points within their errors; its parameters are then less certain than the
    noise alone says, and the errors are scaled by sqrt(chi^2 / dof) (the Birge ratio).  For a model
    that fits, this happens in 1 % of campaigns and leaves the coverage of the intervals intact."""
    from scipy.stats import chi2 as chi2_dist  # here, not at import: scipy.stats is slow to load

    dof = problem.m_t.size - len(problem.free)
    if problem.sigma is None or dof < 1:
        return 1.0, ""
    r = (problem.m_e - values) / problem.sigma
    chi2 = float(np.sum(r * r))
    p = float(chi2_dist.sf(chi2, dof))
    if p >= MISFIT_P:
        return 1.0, ""
    ratio = math.sqrt(chi2 / dof)
    return ratio, (f"the model does not follow the points within their errors (chi2 {chi2:.1f} for {dof} dof, "
                   f"p = {p:.2g}): parameter errors scaled by sqrt(chi2/dof) = {ratio:.2f}")
