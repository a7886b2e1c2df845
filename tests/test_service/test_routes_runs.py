"""Runs over REST on a real SQLite file: upload (idempotent), list, read, exclude, auth, limits."""

from __future__ import annotations

import copy

import pytest
from sqlalchemy import select

from daq.store import Run, RunEvent, make_engine
from tests.test_service.conftest import AUTH, make_client
from tests.test_service.factories import add_run

RUN = {
    "client_id": "lab-script-0001",
    "mass_total_g": 50.0,
    "diameter_cm": 3.8,
    "phi_w_deg": 22.0,
    "steps": [
        {"density_g_cm3": 1.50, "mass_apparent_g": 34.0, "taps": 5, "lower_um": 30.0},
        {"density_g_cm3": 1.55, "mass_apparent_g": 33.0, "taps": 5, "lower_um": 30.0},
    ],
}


def test_post_run_stores_it_with_documented_defaults(client):
    r = client.post("/runs", json=RUN, headers=AUTH)
    assert r.status_code == 201, r.text
    run = r.json()
    assert run["source"] == "api" and run["status"] == "completed" and run["n_steps"] == 2
    first, second = run["steps"]
    assert [first["taps_total"], second["taps_total"]] == [5, 10]  # running sum of taps
    assert [first["plate_position_um"], second["plate_position_um"]] == [-30.0, -60.0]
    # height from M_t = rho pi R^2 H: 50 g / (1.5 g/cm3 * pi 1.9^2 cm2) = 2.9391 cm
    assert first["height_mm"] == pytest.approx(29.391, abs=1e-3)
    assert [e["kind"] for e in run["events"]] == ["status"]


def test_post_same_run_twice_is_idempotent(client):
    first = client.post("/runs", json=RUN, headers=AUTH)
    again = client.post("/runs", json=RUN, headers=AUTH)
    assert (first.status_code, again.status_code) == (201, 200)
    assert again.json()["id"] == first.json()["id"]
    # the 201 is built from what was written, the 200 and the GET read it back: all three agree
    assert first.json() == again.json() == client.get(f"/runs/{first.json()['id']}").json()
    assert client.get("/runs").json()["total"] == 1


def test_post_different_run_under_used_client_id_conflicts(client):
    client.post("/runs", json=RUN, headers=AUTH)
    other = copy.deepcopy(RUN)
    other["mass_total_g"] = 51.0
    r = client.post("/runs", json=other, headers=AUTH)
    assert r.status_code == 409
    assert "lab-script-0001" in r.json()["detail"] and "different content" in r.json()["detail"]


@pytest.mark.parametrize(("field", "value", "where"), [
    ("mass_total_g", -5.0, ["body", "mass_total_g"]),
    ("diameter_cm", 0.0, ["body", "diameter_cm"]),
    ("steps", [], ["body", "steps"]),
    ("colour", "blue", ["body", "colour"]),
    ("client_id", "has space", ["body", "client_id"]),
], ids=["negative-mass", "zero-diameter", "no-steps", "unknown-field", "bad-client-id"])
def test_bad_run_body_is_422_naming_the_field(client, field, value, where):
    body = {**RUN, field: value}
    r = client.post("/runs", json=body, headers=AUTH)
    assert r.status_code == 422
    assert where in [e["loc"] for e in r.json()["detail"]]
    assert client.get("/runs").json()["total"] == 0  # never half a record


def test_bad_step_is_422_with_its_index(client):
    body = copy.deepcopy(RUN)
    body["steps"][1]["density_g_cm3"] = -1.0
    r = client.post("/runs", json=body, headers=AUTH)
    assert r.status_code == 422
    err = r.json()["detail"][0]
    assert err["loc"] == ["body", "steps", 1, "density_g_cm3"] and err["type"] == "greater_than_equal"
    assert err["msg"] == "density_g_cm3=-1.0 is outside [0.01, 30] g/cm3"  # the record's words (daq.store.record)


def test_writes_need_the_token(client):
    assert client.post("/runs", json=RUN).status_code == 401
    r = client.post("/runs", json=RUN, headers={"Authorization": "Bearer wrong"})
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    assert client.get("/runs").json()["total"] == 0


