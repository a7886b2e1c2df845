"""Benchmark: a simulated campaign through the real drivers (issue 3's campaign line).

    .venv/bin/python -m benchmarks.bench_campaign [--scene paper] [--masses 10] [--fills 30]
                                                      [--steps 10] [--profile]

10 poured masses x 30 fills x 10 steps on one simulated rig, each fill a full ``run_fill``:
MT-SICS, GRBL and TAPR/1 over pyserial ``sim://`` ports, every reading written to a SQLite
file (WAL, synchronous=FULL) as ``daq run`` writes it.  Prints the wall time (target: under
60 s on this 2-core machine), the simulated bench time it stands for, and the rates.
``--profile`` adds where the time goes (cProfile, top functions by own time).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time
from pathlib import Path

import simulator
from daq.procedure.fill import run_fill
from daq.procedure.plan import FillPlan
from daq.rig.bench import open_sim_bench
from daq.store import make_engine
from daq.store.writer import RunWriter


def campaign(scene: str, masses: int, fills: int, steps: int, db: Path) -> dict[str, float]:
    """Acquire the campaign; return counts and times."""
    rig = simulator.open_rig("bench-campaign", scene=scene, seed=1)
    bench = open_sim_bench(rig)
    writer = RunWriter(make_engine(f"sqlite:///{db}"), heartbeat_interval_s=0)
    top = min(150.0, rig.scene.rig.mass_total_max_g)
    mass_values = [top * (i + 1) / masses for i in range(masses)]
    counts = {"fills": 0, "completed": 0, "steps": 0, "readings": 0}
    sim_start, wall_start = bench.clock.monotonic(), time.perf_counter()
    for mass_g in mass_values:
        for _ in range(fills):
            plan = FillPlan(mass_total_g=mass_g, steps=steps, density_plateau_g_cm3=0.0)
            result = run_fill(plan, bench.devices, writer, clock=bench.clock, operator=bench.operator,
                              campaign="bench")
            counts["fills"] += 1
            counts["completed"] += result.status.value == "completed"
            counts["steps"] += len(result.steps)
            counts["readings"] += result.readings
    wall_s = time.perf_counter() - wall_start
    sim_s = bench.clock.monotonic() - sim_start
    bench.devices.close()
    simulator.close_rig("bench-campaign")
    return {**counts, "wall_s": wall_s, "sim_s": sim_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="paper")
    parser.add_argument("--masses", type=int, default=10)
    parser.add_argument("--fills", type=int, default=30)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--profile", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        profiler = cProfile.Profile() if args.profile else None
        if profiler:
            profiler.enable()
        r = campaign(args.scene, args.masses, args.fills, args.steps, Path(tmp) / "campaign.db")
        if profiler:
            profiler.disable()
    print(f"campaign benchmark: scene {args.scene}, {args.masses} masses x {args.fills} fills x {args.steps} steps")
    print("| fills (completed) | steps | readings | wall s | simulated bench h | fills/s | readings/s |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    print(f"| {r['fills']} ({r['completed']}) | {r['steps']} | {r['readings']} | {r['wall_s']:.1f} | "
          f"{r['sim_s'] / 3600:.1f} | {r['fills'] / r['wall_s']:.1f} | {r['readings'] / r['wall_s']:.0f} |")
    if profiler:
        pstats.Stats(profiler).sort_stats("tottime").print_stats(25)


if __name__ == "__main__":
    main()
