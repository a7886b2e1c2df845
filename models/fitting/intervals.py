"""Which intervals a fit can vouch for: the linearisation check, profile-likelihood intervals, the choice.

* ``linearity``: chi^2 at the linearised 68 / 95 % limits against the rise a quadratic gives;
* ``profile``: profile-likelihood intervals (chi^2 re-minimised over the other parameters);
* ``lr_calibration``: thresholds of the likelihood ratio calibrated by a parametric bootstrap at the
  optimum, for profiles whose level must not rest on Wilks' asymptotic chi^2(1) (on request: costs
  about (1 + p + starts) refits per replicate);
* ``choose_intervals``: the profile where it was asked for, or (``auto_profile_levels``) where the check
  fails, else the linearised errors with a warning where they are not reliable; and a warning naming
  each parameter for which neither interval can be vouched for.

Both the check and the profile evaluate chi^2 away from the optimum.  Where that finds a chi^2 below the
fit's minimum (OSL's likelihood has more than one valley with single fills, and the optimiser can stop
short), they raise ``LowerMinimum`` with the point, and the fit restarts from it (solve.fit_model):
intervals drawn around a point that is not the minimum are too wide, by exactly the missed drop.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import zlib
from collections.abc import Callable, Collection, Mapping, Sequence
from statistics import NormalDist
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import fast
from .options import CALIBRATION_SEED, LINEARITY_TOLERANCE, LINEARITY_Z, RESTART_CHI2_DROP
from .result import FitResult
from .solve import Problem, misfit_scale, optimise, starts_of, with_values

# The tested intervals (``_tested``): an end is settled where the threshold measured at it is within this share
# of the one it was drawn at (of 1 at least: 0.05 at 68 %, about 0.19 at 95 %), after at most TEST_PASSES
# measurements of 59 replicates there (the first at the Wilks end).
TEST_TOLERANCE = 0.05
TEST_PASSES = 3
AT_BOUND_SHARE = 1e-3  # an estimate this many linearised errors from a bound sits at the bound
# Where the covariance is (nearly) singular, the linearised error can be many times the whole range between
# a parameter's bounds (the 2D slab with single fills: eta1 2e5, eta2 1.6e6 at an interior optimum).  As
# the profile's step and tolerance, and as the reach of "at its bound", it then meant nothing: the root
# search's tolerance (1e-4 of the step) exceeded the interval, which collapsed onto the estimate, and a
# bound 2.7 away counted as reached.  So the error used as a length scale is capped at this share of the
# span between the bounds.
SPAN_SHARE = 0.1


class LowerMinimum(Exception):
    """chi^2 at ``theta`` (found while profiling ``name``) is below the fit's minimum by ``drop``."""

    def __init__(self, theta: NDArray[np.float64], name: str, drop: float) -> None:
        """Keep the point, the parameter whose check or profile found it, and the drop of chi^2."""
        super().__init__(f"{name}: chi2 {drop:.3g} below the fit's minimum at {theta}")
        self.theta, self.name, self.drop = theta, name, drop


def _watch(theta: NDArray[np.float64], rise: float, name: str, restart: bool, scale: float) -> None:
    """Raise LowerMinimum where a point's chi^2 is clearly below the minimum (and restarts are allowed);
    ``scale``: the errors' scale (chi^2 of relative errors is in units of it)."""
    if restart and rise < -RESTART_CHI2_DROP * max(scale, 1.0):
        raise LowerMinimum(theta.copy(), name, -rise)


def _held(problem: Problem, i: int, value: float) -> Problem:
    """``problem`` with its free parameter ``i`` held at ``value`` (a profile's problem)."""
    name = problem.free[i]
    return dataclasses.replace(problem, free=tuple(f for f in problem.free if f != name),
                               fixed={**problem.fixed, name: float(value)})


def _minimum(problem: Problem, x0: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
             tolerance: float) -> tuple[NDArray[np.float64], float | None]:
    """The minimum of chi^2 from x0 within the bounds and its chi^2 where the minimiser gives it (else None): the
    OSL table's own minimiser where it serves the problem (``fast.minimise``: a profile point's fit of one
    parameter in a few table evaluations, its chi^2 the minimiser's own last one), least_squares on
    ``problem.residuals`` where it does not, or where the table stops answering on the way."""
    if fast.applies(problem):
        sol = fast.minimise(problem, x0, lo, hi, tolerance)
        if sol is not None and sol.success:
            return np.asarray(sol.x), 2.0 * float(sol.cost) * problem.m_t.size
        if sol is not None:  # out of evaluations: least_squares goes on from there
            x0 = np.clip(sol.x, lo, hi)
    from scipy.optimize import least_squares  # here: a fit on the table never needs it

    # A start exactly on a bound stays there: least_squares moves it in by 1e-10 only, and trf scales its steps by
    # the distance to the bound.  A profile's held fits start from the optimum, so with an estimate on its bound
    # (the empirical model's m_b = 0) the other parameter's profile stayed on that bound, above the true
    # profile (chi^2 rise 1.00 where re-minimising gave 0.55), and its interval came out too narrow.
    inward = 1e-6 * np.maximum(1.0, np.abs(x0))
    middle = 0.5 * (lo + hi)
    x0 = np.where(x0 - lo < inward, np.minimum(lo + inward, middle), x0)
    x0 = np.where(hi - x0 < inward, np.maximum(hi - inward, middle), x0)
    return least_squares(problem.residuals, x0, bounds=(lo, hi), x_scale="jac", method="trf", xtol=tolerance,
                         ftol=tolerance, gtol=tolerance).x, None


def _held_minimum(problem: Problem, theta: NDArray[np.float64], i: int, others: list[int], warm: NDArray[np.float64],
                  lo: NDArray[np.float64], hi: NDArray[np.float64],
                  tolerance: float) -> tuple[NDArray[np.float64], float | None]:
    """``theta`` with the parameters ``others`` re-minimised (from ``warm``) and parameter ``i`` held, and its
    chi^2 where the minimiser gives it (``_minimum``)."""
    sub = _held(problem, i, float(theta[i]))
    x, chi2 = _minimum(sub, warm, lo[others], hi[others], tolerance)
    return with_values(theta, others, x), chi2


