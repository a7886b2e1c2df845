"""Benchmark: how far past its target can a corrupted jog run?  (issue 9, runaway guard)

    .venv/bin/python -m benchmarks.bench_runaway [--seeds 10] [--fills 3] [--garble 0.3]

GRBL has no checksum: a byte lost on the way turns ``$J=G91 G21 Z-0.030 F6`` into ``Z-0.30``.
Scene ``garbled-stepper`` (``paper`` with serial faults on the stepper's link only): each
command line sent to the controller arrives with one corrupted byte with probability 0.3 (the
controller drops it); ``--garble P`` runs the same scene with another probability.  Every fill
is a full ``run_fill`` through the real drivers over ``sim://``.  Each move of
the stage (lowerings, returns) is measured against the simulator's own physical stage
position, not against what the controller reports: over-travel = how far the stage ended
beyond the commanded target, in the direction of the move (0 if it stopped short).

Prints one row per seed: moves, the worst over-travel (um), the worst excursion the wrong way
(a dropped minus sign), and how many fills completed or failed (a runaway is cancelled and fails
the fill; so does a refused line).  Target: worst
over-travel <= 5 um past the commanded position.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import simulator
from daq.errors import DaqError
from daq.procedure.fill import run_fill
from daq.procedure.plan import FillPlan, RelaxCriterion
from daq.rig.bench import open_sim_bench
from daq.store import RunStatus, make_engine
from daq.store.writer import RunWriter

SCENE = """name = "garbled-stepper-p"
extends = "garbled-stepper"
[effects.serial_faults]
devices = ["stepper"]
garble_command_probability = {p}
"""


def _measure_moves(stage, world, worst: list[float], moves: list[int], back: list[float]) -> None:
    """Wrap the driver's one move primitive (every lowering, every leg of a return: a fast leg and its
    final approach) to compare where the physical stage ends with where the move was commanded to go."""
    move = stage._move

    def measured(start, target_um, *, relative, from_um=None):
        start_um = start.z_mm * 1000.0 if from_um is None else from_um
        start_phys_um = world.stage_z_mm * 1000.0
        target_phys_um = start_phys_um + (target_um - start_um)
        try:
            return move(start, target_um, relative=relative, from_um=from_um)
        finally:
            direction = 1.0 if target_phys_um >= start_phys_um else -1.0
            worst[0] = max(worst[0], (world.stage_z_mm * 1000.0 - target_phys_um) * direction)
            back[0] = max(back[0], (start_phys_um - world.stage_z_mm * 1000.0) * direction)
            moves[0] += 1

    stage._move = measured


def seed_row(scene: str, seed: int, fills: int, db: Path) -> dict[str, object]:
    name = f"bench-runaway-{seed}"
    rig = simulator.open_rig(name, scene=scene, seed=seed)
    try:
        try:
            bench = open_sim_bench(rig)
        except DaqError as exc:  # a garbled line at connect (e.g. $I read as I, in Alarm: error:9)
            return {"seed": seed, "moves": 0, "worst_um": 0.0, "back_um": 0.0, "ok": 0, "failed": fills,
                    "reasons": [f"connect failed: {exc}"]}
        worst, moves, back = [0.0], [0], [0.0]
        _measure_moves(bench.devices.stage, rig.world, worst, moves, back)
        writer = RunWriter(make_engine(f"sqlite:///{db}"), heartbeat_interval_s=0)
        plan = FillPlan(mass_total_g=100.0, taps_per_step=5, lower_um=30, steps=10, density_plateau_g_cm3=0.0,
                        relax=RelaxCriterion(timeout_s=20.0))
        statuses, reasons = [], []
        for _ in range(fills):
            result = run_fill(plan, bench.devices, writer, clock=bench.clock, operator=bench.operator)
            statuses.append(result.status)
            if result.status is not RunStatus.COMPLETED:
                reasons.append(result.reason.splitlines()[0][:200])
        bench.devices.close()
    finally:
        simulator.close_rig(name)
    return {"seed": seed, "moves": moves[0], "worst_um": max(worst[0], 0.0), "back_um": back[0],
            "ok": statuses.count(RunStatus.COMPLETED), "failed": len(statuses) - statuses.count(RunStatus.COMPLETED),
            "reasons": reasons}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--fills", type=int, default=3)
    parser.add_argument("--garble", type=float, help="probability per command line (default: the scene's 0.3)")
    parser.add_argument("--reasons", action="store_true", help="also print why each failed fill failed")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        scene = "garbled-stepper"
        if args.garble is not None:
            scene = str(Path(tmp) / "scene.toml")
            Path(scene).write_text(SCENE.format(p=args.garble))
        seeds = range(args.first_seed, args.first_seed + args.seeds)
        rows = [seed_row(scene, seed, args.fills, Path(tmp) / f"s{seed}.db") for seed in seeds]
    garble = "0.3" if args.garble is None else f"{args.garble:g}"
    print(f"scene garbled-stepper (paper, stepper command lines garbled with p = {garble}); {args.fills} fill(s) "
          "of 10 x 30 um per seed")
    print(f"| {'seed':>4} | {'moves':>5} | {'worst over-travel um':>20} | {'worst wrong-way um':>18} | "
          f"{'fills ok':>8} | {'failed':>6} |")
    print(f"|{'-' * 5}:|{'-' * 6}:|{'-' * 21}:|{'-' * 19}:|{'-' * 9}:|{'-' * 7}:|")
    for r in rows:
        print(f"| {r['seed']:>4} | {r['moves']:>5} | {r['worst_um']:>20.2f} | {r['back_um']:>18.2f} | "
              f"{r['ok']:>8} | {r['failed']:>6} |")
        if args.reasons:
            for reason in r["reasons"]:
                print(f"       {reason}")
    print(f"worst over all seeds: {max(r['worst_um'] for r in rows):.2f} um past the target (target <= 5 um), "
          f"{max(r['back_um'] for r in rows):.2f} um the wrong way")


if __name__ == "__main__":
    main()
