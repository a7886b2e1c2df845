"""The OSL lattice march of ``lattice`` in numpy, vectorised along the lattice's anti-diagonals.

The same scheme as the compiled ``lattice.march`` and ``lattice.interpolate`` (their docstrings give
the lattice, the equations and the boundary closures), node for node and operation for operation,
so that the two give the same bits (tests/test_models/test_osl_kernels.py); so are ``values`` and
``curve``, what ``solver`` asks of the marches for fits and for curves (extrapolation, error
estimates, converged range, mass balance).  It exists for start-up:
a fresh process pays about a second to import numba and load the compiled march from its cache,
while this march costs about a microsecond per node, so ``solver`` marches with it while a process
has marched few nodes (``daq predict``) and with the compiled march after that.

Why anti-diagonals: node (a, j) needs (a, j-1) (along +) and (a-1, j+1) (along -), both on layer
t - 1 of t = 2a + j, so the nodes of one layer are independent.  In the row-major (a, j) array a
layer is a strided slice (step n - 1 in the flat index) and so are its predecessors (flat index - 1
and - n): each layer is a dozen whole-slice numpy operations.  The few nodes that touch the free
surface, the axis pairs and the wall nodes are done one by one, as the compiled march does them.
Unlike the compiled march this one keeps the whole lattice in memory (five floats per node).
"""

from __future__ import annotations

import math

import numpy as np


