"""Closed reads (SILOLAB_OPEN_READS=0): the token, or the read-session cookie POST /session sets."""

from __future__ import annotations

import json

import pytest

from service.http import auth
from service.settings import Settings
from tests.test_service.conftest import AUTH, TOKEN, make_client
from tests.test_service.factories import janssen_campaign

FITS = "/fits?density_g_cm3=1.53&models=janssen"


@pytest.fixture
def closed(db_url, store):
    janssen_campaign(store, masses_g=(10, 25, 50))
    store.commit()
    with make_client(db_url, token=TOKEN, open_reads=False) as c:
        yield c


def test_session_cookie_opens_reads_and_the_event_stream(closed):
    assert closed.get(FITS).status_code == 401
    r = closed.post("/session", headers=AUTH)
    assert r.status_code == 200 and r.json()["cookie"] == auth.COOKIE
    cookie = r.headers["set-cookie"].lower()
    assert "httponly" in cookie and "samesite=strict" in cookie and "path=/" in cookie
    assert f"max-age={Settings().session_s}" in cookie
    assert closed.get(FITS).status_code == 200  # the client now sends the cookie, no header
    assert closed.get(FITS).status_code == 200  # ... also through the cached-reply bypass
    with closed.stream("GET", "/events", params={"max_events": 1}) as stream:
        assert stream.status_code == 200
        lines = [line for line in stream.iter_lines() if line.startswith("data: ")]
        assert "generation" in json.loads(lines[0][6:])


def test_the_cookie_does_not_authorise_writes(closed):
    closed.post("/session", headers=AUTH)
    r = closed.post("/runs/1/exclude", json={"reason": "cookie only"})
    assert r.status_code == 401  # writes need the bearer header: a cookie cannot be used for CSRF


@pytest.mark.parametrize("token", ["wrong", ""])
def test_a_wrong_token_gets_no_session(closed, token):
    r = closed.post("/session", headers={"Authorization": f"Bearer {token}"})
    assert r.status_code == 401 and "set-cookie" not in r.headers


def test_forged_expired_and_foreign_cookies_are_refused(db_url, closed):
    settings = Settings(db_url=db_url, token=TOKEN, open_reads=False)
    good, expires = auth.make_session(settings)
    expired, _ = auth.make_session(settings, now_s=expires - 2 * settings.session_s)
    foreign, _ = auth.make_session(Settings(db_url=db_url, token="another-token", open_reads=False))
    later = f"{expires + 3600}.{good.partition('.')[2]}"  # pushing the expiry breaks the signature
    for value in (expired, foreign, later, "garbage", ""):
        closed.cookies.set(auth.COOKIE, value)
        assert closed.get(FITS).status_code == 401, value
    closed.cookies.set(auth.COOKIE, good)
    assert closed.get(FITS).status_code == 200


def test_logout_clears_the_cookie(closed):
    closed.post("/session", headers=AUTH)
    r = closed.delete("/session")
    assert r.status_code == 204 and "max-age=0" in r.headers["set-cookie"].lower()
    assert closed.get(FITS).status_code == 401


def test_the_page_is_served_to_ask_for_the_token(closed):
    r = closed.get("/")
    assert r.status_code == 200 and 'id="login"' in r.text  # static HTML, no data: the data need the session
