"""Service benchmark: cached GET throughput vs a bare FastAPI GET, 304 revalidation, memory over
many distinct queries, and landed run -> fresh fits.

Run: ``python -m benchmarks.bench_service`` (needs the ``test`` extra for httpx, and Debian's ``wrk``
for throughput: ``apt-get install wrk``).  Without wrk the throughput rows say that they cannot be
measured: a Python load generator would measure itself, not the server.  Builds a 300-run
campaign in a temporary SQLite file, serves it with uvicorn in a separate process (one worker,
as ``daq serve`` does) next to a bare FastAPI app, runs wrk against both interleaved and prints
medians.  Memory: ``--distinct`` GETs of /ensemble, each with a different density (so each is a
cache miss that stores a new result), with the server's VmRSS read from /proc/PID/status.
Machine-dependent numbers: compare the ratio within one run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
from sqlalchemy.orm import Session

import models as numerics  # the models the service fits, as the service reaches them
from daq.store import Run, Step, make_engine, utc_now

DENSITIES = np.linspace(1.49, 1.60, 12)
BARE_APP = """
from fastapi import FastAPI
app = FastAPI()
@app.get("/ping")
async def ping():
    return {"status": "ok"}
"""


def build_campaign(url: str, n_masses: int, fills: int, seed: int = 1) -> str:
    """Write ``n_masses * fills`` runs like daq would; return the model that generated them."""
    rng = np.random.default_rng(seed)
    model = "osl" if "osl" in numerics.MODELS else "janssen"
    masses = np.linspace(8.0, 220.0, n_masses)
    engine = make_engine(url)
    with Session(engine) as session:
        for m_t in masses:
            curve = [_truth(model, m_t, rho) for rho in DENSITIES]
            for _ in range(fills):
                _add_run(session, float(m_t), curve + rng.normal(0.0, 0.02 * m_t ** 0.5, len(curve)))
        session.commit()
    engine.dispose()
    return model


def _truth(model: str, m_t: float, rho: float) -> float:
    params = {"eta1": 0.6, "eta2": 0.9} if model == "osl" else {"m_inf_g": 60.0}
    pred = numerics.predict(model, params, mass_total_g=[m_t], overload_g=0.0, density_g_cm3=float(rho),
                            diameter_cm=3.8, phi_w_deg=22.0)
    return float(pred.mass_apparent_g[0])


def _add_run(session: Session, m_t: float, masses) -> None:
    now = utc_now()
    run = Run(client_id=f"bench-{os.urandom(8).hex()}", source="daq", status="completed", started_at_utc=now,
              mass_total_g=m_t, overload_g=0.0, diameter_cm=3.8, phi_w_deg=22.0)
    area = math.pi * 1.9**2
    run.steps = [Step(step_index=i, taps=5, taps_total=5 * (i + 1), height_mm=10 * m_t / (rho * area),
                      density_g_cm3=float(rho), lower_um=30.0, plate_position_um=-30.0 * (i + 1),
                      mass_apparent_g=float(me), relaxed=True, relax_time_s=2.0, t_start_s=i * 10.0,
                      t_end_s=i * 10.0 + 9, completed_at_utc=now) for i, (rho, me) in enumerate(zip(DENSITIES, masses))]
    session.add(run)


def start_server(args: list[str], port: int, env: dict, cwd: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "uvicorn", *args, "--port", str(port), "--log-level",
                             "warning"], env=env, cwd=cwd)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            httpx.get(f"http://127.0.0.1:{port}/openapi.json", timeout=2)
            return proc
        except httpx.TransportError:
            time.sleep(0.1)
    proc.kill()
    raise RuntimeError(f"server on port {port} did not start")


def throughput(url: str, seconds: float, connections: int, headers: dict[str, str] | None = None) -> float:
    """Return requests per second against ``url`` measured by wrk (one wrk thread, keep-alive).

    Non-2xx/3xx replies make wrk print a count; any is an error here, not a fast reply.
    """
    cmd = ["wrk", "-t1", f"-c{connections}", f"-d{seconds:g}s"]
    for name, value in (headers or {}).items():
        cmd += ["-H", f"{name}: {value}"]
    out = subprocess.run([*cmd, url], capture_output=True, text=True, check=True).stdout
    if "Non-2xx or 3xx responses" in out or "Socket errors" in out:
        raise RuntimeError(f"wrk saw errors against {url}:\n{out}")
    return float(re.search(r"Requests/sec:\s+([\d.]+)", out).group(1))


def rss_kib(pid: int) -> int:
    """Return the resident set size of process ``pid`` in KiB (VmRSS in /proc/PID/status)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError(f"no VmRSS for pid {pid}")


