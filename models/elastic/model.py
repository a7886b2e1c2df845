"""The ``elastic`` model as the registry sees it: M_e(M_t, Q) in grams with errors, flags and warnings.

    M_e = M_inf f0(x) + Q fQ(x),   x = M_t / M_inf,   M_inf = rho pi D^3 (1 - nu) / (16 mu_w nu)

(g; rho in g/cm3, D in cm; mu_w = tan phi_w measured).  f0, fQ come from the shipped table when
(phi_w, nu) is inside it (10-35 deg, 0.10-0.46), else from direct finite-element solves (seconds).
Conventions (z down, compressive stress positive): the wall friction is fully mobilised with the
grains sliding down, sigma_rz(R, z) = +mu_w sigma_rr(R, z), so the wall holds the grains up.  Where
sigma_rr(R, z) < 0 the wall would have to pull the grains (tension): full mobilisation cannot hold
there, and the warnings say where.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .._checks import require_non_negative, require_positive
from . import COULOMB_VERSION, VERSION, column, coulomb, fem, table  # noqa: F401  (versions re-exported)

# "converged": estimated error of f0 and fQ below this (0.2 % of M_inf and of Q).  The table's measured
# bound is ~1e-4 with a frictionless plate, ~1e-3 with a rough one (its corner converges more slowly).
TOLERANCE = 2e-3
TENSION_MAX_HEIGHT_R = 60.0  # beyond this the top and plate regions no longer see each other


@dataclass(frozen=True)
class ElasticResult:
    """M_e with per-point error and convergence, M_inf, derived numbers and warnings (units in names)."""

    mass_apparent_g: NDArray[np.float64]
    error_g: NDArray[np.float64]
    converged: NDArray[np.bool_]
    m_inf_g: float
    derived: dict[str, float] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()


def check_options(top: str, bottom: str) -> None:
    """Raise ValueError unless top and bottom name a supported boundary condition."""
    if top not in fem.TOPS:
        raise ValueError(f"top={top!r} is not a top condition; use one of {', '.join(fem.TOPS)}")
    if bottom not in fem.BOTTOMS:
        raise ValueError(f"bottom={bottom!r} is not a plate condition; use one of {', '.join(fem.BOTTOMS)}")


def evaluate(nu: float, *, mu_w: float, density_g_cm3: float, diameter_cm: float, mass_total_g: NDArray[np.float64],
             overload_g: NDArray[np.float64], top: str = "free", bottom: str = "frictionless",
             tolerance: float = TOLERANCE, diagnostics: bool = True) -> ElasticResult:
    """The elastic column's M_e at each (M_t, Q); ``tolerance`` is on f0 and fQ (dimensionless)."""
    nu = column.require_nu(nu)
    check_options(top, bottom)
    m_inf = column.m_inf_g(nu, density_g_cm3=density_g_cm3, diameter_cm=diameter_cm, mu_w=mu_w)
    x = mass_total_g / m_inf
    tab = table.load()
    if tab is not None and tab.covers(mu_w, nu):
        v = tab.values(top, bottom, mu_w, nu, x)
        f0, fq, e0, eq = v.f0, v.fq, np.full(x.size, v.f0_error), np.full(x.size, v.fq_error)
        f0_inf, f0_inf_err, source = v.f0_inf, v.f0_error, 0.0
    else:
        f = column.elastic_f(x, nu, mu_w, top=top, bottom=bottom)
        f0, fq, e0, eq = f.f0, f.fq, f.f0_error, f.fq_error
        f0_inf, f0_inf_err = column.f0_infinity(nu, mu_w, bottom=bottom) if diagnostics else (math.nan, math.nan)
        source = 1.0
    zero = x == 0.0  # no column: exact
    e0, eq = np.where(zero, 0.0, e0), np.where(zero, 0.0, eq)
    m_e = m_inf * f0 + overload_g * fq
    error = m_inf * e0 + overload_g * eq
    converged = (e0 <= tolerance) & ((overload_g == 0.0) | (eq <= tolerance))
    derived = {"k": nu / (1.0 - nu), "f0_inf": f0_inf, "f0_inf_error": f0_inf_err,
               "plate_m_inf_g": m_inf * f0_inf, "direct_solve": source}
    warnings: list[str] = []
    if diagnostics:
        warnings += _tension_warnings(nu, mu_w, m_inf, diameter_cm, mass_total_g, overload_g, top, bottom)
        if not converged.all():
            warnings.append(f"{int((~converged).sum())} of {converged.size} values have an estimated error above "
                            f"{tolerance:g} in f0 or fQ (see converged flags)")
    return ElasticResult(m_e, error, converged, m_inf, derived, tuple(warnings))


