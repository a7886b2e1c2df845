"""OSL ("oriented stress linearity") model of a granular column: f0(x), fQ(x), fields, diagnostics.

Equations (seed paper; docs/theory/osl.md).  z points down from the free surface, stresses
are compressive-positive, wall friction is fully mobilised and acts upward on the grains:

    equilibrium   d_z sigma_zz + d_r sigma_rz + sigma_rz / r = rho g          (no 1/r term in 2D)
                  d_z sigma_rz + d_r sigma_rr + (sigma_rr - sigma_tt) / r = 0
    closure       sigma_rr = eta1 sigma_zz + eta2 sigma_rz,   sigma_tt = sigma_rr (3D)
    boundaries    top z = 0: sigma_zz = q = Q g / (pi R^2), sigma_rz = 0;  axis: sigma_rz = 0;
                  wall r = R: sigma_rz = +mu_w sigma_rr  (mu_w = tan phi_w).

The system is hyperbolic with z as "time"; it is linear, so the base load is

    M_e = M_inf f0(x) + Q fQ(x),   x = M_t / M_inf,

with M_inf the model's own deep asymptote (``osl_params``).  f0 and fQ depend only on
(x; eta1, eta2, mu_w).  Only the gravity problem is marched: because the coefficients do not depend
on z, d_z of the gravity solution solves the overload problem with q = rho g, hence exactly

    fQ = f0' = 1 - 2 sigma_rz(R, H) / (rho g R)   (3D;  1 - sigma_rz(R, H)/(rho g R) in 2D),
    M_e(H) = M_t + Q - (2 pi R / g) int_0^H sigma_rz(R, z) dz   (global balance, used to get f0).

The march (``lattice``) runs on the characteristic lattice, second order; two resolutions N
and 2N are Richardson-extrapolated, and a third (N/2) gives the observed order for the error estimate.  A
direct base integral of sigma_zz at a few depths gives the global mass-balance residual.

The 3D model with eta2 > 0 (all of the paper's fits) is ill-posed past known depths (the corner
front focuses on the axis; ``osl_params.singular_depths``).  Nothing is hidden: every value carries
an error estimate and a converged flag, and the curve says up to which x it is converged.  Past
the depth where M_e is undefined the deep asymptote (f0 = 1, fQ = 0) is returned, flagged
unconverged.  An axis regularisation length (off by default) switches to the regularised solver
of ``_osl_grid`` and is recorded in the result.

The march has two implementations that give the same bits: numba's compiled ``lattice`` and the
numpy ``lattice_numpy`` (vectorised along the lattice's anti-diagonals, slower per node).  Importing
numba and loading the compiled march from its cache costs a fresh process about a second, more than
``lattice_numpy`` takes for a curve at the default resolution.  So a process marches with
``lattice_numpy`` until it has marched about as many nodes as that load would cost in time (and never
a large lattice), then with the compiled march: a single ``daq predict`` never loads numba, the service
pays the load once (at most a few times what it would have cost knowing the future), and a fit's
values-only evaluations (``osl_values``, a hundred or so a fit) load it at once.
"""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Sequence
from types import ModuleType
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from models._checks import as_finite_array, require_in_range, require_non_negative
from models._frozen import Frozen
from models.osl import DEFAULT_RESOLUTION, DEFAULT_TOLERANCE  # defined there, used and re-exported here
from models.osl.params import (
    SingularDepths,
    characteristics,
    m_inf_unit,
    require_admissible,
    singular_depths,
)

if TYPE_CHECKING:  # annotations only (numpy.typing costs a fresh process's import about a millisecond)
    from numpy.typing import ArrayLike, NDArray

X_CAP = 60.0  # deepest x ever marched; beyond it the deep asymptote is returned
_N_PROBES = 6
_NODE_BUDGET = 4.0e7  # lattice nodes of the fine march (~0.3 s); deeper columns are flagged, not marched
_JANSSEN_LIMIT_RATIO = 0.01  # a front round trip below 1% of H_inf: the curve is Janssen's to 5e-6

