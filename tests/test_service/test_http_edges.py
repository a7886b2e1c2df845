"""The HTTP edge: security headers, declared statuses and shapes, 413 on chunked bodies, /health, timestamps."""

from __future__ import annotations

import base64
import hashlib
import re
from datetime import datetime

import httpx
import pytest
import schemathesis
from fastapi.testclient import TestClient
from sqlalchemy import text

from service.main import create_app
from service.settings import Settings
from tests.test_daq.test_store_safety import damage_table
from tests.test_service.conftest import AUTH, TOKEN
from tests.test_service.factories import janssen_campaign
from tests.test_service.livesrv import serving
from tests.test_service.test_fuzz_openapi import CHECKS

RUN = {"client_id": "edge-1", "mass_total_g": 50.0, "diameter_cm": 3.8,
       "steps": [{"density_g_cm3": 1.5, "mass_apparent_g": 30.0}],
       "started_at_utc": "2026-12-16T21:04:14+01:00"}


@pytest.mark.parametrize("path", ["/", "/fits?density_g_cm3=1.5", "/health", "/no-such-page", "/runs/99",
                                  "/openapi.json", "/docs"])
def test_security_headers_on_every_reply(client, path):
    r = client.get(path)
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["x-frame-options"] == "DENY"
    assert r.headers["referrer-policy"] == "no-referrer"
    assert "frame-ancestors 'none'" in r.headers["content-security-policy"]


def test_page_policy_allows_exactly_its_own_inline_code(client):
    r = client.get("/")
    policy = r.headers["content-security-policy"]
    (script,) = re.findall(r"<script>(.*?)</script>", r.text, re.S)
    digest = base64.b64encode(hashlib.sha256(script.encode()).digest()).decode()
    assert f"script-src 'sha256-{digest}';" in policy and "unsafe-inline" not in policy
    assert "style=" not in r.text  # inline style attributes would need 'unsafe-inline'
    assert client.get("/health").headers["content-security-policy"].startswith("default-src 'none'")


def test_timestamps_carry_a_utc_offset(client):
    run = client.post("/runs", json=RUN, headers=AUTH).json()
    for stamp in (run["started_at_utc"], run["events"][0]["at_utc"]):
        parsed = datetime.fromisoformat(stamp)
        assert parsed.utcoffset() is not None and parsed.utcoffset().total_seconds() == 0, stamp
    assert datetime.fromisoformat(run["started_at_utc"]).hour == 20  # 21:04+01:00 is 20:04Z
    listed = client.get("/runs").json()["runs"][0]["started_at_utc"]
    assert datetime.fromisoformat(listed).utcoffset() is not None


def test_health_names_the_kind_not_the_path_and_503_when_unreadable(db_url, store, client):
    r = client.get("/health")
    assert r.status_code == 200 and r.json()["database"] == {"kind": "sqlite", "ok": True}
    assert "silolab.db" not in r.text and r.json()["cache"]["max_bytes"] == Settings().cache_bytes
    store.execute(text("DROP TABLE steps"))  # a real fault in the real file
    store.commit()
    r = client.get("/health")
    assert r.status_code == 503 and r.json()["status"] == "unavailable"
    assert r.json()["database"] == {"kind": "sqlite", "ok": False}


def test_chunked_oversize_body_is_413_and_stores_nothing(db_url):
    app = create_app(Settings(db_url=db_url, token=TOKEN, max_body_bytes=4096))
    with serving(app) as base:
        def body():  # no Content-Length: httpx sends it chunked
            yield b'{"client_id": "big", "steps": ['
            for _ in range(400):
                yield b'{"density_g_cm3": 1.5, "mass_apparent_g": 30.0},'
            yield b'{"density_g_cm3": 1.5, "mass_apparent_g": 30.0}], "mass_total_g": 50, "diameter_cm": 3.8}'

        r = httpx.post(f"{base}/runs", content=body(), headers={**AUTH, "Content-Type": "application/json"},
                       timeout=30)
        assert r.status_code == 413 and "4096 bytes" in r.json()["detail"]
        assert r.headers["x-frame-options"] == "DENY"
        assert httpx.get(f"{base}/runs", timeout=30).json()["total"] == 0
        small = httpx.post(f"{base}/runs", content=iter([b'{"client_id": "s", "mass_total_g": 50, ',
                                                           b'"diameter_cm": 3.8, "steps": [{"density_g_cm3": 1.5,',
                                                           b' "mass_apparent_g": 30.0}]}']),
                           headers={**AUTH, "Content-Type": "application/json"}, timeout=30)
        assert small.status_code == 201, small.text  # a chunked body under the limit goes through


