"""What the Python client (service.client) adds per call, against the same request made with raw httpx.

Run: ``python -m benchmarks.bench_client`` (about a minute).  Builds a campaign in a temporary
SQLite file, serves it with uvicorn in a separate process (so the server does not share this
process's GIL) and times, per operation, a raw ``httpx.Client`` call that a script would
write by hand (request + ``.json()``) against the client's call (request + validation into the
service's pydantic model + the client's bookkeeping).  Rounds interleave the two; each figure
is the median over rounds of the per-round median, and the ratio the median of the per-round
ratios.  ETag reuse: the client's repeated ``fits()`` is a 304 answered from its cache, compared
with a raw script that revalidates with ``If-None-Match`` itself, and with one that fetches the
whole reply again.  Machine-dependent: compare within one run, and mind the load average printed.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import httpx

from benchmarks.bench_service import build_campaign
from benchmarks.timing import median_time_s
from service.client import Client

TOKEN = "bench-token"
RUN = {"client_id": "bench-client-0001", "mass_total_g": 80.0, "diameter_cm": 3.8, "phi_w_deg": 22.0,
       "steps": [{"density_g_cm3": 1.50, "mass_apparent_g": 44.9, "taps": 5, "lower_um": 30.0},
                 {"density_g_cm3": 1.60, "mass_apparent_g": 44.1, "taps": 5, "lower_um": 30.0}]}
FITS = {"density_g_cm3": 1.55}


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def serve(url: str, cwd: str) -> tuple[subprocess.Popen, str]:
    port = free_port()
    env = {**os.environ, "SILOLAB_DB": url, "SILOLAB_TOKEN": TOKEN}
    proc = subprocess.Popen([sys.executable, "-m", "uvicorn", "--factory", "service.main:create_app", "--port",
                             str(port), "--log-level", "warning"], env=env, cwd=cwd)
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            httpx.get(f"{base}/health", timeout=2)
            return proc, base
        except httpx.TransportError:
            time.sleep(0.1)
    proc.kill()
    raise RuntimeError("the server did not start")


def operations(raw: httpx.Client, client: Client, run_id: int, etags: dict[str, str]
               ) -> list[tuple[str, Callable, Callable]]:
    """(name, raw httpx call, client call) for each operation measured."""

    def client_fits_full():
        client._core._etags.clear()  # forget the ETag: a whole 200, validated into FitsRead
        return client.fits(**FITS)

    auth = {"Authorization": f"Bearer {TOKEN}"}
    return [
        ("GET /fits, whole 200 reply", lambda: raw.get("/fits", params=FITS).json(), client_fits_full),
        ("GET /fits again, 304 (ETag)",
         lambda: raw.get("/fits", params=FITS, headers={"If-None-Match": etags["/fits"]}),
         lambda: client.fits(**FITS)),
        ("GET /ensemble, 304 (ETag)",
         lambda: raw.get("/ensemble", params=FITS, headers={"If-None-Match": etags["/ensemble"]}),
         lambda: client.ensemble(**FITS)),
        (f"GET /runs/{run_id} (no ETag)", lambda: raw.get(f"/runs/{run_id}").json(), lambda: client.run(run_id)),
        ("POST /runs, same run again (200)", lambda: raw.post("/runs", json=RUN, headers=auth).json(),
         lambda: client.upload(RUN)),
    ]


class Replay:
    """The server's real replies, recorded once, handed back by ``httpx.MockTransport``: the client side alone."""

    def __init__(self, base: str) -> None:
        self._base, self._replies = base, {}

    def record(self, raw: httpx.Client, method: str, path: str, **kwargs) -> None:
        reply = raw.request(method, path, **kwargs)
        revalidating = "If-None-Match" in kwargs.get("headers", {})
        self._replies[(method, path, revalidating)] = (reply.status_code, reply.headers.raw, reply.content)

    def transport(self) -> httpx.MockTransport:
        def handle(request: httpx.Request) -> httpx.Response:
            status, headers, body = self._replies[(request.method, request.url.path,
                                                   "if-none-match" in request.headers)]
            return httpx.Response(status, headers=headers, content=body)

        return httpx.MockTransport(handle)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--masses", type=int, default=8)
    p.add_argument("--fills", type=int, default=10)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--calls", type=int, default=40, help="calls per variant and round (x20 replayed)")
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{Path(tmp) / 'bench.db'}"
        build_campaign(url, a.masses, a.fills)
        proc, base = serve(url, tmp)
        try:
            return measure(base, a)
        finally:
            proc.terminate()
            proc.wait(30)