def march(eta1, cp, am, mu_w, three_d, n, z_max, probe_z, q_tension, z_tension_max):
    """``lattice.march`` in numpy: same arguments, same results."""
    cpm = cp + am
    dzp = 1.0 / (n * cp)
    dzm = 1.0 / (n * am)
    h = dzp + dzm
    rho_w = (1.0 - mu_w * cp) / (1.0 + mu_w * am)
    n_rows = int(math.ceil((z_max + 1.0 / cp) / h)) + 1
    geo = 1.0 if three_d else 0.0
    width = n + 1
    rows = np.arange(n_rows + 1)
    cols = np.arange(width)
    z = rows[:, None] * h - (n - cols)[None, :] * dzp  # node depths, as the compiled march computes them
    ok = z >= 0.0  # nodes at or below the free surface (row 0: the corner node only)

    inv_r = np.zeros(width)
    for j in range(1, width):
        inv_r[j] = n / j
    alpha_c = np.zeros(width)
    beta_c = np.zeros(width)
    inv_den = np.zeros(width)
    for j in range(1, width):
        alpha_c[j] = 0.5 * dzp * eta1 * inv_r[j] * geo
        beta_c[j] = 0.5 * dzm * eta1 * inv_r[j] * geo
        inv_den[j] = 1.0 / (cpm + alpha_c[j] - beta_c[j])
    inv_e1cpm = 1.0 / (eta1 * cpm)
    src_p = dzp * eta1
    src_m = dzm * eta1
    c_p = 0.5 * dzp * eta1
    c_m = 0.5 * dzm * eta1

    # interior nodes whose two characteristics come from lattice nodes (the compiled march's fast branch)
    fast = np.zeros_like(ok)
    fast[1:, 1:n] = ok[1:, 1:n] & ok[1:, 0:n - 1] & ok[:-1, 2:] & (z[1:, 1:n] - dzm >= 0.0)
    fast[1:, 1] &= ~ok[1:, 0]  # (a, 1) below an axis node belongs to the axis pair
    one_by_one = ok.copy()  # every other node at or below the surface: surface nodes, the axis pair, the wall
    one_by_one[0, :] = False
    one_by_one &= ~fast
    one_by_one[1:, 1] &= ~ok[1:, 0]  # done with its axis node

    shape = (n_rows + 1, width)
    wp, wm, s, sr = (np.zeros(shape) for _ in range(4))  # sr: S/r (times geo) at the node, read by its successors
    f_wp, f_wm, f_s, f_sr = (arr.reshape(-1) for arr in (wp, wm, s, sr))
    f_alpha, f_beta, f_den, f_inv_r = (np.broadcast_to(c, shape).reshape(-1) for c in (alpha_c, beta_c, inv_den, inv_r))
    single_p: dict[tuple[int, int], float] = {}  # P of the nodes done one by one (their own formula)

    def node(a: int, j: int) -> None:  # one node, exactly as the compiled march's general branches
        zz = a * h - (n - j) * dzp
        dm = wm0 = sm0 = 0.0
        if j < n:
            if ok[a - 1, j + 1] and zz - dzm >= 0.0:
                dm, wm0, sm0 = dzm, wm.item(a - 1, j + 1), s.item(a - 1, j + 1) * inv_r[j + 1] * geo
            else:
                dm = zz
        if ok[a, j - 1]:
            dp, wp0, sp0 = dzp, wp.item(a, j - 1), s.item(a, j - 1) * inv_r[j - 1] * geo
        else:
            dp, wp0, sp0 = zz, 0.0, 0.0
        if j < n and dp == dzp and dm == dzm:
            a_ = wp0 + src_p - 0.5 * dzp * eta1 * sp0
            b_ = wm0 + src_m - 0.5 * dzm * eta1 * sm0
            sj = (a_ - b_) * inv_den[j]
            wpj, wmj = a_ - alpha_c[j] * sj, b_ - beta_c[j] * sj
            pj = (cp * wmj + am * wpj) * inv_e1cpm
        else:
            a_ = wp0 + 0.5 * dp * eta1 * ((1.0 - sp0) + 1.0)
            alpha = 0.5 * dp * eta1 * inv_r[j] * geo
            if j == n:
                wpj = a_ / (1.0 + alpha * (1.0 - rho_w) / cpm)
                wmj = rho_w * wpj
                sj = (1.0 - rho_w) * wpj / cpm
            else:
                b_ = wm0 + 0.5 * dm * eta1 * ((1.0 - sm0) + 1.0)
                beta = 0.5 * dm * eta1 * inv_r[j] * geo
                sj = (a_ - b_) / (cpm + alpha - beta)
                wpj, wmj = a_ - alpha * sj, b_ - beta * sj
            pj = (cp * wmj + am * wpj) / (eta1 * cpm)
        wp[a, j], wm[a, j], s[a, j], sr[a, j] = wpj, wmj, sj, sj * inv_r[j] * geo
        single_p[a, j] = pj

    def axis(a: int) -> None:  # the axis pair (a, 0), (a, 1), exactly as the compiled march
        zz = a * h - n * dzp
        if ok[a - 1, 1] and zz - dzm >= 0.0:
            dm, wm0, sm0 = dzm, wm.item(a - 1, 1), s.item(a - 1, 1) * inv_r[1] * geo
        else:
            dm, wm0, sm0 = zz, 0.0, 0.0
        z_up = zz - dm
        s_up = sm0 if dm == dzm else 0.0
        lam = dzp / (dzp + (zz - z_up))
        w0 = wm0 + 0.5 * dm * eta1 * ((1.0 - sm0) + 1.0)
        z1 = zz + dzp
        if ok[a - 1, 2] and z1 - dzm >= 0.0:
            d1, wm1, sm1 = dzm, wm.item(a - 1, 2), s.item(a - 1, 2) * inv_r[2] * geo
        else:
            d1, wm1, sm1 = z1, 0.0, 0.0
        b1 = wm1 + 0.5 * d1 * eta1 * ((1.0 - sm1) + 1.0)
        beta1 = 0.5 * d1 * eta1 * inv_r[1] * geo
        mu_ax = (1.0 - lam) * inv_r[1] * geo
        sig0 = lam * s_up * geo
        a1 = w0 - 0.5 * dm * eta1 * sig0 + dzp * eta1 - 0.5 * dzp * eta1 * sig0
        alpha1 = 0.5 * (dm + dzp) * eta1 * mu_ax + 0.5 * dzp * eta1 * inv_r[1] * geo
        s1 = (a1 - b1) / (cpm + alpha1 - beta1)
        sig_ax = sig0 + mu_ax * s1
        w_ax = w0 - 0.5 * dm * eta1 * sig_ax
        wp[a, 0], wm[a, 0], s[a, 0] = w_ax, w_ax, 0.0
        single_p[a, 0] = w_ax / eta1
        wp1, wm1_ = a1 - alpha1 * s1, b1 - beta1 * s1
        wp[a, 1], wm[a, 1], s[a, 1], sr[a, 1] = wp1, wm1_, s1, s1 * inv_r[1] * geo
        single_p[a, 1] = (cp * wm1_ + am * wp1) / (eta1 * cpm)

    singles = _singles_by_layer(one_by_one)
    for t, run in enumerate(_layer_runs(fast, n_rows, n)):
        if run is not None:  # the layer's fast nodes, as whole-slice operations (the compiled fast branch)
            here, plus, minus = run
            t_a = np.add(f_wp[plus], src_p)
            t_a -= c_p * f_sr[plus]  # a_ = wp0 + src_p - (0.5 dzp eta1) sp0
            t_b = np.add(f_wm[minus], src_m)
            t_b -= c_m * f_sr[minus]
            t_d = np.subtract(t_a, t_b)
            if isinstance(here, slice):  # a view: written in place
                sj = f_s[here]
                np.multiply(t_d, f_den[here], out=sj)
            else:
                sj = t_d * f_den[here]
                f_s[here] = sj
            f_wp[here] = t_a - f_alpha[here] * sj
            f_wm[here] = t_b - f_beta[here] * sj
            f_sr[here] = sj * f_inv_r[here] if three_d else sj * f_inv_r[here] * geo
        for a, j in singles.get(t, ()):
            if j == 0:
                axis(a)
            else:
                node(a, j)

    p = (cp * wm + am * wp) * inv_e1cpm  # P of the fast nodes, as the compiled fast branch computes it
    for (a, j), value in single_p.items():
        p[a, j] = value
    p[~ok] = 0.0
    wall_s = np.zeros(n_rows + 1)
    wall_s[1:] = s[1:, n]
    probe_p, probe_s = _probes(z, ok, p, s, h, probe_z, n_rows, n)
    tension_min, tension_r, tension_z = _tension(z, ok, p, h, q_tension, z_tension_max, n_rows, n)
    return h, wall_s, probe_p, probe_s, tension_min, tension_r, tension_z


