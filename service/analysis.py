"""Rows -> numbers -> models -> JSON-able dicts.  No HTTP and no database here.

Every numerical step is done by ``models`` (ensemble, fits, predictions, collapse, validity);
this module only selects runs, passes the rig constants and turns results into plain dicts
with units in their keys.  ``numerics`` is the one name through which the service reaches them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

import models
import models.table1  # a submodule: since models loads lazily (daq start-up), it is bound only when imported

from .errors import AnalysisInputError
from .repository import RunData

numerics: Any = models

DEFAULT_PHI_W_DEG = 22.0  # the paper's measured wall friction, used when runs do not record one
PAPER_ORDER = ("ife", "janssen", "osl", "empirical")


# Models too slow to refit on every landed run (the IFE characteristic field takes ~0.2 s per
# evaluation; the Coulomb-wall elastic column seconds per point); they are served when asked for by
# name (?models=ife_moc), not by default.  The elastic baseline fits from its table in well under 1 s.
ON_REQUEST_ONLY = ("ife_moc", "elastic_coulomb")


def available_models() -> tuple[str, ...]:
    """Return the model names the numerics provide, in the paper's order."""
    names = tuple(numerics.MODELS)
    return tuple(n for n in PAPER_ORDER if n in names) + tuple(n for n in names if n not in PAPER_ORDER)


def default_models() -> tuple[str, ...]:
    """Return the models fitted when none are named: all but the slow ones."""
    return tuple(n for n in available_models() if n not in ON_REQUEST_ONLY)


def parse_models(text: str | None) -> tuple[str, ...]:
    """Return the model names in a comma list (None = the defaults), or raise AnalysisInputError."""
    if text is None or not text.strip():
        return default_models()
    names = tuple(dict.fromkeys(n.strip().lower() for n in text.split(",") if n.strip()))
    unknown = [n for n in names if n not in numerics.MODELS]
    if unknown or not names:
        raise AnalysisInputError(
            f"models={text!r}: unknown model {', '.join(unknown) or '(none given)'}; "
            f"allowed: {', '.join(available_models())}")
    return names


@dataclass(frozen=True)
class Selection:
    """Which runs and which target: rho*, Q, and the grouping tolerances for M_t and for Q."""

    density_g_cm3: float
    overload_g: float = 0.0
    mass_tolerance_g: float = 0.5  # runs whose M_t agree within this are one point
    phi_w_deg: float | None = None  # None: from the runs, else the paper's 22 deg
    # Steps whose relaxation timed out did not reach the asymptotic M_e the protocol records;
    # they are left out (and counted) unless asked for.
    include_unrelaxed: bool = False
    overload_tolerance_g: float = 0.5  # runs whose Q is within this of the selected Q are used
    diameter_cm: float | None = None  # only runs from this tube (None: every tube, refused if they differ)
    rig: str | None = None  # only runs acquired on this rig profile (uploaded runs record none)


@dataclass(frozen=True)
class Rig:
    """The column the runs were acquired in and how it was chosen.

    Diameter (cm), wall friction angle (deg), internal friction angle (deg, None if unknown), and
    warnings where the runs disagree on phi_w or record none (then the paper's value is assumed)."""

    diameter_cm: float
    phi_w_deg: float
    phi_deg: float | None
    warnings: tuple[str, ...]

    def kwargs(self, density_g_cm3: float) -> dict[str, float]:
        """The column keywords of ``models.predict`` at this density (g/cm3)."""
        return {"density_g_cm3": density_g_cm3, "diameter_cm": self.diameter_cm, "phi_w_deg": self.phi_w_deg}


def in_tube(runs: Sequence[RunData], diameter_cm: float | None = None, rig: str | None = None) -> list[RunData]:
    """Return the runs from the tube of ``diameter_cm`` (cm) and the rig profile ``rig`` (None: any)."""
    return [r for r in runs
            if (diameter_cm is None or math.isclose(r.diameter_cm, diameter_cm, rel_tol=1e-9, abs_tol=1e-6))
            and (rig is None or r.rig == rig)]


