"""Each model fitted to the ensemble, and the fits compared: ``fits`` returns a ``FitsRead``.

Every numerical step is done by ``models`` (``fit_model``, ``predict``, ``osl_validity``); this
module passes the rig constants, says which interval each number is, and builds the typed result
(``service.schemas.results``) that the cache serialises and the client reads back: one type from
the model to the wire.  No HTTP and no database here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

import models
from models.fitting import CALIBRATION_REPLICATES, TEST_REPLICATES, FitResult
from models.registry import ModelSpec

from ..errors import AnalysisInputError
from ..repository import RunData
from ..schemas.results import (
    ComparisonRead,
    EnsembleRead,
    FitRead,
    FitsRead,
)
from .clean import clean
from .ensemble import ensemble
from .selection import Column, Rig, Selection, in_tube, rig_of, select_runs

PAPER_ORDER = ("ife", "janssen", "osl", "empirical")


# Models too slow to refit on every landed run (the IFE characteristic field takes ~0.2 s per
# evaluation; the Coulomb-wall elastic column seconds per point); they are served when asked for by
# name (?models=ife_moc), not by default.  The elastic baseline fits from its table in well under 1 s.
ON_REQUEST_ONLY = ("ife_moc", "elastic_coulomb")


def available_models() -> tuple[str, ...]:
    """Return the model names the numerics provide, in the paper's order."""
    names = tuple(models.MODELS)
    return tuple(n for n in PAPER_ORDER if n in names) + tuple(n for n in names if n not in PAPER_ORDER)


def default_models() -> tuple[str, ...]:
    """Return the models fitted when none are named: all but the slow ones."""
    return tuple(n for n in available_models() if n not in ON_REQUEST_ONLY)


def parse_models(text: str | None) -> tuple[str, ...]:
    """Return the model names in a comma list (None = the defaults), or raise AnalysisInputError."""
    if text is None or not text.strip():
        return default_models()
    names = tuple(dict.fromkeys(n.strip().lower() for n in text.split(",") if n.strip()))
    unknown = [n for n in names if n not in models.MODELS]
    if unknown or not names:
        raise AnalysisInputError(
            f"models={text!r}: unknown model {', '.join(unknown) or '(none given)'}; "
            f"allowed: {', '.join(available_models())}")
    return names


def fits(runs: Sequence[RunData], sel: Selection, model_names: Sequence[str], intervals: str = "auto") -> FitsRead:
    """Return the ensemble at (rho*, Q), each model's fit to it, and the models compared.

    Each point is weighted by its standard error, Delta_used / sqrt(n), with Delta_used from the
    dispersion model for points with few fills (see ``models.dispersion``).  ``intervals``: "auto"
    (profile-likelihood intervals for the closed-form models and for every fit whose linearisation check
    fails, models.fitting.intervals.linearity), "linearised" (profiles for the closed-form models only),
    "profile" (for every model with free parameters: OSL's cost seconds, see INTERVALS) or "calibrated"
    (every model's profiles at likelihood-ratio thresholds calibrated by CALIBRATION_REPLICATES parametric
    bootstrap replicates instead of chi2(1): OSL's cost tens of seconds per fit)."""
    if intervals not in INTERVALS:
        raise AnalysisInputError(f"intervals={intervals!r}: allowed {', '.join(INTERVALS)}")
    used, _ = select_runs(runs, sel)
    rig = rig_of(used, sel.phi_w_deg)
    ens = ensemble(runs, sel)
    pts = ens.points
    m_t, m_e, delta, sem = (np.array([getattr(p, k) for p in pts], float)
                            for k in ("mass_total_g", "mass_apparent_g", "delta_used_g", "sem_used_g"))
    tested = intervals == "auto" and _mostly_single_fills(pts)
    results = [fit_one(name, m_t, m_e, delta, rig=rig, sel=sel, sem=sem,
                       profile=intervals in ("profile", "calibrated"), auto=intervals == "auto",
                       calibrate=intervals == "calibrated", tested=tested) for name in model_names]
    warnings = _selection_warnings(in_tube(runs, sel.diameter_cm, sel.rig), used, ens, sel) + list(rig.warnings)
    if ens.unrelaxed_steps_left_out:
        warnings.append(f"{ens.unrelaxed_steps_left_out} step(s) whose relaxation timed out were left out "
                        "(include_unrelaxed=true to use them)")
    if intervals == "linearised" and _mostly_single_fills(pts) and any(
            r.model in LINEARISED_UNDERCOVER and r.success for r in results):
        warnings.append("most points are single fills: OSL's linearised errors are not reliable intervals there "
                        "(in the coverage benchmark a nominal 95 % covered 86-99 % of the time); the default "
                        "intervals=auto serves its tested profile intervals, which cover")
    return FitsRead(density_g_cm3=sel.density_g_cm3, overload_g=sel.overload_g, diameter_cm=rig.diameter_cm,
                    phi_w_deg=rig.phi_w_deg, warnings=warnings, intervals=intervals, ensemble=ens, fits=results,
                    comparison=compare(results))


