"""``daq serve`` warms its caches before it says it is ready: the live page's first GETs compute nothing.

The warm-up (``daq.cli.serve.warm_up``) GETs, through the app itself, what a live page asks first.
These tests check what it leaves behind, not how fast it is (speed is measured in
benchmarks/bench_speed.py): after it, ``GET /fits`` and the page's requests are answered without
starting a computation, with the bytes a server without warm-up computes for the same store.
"""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from daq.cli.serve import warm_up
from daq.store import make_engine
from service.main import create_app
from service.settings import Settings
from tests.test_service.factories import janssen_campaign


def _store(tmp_path) -> str:
    url = f"sqlite:///{tmp_path / 'silolab.db'}"
    engine = make_engine(url)
    with Session(engine) as session:
        janssen_campaign(session, masses_g=(10, 25, 50, 100, 150))
        session.commit()
    engine.dispose()
    return url


def _app(url: str):
    return create_app(Settings(db_url=url, poll_s=0.05))


@pytest.mark.slow
def test_after_the_warm_up_the_first_fits_are_served_from_the_cache(tmp_path):
    url = _store(tmp_path)
    warmed = _app(url)
    warm_up(warmed)
    started = warmed.state.computations.started
    with TestClient(warmed) as client:
        camp = client.get("/campaign").json()
        density = camp["suggested_density_g_cm3"]
        assert density is not None
        replies = [client.get(path) for path in ("/fits", f"/fits?density_g_cm3={density}",
                                                 f"/plots/ensemble.svg?density_g_cm3={density}")]
    assert [r.status_code for r in replies] == [200, 200, 200]
    assert warmed.state.computations.started == started  # nothing was computed for these GETs

    with TestClient(_app(url)) as cold:  # the same store, no warm-up: the same answer, computed now
        fresh = cold.get("/fits")
    assert fresh.status_code == 200
    assert replies[0].json()["fits"] == fresh.json()["fits"]


def test_a_warm_up_on_an_empty_store_leaves_a_server_that_answers(tmp_path):
    url = f"sqlite:///{tmp_path / 'empty.db'}"
    app = _app(url)
    assert warm_up(app) >= 0.0
    with TestClient(app) as client:
        assert client.get("/health").json()["status"] == "ok"
        assert client.get("/campaign").status_code == 200