def tubes(runs: Sequence[RunData]) -> list[dict]:
    """Return the tubes ``runs`` come from: per diameter (cm), the run count, the run ids and the rigs."""
    by_diameter: dict[float, list[RunData]] = {}
    for r in runs:
        by_diameter.setdefault(round(r.diameter_cm, 6), []).append(r)
    return [{"diameter_cm": d, "n_runs": len(rs), "run_ids": [r.run_id for r in rs],
             "rigs": sorted({r.rig for r in rs if r.rig is not None})}
            for d, rs in sorted(by_diameter.items())]


def one_tube(runs: Sequence[RunData]) -> None:
    """Raise AnalysisInputError naming each tube (runs and ids) and the filter, when ``runs`` mix tubes.

    An ensemble averages M_e at one M_t: columns of different diameter have different M_e at the
    same M_t (M_inf grows as D^3), so their mean describes no column at all."""
    found = tubes(runs)
    if len(found) <= 1:
        return
    parts = [f"diameter_cm={t['diameter_cm']:g}: {t['n_runs']} run(s) {_id_ranges(t['run_ids'])}"
             + (f" (rig {', '.join(t['rigs'])})" if t["rigs"] else "") for t in found]
    raise AnalysisInputError(
        f"the selected runs come from {len(found)} tubes, which cannot be averaged together: {'; '.join(parts)}. "
        f"Select one tube with the query parameter diameter_cm (e.g. diameter_cm={found[0]['diameter_cm']:g}) "
        "or rig=NAME (daq: --diameter, --rig)")


def _id_ranges(ids: Sequence[int]) -> str:
    """``[1-12, 15, 20-21]``: run ids as ranges, so 130 runs stay one readable line."""
    out: list[str] = []
    ordered = sorted(ids)
    start = prev = ordered[0] if ordered else 0
    for i in [*ordered[1:], None]:
        if i is not None and i == prev + 1:
            prev = i
            continue
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
        if i is not None:
            start = prev = i
    return f"[{', '.join(out)}]" if ordered else "[]"


def select_runs(runs: Sequence[RunData], sel: Selection) -> tuple[list[RunData], list[dict]]:
    """Return (runs at the selected overload, in the selected tube, and not excluded; excluded ones with reasons).

    Raises AnalysisInputError when the runs used come from more than one tube (``one_tube``)."""
    at_q = [r for r in in_tube(runs, sel.diameter_cm, sel.rig)
            if abs(r.overload_g - sel.overload_g) <= sel.overload_tolerance_g]
    used = [r for r in at_q if not r.excluded]
    excluded = [{"run_id": r.run_id, "reason": r.exclusion_reason or ""} for r in at_q if r.excluded]
    one_tube(used)
    return used, excluded


def rig_of(runs: Sequence[RunData], phi_w_override: float | None) -> Rig:
    """Return the rig constants shared by ``runs``; mixed tube diameters cannot be averaged (``one_tube``)."""
    one_tube(runs)
    diameters = sorted({round(r.diameter_cm, 6) for r in runs})
    diameter = diameters[0] if diameters else models.table1.DIAMETER_CM
    warnings: list[str] = []
    if phi_w_override is not None:
        phi_w = phi_w_override
    elif not runs:  # nothing selected: the caller says why; no run could have recorded anything
        phi_w = DEFAULT_PHI_W_DEG
    else:
        recorded = sorted({r.phi_w_deg for r in runs if r.phi_w_deg is not None})
        if len(recorded) > 1:
            warnings.append(f"runs record different phi_w_deg {recorded}; using their median")
        phi_w = float(np.median(recorded)) if recorded else DEFAULT_PHI_W_DEG
        if not recorded:
            warnings.append(f"no run records phi_w_deg; assumed the paper's {DEFAULT_PHI_W_DEG:g} deg")
    phis = sorted({r.phi_deg for r in runs if r.phi_deg is not None})
    return Rig(float(diameter), float(phi_w), float(np.median(phis)) if phis else None, tuple(warnings))


