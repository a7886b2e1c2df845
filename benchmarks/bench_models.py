"""Accuracy costs time: OSL-3D resolution -> error -> time, and fit tolerance -> error -> time.

Run:  python -m benchmarks.bench_models [--quick]

Prints markdown tables (docs/benchmarks.md quotes them).  Times are medians of repeated calls on this
machine, after a warm-up (numba compiles on first use); the machine is shared, so compare rows
of one run with each other rather than with another day's numbers.  Errors are measured against
a reference computed at 32x the default resolution; near the singular depths of ill-posed
parameter sets (docs/theory/osl.md, 'Validity depths') no resolution converges, which the "outside" columns
separate out.
"""

from __future__ import annotations

import argparse
import math
from functools import partial

import numpy as np

from benchmarks.ife_moc_table import ife_moc_table
from benchmarks.timing import median_time_s
from models.fitting import fit_model
from models.osl.params import characteristics, m_inf_unit
from models.osl.solver import osl_curve
from models.osl.validity import osl_validity
from models.prediction import predict
from models.table1 import TABLE1

MU_W = math.tan(math.radians(22.0))
RIG = dict(density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22.0)
SETS = {
    "Table 1 row 1 (eta1 0.55, eta2 1.03)": (0.55, 1.03),
    "Table 1 row 4 (eta1 0.87, eta2 0.49)": (0.87, 0.49),
    "well posed (eta1 0.55, eta2 0)": (0.55, 0.0),
}


def curve_table(repeat: int, resolutions: tuple[int, ...]) -> str:
    x = np.linspace(0.0, 4.0, 200)
    rows = ["| parameters | N | max err f0 | max err fQ | max err fQ farther than 0.1 from x_k | fQ flagged converged "
            "| err <= estimate | time (ms) |", "|---|---|---|---|---|---|---|---|"]
    for label, (e1, e2) in SETS.items():
        ref = osl_curve(x, eta1=e1, eta2=e2, mu_w=MU_W, resolution=2048)
        ch = characteristics(e1, e2)  # the corner front returns to the wall every Z (kinks; cusps if eta2 > 0)
        xk = np.arange(1, 4) * ch.round_trip_depth / m_inf_unit(e1, e2, MU_W)
        far = np.all(np.abs(x[:, None] - xk[None, :]) > 0.1, axis=1) if xk.size else np.ones(x.size, bool)
        for n in resolutions:
            c = osl_curve(x, eta1=e1, eta2=e2, mu_w=MU_W, resolution=n)
            e0, eq = np.abs(c.f0 - ref.f0), np.abs(c.fq - ref.fq)
            bound = bool(np.all(e0 <= c.f0_error + 1e-9) and np.all(eq <= c.fq_error + 1e-9))
            t = median_time_s(partial(osl_curve, x, eta1=e1, eta2=e2, mu_w=MU_W, resolution=n), repeat)
            rows.append(f"| {label} | {n} | {e0.max():.1e} | {eq.max():.1e} | {eq[far].max():.1e} | "
                        f"{int(c.fq_converged.sum())}/200 | {'yes' if bound else 'NO'} | {t * 1e3:.2f} |")
    return "\n".join(rows)


def fit_table(repeat: int) -> str:
    m_t = np.linspace(5.0, 190.0, 30)  # up to x = 3.6 for row 1
    rows = ["| parameters | tolerance | resolution | error eta1 | error eta2 | E | time (ms) |",
            "|---|---|---|---|---|---|---|"]
    for label, (e1, e2) in list(SETS.items())[:2]:
        rho = 1.51 if e2 > 0.8 else 1.59
        rig = dict(RIG, density_g_cm3=rho)
        truth = predict("osl", {"eta1": e1, "eta2": e2}, mass_total_g=m_t, resolution=512, **rig).mass_apparent_g
        delta = 0.05 + 0.04 * truth  # the shape of the paper's dispersion (Fig. 1a)
        for tol, n in ((1e-3, 32), (1e-4, 32), (1e-6, 64), (1e-8, 64), (1e-8, 128)):
            run = partial(fit_model, "osl", m_t, truth, delta, tolerance=tol, resolution=n, **rig)
            fit = run()
            t = median_time_s(run, repeat)
            rows.append(f"| {label} | {tol:g} | {n} | {abs(fit.params['eta1'] - e1):.1e} | "
                        f"{abs(fit.params['eta2'] - e2):.1e} | {fit.e:.1e} | {t * 1e3:.1f} |")
    return "\n".join(rows)


def validity_table() -> str:
    """The closed-form validity limits of OSL-3D for the paper's Table 1 (no timing)."""
    rows = ["| rho (g/cm3) | eta1, eta2 | M_inf (g) | delta | front returns x_k (M_t) | overload field unbounded "
            "from | M_e undefined from |", "|---|---|---|---|---|---|---|"]
    for r in TABLE1:
        v = osl_validity(r.eta1, r.eta2, phi_w_deg=22.0, density_g_cm3=r.density_g_cm3, diameter_cm=3.8)
        returns = ", ".join(f"{m / v.m_inf_g:.2f} ({m:.0f} g)" for m in v.singular_mass_total_g)
        rows.append(f"| {r.density_g_cm3} | {r.eta1}, {r.eta2} | {v.m_inf_g:.1f} | {v.delta:.3f} | {returns} | "
                    f"x = {v.field_unbounded_from_mass_total_g / v.m_inf_g:.2f} "
                    f"({v.field_unbounded_from_mass_total_g:.0f} g) | "
                    f"x = {v.undefined_from_mass_total_g / v.m_inf_g:.2f} ({v.undefined_from_mass_total_g:.0f} g) |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_models", description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (rougher medians)")
    args = parser.parse_args(argv)
    repeat = 5 if args.quick else 25
    print("### OSL-3D validity for the paper's Table 1 (closed form, docs/theory/osl.md, 'Validity depths')\n")
    print(validity_table())
    print()
    print("### OSL-3D: f0 and fQ on 200 x-points in [0, 4] (reference: N = 2048)\n")
    print(curve_table(repeat, (32, 64, 128, 256)))
    print("\n### OSL fit of (eta1, eta2) to a 30-point noise-free curve (M_t 5..190 g)\n")
    print(fit_table(max(3, repeat // 5)))
    print("\n### IFE by the method of characteristics: 30 points to 300 g (25/22 deg, 1.51 g/cm3)\n")
    print(ife_moc_table(partial(median_time_s, repeat=max(3, repeat // 5))))


if __name__ == "__main__":
    main()