# Models whose linearised errors do not cover with single fills (benchmarks/bench_coverage.py): the
# likelihood in (eta1, eta2) is a curved valley there, far from the Gaussian the Jacobian assumes.
LINEARISED_UNDERCOVER = ("osl",)


def _mostly_single_fills(points: Sequence) -> bool:
    return bool(points) and float(np.median([p.n for p in points])) < 2


def _selection_warnings(runs: Sequence[RunData], used: Sequence[RunData], ens: EnsembleRead,
                        sel: Selection) -> list[str]:
    """Say the real reason when there is nothing (or little) to fit."""
    out: list[str] = []
    if not used:
        others = sorted({round(r.overload_g, 3) for r in runs if not r.excluded})
        where = f"; the store has runs at Q = {', '.join(f'{q:g}' for q in others)} g" if others else ""
        out.append(f"no runs at Q = {sel.overload_g:g} g (overload_tolerance_g = {sel.overload_tolerance_g:g} g)"
                   + where)
    elif not ens.points:
        out.append(f"none of the {len(used)} run(s) at Q = {sel.overload_g:g} g brackets rho* = "
                   f"{sel.density_g_cm3:g} g/cm3 (see ensemble.skipped)")
    disp = ens.dispersion
    assert disp is not None  # ensemble() always fits one (available or not)
    sparse = sum(1 for p in ens.points if p.delta_from_model)
    if sparse and disp.available:
        out.append(f"{sparse} of {len(ens.points)} point(s) take their Delta from the dispersion model "
                   f"(fewer than {disp.sparse_n} fills, or the model more precise than their own spread)")
    outside = [p.mass_apparent_g for p in ens.points if p.delta_extrapolated]
    if outside and disp.calibrated_mass_range_g:
        out.append(extrapolation_warning(outside, disp.calibrated_mass_range_g))
    if any(p.n < 2 for p in ens.points) and not disp.available:
        out.append(f"single-fill points have no spread and no dispersion model to take one from "
                   f"({disp.message}): their error bars are floored")
    return out


def extrapolation_warning(masses_g: Sequence[float], calibrated_g: Sequence[float]) -> str:
    """The warning for points whose Delta the dispersion model extrapolates (outside its groups' M_e)."""
    at = ", ".join(f"{m:.3g}" for m in sorted(masses_g))
    return (f"{len(masses_g)} point(s) at M_e = {at} g take their Delta from the dispersion model outside the "
            f"M_e range it was fitted on ({calibrated_g[0]:.3g}-{calibrated_g[1]:.3g} g): the model is "
            "extrapolating there, so their error bars are less certain (ensemble.points[].delta_extrapolated)")


def compare(results: Sequence[FitRead]) -> ComparisonRead:
    """The models compared (AIC/BIC, the best by BIC, likelihood ratios of nested pairs): the models'
    own comparison (``models.compare_fits``) of the served fits, in its wire type."""
    comparison = models.compare_fits([fit.model_dump() for fit in results])
    return ComparisonRead.model_validate(comparison.to_dict())