# The dispersion model borrows the groups at neighbouring densities (the same fills, counted once).
DISPERSION_DENSITY_OFFSETS_G_CM3 = (-0.02, -0.01, 0.0, 0.01, 0.02)
MIN_DISPERSION_GROUPS = 3  # a neighbouring density is used when it has this many groups of 2+ fills


def ensemble(runs: Sequence[RunData], sel: Selection) -> dict:
    """Return the ensemble at (rho*, Q): mean M_e, Delta, sem and n per M_t group, and the Delta and
    sem each point is weighted with (from the dispersion model for points with few fills)."""
    used, excluded = select_runs(runs, sel)
    curves = [_curve(r, sel.include_unrelaxed) for r in used]
    ens = _build(curves, sel, sel.density_g_cm3)
    model = dispersion_model(curves, sel)
    delta_used, from_model = numerics.point_errors([p.mass_apparent_g for p in ens.points],
                                                   [p.delta_g for p in ens.points], [p.n for p in ens.points], model)
    # a Delta taken from the model outside the M_e range it was fitted on is an extrapolation: flagged
    outside = model.extrapolated([p.mass_apparent_g for p in ens.points]) & from_model
    unrelaxed = sum(r.relaxed.count(False) for r in used)
    points = [{"mass_total_g": p.mass_total_g, "overload_g": p.overload_g, "mass_apparent_g": p.mass_apparent_g,
               "delta_g": p.delta_g, "sem_g": p.sem_g, "n": p.n, "run_ids": list(p.run_ids),
               "delta_used_g": float(d), "sem_used_g": float(d) / math.sqrt(p.n), "delta_from_model": bool(m),
               "delta_extrapolated": bool(x)}
              for p, d, m, x in zip(ens.points, delta_used, from_model, outside)]
    return clean({
        "density_g_cm3": sel.density_g_cm3, "overload_g": sel.overload_g,
        "mass_tolerance_g": sel.mass_tolerance_g, "overload_tolerance_g": sel.overload_tolerance_g,
        "dispersion": model.to_dict(), "n_runs_used": sum(p["n"] for p in points),
        "points": points, "skipped": [{"run_id": rid, "reason": why} for rid, why in ens.skipped],
        "excluded": excluded, "include_unrelaxed": sel.include_unrelaxed,
        "unrelaxed_steps": unrelaxed, "unrelaxed_steps_left_out": 0 if sel.include_unrelaxed else unrelaxed,
    })


def _build(curves: Sequence[Any], sel: Selection, density_g_cm3: float) -> Any:
    return numerics.build_ensemble(curves, density_g_cm3=density_g_cm3, mass_tolerance_g=sel.mass_tolerance_g,
                                   overload_tolerance_g=sel.overload_tolerance_g)


def dispersion_model(curves: Sequence[Any], sel: Selection) -> Any:
    """Fit Delta(M_e, rho) to the groups with two or more fills at rho* and its neighbours (same Q)."""
    cols: list[list[float]] = [[], [], [], []]
    for offset in DISPERSION_DENSITY_OFFSETS_G_CM3:
        rho = round(sel.density_g_cm3 + offset, 9)
        if rho <= 0:
            continue
        groups = [p for p in _build(curves, sel, rho).points if p.n >= 2]
        if offset != 0.0 and len(groups) < MIN_DISPERSION_GROUPS:
            continue  # a neighbour with too few groups would only add noise
        for p in groups:
            for col, v in zip(cols, (p.mass_apparent_g, p.delta_g, p.n, rho)):
                col.append(v)
    return numerics.fit_dispersion(*cols, reference_density_g_cm3=sel.density_g_cm3)


