"""Speed where the lab waits (issue 23): OSL evaluation, fits, profile intervals, the CLI, the first /fits.

    python -m benchmarks.bench_speed            # about two minutes on a loaded 2-core machine
    python -m benchmarks.bench_speed --quick    # fewer repeats, no server
    python -m benchmarks.bench_speed --demo     # also `daq demo --no-serve` to its summary (minutes)

Everything is measured side by side in one run and given as a ratio against a reference in the same
run, with the load average: the machine is shared, so only ratios within one run mean anything.

The reference solver is ``benchmarks.osl_reference``: an independent OSL-3D march written from the
equations (semi-Lagrangian characteristics, N = 128), sharing no code with ``models.osl``.  A row
also gives one bare march of the model's own lattice at N = 128 (numba, no Richardson, no
estimates), the cheapest solve the model's scheme offers.

* OSL evaluation: ``osl_curve`` as the model's evaluator makes it (the precomputed table,
  ``models.osl.table``, where it holds the parameters unless the compiled march was loaded first, else the march)
  against the reference on the same 200 masses up to x = 4, and the table's curve beside it; steady state
  (medians after a warm-up, numba's march loaded: the march answers), and from a fresh process (import + the
  first 8 calls, at 8 nearby parameter sets as a fit would ask, each side in its own new process, timed from
  the process's first line, numpy's import included, and again from just after ``import numpy``, which both
  sides share: our module's import and the 8 calls against the reference's); and a
  one-shot's case, 8 predicts of 3 masses through ``models.predict`` (the table read in plain Python,
  ``models.osl.table_floats``) against 8 reference solves of the same 3 masses, each side in its own new
  process. Accuracy: the largest error of each against the model's march at N = 512 on the points both flag
  converged.
* OSL fit of 12 points with single-fill errors against one reference solve of the same 12 points (on the
  table's fast path, and with the table off: the march alone);
  the same fit with 68 % profile intervals; a fit of 12 means of 30 fills (a sharp minimum: one start).
* ``daq predict --model osl`` and ``daq --help`` as whole processes (interleaved, medians).
* The first ``GET /fits`` after ``daq serve`` says it is ready, on a store the size of the demo's
  (46 masses x 12 fills = 552 runs), against the ETag revalidation of the same URL.
* With ``--demo``: ``daq demo --no-serve`` as a whole process, to its summary.
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from functools import partial
from pathlib import Path

import numpy as np

from benchmarks.osl_reference import REFERENCE_N, reference_curve
from benchmarks.timing import median_time_s

PY = sys.executable
DAQ = [str(Path(PY).with_name("daq"))] if Path(PY).with_name("daq").exists() else [PY, "-m", "daq"]
MU_W = math.tan(math.radians(22.0))
RIG = dict(density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22.0)
SETS = {"Table 1 row 1 (0.55, 1.03)": (0.55, 1.03), "Table 1 row 4 (0.87, 0.49)": (0.87, 0.49)}
X = np.linspace(0.0, 4.0, 200)

FRESH_OURS = """
import time
t0 = time.perf_counter()
import numpy as np
t1 = time.perf_counter()
from models.osl import tabulated
from models.osl.solver import osl_curve
x = np.linspace(0.0, 4.0, 200)
for i in range(8):  # the model's evaluation: the table where it holds the request, else the march
    kw = dict(eta1={e1} * (1 + 0.01 * i), eta2={e2} * (1 - 0.01 * i), mu_w={mu})
    c = tabulated.osl_curve(x, **kw) or osl_curve(x, **kw)
import sys
print(time.perf_counter() - t0, 'numba' in sys.modules, time.perf_counter() - t1)
"""
FRESH_FLOATS = """
import time
t0 = time.perf_counter()
import models
for i in range(8):  # a script's first predictions of three masses: the table read in plain Python, no numpy
    p = models.predict("osl", {{"eta1": {e1} * (1 + 0.01 * i), "eta2": {e2} * (1 - 0.01 * i)}},
                       mass_total_g=[10.0, 50.0, 120.0], density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22.0)
