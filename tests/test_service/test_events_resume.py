"""SSE ids and resumption: every frame but a resumed hello has an ``id:``, and ``Last-Event-ID`` gets what was missed
(or one ``gap`` event saying why it cannot be told)."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest

from service.live import Broadcaster
from service.schemas.events import GapEvent, UpdateEvent
from tests.test_service.conftest import AUTH, TOKEN, make_client


def run_payload(client_id: str) -> dict:
    return {"client_id": client_id, "mass_total_g": 40.0, "diameter_cm": 3.8,
            "steps": [{"density_g_cm3": 1.50, "mass_apparent_g": 30.0},
                      {"density_g_cm3": 1.58, "mass_apparent_g": 29.0}]}


def wait_until(condition, what: str) -> None:
    deadline = time.monotonic() + 60.0  # a guard against hanging, not a speed requirement
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up waiting for {what}")
        time.sleep(0.02)


def _frames(lines: Iterator[str], count: int) -> list[dict[str, str]]:
    frames, frame = [], {}
    for line in lines:
        if not line:
            if "event" in frame:
                frames.append(frame)
                if len(frames) == count:
                    return frames
            frame = {}
        elif not line.startswith(":"):
            name, _, value = line.partition(": ")
            frame[name] = value
    return frames


def test_the_stream_replays_after_last_event_id_or_says_why_it_cannot(db_url):
    broadcaster = Broadcaster(replay_size=3)
    for generation in range(1, 6):
        broadcaster.publish("update", {"generation": generation})
    epoch = broadcaster.epoch
    assert broadcaster.last_id == f"{epoch}.5"
    replay, why = broadcaster.missed(f"{epoch}.3")
    assert [seq for seq, _, _ in replay] == [4, 5] and why is None
    assert broadcaster.missed(f"{epoch}.5") == ([], None)
    for stale, reason in ((f"{epoch}.1", "events 2 to 2 are no longer held"),
                          ("0000.3", "the server restarted"), ("garbage", "not an event id"),
                          (f"{epoch}.9", "the latest event is")):
        replay, why = broadcaster.missed(stale)
        assert replay == [] and why is not None and reason in why, (stale, why)


@pytest.mark.slow
def test_frames_carry_ids_and_a_reconnection_gets_what_it_missed(db_url, store):
    store.commit()
    with make_client(db_url, token=TOKEN) as client:
        broadcaster = client.app.state.broadcaster  # type: ignore[attr-defined]
        with client.stream("GET", "/events", params={"max_events": 2}) as stream:
            lines = stream.iter_lines()
            (hello,) = _frames(lines, 1)
            client.post("/runs", json=run_payload("sse-1"), headers=AUTH)
            (update,) = _frames(lines, 1)
        assert hello["id"] == f"{broadcaster.epoch}.0" and update["id"] == f"{broadcaster.epoch}.1"
        client.post("/runs", json=run_payload("sse-2"), headers=AUTH)
        wait_until(lambda: broadcaster.last_id.endswith(".2"), "the second update")
        with client.stream("GET", "/events", params={"max_events": 2},
                           headers={"Last-Event-ID": update["id"]}) as stream:
            hello, missed = _frames(stream.iter_lines(), 2)
        assert "id" not in hello  # a resumed stream keeps the client's position until the replay
        assert missed["event"] == "update" and missed["id"] == f"{broadcaster.epoch}.2"
        UpdateEvent.model_validate_json(missed["data"])
        with client.stream("GET", "/events", params={"max_events": 2},
                           headers={"Last-Event-ID": "f00d.1"}) as stream:
            _, gap = _frames(stream.iter_lines(), 2)
        told = GapEvent.model_validate_json(gap["data"])
        assert gap["event"] == "gap" and told.last_event_id == "f00d.1" and "restarted" in told.reason
        assert gap["id"] == told.id == broadcaster.last_id
