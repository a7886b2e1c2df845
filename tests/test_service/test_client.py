"""The Python client (service.client) against the real app: over real HTTP (uvicorn on a free port)
and over httpx's ASGI transport.

Expected values come from the store as written here (ids, counts) and from closed forms
(``factories.janssen_me``), never from the client.  Loops that wait for the server carry a
generous deadline so that a fault fails the test instead of hanging it; nothing is timed.
"""

from __future__ import annotations

import asyncio
import contextlib
import queue
import socket
import sqlite3
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from daq.store import Run, make_engine
from service.client import AsyncClient, Client, GapEvent, RunCreate, ServiceError, ServiceUnreachable, UpdateEvent
from service.main import create_app
from service.schemas import RunRead, RunSummary
from service.schemas.results import EnsembleRead, FitsRead, PredictionsRead
from service.settings import Settings
from tests.test_service.conftest import AUTH, TOKEN
from tests.test_service.factories import add_run, janssen_campaign, janssen_me
from tests.test_service.livesrv import serving

DEADLINE_S = 60.0  # a guard against hanging, not a speed requirement


def run_payload(client_id: str, mass_total_g: float = 40.0, me_g: float = 30.0) -> dict:
    return {"client_id": client_id, "mass_total_g": mass_total_g, "diameter_cm": 3.8, "phi_w_deg": 22.0,
            "steps": [{"density_g_cm3": 1.50, "mass_apparent_g": me_g, "taps": 5, "lower_um": 30.0},
                      {"density_g_cm3": 1.58, "mass_apparent_g": me_g - 1.0, "taps": 5, "lower_um": 30.0}]}


def stored_runs(db_url: str) -> int:
    engine = make_engine(db_url)
    with Session(engine) as s:
        n = s.scalar(select(func.count()).select_from(Run)) or 0
    engine.dispose()
    return n


def wait_until(condition, what: str) -> None:
    deadline = time.monotonic() + DEADLINE_S
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up waiting for {what}")
        time.sleep(0.02)


@pytest.fixture
def app(db_url, store):
    store.commit()  # the schema exists before the server starts
    return create_app(Settings(db_url=db_url, token=TOKEN, poll_s=0.05))


@pytest.fixture
def live(app) -> Iterator[str]:
    with serving(app) as base:
        yield base


# -- over real HTTP (the blocking client) -------------------------------------------------------

@pytest.mark.slow
def test_uploading_twice_stores_one_run_and_a_changed_payload_is_refused(live, db_url):
    run = RunCreate.model_validate(run_payload("lab-a-0001"))
    with Client(live, token=TOKEN) as silolab:
        first, again = silolab.upload(run), silolab.upload(run)
        assert isinstance(first, RunRead) and first.client_id == "lab-a-0001" and first.source == "api"
        assert again.id == first.id and again.n_steps == 2
        with pytest.raises(ServiceError) as refused:
            silolab.upload(run_payload("lab-a-0001", me_g=31.0))  # same client_id, other content
    assert refused.value.status == 409 and "lab-a-0001" in refused.value.message
    assert stored_runs(db_url) == 1


@pytest.mark.slow
def test_runs_walks_every_page(live, store):
    ids = [add_run(store, mass_total_g=20.0 + i, densities=[1.5, 1.6], masses=[15.0, 15.0]).id for i in range(130)]
    store.commit()
    with Client(live, token=TOKEN) as silolab:
        walked = list(silolab.runs(page_size=50))  # three pages: 50, 50, 30
        assert all(isinstance(r, RunSummary) for r in walked)
        assert [r.id for r in walked] == ids
        for run_id in ids[10:13]:
            silolab.exclude(run_id, reason="tube knocked")
        assert [r.id for r in silolab.runs(excluded=True, page_size=2)] == ids[10:13]
        assert len(list(silolab.runs(excluded=False))) == 127
        restored = silolab.include(ids[11])
        assert not restored.excluded and [e.kind for e in restored.events][-2:] == ["excluded", "included"]


@pytest.fixture
def campaign(store) -> dict[float, float]:
    expected = janssen_campaign(store, m_inf_g=60.0, masses_g=(10, 25, 50, 100, 150))
    store.commit()
    return expected


