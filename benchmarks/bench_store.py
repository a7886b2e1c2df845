"""Benchmark: raw readings per second the run store sustains while writing as it goes.

    .venv/bin/python -m benchmarks.bench_store [--repeats 5] [--readings 20000]

Writes readings through ``RunWriter`` into a fresh SQLite file (``make_engine``: WAL,
``synchronous=FULL``) as fast as the writer accepts them, committing the way ``daq run``
does (a batch at least every second of wall time, a step commit every 40 readings), and
compares, as ratios within the same run, with committing every reading and with
``synchronous=NORMAL``.  Prints a table of medians over ``--repeats`` (the machine is
shared and noisy; the ratios are the robust part).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from sqlalchemy import event

from daq.store import make_engine
from daq.store.record import RunStatus
from daq.store.writer import RigInfo, RunHeader, RunWriter, StepRecord

READINGS_PER_STEP = 40  # a step of the paper scene: ~20 s of relaxation read at 2 Hz


def _engine(path: Path, synchronous: str):
    engine = make_engine(f"sqlite:///{path}")
    if synchronous != "FULL":
        event.listen(engine, "connect", lambda conn, _r: conn.execute(f"PRAGMA synchronous={synchronous}"))
        engine.dispose()  # pooled connections were opened with FULL
    return engine


def _header() -> RunHeader:
    rig = RigInfo(name="bench", diameter_cm=3.8, max_move_um=200.0, max_travel_um=3000.0)
    return RunHeader(rig=rig, mass_total_g=120.0, overload_g=0.0, diameter_cm=3.8, taps_per_step=5, lower_um=30.0,
                     steps_planned=10_000)


def _step(k: int) -> StepRecord:
    return StepRecord(step_index=k, taps=5, taps_total=5 * k, height_mm=70.0, density_g_cm3=1.55, lower_um=30.0,
                      plate_position_um=-30.0 * k, mass_apparent_g=50.0, relaxed=True, relax_time_s=10.0,
                      t_start_s=float(k), t_end_s=float(k) + 0.5)


def one_run(n: int, *, synchronous: str, every_reading: bool) -> tuple[float, int]:
    """Return (readings per second, commits) for ``n`` readings written as configured."""
    with tempfile.TemporaryDirectory() as tmp:
        engine = _engine(Path(tmp) / "bench.db", synchronous)
        writer = RunWriter(engine, heartbeat_interval_s=0, max_batch=1 if every_reading else 500)
        writer.start_run(_header())
        commits = 0
        start = time.perf_counter()
        for i in range(n):
            before = writer.readings_written
            writer.add_reading(t_s=i * 0.5, mass_g=50.0 + 1e-3 * (i % 7), stable=True, phase="relax",
                               step_index=i // READINGS_PER_STEP)
            commits += writer.readings_written != before
            if not every_reading and (i + 1) % READINGS_PER_STEP == 0:
                writer.add_step(_step(i // READINGS_PER_STEP))
                commits += 1
        writer.finish(RunStatus.COMPLETED, "benchmark")
        elapsed = time.perf_counter() - start
        engine.dispose()
    return n / elapsed, commits


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--readings", type=int, default=20_000)
    args = parser.parse_args()
    cases = [("as daq run: batch >= 1/s + step commits, FULL", "FULL", False, args.readings),
             ("as daq run, synchronous=NORMAL", "NORMAL", False, args.readings),
             ("commit every reading, FULL", "FULL", True, max(args.readings // 40, 200))]
    rows = []
    for label, sync, every, n in cases:
        results = [one_run(n, synchronous=sync, every_reading=every) for _ in range(args.repeats)]
        rows.append((label, n, statistics.median(r for r, _ in results), results[0][1]))
    base = rows[0][2]
    print(f"store write benchmark: median of {args.repeats} runs, SQLite WAL, this machine")
    print(f"| {'how':<48} | {'readings':>8} | {'readings/s':>10} | {'commits':>7} | {'vs daq run':>10} |")
    print(f"|{'-' * 50}|{'-' * 9}:|{'-' * 11}:|{'-' * 8}:|{'-' * 11}:|")
    for label, n, rate, commits in rows:
        print(f"| {label:<48} | {n:>8} | {rate:>10.0f} | {commits:>7} | {rate / base:>10.3f} |")


if __name__ == "__main__":
    main()