def curves_of(runs: Sequence[RunData], include_unrelaxed: bool = False) -> list[Any]:
    """Return the runs as ``models.RunCurve`` (relaxed steps only unless asked), for the numerics."""
    return [_curve(r, include_unrelaxed) for r in runs]


def _curve(run: RunData, include_unrelaxed: bool) -> Any:
    keep = [include_unrelaxed or ok for ok in run.relaxed]
    return numerics.RunCurve(run_id=run.run_id, mass_total_g=run.mass_total_g, overload_g=run.overload_g,
                             density_g_cm3=[d for d, k in zip(run.density_g_cm3, keep) if k],
                             mass_apparent_g=[m for m, k in zip(run.mass_apparent_g, keep) if k])


def fits(runs: Sequence[RunData], sel: Selection, model_names: Sequence[str], intervals: str = "auto") -> dict:
    """Return the ensemble at (rho*, Q), each model's fit to it, and the models compared.

    Each point is weighted by its standard error, Delta_used / sqrt(n), with Delta_used from the
    dispersion model for points with few fills (see ``models.dispersion``).  ``intervals``: "auto"
    (profile-likelihood intervals for the closed-form models and for every fit whose linearisation check
    fails, models.fitting.intervals.linearity), "linearised" (profiles for the closed-form models only) or
    "profile" (for every model with free parameters: OSL's cost seconds, see INTERVALS)."""
    if intervals not in INTERVALS:
        raise AnalysisInputError(f"intervals={intervals!r}: allowed {', '.join(INTERVALS)}")
    used, _ = select_runs(runs, sel)
    rig = rig_of(used, sel.phi_w_deg)
    ens = ensemble(runs, sel)
    pts = ens["points"]
    m_t, m_e, delta, sem = (np.array([p[k] for p in pts], float)
                            for k in ("mass_total_g", "mass_apparent_g", "delta_used_g", "sem_used_g"))
    results = [fit_one(name, m_t, m_e, delta, rig=rig, sel=sel, sem=sem, profile=intervals == "profile",
                       auto=intervals == "auto") for name in model_names]
    warnings = _selection_warnings(in_tube(runs, sel.diameter_cm, sel.rig), used, ens, sel) + list(rig.warnings)
    if ens["unrelaxed_steps_left_out"]:
        warnings.append(f"{ens['unrelaxed_steps_left_out']} step(s) whose relaxation timed out were left out "
                        "(include_unrelaxed=true to use them)")
    if intervals == "linearised" and _mostly_single_fills(pts) and any(
            r["model"] in LINEARISED_UNDERCOVER and r.get("success") for r in results):
        warnings.append("most points are single fills: OSL's linearised errors are not reliable intervals there "
                        "(in the coverage benchmark a nominal 95 % covered 86-99 % of the time); its profile "
                        "intervals cover: request /fits?intervals=profile, or the default intervals=auto")
    return clean({"density_g_cm3": sel.density_g_cm3, "overload_g": sel.overload_g,
                  "diameter_cm": rig.diameter_cm, "phi_w_deg": rig.phi_w_deg, "warnings": warnings,
                  "intervals": intervals, "ensemble": ens, "fits": results, "comparison": compare(results)})


# Models whose linearised errors do not cover with single fills (benchmarks/bench_coverage.py): the
# likelihood in (eta1, eta2) is a curved valley there, far from the Gaussian the Jacobian assumes.
LINEARISED_UNDERCOVER = ("osl",)


def _mostly_single_fills(points: Sequence[dict]) -> bool:
    return bool(points) and float(np.median([p["n"] for p in points])) < 2