def test_writes_refused_when_no_token_is_configured(db_url):
    with make_client(db_url) as c:
        r = c.post("/runs", json=RUN, headers=AUTH)
        assert r.status_code == 403
        assert "SILOLAB_TOKEN" in r.json()["detail"]
        assert c.get("/runs").status_code == 200  # reads stay open


def test_reads_can_be_closed(db_url):
    with make_client(db_url, token="t", open_reads=False) as c:
        assert c.get("/runs").status_code == 401
        assert c.get("/runs", headers={"Authorization": "Bearer t"}).status_code == 200
        assert c.get("/health").status_code == 200  # liveness stays open


def test_oversized_body_is_413_and_stores_nothing(db_url):
    with make_client(db_url, token="t", max_body_bytes=2000) as c:
        body = copy.deepcopy(RUN)
        body["note"] = "x" * 1900
        r = c.post("/runs", json=body, headers={"Authorization": "Bearer t"})
        assert r.status_code == 413 and "2000 bytes" in r.json()["detail"]
        assert c.get("/runs").json()["total"] == 0


def test_unknown_run_is_404(client):
    assert client.get("/runs/999").status_code == 404
    assert client.get("/runs/999").json()["detail"] == "run 999 not found"
    assert client.post("/runs/999/exclude", json={"reason": "x"}, headers=AUTH).status_code == 404


def test_exclude_keeps_the_run_and_records_the_reason(client, db_url, store):
    run_id = add_run(store, mass_total_g=50.0, densities=[1.5, 1.6], masses=[30.0, 31.0]).id
    store.commit()
    r = client.post(f"/runs/{run_id}/exclude", json={"reason": "bead spill"}, headers=AUTH)
    assert r.status_code == 200
    assert r.json()["excluded"] is True and r.json()["exclusion_reason"] == "bead spill"
    back = client.post(f"/runs/{run_id}/include", json={"reason": "spill was outside the tube"}, headers=AUTH)
    assert back.json()["excluded"] is False
    engine = make_engine(db_url)
    with engine.connect() as conn:  # read the file directly: nothing deleted, both events appended
        kinds = conn.execute(select(RunEvent.kind).where(RunEvent.run_id == run_id).order_by(RunEvent.id)).scalars()
        assert list(kinds) == ["status", "excluded", "included"]
        assert conn.execute(select(Run.id).where(Run.id == run_id)).scalar() == run_id
    engine.dispose()


def test_a_blank_exclusion_reason_is_refused_and_nothing_is_recorded(client, db_url, store):
    run_id = add_run(store, mass_total_g=50.0, densities=[1.5, 1.6], masses=[30.0, 31.0]).id
    store.commit()
    r = client.post(f"/runs/{run_id}/exclude", json={"reason": "   "}, headers=AUTH)
    assert r.status_code == 422 and "reason" in str(r.json()["detail"])
    r = client.post(f"/runs/{run_id}/exclude", json={"reason": "  bead spill \n"}, headers=AUTH)
    assert r.json()["exclusion_reason"] == "bead spill"  # stored as the CLI stores it, stripped
    engine = make_engine(db_url)
    with engine.connect() as conn:
        kinds = conn.execute(select(RunEvent.kind).where(RunEvent.run_id == run_id).order_by(RunEvent.id)).scalars()
        assert list(kinds) == ["status", "excluded"]
    engine.dispose()


def test_list_runs_filters_and_pages(client, store):
    for m in (10.0, 20.0, 30.0):
        add_run(store, mass_total_g=m, densities=[1.5, 1.6], masses=[m * 0.9, m * 0.8])
    store.commit()
    client.post("/runs/2/exclude", json={"reason": "test"}, headers=AUTH)
    page = client.get("/runs", params={"limit": 2, "offset": 1}).json()
    assert page["total"] == 3 and [r["id"] for r in page["runs"]] == [2, 3]
    assert [r["id"] for r in client.get("/runs", params={"excluded": True}).json()["runs"]] == [2]
    assert page["runs"][0]["density_min_g_cm3"] == 1.5 and page["runs"][0]["n_steps"] == 2
