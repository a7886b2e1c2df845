"""The elastic models: accuracy costs time, the table's error, the fit's time, f0(inf), and the overshoot.

Run:  python -m benchmarks.bench_elastic [--quick] [--overshoot]

Prints markdown tables (docs/theory/elastic.md quotes them).  Times are medians of repeated calls on this
shared machine: compare rows of one run with each other.  Errors are against a reference mesh of 16
cells across the radius (graded); the table's own error bound is the one stored by
``python -m models.elastic.build_table``.  ``--overshoot`` adds the Coulomb-wall scan (minutes).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from models.elastic import column, coulomb, fem, table
from models.fitting import fit_model
from models.overload import overshoot
from models.prediction import predict
from models.table1 import TABLE1

PHI_W = 22.0
MU = math.tan(math.radians(PHI_W))
RIG = dict(density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=PHI_W)


def _plate_f(x: np.ndarray, nu: float, bottom: str, n_r: int) -> tuple[np.ndarray, np.ndarray]:
    f0, fq = np.zeros(x.size), np.zeros(x.size)
    for i, v in enumerate(x):
        f0[i], fq[i] = column.plate_f(float(v), nu, MU, "free", bottom, n_r)
    return f0, fq


def accuracy_table(nu: float, bottom: str, quick: bool) -> None:
    x = np.linspace(0.015, 3.0, 200)
    check = x[::20 if quick else 10]
    ref0, refq = _plate_f(check, nu, bottom, 16)
    print(f"\n### f0, fQ on 200 points, x in (0, 3], nu = {nu}, phi_w = {PHI_W:g} deg, free top, {bottom} plate\n")
    print("| method | max error f0 | max error fQ | time for 200 points (s) |")
    print("|---|---|---|---|")
    for n_r in ((2, 4) if quick else (2, 4, 8)):
        t = time.perf_counter()
        _plate_f(x, nu, bottom, n_r)
        dt = time.perf_counter() - t
        c0, cq = _plate_f(check, nu, bottom, n_r)
        print(f"| FE, {n_r} cells across R | {np.abs(c0 - ref0).max():.1e} | {np.abs(cq - refq).max():.1e} "
              f"| {dt:.2f} |")
    tab = table.load()
    if tab is not None:
        times = []
        for _ in range(7):
            t = time.perf_counter()
            tab.values("free", bottom, MU, nu, x)
            times.append(time.perf_counter() - t)
        v = tab.values("free", bottom, MU, nu, check)
        print(f"| table (cubic splines), stated bound {v.f0_error:.1e} / {v.fq_error:.1e} | "
              f"{np.abs(v.f0 - ref0).max():.1e} | {np.abs(v.fq - refq).max():.1e} | {statistics.median(times):.4f} |")


def convergence_orders() -> None:
    """Observed order of the plate force (H = 3 R, nu = 0.3) under mesh halving, graded against uniform."""
    print("\n### Mesh convergence of the integrated plate force (H = 3 R, nu = 0.3, gravity)\n")
    print("| plate | mesh | n_r = 2, 4, 8, 16: successive differences | observed orders |")
    print("|---|---|---|---|")
    saved = fem.GRADING
    try:
        for bottom in ("frictionless", "rough"):
            for grading in (1.0, saved):
                fem.GRADING = grading
                v = [fem.solve_column(3.0, 0.3, MU, bottom=bottom, n_r=n, loads=((1.0, 0.0),)).loads[0].plate_force
                     for n in (2, 4, 8, 16)]
                d = np.abs(np.diff(v))
                orders = np.log2(d[:-1] / d[1:])
                name = "uniform" if grading == 1.0 else f"graded (power {grading:g})"
                print(f"| {bottom} | {name} | {', '.join(f'{x:.1e}' for x in d)} | "
                      f"{', '.join(f'{o:.2f}' for o in orders)} |")
    finally:
        fem.GRADING = saved


def table_errors() -> None:
    tab = table.load()
    if tab is None:
        print("\n(no table: run python -m models.elastic.build_table)")
        return
    print("\n### The table's measured errors (between the nodes, against direct solves)\n")
    print("| top / plate | interpolation f0 | interpolation fQ | discretisation f0 | discretisation fQ |")
    print("|---|---|---|---|---|")
    for top in ("free", "piston"):
        for bottom in ("frictionless", "rough"):
            e = tab._data[f"{top}_{bottom}_error"]
            print(f"| {top} / {bottom} | {e[0]:.1e} | {e[1]:.1e} | {e[2]:.1e} | {e[3]:.1e} |")


def fit_timing(quick: bool) -> None:
    nu = 0.37
    m_inf = column.m_inf_g(nu, density_g_cm3=1.51, diameter_cm=3.8, mu_w=MU)
    x = np.linspace(0.1, 3.0, 30)
    f = column.elastic_f(x, nu, MU)  # the data: direct solves, not the table
    rng = np.random.default_rng(1)
    delta = 0.01 * m_inf * np.ones(x.size)
    data = m_inf * f.f0 + rng.normal(0.0, 0.2 * delta)
    times, fits = [], []
    for _ in range(3 if quick else 7):
        t = time.perf_counter()
        fits.append(fit_model("elastic", x * m_inf, data, delta, **RIG))
        times.append(time.perf_counter() - t)
    fit = fits[-1]
    print("\n### Fit of nu to a 30-point curve (direct solves at nu = 0.37, noise 0.2 % of M_inf)\n")
    print("| nu fitted | stderr | E | median time (s) | first call (s) |")
    print("|---|---|---|---|---|")
    print(f"| {fit.params['nu']:.4f} | {fit.stderr['nu']:.1e} | {fit.e:.3f} | {statistics.median(times):.3f} | "
          f"{times[0]:.3f} |")


def elastic_overshoot_table() -> None:
    """max over x of f0 + fQ (M_e / M_inf at Q = M_inf) and of fQ, from the table, for every top and plate."""
    tab = table.load()
    if tab is None:
        return
    x = np.linspace(0.0, 7.0, 1401)
    print(f"\n### `elastic`, Q = M_inf: max over x in [0, 7] of f0 + fQ, and of fQ (phi_w = {PHI_W:g} deg, table)\n")
    print("| top / plate | " + " | ".join(f"nu = {nu:g}" for nu in (0.1, 0.2, 0.3, 0.4, 0.46)) + " |")
    print("|---" * 6 + "|")
    for top in ("free", "piston"):
        for bottom in ("frictionless", "rough"):
            cells = []
            for nu in (0.1, 0.2, 0.3, 0.4, 0.46):
                v = tab.values(top, bottom, MU, nu, x)
                i = int(np.argmax(v.f0 + v.fq))
                cells.append(f"{(v.f0 + v.fq)[i]:.4f} (x={x[i]:g}), fQ {v.fq.max():.4f}")
            print(f"| {top} / {bottom} | " + " | ".join(cells) + " |")


def rough_plate_check() -> None:
    """The rough plate's f0 + fQ > 1 by mesh, and its plate force two ways (reactions; stresses integrated)."""
    nu, x = 0.4, 0.37
    height = column.height_over_radius(x, nu, MU)
    print(f"\n### Rough plate, nu = {nu}, x = {x}: f0 + fQ by mesh; plate force under gravity (rho g R^3) two ways\n")
    print("| cells across R | f0 + fQ | plate force, reactions | plate force, stresses integrated |")
    print("|---|---|---|---|")
    for n_r in (4, 8, 16, 32):
        sol = fem.solve_column(height, nu, MU, bottom="rough", n_r=n_r)
        f0 = sol.loads[0].plate_force / column.m_inf_unit(nu, MU)
        fq = sol.loads[1].plate_force / math.pi
        print(f"| {n_r} | {f0 + fq:.4f} | {sol.loads[0].plate_force:.5f} | {fem.boundary_forces(sol, 0)[0]:.5f} |")