def _layer_runs(fast, n_rows, n):
    """For each layer t = 2a + j (t = 0 .. 2 n_rows + n): the flat indices of its fast nodes and of their
    + and - predecessors, as strided slices (index arrays, should a layer's fast nodes not be one run);
    None where the layer has none.  In the row-major array a layer steps by n - 1 from column to column."""
    width = n + 1
    n_layers = 2 * n_rows + n + 1
    a_idx, j_idx = np.nonzero(fast)
    t = 2 * a_idx + j_idx
    flat = a_idx * width + j_idx
    count = np.bincount(t, minlength=n_layers)
    lo = np.full(n_layers, fast.size)
    hi = np.full(n_layers, -1)
    np.minimum.at(lo, t, flat)
    np.maximum.at(hi, t, flat)
    step = n - 1
    one_run = hi - lo == (count - 1) * step
    out: list = [None] * n_layers
    for layer in np.flatnonzero(count).tolist():
        first, last = int(lo[layer]), int(hi[layer])
        if one_run[layer]:
            out[layer] = (slice(first, last + 1, step), slice(first - 1, last, step),
                          slice(first - n, last + 1 - n, step))
        else:  # rounding in z broke the run (never seen): the nodes by index
            idx = np.sort(flat[t == layer])
            out[layer] = (idx, idx - 1, idx - n)
    return out