# Profile-likelihood intervals are always served for the closed-form models (a profile costs ~100 model
# evaluations: milliseconds for these); for every model with free parameters on request
# (``intervals="profile"``, /fits?intervals=profile): OSL's take seconds
# (benchmarks/bench_profile_intervals.py), too slow to recompute on every landed run.
PROFILED = ("janssen", "empirical")
PROFILE_LEVELS = (0.6827, 0.95)
# Models whose default (intervals=auto) profile intervals are tested where the linearisation check fails and
# most points are single fills: their thresholds drawn at each end by TEST_REPLICATES parametric-bootstrap
# replicates instead of chi2(1) (models.fitting.intervals._tested).  OSL, where the coverage benchmark found
# Wilks' level failing with single fills (row 4: 63-65 % at 68 %) and a refit on the table costs milliseconds.
# Not with repeated fills: 30-fill means cover with Wilks' thresholds, and their check fails too (the demo's
# campaign), where testing would cost 10-30 s per fit.  Not the elastic table: its refits cost about 0.2 s (a
# minute for its four ends), and its Wilks intervals cover.
TESTED = ("osl",)
INTERVALS = ("auto", "linearised", "profile", "calibrated")
# ?intervals=calibrated: the profiles' likelihood-ratio thresholds from CALIBRATION_REPLICATES (59) parametric-
# bootstrap replicates per fit (the 41st and 57th smallest: exactly 68.3 % and 95 % where the law of 2 ln LR at
# the fit is the law at the truth; models.fitting.intervals.lr_calibration), drawn with a fixed seed (cacheable)
_Z = {"68": 1.0, "95": 1.959964}  # the linearised interval's half-width in stderr


def fit_one(name: str, m_t: np.ndarray, m_e: np.ndarray, delta: np.ndarray, *, rig: Rig, sel: Selection,
            sem: np.ndarray | None = None, profile: bool = False, auto: bool = False,
            calibrate: bool = False, tested: bool = False) -> FitRead:
    """Fit one model: weights 1/sem^2 (the paper's E reported with ``delta``), parameter errors from
    the points' standard errors ``sem`` when given; profile-likelihood intervals for PROFILED models, for
    every model when ``profile``, and with ``auto`` wherever the fit's linearisation check fails; with
    ``calibrate`` their thresholds come from a parametric bootstrap (CALIBRATION_REPLICATES); with ``tested``
    (and ``auto``), a TESTED model's profiles where the check fails are tested at each end (TEST_REPLICATES).  A fit
    that cannot run or fails is reported, never raised."""
    spec = models.MODELS[name]
    head = {"model": name, "version": spec.version, "description": spec.description}
    n_free = len(spec.default_free)
    if len(m_t) <= n_free or len(m_t) < 2:
        return FitRead(model=name, version=spec.version, description=spec.description, success=False, n=len(m_t),
                       message=f"{len(m_t)} ensemble points at {sel.density_g_cm3:g} g/cm3 are not enough "
                               f"to fit {n_free} parameter(s)")
    fixed = {"phi_deg": rig.phi_deg} if rig.phi_deg is not None and "phi_deg" in _param_names(spec) else None
    try:
        fit = models.fit_model(name, m_t, m_e, delta, overload_g=sel.overload_g, fixed=fixed, sigma_g=sem,
                               profile_levels=PROFILE_LEVELS if profile or name in PROFILED else (),
                               auto_profile_levels=PROFILE_LEVELS if auto else (),
                               calibration=CALIBRATION_REPLICATES if calibrate else 0,
                               lr_test_replicates=TEST_REPLICATES if tested and auto and name in TESTED else 0,
                               **rig.kwargs(sel.density_g_cm3))
    except ValueError as exc:  # the models reject this input (message names value and range)
        return FitRead(model=name, version=spec.version, description=spec.description, success=False, n=len(m_t),
                       message=str(exc))
    # The one conversion from the models' FitResult to the service's FitRead: numpy to plain numbers,
    # non-finite to None (clean), then the typed result, checked against its declaration here.
    doc = clean({**head, **_fit_dict(fit, spec), **_validity(name, fit, m_t, rig, sel)})
    doc["converged"] = _converged_per_point(fit, m_t, rig, sel)
    return FitRead.model_validate(doc)


def _param_names(spec: ModelSpec) -> tuple[str, ...]:
    return tuple(p.name for p in spec.params)