import sys
print(time.perf_counter() - t0, p.derived["osl_pure_python"] == 1.0 and "numpy" not in sys.modules)
"""
FRESH_REF_3 = """
import time
t0 = time.perf_counter()
import numpy as np
from benchmarks.osl_reference import reference_curve
x = np.array([10.0, 50.0, 120.0]) / 52.9
for i in range(8):
    reference_curve(x, {e1} * (1 + 0.01 * i), {e2} * (1 - 0.01 * i), {mu})
print(time.perf_counter() - t0, False)
"""
FRESH_REF = """
import time
t0 = time.perf_counter()
import numpy as np
t1 = time.perf_counter()
from benchmarks.osl_reference import reference_curve
x = np.linspace(0.0, 4.0, 200)
for i in range(8):
    reference_curve(x, {e1} * (1 + 0.01 * i), {e2} * (1 - 0.01 * i), {mu})
print(time.perf_counter() - t0, False, time.perf_counter() - t1)
"""


def load() -> str:
    """The 1, 5 and 15 minute load averages."""
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} ({os.cpu_count()} cores)"


def _fresh(code: str) -> tuple[float, bool]:
    """(seconds from the process's first line, the flag it prints) of a fresh-process script."""
    out = subprocess.run([PY, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    return float(out[0]), out[1] == "True"


def _fresh_after_numpy(code: str) -> tuple[float, bool, float]:
    """``_fresh``'s figures and the seconds after ``import numpy`` (the script prints them third)."""
    out = subprocess.run([PY, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    return float(out[0]), out[1] == "True", float(out[2])


def _model_march(x: np.ndarray, e1: float, e2: float, n: int = REFERENCE_N) -> None:
    """One bare march of the model's own lattice at resolution n (numba), to the deepest x."""
    from models.osl import lattice
    from models.osl.params import characteristics, m_inf_unit

    ch = characteristics(e1, e2)
    z_max = float(x.max()) * m_inf_unit(e1, e2, MU_W, 3) + 2.0 * ch.round_trip_depth / n
    none = np.zeros(0)
    lattice.march(e1, ch.c_plus, ch.c_minus_abs, MU_W, True, n, z_max, none, none, none)


def evaluation_rows(repeat: int, fresh_rounds: int) -> list[str]:
    """Steady-state and fresh-process evaluation rows, with the accuracy of each against N = 512."""
    from models.osl import (
        lattice,  # noqa: F401 - steady state: the compiled march loaded, as a long-lived process has it
        tabulated,
    )
    from models.osl.solver import osl_curve

    rows = []
    for label, (e1, e2) in SETS.items():
        # the model's evaluation as models.registry makes it: the table where it holds the request, unless the
        # compiled march was loaded before the first evaluation (tabulated.CURVES); here it was: the march
        ours = partial(lambda *a, **k: (tabulated.osl_curve(*a, **k) if tabulated.answers() else None)
                       or osl_curve(*a, **k), X, eta1=e1, eta2=e2, mu_w=MU_W)
        ref = partial(reference_curve, X, e1, e2, MU_W)
        t_ref, t_ours = median_time_s(ref, repeat), median_time_s(ours, repeat)
        t_bare = median_time_s(partial(_model_march, X, e1, e2), repeat)
        t_table = median_time_s(partial(tabulated.osl_curve, X, eta1=e1, eta2=e2, mu_w=MU_W), repeat)
        c = ours()
        truth = osl_curve(X, eta1=e1, eta2=e2, mu_w=MU_W, resolution=512, diagnostics=False)
        f0_r, fq_r = ref()
        ok0, okq = c.f0_converged & truth.f0_converged, c.fq_converged & truth.fq_converged
        err_ours = (np.abs(c.f0 - truth.f0)[ok0].max(initial=0), np.abs(c.fq - truth.fq)[okq].max(initial=0))
        err_ref = (np.abs(f0_r - truth.f0)[ok0].max(initial=0), np.abs(fq_r - truth.fq)[okq].max(initial=0))
        rows.append(f"| evaluation, steady: 200 masses to x = 4, {label} | {t_ours * 1e3:.2f} ms "
                    f"(answered by: {c.solver}; the table's curve: {t_table * 1e3:.2f} ms; "
                    f"{ok0.sum()}/{okq.sum()} points converged in f0/fQ; max error there {err_ours[0]:.1e} / "
                    f"{err_ours[1]:.1e}) | {t_ref * 1e3:.2f} ms (max error there {err_ref[0]:.1e} / "
                    f"{err_ref[1]:.1e}) | {t_ref / t_ours:.1f}x |")
        rows.append(f"| one bare march of the model's lattice at N = {REFERENCE_N} (numba), {label} | "
                    f"{t_bare * 1e3:.2f} ms | {t_ref * 1e3:.2f} ms | {t_ref / t_bare:.1f}x |")
    e1, e2 = SETS["Table 1 row 1 (0.55, 1.03)"]
    ours_s, refs_s, ours_after, refs_after, numba = [], [], [], [], False
    for _ in range(fresh_rounds):  # interleaved, each in a new process
        t, numba, after = _fresh_after_numpy(FRESH_OURS.format(e1=e1, e2=e2, mu=MU_W))
        ours_s.append(t)
        ours_after.append(after)
        t, _, after = _fresh_after_numpy(FRESH_REF.format(e1=e1, e2=e2, mu=MU_W))
        refs_s.append(t)
        refs_after.append(after)
    t_o, t_r = statistics.median(ours_s), statistics.median(refs_s)
    # the same processes timed twice: from their first line (numpy's import, common to both, included), and
    # from just after ``import numpy`` (our modules' import and the reference's, and the 8 calls: the issue's
    # own figures leave numpy's import out)
    rows.append(f"| evaluation, fresh process: import (numpy's included) + first 8 calls, row 1 | {t_o * 1e3:.0f} "
                f"ms (numba loaded: {'yes' if numba else 'no'}) | {t_r * 1e3:.0f} ms | {t_r / t_o:.1f}x |")
    t_o, t_r = statistics.median(ours_after), statistics.median(refs_after)
    rows.append(f"| evaluation, fresh process after `import numpy`: our import + first 8 calls, row 1 | "
                f"{t_o * 1e3:.0f} ms | {t_r * 1e3:.0f} ms | {t_r / t_o:.1f}x |")
    ours_s, refs_s, plain = [], [], True
    for _ in range(fresh_rounds):  # a one-shot's case: 3 masses, through models.predict, interleaved
        t, ok = _fresh(FRESH_FLOATS.format(e1=e1, e2=e2))
        ours_s.append(t)
        plain = plain and ok
        refs_s.append(_fresh(FRESH_REF_3.format(e1=e1, e2=e2, mu=MU_W))[0])
    t_o, t_r = statistics.median(ours_s), statistics.median(refs_s)
    rows.append(f"| evaluation, fresh process: import + first 8 predicts of 3 masses, row 1 | {t_o * 1e3:.0f} ms "
                f"(plain Python, no numpy: {'yes' if plain else 'NO'}) | {t_r * 1e3:.0f} ms | {t_r / t_o:.1f}x |")
    return rows


@contextmanager
def _march_only() -> Iterator[None]:
    """The model's march alone: the precomputed table switched off (``models.osl.table.ENABLED``)."""
    from models.osl import table

    table.ENABLED = False
    try:
        yield
    finally:
        table.ENABLED = True


def _ensemble(e1: float, e2: float, n: int = 12, seed: int = 3,
              fills: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from models.prediction import predict

    m_t = np.linspace(5.0, 190.0, n)
    truth = np.asarray(predict("osl", {"eta1": e1, "eta2": e2}, mass_total_g=m_t, **RIG).mass_apparent_g)
    delta = 0.05 + 0.04 * truth  # single-fill scatter, the shape of the paper's Fig. 1a
    noise = np.random.default_rng(seed).normal(0.0, 1.0, n) * delta / math.sqrt(fills)
    return m_t, truth + noise, delta


def fit_rows(repeat: int) -> list[str]:
    """A 12-point OSL fit, and with 68 % profile intervals, against one reference solve of the 12 points."""
    from models.fitting import fit_model
    from models.osl.params import m_inf_unit, mass_unit_g

    rows = []
    for label, (e1, e2) in SETS.items():
        m_t, m_e, delta = _ensemble(e1, e2)
        x = m_t / (mass_unit_g(RIG["density_g_cm3"], RIG["diameter_cm"]) * m_inf_unit(e1, e2, MU_W))
        t_ref = median_time_s(partial(reference_curve, x, e1, e2, MU_W), repeat)
        fit = partial(fit_model, "osl", m_t, m_e, delta, **RIG)
        t_fit = median_time_s(fit, repeat)
        r = fit()
        path = "table" if r.derived.get("osl_table_fit") == 1.0 else "march"
        rows.append(f"| fit, 12 points, {label} | {t_fit * 1e3:.1f} ms ({r.n_starts} starts, optimum from the "
                    f"{path}) | {t_ref * 1e3:.2f} ms (one solve) | {t_ref / t_fit:.2f}x |")
        with _march_only():
            t_march = median_time_s(fit, repeat)
        rows.append(f"| fit, 12 points, the march alone (table off), {label} | {t_march * 1e3:.1f} ms | "
                    f"{t_ref * 1e3:.2f} ms (one solve) | {t_ref / t_march:.2f}x |")
        prof = partial(fit_model, "osl", m_t, m_e, delta, profile_levels=(0.68,), **RIG)
        t_prof = median_time_s(prof, max(1, repeat // 3))
        rows.append(f"| fit + 68 % profile intervals, {label} | {t_prof * 1e3:.0f} ms | {t_ref * 1e3:.2f} ms "
                    f"(one solve) | {t_ref / t_prof:.3f}x |")
    # means of 30 fills with their standard errors: a sharp minimum, where the fit runs one start
    e1, e2 = SETS["Table 1 row 1 (0.55, 1.03)"]
    m_t, m_e, delta = _ensemble(e1, e2, fills=30)
    x = m_t / (mass_unit_g(RIG["density_g_cm3"], RIG["diameter_cm"]) * m_inf_unit(e1, e2, MU_W))
    t_ref = median_time_s(partial(reference_curve, x, e1, e2, MU_W), repeat)
    fit = partial(fit_model, "osl", m_t, m_e, delta, sigma_g=delta / math.sqrt(30), **RIG)
    t_fit = median_time_s(fit, repeat)
    rows.append(f"| fit, 12 means of 30 fills (sigma_g given), Table 1 row 1 (0.55, 1.03) | {t_fit * 1e3:.1f} ms "
                f"({fit().n_starts} start(s)) | {t_ref * 1e3:.2f} ms (one solve) | {t_ref / t_fit:.2f}x |")
    return rows


def cli_rows(rounds: int) -> list[str]:
    """``daq predict --model osl`` (and janssen) against ``daq --help``, whole processes, interleaved."""
    masses = ["--density", "1.51", "--diameter", "3.8cm", "--phi-w", "22deg", "--mass", "10g", "50g", "120g"]
    commands = {"daq --help": [*DAQ, "--help"],
                "daq predict --model osl": [*DAQ, "predict", "--model", "osl", "--eta1", "0.55", "--eta2", "1.03",
                                            *masses, "--json"],
                "daq predict --model janssen": [*DAQ, "predict", "--model", "janssen", "--K", "0.6", *masses,
                                                "--json"]}
    times: dict[str, list[float]] = {k: [] for k in commands}
    for argv in commands.values():
        subprocess.run(argv, capture_output=True, check=True)  # warm-up: OS file cache, bytecode
    for _ in range(rounds):
        for name, argv in commands.items():
            t0 = time.perf_counter()
            subprocess.run(argv, capture_output=True, check=True)
            times[name].append(time.perf_counter() - t0)
    help_s = statistics.median(times["daq --help"])
    rows = []
    for name in list(commands)[1:]:
        t = statistics.median(times[name])
        rows.append(f"| `{name}` (3 masses), whole process | {t * 1e3:.0f} ms | {help_s * 1e3:.0f} ms "
                    f"(`daq --help`) | {t / help_s:.2f}x of `daq --help` |")
    return rows


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def serve_rows() -> list[str]:
    """The first GET /fits after ``daq serve`` says it is ready, on a 552-run store (46 masses x 12 fills)."""
    import httpx

    from benchmarks.bench_service import build_campaign

    with tempfile.TemporaryDirectory(prefix="bench-speed-") as tmp:
        url = f"sqlite:///{tmp}/demo.db"
        build_campaign(url, 46, 12)
        port = _free_port()
        env = {k: v for k, v in os.environ.items() if k != "SILOLAB_TOKEN"}
        client = httpx.Client(timeout=120)  # made first: a new client loads its TLS context (~0.1-0.5 s)
        t0 = time.perf_counter()
        proc = subprocess.Popen([*DAQ, "serve", "--db", url, "--port", str(port), "--log-level", "warning"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=tmp, env=env)
        try:
            assert proc.stderr is not None
            ready = None
            while ready is None:
                line = proc.stderr.readline()
                if not line:
                    raise RuntimeError("daq serve ended before it was ready")
                if "live page" in line:
                    ready = time.perf_counter()
            while True:  # uvicorn opens the port a moment after the ready line
                try:
                    t1 = time.perf_counter()
                    r = client.get(f"http://127.0.0.1:{port}/fits")
                    break
                except httpx.TransportError:
                    time.sleep(0.01)
            done = time.perf_counter()
            etag = r.headers.get("etag") or ""
            t2 = time.perf_counter()
            again = client.get(f"http://127.0.0.1:{port}/fits", headers={"If-None-Match": etag})
            t_again = time.perf_counter() - t2
        finally:
            client.close()
            proc.terminate()
            proc.wait(timeout=30)
    return [f"| first `GET /fits` after `daq serve` is ready, 552 runs ({r.status_code}) | "
            f"{(done - t1) * 1e3:.0f} ms (ready line {(ready - t0):.1f} s after start) | "
            f"{t_again * 1e3:.0f} ms (ETag revalidation, {again.status_code}) | target <= 1 s |"]


def demo_rows() -> list[str]:
    """``daq demo --no-serve`` as a whole process (it ends after its summary), with the demo's defaults."""
    with tempfile.TemporaryDirectory(prefix="bench-speed-demo-") as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run([*DAQ, "demo", "--no-serve", "--db", f"sqlite:///{tmp}/demo.db"], capture_output=True,
                              text=True, cwd=tmp)
        total = time.perf_counter() - t0
    return [f"| `daq demo --no-serve`, whole process to the summary (exit {proc.returncode}) | {total:.1f} s | "
            f"60 s (target) | {total / 60.0:.2f}x of the target |"]


def main(argv: list[str] | None = None) -> int:
    """Print the table."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, no server")
    parser.add_argument("--demo", action="store_true", help="also time `daq demo --no-serve` (minutes)")
    a = parser.parse_args(argv)
    repeat, fresh, rounds = (5, 2, 5) if a.quick else (11, 3, 9)
    print(f"{load()} at the start\n")
    print("| what | ours | reference | ratio |")
    print("|---|---|---|---|")
    sections = [partial(evaluation_rows, repeat, fresh), partial(fit_rows, repeat), partial(cli_rows, rounds)]
    if not a.quick:
        sections.append(serve_rows)
    if a.demo:
        sections.append(demo_rows)
    for section in sections:
        for row in section():
            print(row, flush=True)
    print(f"\n{load()} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