KERNELS = "auto"  # which march: "auto" (below), "numpy" or "compiled"; tests set it to compare the two
# ~1-2 s of numpy march (2.5e5-4e5 nodes/s on this 2-core machine): about what importing numba and loading
# the march costs (0.8-0.9 s measured; seconds when the machine is overloaded).  2e6 nodes (calibrated as
# "about a second") kept a fitting process in numpy for ~10 s.  A node count, not a clock: models read none.
_NUMPY_NODES_PER_PROCESS = 4.5e5
_NUMPY_NODES_PER_CURVE = 4.0e5  # the numpy march holds the whole lattice (5 arrays of floats per node)
_numpy_nodes_marched = 0.0


def _kernels(nodes: float, inner_loop: bool = False) -> ModuleType:
    """The march and interpolation for a job of ``nodes`` lattice nodes: numpy (``lattice_numpy``) while this
    process has marched few nodes and the compiled ones are not loaded, else numba's (``lattice``).

    ``inner_loop``: an optimiser's evaluation (``osl_values``), one of the hundred or so of a fit, which
    loads the compiled march at once: a fit's coarse marches (resolution 16) cost the numpy march some
    ten times more per node than a curve's (its per-layer work dominates), so a fit that began in numpy
    spent seconds there before its node count reached the switch."""
    global _numpy_nodes_marched
    if KERNELS == "numpy" or (
        KERNELS == "auto" and not inner_loop and "models.osl.lattice" not in sys.modules
        and nodes <= _NUMPY_NODES_PER_CURVE
        and _numpy_nodes_marched + nodes <= _NUMPY_NODES_PER_PROCESS
    ):
        from models.osl import lattice_numpy

        _numpy_nodes_marched += nodes
        return lattice_numpy
    from models.osl import lattice

    return lattice


def _lattice_nodes(c_plus: float, round_trip_depth: float, n: int, z_max: float) -> float:
    """Nodes of a march at resolution n to depth z_max (the row count of ``lattice.march``)."""
    h = round_trip_depth / n
    return (math.ceil((z_max + 1.0 / c_plus) / h) + 2) * (n + 1.0)


class TensionCheck(NamedTuple):
    """Minimum sigma_zz of the combined (gravity + overload) field, in units of rho g R (a named tuple, as
    ``params``' value types).

    The check covers depths down to the first focus of the corner front on the axis (R/|c-|):
    from there on the overload field is unbounded near the reflected fronts in the continuum limit,
    so a minimum would only measure the resolution; a load reaching past it is called incompatible
    outright.  Above it, two regions are reported apart: the bulk (r >= 0.1 R), where tension means
    the overload is not a compatible load for the model, and the axis region (r < 0.1 R), whose
    minimum grows as the front closes in on its focus and so depends on the resolution (kept as data,
    not a verdict).
    """

    overload_over_m_inf: float  # Q / M_inf
    axis_min_sigma_zz: float | None  # min over r < 0.1 R (None: no node there above the focus)
    axis_at_r: float
    axis_at_x: float
    bulk_min_sigma_zz: float | None  # min over r >= 0.1 R (None: no node there above the focus)
    bulk_at_r: float  # r / R
    bulk_at_x: float  # depth, as x = M_t / M_inf
    checked_to_x: float = 0.0  # the check covers depths down to here (the first axis focus at most)
    past_focus: bool = False  # the loaded points reach past the first axis focus

    @property
    def incompatible(self) -> bool:
        """True if the bulk (r >= 0.1 R) goes into tension above the first axis focus, or the loaded
        points reach past it, where the overload field is unbounded near the axis
        (docs/theory/osl.md, 'Axis focusing')."""
        return (self.bulk_min_sigma_zz is not None and self.bulk_min_sigma_zz < 0.0) or self.past_focus

    @property
    def axis_tension(self) -> bool:
        """True if sigma_zz < 0 near the axis (r < 0.1 R); resolution-dependent, so reported, not a verdict."""
        return self.axis_min_sigma_zz is not None and self.axis_min_sigma_zz < 0.0


