"""What the store holds, for choosing a target: run counts, overloads with data, density span, tubes."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..repository import RunData
from ..schemas.results import CampaignRead
from .fits import available_models
from .selection import in_tube, tubes


def campaign(runs: Sequence[RunData], mass_tolerance_g: float = 0.5) -> CampaignRead:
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
    return CampaignRead(
        n_runs=len(runs), n_excluded=sum(r.excluded for r in runs), n_usable=len(live),
        overloads_g=overloads,
        density_range_g_cm3=[min(s[0] for s in spans), max(s[1] for s in spans)] if spans else None,
        # across tubes no one density serves: each tube names its own, and the top level none
        suggested_density_g_cm3=None if len(found) > 1 else _suggested(live, mass_tolerance_g),
        tubes=[t.model_copy(update={"suggested_density_g_cm3": _suggested(in_tube(live, t.diameter_cm),
                                                                          mass_tolerance_g)})
               for t in found],
        models=list(available_models()),
    )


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
