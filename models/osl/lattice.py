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

Besides the march and the interpolation of its wall trace, two calls do all that ``solver`` needs
of the marches in one go: ``values`` (a fit's values) and ``curve`` (a curve's values, error
estimates, converged range, mass-balance residual and tension check).  ``lattice_numpy`` gives the
same bits for each.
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
    taken_from = np.full(n_probe, n + 1)  # probe k is taken in the columns taken_from[k] .. n
    k_all = 0  # probes below this index are taken in every column
    z_t_max = -np.inf
    for m in range(n_q):
        z_t_max = max(z_t_max, z_tension_max[m])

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
        # A deep row (it and the row above below the surface, every interior node's - characteristic from
        # the row above): its interior nodes 2 .. N-1 all take the fast branch, in one tight loop that carries
        # the + predecessor's w+ and S in registers.  Along a row each node waits for the one before it; read
        # back from memory, right after being stored, that value costs the chain a store-to-load forwarding
        # per node (a third of the march's time).  The operations are those of the fast branch: the same bits.
        deep = a >= 2 and (a - 1) * h >= n * dzp and a * h - (n - 2) * dzp - dzm >= 0.0
        while j <= n:
            if deep and j == 2:
                wp_l = wp[1]
                s_l = s[1]
                for i in range(2, n):
                    a_ = wp_l + src_p - 0.5 * dzp * eta1 * (s_l * inv_r[i - 1] * geo)
                    b_ = wm_prev[i + 1] + src_m - 0.5 * dzm * eta1 * (s_prev[i + 1] * inv_r[i + 1] * geo)
                    s_l = (a_ - b_) * inv_den[i]
                    wp_l = a_ - alpha_c[i] * s_l
                    wm_i = b_ - beta_c[i] * s_l
                    wp[i] = wp_l
                    wm[i] = wm_i
                    s[i] = s_l
                    p[i] = (cp * wm_i + am * wp_l) * inv_e1cpm
                    ok[i] = True
                j = n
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
        # probes, linear in z between a column's first node at or below the probe and the node above it
        # (row a-1, or the free surface).  Node depths grow with the column and the row, so the columns that
        # have taken probe k are those from taken_from[k] to the wall: in this row, probe k goes to the
        # columns below taken_from[k] whose node is at or below it, found walking towards the axis.
        for k in range(k_all, n_probe):
            if probe_z[k] > a * h:  # deeper than the row's deepest node (the wall's), and so are the next
                break
            j = taken_from[k] - 1
            while j >= j0:
                z = a * h - (n - j) * dzp
                if z < probe_z[k]:
                    break
                z_lo, p_lo, s_lo = (z - h, p_prev[j], s_prev[j]) if ok_prev[j] else (0.0, 0.0, 0.0)
                w = (probe_z[k] - z_lo) / (z - z_lo) if z > z_lo else 1.0
                probe_p[k, j] = p_lo + w * (p[j] - p_lo)
                probe_s[k, j] = s_lo + w * (s[j] - s_lo)
                j -= 1
            taken_from[k] = j + 1
        while k_all < n_probe and taken_from[k_all] == 0:
            k_all += 1
        # the tension check, column by column (previous node in a column: row a-1), in the rows that reach
        # as shallow as the deepest checked depth (no node of a row is above a h - N dz+)
        for j in range(j0, n + 1 if n_q > 0 and a * h - n * dzp <= z_t_max else 0):
            if not ok_prev[j]:
                continue
            z = a * h - (n - j) * dzp
            p_lo = p_prev[j]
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
    out_m = np.empty(n_out)
    out_q = np.empty(n_out)
    for i in range(n_out):
        out_m[i], out_q[i] = _at(z[i], h, m, fq, seg)
    return out_m, out_q


@numba.njit(cache=True, inline="always")
def _at(zi, h, m, fq, seg):  # pragma: no cover - compiled
    """``interpolate`` at one depth zi."""
    last = m.size - 1
    u = zi / h
    k = min(int(u), last - 1)
    t = u - k
    h00 = (1.0 + 2.0 * t) * (1.0 - t) * (1.0 - t)
    h10 = t * (1.0 - t) * (1.0 - t)
    h01 = t * t * (3.0 - 2.0 * t)
    h11 = t * t * (t - 1.0)
    out_m = h00 * m[k] + h10 * h * fq[k] + h01 * m[k + 1] + h11 * h * fq[k + 1]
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
    # the Lagrange basis prod_{b != a} (tt - b) / (a - b), b in order, written out: a division by +-1 or
    # +-2 is the multiplication by +-1 or +-0.5 (the same real number, so the same rounding), leaving the
    # two divisions by 3 (``lattice_numpy.interpolate`` divides; the bits are the same)
    t0, t1, t2, t3 = tt, tt - 1.0, tt - 2.0, tt - 3.0
    acc = 0.0 + ((-t1) * (t2 * -0.5)) * (t3 / -3.0) * fq[start]  # 0.0 + as the loop starts: -0.0 becomes 0.0
    acc += (t0 * -t2) * (t3 * -0.5) * fq[start + 1]
    acc += ((t0 * 0.5) * t1) * (-t3) * fq[start + 2]
    acc += ((t0 / 3.0) * (t1 * 0.5)) * t2 * fq[start + 3]
    return out_m, acc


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