class OslCurve(Frozen):
    """f0 and fQ at the requested x, with error estimates, flags and diagnostics.  (A frozen record,
    ``models._frozen``, compared by identity as it holds arrays: the dataclass it was cost a fresh process's
    first evaluation some milliseconds to make.)"""

    _fields = ("x", "f0", "fq", "f0_error", "fq_error", "f0_converged", "fq_converged", "f0_converged_to_x",
               "fq_converged_to_x", "eta1", "eta2", "mu_w", "dimension", "resolution", "tolerance", "m_inf_unit",
               "singular", "balance_residual", "axis_length_r", "solver", "tension", "warnings")
    __eq__ = object.__eq__
    __hash__ = object.__hash__
    x: NDArray[np.float64]
    f0: NDArray[np.float64]
    fq: NDArray[np.float64]
    f0_error: NDArray[np.float64]  # estimated absolute error (conservative: that of the finer march)
    fq_error: NDArray[np.float64]
    f0_converged: NDArray[np.bool_]
    fq_converged: NDArray[np.bool_]
    f0_converged_to_x: float  # every x below this is converged for f0 (first failure on the march)
    fq_converged_to_x: float
    eta1: float
    eta2: float
    mu_w: float
    dimension: int
    resolution: int
    tolerance: float
    m_inf_unit: float  # M_inf / (rho pi R^3) in 3D, M_inf / (2 rho R^2) in 2D
    singular: SingularDepths
    balance_residual: float | None  # max |M_e(base integral) - M_e(wall balance)| / M_inf (None: not run)
    axis_length_r: float  # regularisation length / R (0: the model as stated)
    solver: str  # what answered: "lattice" (the march), "table", "janssen-limit" or "grid-regularised"
    tension: tuple[TensionCheck, ...]
    warnings: tuple[str, ...]

    def __init__(self, x: NDArray[np.float64], f0: NDArray[np.float64], fq: NDArray[np.float64],
                 f0_error: NDArray[np.float64], fq_error: NDArray[np.float64], f0_converged: NDArray[np.bool_],
                 fq_converged: NDArray[np.bool_], f0_converged_to_x: float, fq_converged_to_x: float, eta1: float,
                 eta2: float, mu_w: float, dimension: int, resolution: int, tolerance: float, m_inf_unit: float,
                 singular: SingularDepths, balance_residual: float | None, axis_length_r: float = 0.0,
                 solver: str = "lattice", tension: tuple[TensionCheck, ...] = (),
                 warnings: tuple[str, ...] = ()) -> None:
        self._set(x=x, f0=f0, fq=fq, f0_error=f0_error, fq_error=fq_error, f0_converged=f0_converged,
                  fq_converged=fq_converged, f0_converged_to_x=f0_converged_to_x, fq_converged_to_x=fq_converged_to_x,
                  eta1=eta1, eta2=eta2, mu_w=mu_w, dimension=dimension, resolution=resolution, tolerance=tolerance,
                  m_inf_unit=m_inf_unit, singular=singular, balance_residual=balance_residual,
                  axis_length_r=axis_length_r, solver=solver, tension=tension, warnings=warnings)


class _Trace:
    """Wall trace of one march: nodes at depth k h (units of R).  (A plain class: a dataclass costs a fresh
    process's import about a millisecond to make.)"""

    __slots__ = ("h", "s", "m", "probe_z", "probe_p", "probe_s", "tension", "kernels")

    def __init__(self, h: float, s: NDArray[np.float64], m: NDArray[np.float64], probe_z: NDArray[np.float64],
                 probe_p: NDArray[np.float64], probe_s: NDArray[np.float64], tension: NDArray[np.float64],
                 kernels: ModuleType) -> None:
        self.h = h
        self.s = s  # sigma_rz at the wall / (rho g R)
        self.m = m  # M_e / mass unit, by the wall balance
        self.probe_z, self.probe_p, self.probe_s = probe_z, probe_p, probe_s
        self.tension = tension  # (min, r, z) x overload x (axis region, bulk)
        self.kernels = kernels  # the march that made it (``lattice_numpy`` or ``lattice``), for its interpolation


