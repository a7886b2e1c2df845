"""Can the paper's campaign tell OSL from elastic?  The same campaign on an OSL world and an elastic one.

Scenes ``paper`` (OSL truth, Table 1's parameters at the density) and ``elastic`` (the same rig, pours
and noise, elastic truth with nu = 0.45) on the simulated rig, every fill through the real
MT-SICS/GRBL/TAPR drivers into a real SQLite file, with the demo's procedure (14 tap steps, 30 um
lowering).  The design is the paper's: 12 poured masses spread in sqrt(M_t) from the gauge's shortest
column to 180 g, no overload, one fill at each per round.  After the rounds given by ``--rounds`` the
store is fitted exactly as ``daq demo``'s summary and ``/fits`` do (``service.analysis.fits`` with the
default models, at rho*), and the table gives each model's BIC minus the best one's, the best model,
and BIC(OSL) - BIC(elastic): positive means the elastic model is preferred.

Run:  python -m benchmarks.bench_discrimination [--seeds 0 1 2] [--rounds 2 5 10] [--density 1.56]
Prints one row per (scene, seed, fills per mass), then the median of BIC(OSL) - BIC(elastic) and how
many seeds preferred the true model of the pair decisively (|dBIC| > 10).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

from sqlalchemy.orm import Session

import simulator
from daq.cli.demo import LOWER_UM, RELAX, TAP_SCHEDULE, _smallest_gaugeable_mass_g
from daq.procedure.campaign import FillSpec, run_campaign
from daq.procedure.fill import StopToken
from daq.procedure.plan import FillPlan, RelaxCriterion
from daq.rig.bench import open_sim_bench, sim_fill_metadata
from daq.store import make_engine
from daq.store.writer import RunWriter
from models.spacing import sqrt_spaced_masses_g
from service import analysis
from service.repository import load_runs

MODELS = ("janssen", "osl", "empirical", "elastic", "ife")  # table columns (the default models)
DECISIVE = 10.0  # |dBIC| above this: "very strong" (Kass & Raftery 1995)


def campaign(scene: str, seed: int, db_path: Path, rounds: list[int], density: float) -> list[dict]:
    """Acquire max(rounds) rounds of the paper's 12 masses; fit after each round listed in ``rounds``."""
    rig = simulator.open_rig(f"discriminate-{scene}-{seed}", scene=scene, seed=seed)
    bench = open_sim_bench(rig)
    engine = make_engine(f"sqlite:///{db_path}")
    template = FillPlan(mass_total_g=1.0, tap_schedule=TAP_SCHEDULE, lower_um=LOWER_UM, relax=RelaxCriterion(**RELAX),
                        diameter_cm=float(rig.scene.rig.diameter_cm), metadata=sim_fill_metadata(rig))
    masses = sqrt_spaced_masses_g(_smallest_gaugeable_mass_g(rig.scene), rig.scene.rig.mass_total_max_g, 12)
    rows = []
    try:
        for r in range(1, max(rounds) + 1):
            run_campaign([FillSpec(m) for m in masses], template, bench, RunWriter(engine),
                         campaign=f"bench-discrimination-{scene}", stop=StopToken())
            if r not in rounds:
                continue
            with Session(engine) as session:
                runs = load_runs(session)
            doc = analysis.fits(runs, analysis.Selection(density), analysis.default_models())
            bic = {f.model: f.bic for f in doc.fits if f.success and f.bic is not None}
            nu = next((f.params["nu"].value for f in doc.fits if f.model == "elastic" and f.success and f.params),
                      float("nan"))
            rows.append({"scene": scene, "seed": seed, "fills": r, "points": len(doc.ensemble.points),
                         "bic": bic, "best": doc.comparison.best if doc.comparison else None, "nu": nu,
                         "truth": rig.truth_at(density)["model"]})
    finally:
        bench.devices.close()
        simulator.close_rig(rig.name)
        engine.dispose()
    return rows


def _row(r: dict) -> str:
    best = min(r["bic"].values())
    cells = [f"{r['bic'][m] - best:.1f}" if m in r["bic"] else "-" for m in MODELS]
    d = r["bic"].get("osl", float("nan")) - r["bic"].get("elastic", float("nan"))
    return (f"| {r['scene']} ({r['truth']}) | {r['seed']} | {r['fills']} | {' | '.join(cells)} | {r['best']} | "
            f"{d:+.1f} | {r['nu']:.3f} |")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_discrimination",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", nargs="+", default=["paper", "elastic"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--rounds", type=int, nargs="+", default=[2, 5, 10], help="fills per mass to fit after")
    parser.add_argument("--density", type=float, default=1.56, help="rho* in g/cm3 (default 1.56)")
    args = parser.parse_args(argv)
    print(f"rho* = {args.density} g/cm3; 12 poured masses, no overload; dBIC = BIC(model) - BIC(best); "
          f"last columns: BIC(OSL) - BIC(elastic) (> 0: elastic preferred) and the fitted nu\n")
    print(f"| scene (truth) | seed | fills per mass | {' | '.join(f'dBIC {m}' for m in MODELS)} | best | "
          f"BIC(OSL) - BIC(elastic) | nu |")
    print("|---|---:|---:|" + "---:|" * len(MODELS) + "---|---:|---:|")
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="silolab-discrimination-") as tmp:
        for scene in args.scenes:
            for seed in args.seeds:
                for r in campaign(scene, seed, Path(tmp) / f"{scene}-{seed}.db", sorted(args.rounds), args.density):
                    rows.append(r)
                    print(_row(r), flush=True)
    print("\n| scene (truth) | fills per mass | median BIC(OSL) - BIC(elastic) | seeds with the true one of the "
          "pair decisively preferred | seeds where it is the best of all models |")
    print("|---|---:|---:|---:|---:|")
    for scene in args.scenes:
        for fills in sorted(args.rounds):
            sel = [r for r in rows if r["scene"] == scene and r["fills"] == fills]
            if not sel:
                continue
            truth = sel[0]["truth"]
            d = [r["bic"].get("osl", float("nan")) - r["bic"].get("elastic", float("nan")) for r in sel]
            right = sum((x > DECISIVE) if truth == "elastic" else (x < -DECISIVE) for x in d)
            best = sum(r["best"] == truth for r in sel)
            print(f"| {scene} ({truth}) | {fills} | {statistics.median(d):+.1f} | {right} of {len(sel)} | "
                  f"{best} of {len(sel)} |")


if __name__ == "__main__":
    main(sys.argv[1:])
