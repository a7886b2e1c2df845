"""Janssen's model of a granular column with fully mobilised wall friction.

Equations (z down, compressive stress positive, friction on the grains pointing up):

    d(sigma_zz_mean)/dz = rho g - (perimeter/area) mu_w K sigma_zz_mean,   sigma_zz_mean(0) = q

with ``mu_w = tan(phi_w)`` and Janssen's closure ``sigma_rr(wall) = K sigma_zz_mean``.
Integrated over the base this gives

    M_e = M_inf f0(x) + Q fQ(x),   x = M_t / M_inf,   f0 = 1 - exp(-x),   fQ = exp(-x),

    M_inf = rho pi D^3 / (16 K mu_w)    (d = 3, circular tube of diameter D; grams)
    M_inf = rho D^2 / (2 K mu_w)        (d = 2, slab of width D; grams per cm of slab)

Units: rho in g/cm3, D in cm, masses in g (g/cm in 2D).  ``g`` cancels throughout.
fQ = f0' exactly, and f0 + fQ = 1, so M_e is flat when Q = M_inf and monotonic otherwise.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import as_finite_array, require_in_range, require_non_negative, require_positive

VERSION = "janssen/1"


def wall_friction(phi_w_deg: float) -> float:
    """Return mu_w = tan(phi_w) for a wall friction angle in degrees, in (0, 90)."""
    phi = require_in_range("phi_w_deg", phi_w_deg, 0.0, 90.0, "deg", open_low=True, open_high=True)
    return math.tan(math.radians(phi))


def _geometry_factor(density_g_cm3: float, diameter_cm: float, dimension: int) -> float:
    """Return M_inf * K * mu_w: rho pi D^3/16 (3D) or rho D^2/2 (2D)."""
    rho = require_positive("density_g_cm3", density_g_cm3, "g/cm3")
    d = require_positive("diameter_cm", diameter_cm, "cm")
    if dimension == 3:
        return rho * math.pi * d**3 / 16.0
    if dimension == 2:
        return rho * d**2 / 2.0
    raise ValueError(f"dimension={dimension!r} must be 2 or 3")


def janssen_m_inf_g(
    *, k: float, density_g_cm3: float, diameter_cm: float, phi_w_deg: float, dimension: int = 3
) -> float:
    """Return Janssen's saturation mass M_inf in g (g/cm for dimension=2).

    ``k`` is Janssen's ratio K = sigma_rr(wall)/sigma_zz_mean, > 0 (dimensionless).
    """
    k = require_positive("k", k)
    return _geometry_factor(density_g_cm3, diameter_cm, dimension) / (k * wall_friction(phi_w_deg))


def janssen_k(
    *, m_inf_g: float, density_g_cm3: float, diameter_cm: float, phi_w_deg: float, dimension: int = 3
) -> float:
    """Return Janssen's K from a (fitted) saturation mass M_inf in g (g/cm for dimension=2)."""
    m_inf = require_positive("m_inf_g", m_inf_g, "g")
    return _geometry_factor(density_g_cm3, diameter_cm, dimension) / (m_inf * wall_friction(phi_w_deg))


def janssen_f0(x: ArrayLike) -> NDArray[np.float64]:
    """Return f0(x) = 1 - exp(-x) for x >= 0 (expm1 keeps small x exact)."""
    return -np.expm1(-as_finite_array("x", x, non_negative=True))


def janssen_fq(x: ArrayLike) -> NDArray[np.float64]:
    """Return fQ(x) = exp(-x) for x >= 0."""
    return np.exp(-as_finite_array("x", x, non_negative=True))


def janssen_apparent_mass_g(
    mass_total_g: ArrayLike, *, m_inf_g: float, overload_g: float = 0.0
) -> NDArray[np.float64]:
    """Return M_e = M_inf (1 - exp(-x)) + Q exp(-x), x = M_t/M_inf, in g.

    Written as M_t (1 - exp(-x))/x for the gravity part so that it stays finite and exact
    as M_inf -> infinity (no wall friction), where M_e -> M_t + Q.
    """
    m_t = as_finite_array("mass_total_g", mass_total_g, "g", non_negative=True)
    m_inf = require_positive("m_inf_g", m_inf_g, "g")
    q = require_non_negative("overload_g", overload_g, "g")
    x = m_t / m_inf
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(x > 0.0, -np.expm1(-x) / np.where(x > 0.0, x, 1.0), 1.0)
    return m_t * ratio + q * np.exp(-x)