def _march(
    eta1: float, eta2: float, mu_w: float, dimension: int, n: int, z_max: float,
    probe_z: NDArray[np.float64], q_tension: NDArray[np.float64], z_tension_max: NDArray[np.float64],
    kernels: ModuleType,
) -> _Trace:
    ch = characteristics(eta1, eta2)
    h, s, pp, ps, tmin, tr, tz = kernels.march(
        eta1, ch.c_plus, ch.c_minus_abs, mu_w, dimension == 3, n, z_max, probe_z, q_tension, z_tension_max
    )
    c_d = 2.0 if dimension == 3 else 1.0
    m = np.empty_like(s)
    m[0] = 0.0
    np.cumsum(h * (1.0 - 0.5 * c_d * (s[1:] + s[:-1])), out=m[1:])
    return _Trace(h, s, m, probe_z, pp, ps, np.stack([tmin, tr, tz]), kernels)


def osl_curve(
    x: ArrayLike,
    *,
    eta1: float,
    eta2: float,
    mu_w: float,
    dimension: int = 3,
    resolution: int = DEFAULT_RESOLUTION,
    tolerance: float = DEFAULT_TOLERANCE,
    overloads_over_m_inf: Sequence[float] | Sequence[tuple[float, float]] = (),
    axis_length_r: float = 0.0,
    diagnostics: bool = True,
    estimates: bool = True,
) -> OslCurve:
    """Return f0(x) and fQ(x) of the OSL model with error estimates and validity flags.

    Parameters
    ----------
    x : poured mass over M_inf, >= 0.
    eta1, eta2 : closure coefficients (eta1 > 0; mu_w eta2 < 1 else InadmissibleParameters).
    mu_w : wall friction coefficient tan(phi_w), in (0, 10].
    dimension : 3 (cylinder, closure sigma_tt = sigma_rr) or 2 (slab).
    resolution : radial cells N of the coarse march (the fine one has 2N, the estimate also uses N/2), 16..4096.
    tolerance : absolute error on f0 and fQ below which a value counts as converged.
    overloads_over_m_inf : Q/M_inf values, or (Q/M_inf, x_max) pairs, for which the minimum sigma_zz
        of the combined field (gravity + overload) is checked down to x_max (default: the deepest
        requested x; never past the depth where the overload field is unbounded): the tension flag.
    axis_length_r : axis regularisation length / R; 0 (default) solves the model as stated.
    diagnostics : if False (fits), skip the mass-balance probes and the scan that finds the
        converged depth range between the requested points (per-point flags are still exact).
    estimates : if False (an optimiser's inner loop, which needs the values only), skip the error
        estimates and the third march they need: the values are bit for bit those of a full call, but
        every error is NaN and every value flagged unconverged, so nothing unvouched-for passes as
        converged.  Ignored (estimates are made) with an axis regularisation length.
    """
    xs, e1, e2, mu_w, n = _checked(x, eta1, eta2, mu_w, dimension, resolution)
    tol = require_in_range("tolerance", tolerance, 1e-14, 1.0, open_low=True)
    ell = require_non_negative("axis_length_r", axis_length_r)
    if ell > 0.0:
        from models.osl import grid as _osl_grid  # the regularised solver

        return OslCurve(**_osl_grid.regularised_curve(xs, e1, e2, mu_w, dimension, n, tol,
                                                       tuple(overloads_over_m_inf), ell, X_CAP))
    return _lattice_curve(xs, e1, e2, mu_w, dimension, n, tol, tuple(overloads_over_m_inf), diagnostics, estimates)


def _checked(x: ArrayLike, eta1: float, eta2: float, mu_w: float, dimension: int,
             resolution: int) -> tuple[NDArray[np.float64], float, float, float, int]:
    """The arguments of ``osl_curve`` and ``osl_values`` checked (ValueError naming the bad one)."""
    xs = as_finite_array("x", x, non_negative=True)
    mu_w = require_in_range("mu_w", mu_w, 0.0, 10.0, open_low=True)
    if dimension not in (2, 3):
        raise ValueError(f"dimension={dimension!r} must be 2 or 3")
    e1, e2 = require_admissible(eta1, eta2, mu_w, dimension)
    return xs, e1, e2, mu_w, int(require_in_range("resolution", resolution, 16, 4096))


