"""How far does one extra fill move the fits?  Issue 11's sparse-point target, mass by mass.

Run:  python -m benchmarks.bench_one_fill

A campaign of 8 poured masses (10-200 g) x 8 fills from the simulator's OSL truth and packing noise
(tests/helpers/campaign.py) is fitted at rho* = 1.55 g/cm3 with every default model of /fits, as the
service does (service.analysis.fits).  Then one fill reading the truth + z packing sd is added at
one mass and the fits are redone (z = 0: a fill on the truth, which shows what the fit's own
misfit at that mass does).  The table gives, per (mass, z), each free parameter's shift in
units of its standard error before the fill, and the largest.  Target: <= 0.3.
tests/test_service/test_upload_one_fill.py checks the in-span cases through POST /runs.
"""

from __future__ import annotations

from service import analysis
from service.schemas.results import FitsRead
from tests.helpers.campaign import offset_fill, simulated_runs

MASSES_G = (10, 25, 50, 75, 100, 125, 175, 200)
EXTRA_G = (5.0, 10.0, 50.0, 150.0, 200.0, 260.0)
Z = (-2.0, -1.0, 0.0, 1.0, 2.0)
RHO = 1.55


def _params(doc: FitsRead) -> dict[str, tuple[float | None, float | None]]:
    return {f"{f.model} {k}": (p.value, p.stderr) for f in doc.fits if f.success
            for k, p in (f.params or {}).items() if k in (f.free or [])}


def main() -> None:
    runs = simulated_runs(MASSES_G, 8, seed=1)
    names = analysis.default_models()
    before = _params(analysis.fits(runs, analysis.Selection(RHO), names))
    keys = list(before)
    print(f"campaign: {len(MASSES_G)} masses {MASSES_G[0]}-{MASSES_G[-1]} g x 8 fills; models {', '.join(names)}")
    print("| extra fill at | z | " + " | ".join(keys) + " | largest |")
    print("|---:|---:|" + "---:|" * (len(keys) + 1))
    for mass_g in EXTRA_G:
        for z in Z:
            extra = offset_fill(mass_g, z, run_id=10_000)
            after = _params(analysis.fits(runs + [extra], analysis.Selection(RHO), names))
            moved = [(after[k][0] - v) / s for k, (v, s) in before.items()]
            worst = max(range(len(keys)), key=lambda i: abs(moved[i]))
            print(f"| {mass_g:g} g | {z:+g} | " + " | ".join(f"{m:+.2f}" for m in moved)
                  + f" | {abs(moved[worst]):.2f} ({keys[worst]}) |", flush=True)


if __name__ == "__main__":
    main()
