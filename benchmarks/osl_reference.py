"""An independent OSL-3D solver, the reference the speed benchmark compares ``models.osl`` against.

Written from the equations alone, sharing no code with ``models/osl`` (it imports nothing from
``models``), so that the benchmark's ratios are against a second method, not against the code under
test.  The method differs from the repository's lattice march too: a semi-Lagrangian method of
characteristics on a uniform radial grid (N cells, r_j = j R / N) in the Riemann variables

    w+- = eta1 P + c+- S,    d w+- / dz = eta1 (rho g - S / r)   along  dr/dz = c+-,
    c+- = (eta2 +- sqrt(eta2^2 + 4 eta1)) / 2,

with P = sigma_zz, S = sigma_rz, z down, rho = g = R = 1.  The depth step is dz = dr / max(c+, |c-|),
so the faster family's foot lands on a node; the other's (a fraction of a cell away) is interpolated
by a cubic through four nodes.  The source is integrated by the trapezoid rule
along each characteristic; both families carry the same source, so S at the new level,
(w+ - w-) / (c+ - c-), is explicit and the scheme needs no iteration.  S / r on the axis is closed
with the new level's S_1 / r_1 (implicit in the level: an explicit closure with the old level's value
grows an odd-even axis mode).  Boundaries: top w+- = 0 (free surface); axis S = 0, i.e. w+ = w-;
wall w- = rho_w w+ with rho_w = (1 - mu_w c+) / (1 - mu_w c-) (sigma_rz = mu_w sigma_rr, friction
acting upward).

Only gravity is marched.  The coefficients do not depend on z, so fQ = d f0 / dx exactly, and

    fQ(H) = 1 - 2 S(R, H),    M_e(H) / (rho pi R^3) = H - 2 int_0^H S(R, z) dz   (global balance),

f0 = M_e / M_inf with M_inf / (rho pi R^3) = (1 / (2 mu_w) - eta2 / 3) / eta1 (the deep asymptote).
Values between levels come from cubic Hermite interpolation of M_e with slope fQ.  One march, no
error estimate, no validity flags: a reference for cost and values, not a replacement of the model.

    python -m benchmarks.osl_reference     # prints f0, fQ of Table 1 row 1 at a few depths
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

REFERENCE_N = 128


def reference_m_inf_unit(eta1: float, eta2: float, mu_w: float) -> float:
    """M_inf / (rho pi R^3) of OSL-3D: (1 / (2 mu_w) - eta2 / 3) / eta1."""
    return (0.5 / mu_w - eta2 / 3.0) / eta1


def reference_curve(x: NDArray[np.float64], eta1: float, eta2: float, mu_w: float,
                    n: int = REFERENCE_N) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(f0, fQ) of OSL-3D at x = M_t / M_inf from one march at n radial cells."""
    root = math.sqrt(eta2 * eta2 + 4.0 * eta1)
    c_p, c_m = 0.5 * (eta2 + root), 0.5 * (eta2 - root)  # c_m < 0: the incoming family
    dc = c_p - c_m
    rho_w = (1.0 - mu_w * c_p) / (1.0 - mu_w * c_m)
    m_inf = reference_m_inf_unit(eta1, eta2, mu_w)
    z_req = np.asarray(x, dtype=np.float64) * m_inf
    dr = 1.0 / n
    dz = dr / max(c_p, -c_m)  # the faster family's foot lands on a node, the other's within a cell
    levels = int(math.ceil(float(z_req.max(initial=0.0)) / dz)) + 2
    r = np.arange(n + 1) * dr
    inv_r = np.zeros(n + 1)
    inv_r[1:] = 1.0 / r[1:]
    nodes = np.arange(n + 1, dtype=np.float64)
    # feet of the outgoing family (nodes 1..n) and of the incoming one (nodes 0..n-1), in cells
    take_p, lag_p = _stencils(nodes[1:] - c_p * dz / dr, n)
    take_m, lag_m = _stencils(nodes[:-1] - c_m * dz / dr, n)
    half = 0.5 * dz * eta1
    kappa = (1.0 - rho_w) / dc  # S at the wall = kappa w+
    wp = np.zeros(n + 1)
    wm = np.zeros(n + 1)
    g = np.ones(n + 1)  # the source over eta1: 1 - S / r (rho g = 1)
    s_wall = np.zeros(levels + 1)
    s_new = np.zeros(n + 1)
    for k in range(1, levels + 1):
        a_p = (lag_p * (wp[take_p] + half * g[take_p])).sum(axis=0)  # w+ + half source at the feet, nodes 1..n
        a_m = (lag_m * (wm[take_m] + half * g[take_m])).sum(axis=0)  # w- likewise, nodes 0..n-1
        s_new[1:n] = (a_p[:n - 1] - a_m[1:n]) / dc  # interior: the sources cancel in w+ - w-
        g_new = 1.0 - s_new * inv_r
        g_new[0] = 1.0 - s_new[1] * inv_r[1]  # the axis closure, at the new level
        wp_wall = (a_p[n - 1] + half) / (1.0 + half * kappa)  # wall: w+ = a_p + half (1 - kappa w+)
        s_new[n] = kappa * wp_wall
        g_new[n] = 1.0 - s_new[n]
        wp_new = np.empty(n + 1)
        wm_new = np.empty(n + 1)
        wp_new[1:] = a_p + half * g_new[1:]
        wm_new[:n] = a_m + half * g_new[:n]
        wp_new[n] = wp_wall
        wm_new[n] = rho_w * wp_wall
        wp_new[0] = wm_new[0]  # axis: S = 0
        wp, wm, g = wp_new, wm_new, g_new
        s_wall[k] = s_new[n]
    fq_nodes = 1.0 - 2.0 * s_wall
    m_nodes = np.zeros(levels + 1)
    m_nodes[1:] = np.cumsum(dz * 0.5 * (fq_nodes[1:] + fq_nodes[:-1]))  # d M_e / dz = 1 - 2 S(R)
    m_e, fq = _hermite(z_req, dz, m_nodes, fq_nodes)
    return m_e / m_inf, fq


