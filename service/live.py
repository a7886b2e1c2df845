"""Noticing runs that land and telling subscribers: the store watcher and the SSE broadcaster.

``daq`` writes from another process, so the service polls a cheap fingerprint of the store
(``repository.fingerprint``) every ``poll_s``; a write through the REST API pokes the watcher so
that it looks at once.  On a change the cache starts a new generation, the hot keys are
recomputed, and then an ``update`` event goes to every ``/events`` subscriber.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import threading
from collections.abc import AsyncIterator, Callable
from typing import TypeVar

from .cache import AnalysisCache

log = logging.getLogger(__name__)

KEEPALIVE_S = 15.0
_CLOSE = object()
T = TypeVar("T")


class Broadcaster:
    """Fan-out of events to SSE subscribers; a slow subscriber loses events, never blocks others."""

    def __init__(self, queue_size: int = 64) -> None:
        self._queues: set[asyncio.Queue] = set()
        self._queue_size = queue_size

    @property
    def subscribers(self) -> int:
        """Number of open event streams."""
        return len(self._queues)

    def publish(self, event: str, data: dict) -> None:
        """Queue ``event`` with ``data`` for every subscriber (dropped for one whose queue is full)."""
        for queue in list(self._queues):
            with contextlib.suppress(asyncio.QueueFull):
                queue.put_nowait((event, data))

    def close(self) -> None:
        """Ask every stream to end (server shutdown)."""
        for queue in list(self._queues):
            with contextlib.suppress(asyncio.QueueFull):
                queue.put_nowait(_CLOSE)

    async def stream(self, hello: dict, max_events: int | None = None) -> AsyncIterator[str]:
        """Yield SSE frames: a ``hello`` with the current state, then events as they come."""
        queue: asyncio.Queue = asyncio.Queue(self._queue_size)
        self._queues.add(queue)
        try:
            yield "retry: 2000\n" + _frame("hello", hello)
            sent = 1
            while max_events is None or sent < max_events:
                try:
                    item = await asyncio.wait_for(queue.get(), KEEPALIVE_S)
                except TimeoutError:
                    yield ": keep-alive\n\n"
                    continue
                if item is _CLOSE:
                    return
                yield _frame(*item)
                sent += 1
        finally:
            self._queues.discard(queue)


def _frame(event: str, data: dict) -> str:
    return f"event: {event}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"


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
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wake.wait(), self._poll_s)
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
