"""Campaign reports for people: a Table-1-like summary, the lab-time table, the paper's figures.

Used by ``daq demo`` after a campaign (and usable on any run store): every number comes from
``analysis`` / ``models`` exactly as the REST API serves it; this module only chooses target
densities, formats text and writes figure files.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from models.planning import accuracy_vs_fills

from . import analysis, plots
from .repository import RunData
from .schemas.results import FitRead, FitsRead

PAPER_DENSITIES_G_CM3 = (1.51, 1.53, 1.56, 1.59)
LABELS = {"ife": "IFE", "janssen": "Janssen", "osl": "OSL", "empirical": "empirical", "elastic": "elastic"}
PULLED = ("osl", "elastic")  # models whose fit is compared with the simulator's truth when it is that model


def bracketing_fraction(runs: Sequence[RunData], density_g_cm3: float) -> float:
    """Return the share of runs whose steps bracket ``density_g_cm3`` (so they enter its ensemble)."""
    if not runs:
        return 0.0
    hits = sum(1 for r in runs if r.density_g_cm3 and min(r.density_g_cm3) <= density_g_cm3 <= max(r.density_g_cm3))
    return hits / len(runs)


def choose_densities(runs: Sequence[RunData], candidates: Sequence[float] = PAPER_DENSITIES_G_CM3,
                     min_fraction: float = 0.95) -> tuple[list[float], list[str]]:
    """Return the candidate densities that at least ``min_fraction`` of the runs bracket, and notes.

    Near the edge of the density range only the fills whose (noisy) densities happen to reach the
    target enter its ensemble: a selection bias, so edge densities are left out rather than used.
    """
    chosen, notes = [], []
    for rho in candidates:
        share = bracketing_fraction(runs, rho)
        if share >= min_fraction:
            chosen.append(rho)
        else:
            notes.append(f"{rho:.2f} g/cm3 left out: only {share:.0%} of the fills' steps bracket it")
    return chosen, notes


def summary(runs: Sequence[RunData], density_g_cm3: float,
            truth: dict[str, Any] | None = None) -> tuple[str, FitsRead]:
    """Return the Table-1-like text block for one target density and the fits behind it."""
    doc = analysis.fits(runs, analysis.Selection(density_g_cm3), analysis.default_models())
    ens = doc.ensemble
    head = (f"rho* = {density_g_cm3:.3f} g/cm3: {len(ens.points)} poured masses, {ens.n_runs_used} fills "
            f"(phi_w {doc.phi_w_deg:g} deg)")
    if truth:
        params = ", ".join(f"{k} {v:.3f}" for k, v in truth["params"].items())
        head += f"; simulated truth: {truth['model'].upper()} {params}, M_inf {truth['m_inf_g']:.1f} g"
    lines = [head, f"  {'model':<10} {'E':>6} {'k':>2} {'BIC':>8}  parameters"]
    for fit in doc.fits:
        bic = f"{fit.bic:.1f}" if fit.success and fit.bic is not None else "-"
        n_params = "-" if fit.n_params is None else fit.n_params
        lines.append(f"  {LABELS.get(fit.model, fit.model):<10} {_e(fit):>6} {n_params:>2} "
                     f"{bic:>8}  {_params_text(fit, truth, _chi2_at_truth(fit, truth, doc))}")
    if doc.comparison is not None:
        lines += [f"  {s}" for s in doc.comparison.statements]
        lines += [f"  {t.statement}" for t in doc.comparison.nested]
    sparse = sum(1 for p in ens.points if p.delta_from_model)
    if sparse and ens.dispersion is not None:
        lines.append(f"  {sparse} of {len(ens.points)} point(s) weighted by the dispersion model's Delta (fewer "
                     f"than {ens.dispersion.sparse_n} fills, or the model more precise than their own spread)")
    bare = sum(1 for p in ens.points if not (p.sem_used_g or 0.0) > 0.0)
    if bare:
        lines.append(f"  {bare} of {len(ens.points)} point(s) without a spread of their own (a single fill) and no "
                     "dispersion model to take one from: no error bar, weighted with the fits' error floor")
    outside = [p.mass_apparent_g for p in ens.points if p.delta_extrapolated]
    if outside and ens.dispersion is not None and ens.dispersion.calibrated_mass_range_g:
        lines.append(f"  {analysis.extrapolation_warning(outside, ens.dispersion.calibrated_mass_range_g)}")
    return "\n".join(lines), doc


def _e(fit: FitRead) -> str:
    return f"{fit.e:.2f}" if fit.success and fit.e is not None else "-"


def _chi2_at_truth(fit: FitRead, truth: dict[str, Any] | None, doc: FitsRead) -> float | None:
    """chi^2 of the truth's curve on the fit's points and errors (sem_used), for the likelihood-ratio test."""
    if not truth or truth.get("model") != fit.model or not fit.success or fit.chi2 is None:
        return None
    pts = doc.ensemble.points
    params = {k: truth["params"].get(k, v) for k, v in analysis.fitted_params(fit).items()}
    m_t = np.array([p.mass_total_g for p in pts], float)
    try:
        values, _ = analysis.curve(fit.model, params, {"density_g_cm3": doc.density_g_cm3,
                                                       "diameter_cm": doc.diameter_cm, "phi_w_deg": doc.phi_w_deg},
                                   m_t, doc.overload_g)
    except ValueError:
        return None
    m_e = np.array([p.mass_apparent_g for p in pts], float)
    sem = fit_errors_g(pts, fit.delta_floor_g)
    return None if sem is None else float(np.sum(((m_e - values) / sem) ** 2))


def fit_errors_g(points: Sequence[Any], delta_floor_g: float | None) -> np.ndarray | None:
    """The standard errors a fit weighed the ensemble's points with: ``sem_used_g``, raised as the fit raises them.

    A single-fill point without a dispersion model to take a spread from has sem_used 0 (no error bar);
    the fit (models.fitting) keeps every sem above its Delta floor times the points' median sem / Delta,
    and so does this, so that the truth's chi^2 is on the fit's weights.  None where no point has an
    error (the fit then scales its errors by the reduced chi-square instead)."""
    sem = np.array([p.sem_used_g or 0.0 for p in points], float)
    delta = np.array([p.delta_used_g or 0.0 for p in points], float)
    usable = (sem > 0) & (delta > 0)
    if not usable.any():
        return None
    if delta_floor_g is None:
        return sem if usable.all() else None
    return np.maximum(sem, float(np.median(sem[usable] / delta[usable])) * delta_floor_g)


def _params_text(fit: FitRead, truth: dict[str, Any] | None, chi2_truth: float | None = None) -> str:
    if not fit.success:
        return f"fit failed: {fit.message}"
    parts = []
    for name, p in (fit.params or {}).items():
        unit = {"deg": " deg", "g": " g"}.get(p.unit, "")
        short = name.removesuffix("_g").removesuffix("_deg")
        if p.fixed or p.stderr is None:
            parts.append(f"{short} {p.value:.4g}{unit}" + (" (fixed)" if p.fixed else ""))
        elif (fit.linearised_trusted is False and p.interval_kind in ("profile", "profile-calibrated", "profile-tested")
              and p.interval_95 and None not in p.interval_95):
            # where stderr cannot be trusted, the interval the fit vouches for: the profile's (asymmetric; a
            # limit at the parameter's bound is one-sided)
            ends = [f"{v:.3g}" + (" (bound)" if hit else "")
                    for v, hit in zip(p.interval_95, p.profile_interval_95_at_bound or (False, False))]
            kind = {"profile-calibrated": "profile, calibrated", "profile-tested": "profile, tested"}.get(
                p.interval_kind, "profile")
            parts.append(f"{short} {p.value:.4g} (95 % {ends[0]} to {ends[1]}{unit}, {kind})")
        else:
            parts.append(f"{short} {p.value:.4g} +- {p.stderr:.2g}{unit}")
    derived = fit.derived or {}
    if fit.model == "janssen" and "k" in derived:
        parts.append(f"K {derived['k']:.3f}")
    if fit.model in ("osl", "ife", "empirical") and fit.m_inf_g:
        parts.append(f"M_inf {fit.m_inf_g:.1f} g")
    if fit.model in PULLED and truth and truth.get("model") == fit.model:
        parts.append(_pulls(fit, truth["params"], chi2_truth))
    if fit.all_converged is False:
        parts.append("[some model values not converged]")
    return ", ".join(parts)


_CHI2_95 = {1: 3.841, 2: 5.991, 3: 7.815}  # 95% quantiles of chi-square with k degrees of freedom


def _pulls(fit: FitRead, true: dict[str, float], chi2_truth: float | None = None) -> str:
    """Compare the fit with the truth jointly: OSL's eta1 and eta2 are strongly correlated, so the test is
    a joint 95% region, not each parameter on its own (one parameter: its interval).

    With ``chi2_truth`` (chi^2 of the truth's curve on the same points and errors) the region is the
    likelihood-ratio one, 2 ln LR = chi2_truth - chi2_min <= the chi^2(k) quantile: it follows the bent
    eta1-eta2 valley of sparse OSL campaigns, where the linearised ellipse (chi2 = d^T C^-1 d, the
    fallback) is too narrow along the valley and missed the truth 4 times in 27 demo fits.  For a model
    linear in its parameters the two are the same."""
    free, cov = fit.free or [], fit.covariance
    names = [n for n in free if n in true]
    values = analysis.fitted_params(fit)
    stderr = {k: p.stderr for k, p in (fit.params or {}).items() if p.stderr}
    pulls = ", ".join(f"{n} {(values[n] - true[n]) / stderr[n]:+.1f} sigma" for n in names if n in stderr)
    if names and len(names) == len(free) and len(names) in _CHI2_95 and chi2_truth is not None \
            and fit.chi2 is not None:
        lr = max(chi2_truth - float(fit.chi2), 0.0) / _error_scale(fit)
        verdict = "within" if lr <= _CHI2_95[len(names)] else "OUTSIDE"
        return (f"[truth {verdict} the 95% likelihood region: 2 ln LR {lr:.1f} for {len(names)} parameter(s); "
                f"{pulls}]")
    if not names or cov is None or len(names) not in _CHI2_95:
        return f"[truth: {pulls or 'no error to compare with'}]"
    idx = [free.index(n) for n in names]
    c = np.array(cov)[np.ix_(idx, idx)]
    d = np.array([values[n] - true[n] for n in names])
    chi2 = float(d @ np.linalg.solve(c, d))
    verdict = "within" if chi2 <= _CHI2_95[len(names)] else "OUTSIDE"
    region, count = ("error ellipse", f"{len(names)} parameters") if len(names) > 1 else ("interval", "1 parameter")
    return f"[truth {verdict} the 95% {region}: chi2 {chi2:.1f} for {count}; {pulls}]"


def _error_scale(fit: FitRead) -> float:
    """The square of the Birge ratio where the fit's errors were scaled for misfit (chi-square p < 0.01), else 1:
    the likelihood-ratio threshold carries the same scale as the fit's errors."""
    from scipy.stats import chi2 as chi2_dist

    dof = int(fit.n) - len(fit.free or [])
    chi2 = fit.chi2
    if chi2 is None or dof < 1 or chi2_dist.sf(chi2, dof) >= 0.01:
        return 1.0
    return float(chi2) / dof


def lab_time_table(runs: Sequence[RunData], density_g_cm3: float, time_per_fill_s: float, *,
                   fills: Sequence[int] = (3, 5, 10, 20, 30), draws: int = 20, seed: int = 0) -> str:
    """Return the table: fills per mass -> bench time -> OSL parameter spread -> E gap."""
    rig = analysis.rig_of([r for r in runs if r.overload_g == 0.0], None)
    curves = analysis.curves_of([r for r in runs if r.overload_g == 0.0 and not r.excluded])
    rows = accuracy_vs_fills(
        curves, density_g_cm3=density_g_cm3, diameter_cm=rig.diameter_cm, phi_w_deg=rig.phi_w_deg,
        time_per_fill_s=time_per_fill_s, fills=fills, draws=draws, seed=seed)
    out = [f"| fills per mass | bench time ({rows[0].n_masses if rows else 0} masses) | eta1 spread | eta2 spread "
           f"| E_Janssen - E_OSL (spread) | draws with E_Janssen > E_OSL |",
           "|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r.fills_per_mass} | {_hours(r.bench_time_h)} | {r.eta1_spread:.3f} | {r.eta2_spread:.3f} "
                   f"| {r.delta_e_mean:.2f} ({r.delta_e_spread:.2f}) | {r.janssen_worse_fraction:.0%} |")
    return "\n".join(out)


def _hours(h: float) -> str:
    return f"{h:.1f} h" if h >= 1 else f"{h * 60:.0f} min"


def write_figures(runs: Sequence[RunData], out_dir: Path, *, density_g_cm3: float,
                  overload_density_g_cm3: float | None, overloads_g: Sequence[float]) -> list[Path]:
    """Write Fig. 1 (ensemble and fits) and, with overload data, Fig. 2 as SVG and PNG."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    # the figures draw the fitted curves only, not intervals: the linearised fits (no profiles) draw the same
    fig1 = plots.ensemble_figure(analysis.fits(runs, analysis.Selection(density_g_cm3), analysis.default_models(),
                                               "linearised"))
    written += _save(fig1, out_dir / f"fig1_ensemble_rho{density_g_cm3:.3f}")
    if overload_density_g_cm3 is not None and overloads_g:
        q0 = analysis.fits(runs, analysis.Selection(overload_density_g_cm3), analysis.default_models(), "linearised")
        by_q = [(q, analysis.ensemble(runs, analysis.Selection(overload_density_g_cm3, overload_g=q)))
                for q in overloads_g]
        fig2 = plots.overload_figure(q0, by_q, "osl")
        written += _save(fig2, out_dir / f"fig2_overload_rho{overload_density_g_cm3:.3f}")
    return written


def _save(fig: Any, stem: Path) -> list[Path]:
    paths = []
    for fmt in ("svg", "png"):
        path = stem.parent / f"{stem.name}.{fmt}"  # not with_suffix: the stem holds a density's decimal point
        path.write_bytes(plots.render(fig, fmt))
        paths.append(path)
    return paths


def truth_for(rig_truth: Callable[[float], dict] | None, density_g_cm3: float) -> dict | None:
    """Return the simulator's truth at a density, or None for a real rig (or a truth that fails)."""
    if rig_truth is None:
        return None
    try:
        return rig_truth(density_g_cm3)
    except ValueError:
        return None