def memory_over_distinct_queries(base: str, pid: int, n: int) -> list[tuple[int, int, int]]:
    """GET /ensemble with ``n`` distinct densities; return (queries done, RSS KiB, cache bytes) checkpoints."""
    marks = sorted({0, n // 10, n // 4, n // 2, 3 * n // 4, n})
    out = []
    with httpx.Client(base_url=base, timeout=60) as client:
        for i in range(n + 1):
            if i in marks:
                cache = client.get("/health").json()["cache"]
                out.append((i, rss_kib(pid), cache["bytes"]))
                print(f"memory: {i:,} queries, RSS {out[-1][1] / 1024:.1f} MiB, cache {cache['bytes'] / 2**20:.1f} MiB",
                      file=sys.stderr, flush=True)  # as it goes: a long run on a loaded box still says something
            if i < n:
                r = client.get("/ensemble", params={"density_g_cm3": f"{1.5 + i * 1e-5:.5f}"})
                r.raise_for_status()
    return out


def landed_to_fresh(base: str, url: str, fits_query: str, trials: int) -> tuple[list[float], list[float]]:
    """Return (s to the SSE update, s to a GET /fits that includes the run) per landed run."""
    to_event, to_fresh = [], []
    engine = make_engine(url)
    for trial in range(trials):
        gen0 = httpx.get(f"{base}/fits?{fits_query}", timeout=60).json()["generation"]
        got = threading.Event()
        stamp: dict[str, float] = {}
        listener = threading.Thread(target=_await_update, args=(base, gen0, got, stamp), daemon=True)
        listener.start()
        time.sleep(0.3)  # the listener is subscribed
        with Session(engine) as session:
            _add_run(session, 100.0 + trial, [50.0] * len(DENSITIES))
            session.commit()
        t0 = time.monotonic()
        while httpx.get(f"{base}/fits?{fits_query}", timeout=60).json()["generation"] == gen0:
            pass
        to_fresh.append(time.monotonic() - t0)
        got.wait(60)
        to_event.append(stamp.get("t", math.nan) - t0)
        listener.join(5)
    engine.dispose()
    return to_event, to_fresh


def _await_update(base: str, gen0: int, got: threading.Event, stamp: dict) -> None:
    with httpx.stream("GET", f"{base}/events", timeout=60) as r:
        for line in r.iter_lines():
            if line.startswith("data: ") and json.loads(line[6:]).get("generation", gen0) > gen0 \
                    and "refreshed" in line:
                stamp["t"] = time.monotonic()
                got.set()
                return


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--masses", type=int, default=10)
    p.add_argument("--fills", type=int, default=30)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--connections", type=int, default=32)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--trials", type=int, default=7)
    p.add_argument("--distinct", type=int, default=10_000, help="distinct queries for the memory check")
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{Path(tmp) / 'bench.db'}"
        model = build_campaign(url, a.masses, a.fills)
        (Path(tmp) / "bare_app.py").write_text(BARE_APP)
        env = {**os.environ, "SILOLAB_DB": url, "PYTHONPATH": os.pathsep.join([tmp, *sys.path])}
        svc = start_server(["--factory", "service.main:create_app"], 8731, env, tmp)
        bare = start_server(["bare_app:app"], 8732, env, tmp)
        try:
            return _measure(a, model, url, svc.pid)
        finally:
            for proc in (svc, bare):
                proc.terminate()
                proc.wait(30)


def _measure(a: argparse.Namespace, model: str, url: str, svc_pid: int) -> int:
    base = "http://127.0.0.1:8731"
    query = "density_g_cm3=1.55"
    t0 = time.monotonic()
    r = httpx.get(f"{base}/fits?{query}", timeout=300)
    cold = time.monotonic() - t0
    first, etag = r.json(), r.headers["etag"]
    rows: list[tuple[str, list[float], str]] = []
    if shutil.which("wrk"):
        bare_rps, cached_rps, revalidated_rps = [], [], []
        for _ in range(a.repeats):  # interleaved, so all see the same machine load
            bare_rps.append(throughput("http://127.0.0.1:8732/ping", a.seconds, a.connections))
            cached_rps.append(throughput(f"{base}/fits?{query}", a.seconds, a.connections))
            revalidated_rps.append(throughput(f"{base}/fits?{query}", a.seconds, a.connections,
                                              {"If-None-Match": etag}))
        rows += [("bare FastAPI GET /ping", bare_rps, "req/s"), ("cached GET /fits (200)", cached_rps, "req/s"),
                 ("GET /fits with If-None-Match (304)", revalidated_rps, "req/s")]
        per_round = [c / b for c, b in zip(cached_rps, bare_rps)]  # each pair ran back to back
        ratio = (f"{statistics.median(cached_rps) / statistics.median(bare_rps):.2f} | per round: "
                 f"{', '.join(f'{x:.2f}' for x in per_round)} (median {statistics.median(per_round):.2f})")
        tool = f"wrk, 1 thread, {a.connections} connections, {a.seconds:g} s x {a.repeats} interleaved (medians)"
    else:
        ratio = "cannot measure: wrk is not on PATH (apt-get install wrk) |"
        tool = "none: wrk is not installed, so throughput is not measured"
    memory = memory_over_distinct_queries(base, svc_pid, a.distinct) if a.distinct else []
    to_event, to_fresh = landed_to_fresh(base, url, query, a.trials)
    runs = sum(p["n"] for p in first["ensemble"]["points"])
    print(f"campaign: {a.masses * a.fills} runs x {len(DENSITIES)} steps, generated with {model}; "
          f"fits of {', '.join(f['model'] for f in first['fits'])} ({runs} runs in the ensemble)")
    print(f"load: {tool}\n")
    print("| measurement | median | runs |")
    print("|---|---|---|")
    for label, values, unit in rows:
        print(f"| {label} | {statistics.median(values):,.0f} {unit} | {', '.join(f'{x:,.0f}' for x in values)} |")
    print(f"| ratio cached / bare | {ratio} |")
    print(f"| first GET /fits (cold: load {a.masses * a.fills} runs, fit all models) | {cold:.2f} s | |")
    print(f"| landed run -> SSE update (fits recomputed) | {statistics.median(to_event):.2f} s | "
          f"{', '.join(f'{x:.2f}' for x in to_event)} |")
    print(f"| landed run -> GET /fits includes it | {statistics.median(to_fresh):.2f} s | "
          f"{', '.join(f'{x:.2f}' for x in to_fresh)} |")
    if memory:
        print(f"\nmemory of the server process over {a.distinct:,} distinct GET /ensemble queries "
              "(VmRSS from /proc/PID/status; cache bytes from /health)\n")
        print("| queries | RSS (MiB) | cache (MiB) |")
        print("|---|---|---|")
        for done, rss, cached in memory:
            print(f"| {done:,} | {rss / 1024:.1f} | {cached / 2**20:.1f} |")
        (q1, r1, _), (q2, r2, _) = memory[2], memory[-1]
        print(f"| growth per query from {q1:,} to {q2:,} | {(r2 - r1) / (q2 - q1) * 1024:.0f} bytes | |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
