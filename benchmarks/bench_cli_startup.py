"""How long ``daq`` takes to start and answer, as whole processes (what a lab script pays per call).

Each round runs every command once, in the same order, so that load on the machine hits all of
them alike; the table gives medians over the rounds and ratios to ``python -c pass`` and to
``daq --help`` (ratios within one run are what the targets are about).  A single ``daq predict
--model osl`` at 22 deg reads the OSL table in plain Python (``models.osl.table_floats``, no numpy);
where it must march, it marches in numpy and never loads numba (``models.osl.solver``); the "compiled march"
row runs the same command in a process that has loaded numba's march first, as a fit or the service
would.  That march is cached on disk (``cache=True``): the warm rows use a cache filled before the
first round; the ``cold`` rows start each run with an empty cache directory (the first call after
installing).

    python benchmarks/bench_cli_startup.py              # 15 rounds
    python benchmarks/bench_cli_startup.py --rounds 30 --cold 3

Targets (issue 12): daq --help <= 3x python -c pass; predict janssen <= 5x; predict osl <= 1.5x
daq --help.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PY = sys.executable
DAQ = [str(Path(PY).with_name("daq"))] if Path(PY).with_name("daq").exists() else [PY, "-m", "daq"]
MASSES = ["--density", "1.51", "--diameter", "3.8cm", "--phi-w", "22deg", "--mass", "10g", "50g", "120g"]
OSL = ["--eta1", "0.55", "--eta2", "1.03", *MASSES, "--json"]
COMMANDS = {
    "python -c pass": [PY, "-c", "pass"],
    "python -c 'import numpy'": [PY, "-c", "import numpy"],
    "python -c 'import numba'": [PY, "-c", "import numba"],
    "daq --help": [*DAQ, "--help"],
    "daq run --help": [*DAQ, "run", "--help"],
    "daq predict --model janssen": [*DAQ, "predict", "--model", "janssen", "--K", "0.8", *MASSES, "--json"],
    "daq predict --model osl": [*DAQ, "predict", "--model", "osl", *OSL],
    "daq predict --model osl, compiled march": [  # numba's march loaded first, as a long-lived process has it
        PY, "-c", "import models.osl.lattice, sys; from daq.cli import main; "
                  f"sys.exit(main({['predict', '--model', 'osl', *OSL]!r}))"],
}
COMPILED = "daq predict --model osl, compiled march"


def _time(argv: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    done = subprocess.run(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({done.returncode}): {done.stderr.strip()}")
    return elapsed


def _march_in_process(repeats: int = 5) -> str:
    """One OSL curve at predict's resolution (the benchmark's masses), with each march: median ms and per node."""
    import math

    import models.osl.solver as solver

    kwargs = dict(eta1=0.55, eta2=1.03, mu_w=math.tan(math.radians(22.0)), resolution=128)
    x = [m / models_m_inf_g() for m in (10.0, 50.0, 120.0)]
    out = []
    for kernels in ("numpy", "compiled"):
        solver.KERNELS = kernels
        solver.osl_curve(x, **kwargs)  # compiled: loads (or compiles) the march first
        before = solver._numpy_nodes_marched
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            solver.osl_curve(x, **kwargs)
            times.append(time.perf_counter() - start)
        nodes = (solver._numpy_nodes_marched - before) / repeats if kernels == "numpy" else None
        out.append(f"{kernels} march {statistics.median(times) * 1e3:.1f} ms"
                   + (f" ({nodes:.0f} lattice nodes)" if nodes else ""))
    solver.KERNELS = "auto"
    return "; ".join(out)


def models_m_inf_g() -> float:
    import models

    return models.predict("osl", {"eta1": 0.55, "eta2": 1.03}, mass_total_g=[0.0], density_g_cm3=1.51,
                          diameter_cm=3.8, phi_w_deg=22.0).m_inf_g


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15, help="interleaved rounds (default 15; at least 10)")
    parser.add_argument("--cold", type=int, default=3, help="runs of osl with an empty numba cache (default 3)")
    args = parser.parse_args()
    cache = tempfile.mkdtemp(prefix="bench-cli-numba-")
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    for argv in COMMANDS.values():  # warm-up: fills the numba cache and the OS file cache
        _time(argv, env)
    times: dict[str, list[float]] = {name: [] for name in COMMANDS}
    for _ in range(max(args.rounds, 10)):
        for name, argv in COMMANDS.items():
            times[name].append(_time(argv, env))
    cold: list[float] = []
    for _ in range(args.cold):
        with tempfile.TemporaryDirectory(prefix="bench-cli-numba-cold-") as empty:
            cold.append(_time(COMMANDS[COMPILED], {**os.environ, "NUMBA_CACHE_DIR": empty}))

    median = {name: statistics.median(t) for name, t in times.items()}
    base, helped = median["python -c pass"], median["daq --help"]
    print(f"daq start-up, whole processes: medians of {len(times['daq --help'])} interleaved rounds "
          f"(load average {os.getloadavg()[0]:.1f})\n")
    print(f"| {'command':<40} | {'median ms':>9} | {'x python -c pass':>16} | {'x daq --help':>12} |")
    print(f"|{'-' * 42}|{'-' * 10}:|{'-' * 17}:|{'-' * 13}:|")
    for name, value in median.items():
        print(f"| {name:<40} | {value * 1e3:9.0f} | {value / base:16.1f} | {value / helped:12.2f} |")
    if cold:
        value = statistics.median(cold)
        print(f"| {'compiled march, empty numba cache':<40} | {value * 1e3:9.0f} | {value / base:16.1f} | "
              f"{value / helped:12.2f} |   (median of {len(cold)}, compiles the march)")
    print(f"\nin process, one OSL curve at predict's resolution (median of 5): {_march_in_process()}")
    print("\ntargets: daq --help <= 3x python -c pass: "
          f"{'met' if helped / base <= 3 else 'NOT met'} ({helped / base:.1f}x); "
          f"janssen <= 5x: {'met' if median['daq predict --model janssen'] / base <= 5 else 'NOT met'} "
          f"({median['daq predict --model janssen'] / base:.1f}x); "
          f"osl <= 1.5x daq --help: {'met' if median['daq predict --model osl'] / helped <= 1.5 else 'NOT met'} "
          f"({median['daq predict --model osl'] / helped:.1f}x)")


if __name__ == "__main__":
    main()
