"""The fit itself: weighted least squares of a registered model, and the numbers at its optimum.

Criterion (seed paper, eq. 4):  E^2 = N^-1 sum_i ((M_e_i - model_i) / Delta_i)^2, minimised over the
free parameters (scipy ``least_squares``, trust-region reflective, bounded).  Given each point's
standard error sigma_i (for a mean of n_i fills, Delta_i / sqrt(n_i)) the fit instead minimises
chi^2 = sum_i ((M_e_i - model_i) / sigma_i)^2, the maximum-likelihood criterion for Gaussian means:
a point of one fill then weighs 1/n of a point of n fills, where E would weigh them alike.  With
equal n_i the two criteria have the same minimum.  E is always reported by the paper's definition.
Delta_i is the ensemble
dispersion of point i; tiny Delta_i at small M_t would let the first points dominate, so they are
floored (default: 2% of the largest Delta, and never below 1 mg, the balance's readability).  If every
Delta_i is zero the fit is unweighted (Delta := 1 g) and says so.

Standard errors come from the Jacobian at the optimum: the optimiser's own for closed forms; for a
model solved numerically (OSL, the elastic table, IFE's characteristics) central differences at a
resolution where the model values are accurate (``_solver_jacobian``: the derivatives of a discrete
solution converge more slowly than its values).  Given each point's standard error sigma_i
(for an ensemble mean, sem = Delta/sqrt(n)), cov = (J^T diag(1/sigma^2) J)^-1: the errors then do
not depend on how well the model happens to fit.  Without it, cov = (J^T W J)^-1 with W = 1/Delta^2,
scaled by the reduced chi-square N E^2 / (N - p) (lmfit's default), which is right when the Delta_i
are right up to a common factor but noisy when N - p is small.  On request they are also estimated
by a case-resampling bootstrap.  Where the minimum is shallow (OSL's eta2) the fit
starts from several points and keeps the best.  A fit that fails returns a result that says so; only
invalid input raises.

This module is the problem (the points, their floored errors, the weighted residuals), the optimiser
over several starts, and the numbers at its optimum: the covariance, the Birge scaling, -2 ln L, AIC and
BIC.  ``fit_model`` (fit.py) runs it with one ``FitOptions`` (options.py), then chooses the intervals
(intervals.py); the bootstrap is bootstrap.py, the result type result.py.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # scipy.optimize is imported where least_squares runs: a fit on the table never needs it
    from scipy.optimize import OptimizeResult

from .._checks import as_finite_array, require_non_negative
from ..prediction import broadcast_overload
from ..registry import Column, Evaluation, ModelSpec, Options, get_model
from . import fast
from .options import FitOptions
from .result import FitResult

DELTA_FLOOR_FRACTION = 0.02
DELTA_FLOOR_MIN_G = 1e-3
MISFIT_P = 0.01  # chi-square p-value below which the parameter errors are scaled by the Birge ratio
FIT_ERROR_FRACTION = 0.1  # a model value is good enough for a fit if its error is below 10% of Delta_i
# The covariance Jacobian of a numerically solved model (see _solver_jacobian): central differences
# with this relative step (the planner's; the OSL lattice solution is smooth in its parameters: steps
# 1e-8..1e-3 agree to 4 digits), at a solver resolution raised until each model value's estimated error
# is below JACOBIAN_ERROR_SHARE of its point's error.  Measured (benchmarks/bench_jacobian.py): at 0.02 the
# errors agree within 3 % with derivatives at resolution 1024, from every fit resolution 32-256.
JACOBIAN_STEP = 1e-3
JACOBIAN_ERROR_SHARE = 0.02
JACOBIAN_MAX_RESOLUTION = 512
# A fit of a model solved at a resolution starts at this one (see ``optimise``); OSL at 16 is 6-10 times
# cheaper than at the default 64 and lands within about 1e-3 of the minimum there.
COARSE_MODELS = frozenset({"osl"})
COARSE_RESOLUTION = 16
COARSE_TOLERANCE = 1e-5  # the coarse phase only chooses the polish's start
# The first start's minimum is sharp (the other starts are skipped) if every other start is farther than
# this many linearised standard errors: measured on 12-point ensembles of the Table 1 sets, 30-fill means
# put the nearest other start 13-23 standard errors away, single fills 0.7-6.4 (where the first start ended
# above another start's valley in 3 of 9 campaigns).
SHARP_DISTANCE = 10.0
# After the best coarse minimum is polished, another is polished too where the fit resolution's chi^2 at it
# is within this (or ten times what the polish gained on the best) of the polished best: from 16 to 64, the
# chi^2 of a minimum moved by 0.025 at most over 12 minima of 12-point single-fill campaigns.
POLISH_CHI2_MARGIN = 0.25
# The OSL table's chi^2 map (``_map_starts``): a node within this many linearised standard errors of a minimum
# lies in its valley.
GRID_SAME_VALLEY = 2.0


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

    @functools.cached_property
    def values_options(self) -> Options:
        """The options with estimates=False (made once: an optimiser asks some hundred times a fit)."""
        return self.options.replace(estimates=False)

    def params(self, theta: NDArray[np.float64]) -> dict[str, float]:
        """Every parameter by name: the held ones and ``theta`` for the free ones."""
        return {**self.fixed, **dict(zip(self.free, (float(v) for v in theta)))}

    @functools.cached_property
    def _last_full(self) -> dict[bytes, Evaluation]:
        """The last full evaluation (every point, with estimates), by theta: the covariance and the result
        at an optimum both start from it."""
        return {}

    def model(self, theta: NDArray[np.float64], idx: NDArray[np.int64] | None = None, estimates: bool = True):
        """The model at ``theta`` at every point (or the points ``idx``); ``estimates=False``: values only."""
        key = np.asarray(theta, dtype=np.float64).tobytes() if idx is None and estimates else None
        if key is not None and key in self._last_full:
            return self._last_full[key]
        sel = slice(None) if idx is None else idx
        canonical = self.spec.normalise(self.params(theta), self.column)
        options = self.options if estimates else self.values_options
        ev = self.spec.evaluate(canonical, self.column, self.m_t[sel], self.q[sel], options)
        if key is not None:
            self._last_full.clear()
            self._last_full[key] = ev
        return ev

    def residuals(self, theta: NDArray[np.float64], idx: NDArray[np.int64] | None = None) -> NDArray[np.float64]:
        """(M_e_i - model_i) / sigma_i / sqrt(N); 1e6 everywhere where the model cannot be evaluated."""
        sel = slice(None) if idx is None else idx
        try:  # the values alone: the optimiser never reads the error estimates (OSL skips them)
            values = self.model(theta, idx, estimates=False).mass_apparent_g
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
    dof = problem.m_t.size - len(problem.free)
    if problem.sigma is None or dof < 1:
        return 1.0, ""
    from scipy.stats import chi2 as chi2_dist  # here, and only with sigma given: scipy.stats is slow to load

    r = (problem.m_e - values) / problem.sigma
    chi2 = float(np.sum(r * r))
    p = float(chi2_dist.sf(chi2, dof))
    if p >= MISFIT_P:
        return 1.0, ""
    ratio = math.sqrt(chi2 / dof)
    return ratio, (f"the model does not follow the points within their errors (chi2 {chi2:.1f} for {dof} dof, "
                   f"p = {p:.2g}): parameter errors scaled by sqrt(chi2/dof) = {ratio:.2f}")


def prepare(spec: ModelSpec, column: Column, mass_total_g: ArrayLike, mass_apparent_g: ArrayLike,
             delta_g: ArrayLike, overload_g: ArrayLike, sigma_g: ArrayLike | None,
             opts: FitOptions) -> tuple[Problem, float, list[str]]:
    """The checked points, floored errors and split parameters as a Problem, the floor and the notes so far
    (raises ValueError for invalid input)."""
    m_t = as_finite_array("mass_total_g", mass_total_g, "g", non_negative=True)
    m_e = as_finite_array("mass_apparent_g", mass_apparent_g, "g")
    delta = as_finite_array("delta_g", delta_g, "g", non_negative=True)
    if not (m_t.size == m_e.size == delta.size) or m_t.size == 0:
        raise ValueError(f"need equal, non-zero numbers of mass_total_g ({m_t.size}), mass_apparent_g "
                         f"({m_e.size}) and delta_g ({delta.size})")
    q = broadcast_overload(overload_g, m_t.size)
    free_names, fixed_values = _split_parameters(spec, opts.free, opts.fixed or {})
    floor, floored, floor_note = _floor_delta(delta, opts.delta_floor_g)
    options = Options(axis_length_cm=opts.axis_length_cm, resolution=opts.resolution or Options.resolution,
                      diagnostics=False, top=opts.top, bottom=opts.bottom)
    sigma, sigma_note = _sigma(sigma_g, delta, floor, m_t.size)
    problem = Problem(spec, column, m_t, m_e, floored, q, free_names, fixed_values, options, sigma)
    return problem, floor, [w for w in (floor_note, sigma_note) if w]


def optimise(problem: Problem, starts: Sequence[NDArray[np.float64]], lo: NDArray[np.float64],
              hi: NDArray[np.float64], tolerance: float, warnings: list[str],
              two_phase: bool = True) -> tuple[OptimizeResult | None, int]:
    """The best least_squares solution over ``starts`` (None if every start failed; failures noted) and the
    number of starts run.

    A model solved at a resolution (OSL) is fitted in two phases.  First each start runs at
    COARSE_RESOLUTION, where an evaluation costs a few times less (a march's cost goes as the square of its
    resolution); then the fit's own resolution polishes the best coarse minimum, and any other whose chi^2
    at the fit resolution comes within POLISH_CHI2_MARGIN of it.  The minimum is the fit resolution's own:
    the coarse phase only chooses where its optimiser starts.  (A polish that differenced the coarse
    residuals plus the two resolutions' Jacobian difference at its start took a third fewer evaluations
    but stopped short, 0.15-0.2 standard errors from the minimum, on 2 of 36 campaigns: not kept.)

    The further starts run only where the first start's minimum is shallow (``_shallow``): where every
    other start lies more than SHARP_DISTANCE linearised standard errors away, chi^2 would have to fall by
    more than SHARP_DISTANCE^2 times its scale off the quadratic for another valley to be lower, and the
    likelihood-ratio checks after the fit (intervals.py) still restart it from any lower point they meet.
    ``two_phase=False`` (a restart from such a point, already next to its minimum) skips the coarse phase.
    """
    coarse = _coarse(problem, starts[0]) if two_phase else None
    if coarse is None and two_phase and fast.covers(problem, starts[0]):  # the OSL table: nothing to coarsen
        return _table_phases(problem, starts, lo, hi, tolerance, warnings)
    if coarse is None:  # a closed form, or already at the coarse resolution: one phase
        found = _each_start(problem, starts, lo, hi, tolerance, warnings)
        return (min(found, key=lambda sol: sol.cost) if found else None), len(starts)
    found = _each_start(coarse, starts[:1], lo, hi, COARSE_TOLERANCE, warnings)
    n_run = 1
    if len(starts) > 1 and (not found or _shallow(coarse, found[0], starts[1:])):
        found += _each_start(coarse, starts[1:], lo, hi, COARSE_TOLERANCE, warnings)
        n_run = len(starts)
    if not found:  # the coarse resolution failed everywhere: the fit's own, from every start
        found = _each_start(problem, starts, lo, hi, tolerance, warnings)
        return (min(found, key=lambda sol: sol.cost) if found else None), len(starts)
    found.sort(key=lambda sol: sol.cost)
    distinct: list[OptimizeResult] = []
    for sol in found:
        if not any(np.allclose(sol.x, d.x, rtol=1e-4, atol=1e-6) for d in distinct):
            distinct.append(sol)
    polished = _each_start(problem, [distinct[0].x], lo, hi, tolerance, warnings)
    if not polished:
        return None, n_run
    best = polished[0]
    # another coarse minimum is polished too where the fit resolution's chi^2 at it comes within the margin
    # of the best (the polish only lowers a valley's chi^2, by about what it gained on the best one)
    gain = 2.0 * (0.5 * float(np.sum(problem.residuals(distinct[0].x) ** 2)) - best.cost) * problem.m_t.size
    margin = max(POLISH_CHI2_MARGIN, 10.0 * gain)
    for sol in distinct[1:]:
        if problem.chi2(sol.x) - 2.0 * best.cost * problem.m_t.size < margin:
            best = min([best, *_each_start(problem, [sol.x], lo, hi, tolerance, warnings)], key=lambda s: s.cost)
    return best, n_run


def _table_phases(problem: Problem, starts: Sequence[NDArray[np.float64]], lo: NDArray[np.float64],
                  hi: NDArray[np.float64], tolerance: float, warnings: list[str]) -> tuple[OptimizeResult | None, int]:
    """``optimise`` where the OSL table serves the problem: the two phases at one resolution (the table's
    values cost the same at any).  Each start stops at COARSE_TOLERANCE (the further starts only where the
    first start's minimum is shallow), then the best minimum is polished at the fit's tolerance, and any
    other whose chi^2 is within POLISH_CHI2_MARGIN of the polished best: the same choices as the two-phase
    fit, a third fewer evaluations than every start at the fit's tolerance."""
    found = _each_start(problem, starts[:1], lo, hi, COARSE_TOLERANCE, warnings)
    n_run = 1
    if len(starts) > 1 and (not found or _shallow(problem, found[0], starts[1:])):
        # where the first minimum is shallow: the problem's own further starts, or the table's chi^2 map's
        # (``_map_starts``) where the map resolves this problem's valleys
        extra = _map_starts(problem, found[0], lo, hi) if found else None
        if extra is None:
            extra = list(starts[1:])
        found += _each_start(problem, extra, lo, hi, COARSE_TOLERANCE, warnings)
        n_run += len(extra)
    if not found:
        return None, n_run
    found.sort(key=lambda sol: sol.cost)
    # the polish goes on from the best minimum's residuals and Jacobian (one table evaluation fewer)
    polished = _each_start(problem, [found[0].x], lo, hi, tolerance, warnings, warm=found[0])
    if not polished:
        return None, n_run
    best = polished[0]
    n = problem.m_t.size
    for sol in found[1:]:
        if np.allclose(sol.x, found[0].x, rtol=1e-4, atol=1e-6):
            continue
        if 2.0 * (sol.cost - best.cost) * n < POLISH_CHI2_MARGIN:
            best = min([best, *_each_start(problem, [sol.x], lo, hi, tolerance, warnings)], key=lambda s: s.cost)
    return best, n_run


def _each_start(problem: Problem, starts: Sequence[NDArray[np.float64]], lo: NDArray[np.float64],
                hi: NDArray[np.float64], tolerance: float, warnings: list[str],
                warm: OptimizeResult | None = None) -> list[OptimizeResult]:
    """least_squares from each start (a start that raises is noted in ``warnings`` and skipped); where the OSL
    table serves the problem, the table's own minimiser (``fast.minimise``, going on from ``warm``, a result of
    its own that ends at the start), least_squares where it stops."""
    out = []
    fun, jac = fast.objective(problem)  # the OSL table's residuals and exact Jacobian where it serves the problem
    table = fast.applies(problem)
    for x0 in starts:
        if table:  # the table's own minimiser (two parameters, exact Jacobian); least_squares where it stops
            sol = fast.minimise(problem, x0, lo, hi, tolerance, max_evaluations=200 * (len(x0) + 1), warm=warm)
            if sol is not None and sol.success:
                out.append(sol)
                continue
            if sol is not None:  # out of evaluations: least_squares goes on from where it stopped
                x0 = np.clip(sol.x, lo, hi)
        try:
            from scipy.optimize import least_squares  # here: a fit on the table never needs it
            out.append(least_squares(fun, x0, jac=jac, bounds=(lo, hi), x_scale="jac", method="trf",
                                     xtol=tolerance, ftol=tolerance, gtol=tolerance, max_nfev=200 * (len(x0) + 1)))
        except (ValueError, FloatingPointError) as exc:  # pragma: no cover - defensive
            warnings.append(f"start {dict(zip(problem.free, x0))} failed: {exc}")
    return out


def _coarse(problem: Problem, start: NDArray[np.float64]) -> Problem | None:
    """The problem at COARSE_RESOLUTION for a model solved at a resolution (None: no coarse phase).  None too
    where the OSL table answers at the first start (``fast.covers``): the table's values cost the same at any
    resolution, so a coarse phase saves nothing there; where the start lies outside the table's patches (or
    deeper than they hold) the fit marches, and the coarse phase runs as for any other column."""
    if problem.spec.name not in COARSE_MODELS or problem.options.axis_length_cm > 0.0:
        return None
    if fast.covers(problem, start):  # the table answers without marching: nothing for a coarse phase to save
        return None
    if problem.options.resolution <= COARSE_RESOLUTION:
        return None
    return dataclasses.replace(problem, options=problem.options.replace(resolution=COARSE_RESOLUTION))


def _map_starts(problem: Problem, sol: OptimizeResult, lo: NDArray[np.float64],
                hi: NDArray[np.float64]) -> list[NDArray[np.float64]] | None:
    """The further starts the OSL table's chi^2 map (``fast.grid_starts``) gives after a shallow first minimum
    ``sol``, or None where the map does not apply or does not resolve this problem's valleys (the caller then
    runs the problem's own starts).

    A grid point lies in ``sol``'s valley if it is within GRID_SAME_VALLEY linearised standard errors of it.
    The map resolves the valleys if one of those points has chi^2 within GRID_CHI2_MARGIN (times the errors'
    scale: the reduced chi-square where the errors are relative) of the minimum: the grid is then fine
    enough for a valley of this width (few points or small errors make valleys narrower than a cell, whose
    nodes then sit far above their floor).  The starts are then the map's local minima off that valley with
    chi^2 below the minimum's plus that margin: another valley that could be lower."""
    mapped = fast.grid_chi2(problem)  # once: the starts and the resolution check below both read it
    grid = fast.grid_starts(problem, math.inf, lo, hi, mapped)
    if grid is None or mapped is None:
        return None
    n, p = problem.m_t.size, sol.x.size
    if problem.sigma is None and n <= p:  # no scale for relative errors: the problem's own starts
        return None
    chi2_found = 2.0 * sol.cost * n
    scale = 1.0 if problem.sigma is not None else max(chi2_found / (n - p), 1e-300)
    margin = fast.GRID_CHI2_MARGIN * scale
    jac = np.asarray(sol.jac) * math.sqrt(n)
    info = jac.T @ jac / scale  # the inverse of the linearised covariance (_shallow's)
    starts = []  # below the minimum: a lower point for sure; above it but within the margin: off its valley only
    for x, chi2 in grid:
        d2 = float((x - sol.x) @ info @ (x - sol.x))
        if chi2 < chi2_found or (chi2 < chi2_found + margin and not (math.isfinite(d2) and d2 <= GRID_SAME_VALLEY**2)):
            starts.append(x)
    # the resolution check: every node of the map within the valley (its nodes near the minimum are not
    # local minima of the map)
    chi2_map, eta1, eta2 = mapped
    i1, i2 = problem.free.index("eta1"), problem.free.index("eta2")
    nodes = np.empty((eta1.size, 2))
    nodes[:, i1], nodes[:, i2] = eta1, eta2
    diff = nodes - sol.x
    near = np.einsum("ij,jk,ik->i", diff, info, diff) <= GRID_SAME_VALLEY**2
    if not (near.any() and float(chi2_map[near].min()) <= chi2_found + margin):
        return None
    return starts


def _shallow(problem: Problem, sol: OptimizeResult, others: Sequence[NDArray[np.float64]]) -> bool:
    """True unless every start in ``others`` lies more than SHARP_DISTANCE linearised standard errors
    (Mahalanobis distance under the covariance at ``sol``) from its minimum, and that covariance is
    well defined.  The covariance is the fit's own (intervals.py): (J^T W J)^-1, scaled by the reduced
    chi-square where the errors are relative ones."""
    n, p = problem.m_t.size, sol.x.size
    jac = np.asarray(sol.jac) * math.sqrt(n)  # the residuals carry 1/sqrt(N)
    info = jac.T @ jac  # half the Hessian of chi^2 (Gauss-Newton)
    if problem.sigma is None:
        if n <= p:
            return True
        info = info / max(2.0 * sol.cost * n / (n - p), 1e-300)
    try:
        np.linalg.cholesky(info)
    except np.linalg.LinAlgError:  # singular or indefinite: a flat direction, shallow by definition
        return True
    d2 = [float((x - sol.x) @ info @ (x - sol.x)) for x in others]
    return not (np.all(np.isfinite(d2)) and min(d2) > SHARP_DISTANCE**2)


def at_optimum(problem: Problem, best: OptimizeResult, lo: NDArray[np.float64], hi: NDArray[np.float64],
               opts: FitOptions, n_starts: int, floor: float, warnings: list[str],
               boot: dict[str, float] | None) -> FitResult:
    """The result at the optimum ``best``: the curve, E, the errors (from the Jacobian; ``boot``: the
    bootstrap's) and the likelihood figures; the intervals are chosen afterwards (intervals.py)."""
    message = best.message if best.success else f"optimiser did not converge: {best.message}"
    jac, how, jac_note = (_solver_jacobian(problem, best.x, best.jac, lo, hi) if opts.jacobian == "solver"
                          else (best.jac, None, ""))
    notes = [*warnings, jac_note] if jac_note else list(warnings)
    result = result_at(problem, best.x, jac, bool(best.success), message, n_starts, floor, notes, boot)
    return dataclasses.replace(result, jacobian=how) if how else result


def _split_parameters(
    spec: ModelSpec, free: Sequence[str] | None, fixed: Mapping[str, float]
) -> tuple[tuple[str, ...], dict[str, float]]:
    for name in list(fixed) + list(free or ()):
        spec.param(name)  # raises for unknown names
    free_names = tuple(free) if free is not None else tuple(n for n in spec.default_free if n not in fixed)
    both = set(free_names) & set(fixed)
    if both:
        raise ValueError(f"parameters {sorted(both)} cannot be both free and fixed")
    fixed_values = {n: float(v) for n, v in fixed.items()}
    for p in spec.params:  # parameters neither free nor fixed are held at their start value
        if p.name not in free_names and p.name not in fixed_values and p.start is not None:
            fixed_values[p.name] = p.start
    return free_names, fixed_values


def _floor_delta(delta: NDArray[np.float64], floor_g: float | None) -> tuple[float, NDArray[np.float64], str]:
    if not (delta > 0).any() and floor_g is None:
        return 1.0, np.ones_like(delta), "every Delta is zero: unweighted fit (Delta := 1 g); E is then in grams"
    floor = (max(DELTA_FLOOR_FRACTION * float(delta.max()), DELTA_FLOOR_MIN_G) if floor_g is None
             else require_non_negative("delta_floor_g", floor_g, "g"))
    if floor <= 0.0 and not (delta > 0).all():
        raise ValueError("delta_floor_g=0 g with some Delta_i = 0 would divide by zero; give a positive floor")
    raised = int((delta < floor).sum())
    note = f"{raised} of {delta.size} error bars raised to the floor {floor:.3g} g" if raised else ""
    return floor, np.maximum(delta, floor), note


def _sigma(sigma_g: ArrayLike | None, delta: NDArray[np.float64], floor: float,
           n: int) -> tuple[NDArray[np.float64] | None, str]:
    """The points' standard errors, floored like Delta: sigma is kept above the Delta floor times the
    typical sigma/Delta of the points (a single-fill group has Delta = sem = 0)."""
    if sigma_g is None:
        return None, ""
    sigma = as_finite_array("sigma_g", sigma_g, "g", non_negative=True)
    if sigma.size != n:
        raise ValueError(f"sigma_g has {sigma.size} values for {n} points")
    usable = (sigma > 0) & (delta > 0)
    if not usable.any():
        return None, "no point has a positive sigma_g: errors scaled by the reduced chi-square instead"
    ratio = float(np.median(sigma[usable] / delta[usable]))
    return np.maximum(sigma, ratio * floor), ""


def bounds_of(spec: ModelSpec, column: Column, free: tuple[str, ...],
              given: Mapping[str, tuple[float, float]]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The (low, high) bounds of the free parameters: the given ones within the model's admissible ones."""
    dynamic = spec.column_bounds(column) if spec.column_bounds else {}
    lo, hi = [], []
    for name in free:
        b = given.get(name, dynamic.get(name, spec.param(name).bounds))
        base = dynamic.get(name, spec.param(name).bounds)
        low, high = max(float(b[0]), base[0]), min(float(b[1]), base[1])
        if not low < high:
            raise ValueError(f"bounds for {name} are empty: ({b[0]}, {b[1]}) within the admissible "
                             f"({base[0]}, {base[1]})")
        lo.append(low)
        hi.append(high)
    return np.array(lo), np.array(hi)


def starts_of(problem: Problem, start: Mapping[str, float], lo: NDArray[np.float64],
              hi: NDArray[np.float64]) -> list[NDArray[np.float64]]:
    """Starting points: the user's, else a data-based guess; OSL adds a spread in eta2."""
    guess = {p.name: (p.start if p.start is not None else problem.column.phi_w_deg) for p in problem.spec.params}
    guess.update(_data_guess(problem))
    guess.update(start)
    x0 = np.clip([guess[n] for n in problem.free], lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
    starts = [x0]
    if "eta2" in problem.free and "eta2" not in start:
        i = problem.free.index("eta2")
        j = problem.free.index("eta1") if "eta1" in problem.free else None
        for eta2 in (0.0, 0.9 * min(hi[i], 1.2)):
            x = x0.copy()
            x[i] = np.clip(eta2, lo[i], hi[i])
            if j is not None:  # keep the deep asymptote of the guess: eta1 ~ K_eff (1 - 2/3 mu_w eta2)
                x[j] = np.clip(guess["eta1"] * (1.0 - 2.0 / 3.0 * problem.column.mu_w * x[i]), lo[j], hi[j])
            if not any(np.allclose(x, s) for s in starts):
                starts.append(x)
    return starts


def _data_guess(problem: Problem) -> dict[str, float]:
    """Rough parameters from the data: a saturation mass, and the K it implies."""
    base = problem.m_e - problem.q  # gravity part, roughly
    m_inf = float(max(np.max(base), 1e-3)) * 1.05
    k = (problem.column.density_g_cm3 * math.pi * problem.column.diameter_cm**3 / 16.0) / (m_inf * problem.column.mu_w)
    return {"m_inf_g": m_inf, "eta1": float(np.clip(k, 0.05, 5.0)), "m_b_g": 0.1 * m_inf}


def _solver_jacobian(problem: Problem, theta: NDArray[np.float64], ls_jac: NDArray[np.float64] | None,
                     lo: NDArray[np.float64], hi: NDArray[np.float64],
                     closed_forms: bool = False) -> tuple[Any, dict[str, Any] | None, str]:
    """The Jacobian of the residuals for the covariance of a numerically solved model.

    What varies with the solver's resolution is not the optimiser's differencing: at a fixed resolution
    the OSL lattice solution is smooth in (eta1, eta2), and steps from 1e-8 to 1e-3 give the same
    derivatives to 4 digits.  It is the derivative of the discrete solution itself, which converges more
    slowly than the values: near a front return a change of eta moves the cusp across the lattice cells,
    and d M_e / d eta there is off by up to ~20 % while M_e is converged to its tolerance (stderr(eta2)
    came out 26 % high at resolution 64 and 12 % low at 128 on benchmarks/bench_jacobian.py's
    front-return campaign).  So the
    covariance takes its own resolution: doubled from the fit's until every model value's estimated
    error eps_i is below JACOBIAN_ERROR_SHARE of the error sigma_i (or Delta_i) it is weighed with
    (points past the model's trustworthy range excluded), up to JACOBIAN_MAX_RESOLUTION; then central
    differences with the relative step JACOBIAN_STEP.  The optimum itself is the fit's.

    Models without a resolution (the elastic table, IFE's characteristics) get the same central
    differences at their own accuracy.  Closed forms (no error estimate) keep the optimiser's Jacobian,
    or with ``closed_forms`` get the same central differences (for callers without an optimiser's).
    Returns (jacobian, how, note): ``how`` names the resolution and steps, the note says when the
    error share could not be reached.
    """
    try:
        ev = problem.model(theta)
    except ValueError:
        return ls_jac, None, ""
    if ev.error_g is None and not closed_forms:
        return ls_jac, None, ""
    inside = np.ones(problem.m_t.size, bool) if ev.in_range is None else np.asarray(ev.in_range, bool)

    def share(e: Evaluation) -> float:
        if e.error_g is None:  # a closed form: exact values
            return 0.0
        ratio = np.asarray(e.error_g) / problem.weight_error
        return float(ratio[inside].max()) if inside.any() else 0.0

    worst = share(ev)
    if "resolution" in ev.derived:  # the solver has a resolution: raise it until the values are accurate
        while worst > JACOBIAN_ERROR_SHARE and 2 * problem.options.resolution <= JACOBIAN_MAX_RESOLUTION:
            problem = dataclasses.replace(problem, options=problem.options.replace(
                resolution=2 * problem.options.resolution))
            try:
                ev = problem.model(theta)
            except ValueError:
                return ls_jac, None, ""
            worst = share(ev)
    n = problem.m_t.size
    w = problem.weight_error * math.sqrt(n)  # the residuals carry 1/sqrt(N)
    values_at = fast.values_of(problem)  # values only, the OSL table's where it serves the problem (at this resolution)
    cols, steps = [], {}
    for j, name in enumerate(problem.free):
        # relative to the value; near zero, to a hundredth of the bounds' span (at most 1: a span like
        # M_inf's (0, 1e6) g says nothing about the scale)
        h = JACOBIAN_STEP * max(abs(float(theta[j])), min(0.01 * float(hi[j] - lo[j]), 1.0))

        def at(v: float, j: int = j) -> NDArray[np.float64]:
            t = theta.copy()
            t[j] = v
            # the values alone (the same bits as with estimates): the differences read nothing else
            return values_at(t)

        x = float(theta[j])
        try:
            if x - h >= lo[j] and x + h <= hi[j]:
                d = (at(x + h) - at(x - h)) / (2.0 * h)
            elif x + 2.0 * h <= hi[j]:  # at the lower bound: forward, second order
                d = (-3.0 * at(x) + 4.0 * at(x + h) - at(x + 2.0 * h)) / (2.0 * h)
            else:  # at the upper bound: backward, second order
                d = (3.0 * at(x) - 4.0 * at(x - h) + at(x - 2.0 * h)) / (2.0 * h)
        except ValueError as exc:  # a step left the admissible domain
            return ls_jac, None, f"standard errors from the optimiser's Jacobian ({name}: {exc})"
        cols.append(-d / w)  # residual = (M_e - model) / w
        steps[name] = h
    how: dict[str, Any] = {"step": steps, "max_error_share": worst}
    note = ""
    if "resolution" in ev.derived:
        how["resolution"] = int(problem.options.resolution)
        if worst > JACOBIAN_ERROR_SHARE:
            note = (f"the standard errors' Jacobian, at resolution {problem.options.resolution}, still has model "
                    f"values with an estimated error of {worst:.2g} of their point's error (aim: "
                    f"{JACOBIAN_ERROR_SHARE:g}); the errors may be off by several per cent")
    return np.column_stack(cols), how, note


def model_jacobian_g(
    model: str,
    params: Mapping[str, float],
    free: Sequence[str],
    mass_total_g: ArrayLike,
    error_g: ArrayLike,
    *,
    overload_g: ArrayLike = 0.0,
    density_g_cm3: float,
    diameter_cm: float,
    phi_w_deg: float,
    dimension: int = 3,
) -> tuple[NDArray[np.float64], dict[str, Any]]:
    """d M_e / d theta (g per parameter unit; rows: the poured masses, columns: ``free``) as the fits'
    standard errors take it (``_solver_jacobian``): central differences at a solver resolution where each
    model value's error is below JACOBIAN_ERROR_SHARE of ``error_g``, the error the point is weighed with.

    For callers that weigh points by these derivatives without fitting them (the planner's Fisher
    information, models.design).  ``params``: canonical names, as ``fit_model`` returns them; the ones
    not in ``free`` are held.  Returns (derivatives, how: step per parameter and, for a solver with a
    resolution, the one used)."""
    spec = get_model(model)
    column = Column(density_g_cm3, diameter_cm, phi_w_deg, dimension)
    m_t = as_finite_array("mass_total_g", mass_total_g, "g", non_negative=True)
    err = as_finite_array("error_g", error_g, "g", non_negative=True)
    if err.size != m_t.size or not (err > 0).all():
        raise ValueError(f"need one positive error_g per mass_total_g ({m_t.size}), got {err.size}")
    free_names = tuple(free)
    fixed = {k: float(v) for k, v in params.items() if k not in free_names}
    free_names, fixed = _split_parameters(spec, free_names, fixed)
    q = broadcast_overload(overload_g, m_t.size)
    problem = Problem(spec, column, m_t, np.zeros_like(m_t), err, q, free_names, fixed,
                       Options(diagnostics=False), err)
    lo, hi = bounds_of(spec, column, free_names, {})
    theta = np.array([float(params[n]) for n in free_names])
    jac, how, note = _solver_jacobian(problem, theta, None, lo, hi, closed_forms=True)
    if how is None:
        raise ValueError(f"{model}: no derivatives at {dict(zip(free_names, theta))}: {note or 'model not evaluable'}")
    weight = (err * math.sqrt(m_t.size))[:, None]  # undo the residuals' scaling: residual = (M_e - model) / weight
    return -np.asarray(jac) * weight, how

def failed(problem: Problem, theta: NDArray[np.float64], message: str, n_starts: int, floor: float,
            warnings: Sequence[str], boot: dict[str, float] | None) -> FitResult:
    """A fit that did not happen or cannot be evaluated: parameters at ``theta``, no curve, ``message``."""
    return FitResult(problem.spec.name, problem.spec.version, problem.params(theta), {}, boot,
                     tuple(problem.fixed), None, problem.m_t.size, (), (), False, message, None,
                     warnings=tuple(warnings), delta_floor_g=floor, n_starts=n_starts,
                     axis_length_cm=problem.options.axis_length_cm)


def _derived(problem: Problem, derived: dict[str, float], theta: NDArray[np.float64]) -> dict[str, float]:
    """The model's derived figures at the optimum, and for OSL which path the minimum was found on
    (``osl_table_fit``: 1 the table's, which answers at the optimum ``theta``, 0 the march; ``osl_table`` says
    who answered the curve at the optimum, the march in a process that has loaded the compiled march,
    ``models.osl.tabulated.CURVES``)."""
    out = dict(derived)
    if "osl_table" in out:
        out["osl_table_fit"] = float(fast.covers(problem, theta))
    return out


def result_at(problem: Problem, theta, jac, success, message, n_starts, floor, warnings, boot) -> FitResult:
    """The FitResult at ``theta``: curve, E, convergence, errors from ``jac`` (Birge-scaled where the model
    does not fit) and the likelihood figures, with every warning so far."""
    n = problem.m_t.size
    try:
        ev = problem.model(theta)
    except ValueError as exc:
        return failed(problem, theta, f"model not evaluable: {exc}", n_starts, floor, warnings, boot)
    residuals = (problem.m_e - ev.mass_apparent_g) / problem.delta
    e = float(math.sqrt(np.mean(residuals**2)))
    # a model value counts as converged for the fit if its numerical error is small against the data's
    # error bar (and it is inside the model's trustworthy range)
    converged = ev.converged
    if ev.error_g is not None:
        converged = ev.in_range & (ev.error_g <= FIT_ERROR_FRACTION * problem.delta)
    stderr: dict[str, float | None] = {name: None for name in problem.fixed}
    cov = _covariance(problem.free, jac, e, n, problem)
    scale, misfit_note = misfit_scale(problem, ev.mass_apparent_g)
    if cov is not None and scale > 1.0:
        cov = cov * scale * scale
    if misfit_note:
        warnings = [*warnings, misfit_note]
    stderr.update({name: (float(math.sqrt(cov[i, i])) if cov is not None and cov[i, i] >= 0 else None)
                   for i, name in enumerate(problem.free)})
    if not converged.all():
        warnings = [*warnings, f"{int((~converged).sum())} of {n} model values are not converged to "
                               f"{FIT_ERROR_FRACTION:g} of their error bar (OSL-3D beyond its trustworthy depth?)"]
    if len(problem.free) >= n:  # say what the errors are (or are not), never contradict the stderr
        if cov is None:
            warnings = [*warnings, f"{n} point(s) for {len(problem.free)} free parameter(s): no error estimate"]
        else:
            warnings = [*warnings, f"{n} point(s) for {len(problem.free)} free parameter(s): no degree of freedom "
                                   "left, so E does not test the model; the errors come from the points' "
                                   "standard errors alone"]
    canonical = problem.spec.normalise(problem.params(theta), problem.column)
    info = _information(problem, ev.mass_apparent_g)
    return FitResult(**info,
        model=problem.spec.name, version=problem.spec.version, params=canonical, stderr=stderr,
        bootstrap_stderr=boot, fixed=tuple(sorted(problem.fixed)), e=e, n=n,
        residuals=tuple(float(r) for r in residuals), model_values_g=tuple(float(v) for v in ev.mass_apparent_g),
        success=success, message=message, m_inf_g=float(ev.m_inf_g), derived=_derived(problem, ev.derived, np.asarray(theta, float)),  # noqa: E501
        converged=bool(converged.all()), warnings=tuple(warnings) + tuple(ev.warnings), delta_floor_g=floor,
        n_starts=n_starts, axis_length_cm=problem.options.axis_length_cm,
        error_model="sigma" if problem.sigma is not None else "scaled",
        covariance=None if cov is None else tuple(tuple(float(v) for v in row) for row in cov),
        free=problem.free,
    )


def _information(problem: Problem, values: NDArray[np.float64]) -> dict[str, Any]:
    """-2 ln L, AIC and BIC of the fit (Gaussian errors).

    Known sigma_i: -2 ln L = chi^2 + const, k = free parameters.  Otherwise the errors are Delta_i
    times one unknown scale, profiled out: -2 ln L = N ln(sum r_i^2 / N) + const, k = free + 1.
    The constants are the same for every model fitted to the same points with the same errors, so
    differences of AIC or BIC between such fits are meaningful; their absolute values are not.
    """
    n = problem.m_t.size
    r = (problem.m_e - values) / problem.weight_error
    rss = float(np.sum(r * r))
    known = problem.sigma is not None
    k = len(problem.free) + (0 if known else 1)
    if known:
        m2ll = rss
    else:
        m2ll = n * math.log(max(rss, 1e-300) / n)
    return {"chi2": rss if known else None, "minus_two_log_l": m2ll, "aic": m2ll + 2 * k,
            "bic": m2ll + k * math.log(n), "n_params": k}


def _covariance(free: tuple[str, ...], jac, e: float, n: int, problem: Problem):
    """Covariance of the free parameters from the Jacobian of the residuals (which carry 1/sqrt(N)),
    or None when it cannot be had (no Jacobian, too few points, singular, not finite)."""
    p = len(free)
    known = problem.sigma is not None
    if jac is None or p == 0 or n < p or (n == p and not known):
        return None
    try:
        if known:  # sum_i (d model_i / d theta)^2 / sigma_i^2 (the residuals are already over sigma_i)
            cov = np.linalg.inv(n * (jac.T @ jac))
        else:  # sum_i (d model_i / d theta)^2 / Delta_i^2, scaled by the reduced chi-square
            cov = np.linalg.inv(n * (jac.T @ jac)) * (n * e * e / (n - p))
    except np.linalg.LinAlgError:
        return None
    return cov if np.all(np.isfinite(cov)) else None
