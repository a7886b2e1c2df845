"""The elastic column's response functions f0, fQ by direct finite-element solves, with error estimates.

Linearity gives  M_e = M_inf f0(x) + Q fQ(x),  x = M_t / M_inf,  with the interior deep state

    M_inf = rho pi D^3 (1 - nu) / (16 mu_w nu)      (g; rho in g/cm3, D in cm)

i.e. Janssen's with K = nu / (1 - nu).  In the solver's units (R = 1, rho g = 1) the column height is
H/R = x (1 - nu) / (2 mu_w nu), f0 = plate force / (M_inf g) under gravity and fQ = plate force / (Q g)
under the top pressure alone.  f0(0) = 0 and fQ(0) = 1 exactly (no column, nothing screened).  f0(inf)
is *not* 1: the rigid plate imposes a uniform u_z and (frictionless) s_rz = 0 where the deep state has
neither, and the boundary layer this makes, about one radius thick, hangs a few per cent of the weight
on the wall.  Every value comes from two meshes (n_r and 2 n_r cells across); the finer one is returned
with the error estimate |fine - coarse| / 3, an upper bound when the measured order (>= 2.6) holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import as_finite_array, require_in_range, require_positive
from . import fem

DEFAULT_N_R = 4  # cells across the radius of the coarse level (graded): f0 to ~1e-5 at n_r = 4/8
X_INF = 7.0  # f0(inf) from this depth on, plus the exponential tail of fQ


def require_nu(nu: float) -> float:
    """Return nu, or raise ValueError unless 0 < nu < 1/2 (dimensionless)."""
    return require_in_range("nu", nu, 0.0, 0.5, open_low=True, open_high=True)


def m_inf_unit(nu: float, mu_w: float) -> float:
    """M_inf / (rho R^3) = pi (1 - nu) / (2 mu_w nu)."""
    return math.pi * (1.0 - nu) / (2.0 * mu_w * nu)


def height_over_radius(x: float, nu: float, mu_w: float) -> float:
    """H/R of the column with x = M_t / M_inf."""
    return x * (1.0 - nu) / (2.0 * mu_w * nu)


def m_inf_g(nu: float, *, density_g_cm3: float, diameter_cm: float, mu_w: float) -> float:
    """The interior deep state's saturation mass rho pi D^3 (1 - nu) / (16 mu_w nu), in g."""
    rho = require_positive("density_g_cm3", density_g_cm3, "g/cm3")
    d = require_positive("diameter_cm", diameter_cm, "cm")
    return rho * (d / 2.0) ** 3 * m_inf_unit(require_nu(nu), mu_w)


@dataclass(frozen=True)
class WallTension:
    """Where the wall is in tension (s_rr < 0) for one (x, q): depth intervals in units of R."""

    x: float
    overload_over_m_inf: float
    intervals_r: tuple[tuple[float, float], ...]
    min_sigma_rr: float  # in rho g R


@dataclass(frozen=True)
class ElasticF:
    """f0, fQ at the requested x with their error estimates (dimensionless)."""

    x: NDArray[np.float64]
    f0: NDArray[np.float64]
    fq: NDArray[np.float64]
    f0_error: NDArray[np.float64]
    fq_error: NDArray[np.float64]
    n_r: int


def plate_f(x: float, nu: float, mu_w: float, top: str, bottom: str, n_r: int) -> tuple[float, float]:
    """(f0, fQ) of the column x from one mesh of n_r cells across R (no error estimate)."""
    sol = fem.solve_column(height_over_radius(x, nu, mu_w), nu, mu_w, top=top, bottom=bottom, n_r=n_r)
    gravity, pressure = sol.loads
    return gravity.plate_force / m_inf_unit(nu, mu_w), pressure.plate_force / math.pi