def _fit_dict(fit: FitResult, spec: ModelSpec) -> dict:
    units = {p.name: p.unit for p in spec.params}
    boot = fit.bootstrap_stderr or {}
    prof = fit.profile or {}
    at_bound = fit.profile_at_bound or {}
    params = {k: {"value": v, "stderr": (fit.stderr or {}).get(k), "bootstrap_stderr": boot.get(k),
                  "unit": units.get(k, ""), "fixed": k in fit.fixed,
                  "profile_interval_68": list(prof[k]["68.3"]) if k in prof else None,
                  "profile_interval_95": list(prof[k]["95"]) if k in prof else None,
                  "profile_interval_68_at_bound": list(at_bound[k]["68.3"]) if k in at_bound else None,
                  "profile_interval_95_at_bound": list(at_bound[k]["95"]) if k in at_bound else None,
                  **_served_interval(fit, k, v), **_thresholds(fit, k)}
              for k, v in fit.params.items()}
    return {"success": bool(fit.success), "message": str(fit.message), "e": fit.e, "n": int(fit.n),
            "params": params, "m_inf_g": fit.m_inf_g, "derived": dict(fit.derived or {}),
            "residuals": list(fit.residuals), "model_values_g": list(fit.model_values_g),
            "delta_floor_g": fit.delta_floor_g, "all_converged": bool(fit.converged), "warnings": list(fit.warnings),
            "free": list(fit.free), "covariance": None if fit.covariance is None else [list(r) for r in fit.covariance],
            "error_model": fit.error_model, "chi2": fit.chi2, "minus_two_log_l": fit.minus_two_log_l,
            "aic": fit.aic, "bic": fit.bic, "n_params": fit.n_params,
            "interval": _interval_note(fit), "linearity": fit.linearity, "linearised_trusted": fit.linearised_trusted}


def _thresholds(fit: FitResult, name: str) -> dict:
    """The rise of chi^2 (over the errors' scale) at which the profile interval of ``name`` was drawn: 1 and
    3.84 (Wilks' chi2(1)), or the calibrated thresholds; null where the parameter has no profile."""
    if name not in (fit.profile or {}):
        return {"lr_threshold_68": None, "lr_threshold_95": None, "lr_threshold_68_ends": None,
                "lr_threshold_95_ends": None}
    tested = ((fit.lr_tests or {}).get("thresholds") or {}).get(name)
    if tested is not None:  # one threshold per end: the scalar only where both ends share it
        ends = {lv: [q if q is not None else w for q in tested.get(lv, [None, None])]
                for lv, w in (("68.3", 1.0), ("95", 3.841459))}
        return {"lr_threshold_68": None, "lr_threshold_95": None, "lr_threshold_68_ends": ends["68.3"],
                "lr_threshold_95_ends": ends["95"]}
    calibrated = ((fit.lr_calibration or {}).get("thresholds") or {}).get(name, {})
    q68, q95 = calibrated.get("68.3", 1.0), calibrated.get("95", 3.841459)
    return {"lr_threshold_68": q68, "lr_threshold_95": q95, "lr_threshold_68_ends": [q68, q68],
            "lr_threshold_95_ends": [q95, q95]}


def _served_interval(fit: FitResult, name: str, value: float) -> dict:
    """The 68 / 95 % intervals the reply vouches for: the profile's where the fit has one, else value -+ z stderr;
    ``interval_kind`` "profile", "profile-calibrated" or "linearised"."""
    prof = (fit.profile or {}).get(name)
    if prof is not None:
        return {"interval_68": list(prof["68.3"]), "interval_95": list(prof["95"]), "interval_kind": fit.interval_kind}
    se = (fit.stderr or {}).get(name)
    if se is None:
        return {"interval_68": None, "interval_95": None, "interval_kind": None}
    return {**{f"interval_{lv}": [value - z * se, value + z * se] for lv, z in _Z.items()},
            "interval_kind": "linearised"}