def measure(base: str, a: argparse.Namespace) -> int:
    load_before = os.getloadavg()
    with httpx.Client(base_url=base, timeout=300) as raw, Client(base, token=TOKEN, timeout_s=300) as client:
        t0 = time.perf_counter()
        first = raw.get("/fits", params=FITS)  # the cold computation, once, outside the figures
        cold_s = time.perf_counter() - t0
        etags = {"/fits": first.headers["etag"], "/ensemble": raw.get("/ensemble", params=FITS).headers["etag"]}
        fits_bytes = len(first.content)
        run_id = client.upload(RUN).id
        ops = operations(raw, client, run_id, etags)
        per_round, refetch = rounds(ops, a.rounds, a.calls)
        assert client.stats["revalidated"] > 0
        replay = Replay(base)
        replay.record(raw, "GET", "/openapi.json")
        for path in ("/fits", "/ensemble"):
            replay.record(raw, "GET", path, params=FITS)
        for path in ("/fits", "/ensemble"):
            replay.record(raw, "GET", path, params=FITS, headers={"If-None-Match": etags[path]})
        replay.record(raw, "GET", f"/runs/{run_id}")
        replay.record(raw, "POST", "/runs", json=RUN, headers={"Authorization": f"Bearer {TOKEN}"})
    with httpx.Client(base_url=base, transport=replay.transport()) as raw, \
            Client(base, token=TOKEN, transport=replay.transport()) as client:
        local, _ = rounds(operations(raw, client, run_id, etags), a.rounds, a.calls * 20)
    load_after = os.getloadavg()

    print(f"## What the client adds per call ({a.rounds} rounds x {a.calls} calls per variant, medians)\n")
    print(f"/fits reply: {fits_bytes} bytes (all models at rho* = {FITS['density_g_cm3']}); its cold computation "
          f"took {cold_s:.1f} s, outside the figures.\n")
    table("Over loopback HTTP to the real server (uvicorn, one worker, another process)", per_round)
    table("The client side alone: the same replies replayed in process by httpx.MockTransport", local)
    print(f"ETag reuse: the client's repeated fits() (a 304 and the cached FitsRead) against a raw script "
          f"fetching the whole reply again: {statistics.median(refetch):.1f} x faster (median of per-round ratios).")
    print("(raw 304 rows: the raw call returns no data; the script would have to keep its own copy.)")
    print(f"\nload average (1, 5, 15 min): before {_load(load_before)}, after {_load(load_after)}; "
          f"{os.cpu_count()} CPUs")
    return 0


def rounds(ops: list[tuple[str, Callable, Callable]], n_rounds: int, calls: int
           ) -> tuple[dict[str, list[tuple[float, float]]], list[float]]:
    """Per operation, (raw, client) median seconds per round; and the whole-200-raw / 304-client ratio per round."""
    per_round: dict[str, list[tuple[float, float]]] = {name: [] for name, _, _ in ops}
    refetch: list[float] = []
    for _ in range(n_rounds):
        for name, raw_call, client_call in ops:
            raw_s = median_time_s(raw_call, calls)
            client_s = median_time_s(client_call, calls)
            per_round[name].append((raw_s, client_s))
        refetch.append(per_round[ops[0][0]][-1][0] / per_round[ops[1][0]][-1][1])
    return per_round, refetch


def table(title: str, per_round: dict[str, list[tuple[float, float]]]) -> None:
    print(f"{title}:\n")
    print("| operation | raw httpx + .json() (ms) | client (ms) | client - raw (ms) | client / raw |")
    print("|---|---:|---:|---:|---:|")
    for name, rows in per_round.items():
        raw_ms = statistics.median(r for r, _ in rows) * 1e3
        client_ms = statistics.median(c for _, c in rows) * 1e3
        ratio = statistics.median(c / r for r, c in rows)
        print(f"| {name} | {raw_ms:.3f} | {client_ms:.3f} | {client_ms - raw_ms:+.3f} | {ratio:.2f} |")
    print()


def _load(values: tuple[float, float, float]) -> str:
    return " ".join(f"{v:.2f}" for v in values)


if __name__ == "__main__":
    raise SystemExit(main())