def f0_infinity_table() -> None:
    print(f"\n### f0(inf): the deep plate reading over M_inf (phi_w = {PHI_W:g} deg, direct solves)\n")
    print("| nu | frictionless plate | rough plate |")
    print("|---|---|---|")
    for nu in (0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45):
        a, ea = column.f0_infinity(nu, MU)
        b, eb = column.f0_infinity(nu, MU, bottom="rough")
        print(f"| {nu} | {a:.4f} ± {ea:.0e} | {b:.4f} ± {eb:.0e} |")


def overshoot_scan(quick: bool) -> None:
    lowerings = np.geomspace(0.1, 1000.0, 33)  # 8 per decade
    shown = [1.0, 3.16, 10.0, 31.6, 100.0, 1000.0]
    xs = np.array([0.1, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0]) if not quick else np.array([0.25, 1.0, 2.0])
    nus = (0.2, 0.3, 0.4) if not quick else (0.3,)
    print("\n### Coulomb wall, Q = M_inf: max over M_t <= 3 M_inf of M_e / M_inf at each lowering "
          "delta E / (rho g R^2)\n")
    print("| nu | " + " | ".join(f"{v:g}" for v in shown) + " | elastic baseline |")
    print("|---" * (len(shown) + 2) + "|")
    curves = {}
    for nu in nus:
        unit = column.m_inf_unit(nu, MU)
        table_m = np.zeros((xs.size, lowerings.size + 1))
        for i, x in enumerate(xs):
            h = coulomb.lowering_history(column.height_over_radius(x, nu, MU), nu, MU, 0.0, pressure=unit / math.pi,
                                         targets=lowerings)
            table_m[i] = h.plate_force / unit
        curves[nu] = table_m
        el = [column.plate_f(float(x), nu, MU, "free", "frictionless", 4) for x in xs]
        base = max(a + b for a, b in el)
        cells = []
        for v in shown:
            j = 1 + int(np.argmin(np.abs(lowerings - v)))
            i = int(np.argmax(table_m[:, j]))
            cells.append(f"{table_m[i, j]:.3f} (x={xs[i]:g})")
        print(f"| {nu} | " + " | ".join(cells) + f" | {base:.3f} |")
    nu = 0.3 if 0.3 in curves else nus[0]
    print(f"\nM_e / M_inf against x = M_t / M_inf at Q = M_inf, nu = {nu}, for each lowering\n")
    print("| lowering | " + " | ".join(f"{x:g}" for x in xs) + " |")
    print("|---" * (xs.size + 1) + "|")
    for v in shown:
        j = 1 + int(np.argmin(np.abs(lowerings - v)))
        print(f"| {v:g} | " + " | ".join(f"{m:.3f}" for m in curves[nu][:, j]) + " |")
    el = [column.plate_f(float(x), nu, MU, "free", "frictionless", 4) for x in xs]
    print("| elastic | " + " | ".join(f"{a + b:.3f}" for a, b in el) + " |")
    print("\nOSL (Table 1 parameters, same rig): max M_e / M_inf at Q = M_inf over M_t <= 3 M_inf\n")
    print("| rho | eta1 | eta2 | max M_e / M_inf | at x |")
    print("|---|---|---|---|---|")
    for row in TABLE1:
        params = {"eta1": row.eta1, "eta2": row.eta2}
        m_inf = predict("osl", params, mass_total_g=[1.0], density_g_cm3=row.density_g_cm3, diameter_cm=3.8,
                        phi_w_deg=PHI_W).m_inf_g
        o = overshoot("osl", params, overload_g=m_inf, density_g_cm3=row.density_g_cm3, diameter_cm=3.8,
                      phi_w_deg=PHI_W, mass_total_max_g=3.0 * m_inf)
        print(f"| {row.density_g_cm3} | {row.eta1} | {row.eta2} | {o.max_mass_apparent_g / m_inf:.3f} | "
              f"{o.at_mass_total_g / m_inf:.2f} |")


