"""Noticing runs that land and telling subscribers: the store watcher and the SSE broadcaster.

``daq`` writes from another process, so the service polls a cheap fingerprint of the store
(``repository.fingerprint``) every ``poll_s``; a write through the REST API pokes the watcher so
that it looks at once.  On a change the cache starts a new generation, the hot keys are
recomputed, and then an ``update`` event goes to every ``/events`` subscriber.  Events are
numbered and the last few hundred kept, so that a stream that drops resumes with
``Last-Event-ID`` (``Broadcaster``).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import secrets
import threading
from collections import deque
from collections.abc import AsyncIterator, Callable
from typing import TypeVar

from .cache import AnalysisCache

log = logging.getLogger(__name__)

KEEPALIVE_S = 15.0
REPLAY_EVENTS = 256  # events kept for clients that resume with Last-Event-ID
_CLOSE = object()
T = TypeVar("T")


class Broadcaster:
    """Fan-out of events to SSE subscribers; a slow subscriber loses events, never blocks others.

    Every published event gets an SSE ``id``, ``<epoch>.<sequence>``: the epoch is drawn when
    the broadcaster is made (one per server start), the sequence counts from 1.  The last
    ``replay_size`` events stay in memory, so a client that reconnects with ``Last-Event-ID``
    gets what it missed.  When that cannot be told -- the id is older than the buffer, comes
    from an earlier server start, or is not one of ours -- the stream says so with one ``gap``
    event (``schemas_events.GapEvent``) instead of pretending nothing happened.
    """

    def __init__(self, queue_size: int = 64, replay_size: int = REPLAY_EVENTS) -> None:
        self._queues: set[asyncio.Queue] = set()
        self._queue_size = queue_size
        self.epoch = secrets.token_hex(4)
        self._seq = 0
        self._replay: deque[tuple[int, str, dict]] = deque(maxlen=replay_size)

    @property
    def subscribers(self) -> int:
        """Number of open event streams."""
        return len(self._queues)

    @property
    def last_id(self) -> str:
        """The SSE id of the latest event (``<epoch>.0`` before the first)."""
        return f"{self.epoch}.{self._seq}"

    def publish(self, event: str, data: dict) -> None:
        """Number ``event``, keep it for replay and queue it for every subscriber (dropped where a queue is full)."""
        self._seq += 1
        item = (self._seq, event, {"id": self.last_id, **data})
        self._replay.append(item)
        for queue in list(self._queues):
            with contextlib.suppress(asyncio.QueueFull):
                queue.put_nowait(item)

    def close(self) -> None:
        """Ask every stream to end (server shutdown)."""
        for queue in list(self._queues):
            with contextlib.suppress(asyncio.QueueFull):
                queue.put_nowait(_CLOSE)

    def missed(self, last_event_id: str) -> tuple[list[tuple[int, str, dict]], str | None]:
        """The buffered events after ``last_event_id``, or why what was missed cannot be replayed."""
        epoch, _, seq_text = last_event_id.strip().rpartition(".")
        if epoch != self.epoch or not seq_text.isdigit():
            why = ("it is not an event id of this server" if not epoch or not seq_text.isdigit()
                   else "the server restarted since (events are kept in memory only)")
            return [], f"cannot resume after event {last_event_id!r}: {why}"
        seq = int(seq_text)
        if seq > self._seq:
            return [], f"cannot resume after event {last_event_id!r}: the latest event is {self.last_id}"
        oldest = self._replay[0][0] if self._replay else self._seq + 1
        if seq + 1 < oldest:
            return [], (f"cannot resume after event {last_event_id!r}: events {seq + 1} to {oldest - 1} are no "
                        f"longer held (the server keeps the last {self._replay.maxlen})")
        return [item for item in self._replay if item[0] > seq], None

    async def stream(self, hello: dict, max_events: int | None = None,
                     last_event_id: str | None = None) -> AsyncIterator[str]:
        """Yield SSE frames: a ``hello`` with the current state, what was missed since ``last_event_id``, then
        events as they come."""
        queue: asyncio.Queue = asyncio.Queue(self._queue_size)
        # Subscribing and taking the replay happen in one step on the event loop (publish runs
        # there too): nothing published in between is lost or sent twice.
        self._queues.add(queue)
        backlog, gap = self.missed(last_event_id) if last_event_id else ([], None)
        try:
            # A fresh stream's hello carries the latest id, so that a drop right after it resumes
            # from here; a resumed one's carries none, which keeps the client's (SSE: an event
            # without an id leaves the last event id as it was) until the replay has come through.
            yield "retry: 2000\n" + _frame("hello", hello, None if last_event_id else self.last_id)
            sent = 1
            if gap is not None:
                backlog = [(self._seq, "gap", {"id": self.last_id, "generation": hello["generation"],
                                               "last_event_id": last_event_id, "reason": gap})]
            for _seq, event, data in backlog:
                if max_events is not None and sent >= max_events:
                    return
                yield _frame(event, data, data["id"])
                sent += 1
            while max_events is None or sent < max_events:
                try:
                    async with asyncio.timeout(KEEPALIVE_S):  # not wait_for: see StoreWatcher.run
                        item = await queue.get()
                except TimeoutError:
                    yield ": keep-alive\n\n"
                    continue
                if item is _CLOSE:
                    return
                _seq, event, data = item
                yield _frame(event, data, data["id"])
                sent += 1
        finally:
            self._queues.discard(queue)


def _frame(event: str, data: dict, event_id: str | None) -> str:
    head = f"id: {event_id}\n" if event_id is not None else ""
    return f"{head}event: {event}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"


class StoreWatcher:
    """Poll the store's fingerprint; on a change bump the cache generation and publish ``update``."""

    def __init__(self, cache: AnalysisCache, fingerprint: Callable[[], tuple], broadcaster: Broadcaster,
                 poll_s: float) -> None:
        self._cache = cache
        self._fingerprint = fingerprint
        self._broadcaster = broadcaster
        self._poll_s = poll_s
        self._last: tuple | None = None
        self._wake: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        # Cancelling run() does not stop a store read already handed to a worker thread; close()
        # waits for it under this lock, so the engine is never disposed under a live connection.
        self._store_lock = threading.Lock()
        self._closed = False

    def _read_store(self, read: Callable[[], T]) -> T | None:  # None once closed
        with self._store_lock:
            return None if self._closed else read()

    def close(self) -> None:
        """Wait for a store read in progress and refuse later ones (call before disposing the engine)."""
        with self._store_lock:
            self._closed = True

    async def run(self) -> None:
        """Watch until cancelled; errors reading the store are logged and retried."""
        self._loop, self._wake = asyncio.get_running_loop(), asyncio.Event()
        with self._store_lock:  # an app may be started again after a shutdown (tests, reloads)
            self._closed = False
        with contextlib.suppress(Exception):  # an unreadable store at start-up counts as a change later
            self._last = await asyncio.to_thread(self._read_store, self._fingerprint)
        failing: str | None = None  # why the last poll failed: logged once, not at every poll
        while True:
            # asyncio.timeout, not wait_for: on Python 3.11 a wait_for whose inner wait completes
            # (a poke) just as the task is cancelled (shutdown) swallows the cancellation, and this
            # loop then outlives the server: a shutdown that never ends, seen under pytest-xdist.
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(self._poll_s):
                    await self._wake.wait()
            self._wake.clear()
            try:
                await self.check()
            except Exception as exc:  # a locked or briefly unavailable database must not stop the watcher
                cause = getattr(exc, "orig", None) or exc  # a driver error's own line, without SQLAlchemy's SQL
                why = " ".join(str(cause).split())[:300] or type(cause).__name__
                if why != failing:
                    log.warning("could not read the run store (%s); retrying every %g s", why, self._poll_s)
                    log.debug("the store read that failed", exc_info=True)
                failing = why
            else:
                if failing is not None:
                    log.warning("the run store can be read again")
                failing = None

    async def check(self) -> bool:
        """Look at the store once; return True if it changed (and the update was published)."""
        current = await asyncio.to_thread(self._read_store, self._fingerprint)
        if current is None or current == self._last:
            return False
        self._last = current
        generation = self._cache.invalidate()
        refreshed = await asyncio.to_thread(self._read_store, self._cache.refresh_hot)
        self._broadcaster.publish("update", {"generation": self._cache.generation, "changed_in": generation,
                                             "refreshed": refreshed, "fingerprint": list(current)})
        return True

    def poke(self) -> None:
        """Ask for a check now (thread-safe: called after a REST write commits)."""
        if self._loop is not None and self._wake is not None:
            self._loop.call_soon_threadsafe(self._wake.set)