@pytest.mark.slow
def test_results_are_the_services_models_with_the_rest_keywords(live, campaign):
    with Client(live, token=TOKEN) as silolab:
        ensemble = silolab.ensemble(density_g_cm3=1.53)
        assert isinstance(ensemble, EnsembleRead)
        assert {p.mass_total_g: p.mass_apparent_g for p in ensemble.points} == pytest.approx(campaign)
        assert all(p.delta_g == pytest.approx(1.0) for p in ensemble.points)  # the spread written: -1, 0, +1 g
        fits = silolab.fits(density_g_cm3=1.53, models=["janssen", "empirical"])
        assert isinstance(fits, FitsRead) and [f.model for f in fits.fits] == ["janssen", "empirical"]
        janssen = fits.fits[0]
        assert janssen.params is not None and janssen.m_inf_g == pytest.approx(60.0, rel=1e-4)
        assert janssen.params["m_inf_g"].stderr is not None and janssen.params["m_inf_g"].stderr > 0
        predicted = silolab.predictions(density_g_cm3=1.53, models=["janssen"], mass_total_g=[30.0, 90.0])
        assert isinstance(predicted, PredictionsRead)
        points = predicted.predictions[0].points or []
        assert [p.mass_total_g for p in points] == [30.0, 90.0]
        assert [p.mass_apparent_g for p in points] == pytest.approx([janssen_me(30, 60), janssen_me(90, 60)],
                                                                    rel=1e-4)


@pytest.mark.slow
def test_a_refusal_is_a_service_error_naming_the_field(live, campaign):
    with Client(live, token=TOKEN) as silolab:
        with pytest.raises(ServiceError) as bad_query:
            silolab.ensemble(density_g_cm3=50.0)
        bad = run_payload("lab-a-0002")
        bad["steps"][1]["mass_apparent_g"] = float("nan")
        with pytest.raises(ServiceError) as bad_upload:
            silolab.upload({**bad, "steps": [bad["steps"][0], {**bad["steps"][1], "mass_apparent_g": -1e9}]})
        with pytest.raises(TypeError, match="'densty_g_cm3'.*density_g_cm3"):
            silolab.fits(densty_g_cm3=1.53)  # the server would ignore it and select everything
        with pytest.raises(ServiceError) as not_found:
            silolab.run(9999)
    assert bad_query.value.status == 422 and bad_query.value.field == "density_g_cm3"
    assert "30" in bad_query.value.message  # the allowed bound, in the server's words
    assert bad_upload.value.status == 422 and bad_upload.value.field == "steps[1].mass_apparent_g"
    assert not_found.value.status == 404 and "9999" in str(not_found.value)
    with Client(live) as anonymous, pytest.raises(ServiceError) as no_token:
        anonymous.upload(run_payload("lab-a-0003"))
    assert no_token.value.status == 401


@pytest.mark.slow
def test_a_repeated_read_revalidates_and_reuses_the_object(live, campaign, app):
    with Client(live, token=TOKEN) as silolab:
        first = silolab.fits(density_g_cm3=1.53, models=["janssen"])
        again = silolab.fits(density_g_cm3=1.53, models=["janssen"])
        assert again is first and silolab.stats["revalidated"] == 1
        generation = app.state.cache.generation
        silolab.upload(run_payload("lab-a-0004", mass_total_g=200.0, me_g=janssen_me(200, 60)))
        wait_until(lambda: app.state.cache.generation > generation, "the upload to reach the cache")
        fresh = silolab.fits(density_g_cm3=1.53, models=["janssen"])
    assert fresh is not first and fresh.fits[0].n == first.fits[0].n + 1
    assert silolab.stats["revalidated"] == 1