def osl_values(
    x: ArrayLike, *, eta1: float, eta2: float, mu_w: float, dimension: int = 3,
    resolution: int = DEFAULT_RESOLUTION,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(f0, fQ) at x and nothing else: the values of ``osl_curve(..., diagnostics=False, estimates=False)``
    bit for bit, without building a curve (no errors, flags, diagnostics or tension check).

    For an optimiser's inner loop only, which re-evaluates the model some tens of times a fit and reads
    the values alone: a value from here is vouched for by nothing, so it must never be reported; the fit
    evaluates ``osl_curve`` with its estimates at the optimum.  Past the depth where M_e is undefined (or
    the march's budget) the deep asymptote is returned, as ``osl_curve`` does.  Without the curve's
    bookkeeping a call at the fits' resolution costs about a third less, at the coarse resolutions of a
    fit's first phase (``models.fitting.solve``) several times less.
    """
    xs, e1, e2, mu_w, n = _checked(x, eta1, eta2, mu_w, dimension, resolution)
    plan = _plan(xs, e1, e2, mu_w, dimension, n)
    if plan is None:  # the Janssen limit, in closed form
        return -np.expm1(-xs), np.exp(-xs)
    m_inf, _, ch, h_coarse, _, x_limit, z_march, z_run = plan
    z_trip = ch.round_trip_depth
    kernels = _kernels(_lattice_nodes(ch.c_plus, z_trip, n, z_run) + _lattice_nodes(ch.c_plus, z_trip, 2 * n, z_run),
                       inner_loop=True)
    z = np.minimum(xs * m_inf, z_march)
    f0, fq = kernels.values(e1, ch.c_plus, ch.c_minus_abs, mu_w, dimension == 3, n, z_run, z)  # one call
    f0 = f0 / m_inf
    beyond = xs > x_limit
    if beyond.any():
        f0, fq = np.where(beyond, 1.0, f0), np.where(beyond, 0.0, fq)
    return f0, fq


def _plan(xs: NDArray[np.float64], e1: float, e2: float, mu_w: float, dimension: int, n: int):
    """The march's extent for the points xs: (M_inf unit, singular depths, characteristics, coarse step,
    depth budget, x limit, deepest marched depth, depth of the run); None in the Janssen limit."""
    constants = _constants(e1, e2, mu_w, dimension, n)
    if constants is None:
        return None
    m_inf, sing, ch, h_coarse, z_budget, x_limit = constants
    z_req = float(xs.max(initial=0.0)) * m_inf
    z_march = min(z_req, x_limit * m_inf)
    z_run = z_march + 6.0 * h_coarse  # the error window reaches 2 h past the deepest point, its stencil 2 more
    return m_inf, sing, ch, h_coarse, z_budget, x_limit, z_march, z_run


@functools.lru_cache(maxsize=512)
def _constants(e1: float, e2: float, mu_w: float, dimension: int, n: int):
    """The part of ``_plan`` that depends on the parameters alone (pure, and so kept for calls that repeat
    them: a live page, a curve drawn again): (M_inf unit, singular depths, characteristics, coarse step,
    depth budget, x limit); None in the Janssen limit."""
    m_inf = m_inf_unit(e1, e2, mu_w, dimension)
    sing = singular_depths(e1, e2, mu_w, dimension)
    ch = characteristics(e1, e2)
    if math.isinf(sing.undefined_from_x) and ch.round_trip_depth / m_inf < _JANSSEN_LIMIT_RATIO:
        return None
    h_coarse = ch.round_trip_depth / n
    z_budget = _NODE_BUDGET / (2 * n + 1) * (h_coarse / 2.0) - 1.0 / ch.c_plus - 8.0 * h_coarse
    x_limit = min(sing.undefined_from_x, X_CAP, max(z_budget, 0.0) / m_inf)
    return m_inf, sing, ch, h_coarse, z_budget, x_limit


def _lattice_curve(
    xs: NDArray[np.float64], e1: float, e2: float, mu_w: float, dimension: int, n: int, tol: float,
    overloads: tuple, diagnostics: bool = True, estimates: bool = True,
) -> OslCurve:
    plan = _plan(xs, e1, e2, mu_w, dimension, n)
    if plan is None:
        sing = singular_depths(e1, e2, mu_w, dimension)
        ch = characteristics(e1, e2)
        ratio = ch.round_trip_depth / m_inf_unit(e1, e2, mu_w, dimension)
        return _janssen_limit(xs, e1, e2, mu_w, dimension, n, tol, ratio, sing)
    m_inf, sing, ch, h_coarse, z_budget, x_limit, z_march, z_run = plan
    z_req = float(xs.max(initial=0.0)) * m_inf
    z_field = min(z_march, sing.field_unbounded_from_x * m_inf)  # where the fields are bounded
    probe_z = np.zeros(0)
    if z_field > 0 and diagnostics:  # np.linspace(0, z_field, _N_PROBES + 1)[1:], its bits, without its cost
        step = z_field / _N_PROBES
        probe_z = np.array([k * step + 0.0 for k in range(1, _N_PROBES)] + [z_field])
    # overload fields are unbounded near the axis from the first axis focus on (docs/theory/osl.md,
    # 'Axis focusing'): the
    # tension check only looks above it (where it converges), and says where it stopped
    z_focus = 1.0 / ch.c_minus_abs
    pairs = [q if isinstance(q, tuple) else (q, z_req / m_inf) for q in overloads]
    q_t = np.array([require_non_negative("overload", q) for q, _ in pairs], dtype=np.float64) * m_inf
    z_t = np.array([min(x_q * m_inf, z_field, z_focus) for _, x_q in pairs], dtype=np.float64)
    z_trip = ch.round_trip_depth
    kernels = _kernels(_lattice_nodes(ch.c_plus, z_trip, n // 2, z_run + 4 * h_coarse) * estimates
                       + _lattice_nodes(ch.c_plus, z_trip, n, z_run) + _lattice_nodes(ch.c_plus, z_trip, 2 * n, z_run))
    z = np.minimum(xs * m_inf, z_march)
    if not estimates:  # values only: the marches N and 2N and nothing else (``osl_values``'s call)
        f0, fq = kernels.values(e1, ch.c_plus, ch.c_minus_abs, mu_w, dimension == 3, n, z_run, z)
        return _values_only(xs, f0 / m_inf, fq, e1, e2, mu_w, dimension, n, tol, m_inf, sing, x_limit)
    # one call: the marches N/2, N, 2N, the extrapolated values, each point's error estimate (the largest
    # over a window of +- 2 coarse cells, so that the cusps at the front-return depths are not missed, and
    # the same whatever else was asked for), the first failure (on a scan of the whole range with the
    # diagnostics), and the fine march's probes and tension check (see ``lattice.curve``)
    (f0, fq, f0_err, fq_err, bad_0, bad_q, m_last, s_last, residual, t_min, t_r, t_z) = kernels.curve(
        e1, ch.c_plus, ch.c_minus_abs, mu_w, dimension == 3, n, z_run, z_run + 4 * h_coarse, z, probe_z, q_t, z_t,
        m_inf, tol, z_march if diagnostics else -1.0)
    f0 = f0 / m_inf
    z_limit = x_limit * m_inf
    f0_to_x = min(float(bad_0), z_limit) / m_inf
    fq_to_x = min(min(float(bad_q), z_limit) / m_inf, sing.field_unbounded_from_x)
    f0_ok = (f0_err <= tol) & (xs <= x_limit)
    fq_ok = (fq_err <= tol) & (xs < sing.field_unbounded_from_x) & (xs <= x_limit)

    warnings: list[str] = []
    beyond = xs > x_limit
    if beyond.any():
        f0, fq = np.where(beyond, 1.0, f0), np.where(beyond, 0.0, fq)
        settled = abs(m_last / m_inf - 1.0) <= tol and abs(1.0 - 2.0 * s_last) <= tol  # at the deep asymptote
        if x_limit >= X_CAP and settled:
            f0_ok, fq_ok = f0_ok | beyond, fq_ok | beyond
        else:
            f0_ok, fq_ok = f0_ok & ~beyond, fq_ok & ~beyond
            warnings.append(_beyond_warning(x_limit, sing, z_budget / m_inf))
    tension = tuple(TensionCheck(q / m_inf, *_region_min(t_min[i, 0], t_r[i, 0], t_z[i, 0], m_inf),
                                 *_region_min(t_min[i, 1], t_r[i, 1], t_z[i, 1], m_inf),
                                 checked_to_x=min(x_q, z_focus / m_inf), past_focus=x_q > z_focus / m_inf)
                    for i, (q, (_, x_q)) in enumerate(zip(q_t, pairs)))
    return OslCurve(
        x=xs, f0=f0, fq=fq, f0_error=f0_err, fq_error=fq_err, f0_converged=f0_ok, fq_converged=fq_ok,
        f0_converged_to_x=f0_to_x, fq_converged_to_x=fq_to_x, eta1=e1, eta2=e2, mu_w=mu_w,
        dimension=dimension, resolution=n, tolerance=tol, m_inf_unit=m_inf, singular=sing,
        balance_residual=float(residual) if diagnostics else None,
        tension=tension, warnings=tuple(warnings),
    )


def _values_only(xs, f0, fq, e1, e2, mu_w, dimension, n, tol, m_inf, sing, x_limit) -> OslCurve:
    """The curve of ``osl_curve(..., estimates=False)``: the values (the deep asymptote past x_limit, as
    in a full call), NaN errors, every flag False, no converged range, no diagnostics."""
    beyond = xs > x_limit
    if beyond.any():
        f0, fq = np.where(beyond, 1.0, f0), np.where(beyond, 0.0, fq)
    nan = np.full(xs.size, np.nan)
    no = np.zeros(xs.size, dtype=bool)
    return OslCurve(
        x=xs, f0=f0, fq=fq, f0_error=nan, fq_error=nan.copy(), f0_converged=no, fq_converged=no.copy(),
        f0_converged_to_x=0.0, fq_converged_to_x=0.0, eta1=e1, eta2=e2, mu_w=mu_w, dimension=dimension,
        resolution=n, tolerance=tol, m_inf_unit=m_inf, singular=sing, balance_residual=None,
        warnings=("values only (estimates=False): no error estimates, nothing flagged converged",),
    )


def _janssen_limit(xs, e1, e2, mu_w, dimension, n, tol, ratio, sing) -> OslCurve:
    """Weak wall friction (or tiny eta1): a round trip of the fronts is a vanishing step in x.

    The curve is then Janssen's exponential; measured deviations scale as 0.03 (Z/H_inf)^2, so the
    reported error is 0.05 (Z/H_inf)^2.  Marching would need ~x H_inf / Z round trips (millions).
    """
    error = np.full(xs.size, 0.05 * ratio * ratio)
    ok = error <= tol
    return OslCurve(
        x=xs, f0=-np.expm1(-xs), fq=np.exp(-xs), f0_error=error, fq_error=error.copy(), f0_converged=ok,
        fq_converged=ok.copy(), f0_converged_to_x=float(xs.max(initial=0.0)) if ok.all() else 0.0,
        fq_converged_to_x=float(xs.max(initial=0.0)) if ok.all() else 0.0, eta1=e1, eta2=e2, mu_w=mu_w,
        dimension=dimension, resolution=n, tolerance=tol, m_inf_unit=m_inf_unit(e1, e2, mu_w, dimension),
        singular=sing, balance_residual=None, solver="janssen-limit",
        warnings=(f"a front round trip is {ratio:.2g} of the saturation depth: the Janssen limit is used",),
    )


def _beyond_warning(x_limit: float, sing: SingularDepths, x_budget: float) -> str:
    if sing.undefined_from_x <= min(X_CAP, x_budget):
        why = "M_e is undefined in this model (ill-posed, docs/theory/osl.md, 'Validity depths')"
    elif x_budget < X_CAP:
        why = "beyond the march's cost budget for these parameters"
    else:
        why = "beyond the deepest marched column"
    return f"x > {x_limit:.3g}: {why}; the deep asymptote f0 = 1, fQ = 0 is returned, flagged unconverged"


def _region_min(t_min: float, t_r: float, t_z: float, m_inf: float) -> tuple[float | None, float, float]:
    """(min, r, x) of one tension region; a region with no node checked reports None."""
    return (float(t_min), float(t_r), float(t_z) / m_inf) if math.isfinite(t_min) else (None, 0.0, 0.0)


class OslField(Frozen):
    """Stresses on the grid r_j = j/N (units of R) x requested depths (units of R).

    Stresses are in units of rho g R (multiply by rho R in g/cm2 to get sigma/g in g/cm2).  With an
    overload, the combined field is gravity + (Q/M_inf) m_inf * d/dz(gravity field), the exact
    overload response (the depth derivative is taken by central differences at half a fine cell, so
    jumps carried by the overload field appear smeared over one cell).  (A frozen record, compared by
    identity, as ``OslCurve``.)
    """

    _fields = ("r", "z", "sigma_zz", "sigma_rz", "sigma_rr", "overload_over_m_inf", "resolution", "warnings")
    __eq__ = object.__eq__
    __hash__ = object.__hash__
    r: NDArray[np.float64]
    z: NDArray[np.float64]
    sigma_zz: NDArray[np.float64]  # shape (len(z), len(r))
    sigma_rz: NDArray[np.float64]
    sigma_rr: NDArray[np.float64]
    overload_over_m_inf: float
    resolution: int
    warnings: tuple[str, ...]

    def __init__(self, r: NDArray[np.float64], z: NDArray[np.float64], sigma_zz: NDArray[np.float64],
                 sigma_rz: NDArray[np.float64], sigma_rr: NDArray[np.float64], overload_over_m_inf: float,
                 resolution: int, warnings: tuple[str, ...] = ()) -> None:
        self._set(r=r, z=z, sigma_zz=sigma_zz, sigma_rz=sigma_rz, sigma_rr=sigma_rr,
                  overload_over_m_inf=overload_over_m_inf, resolution=resolution, warnings=warnings)


def osl_field(
    depths_over_r: ArrayLike,
    *,
    eta1: float,
    eta2: float,
    mu_w: float,
    dimension: int = 3,
    resolution: int = 128,
    overload_over_m_inf: float = 0.0,
) -> OslField:
    """Return sigma_zz, sigma_rz and sigma_rr (= eta1 sigma_zz + eta2 sigma_rz) at the given depths.

    Pointwise stresses near the axis do not converge past the first focus when eta2 > 0 (docs/theory/osl.md,
    'Axis focusing'); depths past the field-unbounded depth are refused with a warning and left out.
    """
    z_req = as_finite_array("depths_over_r", depths_over_r, non_negative=True)
    mu_w = require_in_range("mu_w", mu_w, 0.0, 10.0, open_low=True)
    e1, e2 = require_admissible(eta1, eta2, mu_w, dimension)
    n = int(require_in_range("resolution", resolution, 8, 8192))
    q = require_non_negative("overload_over_m_inf", overload_over_m_inf)
    m_inf = m_inf_unit(e1, e2, mu_w, dimension)
    sing = singular_depths(e1, e2, mu_w, dimension)
    z_limit = sing.field_unbounded_from_x * m_inf
    warnings = []
    if (z_req >= z_limit).any():
        warnings.append(f"depths >= {z_limit:.4g} R left out: the stress field is unbounded there "
                        "(docs/theory/osl.md, 'Validity depths')")
    z = np.sort(z_req[z_req < z_limit])
    h = characteristics(e1, e2).round_trip_depth / n
    delta = 0.25 * h
    probes = np.unique(np.concatenate([z, z + delta, np.maximum(z - delta, 0.0)])) if q > 0 else z
    z_max = float(probes.max(initial=0.0)) + 2 * h
    ch = characteristics(e1, e2)
    trace = _march(e1, e2, mu_w, dimension, n, z_max, probes, np.zeros(0), np.zeros(0),
                   _kernels(_lattice_nodes(ch.c_plus, ch.round_trip_depth, n, z_max)))
    at = {float(v): i for i, v in enumerate(probes)}
    p = trace.probe_p[[at[float(v)] for v in z]]
    s = trace.probe_s[[at[float(v)] for v in z]]
    if q > 0:
        hi = [at[float(v + delta)] for v in z]
        lo = [at[float(max(v - delta, 0.0))] for v in z]
        span = (z + delta - np.maximum(z - delta, 0.0))[:, None]
        p = p + q * m_inf * (trace.probe_p[hi] - trace.probe_p[lo]) / span
        s = s + q * m_inf * (trace.probe_s[hi] - trace.probe_s[lo]) / span
    return OslField(np.arange(n + 1) / n, z, p, s, e1 * p + e2 * s, q, n, tuple(warnings))