@pytest.fixture(scope="module")
def schema(tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('edges') / 'silolab.db'}"
    return schemathesis.openapi.from_asgi("/openapi.json", create_app(Settings(db_url=url, token=TOKEN,
                                                                               max_body_bytes=2048)))


@pytest.mark.parametrize(("label", "kwargs", "status"), [
    ("POST /runs", {"body": RUN}, 401),
    ("POST /runs", {"body": RUN, "headers": {"Authorization": "Bearer wrong"}}, 401),
    ("POST /runs", {"body": {**RUN, "steps": RUN["steps"] * 100}, "headers": AUTH}, 413),
    ("POST /runs", {"body": {**RUN, "mass_total_g": -1}, "headers": AUTH}, 422),
    ("GET /fits", {"query": {"density_g_cm3": 1.5, "models": "magic"}}, 422),
    ("GET /fits", {"query": {}}, 422),  # no data to choose rho*
    ("GET /runs/{run_id}", {"path_parameters": {"run_id": 424242}}, 404),
    ("POST /session", {"headers": {"Authorization": "Bearer wrong"}}, 401),
], ids=["no-token", "wrong-token", "too-large", "bad-body", "bad-model", "no-data", "no-run", "bad-session"])
def test_error_replies_match_what_the_schema_declares(schema, label, kwargs, status):
    case = schema.find_operation_by_label(label).Case(**kwargs)
    r = case.call()
    assert r.status_code == status, r.text
    case.validate_response(r, checks=CHECKS)


def test_writes_refused_without_a_configured_token_match_the_schema(db_url):
    spec = schemathesis.openapi.from_asgi("/openapi.json", create_app(Settings(db_url=db_url)))
    case = spec.find_operation_by_label("POST /runs").Case(body=RUN, headers=AUTH)
    r = case.call()
    assert r.status_code == 403
    case.validate_response(r, checks=CHECKS)


def test_409_and_304_match_the_schema(db_url, store):
    janssen_campaign(store, masses_g=(10, 25, 50))
    store.commit()
    spec = schemathesis.openapi.from_asgi("/openapi.json", create_app(Settings(db_url=db_url, token=TOKEN)))
    post = spec.find_operation_by_label("POST /runs")
    assert post.Case(body=RUN, headers=AUTH).call().status_code == 201
    case = post.Case(body={**RUN, "mass_total_g": 51.0}, headers=AUTH)
    r = case.call()
    assert r.status_code == 409
    case.validate_response(r, checks=CHECKS)
    fits = spec.find_operation_by_label("GET /fits")
    etag = fits.Case(query={"density_g_cm3": 1.53}).call().headers["etag"][0]
    case = fits.Case(query={"density_g_cm3": 1.53})
    r = case.call(headers={"If-None-Match": etag})
    assert r.status_code == 304
    case.validate_response(r, checks=CHECKS)


def test_a_store_damaged_where_a_query_reads_gets_503_in_one_line_not_500(db_url, store, tmp_path, caplog):
    janssen_campaign(store, masses_g=(10, 40))
    store.commit()
    store.get_bind().dispose()
    damage_table(tmp_path / "silolab.db", "steps")
    with TestClient(create_app(Settings(db_url=db_url, token=TOKEN)), raise_server_exceptions=False) as client:
        r = client.get("/runs/1")
        assert r.status_code == 503, r.text
        assert "the run store is damaged" in r.json()["detail"] and "\n" not in r.json()["detail"]
        assert "silolab.db" not in r.text  # the log names the file; a client is not told where it is
        assert client.get("/health").status_code == 503
    assert not [rec for rec in caplog.records if rec.exc_info], "a traceback was logged"