def _predicted(path: list[tuple[float, NDArray[np.float64]]], v: float, lo: NDArray[np.float64],
               hi: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """The others' minimum at theta_i = v, linear in theta_i through the two profile points nearest to v
    (``path``: theta_i and the others' minimum there), within the bounds; None with fewer than two.  The profile
    path is smooth, so the held minimisation starts a step or two from its end instead of at the last point."""
    if len(path) < 2:
        return None
    (v1, x1), (v2, x2) = sorted(path, key=lambda e: abs(e[0] - v))[:2]
    if v1 == v2:
        return None
    return np.clip(x1 + (x2 - x1) * ((v - v1) / (v2 - v1)), lo, hi)


def linearity(problem: Problem, theta: NDArray[np.float64], cov: NDArray[np.float64], lo: NDArray[np.float64],
              hi: NDArray[np.float64], restart: bool = True,
              ) -> tuple[dict[str, dict[str, tuple[float | None, float | None]]], bool]:
    """How far chi^2 is from the quadratic the linearised errors assume, per parameter and level.

    Along the linearised profile path of theta_j, theta_hat + t cov[:, j] / sqrt(cov[j, j]) (theta_j moves
    by t stderr_j, the others by their regression on it), a quadratic chi^2 rises by t^2 s, with s the
    scale the covariance carries (1 with known errors, the Birge ratio squared where the model does not
    fit, the reduced chi-square with relative errors).  The ratio of the actual rise to t^2 s, at t = -+1
    and -+1.96, is 1 for a linear model; far from 1 the straight line has left the likelihood's valley
    (OSL's bent eta1-eta2 valley with single fills: ratios of 2-10) or the valley flattens (ratios below
    1).  The rise along the path bounds the profile's from above, so a ratio above 1 can mean a profile
    interval wider than the linearised one.  Costs 4 model evaluations per free parameter.  Returns
    (ratios, trusted): None where the path leaves the bounds or the model cannot be evaluated there.  With
    ``restart``, a point below the minimum raises LowerMinimum."""
    n, p = problem.m_t.size, len(problem.free)
    chi2_of = fast.chi2_of(problem)  # the table's where it serves the problem, as the minimum's was found
    chi2_min = chi2_of(theta)
    if problem.sigma is not None:
        birge, _ = misfit_scale(problem, problem.model(theta).mass_apparent_g)
        scale = max(birge, 1.0) ** 2
    else:
        scale = chi2_min / max(n - p, 1)
    out: dict[str, dict[str, tuple[float | None, float | None]]] = {}
    trusted = True
    for j, name in enumerate(problem.free):
        if not cov[j, j] > 0.0:
            trusted = False
            continue
        path = cov[:, j] / math.sqrt(cov[j, j])
        levels: dict[str, tuple[float | None, float | None]] = {}
        for level, z in LINEARITY_Z.items():
            ratios: list[float | None] = []
            for side in (-1.0, 1.0):
                t = theta + side * z * path
                ratio: float | None = None
                if np.all(t >= lo) and np.all(t <= hi):
                    try:
                        rise = chi2_of(t) - chi2_min
                    except ValueError:
                        rise = math.nan
                    _watch(t, rise, name, restart, scale)
                    ratio = rise / (z * z * scale) if math.isfinite(rise) else None
                if ratio is None or not math.isfinite(ratio) or abs(ratio - 1.0) > LINEARITY_TOLERANCE:
                    trusted = False
                ratios.append(ratio if ratio is None or math.isfinite(ratio) else None)
            levels[level] = (ratios[0], ratios[1])
        out[name] = levels
    return out, trusted

def worst_linearity(linearity: Mapping[str, Mapping[str, tuple[float | None, float | None]]]) -> str:
    """The ratio furthest from 1 as text (for the warning), e.g. "3.2 times (eta2, 95 % high side)"."""
    worst, where = 1.0, ""
    for name, levels in linearity.items():
        for level, pair in levels.items():
            for side, r in zip(("low", "high"), pair):
                if r is None:
                    return f"an unknown share ({name}, {level} % {side} side: outside the bounds or not evaluable)"
                if abs(math.log(max(r, 1e-9))) > abs(math.log(max(worst, 1e-9))):
                    worst, where = r, f"{name}, {level} % {side} side"
    return f"{worst:.2g} times ({where})" if where else "1 times"



def length_scale(stderr: float | None, value: float, low: float, high: float) -> float:
    """The parameter's linearised error as a length scale for searches (the profile's step and tolerance,
    the reach of "at its bound"): ``stderr``, or 5 % of the value where there is none, capped at SPAN_SHARE
    of the span between the bounds ``low``-``high`` (a nearly singular covariance gives errors many times
    that span)."""
    step = stderr if stderr is not None and math.isfinite(stderr) and stderr > 0.0 else 0.05 * max(abs(value), 1e-3)
    span = high - low
    return min(step, SPAN_SHARE * span) if math.isfinite(span) and span > 0.0 else step


def wilks_threshold(level: float) -> float:
    """chi2(1)'s quantile at ``level`` (1.00 at 68.27 %, 3.84 at 95 %): the square of the normal's two-sided
    quantile, from the standard library (scipy.stats costs a fresh process a second to import)."""
    return NormalDist().inv_cdf(0.5 + 0.5 * level) ** 2


def threshold_of(thresholds: Mapping[str, Mapping[str, Any]] | None, name: str, level: float, side: int) -> float:
    """The rise of chi^2 (over the errors' scale) at which the profile of ``name`` ends at ``level`` on ``side``
    (-1 low, +1 high): ``thresholds[name]["68.3"]``, one number for both sides (``lr_calibration``) or a
    (low, high) pair (``lr_test_thresholds``), or Wilks' chi2(1) quantile where none is given."""
    given = (thresholds or {}).get(name, {}).get(f"{100 * level:.3g}")
    if given is None:
        return wilks_threshold(level)
    if isinstance(given, (tuple, list)):
        given = given[0 if side < 0 else 1]
    return wilks_threshold(level) if given is None else float(given)


def lr_scale(problem: Problem, theta: NDArray[np.float64], chi2: float) -> float:
    """The errors' scale that a likelihood-ratio threshold carries, as the linearised errors do: the Birge
    ratio squared where a model with known errors does not fit (chi-square p < MISFIT_P; else 1), the
    reduced chi-square where the errors are known only up to a common factor."""
    n, p = problem.m_t.size, len(problem.free)
    if problem.sigma is None:
        return chi2 / max(n - p, 1)
    birge, _ = misfit_scale(problem, problem.model(theta, estimates=False).mass_apparent_g)
    return birge * birge


def lr_calibration(problem: Problem, best: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
                   levels: Sequence[float], replicates: int, seed: int | None, tolerance: float) -> dict:
    """Likelihood-ratio thresholds calibrated by a parametric bootstrap at the optimum ``best``.

    Wilks' theorem gives the profile's threshold, chi2(1) (1 and 3.84), only asymptotically.  With sparse
    points and a curved model (OSL with one fill per point: a long bent eta1-eta2 valley) the law of
    2 ln LR at the true value can differ.  This draws ``replicates`` campaigns from the fitted curve with the
    fit's own errors (times the errors' scale), refits each as the fit was fitted (the optimum's starts and
    ``best``), and takes 2 ln LR at the replicate's truth ``best``: per free parameter (the others
    re-minimised, from ``best``) and jointly (all parameters at ``best``), each over the replicate's own
    errors' scale (``lr_scale``: the data's with known errors, the replicate's own where the errors are known
    only up to a factor).  The threshold of a level L is the k-th smallest of the B values with
    k = ceil(L (B + 1)): where the law of 2 ln LR is the same at ``best`` as at the truth, an interval at it
    covers with probability k / (B + 1) for any B (a Monte-Carlo test), so B = 59 gives exactly 68.3 % and
    95 % (41 / 60, 57 / 60); a larger B only makes the limits less noisy.  Where ``best`` sits on a bound, the
    law there is not the law at a truth inside the bounds (the bootstrap is not consistent at a boundary), so
    the calibration does not give such a fit its level either: its neither-interval warning stands.

    Costs B (starts + 1 + p) least-squares refits (OSL: 3 starts, the optimum, 2 held fits: B x 6).  Returns
    {"replicates": B asked, "used": replicates that fitted, "seed", "thresholds": {name: {level: q}},
    "joint": {level: q}, "mean": {name: mean 2 ln LR}} with q in units of the errors' scale; a level that
    B is too small for (k > used) keeps chi2's quantile (and is absent)."""
    rng = np.random.default_rng(CALIBRATION_SEED if seed is None else seed)
    values = problem.model(best, estimates=False).mass_apparent_g
    scale = lr_scale(problem, best, problem.chi2(best))
    noise = problem.weight_error * math.sqrt(scale)
    # Known errors: the data's threshold is q times their scale (the Birge ratio squared where the model does
    # not fit, else 1), so each replicate, drawn with errors of that size, is divided by that same scale.
    # Errors known up to a factor: each campaign (data or replicate) divides by its own estimate of it.
    fixed_scale = scale if problem.sigma is not None else None
    stats: dict[str, list[float]] = {name: [] for name in problem.free}
    joint: list[float] = []
    for _ in range(int(replicates)):
        draw = dataclasses.replace(problem, m_e=values + noise * rng.standard_normal(values.size))
        try:
            ratios = _replicate_ratios(draw, best, lo, hi, tolerance, fixed_scale)
        except (ValueError, FloatingPointError):  # a replicate the model cannot fit: left out, counted
            continue
        if ratios is None:
            continue
        for name, w in zip(problem.free, ratios[:-1]):
            stats[name].append(w)
        joint.append(ratios[-1])

    used = len(joint)
    return {"replicates": int(replicates), "used": used, "seed": CALIBRATION_SEED if seed is None else seed,
            "thresholds": {name: _order_thresholds(v, levels) for name, v in stats.items()},
            "joint": _order_thresholds(joint, levels),
            "mean": {name: float(np.mean(v)) if v else math.nan for name, v in stats.items()}}


def _order_thresholds(sample: Sequence[float], levels: Sequence[float]) -> dict[str, float]:
    """A Monte-Carlo test's thresholds from the replicates' 2 ln LR ``sample``: per level L ("68.3", "95"), the
    k-th smallest of the B values, k = ceil(L (B + 1)); a level that B is too small for is absent."""
    ordered, out = sorted(sample), {}
    for level in levels:
        k = math.ceil(level * (len(ordered) + 1) - 1e-9)
        if 1 <= k <= len(ordered):
            out[f"{100 * level:.3g}"] = float(ordered[k - 1])
    return out


def _replicate_ratios(draw: Problem, truth: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
                      tolerance: float, scale: float | None, only: int | None = None) -> list[float] | None:
    """2 ln LR at ``truth`` of one replicate campaign ``draw``, over the errors' scale (``scale``, or None: the
    replicate's own, for errors known up to a factor): per free parameter (the others re-minimised from
    ``truth``; ``only``: that parameter alone), then jointly; None where no start of the refit succeeded."""
    sol, _ = optimise(draw, [truth, *starts_of(draw, {}, lo, hi)], lo, hi, tolerance, [])
    if sol is None:
        return None
    at_truth = draw.chi2(truth)
    p = len(draw.free)
    held = []
    for i in range(p) if only is None else (only,):
        others = [j for j in range(p) if j != i]
        if not others:
            held.append(at_truth)
            continue
        theta, _ = _held_minimum(draw, truth, i, others, truth[others], lo, hi, tolerance)
        held.append(draw.chi2(theta))
    lowest = min(draw.chi2(sol.x), at_truth, *held)  # a held point below the refit's optimum: it stopped short
    scale = lr_scale(draw, sol.x, lowest) if scale is None else scale
    return [(c - lowest) / scale for c in (*held, at_truth)]


def data_seed(problem: Problem, seed: int | None) -> list[int]:
    """A seed for the tested thresholds' replicates that follows the data: the same points give the same
    replicates (a reply and its cache entry do not change), and different campaigns get independent ones, which
    the level of a Monte-Carlo test needs (one seed shared by every campaign would make every campaign's
    thresholds share one draw's error)."""
    digest = zlib.crc32(np.ascontiguousarray(problem.m_e).tobytes())
    digest = zlib.crc32(np.ascontiguousarray(problem.weight_error).tobytes(), digest)
    return [CALIBRATION_SEED if seed is None else seed, digest]


def lr_test_threshold(problem: Problem, theta0: NDArray[np.float64], i: int, lo: NDArray[np.float64],
                     hi: NDArray[np.float64], levels: Sequence[float], normals: NDArray[np.float64], tolerance: float,
                     scale: float) -> tuple[dict[str, float], int]:
    """Thresholds of the likelihood-ratio test of theta_i = theta0[i], calibrated where that hypothesis puts the
    other parameters: at ``theta0``, the constrained estimate (the others re-minimised with theta_i held).

    Each row of ``normals`` is one replicate campaign, the model at ``theta0`` plus the fit's errors (times the
    errors' ``scale``) times the row.  Each replicate is refitted as the fit was fitted (its starts and
    ``theta0``), and 2 ln LR of theta_i = theta0[i] is taken: chi^2 with theta_i held (the others
    re-minimised from ``theta0``) less the refit's minimum, over the errors' scale.  The threshold of a level L
    is the k-th smallest of the B values, k = ceil(L (B + 1)).  Where the law of 2 ln LR at the truth's
    theta_i depends on the other parameters only through their constrained estimate, the test holds its level
    k / (B + 1) at every theta_i, whatever B is (a Monte-Carlo test; 59 replicates: 41/60 = 68.3 %,
    57/60 = 95 %).  Unlike ``lr_calibration``, which draws every replicate at the optimum, this one draws them
    at the value tested, so the law it measures is the one at that value, also where it changes along a
    curved valley (OSL row 4 with single fills: chi2(1)'s 68.3 % quantile 1 against the law's 1.15).
    Returns ({level: threshold in units of the errors' scale}, replicates used); a level that the replicates
    used are too few for is absent."""
    values = problem.model(theta0, estimates=False).mass_apparent_g
    noise = problem.weight_error * math.sqrt(scale)
    fixed_scale = scale if problem.sigma is not None else None
    ratios = []
    for row in normals:
        draw = dataclasses.replace(problem, m_e=values + noise * row)
        try:
            one = _replicate_ratios(draw, theta0, lo, hi, tolerance, fixed_scale, only=i)
        except (ValueError, FloatingPointError):  # a replicate the model cannot fit: left out, counted
            continue
        if one is not None:
            ratios.append(one[0])
    return _order_thresholds(ratios, levels), len(ratios)


def lr_test_thresholds(problem: Problem, best: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
                      limits: Mapping[str, Mapping[str, tuple[float, float]]], levels: Sequence[float],
                      replicates: int, seed: int | None, tolerance: float,
                      only: Collection[tuple[str, str, int]] | None = None,
                      ) -> tuple[dict[str, dict[str, list[float | None]]], dict[str, dict[str, list[int]]]]:
    """The tested threshold (``lr_test_threshold``) at each end of each profile interval in ``limits``: per
    parameter and level, [at the low end, at the high end], in units of the errors' scale (None where an end
    was not found, too few replicates fitted, or the end is not in ``only``: (name, level key, 0 low / 1 high)),
    and the replicates used there.  Every end is tested with the same ``replicates`` rows of normals (drawn from
    ``data_seed``), so the thresholds change smoothly from end to end and between the passes of ``_tested``.
    Costs ``replicates`` refits and held fits per end measured: 4 ends per parameter over the two levels."""
    rng = np.random.default_rng(data_seed(problem, seed))
    normals = rng.standard_normal((int(replicates), problem.m_t.size))
    scale = lr_scale(problem, best, fast.chi2_of(problem)(best))
    p = len(problem.free)
    thresholds: dict[str, dict[str, list[float | None]]] = {}
    used: dict[str, dict[str, list[int]]] = {}
    for i, name in enumerate(problem.free):
        others = [j for j in range(p) if j != i]
        for level in levels:
            key = f"{100 * level:.3g}"
            pair: list[float | None] = [None, None]
            counts = [0, 0]
            for k, end in enumerate(limits.get(name, {}).get(key, (math.nan, math.nan))):
                if not math.isfinite(end) or (only is not None and (name, key, k) not in only):
                    continue
                theta = best.copy()
                theta[i] = end
                if others:  # the constrained estimate there, reached along a short path from the optimum
                    warm = best[others].copy()
                    for t in (0.5, 1.0):
                        theta[i] = best[i] + t * (end - best[i])
                        theta, _ = _held_minimum(problem, theta, i, others, warm, lo, hi, 1e-10)
                        warm = theta[others]
                found, counts[k] = lr_test_threshold(problem, theta, i, lo, hi, (level,), normals, tolerance, scale)
                pair[k] = found.get(key)
            thresholds.setdefault(name, {})[key] = pair
            used.setdefault(name, {})[key] = counts
    return thresholds, used


def profile(problem: Problem, best: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
            fit: FitResult, levels: Sequence[float], restart: bool = True,
            thresholds: Mapping[str, Mapping[str, Any]] | None = None,
            ) -> tuple[dict[str, dict[str, tuple[float, float]]], dict[str, dict[str, tuple[bool, bool]]], list[str]]:
    """Profile-likelihood intervals: for each free parameter theta_j the values where
    chi2_prof(theta_j) = min over the others of chi2 exceeds the minimum by the chi2(1) quantile of
    the level (1 at 68.3 %, 3.84 at 95 %).  With errors known only up to a common scale the
    threshold is multiplied by chi2_min / (N - p).  Unlike the linearised error this follows the
    curvature of the model (OSL's eta1-eta2 valley is bent).

    ``thresholds`` (from ``lr_calibration``): per parameter and level ("68.3", "95"), the rise to use
    instead of the chi2(1) quantile, in units of the errors' scale.

    Returns (intervals, at_bound, notes).  Where chi2_prof stays below the threshold all the way to a
    bound of the parameter (the empirical model's m_b >= 0 with m_b ~ 0), that limit is the bound and
    ``at_bound`` says so per (level, side): the interval is one-sided there.  A limit that cannot be
    found is NaN, with a note; the fit itself stands.  With ``restart``, a profile point below the minimum
    raises LowerMinimum."""
    p = len(problem.free)
    chi2_of = fast.chi2_of(problem)  # the table's where it serves the problem, as the minimum's was found
    chi2_min = chi2_of(best)
    scale = lr_scale(problem, best, chi2_min)
    out: dict[str, dict[str, tuple[float, float]]] = {}
    at_bound: dict[str, dict[str, tuple[bool, bool]]] = {}
    notes: list[str] = []
    for i, name in enumerate(problem.free):
        others = [j for j in range(p) if j != i]
        warm = {+1: best[others].copy(), -1: best[others].copy()}
        # The profile at the optimum is the minimum, by definition.  Evaluated afresh (brentq asks for its
        # bracket's inner end) it would be re-minimised from the warm start of the side's last, outer point;
        # where chi^2 over the others has more than one valley (the empirical model's m_b: the points on
        # either side of M_t = m_b) that can end in another valley, above the threshold, and the bracket
        # then shows no sign change.
        memo: dict[tuple[int, float], float] = {(-1, float(best[i])): 0.0, (+1, float(best[i])): 0.0}
        paths: dict[int, list[tuple[float, NDArray[np.float64]]]] = {
            -1: [(float(best[i]), best[others].copy())], +1: [(float(best[i]), best[others].copy())]}

        def prof(v: float, side: int, i: int = i, others: list[int] = others, warm: dict = warm,
                 memo: dict = memo, name: str = name, paths: dict = paths) -> float:
            v = float(v)
            if (side, v) in memo:  # brentq starts from the bracket the search just evaluated
                return memo[side, v]
            theta = best.copy()
            theta[i] = v
            chi2: float | None = None
            if others:  # the others re-minimised with theta_i held (on the table: its own minimiser)
                start = _predicted(paths[side], v, lo[others], hi[others])
                theta, chi2 = _held_minimum(problem, theta, i, others, warm[side] if start is None else start, lo, hi,
                                            1e-10)
                warm[side] = theta[others]
                paths[side].append((v, theta[others].copy()))
            memo[side, v] = (chi2_of(theta) if chi2 is None else chi2) - chi2_min
            _watch(theta, memo[side, v], name, restart, scale)
            return memo[side, v]

        step = length_scale(fit.stderr.get(name), float(best[i]), float(lo[i]), float(hi[i]))
        reach = {-1: step, +1: step}  # the distance to the previous level's limit on each side
        q_prev = {-1: scale, +1: scale}  # the linearised stderr carries the same error scale
        limits: dict[str, tuple[float, float]] = {}
        bounded: dict[str, tuple[bool, bool]] = {}
        for level in sorted(levels):
            ends, hit = [], []
            q_side = {}
            for side in (-1, +1):
                q = q_side[side] = threshold_of(thresholds, name, level, side) * scale
                # the signed root sqrt(chi2_prof - chi2_min) is nearly linear in the parameter, so the previous
                # limit scaled by sqrt(q / q_prev) (and 10 % more) usually brackets this one at the first try
                end, at, failure = _limit(functools.partial(prof, side=side), side, float(best[i]),
                                          float(lo[i] if side < 0 else hi[i]),
                                          best[i] + side * 1.1 * reach[side] * math.sqrt(q / q_prev[side]), q, step)
                ends.append(end)
                hit.append(at)
                if failure:
                    notes.append(f"{name}: the {100 * level:.3g} % profile limit on the {'low' if side < 0 else 'high'}"
                                 f" side was not found ({failure})")
            limits[f"{100 * level:.3g}"] = (ends[0], ends[1])
            bounded[f"{100 * level:.3g}"] = (hit[0], hit[1])
            reach = {-1: max(best[i] - ends[0], 1e-12) if math.isfinite(ends[0]) else step,
                     +1: max(ends[1] - best[i], 1e-12) if math.isfinite(ends[1]) else step}
            q_prev = q_side
        out[name] = limits
        at_bound[name] = bounded
        sides = sorted({s for b in bounded.values() for s, h in zip(("low", "high"), b) if h})
        if sides:
            levels_hit = [lv for lv, b in bounded.items() if any(b)]
            values = ", ".join(f"{name} = {lo[i] if s == 'low' else hi[i]:g}" for s in sides)
            notes.append(f"{name}: the profile interval ({' and '.join(f'{lv} %' for lv in levels_hit)}) reaches "
                         f"the bound {values}: one-sided there (the limit is the bound)")
    return out, at_bound, notes


def _limit(prof: Callable[[float], float], side: int, centre: float, bound: float, outer: float, q: float,
           step: float) -> tuple[float, bool, str]:
    """Where the profile ``prof`` (chi^2_prof - chi^2_min) rises to ``q`` on ``side`` (-1 low, +1 high).

    Doubles the distance from ``centre`` until ``prof`` exceeds ``q`` or the bound is reached, then finds
    the root of sqrt(prof) - sqrt(q) by Brent's method (near linear: a few steps).  Returns (limit, at
    the bound, failure): the bound itself where chi^2 does not rise enough before it (one-sided there),
    NaN and the reason where the root search failed."""
    from scipy.optimize import brentq

    inner = centre
    while (outer - bound) * side < 0 and prof(outer) < q:
        inner, outer = outer, centre + 2.0 * (outer - centre)
    if (outer - bound) * side >= 0:
        outer = bound
        if prof(bound) < q:  # chi2 does not rise enough before the bound: one-sided
            return bound, True, ""
    try:
        return float(brentq(lambda v: math.sqrt(max(prof(v), 0.0)) - math.sqrt(q), inner, outer, xtol=1e-4 * step,
                            maxiter=40)), False, ""
    except (ValueError, RuntimeError) as exc:  # no sign change or no convergence: say so, keep the fit
        return math.nan, False, str(exc)


def other_pieces(problem: Problem, best: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
                 fit: FitResult, limits: dict[str, dict[str, tuple[float, float]]],
                 at_bound: dict[str, dict[str, tuple[bool, bool]]], levels: Sequence[float], restart: bool,
                 tolerance: float, thresholds: Mapping[str, Mapping[str, Any]] | None = None,
                 ) -> tuple[dict[str, dict[str, tuple[float, float]]], dict[str, dict[str, tuple[bool, bool]]],
                            list[str]]:
    """The profile intervals widened to every piece of the likelihood region, where it has more than one.

    A profile follows the valley of its optimum, so where chi^2 has a second valley whose minimum lies
    within the threshold, the root search stops at the first piece's end and the interval leaves the other
    piece out: the 2D slab with 30 fills fits eta2 ~ -2 with eta1 ~ 1.07 as well as the truth's (0.55,
    1.03), and the served intervals held the truth in 1-9 of 100 campaigns where the likelihood-ratio set
    held it in 80-96.  So each of the model's starts that lies outside the box of the optimum's narrowest
    intervals is refitted locally.  A valley found there whose rise is below a level's threshold and that
    lies outside that level's interval is a second piece: the interval becomes the hull of both pieces (the
    other piece's own profile end, found outward), at least as wide as the region, and a note says so.  A
    valley below the optimum raises LowerMinimum (with ``restart``).  Costs one local fit per start outside
    the box, and a profile end per widened side."""
    p = len(problem.free)
    chi2_of = fast.chi2_of(problem)  # the table's where it serves the problem, as the minimum's was found
    chi2_min = chi2_of(best)
    scale = lr_scale(problem, best, chi2_min)
    narrowest = f"{100 * min(levels):.3g}"
    box = [limits.get(name, {}).get(narrowest, (math.nan, math.nan)) for name in problem.free]
    valleys: list[tuple[NDArray[np.float64], float]] = []
    for x0 in starts_of(problem, {}, lo, hi):
        if all(b[0] <= x0[j] <= b[1] for j, b in enumerate(box)):
            continue  # inside the optimum's region: its valley is the optimum's
        try:
            found, chi2 = _minimum(problem, x0, lo, hi, tolerance)
        except ValueError:
            continue
        rise = (chi2_of(found) if chi2 is None else chi2) - chi2_min
        _watch(found, rise, "another valley", restart, scale)
        if all(abs(found[j] - best[j]) <= AT_BOUND_SHARE * length_scale(fit.stderr.get(name), float(best[j]),
                                                                       float(lo[j]), float(hi[j]))
               for j, name in enumerate(problem.free)):
            continue  # the optimum itself
        valleys.append((found, max(rise, 0.0)))
    notes: list[str] = []
    out = {name: dict(v) for name, v in limits.items()}
    bounded = {name: dict(v) for name, v in at_bound.items()}
    for x, rise in valleys:
        where = ", ".join(f"{k} = {v:.4g}" for k, v in zip(problem.free, x))
        for i, name in enumerate(problem.free):
            others = [j for j in range(p) if j != i]
            step = length_scale(fit.stderr.get(name), float(x[i]), float(lo[i]), float(hi[i]))
            for level in sorted(levels):
                key = f"{100 * level:.3g}"
                low, high = out.get(name, {}).get(key, (math.nan, math.nan))
                if not (math.isfinite(low) and math.isfinite(high)) or low <= x[i] <= high:
                    continue
                side = 1 if x[i] > high else -1
                q = threshold_of(thresholds, name, level, side) * scale
                if not rise < q:
                    continue
                warm = x[others].copy()

                def prof(v: float, i: int = i, others: list[int] = others, warm: NDArray[np.float64] = warm,
                         x: NDArray[np.float64] = x, name: str = name) -> float:
                    theta = x.copy()
                    theta[i] = float(v)
                    chi2: float | None = None
                    if others:
                        theta, chi2 = _held_minimum(problem, theta, i, others, warm, lo, hi, 1e-10)
                        warm[:] = theta[others]
                    r = (chi2_of(theta) if chi2 is None else chi2) - chi2_min
                    _watch(theta, r, name, restart, scale)
                    return r

                end, hit, failure = _limit(prof, side, float(x[i]), float(lo[i] if side < 0 else hi[i]),
                                           float(x[i]) + side * 1.1 * step, q, step)
                if not math.isfinite(end):
                    end = float(x[i])  # the piece's own end not found: the hull reaches its valley at least
                out[name][key] = (min(low, end), high) if side < 0 else (low, max(high, end))
                flags = bounded.get(name, {}).get(key, (False, False))
                bounded.setdefault(name, {})[key] = (hit, flags[1]) if side < 0 else (flags[0], hit)
                notes.append(f"{name}: the {key} % likelihood region has a second piece, around another valley "
                             f"({where}; chi^2 {rise / scale:.2g} above the minimum): the interval given, "
                             f"{out[name][key][0]:.4g} to {out[name][key][1]:.4g}, is the hull of both pieces"
                             + (f" (the other piece's end was not found: {failure})" if failure else ""))
    return out, bounded, notes


def choose_intervals(problem: Problem, best: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
                     result: FitResult, profile_levels: Sequence[float], auto_profile_levels: Sequence[float],
                     restart: bool = True, calibration: int = 0, seed: int | None = None,
                     tolerance: float = 1e-8, lr_test_replicates: int = 0) -> FitResult:
    """``result`` with its linearisation check, and the profile intervals where asked for or (auto) where the
    check fails; ``interval_kind`` says which the fit vouches for, and the warnings say where neither can be.

    ``calibration`` > 0: where profiles are computed, their thresholds come from that many parametric
    bootstrap replicates (``lr_calibration``, drawn with ``seed``) instead of chi2(1); ``interval_kind`` is
    then "profile-calibrated" and ``lr_calibration`` holds the thresholds.  ``lr_test_replicates`` > 0 (and no
    calibration): where the check fails, the profiles are redrawn at thresholds tested at each end (``_tested``);
    ``interval_kind`` is then "profile-tested" and ``lr_tests`` holds the thresholds.
    May raise LowerMinimum (with ``restart``): the check or a profile found a chi^2 below the minimum."""
    if result.success and result.covariance is not None:
        ratios, trusted = linearity(problem, best, np.array(result.covariance), lo, hi, restart)
        result = dataclasses.replace(result, linearity=ratios, linearised_trusted=trusted)
    levels = tuple(profile_levels) or (tuple(auto_profile_levels) if result.linearised_trusted is False else ())
    if levels and result.success:
        cal = lr_calibration(problem, best, lo, hi, levels, calibration, seed, tolerance) if calibration > 0 else None
        limits, at_bound, notes = profile(problem, best, lo, hi, result, levels, restart,
                                          cal["thresholds"] if cal else None)
        tests = None
        if result.linearised_trusted is False:
            limits, at_bound, more = other_pieces(problem, best, lo, hi, result, limits, at_bound, levels, restart,
                                                  tolerance, cal["thresholds"] if cal else None)
            notes += more
            if lr_test_replicates > 0 and cal is None and fast.applies(problem) and not fast.covers(problem, best):
                notes.append("the profile intervals keep chi2(1)'s thresholds: the OSL table does not answer at "
                             "this optimum, and testing them would march every replicate's refit")
            elif lr_test_replicates > 0 and cal is None:
                limits, at_bound, notes, tests = _tested(problem, best, lo, hi, result, limits, levels, restart,
                                                         lr_test_replicates, seed, tolerance)
            notes += neither_notes(problem, best, lo, hi, result, limits)
        if cal is not None and cal["used"] < cal["replicates"]:
            notes.append(f"likelihood-ratio calibration: {cal['replicates'] - cal['used']} of {cal['replicates']} "
                         f"replicates could not be fitted and were left out")
        kind = "profile-calibrated" if cal else "profile-tested" if tests else "profile"
        return dataclasses.replace(result, profile=limits, profile_at_bound=at_bound, interval_kind=kind,
                                   lr_calibration=cal, lr_tests=tests, warnings=tuple(result.warnings) + tuple(notes))
    if result.linearised_trusted is False:
        worst = worst_linearity(result.linearity or {})
        notes = [f"the linearised errors are not reliable intervals here: chi^2 at the linearised 68/95 % limits "
                 f"rises by {worst} of what a quadratic gives (or a limit reaches a bound); profile-likelihood "
                 f"intervals were not requested"]
        return dataclasses.replace(result, warnings=(*result.warnings, *notes,
                                                     *neither_notes(problem, best, lo, hi, result, None)))
    return result


def _tested(problem: Problem, best: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
            result: FitResult, limits: dict[str, dict[str, tuple[float, float]]], levels: Sequence[float],
            restart: bool, replicates: int, seed: int | None, tolerance: float,
            ) -> tuple[dict[str, dict[str, tuple[float, float]]], dict[str, dict[str, tuple[bool, bool]]], list[str],
                       dict[str, Any]]:
    """The profile intervals ``limits`` (Wilks') redrawn at tested thresholds: the likelihood-ratio test inverted
    with its critical value calibrated at each end (``lr_test_thresholds``; the Neyman construction, with the
    other parameters at their constrained estimate).

    Each end wanted is where 2 ln LR(theta_i) = q(theta_i), with q measured where theta_i is tested.  Along
    OSL's valley q changes quickly (row 4, single fills: 0.615 at a Wilks end, 0.801 at the end drawn at
    0.615, an end 17 % of the interval's width too near), so each end is solved as a fixed point: q is
    measured at the Wilks end, the profile redrawn at it, q measured at the new end, and so on, the next
    threshold by the secant through the last two (threshold drawn at, threshold measured there), until the
    threshold measured at an end is within TEST_TOLERANCE of the one it was drawn at, at most TEST_PASSES
    measurements per end.  The same replicates serve every end and pass (``data_seed``), so q moves smoothly.
    Returns the limits, at-bound flags, the profile's notes and {"replicates", "seed", "thresholds": {name:
    {level: [low end, high end]}} (those the ends are drawn at), "measured" (the last measured at each end),
    "used": {name: {level: [replicates fitted at each end's last measurement]}}, "measurements", "open": the
    ends whose last threshold is not confirmed}."""
    key_level = {f"{100 * level:.3g}": level for level in levels}
    measured, used = lr_test_thresholds(problem, best, lo, hi, limits, levels, replicates, seed, tolerance)
    history: dict[tuple[str, str, int], list[tuple[float, float | None]]] = {
        (name, key, k): [(wilks_threshold(key_level[key]), q)]
        for name, per in measured.items() for key, pair in per.items() for k, q in enumerate(pair)}
    count = sum(q is not None for h in history.values() for _, q in h)
    where = {(name, key, k): limits.get(name, {}).get(key, (math.nan, math.nan))[k] for name, key, k in history}
    for attempt in range(TEST_PASSES):
        drawn = {end: _next_threshold(h) for end, h in history.items()}
        nested = _by_end(drawn)
        limits, at_bound, notes = profile(problem, best, lo, hi, result, levels, restart, nested)
        limits, at_bound, more = other_pieces(problem, best, lo, hi, result, limits, at_bound, levels, restart,
                                              tolerance, nested)
        open_ends = {end for end, h in history.items() if drawn[end] is not None and not _confirmed(*h[-1])}
        for end in list(open_ends):  # an end that did not move (one-sided at a bound): its threshold is known
            name, key, k = end
            if limits[name][key][k] == where[end]:
                history[end].append((float(drawn[end] or 0.0), history[end][-1][1]))
                open_ends.discard(end)
        if not open_ends or attempt == TEST_PASSES - 1:
            break
        again, used_again = lr_test_thresholds(problem, best, lo, hi, limits, levels, replicates, seed, tolerance,
                                               only=open_ends)
        for name, key, k in open_ends:
            q = again.get(name, {}).get(key, [None, None])[k]
            history[name, key, k].append((float(drawn[name, key, k] or 0.0), q))  # open: drawn is a number
            where[name, key, k] = limits[name][key][k]
            used[name][key][k] = used_again[name][key][k]
            count += q is not None
    last = _by_end({end: h[-1][1] for end, h in history.items()})
    short = sum(int(replicates) - u for per in used.values() for pair in per.values() for u in pair if u)
    if short:
        notes.append(f"tested intervals: {short} replicate refits (of {int(replicates)} per end) could not be "
                     f"fitted and were left out")
    if open_ends:
        notes.append(f"tested intervals: at {len(open_ends)} end(s) the threshold measured there was still more than "
                     f"{100 * TEST_TOLERANCE:g} % from the one drawn at after {TEST_PASSES} measurements")
    return limits, at_bound, notes + more, {"replicates": int(replicates), "seed": data_seed(problem, seed),
                                            "thresholds": nested, "measured": last, "used": used,
                                            "measurements": count, "open": len(open_ends)}


def _by_end(flat: Mapping[tuple[str, str, int], float | None]) -> dict[str, dict[str, list[float | None]]]:
    """Thresholds by (parameter, level key, 0 low / 1 high end) as ``profile`` takes them: {name: {key: [low,
    high]}}."""
    nested: dict[str, dict[str, list[float | None]]] = {}
    for (name, key, k), q in flat.items():
        nested.setdefault(name, {}).setdefault(key, [None, None])[k] = q
    return nested


def _confirmed(drawn_at: float, measured: float | None) -> bool:
    """Whether the threshold measured at an end agrees with the one the end was drawn at (TEST_TOLERANCE of it,
    of 1 at least); an end without a measurement keeps Wilks' and counts as confirmed."""
    return measured is None or abs(measured - drawn_at) <= TEST_TOLERANCE * max(drawn_at, 1.0)


def _next_threshold(history: Sequence[tuple[float, float | None]]) -> float | None:
    """The threshold to draw an end at next, from its (drawn at, measured there) pairs: the one drawn at where
    the last measurement confirmed it, the measured one after a single measurement, else the secant's root of
    measured - drawn through the last two pairs (kept within a factor 2 of what was measured)."""
    drawn_at, measured = history[-1]
    if measured is None:
        return None  # not measured (no end, or too few replicates): chi2(1)'s
    if _confirmed(drawn_at, measured) and len(history) > 1:
        return drawn_at
    u_a, m_a = history[-2] if len(history) > 1 else (drawn_at, None)
    if m_a is None:
        return measured
    g_a, g_b = m_a - u_a, measured - drawn_at
    if g_b == g_a:
        return measured
    root = drawn_at - g_b * (drawn_at - u_a) / (g_b - g_a)
    return min(max(root, 0.5 * min(m_a, measured)), 2.0 * max(m_a, measured))


def neither_notes(problem: Problem, best: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
                  result: FitResult, limits: Mapping[str, Mapping[str, tuple[float, float]]] | None) -> list[str]:
    """One warning per parameter for which neither interval can be vouched for, given that the linearisation
    check failed: its profile limit was not found (``limits``: the profile's, None when not computed), or
    its estimate sits at a bound, where the linearised error has no meaning (chi^2 is not a parabola around
    a point where its slope is not zero) and the profile's chi^2(1) threshold does not give the nominal
    level either (at a boundary the likelihood ratio follows a mixture, Self & Liang 1987).  At the bound
    means within AT_BOUND_SHARE of the parameter's linearised error, capped at SPAN_SHARE of the span between
    the bounds (``length_scale``; or within 1e-9 of the bound's size).  Where another parameter sits at its
    bound, the profile of this one starts along that bound, and its level is only approximate too (OSL row 4
    with single fills: eta2 at -3, where the eta1-eta2 valley runs on past the bound; eta1's 68 % profile
    interval then held the truth in half such campaigns).  The tested intervals (``_tested``) keep these
    warnings: the fits on the bound still cover less than their level at 68 % (57-60 % on row 4), though
    the row as a whole covers."""
    notes = []
    edges: dict[str, float] = {}
    for i, name in enumerate(problem.free):
        se = result.stderr.get(name)
        reach = (AT_BOUND_SHARE * length_scale(se, float(best[i]), float(lo[i]), float(hi[i]))
                 if se is not None and math.isfinite(se) else 1e-9 * max(abs(lo[i]), abs(hi[i]), 1.0))
        edge = next((b for b in (lo[i], hi[i]) if abs(best[i] - b) <= reach), None)
        if edge is not None:
            edges[name] = float(edge)
    for name in sorted(problem.free, key=lambda k: k not in edges):  # those at a bound first
        missing = limits is not None and any(not math.isfinite(v) for pair in limits.get(name, {}).values()
                                             for v in pair)
        others_at_bound = [f"{k} = {v:g}" for k, v in edges.items() if k != name]
        if name in edges:
            notes.append(f"neither interval of {name} can be vouched for: the estimate sits at its bound {name} = "
                         f"{edges[name]:g}, where the linearised error has no meaning and the profile interval "
                         f"is one-sided, with a level that is only approximate")
        elif others_at_bound:
            notes.append(f"neither interval of {name} can be vouched for: the estimate of "
                         f"{' and '.join(others_at_bound)} sits at its bound, so {name}'s profile runs along that "
                         f"bound and its level is only approximate (the linearised error has no meaning there)")
        elif missing:
            notes.append(f"neither interval of {name} can be vouched for: the linearisation check failed (chi^2 is "
                         f"not quadratic within the 95 % interval) and a profile limit of {name} was not found")
    return notes
