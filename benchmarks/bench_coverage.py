"""Do the fits' intervals cover?  Coverage of linearised and profile-likelihood intervals.

Run:  python -m benchmarks.bench_coverage [--seeds 200] [--profile-seeds-osl 20] [--fills 1 30]

For each of four truths (Janssen and OSL at the ends of the paper's Table 1) and each number of
fills per point, ``--seeds`` campaigns are simulated and fitted with the truth's own model.  A point
is the mean of n fills at one poured mass (10 masses, 10-120 g); each fill deviates from the truth by
the simulator's packing noise, sd = 3 g (M_e / M_inf)^2 (its PackingNoise defaults).  The points'
standard errors are those the service uses: with 30 fills, Delta / sqrt(30) with Delta from the
dispersion model fitted to the campaign's 10 groups (or a point's own spread where that is more
precise, models.dispersion); with one fill, the dispersion model's Delta taken as the true law (a
campaign with repeated fills elsewhere pins it down; this measures the intervals of the fit, not
the dispersion model).

Coverage: the share of campaigns whose interval contains the true parameter, for the 68.3 % and
95 % intervals; +- is the binomial standard deviation of that share.  Targets: 68 +- 3 % and
95 +- 2 %.  OSL profiles cost about a hundred fits each, so they run on the first
``--profile-seeds-osl`` seeds only (the row says how many).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from models.dispersion import fit_dispersion, point_errors
from models.fitting import fit_model
from models.predict import predict

MASSES_G = np.linspace(10.0, 120.0, 10)
DIAMETER_CM, PHI_W_DEG = 3.8, 22.0
TRUTHS = [  # (label, model, params, density)
    ("Janssen, M_inf 61.9 g (rho 1.51)", "janssen", {"m_inf_g": 61.9}, 1.51),
    ("Janssen, M_inf 48.5 g (rho 1.59)", "janssen", {"m_inf_g": 48.5}, 1.59),
    ("OSL row 1 (0.55, 1.03; rho 1.51)", "osl", {"eta1": 0.55, "eta2": 1.03}, 1.51),
    ("OSL row 4 (0.87, 0.49; rho 1.59)", "osl", {"eta1": 0.87, "eta2": 0.49}, 1.59),
]
LEVELS = (0.6827, 0.95)
Z = {0.6827: 1.0, 0.95: 1.959964}


def campaign(model: str, params: dict, rho: float, fills: int, rng: np.random.Generator):
    """(M_e means, their standard errors) of one simulated campaign."""
    kw = dict(density_g_cm3=rho, diameter_cm=DIAMETER_CM, phi_w_deg=PHI_W_DEG)
    truth = predict(model, params, mass_total_g=MASSES_G, tolerance=1e-3, **kw)
    sd = 3.0 * (truth.mass_apparent_g / truth.m_inf_g) ** 2 + 1e-3
    draws = truth.mass_apparent_g[:, None] + sd[:, None] * rng.standard_normal((MASSES_G.size, fills))
    means = draws.mean(axis=1)
    if fills == 1:
        return means, sd, sd
    # as the service does: the campaign's dispersion model, or a point's own spread where more precise
    spread = draws.std(axis=1, ddof=1)
    model = fit_dispersion(means, spread, [fills] * means.size, [rho] * means.size, reference_density_g_cm3=rho)
    delta, _ = point_errors(means, spread, [fills] * means.size, model)
    return means, delta / math.sqrt(fills), delta


def run(seeds: int, profile_seeds_osl: int, fills_list: list[int], models: tuple[str, ...] = ("janssen", "osl"),
        first_seed: int = 0) -> list[dict]:
    rows = []
    for label, model, params, rho in (t for t in TRUTHS if t[1] in models):
        for fills in fills_list:
            t0 = time.perf_counter()
            hits = {(kind, name, lv): [] for kind in ("linearised", "profile") for name in params for lv in LEVELS}
            n_profile = seeds if model != "osl" else min(profile_seeds_osl, seeds)
            for seed in range(first_seed, first_seed + seeds):
                rng = np.random.default_rng(1000 * fills + seed)
                m_e, sem, delta = campaign(model, params, rho, fills, rng)
                fit = fit_model(model, MASSES_G, m_e, delta, sigma_g=sem, density_g_cm3=rho, diameter_cm=DIAMETER_CM,
                                phi_w_deg=PHI_W_DEG, profile_levels=LEVELS if seed - first_seed < n_profile else ())
                if not fit.success:
                    continue
                for name, true in params.items():
                    se = fit.stderr.get(name)
                    for lv in LEVELS:
                        if se is not None:
                            hits[("linearised", name, lv)].append(abs(fit.params[name] - true) <= Z[lv] * se)
                        if fit.profile:
                            lo, hi = fit.profile[name][f"{100 * lv:.3g}"]
                            hits[("profile", name, lv)].append(lo <= true <= hi)
                if (seed - first_seed + 1) % 10 == 0:  # progress, so a long run can be timed early
                    print(f"#   seed {seed}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
            for kind in ("linearised", "profile"):
                for name in params:
                    n68, n95 = (hits[(kind, name, lv)] for lv in LEVELS)
                    if n68:
                        rows.append({"truth": label, "fills": fills, "interval": kind, "param": name, "n": len(n68),
                                     "k68": int(np.sum(n68)), "k95": int(np.sum(n95)),
                                     "c68": float(np.mean(n68)), "c95": float(np.mean(n95))})
            print(f"# {label}, {fills} fill(s): {time.perf_counter() - t0:.0f} s", flush=True)
    return rows


def table(rows: list[dict]) -> str:
    out = ["| truth | fills per point | interval | parameter | seeds | 68 % coverage | 95 % coverage |",
           "|---|---:|---|---|---:|---:|---:|"]
    for r in rows:
        s68 = 100 * math.sqrt(0.6827 * 0.3173 / r["n"])
        s95 = 100 * math.sqrt(0.95 * 0.05 / r["n"])
        out.append(f"| {r['truth']} | {r['fills']} | {r['interval']} | {r['param']} | {r['n']} "
                   f"| {100 * r['c68']:.1f} +- {s68:.1f} % | {100 * r['c95']:.1f} +- {s95:.1f} % |")
    # the hit counts, so that runs on disjoint seed ranges (--first-seed) can be added up exactly
    out += [f"# {r['truth']}, {r['fills']} fill(s), {r['interval']} {r['param']}: "
            f"68 % {r['k68']}/{r['n']}, 95 % {r['k95']}/{r['n']}" for r in rows]
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--profile-seeds-osl", type=int, default=20)
    ap.add_argument("--fills", type=int, nargs="+", default=[1, 30])
    ap.add_argument("--models", nargs="+", default=["janssen", "osl"], choices=["janssen", "osl"])
    ap.add_argument("--first-seed", type=int, default=0)
    args = ap.parse_args()
    print(table(run(args.seeds, args.profile_seeds_osl, args.fills, tuple(args.models), args.first_seed)))


if __name__ == "__main__":
    main()
