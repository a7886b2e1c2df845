"""Is the uniform design's eta2 biased, or was it low by chance?  Many seeds of its end state.

Run:  python -m benchmarks.bench_uniform_bias [--seeds 200] [--fills 24] [--first-seed 0]

The planner benchmark (bench_adaptive) runs the paper's uniform design through the simulated rig: 12
poured masses spread in sqrt(M_t) from the gauge's shortest column to 180 g at rho* = 1.56 g/cm3, one
fill at each per round, until eta2's error is <= 0.03 (about 24 fills per mass).  Each such campaign
takes an hour of simulated fills, so only a handful of seeds exist.  Here its end state is drawn
directly, many times: the simulator's truth (OSL with Table 1's parameters at 1.56, predict at the
simulator's tolerance, 1e-3 of M_inf) at those masses, plus the simulator's packing noise,
sd = 3 g (M_e / M_inf)^2, averaged over ``--fills`` fills per mass; the points' standard errors are
the noise law's (this tests the estimator, not the dispersion model).  OSL is fitted as /fits does.

Printed: the mean of z = (estimate - truth) / stderr for eta1 and eta2 with its standard error
(sd / sqrt(seeds)), the mean of (estimate - truth), and how often z < 0.  An unbiased estimator gives
mean z within about 2 standard errors of 0 and z < 0 about half the time.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

import simulator
from daq.cli.demo import _smallest_gaugeable_mass_g
from models.fitting import fit_model
from models.prediction import predict
from models.spacing import sqrt_spaced_masses_g

RHO = 1.56
TRUTH = {"eta1": 0.71, "eta2": 0.85}  # Table 1 at 1.56 g/cm3, the scene's truth there


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--fills", type=int, default=24)
    ap.add_argument("--first-seed", type=int, default=0)
    args = ap.parse_args()
    scene = simulator.load_scene("paper")
    rig = dict(density_g_cm3=RHO, diameter_cm=float(scene.rig.diameter_cm), phi_w_deg=float(scene.rig.phi_w_deg))
    masses = np.array(sqrt_spaced_masses_g(_smallest_gaugeable_mass_g(scene), float(scene.rig.mass_total_max_g), 12))
    truth = predict("osl", TRUTH, mass_total_g=masses, tolerance=1e-3, **rig)
    sem = (3.0 * (truth.mass_apparent_g / truth.m_inf_g) ** 2 + 1e-3) / math.sqrt(args.fills)
    print(f"# masses {masses.tolist()} g, x up to {masses.max() / truth.m_inf_g:.2f}, {args.fills} fills each")
    z: dict[str, list[float]] = {k: [] for k in TRUTH}
    d: dict[str, list[float]] = {k: [] for k in TRUTH}
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        m_e = truth.mass_apparent_g + sem * np.random.default_rng(seed).standard_normal(masses.size)
        fit = fit_model("osl", masses, m_e, sem * math.sqrt(args.fills), sigma_g=sem, **rig)
        if not fit.success:
            continue
        for k, v in TRUTH.items():
            if fit.stderr.get(k):
                z[k].append((fit.params[k] - v) / fit.stderr[k])
                d[k].append(fit.params[k] - v)
    print("| parameter | seeds | mean z | sd z | mean (estimate - truth) | z < 0 | sum z | sum z^2 |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for k in TRUTH:
        zs, ds = np.array(z[k]), np.array(d[k])
        print(f"| {k} | {zs.size} | {zs.mean():+.3f} +- {zs.std(ddof=1) / math.sqrt(zs.size):.3f} | "
              f"{zs.std(ddof=1):.3f} | {ds.mean():+.4f} +- {ds.std(ddof=1) / math.sqrt(ds.size):.4f} | "
              f"{int((zs < 0).sum())}/{zs.size} | {zs.sum():.3f} | {(zs * zs).sum():.3f} |")


if __name__ == "__main__":
    main()
