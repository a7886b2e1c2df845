"""OSL curves and values answered from the precomputed table (``models.osl.table``), without marching.

``osl_curve`` and ``osl_values`` take the arguments of the solver's functions of those names and return
None where the table does not answer; the model's evaluator (``models.registry``: predict, fits) asks
them first while ``answers()`` (below) and marches otherwise.  ``solver.osl_curve`` itself always marches.

``curve`` rebuilds the three wall traces of a curve from the table, each only as deep as the request
reads, and runs on them what ``models.osl.solver`` runs on the traces of its marches: the Richardson
extrapolation, the interpolation, the windowed error estimates and the converged-range scan (the body
of ``solver._lattice_curve`` after its marches is mirrored here, without the probes and the tension
check, which need the field).  The estimates are ``lattice_numpy.windowed_estimates`` and
``scan_depths``' numbers to rounding, made in one pass over the three traces (``_estimates``; the
whole curve of 200 points takes some 0.8-1 ms where it took 2.5-2.9 ms with those functions).  Each
error estimate then gets the table's interpolation bound added.  ``values`` is ``solver.osl_values``
from the table, and ``values_and_gradient`` adds the exact derivatives of those values with respect
to (eta1, eta2) (the table's Chebyshev series, the traces' integral and the interpolation,
differentiated by hand), which fits take as their Jacobian.

Each returns None where the table does not answer (``table.refusal``): the caller marches.  This module
uses the solver's own pieces; the solver does not know of it.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from models._checks import require_in_range, require_non_negative
from models.osl import DEFAULT_RESOLUTION, DEFAULT_TOLERANCE, lattice_numpy, solver, table

if TYPE_CHECKING:  # annotations only (numpy.typing costs a fresh process's import about a millisecond)
    from numpy.typing import ArrayLike, NDArray

_C_D = 2.0  # 3D: fQ = 1 - 2 sigma_rz(R, H) / (rho g R)

# Who answers the model's evaluations (``models.registry``: curves, and values alone as fits' differences
# ask for them): "auto" (decided once, at this process's first evaluation: the table unless the compiled
# march is loaded by then), "always" (the table wherever it holds the request; tests) or "never" (the march).
# The table spares a fresh process the numpy march (0.2-0.5 s a curve); its curve of 200 points costs about
# 0.8 ms in numpy, where the compiled march does all of it in about 0.5 ms, with the balance check: a process
# that has loaded the march (a benchmark, a server that warmed it) keeps marching.
# Decided once, so that a process never changes its answers halfway (a server's cached replies and their
# ETags stay true); the two are within their error estimates of each other, and a curve's ``solver`` (the
# evaluation's ``derived["osl_table"]``) says which answered.  A fit's own minimiser takes the table's values
# and derivatives wherever it holds them (``models.fitting.fast``), whoever answers here.
CURVES = "auto"
_auto_answer: bool | None = None  # "auto"'s decision in this process, once made


def answers() -> bool:
    """Whether the table answers the model's evaluations in this process (``CURVES``)."""
    global _auto_answer
    if CURVES != "auto":
        return CURVES == "always"
    if _auto_answer is None:
        _auto_answer = "models.osl.lattice" not in sys.modules
    return _auto_answer


def osl_curve(x: ArrayLike, *, eta1: float, eta2: float, mu_w: float, dimension: int = 3,
              resolution: int = DEFAULT_RESOLUTION, tolerance: float = DEFAULT_TOLERANCE,
              overloads_over_m_inf: Sequence[float] | Sequence[tuple[float, float]] = (),
              diagnostics: bool = True, estimates: bool = True) -> solver.OslCurve | None:
    """``solver.osl_curve`` (no axis length) from the table, with the same arguments and checks; None where
    the table does not answer (``table.refusal``): the caller marches."""
    xs, e1, e2, mu_w, n = solver._checked(x, eta1, eta2, mu_w, dimension, resolution)
    tol = require_in_range("tolerance", tolerance, 1e-14, 1.0, open_low=True)
    return curve(xs, e1, e2, mu_w, dimension, n, tol, diagnostics, estimates, tuple(overloads_over_m_inf))


