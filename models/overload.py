"""Overload predictions from parameters fitted at Q = 0: overshoot and the linear data collapse.

Linearity (Janssen, OSL, empirical) gives M_e(M_t, Q) = M_e(M_t, 0) + Q fQ(M_t / M_inf), so a fit at
Q = 0 predicts every overload with no further parameter (seed paper, Fig. 2).  The *overshoot* is
the maximum of M_e over M_t at fixed Q (Janssen: none for Q <= M_inf, M_e is monotonic; OSL: about
1.1 M_inf at Q = M_inf).  The *collapse* (Fig. 2 inset) is (M_e - M_inf f0(x)) / Q, which for a
linear response falls on fQ(x) whatever Q.  Units: g.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import as_finite_array, require_non_negative, require_positive
from .prediction import predict

_GRID_POINTS = 801


@dataclass(frozen=True)
class Overshoot:
    """Maximum of M_e over M_t in [0, mass_total_max_g] at one overload."""

    overload_g: float
    max_mass_apparent_g: float
    at_mass_total_g: float
    converged: bool  # the model vouches for the value at the maximum
    exceeds_overload_and_m_inf: bool  # max M_e > max(Q, M_inf): a true overshoot, not just the start


def overshoot(
    model: str, params: Mapping[str, float], *, overload_g: float, density_g_cm3: float, diameter_cm: float,
    phi_w_deg: float, mass_total_max_g: float, dimension: int = 3,
) -> Overshoot:
    """Return where and how high M_e(M_t) peaks at overload Q (grid search refined by a parabola)."""
    q = require_non_negative("overload_g", overload_g, "g")
    m_max = require_positive("mass_total_max_g", mass_total_max_g, "g")
    grid = np.linspace(0.0, m_max, _GRID_POINTS)
    rig: dict[str, Any] = dict(density_g_cm3=density_g_cm3, diameter_cm=diameter_cm, phi_w_deg=phi_w_deg,
                               dimension=dimension)
    pred = predict(model, params, mass_total_g=grid, overload_g=q, **rig)
    m_e = pred.mass_apparent_g
    i = int(np.argmax(m_e))
    at, peak = float(grid[i]), float(m_e[i])
    if 0 < i < grid.size - 1:  # vertex of the parabola through the three points around the maximum
        y0, y1, y2 = m_e[i - 1], m_e[i], m_e[i + 1]
        den = y0 - 2.0 * y1 + y2
        if den < 0.0:
            shift = 0.5 * (y0 - y2) / den
            step = grid[1] - grid[0]
            at = float(grid[i] + shift * step)
            peak = float(y1 - 0.25 * (y0 - y2) * shift)
    return Overshoot(q, peak, at, bool(pred.converged[i]), peak > max(q, pred.m_inf_g) * (1.0 + 1e-9))


def collapse(
    model: str, params: Mapping[str, float], *, mass_total_g: ArrayLike, mass_apparent_g: ArrayLike,
    overload_g: ArrayLike, density_g_cm3: float, diameter_cm: float, phi_w_deg: float, dimension: int = 3,
) -> NDArray[np.float64]:
    """Return (M_e - M_inf f0(M_t / M_inf)) / Q for measured points with Q > 0 (Fig. 2 inset)."""
    m_t = as_finite_array("mass_total_g", mass_total_g, "g", non_negative=True)
    m_e = as_finite_array("mass_apparent_g", mass_apparent_g, "g")
    q = as_finite_array("overload_g", overload_g, "g", non_negative=True)
    if q.size == 1:
        q = np.full(m_t.size, q[0])
    if not (m_t.size == m_e.size == q.size):
        raise ValueError(f"mass_total_g ({m_t.size}), mass_apparent_g ({m_e.size}) and overload_g ({q.size}) "
                         f"must have the same length")
    if (q <= 0.0).any():
        i = int(np.flatnonzero(q <= 0.0)[0])
        raise ValueError(f"overload_g[{i}]={q[i]:g} g: the collapse (M_e - M_inf f0)/Q needs Q > 0")
    rig: dict[str, Any] = dict(density_g_cm3=density_g_cm3, diameter_cm=diameter_cm, phi_w_deg=phi_w_deg,
                               dimension=dimension)
    gravity = predict(model, params, mass_total_g=m_t, overload_g=0.0, **rig).mass_apparent_g
    return (m_e - gravity) / q
