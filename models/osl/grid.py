"""Regularised OSL solver: semi-Lagrangian characteristics on a uniform (r, z) grid (compiled).

Used when an axis regularisation length ell > 0 is asked for, and by the tests as an independent
second method (with ell = 0) for the lattice solver.  Same dimensionless units and equations as
``_osl_lattice`` (R = 1, rho g = 1, z down, compression positive).

Scheme (docs/theory/osl.md, 'Numerical schemes'): radial nodes r_j = j/N; depth step dz = dr / max(c+, |c-|), so the
faster family moves exactly one cell and the slower one is linearly interpolated at its foot;
trapezoidal source eta1 (1 - S/r) along each characteristic, implicit in the new S; wall
w- = rho_w w+; axis w+ = w-, with S/r at the axis taken implicitly as S/r at r_1 on the new level.
First order (linear interpolation), hence Richardson with order 1 between N and 2N.

Regularisation ("ray broadening", docs/theory/osl.md, 'Axis focusing'): after each depth step, w+ and w- are
diffused over r with diffusivity ell |c+-| chi(r), chi = 1 for r < 0.15 R falling linearly to 0 at
0.25 R (wall and bulk untouched), in the non-conservative form kappa d_r^2 w with the axis value
held (backward Euler, tridiagonal).  That form leaves any w linear in r unchanged: the hydrostatic
top state and the deep state (docs/theory/osl.md, 'Deep asymptote') are exact fixed points, so
the regularised column still saturates at the analytic M_inf and its shallow part is untouched;
only the curvature that axis focusing builds up is smoothed.
The physical motivation is the diffusive width of stress rays in disordered packings (Claudin et
al. 1998); ell of about one grain diameter.  This is a modelling choice, recorded with every result.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from models.osl.params import characteristics, m_inf_unit, singular_depths


@numba.njit(cache=True)
def _tridiag(lo, di, up, rhs):  # pragma: no cover - compiled
    n = di.size
    c = np.empty(n)
    d = np.empty(n)
    c[0] = up[0] / di[0]
    d[0] = rhs[0] / di[0]
    for i in range(1, n):
        den = di[i] - lo[i] * c[i - 1]
        c[i] = up[i] / den if i < n - 1 else 0.0
        d[i] = (rhs[i] - lo[i] * d[i - 1]) / den
    x = np.empty(n)
    x[n - 1] = d[n - 1]
    for i in range(n - 2, -1, -1):
        x[i] = d[i] - c[i] * x[i + 1]
    return x


@numba.njit(cache=True)
def _diffuse(w, kappa_max, dz, n, j_end):  # pragma: no cover - compiled
    """Backward Euler for d_z w = kappa(r) d_r^2 w on nodes 1..j_end-1, w fixed at 0 and j_end.

    The non-conservative form kappa d_r^2 leaves every profile linear in r unchanged, whatever
    kappa(r) does: the top (hydrostatic) state and the deep state (docs/theory/osl.md, 'Deep
    asymptote') are both linear in r in the Riemann variables, so only the curvature that axis
    focusing builds up is smoothed.
    """
    dr = 1.0 / n
    m = j_end - 1
    if m < 1:
        return
    lo = np.zeros(m)
    di = np.ones(m)
    up = np.zeros(m)
    rhs = np.empty(m)
    for i in range(m):
        j = i + 1
        r = j * dr
        k = kappa_max * min(1.0, max(0.0, (0.25 - r) / 0.1))
        c = dz * k / (dr * dr)
        lo[i] = -c
        up[i] = -c
        di[i] = 1.0 + 2.0 * c
        rhs[i] = w[j]
    rhs[0] += -lo[0] * w[0]
    rhs[m - 1] += -up[m - 1] * w[j_end]
    lo[0] = 0.0
    up[m - 1] = 0.0
    new = _tridiag(lo, di, up, rhs)
    for i in range(m):
        w[i + 1] = new[i]


@numba.njit(cache=True)
def march_grid(eta1, cp, am, mu_w, three_d, n, z_max, ell):  # pragma: no cover - compiled
    """Return (dz, wall_s) marching to z_max; wall_s[k] = S at the wall at depth k dz."""
    cpm = cp + am
    dr = 1.0 / n
    dz = dr / max(cp, am)
    rho_w = (1.0 - mu_w * cp) / (1.0 + mu_w * am)
    n_lev = int(math.ceil(z_max / dz)) + 1
    geo = 1.0 if three_d else 0.0
    wp = np.zeros(n + 1)
    wm = np.zeros(n + 1)
    s = np.zeros(n + 1)
    p = np.zeros(n + 1)
    sr = np.zeros(n + 1)  # S/r (axis: closure value)
    nwp = np.zeros(n + 1)
    nwm = np.zeros(n + 1)
    ns = np.zeros(n + 1)
    wall_s = np.zeros(n_lev + 1)
    fp = cp * dz / dr  # + foot offset in cells (<= 1)
    fm = am * dz / dr  # - foot offset in cells (<= 1)
    kappa_p = ell * cp  # diffusivity ell |c+-| for each family (docs/theory/osl.md, 'Axis focusing')
    kappa_m = ell * am
    j_end = min(n - 1, int(math.ceil(0.25 * n)) + 1)
    for lev in range(1, n_lev + 1):
        # nodes 1..n: + foot at r_j - fp dr (between j-1 and j), - foot at r_j + fm dr
        for j in range(n, 0, -1):
            r = j * dr
            wpf = (1.0 - fp) * wp[j] + fp * wp[j - 1]
            srp = ((1.0 - fp) * sr[j] + fp * sr[j - 1]) * geo
            a_ = wpf + 0.5 * dz * eta1 * ((1.0 - srp) + 1.0)
            alpha = 0.5 * dz * eta1 / r * geo
            if j == n:
                wpn = a_ / (1.0 + alpha * (1.0 - rho_w) / cpm)
                nwp[j] = wpn
                nwm[j] = rho_w * wpn
                ns[j] = (1.0 - rho_w) * wpn / cpm
                continue
            wmf = (1.0 - fm) * wm[j] + fm * wm[j + 1]
            srm = ((1.0 - fm) * sr[j] + fm * sr[j + 1]) * geo
            b_ = wmf + 0.5 * dz * eta1 * ((1.0 - srm) + 1.0)
            beta = alpha
            sj = (a_ - b_) / (cpm + alpha - beta)
            nwp[j] = a_ - alpha * sj
            nwm[j] = b_ - beta * sj
            ns[j] = sj
        # axis: w+ = w-; - foot between r_0 and r_1; S/r at the axis = S_1/r_1 on the new level
        sig_ax = ns[1] / dr * geo
        wmf = (1.0 - fm) * wm[0] + fm * wm[1]
        srm = ((1.0 - fm) * sr[0] + fm * sr[1]) * geo
        w_ax = wmf + 0.5 * dz * eta1 * ((1.0 - srm) + (1.0 - sig_ax))
        nwp[0] = w_ax
        nwm[0] = w_ax
        ns[0] = 0.0
        for j in range(n + 1):
            wp[j] = nwp[j]
            wm[j] = nwm[j]
            s[j] = ns[j]
            p[j] = (cp * wm[j] + am * wp[j]) / (eta1 * cpm)
        if kappa_p > 0.0:
            _diffuse(wp, kappa_p, dz, n, j_end)
            _diffuse(wm, kappa_m, dz, n, j_end)
            for j in range(1, j_end):
                s[j] = (wp[j] - wm[j]) / cpm
                p[j] = (cp * wm[j] + am * wp[j]) / (eta1 * cpm)
        for j in range(1, n + 1):
            sr[j] = s[j] / (j * dr)
        sr[0] = sr[1]
        wall_s[lev] = s[n]
    return dz, wall_s



def grid_wall_trace(
    eta1: float, eta2: float, mu_w: float, dimension: int, n: int, z_max: float, ell: float
) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """Return (dz, wall S, M_e / mass unit) at depths k dz, marched to z_max (units of R)."""
    ch = characteristics(eta1, eta2)
    dz, s = march_grid(eta1, ch.c_plus, ch.c_minus_abs, mu_w, dimension == 3, n, z_max, ell)
    c_d = 2.0 if dimension == 3 else 1.0
    m = np.empty_like(s)
    m[0] = 0.0
    np.cumsum(dz * (1.0 - 0.5 * c_d * (s[1:] + s[:-1])), out=m[1:])
    return dz, s, m


def regularised_curve(xs, e1, e2, mu_w, dimension, n, tol, overloads, ell, x_cap):
    """The fields of an ``OslCurve`` from the regularised grid solver at N and 2N (Richardson, order 1).

    Marched no deeper than ``x_cap``.  The solver (``models.osl.solver``) owns the result type and
    builds it: this module imports nothing of it, so the two form no import cycle."""
    m_inf = m_inf_unit(e1, e2, mu_w, dimension)
    x_max = min(float(xs.max(initial=0.0)), x_cap)
    z_max = x_max * m_inf
    c_d = 2.0 if dimension == 3 else 1.0
    results = []
    for nn in (n, 2 * n):
        dz, s, m = grid_wall_trace(e1, e2, mu_w, dimension, nn, z_max + 2.0 / nn, ell)
        depth = np.arange(s.size) * dz
        z = np.minimum(xs, x_max) * m_inf
        results.append((np.interp(z, depth, m) / m_inf, np.interp(z, depth, 1.0 - c_d * s)))
    (f0_c, fq_c), (f0_f, fq_f) = results
    f0, fq = 2.0 * f0_f - f0_c, 2.0 * fq_f - fq_c
    f0_err, fq_err = np.abs(f0_f - f0_c), np.abs(fq_f - fq_c)
    beyond = xs > x_max
    f0, fq = np.where(beyond, 1.0, f0), np.where(beyond, 0.0, fq)
    f0_ok, fq_ok = (f0_err <= tol) & ~beyond, (fq_err <= tol) & ~beyond
    warnings = [f"axis regularisation length {ell:g} R (ray broadening near the axis) was used"]
    if overloads:
        warnings.append("the regularised solver does not check the combined field for tension: no "
                        "compatibility verdict for the overloads")
    examined = float(xs.max(initial=0.0))
    return dict(
        x=xs, f0=f0, fq=fq, f0_error=f0_err, fq_error=fq_err, f0_converged=f0_ok, fq_converged=fq_ok,
        f0_converged_to_x=float(xs[~f0_ok].min()) if (~f0_ok).any() else examined,
        fq_converged_to_x=float(xs[~fq_ok].min()) if (~fq_ok).any() else examined,
        eta1=e1, eta2=e2, mu_w=mu_w, dimension=dimension, resolution=n, tolerance=tol, m_inf_unit=m_inf,
        singular=singular_depths(e1, e2, mu_w, dimension), balance_residual=None, axis_length_r=ell,
        solver="grid-regularised", tension=(), warnings=tuple(warnings),
    )