def osl_values(x: ArrayLike, *, eta1: float, eta2: float, mu_w: float, dimension: int = 3,
               resolution: int = DEFAULT_RESOLUTION) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """``solver.osl_values`` from the table, the values of ``osl_curve`` here bit for bit; None where the
    table does not answer."""
    xs, e1, e2, mu_w, n = solver._checked(x, eta1, eta2, mu_w, dimension, resolution)
    return values(xs, e1, e2, mu_w, dimension, n)


def prepared(xs: NDArray[np.float64], e1: float, e2: float, mu_w: float, dimension: int, n: int):
    """(plan, patch of the table) where the table answers these points (x = M_t / M_inf, checked as
    ``solver._checked`` leaves them) at resolution n, else None: the test of whether the table covers a
    request, without evaluating it (``models.fitting.fast.covers`` asks it before choosing a fit's path)."""
    if xs.size == 0 or dimension != 3:
        return None
    plan = solver._plan(xs, e1, e2, mu_w, dimension, n)
    if plan is None:  # the Janssen limit: the solver's closed form
        return None
    z_march, ch = plan[6], plan[2]
    tab = table.find(e1, e2, mu_w, dimension, n, z_march / ch.round_trip_depth)
    return None if tab is None else (plan, tab)


def _weights(patch: table.Patch, e1: float, e2: float, gradient: bool) -> list[NDArray[np.float64]]:
    """The products of the two Chebyshev bases at (e1, e2), in the coefficients' row order, and with
    ``gradient`` those with either basis differentiated (d/da, d/dd): made once per call, for every trace and
    value it needs."""
    a, d = patch.coordinates(e1, e2)
    ta, dta = _basis_and_derivative(a, patch.n_eta1, gradient)
    td, dtd = _basis_and_derivative(d, patch.n_delta, gradient)
    if not gradient:
        return [(ta[:, None] * td).ravel()]
    return [(ta[:, None] * td).ravel(), (dta[:, None] * td).ravel(), (ta[:, None] * dtd).ravel()]