@pytest.mark.slow
def test_a_busy_store_is_waited_out_within_the_bound(db_url, store, tmp_path):
    store.commit()
    app = create_app(Settings(db_url=db_url, token=TOKEN, poll_s=0.05, max_pending_writes=1))
    holder = sqlite3.connect(tmp_path / "silolab.db", isolation_level=None, check_same_thread=False)
    holder.execute("BEGIN IMMEDIATE")  # the writer thread's next upload waits on this lock: one write pending
    with serving(app) as base:
        blocked = threading.Thread(target=httpx.post, args=(f"{base}/runs",),
                                   kwargs={"json": run_payload("held"), "headers": AUTH, "timeout": DEADLINE_S})
        blocked.start()
        wait_until(lambda: app.state.writes.pending == 1, "the first upload to wait for the lock")
        with Client(base, token=TOKEN, retries=0) as impatient, pytest.raises(ServiceError) as busy:
            impatient.upload(run_payload("lab-b-0001"))
        assert busy.value.status == 503 and busy.value.retry_after_s == 1 and "waiting" in busy.value.message
        with Client(base, token=TOKEN, retries=5) as patient:
            def release_after_the_first_503() -> None:
                wait_until(lambda: patient.stats["retried"] >= 1, "the client to be told 503")
                holder.execute("ROLLBACK")

            releaser = threading.Thread(target=release_after_the_first_503)
            releaser.start()
            uploaded = patient.upload(run_payload("lab-b-0001"))
            releaser.join(DEADLINE_S)
            blocked.join(DEADLINE_S)
        assert uploaded.client_id == "lab-b-0001" and patient.stats["retried"] >= 1
    holder.close()
    assert stored_runs(db_url) == 2


@pytest.mark.slow
def test_a_change_arrives_through_watch(live, app):
    events: queue.Queue = queue.Queue()
    with Client(live, token=TOKEN) as watcher, Client(live, token=TOKEN) as writer:
        consumer = threading.Thread(target=_take, args=(watcher, 1, events), daemon=True)
        consumer.start()
        wait_until(lambda: app.state.broadcaster.subscribers == 1, "the stream to open")
        stored = writer.upload(run_payload("lab-c-0001"))
        change = events.get(timeout=DEADLINE_S)
        consumer.join(DEADLINE_S)
    assert isinstance(change, UpdateEvent)
    assert change.id == app.state.broadcaster.last_id
    assert change.generation == app.state.cache.generation
    assert change.fingerprint[1] == stored.id  # max(run id) in the store's fingerprint


def _take(client: Client, count: int, into: queue.Queue) -> None:
    for n, change in enumerate(client.watch(), start=1):
        into.put(change)
        if n == count:
            return


class CuttableProxy:
    """A TCP relay in front of the server: ``cut()`` closes every connection and holds new ones until ``resume()``."""

    def __init__(self, upstream: str) -> None:
        host, port = upstream.removeprefix("http://").split(":")
        self._upstream = (host, int(port))
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{self._listener.getsockname()[1]}"
        self._open = threading.Event()
        self._open.set()
        self._sockets: list[socket.socket] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        with contextlib.suppress(OSError):
            while True:
                downstream, _ = self._listener.accept()
                threading.Thread(target=self._relay, args=(downstream,), daemon=True).start()

    def _relay(self, downstream: socket.socket) -> None:
        self._open.wait()
        upstream = socket.create_connection(self._upstream)
        with self._lock:
            self._sockets += [downstream, upstream]
        for a, b in ((downstream, upstream), (upstream, downstream)):
            threading.Thread(target=_pump, args=(a, b), daemon=True).start()

    def cut(self) -> None:
        self._open.clear()
        with self._lock:
            sockets, self._sockets = self._sockets, []
        for s in sockets:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()

    def resume(self) -> None:
        self._open.set()

    def close(self) -> None:
        self.resume()
        self.cut()
        self._listener.close()


def _pump(source: socket.socket, sink: socket.socket) -> None:
    with contextlib.suppress(OSError):
        while data := source.recv(65536):
            sink.sendall(data)


@pytest.mark.slow
def test_watch_resumes_after_a_dropped_stream_with_what_was_missed(live, app):
    proxy = CuttableProxy(live)
    events: queue.Queue = queue.Queue()
    broadcaster = app.state.broadcaster
    try:
        with Client(proxy.url, token=TOKEN, reconnect_limit=2) as watcher, Client(live, token=TOKEN) as writer:
            consumer = threading.Thread(target=_take, args=(watcher, 2, events), daemon=True)
            consumer.start()
            wait_until(lambda: broadcaster.subscribers == 1, "the stream to open")
            writer.upload(run_payload("lab-d-0001"))
            first = events.get(timeout=DEADLINE_S)
            proxy.cut()  # the connection drops; the client's reconnection is held at the proxy
            wait_until(lambda: broadcaster.subscribers == 0, "the server to see the stream go")
            writer.upload(run_payload("lab-d-0002"))  # published while no stream is open
            wait_until(lambda: broadcaster.last_id != first.id, "the second change to be published")
            missed_id = broadcaster.last_id
            proxy.resume()
            second = events.get(timeout=DEADLINE_S)
            consumer.join(DEADLINE_S)
    finally:
        proxy.close()
    assert isinstance(first, UpdateEvent) and isinstance(second, UpdateEvent)
    assert second.id == missed_id and second.generation > first.generation  # replayed after Last-Event-ID
    assert watcher.stats["reconnected"] >= 1


