"""The client's parts without I/O: the SSE parser, query encoding, error mapping, Retry-After.

Expected values are written from the specifications (WHATWG's event-stream format, RFC 9110's
Retry-After, FastAPI's error shape), not from the code under test.
"""

from __future__ import annotations

import email.utils
import json

import pytest

from service.client.core import Core, Dropped, Reply, Send, Sleep, encode_query, retry_after_s
from service.client.errors import error_from_reply, field_name
from service.client.sse import SseParser
from service.schemas import Health

STREAM = (b"retry: 2000\nid: ab.0\nevent: hello\ndata: {\"generation\":1}\n\n"
          b": keep-alive\n\n"
          b"id: ab.1\r\nevent: update\r\ndata: first line\r\ndata: second\r\n\r\n"
          b"data: no name, no id\n\n")


@pytest.mark.parametrize("size", [1, 2, 3, 7, len(STREAM)])
def test_the_sse_parser_gives_the_same_events_however_the_bytes_are_split(size):
    parser = SseParser()
    events = []
    for i in range(0, len(STREAM), size):
        events += parser.feed(STREAM[i:i + size])
    assert [(e.event, e.data, e.id) for e in events] == [
        ("hello", '{"generation":1}', "ab.0"), ("update", "first line\nsecond", "ab.1"),
        ("message", "no name, no id", None)]
    assert parser.last_event_id == "ab.1"  # an event without an id keeps the last one
    assert parser.retry_s == 2.0


def test_an_event_is_not_given_before_its_blank_line():
    parser = SseParser()
    assert parser.feed(b"event: update\ndata: x\n") == []
    assert [e.data for e in parser.feed(b"\n")] == ["x"]


def test_selection_keywords_become_the_rest_query():
    assert encode_query({"models": ["janssen", "osl"], "mass_total_g": [30.0, 90.0], "density_g_cm3": 1.56,
                         "include_unrelaxed": True, "phi_w_deg": None, "rig": "bench1"}) == (
        ("density_g_cm3", "1.56"), ("include_unrelaxed", "true"), ("mass_total_g", "30.0"),
        ("mass_total_g", "90.0"), ("models", "janssen,osl"), ("rig", "bench1"))


def test_fastapi_locations_become_field_names():
    assert field_name(["body", "steps", 0, "mass_apparent_g"]) == "steps[0].mass_apparent_g"
    assert field_name(["query", "density_g_cm3"]) == "density_g_cm3"
    assert field_name([]) is None


def test_an_error_reply_keeps_the_servers_words_and_fields():
    body = {"detail": [{"loc": ["query", "density_g_cm3"], "msg": "Input should be less than or equal to 30",
                        "type": "less_than_equal", "input": "50"},
                       {"loc": [], "msg": "no data", "type": "analysis_input"}]}
    error = error_from_reply("GET", "/fits", 422, {}, json.dumps(body).encode())
    assert error.status == 422 and error.field == "density_g_cm3" and len(error.errors) == 2
    assert error.message == "density_g_cm3: Input should be less than or equal to 30; no data"
    assert str(error) == f"GET /fits: HTTP 422: {error.message}"
    plain = error_from_reply("POST", "/runs", 409, {}, b'{"detail": "client_id x is already used"}')
    assert plain.message == "client_id x is already used" and plain.field is None
    assert error_from_reply("GET", "/", 502, {}, b"<html>Bad Gateway</html>").message == "<html>Bad Gateway</html>"


def test_retry_after_in_seconds_or_as_a_date():
    assert retry_after_s({"retry-after": "3"}) == 3.0
    assert retry_after_s({"retry-after": email.utils.formatdate(1000.0 + 5.0, usegmt=True)}, now_s=1000.0) == 5.0
    assert retry_after_s({}) is None and retry_after_s({"retry-after": "soon"}) is None