_P_LOW = 2.0**0.3  # 2^p at the low end (p = 0.3) of the observed order's range [0.3, 2]
_WINDOW_STEPS = 9  # grid steps of h/4 on each side of a point: covers +- 2 h after rounding to the grid


@numba.njit(cache=True)
def curve(eta1, cp, am, mu_w, three_d, n, z_max, z_max_coarsest, z, probe_z, q_tension, z_tension_max,
          m_inf, tol, scan_to):  # pragma: no cover - compiled
    """Everything ``solver.osl_curve`` takes from the marches N/2, N and 2N, in one compiled call.

    The marches at n // 2 (to ``z_max_coarsest``), n and 2n (to ``z_max``; the fine one takes the probes
    and the tension check), the wall balance, the Richardson extrapolation of n and 2n and its
    interpolation at the depths z (the bits of ``values``), and the error estimates: at each z the
    windowed estimate (``_estimates`` at z and at the grid nodes j h/4 within 2 h of it, h the coarse
    step), and the depth of the first failure (estimate > tol) among the requested depths, or with
    ``scan_to`` >= 0 on the grid j h/4 from 0 to scan_to (the deepest examined depth if none fails).

    Returns (M_e / mass unit, fQ, f0 error, fQ error) at z, (first failure depth for f0, for fQ),
    (M_e / mass unit, S at the wall) of the extrapolated trace at its last node, the mass-balance
    residual of the fine march (max over the probe depths of |M_e by the base integral of sigma_zz -
    M_e by the wall balance| / m_inf; 0 without probes) and its tension arrays (min, r, z).
    """
    none = np.zeros(0)
    c_d = 2.0 if three_d else 1.0
    t0 = march(eta1, cp, am, mu_w, three_d, n // 2, z_max_coarsest, none, none, none)
    t1 = march(eta1, cp, am, mu_w, three_d, n, z_max, none, none, none)
    t2 = march(eta1, cp, am, mu_w, three_d, 2 * n, z_max, probe_z, q_tension, z_tension_max)
    h, s1, s2 = t1[0], t1[1], t2[1]
    traces = ((t0[0], _wall_mass(t0[0], t0[1], c_d), 1.0 - c_d * t0[1], n // 2),
              (h, _wall_mass(h, s1, c_d), 1.0 - c_d * s1, n),
              (t2[0], _wall_mass(t2[0], s2, c_d), 1.0 - c_d * s2, 2 * n))
    m1, m2 = traces[1][1], traces[2][1]
    k = min(s1.size, (s2.size + 1) // 2)
    m_r = np.empty(k)
    fq_r = np.empty(k)
    for i in range(k):
        m_r[i] = (4.0 * m2[2 * i] - m1[i]) / 3.0
        fq_r[i] = 1.0 - c_d * ((4.0 * s2[2 * i] - s1[i]) / 3.0)
    s_r_last = (4.0 * s2[2 * (k - 1)] - s1[k - 1]) / 3.0
    out_m, out_q = interpolate(z, h, m_r, fq_r, n)

    # estimates at the grid nodes j h/4 that some window reaches, each made once
    step = h / 4.0
    reach = 2.0 * h + 1e-12
    n_scan = int(scan_to / step) + 1 if scan_to >= 0.0 else 0
    top = n_scan + _WINDOW_STEPS
    for i in range(z.size):
        top = max(top, int(np.rint(z[i] / step)) + _WINDOW_STEPS + 1)
    needed = np.zeros(top, dtype=np.bool_)
    for j in range(n_scan + _WINDOW_STEPS if n_scan > 0 else 0):  # the scan's windows (a few nodes past their reach)
        needed[j] = True
    for i in range(z.size):
        centre = int(np.rint(z[i] / step))
        for j in range(max(centre - _WINDOW_STEPS, 0), centre + _WINDOW_STEPS + 1):
            needed[j] = needed[j] or abs(j * step - z[i]) <= reach
    nodes = np.empty(top)  # their depths
    count = 0
    for j in range(top):
        if needed[j]:
            nodes[count] = j * step
            count += 1
    e0_nodes, eq_nodes = _estimates(nodes[:count], traces, m_inf)
    node_0 = np.zeros(top)
    node_q = np.zeros(top)
    count = 0
    for j in range(top):
        if needed[j]:
            node_0[j] = e0_nodes[count]
            node_q[j] = eq_nodes[count]
            count += 1

    err_0, err_q = _estimates(z, traces, m_inf)
    for i in range(z.size):
        err_0[i], err_q[i] = _windowed(z[i], err_0[i], err_q[i], step, reach, node_0, node_q)
    if scan_to >= 0.0:
        bad_0 = bad_q = (n_scan - 1) * step
        found_0 = found_q = False
        for j in range(n_scan):
            zj = j * step
            e0, eq = _windowed(zj, node_0[j], node_q[j], step, reach, node_0, node_q)
            if e0 > tol and not found_0:
                bad_0, found_0 = zj, True
            if eq > tol and not found_q:
                bad_q, found_q = zj, True
            if found_0 and found_q:
                break
    else:
        bad_0, bad_q = _first_bad(z, err_0, tol), _first_bad(z, err_q, tol)
    wall = interpolate(probe_z, t2[0], traces[2][1], traces[2][2], max(m2.size, 4))[0]
    residual = 0.0
    for i in range(probe_z.size):
        residual = max(residual, abs(_base_mass(t2[2][i], 2 * n, three_d) - wall[i]))
    return (out_m, out_q, err_0, err_q, bad_0, bad_q, m_r[k - 1], s_r_last, residual / m_inf, t2[4], t2[5], t2[6])


@numba.njit(cache=True)
def _base_mass(p_row, n, three_d):  # pragma: no cover - compiled
    """M_e / mass unit at one probe depth from sigma_zz across the base: the trapezoid rule in r on the
    nodes r_j = j/n of 2 int P r dr (3D) or int P dx (2D), summed from the axis out."""
    acc = 0.0
    for j in range(n):
        r0, r1 = j / n, (j + 1) / n
        y0, y1 = (p_row[j] * (2.0 * r0), p_row[j + 1] * (2.0 * r1)) if three_d else (p_row[j], p_row[j + 1])
        term = (r1 - r0) * (y1 + y0) / 2.0
        acc = term if j == 0 else acc + term
    return acc


@numba.njit(cache=True)
def _first_bad(z, err, tol):  # pragma: no cover - compiled
    """The shallowest depth with err > tol, else the deepest depth examined (0 for none): the curve is
    called converged up to there, and nothing is claimed beyond what was looked at."""
    bad = np.inf
    deepest = 0.0
    for i in range(z.size):
        deepest = max(deepest, z[i])
        if err[i] > tol:
            bad = min(bad, z[i])
    return bad if bad < np.inf else deepest


@numba.njit(cache=True, inline="always")
def _bound(d1, d2):  # pragma: no cover - compiled
    """max(|d2|, |d1|/4) / (2^p - 1), 2^p = |d1|/|d2| clipped to [2^0.3, 4] (2^0.3 unless d1 d2 > 0)."""
    den = _P_LOW - 1.0
    if d1 * d2 > 0.0:
        ratio = abs(d1) / abs(d2)
        if math.isfinite(ratio):
            den = min(max(ratio, _P_LOW), 4.0) - 1.0
    return max(abs(d2), 0.25 * abs(d1)) / den


@numba.njit(cache=True, inline="always")
def _windowed(zi, e0, eq, step, reach, node_0, node_q):  # pragma: no cover - compiled
    """The largest of the estimates (e0, eq) at zi and at the grid nodes j step within ``reach`` of it
    (node_0, node_q: the estimates at the nodes).

    Next to the cusps at the front-return depths the three marches are not yet in their asymptotic
    regime and a pointwise estimate can miss a sharp local error by a large factor; the window catches
    it.  The grid and the window depend only on zi, the parameters and the resolution, never on the
    other requested depths: a point's estimate and its converged flag are the same whatever else was
    asked for (the marches are causal in z and run past the deepest window, see ``solver._plan``).
    """
    centre = int(np.rint(zi / step))
    for j in range(max(centre - _WINDOW_STEPS, 0), centre + _WINDOW_STEPS + 1):
        if abs(j * step - zi) <= reach:
            e0 = max(e0, node_0[j])
            eq = max(eq, node_q[j])
    return e0, eq


@numba.njit(cache=True)
def _estimates(zs, traces, m_inf):  # pragma: no cover - compiled
    """Pointwise error estimates of the reported (f0, fQ) at the depths zs from the traces at n/2, n, 2n.

    With d1 = f(n/2) - f(n) and d2 = f(n) - f(2n), the observed order p = log2(|d1|/|d2|) (clipped to
    [0.3, 2]; the low end where convergence is not monotone) gives max(|d2|, |d1|/4) / (2^p - 1):
    |d2|/3 in smooth parts, about 3 |d2| next to the cusps at the singular depths, where p drops to
    1 - k delta; |d1|/4 keeps the estimate off zero where the error of f(2n) changes sign.  Being
    interpolated, the three curves also see the interpolation error near those cusps.  2^p is |d1|/|d2|
    itself clipped to [2^0.3, 4], so no logarithm is taken: the estimate is made of the four basic
    operations only, which numpy and the compiled code round alike (``lattice_numpy`` gives its bits).
    """
    a_m, a_q = interpolate(zs, traces[0][0], traces[0][1], traces[0][2], traces[0][3])
    b_m, b_q = interpolate(zs, traces[1][0], traces[1][1], traces[1][2], traces[1][3])
    c_m, c_q = interpolate(zs, traces[2][0], traces[2][1], traces[2][2], traces[2][3])
    e0 = np.empty(zs.size)
    eq = np.empty(zs.size)
    for i in range(zs.size):
        e0[i] = _bound(a_m[i] - b_m[i], b_m[i] - c_m[i]) / m_inf
        eq[i] = _bound(a_q[i] - b_q[i], b_q[i] - c_q[i])
    return e0, eq
