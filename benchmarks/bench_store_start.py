"""Benchmark: N whole ``daq run`` processes started at the same moment on one fresh SQLite file.

    .venv/bin/python -m benchmarks.bench_store_start [--processes 20] [--repeats 3] [--steps 3]

Each round makes a new temporary folder, then starts ``--processes`` ``daq run --sim paper``
(short fills, each its own seed) at once against ``sqlite:///<folder>/fresh.db``: all of them
race to create the schema, then to write their runs.  It counts the exit codes, the runs stored,
the distinct ``client_id`` values, the ``completed`` runs and the ``meta`` rows, and gives the
wall time of the slowest process.  Before the schema was created in one ``BEGIN IMMEDIATE``
transaction, 13 of 40 such processes failed (``table meta already exists``).
"""

from __future__ import annotations

import argparse
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path


def one_round(processes: int, steps: int) -> dict:
    """Start ``processes`` fills at once on a fresh file; return what they did and what was stored."""
    with tempfile.TemporaryDirectory(prefix="bench-store-start-") as tmp:
        db = Path(tmp) / "fresh.db"
        argv = [sys.executable, "-m", "daq", "run", "--sim", "paper", "--taps", "1", "--lower", "30um",
                "--steps", str(steps), "--quiet", "--db", f"sqlite:///{db}"]
        t0 = time.monotonic()
        procs = [subprocess.Popen([*argv, "--seed", str(i)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                  text=True) for i in range(processes)]
        errors = [p.communicate(timeout=600)[1] for p in procs]
        wall_s = time.monotonic() - t0
        with sqlite3.connect(db) as conn:
            runs, distinct = conn.execute("SELECT count(*), count(DISTINCT client_id) FROM runs").fetchone()
            completed = conn.execute("SELECT count(*) FROM runs WHERE status = 'completed'").fetchone()[0]
            meta = conn.execute("SELECT count(*) FROM meta").fetchone()[0]
    codes = Counter(p.returncode for p in procs)
    first_error = next((e.strip().splitlines()[-1] for e in errors if e.strip()), "")
    return {"codes": codes, "runs": runs, "distinct": distinct, "completed": completed, "meta": meta,
            "wall_s": wall_s, "error": first_error}


def main() -> int:
    """Print one table row per round."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--processes", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--steps", type=int, default=3)
    a = parser.parse_args()
    print(f"{a.processes} x `daq run --sim paper --steps {a.steps}` started at once on a fresh SQLite file\n")
    print("| round | exit codes | runs stored | distinct client_id | completed | meta rows | slowest s | first error |")
    print("|---|---|---|---|---|---|---|---|")
    for i in range(a.repeats):
        r = one_round(a.processes, a.steps)
        codes = ", ".join(f"{code}: {n}" for code, n in sorted(r["codes"].items()))
        print(f"| {i + 1} | {codes} | {r['runs']} | {r['distinct']} | {r['completed']} | {r['meta']} | "
              f"{r['wall_s']:.1f} | {r['error'] or '-'} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