def elastic_f(x: ArrayLike, nu: float, mu_w: float, *, top: str = "free", bottom: str = "frictionless",
              n_r: int = DEFAULT_N_R) -> ElasticF:
    """f0(x), fQ(x) by direct solves on two meshes (one column per distinct x > 0)."""
    xs = as_finite_array("x", x, non_negative=True)
    nu = require_nu(nu)
    require_positive("mu_w", mu_w)
    f0, fq = np.zeros(xs.size), np.ones(xs.size)
    e0, eq = np.zeros(xs.size), np.zeros(xs.size)
    for value in np.unique(xs[xs > 0.0]):
        coarse = plate_f(float(value), nu, mu_w, top, bottom, n_r)
        fine = plate_f(float(value), nu, mu_w, top, bottom, 2 * n_r)
        sel = xs == value
        f0[sel], fq[sel] = fine
        e0[sel], eq[sel] = abs(fine[0] - coarse[0]) / 3.0, abs(fine[1] - coarse[1]) / 3.0
    return ElasticF(xs, f0, fq, e0, eq, n_r)


def f0_infinity(nu: float, mu_w: float, *, bottom: str = "frictionless", n_r: int = DEFAULT_N_R) -> tuple[float, float]:
    """(f0(inf), its error estimate).  With a free top, d f0 / dx ~= fQ (a thin layer poured on top acts
    on the column below nearly as a uniform pressure; not exactly, probably because the top layer carries
    some wall tension: the two differ by up to ~6e-4 relative at every mesh), so f0(inf) ~= f0(X) +
    int_X^inf fQ, and fQ decays exponentially: the tail is fQ(X) / k with k = ln(fQ(X - 1) / fQ(X)).
    The tail is only ~5e-4 to 8e-4 of f0 (nu 0.2-0.45, phi_w 22 deg), so the approximation moves f0(inf)
    by well under 1e-6, far below the error estimate returned.  The top does not matter at infinite depth,
    so this holds for the piston too."""
    f = elastic_f([X_INF - 1.0, X_INF], nu, mu_w, top="free", bottom=bottom, n_r=n_r)
    if f.fq[1] <= 0.0 or f.fq[0] <= f.fq[1]:
        return float(f.f0[1]), float(f.f0_error[1] + abs(f.fq[1]))
    k = math.log(f.fq[0] / f.fq[1])
    tail = f.fq[1] / k
    return float(f.f0[1] + tail), float(f.f0_error[1] + f.fq_error[1] / k + 0.1 * abs(tail))


def wall_tension(x: float, overload_over_m_inf: float, nu: float, mu_w: float, *, top: str = "free",
                 bottom: str = "frictionless", n_r: int = DEFAULT_N_R) -> WallTension:
    """Depth intervals (in R) where s_rr(R, z) < 0 for the column x with overload Q = q M_inf."""
    sol = fem.solve_column(height_over_radius(x, nu, mu_w), nu, mu_w, top=top, bottom=bottom, n_r=n_r)
    gravity, pressure = sol.loads
    # top pressure in rho g R: Q g / (pi R^2) / (rho g R) = Q / (pi rho R^3)
    sigma = gravity.wall_sigma_rr + overload_over_m_inf * m_inf_unit(nu, mu_w) / math.pi * pressure.wall_sigma_rr
    return WallTension(x, overload_over_m_inf, _intervals(sol.wall_z, sigma < 0.0), float(sigma.min()))


def _intervals(z: NDArray[np.float64], mask: NDArray[np.bool_]) -> tuple[tuple[float, float], ...]:
    """The runs of ``mask`` along the wall nodes ``z`` as depth intervals; each end is put halfway to the
    neighbouring node (where the sign changes), or at the column's end."""
    out = []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    for first, after in zip(edges[0::2], edges[1::2]):
        last = after - 1
        start = float(z[0]) if first == 0 else 0.5 * float(z[first - 1] + z[first])
        end = float(z[-1]) if last == z.size - 1 else 0.5 * float(z[last] + z[last + 1])
        out.append((start, end))
    return tuple(out)
