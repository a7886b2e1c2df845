"""Overload predictions: the Q = 0 fits predict M_e(M_t, Q), compared with measured overload data.

As in the paper's Fig. 2: the parameters fitted without overload predict every overload
curve with no further adjustment; the measured ensemble at Q is compared point by point,
and the linear collapse ``(M_e - M_inf f0(M_t/M_inf)) / Q`` (computed by ``models.collapse``)
should put every Q on one curve, f_Q.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .analysis import clean, curve, numerics

GRID_POINTS = 121


def predictions(fits_q0: dict, measured: dict, mass_total_g: Sequence[float] | None, overload_g: float) -> dict:
    """Return each model's prediction at ``overload_g`` and its comparison with ``measured``.

    ``fits_q0`` is ``analysis.fits`` at Q = 0 and ``measured`` is ``analysis.ensemble`` at Q;
    without ``mass_total_g`` the prediction is made at the measured M_t (or on a grid).
    """
    pts = measured["points"]
    m_meas = np.array([p["mass_total_g"] for p in pts], float)
    if mass_total_g:
        grid = np.asarray(mass_total_g, float)
    elif len(m_meas):
        grid = m_meas
    else:
        grid = default_grid(fits_q0)
    rig = {k: fits_q0[k] for k in ("density_g_cm3", "diameter_cm", "phi_w_deg")}
    out = [_one(fit, rig, grid, pts, overload_g) for fit in fits_q0["fits"]]
    return clean({**rig, "overload_g": overload_g, "warnings": fits_q0["warnings"],
                  "measured": measured, "predictions": out})


def default_grid(fits_q0: dict) -> np.ndarray:
    """Return an M_t grid covering the Q = 0 data (or 4 M_inf when there is none)."""
    masses = [p["mass_total_g"] for p in fits_q0["ensemble"]["points"]]
    top = max(masses) if masses else 200.0
    return np.linspace(0.0, 1.05 * top, GRID_POINTS)


def _one(fit: dict, rig: dict, grid: np.ndarray, pts: list[dict], overload_g: float) -> dict:
    head = {"model": fit["model"], "fitted_params": {k: p["value"] for k, p in (fit.get("params") or {}).items()}}
    if not fit.get("success"):
        return {**head, "available": False, "message": f"no Q = 0 fit: {fit.get('message', '')}"}
    try:
        me, ok = curve(fit, rig, grid, overload_g)
    except ValueError as exc:
        return {**head, "available": False, "message": str(exc)}
    points = [{"mass_total_g": m, "overload_g": overload_g, "mass_apparent_g": v, "converged": bool(c)}
              for m, v, c in zip(grid, me, ok)]
    doc = {**head, "available": True, "m_inf_g": fit.get("m_inf_g"), "points": points,
           "all_converged": bool(np.all(ok)), "comparison": _compare(fit, rig, pts, overload_g)}
    doc.update(_overshoot(fit, rig, grid, overload_g))
    return doc


def _compare(fit: dict, rig: dict, pts: list[dict], overload_g: float) -> list[dict]:
    if not pts:
        return []
    m_t = np.array([p["mass_total_g"] for p in pts], float)
    me, ok = curve(fit, rig, m_t, overload_g)
    coll = _collapse(fit, rig, pts, overload_g)
    rows = []
    for i, p in enumerate(pts):
        dev = p["mass_apparent_g"] - me[i]
        rows.append({"mass_total_g": p["mass_total_g"], "measured_mass_apparent_g": p["mass_apparent_g"],
                     "delta_g": p["delta_g"], "n": p["n"], "predicted_mass_apparent_g": me[i],
                     "deviation_g": dev, "deviation_over_delta": dev / p["delta_g"] if p["delta_g"] > 0 else None,
                     "converged": bool(ok[i]), "collapse": None if coll is None else coll[i]})
    return rows


def _collapse(fit: dict, rig: dict, pts: list[dict], overload_g: float) -> Any:
    if overload_g <= 0:
        return None
    params = {k: p["value"] for k, p in fit["params"].items()}
    return np.asarray(numerics.collapse(
        fit["model"], params, mass_total_g=[p["mass_total_g"] for p in pts],
        mass_apparent_g=[p["mass_apparent_g"] for p in pts], overload_g=overload_g, **rig), float)


def _overshoot(fit: dict, rig: dict, grid: np.ndarray, overload_g: float) -> dict:
    if not hasattr(numerics, "overshoot") or overload_g <= 0 or not len(grid):
        return {"overshoot": None}
    params = {k: p["value"] for k, p in fit["params"].items()}
    try:
        o = numerics.overshoot(fit["model"], params, overload_g=overload_g, mass_total_max_g=float(np.max(grid)),
                               **rig)
    except ValueError as exc:
        return {"overshoot": {"message": str(exc)}}
    return {"overshoot": {"max_mass_apparent_g": o.max_mass_apparent_g, "at_mass_total_g": o.at_mass_total_g,
                          "converged": bool(np.all(o.converged))}}