def _singles_by_layer(one_by_one):
    """The nodes done one by one, by layer t = 2a + j, highest column first (the axis pair (a, 0) last,
    after (a - 1, 2) of the same layer): surface nodes, walls, axis pairs."""
    a_idx, j_idx = np.nonzero(one_by_one)
    t = 2 * a_idx + j_idx
    order = np.lexsort((-j_idx, t))
    out: dict[int, list[tuple[int, int]]] = {}
    for a, j, layer in zip(a_idx[order].tolist(), j_idx[order].tolist(), t[order].tolist()):
        out.setdefault(layer, []).append((a, j))
    return out


def _probes(z, ok, p, s, h, probe_z, n_rows, n):
    """P, S at the probe depths: linear in z between a column's first node at or below the probe and
    the node above it (or the free surface), as the compiled march interpolates them."""
    n_probe = probe_z.size
    probe_p = np.zeros((n_probe, n + 1))
    probe_s = np.zeros((n_probe, n + 1))
    if n_probe == 0:
        return probe_p, probe_s
    col = np.arange(n + 1)[None, :]
    target = probe_z[:, None]
    # the first row a >= 1 with z(a, j) >= probe: a guess from z = a h - (n - j) dz+, then exact steps
    a = np.clip(np.ceil((target + (n - col) * (z[1, -1] - z[1, 0]) / n) / h), 1, n_rows + 1).astype(np.int64)
    a = np.broadcast_to(a, (n_probe, n + 1)).copy()
    cols = np.broadcast_to(col, a.shape)
    for _ in range(n_rows + 1):  # at most a step or two: the guess is off by rounding only
        down = (a > 1) & (z[np.maximum(a - 1, 0), cols] >= target)
        up = (a <= n_rows) & (z[np.minimum(a, n_rows), cols] < target)
        if not (down.any() or up.any()):
            break
        a = a - down + up
    found = a <= n_rows
    a, cols_f = a[found], cols[found]
    zz = z[a, cols_f]
    above = ok[a - 1, cols_f]
    z_lo = np.where(above, zz - h, 0.0)
    p_lo = np.where(above, p[a - 1, cols_f], 0.0)
    s_lo = np.where(above, s[a - 1, cols_f], 0.0)
    at = np.broadcast_to(target, found.shape)[found]
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(zz > z_lo, (at - z_lo) / (zz - z_lo), 1.0)
    probe_p[found] = p_lo + w * (p[a, cols_f] - p_lo)
    probe_s[found] = s_lo + w * (s[a, cols_f] - s_lo)
    return probe_p, probe_s


def _tension(z, ok, p, h, q_tension, z_tension_max, n_rows, n):
    """Minimum of P + q dP/dz per overload and region (as the compiled march's tension check)."""
    n_q = q_tension.size
    tension_min = np.full((n_q, 2), np.inf)
    tension_r = np.zeros((n_q, 2))
    tension_z = np.zeros((n_q, 2))
    if n_q == 0:
        return tension_min, tension_r, tension_z
    pairs = ok[1:] & ok[:-1]  # node (a, j) with its column predecessor (a - 1, j)
    mid = 0.5 * (p[1:] + p[:-1])
    dpdz = (p[1:] - p[:-1]) / h
    zz = z[1:]
    axis_region = np.arange(n + 1) < 0.1 * n
    for m in range(n_q):
        comb = mid + q_tension[m] * dpdz
        for region, cols in ((0, axis_region), (1, ~axis_region)):
            use = pairs & (zz <= z_tension_max[m]) & cols[None, :]
            if not use.any():
                continue
            k = int(np.argmin(np.where(use, comb, np.inf)))  # the first minimum in row-major order
            a, j = divmod(k, n + 1)
            tension_min[m, region] = comb[a, j]
            tension_r[m, region] = j / n
            tension_z[m, region] = zz[a, j] - 0.5 * h
    return tension_min, tension_r, tension_z


