"""The service's write path on a real SQLite file: uploads commit whole or not at all, identical
uploads racing give one 201 and one 200 (never 500), the store file deleted under the server is
reported, and a read-only server reads but never writes."""

from __future__ import annotations

import logging
import os
import threading
import time

import httpx
import pytest
import uvicorn.middleware.wsgi  # noqa: F401  (imported lazily by each server thread: import it once, here)
from fastapi.testclient import TestClient
from sqlalchemy import event, func, select
from sqlalchemy.orm import Session

from daq.store import Run, RunEvent, Step, make_engine
from daq.store.errors import StoreFileChanged
from service.main import create_app
from service.settings import Settings
from tests.test_service.conftest import AUTH, TOKEN
from tests.test_service.livesrv import serving


def upload(client_id="lab-0001", mass_total_g=50.0):
    return {"client_id": client_id, "mass_total_g": mass_total_g, "diameter_cm": 3.8, "phi_w_deg": 22.0,
            "steps": [{"density_g_cm3": 1.50, "mass_apparent_g": 34.0, "taps": 5, "lower_um": 30.0},
                      {"density_g_cm3": 1.55, "mass_apparent_g": 33.0, "taps": 5, "lower_um": 30.0}]}


def stored(db_url):
    engine = make_engine(db_url, create=False)
    with Session(engine) as s:
        found = tuple(s.scalar(select(func.count()).select_from(t)) for t in (Run, Step, RunEvent))
    engine.dispose()
    return found


@pytest.mark.parametrize("table", ["steps", "run_events"])
def test_a_fault_between_the_statements_of_an_upload_leaves_nothing(db_url, table):
    app = create_app(Settings(db_url=db_url, token=TOKEN, poll_s=0.05))

    def fault(_conn, _cursor, statement, *_args):
        if statement.lstrip().upper().startswith(f"INSERT INTO {table.upper()}"):
            raise RuntimeError(f"injected fault before INSERT INTO {table}")

    with TestClient(app, raise_server_exceptions=False) as client:
        event.listen(app.state.engine, "before_cursor_execute", fault)
        assert client.post("/runs", json=upload(), headers=AUTH).status_code == 500
        assert stored(db_url) == (0, 0, 0)  # no run without its steps or its event
        event.remove(app.state.engine, "before_cursor_execute", fault)
        assert client.post("/runs", json=upload(), headers=AUTH).status_code == 201
        assert stored(db_url) == (1, 2, 1)


def _post_together(urls, bodies):
    """POST each body to its base URL at the same moment (a barrier), return the status codes."""
    barrier, codes = threading.Barrier(len(bodies)), [None] * len(bodies)

    def post(i):
        with httpx.Client(base_url=urls[i], timeout=60) as c:
            barrier.wait()
            codes[i] = c.post("/runs", json=bodies[i], headers=AUTH).status_code

    threads = [threading.Thread(target=post, args=(i,)) for i in range(len(bodies))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return sorted(codes)


@pytest.mark.slow  # two server processes
def test_identical_uploads_at_once_give_one_201_and_one_200_even_from_two_servers(db_url):
    # two servers (two engines, two writer threads) on one file, as two `daq serve` processes would be
    apps = [create_app(Settings(db_url=db_url, token=TOKEN, poll_s=0.05)) for _ in range(2)]
    with serving(apps[0]) as one, serving(apps[1]) as two:
        for k, base in enumerate((one, two)):
            # one request each first: FastAPI builds its body adapters at the first request, under a
            # process-wide warnings filter that two servers in one test process must not race on
            assert httpx.post(f"{base}/runs", json=upload(f"warm-up-{k}"), headers=AUTH).status_code == 201
        for i in range(5):
            body = upload(client_id=f"race-{i}")
            assert _post_together([one, two], [body, body]) == [200, 201]
            assert _post_together([one, one], [upload(f"same-{i}"), upload(f"same-{i}")]) == [200, 201]
        assert _post_together([one, two], [upload("conflict"), upload("conflict", mass_total_g=51.0)]) == [201, 409]
    assert stored(db_url) == (13, 26, 13)


def test_the_store_file_deleted_under_the_server_is_reported_and_writes_refused(tmp_path, db_url, caplog):
    caplog.set_level(logging.INFO, logger="service.live")
    app = create_app(Settings(db_url=db_url, token=TOKEN, poll_s=0.05))
    with TestClient(app) as client:
        assert client.get("/health").json()["status"] == "ok"
        os.unlink(tmp_path / "silolab.db")
        # A new pooled connection (the watcher's next poll needs one) must not create an empty file
        # in its place: the deletion would then read as "replaced".
        app.state.engine.dispose()
        with pytest.raises(StoreFileChanged, match="deleted"):
            app.state.engine.connect()
        assert not (tmp_path / "silolab.db").exists()
        health = client.get("/health")
        assert health.status_code == 503 and health.json()["status"] == "unavailable"
        assert health.json()["store_file"] == "deleted"
        refused = client.post("/runs", json=upload(), headers=AUTH)
        assert refused.status_code == 503 and "was deleted" in refused.json()["detail"]
        assert "silolab.db" not in refused.text  # as /health: the reply never shows the path
        time.sleep(0.5)  # let the watcher poll the lost file several times (nothing here is timed)
    # The watcher says so once, in one line, not with a traceback at every poll.
    said = [r for r in caplog.records if r.name == "service.live" and r.levelno >= logging.WARNING]
    assert len(said) == 1 and "was deleted" in said[0].getMessage() and not said[0].exc_info, said


def test_a_read_only_server_reads_and_refuses_every_write_saying_why(db_url):
    with TestClient(create_app(Settings(db_url=db_url, token=TOKEN))) as client:
        assert client.post("/runs", json=upload(), headers=AUTH).status_code == 201
    with TestClient(create_app(Settings(db_url=db_url, token=TOKEN, read_only=True))) as client:
        assert client.get("/runs").json()["total"] == 1
        assert client.get("/health").json()["read_only"] is True
        for path in ("/runs", "/runs/1/exclude"):
            body = upload("another") if path == "/runs" else {"reason": "spilled"}
            refused = client.post(path, json=body, headers=AUTH)
            assert refused.status_code == 403 and "read-only" in refused.json()["detail"]
    assert stored(db_url) == (1, 2, 1)


def test_writes_queued_together_commit_each_whole_and_a_failing_one_alone_is_left_out(db_url):
    import asyncio

    from daq.store import utc_now
    from service.writes import WriteQueue

    engine = make_engine(db_url)
    queue = WriteQueue(engine, max_pending=100)

    def add(client_id, fail):
        def work(session):
            run = Run(client_id=client_id, source="api", status="completed", started_at_utc=utc_now(),
                      mass_total_g=50.0, diameter_cm=3.8)
            session.add(run)
            session.flush()
            session.add(RunEvent(run_id=run.id, at_utc=utc_now(), kind="status", detail="test"))
            session.flush()
            if fail:
                raise RuntimeError("fault after the run and its event were flushed")
            return client_id
        return work

    async def burst():
        return await asyncio.gather(*(queue.run(add(f"g-{i}", fail=i % 3 == 1)) for i in range(9)),
                                    return_exceptions=True)

    outcomes = asyncio.run(burst())
    queue.close()
    assert [isinstance(o, RuntimeError) for o in outcomes] == [i % 3 == 1 for i in range(9)]
    with Session(engine) as s:
        assert sorted(s.scalars(select(Run.client_id))) == [f"g-{i}" for i in range(9) if i % 3 != 1]
        assert s.scalar(select(func.count()).select_from(RunEvent)) == 6
    engine.dispose()
