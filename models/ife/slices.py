"""IFE ("incipient failure everywhere"), active state: wall ratio, slice form, deep asymptote.

IFE assumes the packing is everywhere on the verge of Coulomb failure (internal friction angle
phi).  It has no free parameter once phi and the wall friction angle phi_w are known.  In the
seed paper (Vanel et al., PRL 84, 1439 (2000), Table 1) the active IFE with the measured
phi = 25 deg, phi_w = 22 deg fits the data badly (E = 5.96, 8.55, 10.1, 12.4 for
rho = 1.51 ... 1.59 g/cm3): it over-predicts the saturation mass M_inf by 60-90 %.

Conventions (docs/theory/index.md, docs/theory/ife.md): cylindrical (r, theta, z), z pointing down from the
free surface, compressive stress positive, wall friction fully mobilised and acting upward on
the grains, so sigma_rz(R) = +mu_w sigma_rr(R) with mu_w = tan(phi_w).  Active state:
sigma_zz is the major principal stress (the state produced by lowering the base).

At failure, with p the Mohr-circle centre and psi the angle from the z axis to the major
principal direction (positive toward +r), s = sin(phi), c = cos(phi):

    sigma_zz = p (1 + s cos 2psi),  sigma_rr = p (1 - s cos 2psi),  sigma_rz = p s sin 2psi.

Wall ratio K_w = sigma_rr/sigma_zz at the wall (docs/theory/ife.md, 'Wall ratio'), d = sqrt(s^2 - mu_w^2 c^2):

    K_w(active)  = (1 + s^2 - 2d)/(c^2 + 4 mu_w^2) = c^2/(1 + s^2 + 2d)
    K_w(passive) = (1 + s^2 + 2d)/(c^2 + 4 mu_w^2)
    psi_wall(active) = (omega_w - phi_w)/2,  sin(omega_w) = sin(phi_w)/sin(phi).

The second active form is used because it has no cancellation, and d is computed as
sqrt(sin(phi - phi_w) sin(phi + phi_w))/cos(phi_w) (the same number, exactly 0 at the merge).  A wall rougher than the
material (phi_w >= phi) has no Coulomb state at the wall: slip happens inside the grains next
to the wall, so phi_w_eff = min(phi_w, phi) is used and the result says ``clamped=True``.  The
discriminant d^2 is clamped at 0 (round-off makes it slightly negative at phi_w = phi).  At the
merge, K_w(active) = K_w(passive) = cos^2 phi/(1 + sin^2 phi) and psi_wall = 45 deg - phi/2:
one stress characteristic is tangent to the wall.

Two forms of the saturation mass M_inf (grams; rho in g/cm3, D in cm, g cancels):

* ``"slice"`` -- Janssen's slice balance with K = K_w(active):
  M_inf = rho pi D^3 / (16 K_w mu_w), and M_e = M_inf (1 - e^-x) + Q e^-x, x = M_t/M_inf.
* ``"deep"`` -- the exact z-independent IFE state with the hoop closure sigma_tt = sigma_rr
  (docs/theory/ife.md, 'Deep asymptote'): sigma_rr = rho g R/(2 mu_w), sigma_rz = rho g r/2, sigma_zz the active
  Coulomb root, whence

      M_inf = rho pi R^3/(mu_w c^2) [ (1 + s^2)/2 + 2 (s^3 - d^3)/(3 mu_w^2 c^2) ],

  evaluated as 2 (s^2 + s d + d^2)/(3 (s + d)) for the second term (no cancellation as
  mu_w -> 0).  At (25 deg, 22 deg) this is Janssen with K_eff = 0.447.

The full IFE stress field (method of characteristics) is in ``models.ife.moc``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

from models._checks import require_in_range, require_positive
from models.janssen import janssen_apparent_mass_g

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import ArrayLike, NDArray

VERSION = "ife-slice/1"
FORMS = ("slice", "deep")


class IfeWallRatio(NamedTuple):
    """Coulomb state at the wall for given (phi, phi_w) (a named tuple: cheaper to make at import than a dataclass).

    Attributes
    ----------
    k_active, k_passive : float
        sigma_rr/sigma_zz at the wall in the active / passive state (dimensionless).
    phi_w_effective_deg : float
        min(phi_w, phi) in degrees: the friction angle actually mobilised at the wall.
    clamped : bool
        True when phi_w >= phi (wall at least as rough as the material; phi_w_eff = phi).
    psi_wall_deg : float
        Active state: angle from the z axis to the major principal direction at the wall,
        in degrees, in (0, 45 - phi/2].
    """

    k_active: float
    k_passive: float
    phi_w_effective_deg: float
    clamped: bool
    psi_wall_deg: float


def _validate_angles(phi_deg: float, phi_w_deg: float) -> tuple[float, float]:
    phi = require_in_range("phi_deg", phi_deg, 0.0, 90.0, "deg", open_low=True, open_high=True)
    phi_w = require_in_range("phi_w_deg", phi_w_deg, 0.0, 90.0, "deg", open_low=True, open_high=True)
    return phi, phi_w


def ife_wall_ratio(phi_deg: float, phi_w_deg: float) -> IfeWallRatio:
    """Return the active and passive IFE wall ratios K_w (docs/theory/ife.md, 'Wall ratio').

    Parameters
    ----------
    phi_deg : float
        Internal friction angle, in (0, 90) deg.
    phi_w_deg : float
        Wall friction angle, in (0, 90) deg; values >= phi_deg are clamped to phi_deg.
    """
    phi, phi_w = _validate_angles(phi_deg, phi_w_deg)
    phi_w_eff = min(phi_w, phi)
    s, c = math.sin(math.radians(phi)), math.cos(math.radians(phi))
    mu = math.tan(math.radians(phi_w_eff))
    d = _discriminant_root(phi, phi_w_eff)
    return IfeWallRatio(
        k_active=c * c / (1.0 + s * s + 2.0 * d),
        k_passive=(1.0 + s * s + 2.0 * d) / (c * c + 4.0 * mu * mu),
        phi_w_effective_deg=phi_w_eff,
        clamped=phi_w >= phi,
        psi_wall_deg=_psi_wall_deg(phi, phi_w_eff, d),
    )


def _psi_wall_deg(phi_deg: float, phi_w_deg: float, d: float) -> float:
    """Return psi_wall = (omega_w - phi_w)/2 in degrees, sin(omega_w) = sin(phi_w)/sin(phi).

    The difference omega_w - phi_w cancels badly for phi -> 90 deg; the equivalent
    atan2(sin phi_w cos^2 phi/(cos phi_w + e), e cos phi_w + sin^2 phi_w), with
    e = sin(phi) cos(omega_w) = d cos(phi_w), has only positive terms.
    """
    c = math.cos(math.radians(phi_deg))
    sw, cw = math.sin(math.radians(phi_w_deg)), math.cos(math.radians(phi_w_deg))
    e = d * cw
    return 0.5 * math.degrees(math.atan2(sw * c * c / (cw + e), e * cw + sw * sw))


def _discriminant_root(phi_deg: float, phi_w_deg: float) -> float:
    """Return d = sqrt(sin^2 phi - tan^2 phi_w cos^2 phi) for phi_w <= phi.

    Written as sin(phi - phi_w) sin(phi + phi_w)/cos^2 phi_w (an exact identity) so that d is
    exactly 0 at phi_w = phi instead of sqrt(round-off); the clamp at 0 stays as a guard.
    """
    a, b = math.radians(phi_deg), math.radians(phi_w_deg)
    return math.sqrt(max(math.sin(a - b) * math.sin(a + b), 0.0)) / math.cos(b)


def ife_m_inf_g(
    *, phi_deg: float, phi_w_deg: float, density_g_cm3: float, diameter_cm: float, form: str = "slice"
) -> float:
    """Return the IFE saturation mass M_inf in g (3D circular tube).

    Parameters
    ----------
    phi_deg, phi_w_deg : float
        Internal and wall friction angles in (0, 90) deg (phi_w >= phi is clamped to phi).
    density_g_cm3 : float
        Bulk (packing) density, > 0 g/cm3.
    diameter_cm : float
        Tube diameter, > 0 cm.
    form : {"slice", "deep"}
        "slice": Janssen with K = K_w(active).  "deep": the exact z-independent IFE state with
        sigma_tt = sigma_rr (see the module docstring).
    """
    if form not in FORMS:
        raise ValueError(f"form={form!r} must be one of {', '.join(FORMS)}")
    wall = ife_wall_ratio(phi_deg, phi_w_deg)
    rho = require_positive("density_g_cm3", density_g_cm3, "g/cm3")
    diameter = require_positive("diameter_cm", diameter_cm, "cm")
    mu = math.tan(math.radians(wall.phi_w_effective_deg))
    if mu == 0.0:  # phi_w below ~1e-321 deg: tan underflows, M_inf is not representable
        raise ValueError(f"phi_w_deg={phi_w_deg!r} deg is too close to 0: M_inf overflows")
    if form == "slice":
        m_inf = rho * math.pi * diameter**3 / (16.0 * wall.k_active * mu)
    else:
        m_inf = _deep_m_inf_g(float(phi_deg), wall.phi_w_effective_deg, rho, 0.5 * diameter)
    if not math.isfinite(m_inf):  # only for phi_w within ~1e-300 deg of 0
        raise ValueError(f"phi_w_deg={phi_w_deg!r} deg is too close to 0: M_inf overflows")
    return m_inf


def _deep_m_inf_g(phi_deg: float, phi_w_eff_deg: float, rho: float, radius_cm: float) -> float:
    """Closed-form deep IFE asymptote (docs/theory/ife.md, 'Deep asymptote') for phi_w_eff <= phi."""
    s, c = math.sin(math.radians(phi_deg)), math.cos(math.radians(phi_deg))
    mu = math.tan(math.radians(phi_w_eff_deg))
    d = _discriminant_root(phi_deg, phi_w_eff_deg)
    # 2 (s^3 - d^3)/(3 mu^2 c^2) rewritten with s - d = mu^2 c^2/(s + d): exact, no cancellation.
    wall_term = 2.0 * (s * s + s * d + d * d) / (3.0 * (s + d))
    return rho * math.pi * radius_cm**3 / (mu * c * c) * (0.5 * (1.0 + s * s) + wall_term)


def ife_apparent_mass_g(
    mass_total_g: ArrayLike,
    *,
    phi_deg: float,
    phi_w_deg: float,
    density_g_cm3: float,
    diameter_cm: float,
    overload_g: float = 0.0,
) -> NDArray[np.float64]:
    """Return the slice-form IFE apparent mass M_e = M_inf f0(x) + Q fQ(x) in g.

    Janssen's law with K = K_w(active) (``ife_m_inf_g(form="slice")``); masses in g, >= 0.
    The slice form is linear in Q by construction; the full IFE field is not (``models.ife.moc``).
    """
    m_inf = ife_m_inf_g(phi_deg=phi_deg, phi_w_deg=phi_w_deg, density_g_cm3=density_g_cm3,
                        diameter_cm=diameter_cm, form="slice")
    return janssen_apparent_mass_g(mass_total_g, m_inf_g=m_inf, overload_g=overload_g)
