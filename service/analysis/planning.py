"""Runs -> the next fills to make (``GET /plan``, ``daq plan``).  No HTTP and no database here.

The campaign so far is ensemble-averaged at one density (every overload at once: the OSL
parameters are shared by Q = 0 and Q > 0), OSL is fitted to all of it and so are its rivals
(Janssen; the elastic column when the models provide it); ``models.design`` then ranks batches of
fills by what they are expected to buy.  The candidates respect the rig as the campaign shows it:
poured masses between the smallest and the largest made so far, overloads among those already used,
and Q > 0 only up to the largest M_t already made under a piston.  The bench time per fill is the
median measured on the rig's clock (taps, lowering, relaxation; not pouring).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

import models
from models.design import DesignPoint, ModelFit, Targets, candidate_grid, point_delta_g, propose_fills, spread_line
from models.spacing import sqrt_spaced_masses_g

from ..errors import AnalysisInputError
from ..repository import RunData
from .clean import clean
from .ensemble import curves_of
from .selection import Column, rig_of

REFERENCE = "osl"
RIVALS = ("janssen", "elastic")  # the ones the models provide are used
CANDIDATE_MASSES = 12
OVERLOAD_MAX_G = 1.0e6  # as GET /plan checks it: beyond it the design's Fisher sums overflow


def plan(runs: Sequence[RunData], *, density_g_cm3: float,
         phi_w_deg: float | None = None, fills: int = 5, count: int = 5, mass_tolerance_g: float = 0.5,
         eta2_stderr: float = 0.03, delta_bic: float = 10.0, overloads_g: Sequence[float] | None = None,
         overload_mass_total_max_g: float | None = None) -> dict:
    """Return ``{"density_g_cm3", "proposals": [...], "current", "fits", "basis"}`` (JSON-able).

    ``overloads_g`` (the piston set) and ``overload_mass_total_max_g`` (the heaviest column the
    piston may sit on) default to what the campaign has used so far."""
    for q in overloads_g or ():
        if not 0.0 <= q <= OVERLOAD_MAX_G:  # also catches NaN
            raise AnalysisInputError(f"overload {q:g} g is outside [0, {OVERLOAD_MAX_G:g}] g")
    used = [r for r in runs if r.status == "completed" and not r.excluded]
    if not used:
        raise AnalysisInputError("the store has no completed run to plan from; acquire a pilot series first")
    rig = rig_of(used, phi_w_deg)
    ens = models.build_ensemble(curves_of(used), density_g_cm3=density_g_cm3, mass_tolerance_g=mass_tolerance_g)
    points = [DesignPoint(p.mass_total_g, p.overload_g, p.mass_apparent_g, p.n, p.delta_g) for p in ens.points]
    if len(points) < 3:
        raise AnalysisInputError(f"{len(points)} ensemble point(s) at {density_g_cm3:g} g/cm3; a plan needs >= 3 "
                                 "(fills at three poured masses that bracket this density)")
    column = rig.kwargs(density_g_cm3)
    line = spread_line(points)
    fitted = {name: _fit(name, points, line, column) for name in (REFERENCE, *RIVALS) if name in models.MODELS}
    reference = fitted.pop(REFERENCE)
    if reference is None:
        raise AnalysisInputError(f"the {REFERENCE} fit to the campaign failed; no plan can be ranked on it")
    rivals = [f for f in fitted.values() if f is not None]
    times = [r.bench_time_s for r in used if r.bench_time_s is not None]
    if not times:
        raise AnalysisInputError("no completed run has step timings; the bench time per fill is unknown")
    time_per_fill_s = float(np.median(times))
    result = propose_fills(points, reference=reference, rivals=rivals,
                           candidates=_candidates(used, overloads_g, overload_mass_total_max_g),
                           fills_per_proposal=fills,
                           time_per_fill_s=time_per_fill_s, targets=Targets({"eta2": eta2_stderr}, delta_bic),
                           count=count, density_g_cm3=column["density_g_cm3"], diameter_cm=column["diameter_cm"],
                           phi_w_deg=column["phi_w_deg"])
    return clean({
        "density_g_cm3": density_g_cm3,
        "proposals": [{"mass_total_g": p.mass_total_g, "overload_g": p.overload_g, "fills": p.fills,
                       "expected_gain": p.expected_gain, "bench_time_s": p.bench_time_s,
                       "score_per_hour": p.score_per_hour} for p in result.proposals],
        "current": {**result.current, "points": len(points), "fills": sum(p.fills for p in points),
                    "time_per_fill_s": time_per_fill_s},
        "fits": {f.model: dict(f.params) for f in (reference, *rivals)},
        "basis": result.basis,
    })


def _fit(name: str, points: Sequence[DesignPoint], line: tuple[float, float], column: Column) -> ModelFit | None:
    delta = np.array([point_delta_g(p, line) for p in points])
    sem = delta / np.sqrt([p.fills for p in points])
    fit = models.fit_model(name, [p.mass_total_g for p in points], [p.mass_apparent_g for p in points], delta,
                           overload_g=[p.overload_g for p in points], sigma_g=sem, **column)
    return ModelFit(name, fit.params, fit.free) if fit.success else None


def _candidates(runs: Sequence[RunData], overloads_g: Sequence[float] | None,
                overload_mass_total_max_g: float | None) -> list[tuple[float, float]]:
    masses = sorted({r.mass_total_g for r in runs})
    grid = sqrt_spaced_masses_g(masses[0], masses[-1], CANDIDATE_MASSES, decimals=1)
    if overloads_g is None:
        overloads_g = [r.overload_g for r in runs]
    if overload_mass_total_max_g is None:
        overload_mass_total_max_g = max((r.mass_total_g for r in runs if r.overload_g > 0.0), default=0.0)
    overloads = sorted({0.0, *(round(q, 3) for q in overloads_g)})
    return candidate_grid(grid, overloads, overload_mass_total_max_g=overload_mass_total_max_g)
