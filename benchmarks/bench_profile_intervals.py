"""What /fits?intervals=profile (and the default, auto) cost: each model's fit with and without profiles.

Run:  python -m benchmarks.bench_profile_intervals [--repeat 3] [--calibrated]

The campaign of docs/guide/statistics.md's figure (8 poured masses x 8 fills from the simulator's OSL
truth and packing noise, plus single fills at 5, 150 and 260 g; rho* = 1.55 g/cm3), fitted as /fits
fits it (``service.analysis.fit_one``), once with the default linearised errors and once with the
profile intervals of every free parameter (68.3 % and 95 %), and as the default (intervals=auto) does:
profiles only where the fit's linearisation check fails ("check" says whether it passed).  Times are
medians of ``--repeat`` calls after a warm-up; the last line is the whole /fits computation for the
default models.  ``--calibrated`` adds /fits?intervals=calibrated (the profiles at likelihood-ratio thresholds
from 59 parametric-bootstrap replicates per fit; timed once, after the warm-up, whatever ``--repeat``).  A
second table times the default where it tests its intervals: OSL on single fills (``tested``).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from benchmarks.timing import median_time_s
from service import analysis
from service.schemas.results import FitRead
from tests.helpers.campaign import simulated_runs

RHO = 1.55


def once_s(fn: Callable[[], object]) -> float:
    """One call's duration (s): a calibrated fit costs tens of seconds, and its warm-up is the other columns'."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def run(repeat: int, calibrated: bool = False) -> str:
    runs = simulated_runs((10, 25, 50, 75, 100, 125, 175, 200), 8, seed=1)
    runs += simulated_runs((5, 150, 260), 1, seed=99, first_id=10_000)
    sel = analysis.Selection(RHO)
    used, _ = analysis.select_runs(runs, sel)
    rig = analysis.rig_of(used, None)
    pts = analysis.ensemble(runs, sel).points
    m_t, m_e, delta, sem = (np.array([getattr(p, k) for p in pts], float)
                            for k in ("mass_total_g", "mass_apparent_g", "delta_used_g", "sem_used_g"))
    extra = (" calibrated (s) |", "---:|") if calibrated else ("", "")
    lines = ["| model | free parameters | linearised (s) | with profile intervals (s) | ratio | auto (s) | check |"
             + extra[0], "|---|---:|---:|---:|---:|---:|---|" + extra[1]]
    for name in analysis.default_models():
        def one(profile: bool, auto: bool = False, name: str = name, calibrate: bool = False) -> FitRead:
            return analysis.fit_one(name, m_t, m_e, delta, rig=rig, sel=sel, sem=sem, profile=profile, auto=auto,
                                    calibrate=calibrate)
        doc = one(True)  # warm-up (numba, the elastic table)
        fast, slow = median_time_s(lambda: one(False), repeat), median_time_s(lambda: one(True), repeat)
        auto = median_time_s(lambda: one(False, True), repeat)
        cal = f" {once_s(lambda: one(True, calibrate=True)):.1f} |" if calibrated else ""
        n_free = len(doc.free or [])
        check = {True: "passed", False: "failed", None: "-"}[doc.linearised_trusted]
        lines.append(f"| {name} | {n_free} | {fast:.2f} | {slow:.2f} | {slow / fast:.1f} | {auto:.2f} | {check} |"
                     + cal)
    names = analysis.default_models()
    fast = median_time_s(lambda: analysis.fits(runs, sel, names, "linearised"), repeat)
    slow = median_time_s(lambda: analysis.fits(runs, sel, names, "profile"), repeat)
    auto = median_time_s(lambda: analysis.fits(runs, sel, names), repeat)
    cal = f" {once_s(lambda: analysis.fits(runs, sel, names, 'calibrated')):.1f} |" if calibrated else ""
    lines.append(f"| all default models (/fits) | | {fast:.2f} | {slow:.2f} | {slow / fast:.1f} | {auto:.2f} | |" + cal)
    return "\n".join(lines + ["", tested(repeat)])


def tested(repeat: int, seeds: tuple[int, ...] = (1, 2, 3)) -> str:
    """What the default costs where it tests its intervals: OSL on single fills (10 masses, 10-200 g, one fill
    each and a second at three of them, the simulator's truth and noise), where /fits draws each profile end at
    thresholds from 59 parametric-bootstrap replicates (interval_kind profile-tested), against Wilks' profile
    (intervals=profile) on the same points.  One campaign per seed; medians of ``repeat`` calls after a warm-up."""
    lines = ["| OSL, single fills (seed) | profile, Wilks (s) | default, tested (s) | ratio | default's kind |",
             "|---|---:|---:|---:|---|"]
    for seed in seeds:
        masses = tuple(float(m) for m in np.linspace(10.0, 200.0, 10))
        runs = simulated_runs(masses, 1, seed=seed)
        # a second fill at three of the masses, so that the dispersion model gives every point its error
        runs += simulated_runs(masses[1::3], 1, seed=100 + seed, first_id=10_000)
        sel = analysis.Selection(RHO)
        doc = analysis.fits(runs, sel, ("osl",))  # warm-up, and what the default serves
        wilks = median_time_s(lambda runs=runs, sel=sel: analysis.fits(runs, sel, ("osl",), "profile"), repeat)
        auto = median_time_s(lambda runs=runs, sel=sel: analysis.fits(runs, sel, ("osl",)), repeat)
        (fit,) = doc.fits
        kinds = sorted({p.interval_kind or "-" for p in fit.params.values()})
        lines.append(f"| {seed} | {wilks:.2f} | {auto:.2f} | {auto / wilks:.1f} | {', '.join(kinds)} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--calibrated", action="store_true", help="also time /fits?intervals=calibrated (once)")
    args = ap.parse_args()
    print(run(args.repeat, args.calibrated))


if __name__ == "__main__":
    main()