def _tension_warnings(nu, mu_w, m_inf, diameter_cm, m_t, q, top, bottom) -> list[str]:
    """Where the wall is in tension, checked at the deepest poured mass of each overload."""
    out = []
    radius_cm = diameter_cm / 2.0
    for load in np.unique(q):
        deepest = float(m_t[q == load].max())
        if deepest <= 0.0:
            continue
        x = min(deepest / m_inf, column.height_over_radius(1.0, nu, mu_w) ** -1 * TENSION_MAX_HEIGHT_R)
        t = column.wall_tension(x, float(load) / m_inf, nu, mu_w, top=top, bottom=bottom)
        if not t.intervals_r:
            continue
        where = ", ".join(f"{a:.2f}-{b:.2f} R ({a * radius_cm:.2f}-{b * radius_cm:.2f} cm)" for a, b in t.intervals_r)
        out.append(f"wall in tension (sigma_rr < 0, where fully mobilised friction cannot hold) at depths {where} "
                   f"below the top, for M_t = {deepest:.4g} g, Q = {float(load):.4g} g; min sigma_rr = "
                   f"{t.min_sigma_rr:.3g} rho g R")
    return out


# The slip front and the separated zone are resolved node by node: M_e converges at about first order in
# the mesh (0.4 % of M_inf between 4 and 8 cells across R, benchmarks/bench_elastic.py), so "converged"
# means within 1 % of M_inf here.
COULOMB_TOLERANCE = 1e-2


def coulomb_evaluate(nu: float, lower_um: float, youngs_modulus_pa: float, *, mu_w: float, density_g_cm3: float,
                     diameter_cm: float, mass_total_g: NDArray[np.float64], overload_g: NDArray[np.float64],
                     top: str = "free", bottom: str = "frictionless", tolerance: float = COULOMB_TOLERANCE,
                     diagnostics: bool = True, steps: int = coulomb.DEFAULT_STEPS) -> ElasticResult:
    """M_e of the Coulomb-wall column after lowering the plate by ``lower_um`` from the unmobilised state.

    The lowering enters as delta E / (rho g R^2) (E = ``youngs_modulus_pa``, the packing's effective
    Young's modulus).  One lowering history per distinct (M_t, Q), on meshes of 4 and 8 cells across
    R (the finer is returned) and with the coarse mesh at twice the increments: the error estimate is
    the sum of both differences; ``tolerance`` applies to it over M_inf."""
    nu = column.require_nu(nu)
    check_options(top, bottom)
    lower = require_non_negative("lower_um", lower_um, "um")
    modulus = require_positive("youngs_modulus_pa", youngs_modulus_pa, "Pa")
    m_inf = column.m_inf_g(nu, density_g_cm3=density_g_cm3, diameter_cm=diameter_cm, mu_w=mu_w)
    lowering = coulomb.lowering_dimensionless(lower, modulus, density_g_cm3, diameter_cm)
    unit = column.m_inf_unit(nu, mu_w)
    m_e = mass_total_g + overload_g  # the unmobilised state, exact at zero lowering or zero height
    error = np.zeros(m_e.size)
    settled = np.ones(m_e.size, dtype=bool)
    stuck = np.zeros(m_e.size)  # fraction of the wall still sticking at the end
    if lowering > 0.0:
        for m_t, q in {(float(a), float(b)) for a, b in zip(mass_total_g, overload_g) if a > 0.0}:
            sel = (mass_total_g == m_t) & (overload_g == q)
            h = column.height_over_radius(m_t / m_inf, nu, mu_w)
            pressure = q / m_inf * unit / math.pi
            meshes = {"fine": (8, steps), "coarse": (4, steps), "steps": (4, 2 * steps)}
            run = {key: coulomb.lowering_history(h, nu, mu_w, lowering, pressure=pressure, top=top, bottom=bottom,
                                                 n_r=n_r, steps=n_steps)
                   for key, (n_r, n_steps) in meshes.items()}
            scale = m_inf / unit  # rho R^3 in g: the solver's forces over g are masses in rho R^3
            m_e[sel] = run["fine"].plate_force[-1] * scale
            error[sel] = (abs(run["fine"].plate_force[-1] - run["coarse"].plate_force[-1])
                          + abs(run["steps"].plate_force[-1] - run["coarse"].plate_force[-1])) * scale
            settled[sel] = all(bool(r.converged.all()) for r in run.values())
            # counted, not 1 - slipping - separated: that difference leaves a residue of ~1e-17 where no node
            # sticks, which passed "> 0" and reported "not fully mobilised ... (up to 0 % ...)"
            stuck[sel] = run["fine"].sticking[-1]
    converged = settled & (error <= tolerance * m_inf)
    derived = {"k": nu / (1.0 - nu), "lowering": lowering, "lowering_per_um": lowering / lower if lower else
               coulomb.lowering_dimensionless(1.0, modulus, density_g_cm3, diameter_cm)}
    warnings: list[str] = []
    if diagnostics:
        if (~settled).any():
            warnings.append(f"{int((~settled).sum())} of {settled.size} values: the stick/slip sets did not settle "
                            f"within {coulomb.MAX_PASSES} passes at some increment")
        if (~converged).any():
            warnings.append(f"{int((~converged).sum())} of {converged.size} values have an estimated error above "
                            f"{tolerance:g} M_inf (see converged flags)")
        some = stuck[mass_total_g > 0.0]
        if lowering > 0.0 and (some > 0.0).any():
            warnings.append(f"friction not fully mobilised at {int((some > 0.0).sum())} of {some.size} points "
                            f"(up to {float(some.max()):.0%} of the wall still sticks)")
    return ElasticResult(m_e, error, converged, m_inf, derived, tuple(warnings))
