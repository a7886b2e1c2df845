"""Dispersion model: the fill-to-fill spread Delta of M_e as a function of M_e and density.

The paper's error bar Delta (Fig. 1 inset (a)) is the spread of M_e over repeated fills, from the
random packing; it is small at small M_e and grows quickly.  A point with few fills cannot measure
its own spread (one fill: none at all), so its error comes from this model, fitted across the
campaign:

    Delta(M_e, rho) = sqrt(floor^2 + (A (M_e / M_ref)^p exp(c (rho - rho_ref)))^2)      [g]

A > 0 (g) the spread at M_e = M_ref, p >= 0 its growth, c (cm3/g) its change with density at fixed
M_e, floor = 1 mg (the balance's readability; keeps Delta > 0 at M_e -> 0).  M_ref is the geometric
mean M_e of the groups (so A and p are nearly uncorrelated), rho_ref the target density.

Fit: maximum likelihood on the groups with n >= 2.  For normal fills the sample variance s^2 of a
group obeys (n - 1) s^2 / Delta^2 ~ chi^2(n - 1), so

    -log L = sum_i w_i (n_i - 1) / 2 [log Delta_i^2 + s_i^2 / Delta_i^2] + const.

Groups of the same fills seen at K densities are not independent; each carries w_i = 1/K so the
fills count once.  The parameter covariance is the inverse Hessian of -log L (numerical).

Which points use the model: whichever estimate of a point's Delta is the more precise.  A sample
standard deviation from n fills has a relative standard error of about 1/sqrt(2 (n - 1)): 71 % at
n = 2, 35 % at n = 5, 24 % at n = 10, 13 % at n = 30.  A weight 1/Delta^2 doubles that, and a mean
divided by its own noisy sem follows Student's t(n - 1), whose 95 % point is 2.26 at n = 10 rather
than 1.96; weights that are too large exactly where the sample spread came out small make the
intervals undercover.  The model's relative error at a point, sqrt(g^T C g) with g the gradient of
log Delta in (log A, p, c), is usually a few per cent, as it pools every group.  So a point uses the
model when its n is below ``SPARSE_N`` = 10 (always: its own spread is too poor to weigh with) or
when the model's relative error there is smaller than 1/sqrt(2 (n - 1)); otherwise its own spread
(the paper's Delta).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize

from ._checks import as_finite_array

SPARSE_N = 10
"""A point with fewer fills than this always takes its Delta from the model (see the module docstring)."""
FLOOR_G = 1e-3  # the balance's readability
MIN_GROUPS = 3  # groups with n >= 2 needed to fit the model
_BOUNDS = ((-20.0, 10.0), (0.0, 6.0), (-300.0, 300.0))  # log A (A in g), p, c (cm3/g)


@dataclass(frozen=True)
class DispersionModel:
    """A fitted Delta(M_e, rho), or why there is none (``available`` False)."""

    available: bool
    message: str
    amplitude_g: float = math.nan
    exponent: float = math.nan
    density_slope_cm3_g: float = 0.0
    reference_mass_g: float = 1.0
    reference_density_g_cm3: float = math.nan
    floor_g: float = FLOOR_G
    n_groups: int = 0
    n_densities: int = 0
    dof: float = 0.0  # sum of w_i (n_i - 1): fills beyond the first, each counted once
    covariance: tuple[tuple[float, ...], ...] | None = None  # of (log A, p, c)
    deviance_per_dof: float | None = None  # deviance / (groups - parameters), groups counted once: ~1 if the form fits
    # (lowest, highest) mean M_e of the groups it was fitted to: outside it the model extrapolates
    calibrated_mass_g: tuple[float, float] | None = None

    def extrapolated(self, mass_apparent_g: ArrayLike) -> NDArray[np.bool_]:
        """Per M_e (g): True where it lies outside the range of the groups the model was fitted to.

        There the power law is extrapolated (a single fill at 3 g below groups of 10-180 g got 0.60-0.66 of
        the true Delta in a review), so the point's flags and the fits' warnings say so."""
        m_e = np.asarray(mass_apparent_g, float)
        if not self.available or self.calibrated_mass_g is None:
            return np.zeros(m_e.shape, bool)
        low, high = self.calibrated_mass_g
        return (m_e < low) | (m_e > high)

    def delta_g(self, mass_apparent_g: ArrayLike, density_g_cm3: float | None = None) -> NDArray[np.float64]:
        """Return Delta (g) at M_e (g), at the reference density unless another is given."""
        if not self.available:
            raise ValueError(f"no dispersion model: {self.message}")
        m_e = np.maximum(np.asarray(mass_apparent_g, float), 0.0)
        rho = self.reference_density_g_cm3 if density_g_cm3 is None else float(density_g_cm3)
        core = self.amplitude_g * np.power(m_e / self.reference_mass_g, self.exponent) * math.exp(
            self.density_slope_cm3_g * (rho - self.reference_density_g_cm3))
        return np.sqrt(core * core + self.floor_g**2)

    def relative_error(self, mass_apparent_g: ArrayLike) -> NDArray[np.float64]:
        """Relative standard error of Delta(M_e) at the reference density (inf without a covariance)."""
        m_e = np.asarray(mass_apparent_g, float)
        if self.covariance is None:
            return np.full(m_e.shape, np.inf)
        core = self.delta_g(m_e)
        share = 1.0 - (self.floor_g / core) ** 2  # d log Delta / d log core
        u = np.log(np.maximum(m_e, 1e-12) / self.reference_mass_g)
        g = np.stack([share, share * u, np.zeros_like(u)])  # (d/d log A, d/d p, d/d c at rho_ref)
        cov = np.array(self.covariance)
        return np.sqrt(np.maximum(np.einsum("ik,ij,jk->k", g, cov, g), 0.0))

    def to_dict(self) -> dict:
        """Return a JSON-able dict: availability, the formula, the parameters (None where not finite),
        the reference values and the group counts."""
        return {"available": self.available, "message": self.message, "form":
                "Delta = sqrt(floor_g^2 + (amplitude_g (M_e / reference_mass_g)^exponent "
                "exp(density_slope_cm3_g (rho - reference_density_g_cm3)))^2)",
                "params": {"amplitude_g": _finite(self.amplitude_g), "exponent": _finite(self.exponent),
                           "density_slope_cm3_g": _finite(self.density_slope_cm3_g)},
                "reference_mass_g": self.reference_mass_g,
                "reference_density_g_cm3": _finite(self.reference_density_g_cm3), "floor_g": self.floor_g,
                "n_groups": self.n_groups, "n_densities": self.n_densities, "dof": self.dof,
                "deviance_per_dof": self.deviance_per_dof, "sparse_n": SPARSE_N,
                "calibrated_mass_range_g": None if self.calibrated_mass_g is None else list(self.calibrated_mass_g)}


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def fit_dispersion(
    mass_apparent_g: ArrayLike, delta_g: ArrayLike, n: ArrayLike, density_g_cm3: ArrayLike, *,
    reference_density_g_cm3: float,
) -> DispersionModel:
    """Fit Delta(M_e, rho) to groups (mean M_e, sample std Delta, n fills, density); see module docstring.

    Groups with n < 2 carry no spread and are ignored.  With one density only, c is held at 0.
    """
    m_e = as_finite_array("mass_apparent_g", mass_apparent_g, "g")
    s = as_finite_array("delta_g", delta_g, "g", non_negative=True)
    nn = as_finite_array("n", n, non_negative=True)
    rho = as_finite_array("density_g_cm3", density_g_cm3, "g/cm3")
    if not (m_e.size == s.size == nn.size == rho.size):
        raise ValueError("mass_apparent_g, delta_g, n and density_g_cm3 need equal lengths")
    keep = (nn >= 2) & (m_e > 0)
    m_e, s, nn, rho = m_e[keep], s[keep], nn[keep], rho[keep]
    densities = np.unique(np.round(rho, 9))
    per_density = len(densities)
    groups_at_ref = int(np.sum(np.isclose(rho, reference_density_g_cm3)))
    if m_e.size < MIN_GROUPS * max(per_density, 1) or groups_at_ref < MIN_GROUPS:
        return DispersionModel(False, f"{groups_at_ref} group(s) with two or more fills at the target density; "
                                      f"the dispersion model needs {MIN_GROUPS}",
                               reference_density_g_cm3=reference_density_g_cm3, n_groups=int(m_e.size))
    w = (nn - 1.0) / per_density  # fills beyond the first, the same fills counted once over densities
    m_ref = float(np.exp(np.mean(np.log(m_e))))
    u, v = np.log(m_e / m_ref), rho - reference_density_g_cm3
    free_c = per_density > 1

    def nll(theta: NDArray[np.float64]) -> float:
        log_a, p, c = theta[0], theta[1], theta[2] if free_c else 0.0
        var = np.exp(2.0 * (log_a + p * u + c * v)) + FLOOR_G**2
        return float(0.5 * np.sum(w * (np.log(var) + s * s / var)))

    x0 = _start(u, v, s, free_c)
    bounds = _BOUNDS if free_c else _BOUNDS[:2]
    sol = minimize(nll, x0[: len(bounds)], method="L-BFGS-B", bounds=bounds)
    theta = np.append(sol.x, 0.0) if not free_c else sol.x
    cov = _inverse_hessian(nll, sol.x)
    if cov is not None and not free_c:
        cov = np.pad(cov, ((0, 1), (0, 1)))
    var_sat = np.maximum(s * s, FLOOR_G**2)
    saturated = 0.5 * np.sum(w * (np.log(var_sat) + s * s / var_sat))
    dof = float(np.sum(w))
    return DispersionModel(
        True, f"fitted to {m_e.size} groups at {per_density} density(ies)" + ("" if sol.success else
                                                                            f"; optimiser: {sol.message}"),
        amplitude_g=float(math.exp(theta[0])), exponent=float(theta[1]), density_slope_cm3_g=float(theta[2]),
        reference_mass_g=m_ref, reference_density_g_cm3=float(reference_density_g_cm3), n_groups=int(m_e.size),
        n_densities=per_density, dof=dof,
        covariance=None if cov is None else tuple(tuple(float(x) for x in row) for row in cov),
        deviance_per_dof=float(2.0 * (sol.fun - saturated) / max(m_e.size / per_density - len(bounds), 1.0)),
        calibrated_mass_g=(float(m_e.min()), float(m_e.max())),
    )


def _start(u: NDArray[np.float64], v: NDArray[np.float64], s: NDArray[np.float64], free_c: bool) -> NDArray[np.float64]:
    """Least squares of log s on (1, log M_e/M_ref, rho - rho_ref) over the groups with s > 0."""
    ok = s > FLOOR_G
    if ok.sum() < 3:
        return np.array([math.log(max(float(s.mean()), FLOOR_G)), 1.0, 0.0])
    cols = [np.ones(ok.sum()), u[ok]] + ([v[ok]] if free_c and np.ptp(v[ok]) > 0 else [])
    coef, *_ = np.linalg.lstsq(np.column_stack(cols), np.log(s[ok]), rcond=None)
    start = np.array([coef[0], coef[1], coef[2] if len(coef) > 2 else 0.0])
    return np.clip(start, [b[0] + 1e-6 for b in _BOUNDS], [b[1] - 1e-6 for b in _BOUNDS])


def _inverse_hessian(f, x: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Inverse of the central-difference Hessian of f at x, or None if not positive definite."""
    k = x.size
    h = 1e-4 * np.maximum(1.0, np.abs(x))
    hess = np.empty((k, k))
    for i in range(k):
        for j in range(i, k):
            def at(di: float, dj: float, i: int = i, j: int = j) -> float:
                y = x.copy()
                y[i] += di * h[i]
                y[j] += dj * h[j]
                return f(y)
            hess[i, j] = hess[j, i] = (at(1, 1) - at(1, -1) - at(-1, 1) + at(-1, -1)) / (4 * h[i] * h[j])
    try:
        np.linalg.cholesky(hess)
        return np.linalg.inv(hess).astype(np.float64, copy=False)
    except np.linalg.LinAlgError:
        return None


def point_errors(
    mass_apparent_g: Sequence[float], delta_g: Sequence[float], n: Sequence[int], model: DispersionModel,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Return (Delta used per point, taken from the model?) at the model's reference density.

    Points with n < SPARSE_N, or whose own spread is less precise than the model there, take the
    model's Delta at their mean M_e; the others keep their own.
    Without a model every point keeps its own Delta (single fills then have none: the fit floors it
    and says so).
    """
    d = np.asarray(delta_g, float)
    nn = np.asarray(n, int)
    if not model.available or d.size == 0:
        return d.copy(), np.zeros(d.size, bool)
    own_rel = 1.0 / np.sqrt(2.0 * np.maximum(nn - 1, 1))
    use = (nn < SPARSE_N) | (model.relative_error(mass_apparent_g) < own_rel)
    return np.where(use, model.delta_g(mass_apparent_g), d), use
