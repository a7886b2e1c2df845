"""The ensemble at (rho*, Q): per M_t group the mean M_e, its spread, and the errors the fits weigh with.

The averaging is ``models.build_ensemble``; the errors of points with few fills come from the
dispersion model (``models.fit_dispersion``), fitted to the groups at rho* and its neighbours.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import models
from models.dispersion import DispersionModel
from models.ensemble import Ensemble, RunCurve

from ..repository import RunData
from ..schemas.results import DispersionRead, EnsemblePointRead, EnsembleRead, RunReason
from .clean import clean
from .selection import Selection, select_runs

# The dispersion model borrows the groups at neighbouring densities (the same fills, counted once).
DISPERSION_DENSITY_OFFSETS_G_CM3 = (-0.02, -0.01, 0.0, 0.01, 0.02)
MIN_DISPERSION_GROUPS = 3  # a neighbouring density is used when it has this many groups of 2+ fills


def ensemble(runs: Sequence[RunData], sel: Selection) -> EnsembleRead:
    """Return the ensemble at (rho*, Q): mean M_e, Delta, sem and n per M_t group, and the Delta and
    sem each point is weighted with (from the dispersion model for points with few fills)."""
    used, excluded = select_runs(runs, sel)
    curves = [_curve(r, sel.include_unrelaxed) for r in used]
    ens = _build(curves, sel, sel.density_g_cm3)
    model = dispersion_model(curves, sel)
    delta_used, from_model = models.point_errors([p.mass_apparent_g for p in ens.points],
                                                 [p.delta_g for p in ens.points], [p.n for p in ens.points], model)
    # a Delta taken from the model outside the M_e range it was fitted on is an extrapolation: flagged
    outside = model.extrapolated([p.mass_apparent_g for p in ens.points]) & from_model
    unrelaxed = sum(r.relaxed.count(False) for r in used)
    points = [EnsemblePointRead(mass_total_g=p.mass_total_g, overload_g=p.overload_g,
                                mass_apparent_g=p.mass_apparent_g, delta_g=p.delta_g, sem_g=p.sem_g, n=p.n,
                                run_ids=list(p.run_ids), delta_used_g=float(d),
                                sem_used_g=float(d) / math.sqrt(p.n), delta_from_model=bool(m),
                                delta_extrapolated=bool(x))
              for p, d, m, x in zip(ens.points, delta_used, from_model, outside)]
    return EnsembleRead(
        density_g_cm3=sel.density_g_cm3, overload_g=sel.overload_g,
        mass_tolerance_g=sel.mass_tolerance_g, overload_tolerance_g=sel.overload_tolerance_g,
        dispersion=DispersionRead.model_validate(clean(model.to_dict())), n_runs_used=sum(p.n for p in points),
        points=points, skipped=[RunReason(run_id=rid, reason=why) for rid, why in ens.skipped],
        excluded=excluded, include_unrelaxed=sel.include_unrelaxed,
        unrelaxed_steps=unrelaxed, unrelaxed_steps_left_out=0 if sel.include_unrelaxed else unrelaxed,
    )


def _build(curves: Sequence[RunCurve], sel: Selection, density_g_cm3: float) -> Ensemble:
    return models.build_ensemble(curves, density_g_cm3=density_g_cm3, mass_tolerance_g=sel.mass_tolerance_g,
                                 overload_tolerance_g=sel.overload_tolerance_g)


def dispersion_model(curves: Sequence[RunCurve], sel: Selection) -> DispersionModel:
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
    return models.fit_dispersion(*cols, reference_density_g_cm3=sel.density_g_cm3)


def curves_of(runs: Sequence[RunData], include_unrelaxed: bool = False) -> list[RunCurve]:
    """Return the runs as ``models.RunCurve`` (relaxed steps only unless asked), for the numerics."""
    return [_curve(r, include_unrelaxed) for r in runs]


def _curve(run: RunData, include_unrelaxed: bool) -> RunCurve:
    keep = [include_unrelaxed or ok for ok in run.relaxed]
    return models.RunCurve(run_id=run.run_id, mass_total_g=run.mass_total_g, overload_g=run.overload_g,
                           density_g_cm3=[d for d, k in zip(run.density_g_cm3, keep) if k],
                           mass_apparent_g=[m for m, k in zip(run.mass_apparent_g, keep) if k])
