"""Adaptive campaign (plan -> acquire -> refit) against the paper's uniform design, on the simulator.

Both campaigns run on the simulated rig of scene ``paper`` (OSL truth with Table 1's parameters),
every fill through the real MT-SICS/GRBL/TAPR drivers into a real SQLite file, with the demo's
procedure (14 tap steps, 30 um lowering).  The yardstick is the same for both, computed by
``service.planning.plan`` on the store after each batch: the linearised standard error of eta2 from
a joint OSL fit to every point at rho*, and Delta BIC of Janssen against OSL.  A campaign is done
when eta2's error is <= 0.03 and Delta BIC >= 10.

* uniform: the paper's design, 12 poured masses spread in sqrt(M_t) from the gauge's shortest column
  to 180 g, one fill at each per round, no overload;
* adaptive: a pilot of 4 masses x 2 fills, then the planner's top proposal (5 fills), repeated;
  the planner may use the scene's piston set (20, 50, 100 g, on columns up to 40 g).

Run:  python -m benchmarks.bench_adaptive [--seeds 0 1 2] [--density 1.56] [--max-fills 480]
Prints a table: seed -> fills (and bench hours) each design needed, the error reached, the fitted
eta2 minus the simulator's true eta2, Delta BIC, and the ratio of fills.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

from sqlalchemy.orm import Session

import simulator
from daq.cli.demo import LOWER_UM, OVERLOADS_G, RELAX, TAP_SCHEDULE, _smallest_gaugeable_mass_g
from daq.procedure.campaign import FillSpec, run_campaign
from daq.procedure.fill import StopToken
from daq.procedure.plan import FillPlan, RelaxCriterion
from daq.rig.bench import open_sim_bench, sim_fill_metadata
from daq.store import make_engine
from daq.store.writer import RunWriter
from models.spacing import sqrt_spaced_masses_g
from service.analysis.planning import plan
from service.errors import AnalysisInputError
from service.repository import load_runs

ETA2_TARGET = 0.03
DELTA_BIC_TARGET = 10.0


class Campaign:
    """One simulated rig and one store; ``acquire`` adds fills, ``state`` evaluates the yardstick."""

    def __init__(self, seed: int, db_path: Path, density_g_cm3: float) -> None:
        self.rig = simulator.open_rig(f"adaptive-{seed}-{db_path.stem}", scene="paper", seed=seed)
        self.bench = open_sim_bench(self.rig)
        self.engine = make_engine(f"sqlite:///{db_path}")
        self.writer = RunWriter(self.engine)
        self.density = density_g_cm3
        self.template = FillPlan(mass_total_g=1.0, tap_schedule=TAP_SCHEDULE, lower_um=LOWER_UM,
                                 relax=RelaxCriterion(**RELAX),
                                 diameter_cm=float(self.rig.scene.rig.diameter_cm),
                                 metadata=sim_fill_metadata(self.rig))
        self.fills = 0
        self.bench_s = 0.0
        limits = self.rig.scene.rig
        self.overloads = tuple(q for q in OVERLOADS_G if q <= limits.overload_max_g)
        self.overload_mass_max_g = float(limits.overload_mass_total_max_g)

    def acquire(self, specs: list[FillSpec]) -> None:
        result = run_campaign(specs, self.template, self.bench, self.writer, campaign="bench-adaptive",
                              stop=StopToken())
        self.fills += len(specs)
        self.bench_s += sum(result.fill_times_s)

    def plan(self, fills: int = 5) -> dict | None:
        with Session(self.engine) as session:
            runs = load_runs(session)
        try:
            return plan(runs, density_g_cm3=self.density, fills=fills, count=1, eta2_stderr=ETA2_TARGET,
                        delta_bic=DELTA_BIC_TARGET, overloads_g=self.overloads,
                        overload_mass_total_max_g=self.overload_mass_max_g)
        except AnalysisInputError:
            return None

    def close(self) -> None:
        self.bench.devices.close()
        simulator.close_rig(self.rig.name)
        self.engine.dispose()


def done(p: dict | None) -> bool:
    if p is None:
        return False
    c = p["current"]
    bics = [v for k, v in c.items() if k.startswith("delta_bic_")]
    return (c.get("eta2_stderr") or math.inf) <= ETA2_TARGET and bool(bics) and min(bics) >= DELTA_BIC_TARGET


def _result(c: Campaign, p: dict | None) -> tuple[int, float, dict | None, float]:
    true_eta2 = c.rig.truth_at(c.density)["params"]["eta2"]
    fitted = (p or {}).get("fits", {}).get("osl", {}).get("eta2", math.nan)
    return c.fills, c.bench_s, p, fitted - true_eta2


def uniform(seed: int, tmp: Path, density: float, max_fills: int) -> tuple[int, float, dict | None, float]:
    c = Campaign(seed, tmp / f"uniform-{seed}.db", density)
    try:
        masses = sqrt_spaced_masses_g(_smallest_gaugeable_mass_g(c.rig.scene), c.rig.scene.rig.mass_total_max_g, 12)
        p = None
        while c.fills < max_fills:
            c.acquire([FillSpec(m) for m in masses])
            p = c.plan()
            if done(p):
                break
        return _result(c, p)
    finally:
        c.close()


def adaptive(seed: int, tmp: Path, density: float, max_fills: int) -> tuple[int, float, dict | None, float]:
    c = Campaign(seed, tmp / f"adaptive-{seed}.db", density)
    try:
        bottom = _smallest_gaugeable_mass_g(c.rig.scene)
        pilot = sqrt_spaced_masses_g(bottom, c.rig.scene.rig.mass_total_max_g, 4)
        c.acquire([FillSpec(m) for m in pilot for _ in range(2)])
        p = c.plan()
        while not done(p) and c.fills < max_fills:
            if p is None or not p["proposals"]:  # not plannable yet: one more round of the pilot
                c.acquire([FillSpec(m) for m in pilot])
            else:
                best = p["proposals"][0]
                c.acquire([FillSpec(best["mass_total_g"], best["overload_g"])] * best["fills"])
            p = c.plan()
        return _result(c, p)
    finally:
        c.close()


def _row(seed: int, u: tuple, a: tuple) -> str:
    def cell(r: tuple) -> str:
        fills, bench_s, p, error = r
        c = (p or {}).get("current", {})
        flag = "" if done(p) else " (not reached)"
        return (f"{fills}{flag} | {bench_s / 3600:.1f} | {c.get('eta2_stderr', math.nan):.3f} | {error:+.3f} | "
                f"{c.get('delta_bic_janssen', math.nan):.0f}")
    ratio = u[0] / a[0] if a[0] else math.nan
    return f"| {seed} | {cell(u)} | {cell(a)} | {ratio:.2f} |"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_adaptive", description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--density", type=float, default=1.56, help="rho* in g/cm3 (default 1.56)")
    parser.add_argument("--max-fills", type=int, default=480, help="give up after this many fills")
    args = parser.parse_args(argv)
    print(f"rho* = {args.density} g/cm3; done = eta2 stderr <= {ETA2_TARGET} and Delta BIC(Janssen - OSL) >= "
          f"{DELTA_BIC_TARGET:g}\n")
    print("| seed | uniform fills | bench h | eta2 stderr | eta2 - truth | dBIC | adaptive fills | bench h "
          "| eta2 stderr | eta2 - truth | dBIC | uniform / adaptive (fills) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="silolab-adaptive-") as tmp:
        for seed in args.seeds:
            u = uniform(seed, Path(tmp), args.density, args.max_fills)
            a = adaptive(seed, Path(tmp), args.density, args.max_fills)
            print(_row(seed, u, a), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