def _selection_warnings(runs: Sequence[RunData], used: Sequence[RunData], ens: dict, sel: Selection) -> list[str]:
    """Say the real reason when there is nothing (or little) to fit."""
    out: list[str] = []
    if not used:
        others = sorted({round(r.overload_g, 3) for r in runs if not r.excluded})
        where = f"; the store has runs at Q = {', '.join(f'{q:g}' for q in others)} g" if others else ""
        out.append(f"no runs at Q = {sel.overload_g:g} g (overload_tolerance_g = {sel.overload_tolerance_g:g} g)"
                   + where)
    elif not ens["points"]:
        out.append(f"none of the {len(used)} run(s) at Q = {sel.overload_g:g} g brackets rho* = "
                   f"{sel.density_g_cm3:g} g/cm3 (see ensemble.skipped)")
    disp = ens["dispersion"]
    sparse = sum(1 for p in ens["points"] if p["delta_from_model"])
    if sparse and disp["available"]:
        out.append(f"{sparse} of {len(ens['points'])} point(s) take their Delta from the dispersion model "
                   f"(fewer than {disp['sparse_n']} fills, or the model more precise than their own spread)")
    outside = [p["mass_apparent_g"] for p in ens["points"] if p.get("delta_extrapolated")]
    if outside and disp.get("calibrated_mass_range_g"):
        out.append(extrapolation_warning(outside, disp["calibrated_mass_range_g"]))
    if any(p["n"] < 2 for p in ens["points"]) and not disp["available"]:
        out.append(f"single-fill points have no spread and no dispersion model to take one from "
                   f"({disp['message']}): their error bars are floored")
    return out


def extrapolation_warning(masses_g: Sequence[float], calibrated_g: Sequence[float]) -> str:
    """The warning for points whose Delta the dispersion model extrapolates (outside its groups' M_e)."""
    at = ", ".join(f"{m:.3g}" for m in sorted(masses_g))
    return (f"{len(masses_g)} point(s) at M_e = {at} g take their Delta from the dispersion model outside the "
            f"M_e range it was fitted on ({calibrated_g[0]:.3g}-{calibrated_g[1]:.3g} g): the model is "
            "extrapolating there, so their error bars are less certain (ensemble.points[].delta_extrapolated)")


def compare(results: Sequence[dict]) -> dict:
    """The models compared (AIC/BIC, the best by BIC, likelihood ratios of nested pairs): the numerics'
    comparison of the fit documents, as a dict."""
    return dict(numerics.compare_fits(results).to_dict())


# Profile-likelihood intervals are always served for the closed-form models (a profile costs ~100 model
# evaluations: milliseconds for these); for every model with free parameters on request
# (``intervals="profile"``, /fits?intervals=profile): OSL's take seconds
# (benchmarks/bench_profile_intervals.py), too slow to recompute on every landed run.
PROFILED = ("janssen", "empirical")
PROFILE_LEVELS = (0.6827, 0.95)
INTERVALS = ("auto", "linearised", "profile")
_Z = {"68": 1.0, "95": 1.959964}  # the linearised interval's half-width in stderr


def fit_one(name: str, m_t: np.ndarray, m_e: np.ndarray, delta: np.ndarray, *, rig: Rig, sel: Selection,
            sem: np.ndarray | None = None, profile: bool = False, auto: bool = False) -> dict:
    """Fit one model: weights 1/sem^2 (the paper's E reported with ``delta``), parameter errors from
    the points' standard errors ``sem`` when given; profile-likelihood intervals for PROFILED models, for
    every model when ``profile``, and with ``auto`` wherever the fit's linearisation check fails.  A fit
    that cannot run or fails is reported, never raised."""
    spec = numerics.MODELS[name]
    head = {"model": name, "version": spec.version, "description": spec.description}
    n_free = len(spec.default_free)
    if len(m_t) <= n_free or len(m_t) < 2:
        return {**head, "success": False, "n": len(m_t),
                "message": f"{len(m_t)} ensemble points at {sel.density_g_cm3:g} g/cm3 are not enough "
                           f"to fit {n_free} parameter(s)"}
    fixed = {"phi_deg": rig.phi_deg} if rig.phi_deg is not None and "phi_deg" in _param_names(spec) else None
    try:
        fit = numerics.fit_model(name, m_t, m_e, delta, overload_g=sel.overload_g, fixed=fixed, sigma_g=sem,
                                 profile_levels=PROFILE_LEVELS if profile or name in PROFILED else (),
                                 auto_profile_levels=PROFILE_LEVELS if auto else (),
                                 **rig.kwargs(sel.density_g_cm3))
    except ValueError as exc:  # the models reject this input (message names value and range)
        return {**head, "success": False, "n": len(m_t), "message": str(exc)}
    doc = {**head, **_fit_dict(fit, spec), **_validity(name, fit, m_t, rig, sel)}
    doc["converged"] = _converged_per_point(doc, m_t, rig, sel)
    return doc