def interpolate(z, h, m, fq, seg):
    """``lattice.interpolate`` in numpy: (M_e, fQ) of a wall trace at depths z, the same bits."""
    last = m.size - 1
    u = z / h
    k = np.minimum(u.astype(np.int64), last - 1)
    t = u - k
    h00 = (1.0 + 2.0 * t) * (1.0 - t) * (1.0 - t)
    h10 = t * (1.0 - t) * (1.0 - t)
    h01 = t * t * (3.0 - 2.0 * t)
    h11 = t * t * (t - 1.0)
    out_m = h00 * m[k] + h10 * h * fq[k] + h01 * m[k + 1] + h11 * h * fq[k + 1]
    lo_seg = (k // seg) * seg
    hi_seg = np.minimum(lo_seg + seg, last)
    start = k - 1
    start = np.where(start > hi_seg - 3, hi_seg - 3, start)
    start = np.where(start < lo_seg, lo_seg, start)
    start = np.where(start + 3 > last, max(0, last - 3), start)
    tt = u - start
    acc = np.zeros(z.size)
    for a in range(4):
        basis = np.ones(z.size)
        for b in range(4):
            if b != a:
                basis *= (tt - b) / (a - b)
        acc += basis * fq[start + a]
    return out_m, acc


def _wall_mass(h, s, c_d):
    """M_e / mass unit at the wall nodes by the global balance (``lattice._wall_mass``)."""
    m = np.empty_like(s)
    m[0] = 0.0
    np.cumsum(h * (1.0 - 0.5 * c_d * (s[1:] + s[:-1])), out=m[1:])
    return m


def values(eta1, cp, am, mu_w, three_d, n, z_max, z):
    """``lattice.values`` in numpy: (M_e / mass unit, fQ) at depths z of the Richardson extrapolation."""
    none = np.zeros(0)
    c_d = 2.0 if three_d else 1.0
    h, s1 = march(eta1, cp, am, mu_w, three_d, n, z_max, none, none, none)[:2]
    h2, s2 = march(eta1, cp, am, mu_w, three_d, 2 * n, z_max, none, none, none)[:2]
    m_r, fq_r, _ = _richardson(_wall_mass(h, s1, c_d), s1, _wall_mass(h2, s2, c_d), s2, c_d)
    return interpolate(z, h, m_r, fq_r, n)


def _richardson(m1, s1, m2, s2, c_d):
    """(M_e, fQ, S) of (4 f(2n) - f(n)) / 3 on the coarse wall nodes."""
    k = min(s1.size, (s2.size + 1) // 2)
    s_r = (4.0 * s2[:k * 2:2] - s1[:k]) / 3.0
    return (4.0 * m2[:k * 2:2] - m1[:k]) / 3.0, 1.0 - c_d * s_r, s_r


_P_LOW = 2.0**0.3  # as in ``lattice``
_WINDOW_STEPS = 9


def curve(eta1, cp, am, mu_w, three_d, n, z_max, z_max_coarsest, z, probe_z, q_tension, z_tension_max,
          m_inf, tol, scan_to):
    """``lattice.curve`` in numpy: same arguments, same results (its docstring says which)."""
    none = np.zeros(0)
    c_d = 2.0 if three_d else 1.0
    t0 = march(eta1, cp, am, mu_w, three_d, n // 2, z_max_coarsest, none, none, none)
    t1 = march(eta1, cp, am, mu_w, three_d, n, z_max, none, none, none)
    t2 = march(eta1, cp, am, mu_w, three_d, 2 * n, z_max, probe_z, q_tension, z_tension_max)
    traces = wall_traces(((t0[0], t0[1]), (t1[0], t1[1]), (t2[0], t2[1])), n, c_d)
    m_r, fq_r, s_r = _richardson(traces[1][1], t1[1], traces[2][1], t2[1], c_d)
    out_m, out_q = interpolate(z, t1[0], m_r, fq_r, n)
    err_0, err_q = windowed_estimates(traces, m_inf, z)
    if scan_to >= 0.0:
        z_scan = scan_depths(traces, scan_to)
        e0_scan, eq_scan = windowed_estimates(traces, m_inf, z_scan)
        bad_0, bad_q = first_bad(z_scan, e0_scan, tol), first_bad(z_scan, eq_scan, tol)
    else:
        bad_0, bad_q = first_bad(z, err_0, tol), first_bad(z, err_q, tol)
    h2, m2, fq2, _ = traces[2]
    wall = interpolate(probe_z, h2, m2, fq2, max(m2.size, 4))[0]
    residual = np.abs(_base_mass(t2[2], 2 * n, three_d) - wall).max(initial=0.0)
    return (out_m, out_q, err_0, err_q, bad_0, bad_q, m_r[-1], s_r[-1], residual / m_inf, t2[4], t2[5], t2[6])


def wall_traces(steps_and_shears, n, c_d):
    """The wall traces (h, M_e, fQ, segment) of the marches N/2, N and 2N from each one's (h, S) at the wall:
    what the error estimates read.  Also fed by traces that did not come from a march (the OSL table)."""
    return [(h, _wall_mass(h, s, c_d), 1.0 - c_d * s, seg)
            for (h, s), seg in zip(steps_and_shears, (n // 2, n, 2 * n))]


def scan_depths(traces, scan_to):
    """The depths of the converged-range scan down to scan_to: a quarter of the N march's step apart."""
    step = traces[1][0] / 4.0
    return np.arange(0, int(scan_to / step) + 1, dtype=np.float64) * step


def windowed_estimates(traces, m_inf, zs):
    """Each depth's error estimates (f0 in units of M_inf, fQ): the largest of the observed-order estimate
    at zs and at the grid nodes a quarter step apart within +- 2 steps of the N march around it."""
    h = traces[1][0]

    def estimate(at):
        (a_m, a_q), (b_m, b_q), (c_m, c_q) = (interpolate(at, *trace) for trace in traces)
        return _bound(a_m - b_m, b_m - c_m) / m_inf, _bound(a_q - b_q, b_q - c_q)

    step = h / 4.0
    reach = 2.0 * h + 1e-12
    e0, eq = estimate(zs)
    if zs.size == 0:
        return e0, eq
    offsets = np.arange(-_WINDOW_STEPS, _WINDOW_STEPS + 1)
    index = np.maximum(np.rint(zs / step).astype(np.int64)[:, None] + offsets[None, :], 0)
    lo, hi = int(index.min()), int(index.max())
    u0, uq = estimate(np.arange(lo, hi + 1) * step)  # each node once (the estimate is pointwise)
    inside = np.abs(index * step - zs[:, None]) <= reach
    w0 = np.where(inside, u0[index - lo], 0.0).max(axis=1)
    wq = np.where(inside, uq[index - lo], 0.0).max(axis=1)
    return np.maximum(e0, w0), np.maximum(eq, wq)


def _base_mass(probe_p, n, three_d):
    """``lattice._base_mass`` for every probe depth (the rows of probe_p): a sum in order, as np.cumsum adds."""
    r = np.arange(n + 1) / n
    y = probe_p * (2.0 * r) if three_d else probe_p
    terms = (r[1:] - r[:-1]) * (y[:, 1:] + y[:, :-1]) / 2.0
    return np.cumsum(terms, axis=1)[:, -1] if probe_p.shape[0] else np.zeros(0)


def _bound(d1, d2):
    """``lattice._bound`` on arrays."""
    a1, a2 = np.abs(d1), np.abs(d2)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = a1 / a2
    den = np.where((d1 * d2 > 0.0) & np.isfinite(ratio), np.minimum(np.maximum(ratio, _P_LOW), 4.0) - 1.0,
                   _P_LOW - 1.0)
    return np.maximum(a2, 0.25 * a1) / den


def first_bad(z, err, tol):
    """``lattice._first_bad``: the shallowest depth with err > tol, else the deepest depth (0 for none)."""
    bad = err > tol
    return float(z[bad].min()) if bad.any() else float(z.max(initial=0.0))
