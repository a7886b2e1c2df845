"""What the planner's derivatives cost: propose_fills with the solver Jacobian against predict's.

Run:  python -m benchmarks.bench_plan [--repeat 5]

The planner (models.design.propose_fills) weighs every ensemble point and every candidate batch by
d M_e / d (eta1, eta2).  "solver" (the default) takes them as the fits' standard errors do
(models.fitting.model_jacobian_g: central differences at a resolution raised until the values are
accurate); "predict" at predict's default resolution, the planner's former derivatives.  Two
campaigns: "front returns" (7 masses 11-180 g at rho 1.56, 10 fills, Delta = 0.2 g + 1 % of M_e,
the deepest points just past front returns; 12 candidate masses 10-200 g at Q = 0) and "simulated"
(8 masses x 8 fills of tests/helpers/campaign.py at rho 1.55, as ``daq plan`` / GET /plan see it:
service.planning.plan's points, fits and candidates).  Times are medians of ``--repeat`` calls
after one warm-up; "ratio" is solver / predict within this run.  The last column is the whole
service.planning.plan (fits of OSL, Janssen and the elastic column included; solver Jacobian).
"""

from __future__ import annotations

import argparse
import dataclasses
from functools import partial

import numpy as np

import models
from benchmarks.timing import median_time_s
from models.design import DesignPoint, ModelFit, candidate_grid, propose_fills
from service.analysis import planning
from tests.helpers.campaign import simulated_runs


def front_returns() -> tuple[list[DesignPoint], ModelFit, list, list, dict]:
    column = dict(density_g_cm3=1.56, diameter_cm=3.8, phi_w_deg=22.0)
    params = dict(zip(("eta1", "eta2"), models.osl_parameters_at(1.56)))
    masses = np.array([11.0, 20.0, 35.0, 60.0, 90.0, 130.0, 180.0])
    m_e = models.predict("osl", params, mass_total_g=masses, **column).mass_apparent_g
    points = [DesignPoint(float(m), 0.0, float(v), 10, 0.2 + 0.01 * v) for m, v in zip(masses, m_e)]
    cands = candidate_grid(np.linspace(10, 200, 12), [0.0])
    return points, ModelFit("osl", params, ("eta1", "eta2")), [], cands, column


def simulated() -> tuple[list[DesignPoint], ModelFit, list, list, dict, list]:
    runs = [dataclasses.replace(r, bench_time_s=600.0) for r in
            simulated_runs((10, 25, 50, 75, 100, 125, 175, 200), 8, seed=1)]
    rho = 1.55
    rig = planning.rig_of(runs, None)
    ens = models.build_ensemble(planning.curves_of(runs), density_g_cm3=rho, mass_tolerance_g=0.5)
    points = [DesignPoint(p.mass_total_g, p.overload_g, p.mass_apparent_g, p.n, p.delta_g) for p in ens.points]
    column = rig.kwargs(rho)
    line = planning.spread_line(points)
    fitted = {name: planning._fit(name, points, line, column) for name in ("osl", "janssen", "elastic")}
    reference = fitted.pop("osl")
    return (points, reference, [f for f in fitted.values() if f is not None],
            planning._candidates(runs, None, None), column, runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    print("| campaign | candidates | predict (s) | solver (s) | ratio | eta2 stderr predict | eta2 stderr solver "
          "| whole plan() (s) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for label, case in (("front returns", front_returns()), ("simulated", simulated())):
        points, reference, rivals, cands, column = case[:5]
        out = {}
        for how in ("predict", "solver"):
            call = partial(propose_fills, points, reference=reference, rivals=rivals, candidates=cands,
                           time_per_fill_s=600.0, jacobian=how, **column)
            out[how] = (median_time_s(call, args.repeat), call().current["eta2_stderr"])
        whole = ""
        if len(case) > 5:
            whole = f"{median_time_s(partial(planning.plan, case[5], density_g_cm3=1.55), args.repeat):.2f}"
        (tp, sp), (ts, ss) = out["predict"], out["solver"]
        print(f"| {label} | {len(cands)} | {tp:.3f} | {ts:.3f} | {ts / tp:.2f} | {sp:.5f} | {ss:.5f} | {whole} |",
              flush=True)


if __name__ == "__main__":
    main()
