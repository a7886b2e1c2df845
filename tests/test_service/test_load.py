"""Bursts of reads: identical uncached requests computed once, distinct ones past the queue refused with
503 + Retry-After, and a burst of database reads all answered (real uvicorn on a real SQLite file).

No timing is asserted: the computation is held still by taking the cache's computation lock
from the test, and the gate's own counters say when each request has been admitted.
"""

from __future__ import annotations

import asyncio
import threading
import time

import httpx
import pytest
from sqlalchemy.orm import Session

from daq.store import make_engine
from service.http.gate import Busy, Gate
from service.main import create_app
from service.settings import Settings
from tests.test_service.factories import janssen_campaign
from tests.test_service.livesrv import serving


def _until(predicate, what: str) -> None:
    deadline = time.monotonic() + 60  # a guard against hanging, not a speed assertion
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"never happened: {what}")
        time.sleep(0.01)


# --- the gate itself ---------------------------------------------------------------------------------------


def test_gate_runs_one_call_per_key_and_refuses_past_its_queue():
    release = threading.Event()
    calls: list[str] = []

    def work(name: str):
        def call() -> str:
            calls.append(name)
            release.wait(30)
            return f"result of {name}"
        return call

    async def scenario():
        gate = Gate("computations", slots=1, max_waiting=1, max_wait_s=None)
        same = [asyncio.create_task(gate.run(work("a"), key="a")) for _ in range(5)]
        await asyncio.sleep(0)
        other = asyncio.create_task(gate.run(work("b"), key="b"))  # waits for the slot
        await asyncio.sleep(0)
        with pytest.raises(Busy) as refused:
            await gate.run(work("c"), key="c")  # the queue (1) is full
        same[0].cancel()  # a caller going away cancels nothing the others wait for
        stats = dict(gate.stats())
        release.set()
        results = await asyncio.gather(*same[1:], other)
        return gate, refused.value, stats, results

    gate, refused, during, results = asyncio.run(scenario())
    assert calls == ["a", "b"]  # "a" once for five callers; "c" never
    assert results == ["result of a"] * 4 + ["result of b"]
    assert during == {"running": 1, "waiting": 1, "started": 1, "joined": 4, "refused": 1}
    assert refused.status_code == 503 and refused.retry_after_s >= 1
    assert "2 computations are already under way or waiting" in str(refused)
    assert gate.stats() == {"running": 0, "waiting": 0, "started": 2, "joined": 4, "refused": 1}


def test_gate_errors_reach_every_caller_of_the_key():
    def fail() -> None:
        raise ValueError("density_g_cm3=9 g/cm3 is outside [1, 2] g/cm3")

    async def scenario():
        gate = Gate("computations", slots=1, max_waiting=0, max_wait_s=None)
        return await asyncio.gather(*(gate.run(fail, key="k") for _ in range(3)), return_exceptions=True), gate

    errors, gate = asyncio.run(scenario())
    assert [type(e) for e in errors] == [ValueError] * 3 and gate.started == 1


# --- over HTTP ----------------------------------------------------------------------------------------------


@pytest.fixture
def campaign_url(db_url):
    engine = make_engine(db_url)
    with Session(engine) as session:
        janssen_campaign(session)
        session.commit()
    engine.dispose()
    return db_url


def _get_all(base: str, paths: list[str]) -> list[httpx.Response]:
    async def go():
        limits = httpx.Limits(max_connections=len(paths), max_keepalive_connections=0)
        async with httpx.AsyncClient(base_url=base, timeout=120, limits=limits) as client:
            return await asyncio.gather(*(client.get(p) for p in paths))
    return asyncio.run(go())


def _in_thread(fn):
    out: dict = {}
    thread = threading.Thread(target=lambda: out.setdefault("value", fn()), daemon=True)
    thread.start()
    return thread, out


def test_identical_uncached_requests_are_computed_once(campaign_url):
    app = create_app(Settings(db_url=campaign_url, poll_s=0.05))
    n = 12
    with serving(app) as base:
        gate, lock = app.state.computations, app.state.cache._compute_lock
        with lock:  # the one computation cannot finish until every request has joined it
            thread, out = _in_thread(lambda: _get_all(base, ["/fits?density_g_cm3=1.55&models=janssen"] * n))
            _until(lambda: gate.joined == n - 1, f"{n - 1} requests joined the running computation")
        thread.join(120)
    replies = out["value"]
    assert [r.status_code for r in replies] == [200] * n
    assert len({r.content for r in replies}) == 1 and len({r.headers["etag"] for r in replies}) == 1
    assert gate.started == 1 and gate.refused == 0


def test_distinct_requests_past_the_queue_get_503_with_retry_after(campaign_url):
    app = create_app(Settings(db_url=campaign_url, poll_s=0.05, max_queued_computations=1))
    with serving(app) as base:
        gate, lock = app.state.computations, app.state.cache._compute_lock
        with lock:
            first, got_first = _in_thread(lambda: httpx.get(f"{base}/ensemble?density_g_cm3=1.52", timeout=120))
            _until(lambda: gate.running == 1, "the first computation started")
            second, got_second = _in_thread(lambda: httpx.get(f"{base}/ensemble?density_g_cm3=1.53", timeout=120))
            _until(lambda: gate.waiting == 1, "the second one is queued")
            third = httpx.get(f"{base}/ensemble?density_g_cm3=1.54", timeout=120)  # answered while held
        first.join(120)
        second.join(120)
        again = httpx.get(f"{base}/ensemble?density_g_cm3=1.54", timeout=120)  # the queue has drained
    assert third.status_code == 503
    assert int(third.headers["retry-after"]) >= 1
    assert "computations are already under way or waiting" in third.json()["detail"]
    assert got_first["value"].status_code == got_second["value"].status_code == again.status_code == 200
    assert gate.refused == 1


def test_a_burst_of_database_reads_is_answered_in_full(campaign_url):
    app = create_app(Settings(db_url=campaign_url, poll_s=0.05))
    n = 120  # more than the worker threads (40) and the pool's connections (15) together
    with serving(app) as base:
        replies = _get_all(base, ["/runs?limit=2"] * (n // 2) + [f"/runs/{1 + i % 5}" for i in range(n // 2)])
        total = httpx.get(f"{base}/runs?limit=1", timeout=30).json()["total"]
        reads = httpx.get(f"{base}/health", timeout=30).json()["reads"]
    assert [r.status_code for r in replies] == [200] * n
    assert {len(r.json()["runs"]) for r in replies[: n // 2]} == {2}
    assert [r.json()["id"] for r in replies[n // 2:]] == [1 + i % 5 for i in range(n // 2)]
    assert total == 21 and reads["started"] == n + 1 and reads["refused"] == 0