def coulomb_convergence() -> None:
    nu = 0.3
    unit = column.m_inf_unit(nu, MU)
    print("\n### Coulomb wall: convergence of M_e / M_inf (nu = 0.3, Q = M_inf) in mesh and lowering increments\n")
    print("| cells across R | increments per decade | x = 1, lowering 10 | x = 2, lowering 10 | x = 2, lowering 1000 "
          "| time (s) |")
    print("|---|---|---|---|---|---|")
    for n_r, per_decade in ((4, 8), (4, 16), (8, 8), (8, 16)):
        lowerings = np.geomspace(0.1, 1000.0, 4 * per_decade + 1)
        j10 = 1 + int(np.argmin(np.abs(lowerings - 10.0)))
        t = time.perf_counter()
        out = []
        for x in (1.0, 2.0):
            h = coulomb.lowering_history(column.height_over_radius(x, nu, MU), nu, MU, 0.0, pressure=unit / math.pi,
                                         n_r=n_r, targets=lowerings)
            out.append(h.plate_force / unit)
        dt = time.perf_counter() - t
        print(f"| {n_r} | {per_decade} | {out[0][j10]:.4f} | {out[1][j10]:.4f} | {out[1][-1]:.4f} | {dt:.1f} |")
    print("\nLarge lowering (1000) against the fully mobilised `elastic` column, x = 2, nu = 0.3, Q = M_inf\n")
    print("| cells across R | elastic_coulomb | elastic | difference (M_inf) |")
    print("|---|---|---|---|")
    height = column.height_over_radius(2.0, nu, MU)
    for n_r in (4, 8, 16):
        h = coulomb.lowering_history(height, nu, MU, 0.0, pressure=unit / math.pi, n_r=n_r,
                                     targets=np.geomspace(0.1, 1000.0, 17))
        el = fem.solve_column(height, nu, MU, n_r=n_r).loads
        base = (el[0].plate_force + el[1].plate_force * unit / math.pi) / unit
        print(f"| {n_r} | {h.plate_force[-1] / unit:.5f} | {base:.5f} | {h.plate_force[-1] / unit - base:.5f} |")


