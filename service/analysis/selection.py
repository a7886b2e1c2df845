"""Which runs an analysis uses: the selection (rho*, Q, tolerances, tube), the tube filter, the rig constants.

A tube is one column diameter: runs from different tubes are never averaged together
(``one_tube`` refuses them, naming each tube and the filter that selects one).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypedDict

import numpy as np

import models
import models.table1  # a submodule: since models loads lazily (daq start-up), it is bound only when imported

from ..errors import AnalysisInputError
from ..repository import RunData
from ..schemas.results import RunReason, TubeRead

DEFAULT_PHI_W_DEG = 22.0  # the paper's measured wall friction, used when runs do not record one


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

    def kwargs(self, density_g_cm3: float) -> Column:
        """The column keywords of ``models.predict`` at this density (g/cm3)."""
        return {"density_g_cm3": density_g_cm3, "diameter_cm": self.diameter_cm, "phi_w_deg": self.phi_w_deg}


class Column(TypedDict):
    """The column keywords every model takes: density (g/cm3), tube diameter (cm), wall friction (deg)."""

    density_g_cm3: float
    diameter_cm: float
    phi_w_deg: float


def in_tube(runs: Sequence[RunData], diameter_cm: float | None = None, rig: str | None = None) -> list[RunData]:
    """Return the runs from the tube of ``diameter_cm`` (cm) and the rig profile ``rig`` (None: any)."""
    return [r for r in runs
            if (diameter_cm is None or math.isclose(r.diameter_cm, diameter_cm, rel_tol=1e-9, abs_tol=1e-6))
            and (rig is None or r.rig == rig)]


def tubes(runs: Sequence[RunData]) -> list[TubeRead]:
    """Return the tubes ``runs`` come from: per diameter (cm), the run count, the run ids and the rigs.

    ``suggested_density_g_cm3`` is None here: the campaign summary (``campaign``) fills it in."""
    by_diameter: dict[float, list[RunData]] = {}
    for r in runs:
        by_diameter.setdefault(round(r.diameter_cm, 6), []).append(r)
    return [TubeRead(diameter_cm=d, n_runs=len(rs), run_ids=[r.run_id for r in rs],
                     rigs=sorted({r.rig for r in rs if r.rig is not None}), suggested_density_g_cm3=None)
            for d, rs in sorted(by_diameter.items())]


def one_tube(runs: Sequence[RunData]) -> None:
    """Raise AnalysisInputError naming each tube (runs and ids) and the filter, when ``runs`` mix tubes.

    An ensemble averages M_e at one M_t: columns of different diameter have different M_e at the
    same M_t (M_inf grows as D^3), so their mean describes no column at all."""
    found = tubes(runs)
    if len(found) <= 1:
        return
    parts = [f"diameter_cm={t.diameter_cm:g}: {t.n_runs} run(s) {_id_ranges(t.run_ids)}"
             + (f" (rig {', '.join(t.rigs)})" if t.rigs else "") for t in found]
    raise AnalysisInputError(
        f"the selected runs come from {len(found)} tubes, which cannot be averaged together: {'; '.join(parts)}. "
        f"Select one tube with the query parameter diameter_cm (e.g. diameter_cm={found[0].diameter_cm:g}) "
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


def select_runs(runs: Sequence[RunData], sel: Selection) -> tuple[list[RunData], list[RunReason]]:
    """Return (runs at the selected overload, in the selected tube, and not excluded; excluded ones with reasons).

    Raises AnalysisInputError when the runs used come from more than one tube (``one_tube``)."""
    at_q = [r for r in in_tube(runs, sel.diameter_cm, sel.rig)
            if abs(r.overload_g - sel.overload_g) <= sel.overload_tolerance_g]
    used = [r for r in at_q if not r.excluded]
    excluded = [RunReason(run_id=r.run_id, reason=r.exclusion_reason or "") for r in at_q if r.excluded]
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
