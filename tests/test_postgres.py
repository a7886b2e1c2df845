"""Several rigs sharing one PostgreSQL database: daq writes, the service reads and accepts uploads.

Needs a real server: ``.ci/run`` starts one and sets SILOLAB_TEST_PG_URL (an admin URL such as
``postgresql+psycopg://postgres@127.0.0.1:54329/postgres``); each test gets a fresh database.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import uuid

import httpx
import pytest
from sqlalchemy import create_engine, func, select, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session

from daq.store import Run, make_engine
from tests.test_service.conftest import make_client

ADMIN_URL = os.environ.get("SILOLAB_TEST_PG_URL")
pytestmark = pytest.mark.skipif(not ADMIN_URL, reason="SILOLAB_TEST_PG_URL is not set (.ci/run starts a server)")


@pytest.fixture
def pg_url():
    name = f"silolab_{uuid.uuid4().hex[:12]}"
    admin = create_engine(ADMIN_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    yield make_url(ADMIN_URL).set(database=name).render_as_string(hide_password=False)
    with admin.connect() as conn:
        conn.execute(text(f'DROP DATABASE "{name}" WITH (FORCE)'))
    admin.dispose()


def _daq(*argv: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "daq", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def test_two_rigs_write_at_once_and_the_service_sees_both(pg_url):
    # two simulated rigs (different scenes, different rig names), acquiring at the same time
    procs = [_daq("run", "--sim", scene, "--rig", f"bench-{scene}", "--taps", "5", "--lower", "30um",
                  "--steps", "6", "--mass", "80g", "--db", pg_url, "--quiet") for scene in ("ideal", "paper")]
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    engine = make_engine(pg_url)
    with Session(engine) as s:
        runs = s.scalars(select(Run).order_by(Run.id)).all()
        assert sorted(r.status for r in runs) == ["completed", "completed"]
        assert len({r.rig_id for r in runs}) == 2
    engine.dispose()
    with make_client(pg_url, token="t0k") as client:
        listed = client.get("/runs").json()
        assert len(listed["runs"] if isinstance(listed, dict) else listed) == 2
        ens = client.get("/ensemble", params={"density_g_cm3": 1.56}).json()
        assert ens["n_runs_used"] + len(ens["skipped"]) == 2


def test_uploads_are_idempotent_on_postgres_too(pg_url):
    run = {"client_id": "pg-lab-0001", "mass_total_g": 50.0, "diameter_cm": 3.8, "phi_w_deg": 22.0,
           "steps": [{"density_g_cm3": 1.50, "mass_apparent_g": 34.0, "taps": 5, "lower_um": 30.0},
                     {"density_g_cm3": 1.55, "mass_apparent_g": 33.0, "taps": 5, "lower_um": 30.0}]}
    with make_client(pg_url, token="t0k") as client:
        auth = {"Authorization": "Bearer t0k"}
        assert client.post("/runs", json=run, headers=auth).status_code == 201
        assert client.post("/runs", json=run, headers=auth).status_code == 200
    engine = make_engine(pg_url)
    with Session(engine) as s:
        assert s.scalar(select(func.count()).select_from(Run)) == 1
    engine.dispose()


def test_uploads_commit_whole_and_identical_races_resolve_on_postgres_too(pg_url):
    from fastapi.testclient import TestClient
    from sqlalchemy import event

    from service.main import create_app
    from service.settings import Settings
    from tests.test_service.conftest import AUTH, TOKEN
    from tests.test_service.livesrv import serving
    from tests.test_service.test_write_path import _post_together, stored, upload

    app = create_app(Settings(db_url=pg_url, token=TOKEN, poll_s=0.05))

    def fault(_conn, _cursor, statement, *_args):
        if statement.lstrip().upper().startswith("INSERT INTO RUN_EVENTS"):
            raise RuntimeError("injected fault before INSERT INTO run_events")

    with TestClient(app, raise_server_exceptions=False) as client:
        event.listen(app.state.engine, "before_cursor_execute", fault)
        assert client.post("/runs", json=upload("pg-fault"), headers=AUTH).status_code == 500
        event.remove(app.state.engine, "before_cursor_execute", fault)
    assert stored(pg_url) == (0, 0, 0)
    # two servers on one database: the loser's INSERT hits the unique client_id, rolls back, retries -> 200
    apps = [create_app(Settings(db_url=pg_url, token=TOKEN, poll_s=0.05)) for _ in range(2)]
    with serving(apps[0]) as one, serving(apps[1]) as two:
        for k, base in enumerate((one, two)):
            assert httpx.post(f"{base}/runs", json=upload(f"warm-up-{k}"), headers=AUTH).status_code == 201
        for i in range(5):
            assert _post_together([one, two], [upload(f"pg-race-{i}"), upload(f"pg-race-{i}")]) == [200, 201]
    assert stored(pg_url) == (7, 14, 7)


def test_a_password_in_the_url_is_never_printed(pg_url, capsys):
    # The CI server trusts local connections, so any password is accepted: the URL's secret is ours.
    from daq.cli import main

    url = make_url(pg_url).set(password="hunter2-secret").render_as_string(hide_password=False)
    said = ""
    for argv in (["run", "--sim", "ideal", "--taps", "5", "--lower", "30um", "--steps", "2", "--no-raw-log"],
                 ["run", "--sim", "ideal", "--taps", "5", "--lower", "30um", "--steps", "2", "--no-raw-log", "--json"],
                 ["runs"], ["show", "1"], ["export", "1", "--format", "json"]):
        assert main([*argv, "--db", url]) == 0
        out, err = capsys.readouterr()
        said += out + err
    assert "hunter2-secret" not in said and ":***@" in said


def test_the_client_uploads_pages_and_reads_fits_on_postgres(pg_url):
    from service.client import Client, ServiceError
    from service.main import create_app
    from service.schemas.results import FitsRead
    from service.settings import Settings
    from tests.test_service.conftest import TOKEN
    from tests.test_service.livesrv import serving

    def fill(i: int) -> dict:
        m_t = 10.0 + 20.0 * (i % 7)
        me = 60.0 * (1.0 - math.exp(-m_t / 60.0)) + (i % 3 - 1)  # Janssen, M_inf = 60 g, spread -1, 0, +1 g
        return {"client_id": f"pg-client-{i:03d}", "mass_total_g": m_t, "diameter_cm": 3.8, "phi_w_deg": 22.0,
                "steps": [{"density_g_cm3": 1.50, "mass_apparent_g": me},
                          {"density_g_cm3": 1.58, "mass_apparent_g": me}]}

    app = create_app(Settings(db_url=pg_url, token=TOKEN, poll_s=0.05))
    with serving(app) as base, Client(base, token=TOKEN) as silolab:
        first = [silolab.upload(fill(i)).id for i in range(130)]
        again = [silolab.upload(fill(i)).id for i in range(130)]
        assert again == first
        assert [run.id for run in silolab.runs(page_size=60)] == sorted(first)
        fits = silolab.fits(density_g_cm3=1.54, models=["janssen"])
        assert isinstance(fits, FitsRead) and fits.fits[0].m_inf_g is not None
        assert abs(fits.fits[0].m_inf_g - 60.0) < 1.0
        with pytest.raises(ServiceError) as refused:
            silolab.fits(density_g_cm3=-1.0)
        assert refused.value.status == 422 and refused.value.field == "density_g_cm3"
    engine = make_engine(pg_url)
    with Session(engine) as s:
        assert s.scalar(select(func.count()).select_from(Run)) == 130
    engine.dispose()


def test_the_readme_lab_script_runs_against_daq_serve_on_postgres(pg_url, tmp_path):
    from tests.test_service.test_readme_lab_script import check_output, run_readme_script

    out, n_before = run_readme_script(pg_url, tmp_path)
    check_output(out, n_before)