def rough_plate_overshoot() -> None:
    """Q = M_inf on a rough plate: the Coulomb wall (8 cells across R) against the elastic baseline."""
    lowerings = np.geomspace(0.1, 1000.0, 33)
    shown = (1.0, 10.0, 1000.0)
    print("\n### Rough plate, Q = M_inf: M_e / M_inf of the Coulomb wall at lowerings 1, 10, 1000, and `elastic`\n")
    print("| nu | x | lowering 1 | lowering 10 | lowering 1000 | elastic |")
    print("|---|---|---|---|---|---|")
    for nu in (0.3, 0.4):
        unit = column.m_inf_unit(nu, MU)
        for x in (0.15, 0.25, 0.37, 0.5, 0.75, 1.0):
            h = coulomb.lowering_history(column.height_over_radius(x, nu, MU), nu, MU, 0.0, pressure=unit / math.pi,
                                         bottom="rough", n_r=8, targets=lowerings)
            m = h.plate_force / unit
            cells = [m[1 + int(np.argmin(np.abs(lowerings - v)))] for v in shown]
            base = sum(column.plate_f(x, nu, MU, "free", "rough", 8))
            print(f"| {nu} | {x:g} | " + " | ".join(f"{c:.4f}" for c in cells) + f" | {base:.4f} |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer meshes and points")
    p.add_argument("--overshoot", action="store_true", help="add the Coulomb-wall overshoot scan (minutes)")
    args = p.parse_args()
    table_errors()
    convergence_orders()
    accuracy_table(0.3, "frictionless", args.quick)
    if not args.quick:
        accuracy_table(0.3, "rough", args.quick)
    fit_timing(args.quick)
    elastic_overshoot_table()
    rough_plate_check()
    f0_infinity_table()
    if args.overshoot:
        coulomb_convergence()
        overshoot_scan(args.quick)
        rough_plate_overshoot()


if __name__ == "__main__":
    main()