def _param_names(spec: Any) -> tuple[str, ...]:
    return tuple(p.name for p in spec.params)


def _fit_dict(fit: Any, spec: Any) -> dict:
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
                  **_served_interval(fit, k, v)}
              for k, v in fit.params.items()}
    return {"success": bool(fit.success), "message": str(fit.message), "e": fit.e, "n": int(fit.n),
            "params": params, "m_inf_g": fit.m_inf_g, "derived": dict(fit.derived or {}),
            "residuals": list(fit.residuals), "model_values_g": list(fit.model_values_g),
            "delta_floor_g": fit.delta_floor_g, "all_converged": bool(fit.converged), "warnings": list(fit.warnings),
            "free": list(fit.free), "covariance": None if fit.covariance is None else [list(r) for r in fit.covariance],
            "error_model": fit.error_model, "chi2": fit.chi2, "minus_two_log_l": fit.minus_two_log_l,
            "aic": fit.aic, "bic": fit.bic, "n_params": fit.n_params,
            "interval": _interval_note(fit), "linearity": fit.linearity, "linearised_trusted": fit.linearised_trusted}


def _served_interval(fit: Any, name: str, value: float) -> dict:
    """The 68 / 95 % intervals the reply vouches for: the profile's where the fit has one, else value -+ z stderr."""
    prof = (fit.profile or {}).get(name)
    if prof is not None:
        return {"interval_68": list(prof["68.3"]), "interval_95": list(prof["95"]), "interval_kind": "profile"}
    se = (fit.stderr or {}).get(name)
    if se is None:
        return {"interval_68": None, "interval_95": None, "interval_kind": None}
    return {**{f"interval_{lv}": [value - z * se, value + z * se] for lv, z in _Z.items()},
            "interval_kind": "linearised"}


def _interval_note(fit: Any) -> str:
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
        return note + ("; profile_interval_68/95: profile-likelihood intervals (chi2 rise 1 and 3.84); a limit "
                       "flagged in profile_interval_68/95_at_bound is the parameter's bound (one-sided there); "
                       f"interval_68/95: the profile intervals{why}")
    if fit.free:
        trust = getattr(fit, "linearised_trusted", None)
        return note + ("; profile_interval_68/95: not computed (request /fits?intervals=profile); interval_68/95: "
                       "value -+ 1 and 1.96 stderr" + (", NOT reliable here (linearisation check failed)"
                                                       if trust is False else
                                                       " (linearisation check passed)" if trust else ""))
    return note


def _converged_per_point(doc: dict, m_t: np.ndarray, rig: Rig, sel: Selection) -> list[bool] | None:
    """Return, per ensemble point, whether the fitted model vouches for its value there."""
    if not doc.get("success") or not len(m_t):
        return None
    try:
        _, ok = curve(doc, {"density_g_cm3": sel.density_g_cm3, "diameter_cm": rig.diameter_cm,
                            "phi_w_deg": rig.phi_w_deg}, m_t, sel.overload_g)
    except ValueError:
        return None
    return [bool(c) for c in ok]


