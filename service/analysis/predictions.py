"""Overload predictions: the Q = 0 fits predict M_e(M_t, Q), compared with measured overload data.

As in the paper's Fig. 2: the parameters fitted without overload predict every overload
curve with no further adjustment; the measured ensemble at Q is compared point by point,
and the linear collapse ``(M_e - M_inf f0(M_t/M_inf)) / Q`` (computed by ``models.collapse``)
should put every Q on one curve, f_Q.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Final

import numpy as np

import models

from ..schemas.results import (
    ComparisonRow,
    EnsemblePointRead,
    EnsembleRead,
    ErrorMethod,
    FitRead,
    FitsRead,
    ModelPrediction,
    OvershootRead,
    PredictionPoint,
    PredictionsRead,
)
from .clean import clean
from .fits import curve, fitted_params
from .selection import Column

GRID_POINTS = 121


def predictions(fits_q0: FitsRead, measured: EnsembleRead, mass_total_g: Sequence[float] | None,
                overload_g: float) -> PredictionsRead:
    """Return each model's prediction at ``overload_g`` and its comparison with ``measured``.

    ``fits_q0`` is ``analysis.fits`` at Q = 0 and ``measured`` is ``analysis.ensemble`` at Q;
    without ``mass_total_g`` the prediction is made at the measured M_t (or on a grid).
    """
    pts = measured.points
    m_meas = np.array([p.mass_total_g for p in pts], float)
    if mass_total_g:
        grid = np.asarray(mass_total_g, float)
    elif len(m_meas):
        grid = m_meas
    else:
        grid = default_grid(fits_q0)
    rig: Column = {"density_g_cm3": fits_q0.density_g_cm3, "diameter_cm": fits_q0.diameter_cm,
                   "phi_w_deg": fits_q0.phi_w_deg}
    out = [_one(fit, rig, grid, pts, overload_g) for fit in fits_q0.fits]
    return PredictionsRead(density_g_cm3=fits_q0.density_g_cm3, diameter_cm=fits_q0.diameter_cm,
                           phi_w_deg=fits_q0.phi_w_deg, overload_g=overload_g, warnings=fits_q0.warnings,
                           measured=measured, predictions=out)


def default_grid(fits_q0: FitsRead) -> np.ndarray:
    """Return an M_t grid covering the Q = 0 data (or 4 M_inf when there is none)."""
    masses = [p.mass_total_g for p in fits_q0.ensemble.points]
    top = max(masses) if masses else 200.0
    return np.linspace(0.0, 1.05 * top, GRID_POINTS)


def _one(fit: FitRead, rig: Column, grid: np.ndarray, pts: Sequence[EnsemblePointRead],
         overload_g: float) -> ModelPrediction:
    fitted = {k: p.value for k, p in (fit.params or {}).items()}
    if not fit.success:
        return ModelPrediction(model=fit.model, fitted_params=fitted, available=False,
                               message=f"no Q = 0 fit: {fit.message}")
    try:
        me, ok = curve(fit.model, fitted_params(fit), rig, grid, overload_g)
    except ValueError as exc:
        return ModelPrediction(model=fit.model, fitted_params=fitted, available=False, message=str(exc))
    stderr, methods, note = propagated_stderr(fit, rig, grid, overload_g, me, ok)
    points = [PredictionPoint(mass_total_g=m, overload_g=overload_g, mass_apparent_g=clean(v), converged=bool(c),
                              mass_apparent_stderr_g=e, error_method=how)
              for m, v, c, e, how in zip(grid, me, ok, stderr, methods)]
    return ModelPrediction(model=fit.model, fitted_params=fitted, available=True, m_inf_g=fit.m_inf_g, points=points,
                           all_converged=bool(np.all(ok)), stderr_note=note,
                           comparison=_compare(fit, rig, pts, overload_g), overshoot=_overshoot(fit, rig, grid,
                                                                                                  overload_g))


# How each prediction's standard error was obtained (``error_method`` of a point):
DELTA_METHOD: Final = "delta_method"  # J C J^T: J the model's derivatives in its free parameters, C their covariance
NO_FREE_PARAMETERS: Final = "no_free_parameters"  # nothing was fitted: no parameter uncertainty to propagate (0)
UNCONVERGED: Final = "unconverged"  # the model does not vouch for M_e here, so neither for its error: null
PARAMETER_AT_BOUND: Final = "parameter_at_bound"  # the linearisation does not hold at a one-sided optimum: null
NO_COVARIANCE: Final = "no_covariance"  # the fit has no covariance (singular Jacobian, too few points): null
DERIVATIVE_FAILED: Final = "derivative_failed"  # a step of a parameter left the model's domain: null
ERROR_METHODS = (DELTA_METHOD, NO_FREE_PARAMETERS, UNCONVERGED, PARAMETER_AT_BOUND, NO_COVARIANCE, DERIVATIVE_FAILED)

STEP = 1e-4  # relative step of the central differences (as the fits' covariance Jacobian, a little finer)
AT_BOUND_SHARE = 1e-6  # a parameter within this share of its bounds' span of a bound sits on it


def propagated_stderr(fit: FitRead, rig: Column, grid: np.ndarray, overload_g: float, me: np.ndarray,
                      ok: np.ndarray) -> tuple[list[float | None], list[ErrorMethod], str]:
    """Return per grid point the standard error (g) of the predicted M_e, how it was obtained, and a note.

    The delta method: var M_e(M_t) = J C J^T, with C the fit's covariance of its free parameters
    (as their ``stderr``: scaled by sqrt(chi2/dof) where the model misfits) and J the derivatives
    of the model's own evaluator in them, by central differences (one-sided at a bound).  It is a
    linearisation: it holds where the model is smooth in its parameters over their error, and is
    not given (null) where the model is not converged or a parameter sits on a bound.
    """
    n = len(grid)
    free = list(fit.free or [])
    if not free:
        return [0.0 if c else None for c in ok], [NO_FREE_PARAMETERS if c else UNCONVERGED for c in ok], \
            "no free parameters: nothing fitted, so no parameter uncertainty (stderr 0)"
    cov = fit.covariance
    if cov is None:
        return [None] * n, [NO_COVARIANCE] * n, "the fit has no parameter covariance: no standard error is given"
    specs = {p.name: p for p in models.MODELS[fit.model].params}
    params = fitted_params(fit)
    bounded = [name for name in free if _at_bound(params[name], specs[name].bounds)]
    if bounded:
        return [None] * n, [PARAMETER_AT_BOUND] * n, \
            (f"{', '.join(bounded)} at a bound of its range: the linearised error does not hold there; "
             "see the fit's profile intervals (/fits?intervals=profile)")
    try:
        jac = np.column_stack([_derivative(fit, rig, grid, overload_g, me, params, name, specs[name].bounds)
                               for name in free])
    except ValueError as exc:
        return [None] * n, [DERIVATIVE_FAILED] * n, f"a parameter step left the model's domain: {exc}"
    c = np.asarray(cov, float)
    var = np.einsum("ij,jk,ik->i", jac, c, jac)
    good = np.asarray(ok, bool) & np.isfinite(var)
    stderr = [float(np.sqrt(max(v, 0.0))) if g else None for v, g in zip(var, good)]
    methods: list[ErrorMethod] = [DELTA_METHOD if g else UNCONVERGED for g in good]
    return stderr, methods, ("delta method: sqrt(J C J^T), C the fit's covariance of "
                             f"({', '.join(free)}), J central differences of the model in them")


def _at_bound(value: float, bounds: tuple[float, float]) -> bool:
    lo, hi = bounds
    return min(value - lo, hi - value) <= AT_BOUND_SHARE * (hi - lo)


def _derivative(fit: FitRead, rig: Column, grid: np.ndarray, overload_g: float, me: np.ndarray,
                params: dict[str, float], name: str, bounds: tuple[float, float]) -> np.ndarray:
    """d M_e / d ``name`` along ``grid``; unconverged stepped values count as not known (NaN)."""
    lo, hi = bounds
    x = float(params[name])
    h = STEP * max(abs(x), min(0.01 * (hi - lo), 1.0))

    def at(v: float) -> np.ndarray:
        values, converged = curve(fit.model, {**params, name: v}, rig, grid, overload_g)
        return np.where(converged, values, np.nan)

    if x - h >= lo and x + h <= hi:
        return (at(x + h) - at(x - h)) / (2.0 * h)
    if x + 2.0 * h <= hi:  # near the lower bound: forward, second order
        return (-3.0 * me + 4.0 * at(x + h) - at(x + 2.0 * h)) / (2.0 * h)
    return (3.0 * me - 4.0 * at(x - h) + at(x - 2.0 * h)) / (2.0 * h)


def _compare(fit: FitRead, rig: Column, pts: Sequence[EnsemblePointRead], overload_g: float) -> list[ComparisonRow]:
    if not pts:
        return []
    m_t = np.array([p.mass_total_g for p in pts], float)
    me, ok = curve(fit.model, fitted_params(fit), rig, m_t, overload_g)
    coll = _collapse(fit, rig, pts, overload_g)
    rows = []
    for i, p in enumerate(pts):
        dev = p.mass_apparent_g - me[i]
        rows.append(ComparisonRow(mass_total_g=p.mass_total_g, measured_mass_apparent_g=p.mass_apparent_g,
                                  delta_g=p.delta_g, n=p.n, predicted_mass_apparent_g=clean(me[i]),
                                  deviation_g=clean(dev), deviation_over_delta=clean(dev / p.delta_g)
                                  if p.delta_g > 0 else None,
                                  converged=bool(ok[i]), collapse=None if coll is None else clean(coll[i])))
    return rows


def _collapse(fit: FitRead, rig: Column, pts: Sequence[EnsemblePointRead], overload_g: float) -> np.ndarray | None:
    if overload_g <= 0:
        return None
    return np.asarray(models.collapse(
        fit.model, fitted_params(fit), mass_total_g=[p.mass_total_g for p in pts],
        mass_apparent_g=[p.mass_apparent_g for p in pts], overload_g=overload_g, **rig), float)


def _overshoot(fit: FitRead, rig: Column, grid: np.ndarray, overload_g: float) -> OvershootRead | None:
    if overload_g <= 0 or not len(grid):
        return None
    try:
        o = models.overshoot(fit.model, fitted_params(fit), overload_g=overload_g,
                             mass_total_max_g=float(np.max(grid)), **rig)
    except ValueError as exc:
        return OvershootRead(message=str(exc))
    return OvershootRead(max_mass_apparent_g=clean(o.max_mass_apparent_g), at_mass_total_g=clean(o.at_mass_total_g),
                         converged=bool(np.all(o.converged)))