def _interval_note(fit: FitResult) -> str:
    """Which interval each number of a fit's parameters is."""
    if fit.error_model == "sigma":
        note = ("stderr: linearised 1-sigma (68 %) from the Jacobian and the points' standard errors "
                "(sem = Delta_used / sqrt(n)); scaled by sqrt(chi2/dof) only where the model does not fit "
                "(chi-square p < 0.01, see warnings)")
    else:
        note = "stderr: linearised 1-sigma from the Jacobian, scaled by the reduced chi-square"
    how = getattr(fit, "jacobian", None)
    if how and "resolution" in how:
        note += f"; Jacobian by central differences at solver resolution {how['resolution']}"
    if fit.profile:
        why = (" because the linearisation check failed (linearised_trusted false: chi2 is not quadratic "
               "within the 95 % interval)" if getattr(fit, "linearised_trusted", None) is False else "")
        cal = getattr(fit, "lr_calibration", None)
        tests = getattr(fit, "lr_tests", None)
        rise = "chi2 rise 1 and 3.84"
        if cal:
            rise = (f"chi2 rise lr_threshold_68/95, calibrated by {cal['used']} parametric-bootstrap replicates at "
                    "the fit instead of chi2(1)'s 1 and 3.84")
        elif tests:
            rise = (f"tested: chi2 rise lr_threshold_68/95_ends at the low and high end, each the critical value of "
                    f"the likelihood-ratio test there from {tests['replicates']} parametric-bootstrap replicates drawn "
                    "at that end (the other parameters re-minimised), instead of chi2(1)'s 1 and 3.84")
        return note + (f"; profile_interval_68/95: profile-likelihood intervals ({rise}); a limit "
                       "flagged in profile_interval_68/95_at_bound is the parameter's bound (one-sided there); "
                       f"interval_68/95: the profile intervals{why}")
    if fit.free:
        trust = getattr(fit, "linearised_trusted", None)
        return note + ("; profile_interval_68/95: not computed (request /fits?intervals=profile); interval_68/95: "
                       "value -+ 1 and 1.96 stderr" + (", NOT reliable here (linearisation check failed)"
                                                       if trust is False else
                                                       " (linearisation check passed)" if trust else ""))
    return note


def _converged_per_point(fit: FitResult, m_t: np.ndarray, rig: Rig, sel: Selection) -> list[bool] | None:
    """Return, per ensemble point, whether the fitted model vouches for its value there."""
    if not fit.success or not len(m_t):
        return None
    try:
        _, ok = curve(fit.model, dict(fit.params), rig.kwargs(sel.density_g_cm3), m_t, sel.overload_g)
    except ValueError:
        return None
    return [bool(c) for c in ok]


def _validity(name: str, fit: FitResult, m_t: np.ndarray, rig: Rig, sel: Selection) -> dict:
    """OSL-3D with eta2 > 0 is ill-posed past known depths: say where, never hide it."""
    if name != "osl" or "eta1" not in fit.params:
        return {"validity": None}
    try:
        v = models.osl_validity(fit.params["eta1"], fit.params["eta2"], **rig.kwargs(sel.density_g_cm3))
    except ValueError as exc:
        return {"validity": {"reason": str(exc)}}
    doc = {"singular_mass_total_g": list(v.singular_mass_total_g),
           "field_unbounded_from_mass_total_g": v.field_unbounded_from_mass_total_g,
           "undefined_from_mass_total_g": v.undefined_from_mass_total_g, "reason": v.reason,
           "points_beyond_field_bound": int(np.sum(m_t >= v.field_unbounded_from_mass_total_g))}
    return {"validity": doc}


def fitted_params(fit: FitRead) -> dict[str, float]:
    """The fitted parameter values of ``fit`` by name (what ``curve`` takes)."""
    return {k: float("nan") if p.value is None else p.value for k, p in (fit.params or {}).items()}


def curve(model: str, params: Mapping[str, float], column: Column, mass_total_g: np.ndarray,
          overload_g: float) -> tuple[np.ndarray, np.ndarray]:
    """Return (M_e, converged) of ``model`` with ``params`` along ``mass_total_g`` at ``overload_g``.

    ``column``: ``density_g_cm3``, ``diameter_cm`` and ``phi_w_deg`` (as ``Rig.kwargs``)."""
    pred = models.predict(model, dict(params), mass_total_g=mass_total_g, overload_g=overload_g,
                          density_g_cm3=column["density_g_cm3"], diameter_cm=column["diameter_cm"],
                          phi_w_deg=column["phi_w_deg"])
    return np.asarray(pred.mass_apparent_g, float), np.asarray(pred.converged, bool)
