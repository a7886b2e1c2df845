"""OSL parameters: (eta1, eta2) <-> (tau, psi), admissibility, deep asymptote, singular depths.

Closure (seed paper, z down, compression positive): sigma_rr = eta1 sigma_zz + eta2 sigma_rz, with
eta1 = tan(tau) cot(tau - psi), eta2 = tan(tau) - cot(tau - psi); in 3D also sigma_tt = sigma_rr.
Characteristic slopes dr/dz = c+- = (eta2 +- sqrt(eta2^2 + 4 eta1)) / 2.

Admissible domain (docs/theory/osl.md, 'Chain angles', 'Admissible parameters'):
  * eta1 > 0 (else both characteristics lean the same way or the system is elliptic): rejected
    with ValueError — the problem is ill-posed, there is nothing to compute.
  * mu_w eta2 < 1: the deep state has sigma_zz >= 0 at the wall.  mu_w eta2 >= 1 means tension
    at the wall, which cohesionless grains cannot carry: "inadmissible: tension" (a result,
    raised as InadmissibleParameters by the evaluators).

Deep asymptote (docs/theory/osl.md):  M_inf = rho pi D^3 (1 - 2 mu_w eta2 / 3) / (16 mu_w eta1)   (3D)
                             M_inf = rho D^2 (1 - mu_w eta2 / 2) / (2 mu_w eta1)         (2D, per cm)

Singular depths, 3D with eta2 > 0 ('Validity depths' there): the corner front returns to the wall at
x_k = k Z / H_inf, Z = R/c+ + R/|c-|, H_inf = M_inf / (rho pi R^2); each axis passage lowers its
Hoelder exponent by delta = eta2 / sqrt(eta2^2 + 4 eta1): f_Q ~ |x - x_k|^(1 - k delta),
f_0 ~ |x - x_k|^(2 - k delta).  The overload field is unbounded from the axis passage preceding
x_k1 (k1 = first k with k delta >= 1) and M_e itself from the one preceding x_k2 (k delta >= 2);
the axis passage lies R/c+ (in depth) before the wall return.

Convention at the boundary: when 1/delta (or 2/delta) is an integer, k delta = 1 exactly gives the
exponent 0, a jump or a logarithmic singularity.  The code counts k delta >= 1 (up to 1e-12 of
rounding) as unbounded, i.e. it moves the limit one round trip shallower than a count of
k delta > 1 would: conservative, a value there is flagged rather than trusted.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from models._checks import InadmissibleParameters, require_finite, require_in_range, require_positive
from models.janssen import wall_friction


class Characteristics(NamedTuple):
    """Slopes c+ > 0 > c- (as c_plus, minus_c_minus = |c-|) and derived lattice constants.  (Value types here
    are named tuples: a dataclass costs a fresh process's import several times as much to make.)"""

    c_plus: float
    c_minus_abs: float

    @property
    def round_trip_depth(self) -> float:
        """Z = 1/c+ + 1/|c-|: depth (in units of R) of an axis-wall round trip."""
        return 1.0 / self.c_plus + 1.0 / self.c_minus_abs

    @property
    def delta(self) -> float:
        """Loss of Hoelder exponent per axis passage, eta2 / sqrt(eta2^2 + 4 eta1)."""
        return (self.c_plus - self.c_minus_abs) / (self.c_plus + self.c_minus_abs)


def characteristics(eta1: float, eta2: float) -> Characteristics:
    """Return c+ and |c-| computed without cancellation (c+ c- = -eta1)."""
    root = math.sqrt(eta2 * eta2 + 4.0 * eta1)
    if eta2 >= 0.0:
        c_plus = 0.5 * (eta2 + root)
        return Characteristics(c_plus, eta1 / c_plus)
    c_minus_abs = 0.5 * (root - eta2)
    return Characteristics(eta1 / c_minus_abs, c_minus_abs)


def validate_eta(eta1: float, eta2: float) -> tuple[float, float]:
    """Return (eta1, eta2) as floats, or raise ValueError if the closure is ill-posed/elliptic."""
    e2 = require_finite("eta2", eta2)
    e1 = require_finite("eta1", eta1)
    if e1 <= 0.0:
        kind = "elliptic" if e2 * e2 + 4.0 * e1 < 0.0 else "ill-posed (both characteristics lean one way)"
        raise ValueError(f"eta1={e1:g} must be > 0: the OSL problem is {kind} for eta1 <= 0")
    if e1 > 1e6 or abs(e2) > 1e6:
        raise ValueError(f"eta1={e1:g}, eta2={e2:g}: |eta| must be <= 1e6")
    return e1, e2


def tension_reason(eta2: float, mu_w: float, dimension: int = 3) -> str | None:
    """Return why (eta2, mu_w) puts the wall in tension, or None if admissible."""
    if mu_w * eta2 >= 1.0:
        return (f"inadmissible: tension at the wall (mu_w*eta2 = {mu_w * eta2:.4g} >= 1): sigma_zz < 0 "
                f"near the wall in the deep state, which cohesionless grains cannot carry")
    return None


def require_admissible(eta1: float, eta2: float, mu_w: float, dimension: int = 3) -> tuple[float, float]:
    """Return validated (eta1, eta2), raising InadmissibleParameters on wall tension."""
    e1, e2 = validate_eta(eta1, eta2)
    reason = tension_reason(e2, mu_w, dimension)
    if reason:
        raise InadmissibleParameters(reason)
    return e1, e2


def eta_from_angles(tau_deg: float, psi_deg: float) -> tuple[float, float]:
    """Return (eta1, eta2) = (tan tau cot(tau - psi), tan tau - cot(tau - psi)); angles in deg."""
    tau = math.radians(require_in_range("tau_deg", tau_deg, -90.0, 90.0, "deg", open_low=True, open_high=True))
    psi = math.radians(require_finite("psi_deg", psi_deg, "deg"))
    d = tau - psi
    if abs(math.sin(d)) < 1e-12:
        raise ValueError(f"tau_deg={tau_deg:g}, psi_deg={psi_deg:g}: tau - psi must not be a multiple of 180 deg")
    cot = math.cos(d) / math.sin(d)
    return math.tan(tau) * cot, math.tan(tau) - cot


def angles_from_eta(eta1: float, eta2: float) -> tuple[float, float]:
    """Return (tau_deg, psi_deg) with the chains along the inward characteristic: tan tau = c-.

    This is the assignment (B) of docs/theory/osl.md, 'Chain angles', the one that gives psi >= 0 for eta2 > 0
    (Table 1 row 1: tau = -21.2 deg, psi = 14.0 deg).  Computed from c+- directly, so it is
    continuous through eta2 = 0 (no division by eta2).
    """
    e1, e2 = validate_eta(eta1, eta2)
    ch = characteristics(e1, e2)
    tau = -math.atan(ch.c_minus_abs)
    psi = tau + math.atan(1.0 / ch.c_plus)
    return math.degrees(tau), math.degrees(psi)


def m_inf_unit(eta1: float, eta2: float, mu_w: float, dimension: int = 3) -> float:
    """Return M_inf in the solver's mass unit: rho pi R^3 (3D) or 2 rho R^2 (2D, per length)."""
    if dimension == 3:
        return (0.5 / mu_w - eta2 / 3.0) / eta1
    return (1.0 / mu_w - 0.5 * eta2) / eta1


def mass_unit_g(density_g_cm3: float, diameter_cm: float, dimension: int = 3) -> float:
    """Return the mass unit rho pi R^3 (3D, g) or 2 rho R^2 (2D, g/cm); R = D/2."""
    rho = require_positive("density_g_cm3", density_g_cm3, "g/cm3")
    r = require_positive("diameter_cm", diameter_cm, "cm") / 2.0
    if dimension not in (2, 3):
        raise ValueError(f"dimension={dimension!r} must be 2 or 3")
    return rho * math.pi * r**3 if dimension == 3 else 2.0 * rho * r * r


def osl_m_inf_g(
    *, eta1: float, eta2: float, density_g_cm3: float, diameter_cm: float, phi_w_deg: float, dimension: int = 3
) -> float:
    """Return the closed-form OSL deep asymptote M_inf in g (g/cm in 2D); see module docstring."""
    mu_w = wall_friction(phi_w_deg)
    e1, e2 = require_admissible(eta1, eta2, mu_w, dimension)
    return mass_unit_g(density_g_cm3, diameter_cm, dimension) * m_inf_unit(e1, e2, mu_w, dimension)


class SingularDepths(NamedTuple):
    """Closed-form singular depths of 3D OSL with eta2 > 0, in x = M_t / M_inf (inf if none)."""

    delta: float
    returns_x: tuple[float, ...]  # x_1, x_2, x_3 ... wall returns of the corner front
    field_unbounded_from_x: float  # overload field unbounded (axis passage before x_k1)
    undefined_from_x: float  # M_e undefined (axis passage before x_k2)


def singular_depths(eta1: float, eta2: float, mu_w: float, dimension: int = 3, n_returns: int = 3) -> SingularDepths:
    """Return the closed-form singular depths (docs/theory/osl.md, 'Validity depths') for validated parameters."""
    ch = characteristics(eta1, eta2)
    delta = eta2 / math.sqrt(eta2 * eta2 + 4.0 * eta1)  # directly: c+ - |c-| cancels for tiny eta2
    # delta below 1e-9 puts the first unbounded depth past 1e9 round trips: no singular depth in reach
    if dimension == 2 or delta < 1e-9:
        return SingularDepths(delta if dimension == 3 else 0.0, (), math.inf, math.inf)
    m_inf = m_inf_unit(eta1, eta2, mu_w, dimension)
    z_round, z_pass = ch.round_trip_depth, 1.0 / ch.c_plus
    k1 = math.ceil(1.0 / delta - 1e-12)  # k delta >= 1 counts as unbounded (see the module docstring)
    k2 = math.ceil(2.0 / delta - 1e-12)
    returns = tuple(k * z_round / m_inf for k in range(1, n_returns + 1))
    return SingularDepths(delta, returns, (k1 * z_round - z_pass) / m_inf, (k2 * z_round - z_pass) / m_inf)