def _validity(name: str, fit: Any, m_t: np.ndarray, rig: Rig, sel: Selection) -> dict:
    """OSL-3D with eta2 > 0 is ill-posed past known depths: say where, never hide it."""
    if name != "osl" or not hasattr(numerics, "osl_validity") or "eta1" not in fit.params:
        return {"validity": None}
    try:
        v = numerics.osl_validity(fit.params["eta1"], fit.params["eta2"], **rig.kwargs(sel.density_g_cm3))
    except ValueError as exc:
        return {"validity": {"reason": str(exc)}}
    doc = {"singular_mass_total_g": list(v.singular_mass_total_g),
           "field_unbounded_from_mass_total_g": v.field_unbounded_from_mass_total_g,
           "undefined_from_mass_total_g": v.undefined_from_mass_total_g, "reason": v.reason,
           "points_beyond_field_bound": int(np.sum(m_t >= v.field_unbounded_from_mass_total_g))}
    return {"validity": doc}


def curve(fit: dict, rig_doc: dict, mass_total_g: np.ndarray, overload_g: float) -> tuple[np.ndarray, np.ndarray]:
    """Return (M_e, converged) of a fitted model along ``mass_total_g`` at ``overload_g``."""
    params = {k: p["value"] for k, p in fit["params"].items()}
    pred = numerics.predict(fit["model"], params, mass_total_g=mass_total_g, overload_g=overload_g,
                            density_g_cm3=rig_doc["density_g_cm3"], diameter_cm=rig_doc["diameter_cm"],
                            phi_w_deg=rig_doc["phi_w_deg"])
    return np.asarray(pred.mass_apparent_g, float), np.asarray(pred.converged, bool)


def clean(value: Any) -> Any:
    """Return ``value`` with numpy scalars made plain and non-finite floats made None (JSON-safe)."""
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.ndarray):
        return clean(value.tolist())
    return value


def campaign(runs: Sequence[RunData], mass_tolerance_g: float = 0.5) -> dict:
    """Return what the store holds: run counts, the overloads with data, the density span.

    ``suggested_density_g_cm3`` is the density bracketed by the most unexcluded Q = 0 runs
    (the page's default rho*).
    """
    live = [r for r in runs if not r.excluded and len(r.density_g_cm3) >= 2]
    found = tubes([r for r in runs if not r.excluded])
    overloads: list[float] = []
    for q in sorted(r.overload_g for r in live):
        if not overloads or q - overloads[-1] > mass_tolerance_g:
            overloads.append(q)
    spans = [(min(r.density_g_cm3), max(r.density_g_cm3)) for r in live]
    return clean({
        "n_runs": len(runs), "n_excluded": sum(r.excluded for r in runs), "n_usable": len(live),
        "overloads_g": overloads,
        "density_range_g_cm3": [min(s[0] for s in spans), max(s[1] for s in spans)] if spans else None,
        # across tubes no one density serves: each tube names its own, and the top level none
        "suggested_density_g_cm3": None if len(found) > 1 else _suggested(live, mass_tolerance_g),
        "tubes": [{**t, "suggested_density_g_cm3": _suggested(in_tube(live, t["diameter_cm"]), mass_tolerance_g)}
                  for t in found],
        "models": list(available_models()),
    })


def _suggested(live: Sequence[RunData], mass_tolerance_g: float) -> float | None:
    spans = [(min(r.density_g_cm3), max(r.density_g_cm3)) for r in live]
    return suggest_density([s for s, r in zip(spans, live) if r.overload_g <= mass_tolerance_g] or spans)


def suggest_density(spans: Sequence[tuple[float, float]]) -> float | None:
    """Return the density (to 0.001 g/cm3) inside the most spans; the middle one on ties."""
    if not spans:
        return None
    lo, hi = np.array(spans, float).T
    grid = np.round(np.linspace(lo.min(), hi.max(), 201), 3)
    counts = ((grid[:, None] >= lo[None, :]) & (grid[:, None] <= hi[None, :])).sum(axis=1)
    best = np.flatnonzero(counts == counts.max())
    return float(grid[best[len(best) // 2]])