def _stencils(feet: NDArray[np.float64], n: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Node indices (4, len(feet)) and Lagrange weights of the cubic through the four nodes around each
    foot (positions in cells, within [0, n]); the stencil is shifted inward at the axis and the wall."""
    base = np.clip(np.floor(feet).astype(np.int64), 1, n - 2)
    u = feet - base
    take = base[None, :] + np.arange(-1, 3)[:, None]
    lag = np.stack([-u * (u - 1) * (u - 2) / 6, (u + 1) * (u - 1) * (u - 2) / 2,
                    -(u + 1) * u * (u - 2) / 2, (u + 1) * u * (u - 1) / 6])
    return take, lag


def _hermite(z: NDArray[np.float64], h: float, y: NDArray[np.float64],
             dy: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Cubic Hermite interpolation of nodal values y (slopes dy, nodes at k h) and its derivative."""
    k = np.clip(np.floor(z / h).astype(np.int64), 0, y.size - 2)
    u = z / h - k
    h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
    val = h00 * y[k] + h10 * h * dy[k] + h01 * y[k + 1] + h11 * h * dy[k + 1]
    d00, d10, d01, d11 = 6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u
    der = (d00 * y[k] + d01 * y[k + 1]) / h + d10 * dy[k] + d11 * dy[k + 1]
    return val, der


if __name__ == "__main__":
    xs = np.array([0.1, 0.5, 1.0, 1.5, 3.0])
    f0, fq = reference_curve(xs, 0.55, 1.03, math.tan(math.radians(22.0)))
    for x, a, b in zip(xs, f0, fq):
        print(f"x = {x:.2f}  f0 = {a:.6f}  fQ = {b:.6f}")