# -- over httpx's ASGI transport (the asyncio client) -------------------------------------------

@pytest.mark.slow
def test_the_async_client_over_the_asgi_transport(db_url, store):
    expected = janssen_campaign(store, m_inf_g=60.0, masses_g=(10, 25, 50, 100))
    for i in range(118):  # with the campaign's 12 runs: 130 runs, pages of 100 and 30
        add_run(store, mass_total_g=300.0 + i, densities=[1.2, 1.3], masses=[60.0, 60.0])
    store.commit()
    app = create_app(Settings(db_url=db_url, token=TOKEN, poll_s=0.05))

    async def scenario() -> None:
        async with app.router.lifespan_context(app), \
                AsyncClient("http://silolab.test", token=TOKEN, transport=httpx.ASGITransport(app)) as silolab:
            ensemble = await silolab.ensemble(density_g_cm3=1.53)
            assert {p.mass_total_g: p.mass_apparent_g for p in ensemble.points} == pytest.approx(expected)
            fits = await silolab.fits(density_g_cm3=1.53, models=["janssen"])
            assert (await silolab.fits(density_g_cm3=1.53, models=["janssen"])) is fits
            assert fits.fits[0].m_inf_g == pytest.approx(60.0, rel=1e-4)
            predicted = await silolab.predictions(density_g_cm3=1.53, models=["janssen"], mass_total_g=[30.0])
            assert (predicted.predictions[0].points or [])[0].mass_apparent_g == pytest.approx(janssen_me(30, 60),
                                                                                               rel=1e-4)
            with pytest.raises(ServiceError) as refused:
                await silolab.predictions(density_g_cm3=1.53, overload_g=-5.0)
            assert refused.value.status == 422 and refused.value.field == "overload_g"
            first = await silolab.upload(run_payload("lab-e-0001"))
            again = await silolab.upload(run_payload("lab-e-0001"))
            assert again.id == first.id
            ids = [run.id async for run in silolab.runs()]
            assert len(ids) == 131 == len(set(ids)) and ids == sorted(ids)
            excluded = await silolab.exclude(first.id, reason="tube knocked")
            assert excluded.excluded and (await silolab.include(first.id)).excluded is False

    asyncio.run(scenario())
    assert stored_runs(db_url) == 131


def test_a_server_that_is_not_there_is_service_unreachable(tmp_path: Path):
    with socket.socket() as s:  # a port that was free a moment ago: nothing listens on it
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with Client(f"http://127.0.0.1:{port}", retries=1) as silolab, pytest.raises(ServiceUnreachable) as down:
        silolab.campaign()
    assert down.value.status is None and "ConnectError" in down.value.message and "2 attempt" in down.value.message
    assert isinstance(down.value, ConnectionError) and isinstance(down.value, ServiceError)


@pytest.mark.slow
def test_the_async_client_watches_a_change_over_real_http(live, app):
    async def scenario() -> UpdateEvent | GapEvent:
        async with AsyncClient(live, token=TOKEN) as silolab:
            async with contextlib.aclosing(silolab.watch()) as changes:
                waiting = asyncio.ensure_future(anext(changes))
                deadline = time.monotonic() + DEADLINE_S
                while app.state.broadcaster.subscribers == 0 and time.monotonic() < deadline:
                    await asyncio.sleep(0.02)
                await silolab.upload(run_payload("lab-f-0001"))
                return await asyncio.wait_for(waiting, DEADLINE_S)

    change = asyncio.run(scenario())
    assert isinstance(change, UpdateEvent) and change.id == app.state.broadcaster.last_id
    wait_until(lambda: app.state.broadcaster.subscribers == 0, "leaving the block to close the stream")
