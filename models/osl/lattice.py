"""Second-order march of the OSL gravity problem on its characteristic lattice (compiled).

Dimensionless units: R = 1 (bin radius / slab half-width), rho g = 1, z down from the free
surface, compression positive.  Unknowns P = sigma_zz, S = sigma_rz; Riemann variables
w+- = eta1 P + c+- S travel along dr/dz = c+- with dw+-/dz = eta1 (1 - S/r) in 3D (eta1 in 2D).

The lattice.  With xi = z - r/c+ (constant on + characteristics) and zeta = z + r/|c-| (constant
on - characteristics), nodes sit on xi = a h - 1/c+, zeta = b h with h = Z/N, Z = 1/c+ + 1/|c-|.
In (row a, column j = b - a) form, node (a, j) is at r_j = j/N and depth

    z(a, j) = a h - (N - j) dz+,     dz+ = 1/(N c+),  dz- = 1/(N |c-|),  h = dz+ + dz-,

so row a is one + characteristic from the axis (j = 0) to the wall (j = N, depth a h), node (a, j)
is reached from (a, j-1) along + (depth step dz+) and from (a-1, j+1) along - (depth step dz-),
and the top corner (r = 1, z = 0) is the node (0, N).  Every front the corner emits, and all its
reflections on the axis and the wall, lie on lattice lines: the solution is smooth inside each
cell, which is what makes the trapezoidal source second order.  Wall nodes are at depths k h and
the k-th return of the corner front to the wall is at depth k Z = k N h.

Per node: trapezoidal (implicit) source along both characteristics, solved exactly (the scheme is
linear); wall w- = rho_w w+ (the w-form of sigma_rz = mu_w sigma_rr, regular at mu_w eta2 = 1);
axis w+ = w- with S/r at the axis closed implicitly by interpolating S/r at r_1 between the rows
above and below (the explicit closure has a growing odd-even mode, docs/theory/osl.md, 'Numerical schemes').
Characteristics that start above the first node of a column are traced to the free surface
(P = S = 0 there).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def march(eta1, cp, am, mu_w, three_d, n, z_max, probe_z, q_tension, z_tension_max):  # pragma: no cover - compiled
    """March the gravity problem to depth ``z_max``; ``cp`` = c+ > 0, ``am`` = |c-| > 0.

    Returns (h, wall_s, probe_p, probe_s, tension_min, tension_r, tension_z):
    wall_s[k] = S at the wall at depth k h; probe_p/probe_s[i, j] = P, S at (r_j, probe_z[i])
    (probe_z sorted, <= z_max); tension_min[m] = min over nodes with z <= z_tension_max of the
    combined P + q P_q with q = q_tension[m] and P_q = dP/dz (the overload field with q = rho g),
    at (tension_r[m], tension_z[m]); column 0 of these arrays is the near-axis region r < 0.1 R
    (where the corner front focuses), column 1 the rest of the column.
    """
    cpm = cp + am  # c+ - c-
    dzp = 1.0 / (n * cp)
    dzm = 1.0 / (n * am)
    h = dzp + dzm
    rho_w = (1.0 - mu_w * cp) / (1.0 + mu_w * am)
    n_rows = int(math.ceil((z_max + 1.0 / cp) / h)) + 1

    wall_s = np.zeros(n_rows + 1)
    n_probe = probe_z.size
    probe_p = np.zeros((n_probe, n + 1))
    probe_s = np.zeros((n_probe, n + 1))
    next_probe = np.zeros(n + 1, dtype=np.int64)
    n_q = q_tension.size
    tension_min = np.full((n_q, 2), np.inf)
    tension_r = np.zeros((n_q, 2))
    tension_z = np.zeros((n_q, 2))

    # Row a = 0 holds only the corner node (0, N), where everything is zero for q = 0.
    wp_prev = np.zeros(n + 1)
    wm_prev = np.zeros(n + 1)
    s_prev = np.zeros(n + 1)
    p_prev = np.zeros(n + 1)
    ok_prev = np.zeros(n + 1, dtype=np.bool_)
    ok_prev[n] = True
    wp = np.zeros(n + 1)
    wm = np.zeros(n + 1)
    s = np.zeros(n + 1)
    p = np.zeros(n + 1)
    ok = np.zeros(n + 1, dtype=np.bool_)
    inv_r = np.zeros(n + 1)
    for j in range(1, n + 1):
        inv_r[j] = n / j
    geo = 1.0 if three_d else 0.0
    # interior nodes whose characteristics both come from lattice nodes share these constants
    alpha_c = np.zeros(n + 1)
    beta_c = np.zeros(n + 1)
    inv_den = np.zeros(n + 1)
    for j in range(1, n + 1):
        alpha_c[j] = 0.5 * dzp * eta1 * inv_r[j] * geo
        beta_c[j] = 0.5 * dzm * eta1 * inv_r[j] * geo
        inv_den[j] = 1.0 / (cpm + alpha_c[j] - beta_c[j])
    inv_e1cpm = 1.0 / (eta1 * cpm)
    src_p = dzp * eta1  # trapezoid of eta1 * 1 over a full + step
    src_m = dzm * eta1
    track = probe_z.size > 0 or q_tension.size > 0

    for a in range(1, n_rows + 1):
        # first column whose node in this row is at or below the surface
        j0 = 0
        if a * h < n * dzp:
            j0 = int(math.ceil(n - a * h / dzp - 1e-9))
            while j0 > 0 and a * h - (n - j0 + 1) * dzp >= 0.0:
                j0 -= 1
            while a * h - (n - j0) * dzp < 0.0:
                j0 += 1
            for j in range(j0):
                ok[j] = False
        j = j0
        while j <= n:
            z = a * h - (n - j) * dzp
            dm = 0.0
            wm0 = 0.0
            sm0 = 0.0
            # incoming - characteristic (for j < n): from (a-1, j+1) or from the surface
            if j < n:
                if ok_prev[j + 1] and z - dzm >= 0.0:
                    dm = dzm
                    wm0 = wm_prev[j + 1]
                    sm0 = s_prev[j + 1] * inv_r[j + 1] * geo
                else:
                    dm = z
                    wm0 = 0.0
                    sm0 = 0.0
            if j == 0:
                # axis: w+ = w-, S = 0; S/r at the axis = interpolation of S/r at r_1 between the
                # point above (row a-1 or the surface) and the node (a, 1) below, solved jointly.
                z_up = z - dm
                s_up = sm0 if dm == dzm else 0.0  # S/r at r_1 above (on the - predecessor)
                lam = dzp / (dzp + (z - z_up))  # weight of the upper value
                w0 = wm0 + 0.5 * dm * eta1 * ((1.0 - sm0) + 1.0)
                # node (a, 1): - characteristic from (a-1, 2) or the surface
                z1 = z + dzp
                if ok_prev[2] and z1 - dzm >= 0.0:
                    d1 = dzm
                    wm1 = wm_prev[2]
                    sm1 = s_prev[2] * inv_r[2] * geo
                else:
                    d1 = z1
                    wm1 = 0.0
                    sm1 = 0.0
                b1 = wm1 + 0.5 * d1 * eta1 * ((1.0 - sm1) + 1.0)
                beta1 = 0.5 * d1 * eta1 * inv_r[1] * geo
                mu_ax = (1.0 - lam) * inv_r[1] * geo  # sigma_ax = lam s_up geo + mu_ax S1
                sig0 = lam * s_up * geo
                # w_ax = w0 - dm/2 eta1 sigma_ax ; w+_1 = w_ax + dzp/2 eta1 (2 - sigma_ax - S1/r1)
                a1 = w0 - 0.5 * dm * eta1 * sig0 + dzp * eta1 - 0.5 * dzp * eta1 * sig0
                alpha1 = 0.5 * (dm + dzp) * eta1 * mu_ax + 0.5 * dzp * eta1 * inv_r[1] * geo
                s1 = (a1 - b1) / (cpm + alpha1 - beta1)
                sig_ax = sig0 + mu_ax * s1
                w_ax = w0 - 0.5 * dm * eta1 * sig_ax
                wp[0] = w_ax
                wm[0] = w_ax
                s[0] = 0.0
                p[0] = w_ax / eta1
                ok[0] = True
                wp[1] = a1 - alpha1 * s1
                wm[1] = b1 - beta1 * s1
                s[1] = s1
                p[1] = (cp * wm[1] + am * wp[1]) / (eta1 * cpm)
                ok[1] = True
                j = 2
                continue
            # incoming + characteristic: from (a, j-1) or from the surface
            if j > j0:
                dp = dzp
                wp0 = wp[j - 1]
                sp0 = s[j - 1] * inv_r[j - 1] * geo
            else:
                dp = z
                wp0 = 0.0
                sp0 = 0.0
            if j < n and dp == dzp and dm == dzm:
                a_ = wp0 + src_p - 0.5 * dzp * eta1 * sp0
                b_ = wm0 + src_m - 0.5 * dzm * eta1 * sm0
                sj = (a_ - b_) * inv_den[j]
                wp[j] = a_ - alpha_c[j] * sj
                wm[j] = b_ - beta_c[j] * sj
                s[j] = sj
                p[j] = (cp * wm[j] + am * wp[j]) * inv_e1cpm
                ok[j] = True
                j += 1
                continue
            a_ = wp0 + 0.5 * dp * eta1 * ((1.0 - sp0) + 1.0)
            alpha = 0.5 * dp * eta1 * inv_r[j] * geo
            if j == n:
                # wall: w- = rho_w w+, S = (1 - rho_w) w+ / (c+ - c-)
                wpn = a_ / (1.0 + alpha * (1.0 - rho_w) / cpm)
                wp[j] = wpn
                wm[j] = rho_w * wpn
                s[j] = (1.0 - rho_w) * wpn / cpm
            else:
                b_ = wm0 + 0.5 * dm * eta1 * ((1.0 - sm0) + 1.0)
                beta = 0.5 * dm * eta1 * inv_r[j] * geo
                sj = (a_ - b_) / (cpm + alpha - beta)
                wp[j] = a_ - alpha * sj
                wm[j] = b_ - beta * sj
                s[j] = sj
            p[j] = (cp * wm[j] + am * wp[j]) / (eta1 * cpm)
            ok[j] = True
            j += 1

        wall_s[a] = s[n]
        # probes and the tension check, column by column (previous node in a column: row a-1)
        for j in range(j0, n + 1 if track else 0):
            z = a * h - (n - j) * dzp
            if ok_prev[j]:
                z_lo = z - h
                p_lo = p_prev[j]
                s_lo = s_prev[j]
            else:
                z_lo = 0.0
                p_lo = 0.0
                s_lo = 0.0
            k = next_probe[j]
            while k < n_probe and probe_z[k] <= z:
                w = (probe_z[k] - z_lo) / (z - z_lo) if z > z_lo else 1.0
                probe_p[k, j] = p_lo + w * (p[j] - p_lo)
                probe_s[k, j] = s_lo + w * (s[j] - s_lo)
                k += 1
            next_probe[j] = k
            if n_q > 0 and ok_prev[j]:
                mid = 0.5 * (p[j] + p_lo)
                dpdz = (p[j] - p_lo) / h
                region = 0 if j < 0.1 * n else 1
                for m in range(n_q):
                    if z > z_tension_max[m]:
                        continue
                    comb = mid + q_tension[m] * dpdz
                    if comb < tension_min[m, region]:
                        tension_min[m, region] = comb
                        tension_r[m, region] = j / n
                        tension_z[m, region] = z - 0.5 * h
        wp_prev, wp = wp, wp_prev
        wm_prev, wm = wm, wm_prev
        s_prev, s = s, s_prev
        p_prev, p = p, p_prev
        ok_prev, ok = ok, ok_prev
    return h, wall_s, probe_p, probe_s, tension_min, tension_r, tension_z


@numba.njit(cache=True)
def interpolate(z, h, m, fq, seg):  # pragma: no cover - compiled
    """Return (M_e, fQ) of a wall trace at depths z (nodes at k h).

    M_e: cubic Hermite with the exact slope fQ.  fQ: cubic Lagrange on 4 nodes of the same smooth
    segment (the trace has kinks every ``seg`` nodes, where the corner front returns to the wall;
    a stencil straddling one would smear it).
    """
    n_out = z.size
    last = m.size - 1
    out_m = np.empty(n_out)
    out_q = np.empty(n_out)
    for i in range(n_out):
        u = z[i] / h
        k = min(int(u), last - 1)
        t = u - k
        h00 = (1.0 + 2.0 * t) * (1.0 - t) * (1.0 - t)
        h10 = t * (1.0 - t) * (1.0 - t)
        h01 = t * t * (3.0 - 2.0 * t)
        h11 = t * t * (t - 1.0)
        out_m[i] = h00 * m[k] + h10 * h * fq[k] + h01 * m[k + 1] + h11 * h * fq[k + 1]
        lo_seg = (k // seg) * seg
        hi_seg = min(lo_seg + seg, last)
        start = k - 1
        if start > hi_seg - 3:
            start = hi_seg - 3
        if start < lo_seg:
            start = lo_seg
        if start + 3 > last:
            start = max(0, last - 3)
        tt = u - start
        acc = 0.0
        for a in range(4):
            basis = 1.0
            for b in range(4):
                if b != a:
                    basis *= (tt - b) / (a - b)
            acc += basis * fq[start + a]
        out_q[i] = acc
    return out_m, out_q



@numba.njit(cache=True)
def values(eta1, cp, am, mu_w, three_d, n, z_max, z):  # pragma: no cover - compiled
    """(M_e / mass unit, fQ) at depths z from the Richardson extrapolation of the marches at n and 2n:
    ``solver.osl_values`` in one compiled call, operation for operation as the solver composes ``march``
    and ``interpolate`` (the wall balance, the extrapolation, the interpolation), so the same bits."""
    none = np.zeros(0)
    c_d = 2.0 if three_d else 1.0
    coarse = march(eta1, cp, am, mu_w, three_d, n, z_max, none, none, none)
    fine = march(eta1, cp, am, mu_w, three_d, 2 * n, z_max, none, none, none)
    h, s1, s2 = coarse[0], coarse[1], fine[1]
    m1 = _wall_mass(h, s1, c_d)
    m2 = _wall_mass(fine[0], s2, c_d)
    k = min(s1.size, (s2.size + 1) // 2)
    m_r = np.empty(k)
    fq = np.empty(k)
    for i in range(k):
        m_r[i] = (4.0 * m2[2 * i] - m1[i]) / 3.0
        fq[i] = 1.0 - c_d * ((4.0 * s2[2 * i] - s1[i]) / 3.0)
    return interpolate(z, h, m_r, fq, n)


@numba.njit(cache=True)
def _wall_mass(h, s, c_d):  # pragma: no cover - compiled
    """M_e / mass unit at the wall nodes by the global balance, as ``solver._march`` sums it (np.cumsum)."""
    m = np.empty(s.size)
    m[0] = 0.0
    acc = 0.0
    half = 0.5 * c_d
    for k in range(s.size - 1):
        term = h * (1.0 - half * (s[k + 1] + s[k]))
        acc = term if k == 0 else acc + term
        m[k + 1] = acc
    return m