def _interpolate(u: NDArray[np.float64], h: NDArray[np.float64] | float, m: NDArray[np.float64],
                 fq: NDArray[np.float64], seg: NDArray[np.int64] | int, last: NDArray[np.int64] | int,
                 base: NDArray[np.int64] | int = 0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``lattice_numpy.interpolate`` of a wall trace at lattice coordinates u (depth / h): M_e (cubic Hermite, the
    nodal fQ as its slope) and fQ (the 4-node Lagrange stencil inside the round trip), the same stencils and
    clamps to rounding, in fewer array operations.  ``last``: the index of the full trace's last node (m and fq
    may hold only its first nodes, as many as u reaches: k + 3 at most).  Several traces at once: m and fq end
    to end, each point's trace starting at ``base``, with its own step h, segment and last node (arrays)."""
    k: NDArray[np.int64] = np.minimum(u.astype(np.int64), last - 1)
    t = u - k
    r = 1.0 - t
    tt = t * t
    at: NDArray[np.int64] = k + base
    hf_k, hf_k1 = h * fq[at], h * fq[at + 1]
    out_m = ((1.0 + 2.0 * t) * r * r) * m[at] + (t * r * r) * hf_k + (tt * (3.0 - 2.0 * t)) * m[at + 1] \
        + (tt * (t - 1.0)) * hf_k1
    lo_seg = (k // seg) * seg
    start: NDArray[np.int64] = np.maximum(np.minimum(k - 1, np.minimum(lo_seg + seg, last) - 3), lo_seg)
    start = np.where(start + 3 > last, np.maximum(0, last - 3), start)
    x0 = u - start
    x1, x2, x3 = x0 - 1.0, x0 - 2.0, x0 - 3.0
    p01, p23 = x0 * x1, x2 * x3
    f = fq[(start + base)[:, None] + _STENCIL]
    out_q = ((x1 * p23) * f[:, 0] * (-1.0 / 6.0) + (x0 * p23) * f[:, 1] * 0.5 - (p01 * x3) * f[:, 2] * 0.5
             + (p01 * x2) * f[:, 3] * (1.0 / 6.0))
    return out_m, out_q


_STENCIL = np.arange(4)
_PAIR = np.arange(2)[:, None]  # the nodes j and j + 1, as rows


def _grid_reach(z: NDArray[np.float64], step: float, z_march: float, scan: bool) -> tuple[NDArray[np.int64], int, int]:
    """The grid of the estimates (nodes j h / 4): each point's nearest node, the scan's deepest node
    (``scan_depths`` down to z_march) and the deepest node any window reaches."""
    centre = np.rint(z / step).astype(np.int64)
    last_j = int(z_march / step)
    return centre, last_j, max(int(centre.max()), last_j if scan else 0) + _WINDOW


def _traces(tab: table.PatchTable, w: NDArray[np.float64], n: int, j_max: int) -> list:
    """The wall traces sigma_rz(R, j h_v) of the marches v = N/2, N, 2N from the table, each only as deep as the
    estimates' grid reaches (to node ``j_max`` of h / 4; an interpolation reads up to 3 nodes past its cell)."""
    return [tab.trace_of(w, v, min(tab.patch.trace_nodes(v), j_max // per + 5))
            for v, per in ((n // 2, 8), (n, 4), (2 * n, 2))]


def _estimates(tab: table.PatchTable, traces: list, n: int, z_trip: float, m_inf: float,
               z: NDArray[np.float64], reach_of: tuple[NDArray[np.int64], int, int], scan: bool):
    """The march's error estimates of f0 and fQ at the depths z from the table's three ``traces`` (N/2, N, 2N:
    ``_traces``), as ``lattice_numpy.windowed_estimates`` makes them, and with ``scan`` those of the
    converged-range scan (``lattice_numpy.scan_depths`` down to z_march): (e0, eq, z_scan, e0_scan, eq_scan),
    without the table's bound; e0_scan None without ``scan``.  ``reach_of``: ``_grid_reach``'s.

    The same numbers to rounding, from one interpolation per trace: a point's estimate is the larger of the
    observed-order estimate at it and at the grid nodes j h / 4 within 2 h of it; the grid's estimates are made
    once, at each node the points' windows or the scan reach (a node's lattice coordinate j / 8, j / 4, j / 2 in
    the three traces, exactly), and a scan depth is a grid node, whose window is the nodes j - 8 .. j + 8 (8
    steps of h / 4 are 2 h; the 9th is beyond): a running maximum of the grid's estimates, as a point's window is
    (its centre's running maximum over 15 nodes, and the 8th node on either side where it is within 2 h)."""
    h = z_trip / n
    step = h / 4.0
    centre, last_j, j_max = reach_of
    grid = np.arange(j_max + 1, dtype=np.float64)
    size = z.size
    # the three traces end to end, interpolated in one pass: each at the points (z / h_v) and at the grid
    # nodes (j / 8, j / 4, j / 2)
    vs = (n // 2, n, 2 * n)
    hv = [z_trip / v for v in vs]
    masses = []
    for s, h_v in zip(traces, hv):
        mass = np.empty_like(s)
        mass[0] = 0.0
        np.cumsum(h_v * (1.0 - 0.5 * _C_D * (s[1:] + s[:-1])), out=mass[1:])  # ``lattice_numpy._wall_mass``
        masses.append(mass)
    every = size + grid.size
    sizes = [s.size for s in traces]
    u = np.concatenate([part for h_v, per in zip(hv, (8.0, 4.0, 2.0)) for part in (z / h_v, grid / per)])
    steps = np.repeat(np.array(hv), every)
    segs = np.repeat(np.array(vs), every)
    lasts = np.repeat(np.array([tab.patch.trace_nodes(v) - 1 for v in vs]), every)
    bases = np.repeat(np.array([0, sizes[0], sizes[0] + sizes[1]]), every)
    out_m, out_q = _interpolate(u, steps, np.concatenate(masses), 1.0 - _C_D * np.concatenate(traces), segs, lasts,
                                bases)
    both = np.stack([out_m.reshape(3, every), out_q.reshape(3, every)])  # (f0 | fQ, trace, depth)
    e_all = lattice_numpy._bound(both[:, 0] - both[:, 1], both[:, 1] - both[:, 2])  # (2, depths)
    e_all[0] /= m_inf
    # a point's window: the nodes within 2 h of it, i.e. those of centre -+ 8 (9 steps are 2.25 h) where the 8th
    # on either side is within reach (the point sits up to half a step off its centre), and the 7 on either
    # side always (a node below 0 counts as node 0, which is then within reach: windowed_estimates' clamp)
    reach = 2.0 * h + 1e-12
    g = e_all[:, size:]
    half = _WINDOW - 1
    core = _running_max(g, half - 1, int(centre.max()) + 1)[:, centre]
    low, high = np.maximum(centre - half, 0), centre + half
    e0, eq = np.maximum(np.maximum(e_all[:, :size], core),
                        np.maximum(np.where(np.abs(low * step - z) <= reach, g[:, low], 0.0),
                                   np.where(np.abs(high * step - z) <= reach, g[:, high], 0.0)))
    if not scan:
        return e0, eq, z, None, None
    z_scan = np.arange(0, last_j + 1, dtype=np.float64) * step
    e0_scan, eq_scan = _running_max(g, half, last_j + 1)
    return e0, eq, z_scan, e0_scan, eq_scan


_WINDOW = lattice_numpy._WINDOW_STEPS


def _running_max(g: NDArray[np.float64], half: int, count: int) -> NDArray[np.float64]:
    """max(g[:, max(j - half, 0)], ..., g[:, j + half]) for j = 0 .. count - 1, row by row (a row holds
    count + half values at least): maxima over 1, 2, 4, ... values, doubled until the window is covered."""
    width = 2 * half + 1
    acc = np.concatenate([np.repeat(g[:, :1], half, axis=1), g[:, : count + half]], axis=1)
    span = 1
    while 2 * span <= width:
        acc = np.maximum(acc[:, :-span], acc[:, span:])  # acc[:, i]: the max over 2 span values from i
        span *= 2
    if span < width:  # the rest of the window: the max over [i, i + span) and over [i + width - span, i + width)
        acc = np.maximum(acc[:, : acc.shape[1] - (width - span)], acc[:, width - span:])
    return acc[:, :count]


def curve(xs: NDArray[np.float64], e1: float, e2: float, mu_w: float, dimension: int, n: int, tol: float,
          diagnostics: bool = True, estimates: bool = True, overloads: tuple = ()) -> solver.OslCurve | None:
    """``osl_curve`` without an axis length, from the table (None: not covered).  The values are those of
    ``values`` bit for bit; the error estimates and the converged range are the march's, from the three
    traces the table holds, plus the table's bound.  An overload's tension check needs the stress field,
    which the table does not hold: it is the march's own, from the one fine march it runs for it."""
    ready = prepared(xs, e1, e2, mu_w, dimension, n)
    if ready is None:
        return None
    (m_inf, sing, ch, _, z_budget, x_limit, z_march, z_run), tab = ready
    w = _weights(tab.patch, e1, e2, False)[0]
    if not estimates:
        f0, fq = _evaluate_at(ready, [w], xs, e1, e2, n, False)
        values_only = solver._values_only(xs, f0, fq, e1, e2, mu_w, dimension, n, tol, m_inf, sing, x_limit)
        return _tagged(values_only)
    # the three traces once, as deep as the points and the scan need
    z = np.minimum(xs * m_inf, z_march)
    reach_of = _grid_reach(z, ch.round_trip_depth / n / 4.0, z_march, diagnostics)
    traces = _traces(tab, w, n, reach_of[2])
    f0, fq = _evaluate_at(ready, [w], xs, e1, e2, n, False)
    f0_err, fq_err, z_scan, e0_scan, eq_scan = _estimates(tab, traces, n, ch.round_trip_depth, m_inf, z, reach_of,
                                                          diagnostics)
    if e0_scan is None:
        z_scan, e0_scan, eq_scan = z, f0_err, fq_err
    # the table's own interpolation error, on top of the march's estimate (conservative: both added)
    b0, bq = tab.bounds(z / ch.round_trip_depth, n)
    f0_err, fq_err = f0_err + b0, fq_err + bq
    b0, bq = tab.bounds(z_scan / ch.round_trip_depth, n)
    e0_scan, eq_scan = e0_scan + b0, eq_scan + bq
    z_limit = x_limit * m_inf
    f0_to_x = min(lattice_numpy.first_bad(z_scan, e0_scan, tol), z_limit) / m_inf
    fq_to_x = min(min(lattice_numpy.first_bad(z_scan, eq_scan, tol), z_limit) / m_inf, sing.field_unbounded_from_x)
    f0_ok = (f0_err <= tol) & (xs <= x_limit)
    fq_ok = (fq_err <= tol) & (xs < sing.field_unbounded_from_x) & (xs <= x_limit)
    warnings: list[str] = []
    beyond = xs > x_limit
    if beyond.any():  # not reached: a covered point lies above the validity depth (the patch's depth)
        f0_ok, fq_ok = f0_ok & ~beyond, fq_ok & ~beyond
        warnings.append(solver._beyond_warning(x_limit, sing, z_budget / m_inf))
    return solver.OslCurve(
        x=xs, f0=f0, fq=fq, f0_error=f0_err, fq_error=fq_err, f0_converged=f0_ok, fq_converged=fq_ok,
        f0_converged_to_x=f0_to_x, fq_converged_to_x=fq_to_x, eta1=e1, eta2=e2, mu_w=mu_w,
        dimension=dimension, resolution=n, tolerance=tol, m_inf_unit=m_inf, singular=sing,
        balance_residual=None, solver="table", warnings=tuple(warnings),
        tension=_tension(xs, e1, e2, mu_w, n, m_inf, sing, ch, z_march, z_run, overloads),
    )


def _tension(xs, e1, e2, mu_w, n, m_inf, sing, ch, z_march, z_run, overloads) -> tuple[solver.TensionCheck, ...]:
    """The tension check of ``solver._lattice_curve``, from the fine march alone (its tension outputs do not
    depend on the other marches or on the probes)."""
    if not overloads:
        return ()
    z_req = float(xs.max(initial=0.0)) * m_inf
    z_field = min(z_march, sing.field_unbounded_from_x * m_inf)
    z_focus = 1.0 / ch.c_minus_abs
    pairs = [q if isinstance(q, tuple) else (q, z_req / m_inf) for q in overloads]
    q_t = np.array([require_non_negative("overload", q) for q, _ in pairs], dtype=np.float64) * m_inf
    z_t = np.array([min(x_q * m_inf, z_field, z_focus) for _, x_q in pairs], dtype=np.float64)
    kernels = solver._kernels(solver._lattice_nodes(ch.c_plus, ch.round_trip_depth, 2 * n, z_run))
    none = np.zeros(0)
    fine = solver._march(e1, e2, mu_w, 3, 2 * n, z_run, none, q_t, z_t, kernels)
    t = fine.tension  # (min, r, z) x overload x (axis region, bulk), as the solver's curve reads it
    return tuple(solver.TensionCheck(q / m_inf, *solver._region_min(t[0, i, 0], t[1, i, 0], t[2, i, 0], m_inf),
                                     *solver._region_min(t[0, i, 1], t[1, i, 1], t[2, i, 1], m_inf),
                                     checked_to_x=min(x_q, z_focus / m_inf), past_focus=x_q > z_focus / m_inf)
                 for i, (q, (_, x_q)) in enumerate(zip(q_t, pairs)))


def _tagged(c: solver.OslCurve) -> solver.OslCurve:
    return c.replace(solver="table")


def values(xs: NDArray[np.float64], e1: float, e2: float, mu_w: float, dimension: int,
           n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """``osl_values`` from the table (None: not covered)."""
    got = _evaluate(xs, e1, e2, mu_w, dimension, n, False)
    return None if got is None else (got[0], got[1])


def values_and_gradient(xs: NDArray[np.float64], e1: float, e2: float, mu_w: float, dimension: int, n: int,
                        with_x: bool = False):
    """(f0, fQ, d f0 / d (eta1, eta2), d fQ / d (eta1, eta2)) at fixed x from the table, the gradients of shape
    (2, len(xs)); with ``with_x`` also d f0 / dx and d fQ / dx.  None where the table does not answer.  The
    values are those of ``values``; the derivatives are exact for them (the table's series differentiated,
    then the trace integral and the interpolation)."""
    got = _evaluate(xs, e1, e2, mu_w, dimension, n, True)
    if got is None:
        return None
    return got if with_x else got[:4]


def _evaluate(xs: NDArray[np.float64], e1: float, e2: float, mu_w: float, dimension: int, n: int, gradient: bool):
    """The values (f0, fQ), and with ``gradient`` their derivatives in (eta1, eta2) and x, from the nodes the
    points need alone: the interpolation of ``lattice_numpy.interpolate`` (cubic Hermite for M_e with the
    nodal fQ as its slope, a 4-node Lagrange stencil inside the round trip for fQ) on the Richardson trace."""
    ready = prepared(xs, e1, e2, mu_w, dimension, n)
    if ready is None:
        return None
    return _evaluate_at(ready, _weights(ready[1].patch, e1, e2, gradient), xs, e1, e2, n, gradient)


def _evaluate_at(ready, ws: list[NDArray[np.float64]], xs: NDArray[np.float64], e1: float, e2: float, n: int,
                 gradient: bool):
    """``_evaluate`` where the table answers (``ready``: ``prepared``'s), with the bases' products ``ws``."""
    (m_inf, _, ch, _, _, x_limit, z_march, _), tab = ready
    patch = tab.patch
    last = patch.trace_nodes(n) - 1
    z_trip = ch.round_trip_depth
    h = z_trip / n
    zx = xs * m_inf
    clamped = zx > z_march
    z = np.minimum(zx, z_march)
    u = z / h
    j = np.minimum(u.astype(np.int64), last - 1)
    t = u - j
    lo_seg = (j // n) * n
    first = np.maximum(np.minimum(j - 1, np.minimum(lo_seg + n, last) - 3), lo_seg)
    deepest = int(z_march / h)  # the deepest point's node (z_march: the deepest depth asked, within the limit)
    if deepest + 3 > last:  # the trace's last nodes: the stencil ends there
        first = np.where(first + 3 > last, max(0, last - 3), first)
    size = xs.size
    # the rows of the points' nodes: sigma at j, j + 1 and the 4-node stencil, the mass part at j, j + 1, and a
    # matrix-vector product per basis (value, d/da, d/dd): for many points every node down to the deepest once
    # (one contiguous block of rows), then the points' ones
    top = min(deepest + 4, last + 1)  # j + 1 and first + 3 at most (first <= j <= deepest)
    rows_c, _ = tab.richardson(n, top)
    at_j = j + _PAIR
    wanted = np.concatenate([at_j, first + _STENCIL[:, None]]).ravel()  # j, j + 1, the stencil's 4
    if 8 * size < 2 * top:  # few points (a fit's): their 8 rows each, gathered (a row's product is the same bits)
        block = np.concatenate([rows_c[wanted, 0], rows_c[at_j.ravel(), 1]])
        where_sig, where_mas = slice(0, 6 * size), slice(6 * size, 8 * size)
    else:
        block = rows_c[:top].reshape(2 * top, -1)
        where_sig, where_mas = 2 * wanted, 2 * at_j.ravel() + 1
    nodal = np.empty((len(ws), block.shape[0]))  # (bases, rows)
    for i, w in enumerate(ws):
        np.matmul(block, w, out=nodal[i])
    sig = nodal[:, where_sig].reshape(-1, 6, size)
    mas = nodal[:, where_mas].reshape(-1, 2, size)
    # nodal fQ at (j, j+1, stencil) and M_e at (j, j+1), for each row (value, d/da, d/dd at fixed h)
    big_f = -_C_D * sig
    big_f[0] += 1.0
    big_m = h * mas
    big_m[0] += h * at_j  # M_e / h = j + the mass part
    # cubic Hermite (M_e, slope fQ) and the Lagrange stencil (fQ), as matrices on the powers of t and tt (with
    # the gradient, their t-derivatives in the same products)
    powers_t = t ** _POWERS
    powers_tt = (u - first) ** _POWERS
    if gradient:
        both = _HERMITE_BOTH @ powers_t
        herm, slope = both[:4], both[4:]  # (4, points): the weights of M_j, h F_j, M_j+1, h F_j+1
        both = _LAGRANGE_BOTH @ powers_tt
        basis, basis_slope = both[:4], both[4:]
    else:
        herm = _HERMITE @ powers_t
        basis = _LAGRANGE @ powers_tt
    big_h = herm[0] * big_m[:, 0] + herm[2] * big_m[:, 1] + h * (herm[1] * big_f[:, 0] + herm[3] * big_f[:, 1])
    fq_rows = (basis * big_f[:, 2:]).sum(axis=1)
    f0, fq = big_h[0] / m_inf, fq_rows[0]
    if not gradient:
        if (xs > x_limit).any():
            f0, fq = np.where(xs > x_limit, 1.0, f0), np.where(xs > x_limit, 0.0, fq)
        return f0, fq
    # the chain to (eta1, eta2): the coordinates (a, d), the step h = Z / n (M_e is of degree 1 in h at
    # fixed sigma: d/dh = M_e / h), the point's lattice coordinate u = x M_inf / h, and M_inf
    root = math.sqrt(e2 * e2 + 4.0 * e1)
    la, lb = math.log(patch.eta1_range[0]), math.log(patch.eta1_range[1])
    scale_d = 2.0 / (root**3 * (patch.delta_range[1] - patch.delta_range[0]))
    # d/d(eta1, eta2) of a, d, h and M_inf, as (2, 1) columns
    da, dd, dh, dm_inf = np.array([[2.0 / ((lb - la) * e1), -2.0 * e2 * scale_d,
                                    (2.0 / (root * e1) - root / (e1 * e1)) / n, -m_inf / e1],
                                   [0.0, 4.0 * e1 * scale_d, e2 / (root * e1) / n, -1.0 / (3.0 * e1)]]).T[:, :, None]
    du = dm_inf * (np.where(clamped, 0.0, xs) / h) - dh * (u / h)  # d(z / h), (2, points)
    dh_du = slope[0] * big_m[0, 0] + slope[2] * big_m[0, 1] + h * (slope[1] * big_f[0, 0] + slope[3] * big_f[0, 1])
    fq_u = (basis_slope * big_f[0, 2:]).sum(axis=0)
    dbig_h = dh_du * du + da * big_h[1] + dd * big_h[2] + dh * (big_h[0] / h)
    df0 = dbig_h / m_inf - dm_inf * (big_h[0] / (m_inf * m_inf))
    dfq = fq_u * du + da * fq_rows[1] + dd * fq_rows[2]
    du_dx = np.where(clamped, 0.0, m_inf / h)
    f0_x, fq_x = dh_du * du_dx / m_inf, fq_u * du_dx
    beyond = xs > x_limit
    if beyond.any():
        f0, fq = np.where(beyond, 1.0, f0), np.where(beyond, 0.0, fq)
        df0, dfq = np.where(beyond, 0.0, df0), np.where(beyond, 0.0, dfq)
        f0_x, fq_x = np.where(beyond, 0.0, f0_x), np.where(beyond, 0.0, fq_x)
    return f0, fq, df0, dfq, f0_x, fq_x

_POWERS = np.arange(4.0)[:, None]  # t^0 .. t^3 as rows
# cubic Hermite on [0, 1] (h00, h10, h01, h11) and their t-derivatives, on the powers 1, t, t^2, t^3
_HERMITE = np.array([[1.0, 0.0, -3.0, 2.0], [0.0, 1.0, -2.0, 1.0], [0.0, 0.0, 3.0, -2.0], [0.0, 0.0, -1.0, 1.0]])
_HERMITE_SLOPE = np.array([[0.0, -6.0, 6.0, 0.0], [1.0, -4.0, 3.0, 0.0], [0.0, 6.0, -6.0, 0.0], [0.0, -2.0, 3.0, 0.0]])
# the 4-node Lagrange weights on the nodes 0, 1, 2, 3 and their derivatives, on the same powers
_LAGRANGE = np.array([[1.0, -11.0 / 6.0, 1.0, -1.0 / 6.0], [0.0, 3.0, -2.5, 0.5],
                      [0.0, -1.5, 2.0, -0.5], [0.0, 1.0 / 3.0, -0.5, 1.0 / 6.0]])
_LAGRANGE_SLOPE = np.array([[-11.0 / 6.0, 2.0, -0.5, 0.0], [3.0, -5.0, 1.5, 0.0],
                            [-1.5, 4.0, -1.5, 0.0], [1.0 / 3.0, -1.0, 0.5, 0.0]])
_HERMITE_BOTH, _LAGRANGE_BOTH = np.vstack([_HERMITE, _HERMITE_SLOPE]), np.vstack([_LAGRANGE, _LAGRANGE_SLOPE])


def _basis_and_derivative(t: float, n: int, derivative: bool = True) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """T_0..T_{n-1} at t in [-1, 1] (cos k theta, t = cos theta) and, with ``derivative``, their derivatives
    k sin(k theta) / sin(theta) (k^2 and (-1)^(k+1) k^2 at the ends)."""
    theta = math.acos(min(max(t, -1.0), 1.0))
    k = np.arange(n)
    val = np.cos(k * theta)
    if not derivative:
        return val, val[:0]
    sin = math.sin(theta)
    if sin < 1e-6:  # at an end of the interval (a node of the Lobatto grid can sit there)
        return val, (k * k) * (1.0 if t > 0 else -(-1.0) ** k)
    return val, k * np.sin(k * theta) / sin