HEALTH = json.dumps({"status": "ok", "version": "0", "database": {"kind": "sqlite", "ok": True},
                     "cache": {"entries": 0, "bytes": 0, "max_bytes": 1}, "generation": 1, "n_runs": 0,
                     "writes_enabled": True, "models": []}).encode()


def test_a_503_is_waited_out_as_told_then_given_up_and_a_drop_is_retried():
    core = Core(retries=2, max_retry_after_s=10.0, reconnect_limit=0)
    plan = core.health()
    assert plan.send(None) == Send("GET", "/health")
    assert plan.send(Reply(503, {"retry-after": "4"}, b'{"detail": "busy"}')) == Sleep(4.0)
    assert plan.send(None) == Send("GET", "/health")
    assert isinstance(plan.send(Dropped("ConnectError")), Sleep)
    assert plan.send(None) == Send("GET", "/health")
    with pytest.raises(Exception) as spent:
        plan.send(Reply(503, {"retry-after": "4"}, b'{"detail": "busy"}'))
    assert getattr(spent.value, "status", None) == 503 and core.retried == 1 and core.reconnected == 1
    too_long = Core(retries=5, max_retry_after_s=10.0, reconnect_limit=0).health()
    too_long.send(None)
    with pytest.raises(Exception) as refused:
        too_long.send(Reply(503, {"retry-after": "60"}, b'{"detail": "busy"}'))
    assert getattr(refused.value, "retry_after_s", None) == 60.0


def test_a_304_returns_the_object_of_the_first_reply():
    core = Core(retries=0, max_retry_after_s=0.0, reconnect_limit=0)
    plan = core.health()
    plan.send(None)
    with pytest.raises(StopIteration) as first:
        plan.send(Reply(200, {"etag": '"v1"'}, HEALTH))
    again = core.health()
    assert again.send(None) == Send("GET", "/health", headers=(("If-None-Match", '"v1"'),))
    with pytest.raises(StopIteration) as second:
        again.send(Reply(304, {"etag": '"v1"'}, b""))
    assert isinstance(first.value.value, Health) and second.value.value is first.value.value


def test_watch_resumes_from_the_last_id_it_handed_over_and_gives_up_after_the_limit():
    from service.client.core import Close, Emit, Open, Read
    from service.client.errors import ServiceUnreachable
    from service.schemas.events import UpdateEvent

    core = Core(retries=0, max_retry_after_s=10.0, reconnect_limit=2)
    plan = core.watch()
    opened = plan.send(None)
    assert isinstance(opened, Open) and "Last-Event-ID" not in dict(opened.send.headers)
    assert plan.send(Reply(200, {}, b"")) == Read()
    update = {"id": "ab.1", "generation": 2, "changed_in": 1, "refreshed": 0, "fingerprint": [1, 1, 0, 2, 2, 1, 1]}
    emitted = plan.send(b"retry: 500\nid: ab.0\nevent: hello\ndata: {\"generation\":1}\n\n"
                        b"id: ab.1\nevent: update\ndata: " + json.dumps(update).encode() + b"\n\n")
    assert isinstance(emitted, Emit) and emitted.value == UpdateEvent.model_validate(update)
    assert plan.send(None) == Read()
    assert plan.send(Dropped("RemoteProtocolError: peer closed")) == Close()
    assert plan.send(None) == Sleep(0.5)  # the server's retry, not the default
    again = plan.send(None)
    assert isinstance(again, Open) and dict(again.send.headers)["Last-Event-ID"] == "ab.1"
    assert plan.send(Reply(503, {"retry-after": "3"}, b'{"detail": "busy"}')) == Sleep(3.0)
    assert isinstance(plan.send(None), Open)  # the drop and the 503: two failures in a row, within the limit
    with pytest.raises(ServiceUnreachable, match="could not be resumed 2 times in a row .last: ConnectError"):
        plan.send(Dropped("ConnectError: refused"))  # the third
    assert core.reconnected == 2
