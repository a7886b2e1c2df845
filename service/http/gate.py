"""Blocking work run off the event loop: a few at a time, a short bounded queue, one flight per key.

Why: a burst of 220 ``GET /runs`` at once (``benchmarks/bench_reads.py``) stalled for 90-150 s
and 168 of them failed with SQLAlchemy's pool timeout.  Each sync route took a thread-pool
worker, then a pooled connection, and gave the connection back in the session dependency's
teardown -- which needs a worker again.  Forty workers blocked on a pool of fifteen
connections whose holders queued for a worker; the pool's 30 s timeout broke the knot.  Cache
misses had the same shape: every miss held a worker while it waited for the one computation
lock, so 220 distinct queries queued for over a minute and starved every other sync route.

A ``Gate`` admits work on the event loop, where waiting costs no thread and no connection:

* at most ``slots`` run at once (each in a worker thread, holding a connection only inside
  that one call);
* at most ``max_waiting`` wait for a slot, and none when it would wait longer than
  ``max_wait_s`` (estimated from the recent seconds per finished call); past either
  bound a request is refused at once with ``Busy`` (503 and ``Retry-After``) instead of
  queueing without end;
* work with a ``key`` runs once however many requests ask for it meanwhile: later callers
  await the running task (*single flight*) and count against no bound.  The work runs as its
  own task, so a caller that goes away cancels nothing the others wait for.

The state lives on the event loop (no locks): every method but the work itself runs there.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable, Hashable
from typing import Any, TypeVar

from fastapi.concurrency import run_in_threadpool

from ..errors import ServiceError

T = TypeVar("T")
_MEAN_WEIGHT = 0.2  # exponential moving average of durations: the last ~5 pieces of work dominate


class Busy(ServiceError):
    """Too much work is waiting: refused now (503) with the seconds after which to retry."""

    status_code = 503

    def __init__(self, what: str, waiting: int, retry_after_s: int) -> None:
        super().__init__(f"the server is busy: {waiting} {what} are already under way or waiting; "
                         f"retry in {retry_after_s} s")
        self.retry_after_s = retry_after_s


class Gate:
    """Bounded, single-flight execution of blocking calls in worker threads.

    Parameters
    ----------
    what
        Names the work in the 503 message ("computations", "database reads").
    slots
        How many calls run at once.
    max_waiting
        How many admitted calls may wait for a slot (0: none; a call is refused unless a slot is free).
    max_wait_s
        A call is refused when the estimated time until it starts exceeds this (s); None: no such
        bound.  Worth it only for work that takes long enough to be measured well: for
        millisecond reads the first calls of a burst (slowed by the burst's own arrival)
        overestimate the queue several times over.
    """

    def __init__(self, what: str, *, slots: int, max_waiting: int, max_wait_s: float | None) -> None:
        if slots < 1 or max_waiting < 0 or (max_wait_s is not None and max_wait_s <= 0):
            raise ValueError(f"gate {what!r}: slots={slots} must be >= 1, max_waiting={max_waiting} >= 0, "
                             f"max_wait_s={max_wait_s} > 0 s")
        self.what, self.slots, self.max_waiting, self.max_wait_s = what, slots, max_waiting, max_wait_s
        self._loop: asyncio.AbstractEventLoop | None = None
        # Seconds per finished call, recent average.  While every slot stays busy it is the time
        # between two completions (on 2 cores, calls sharing the GIL run slower together, so
        # duration / slots would mislead); otherwise a call's duration / slots.
        self._per_call_s: float | None = None
        self._last_done = 0.0
        self._saturated = False  # every slot was busy right after the last completion
        self._reset()
        self.started = 0  # calls run (a joined caller starts none)
        self.joined = 0  # callers served by a call already running or waiting for the same key
        self.refused = 0  # callers answered with Busy

    def _reset(self) -> None:
        # An app restarted on a new event loop (TestClient does) must not reuse the old loop's primitives.
        self._slots = asyncio.Semaphore(self.slots)
        self._inflight: dict[Hashable, asyncio.Task] = {}
        self.waiting = 0
        self.running = 0

    def stats(self) -> dict[str, int]:
        """Return the counters: calls running and waiting now, and started, joined, refused so far."""
        return {"running": self.running, "waiting": self.waiting, "started": self.started,
                "joined": self.joined, "refused": self.refused}

    def queue_s(self) -> float:
        """Return the estimated time until a call admitted now would start (s; 0 before any call finished)."""
        if self.waiting + self.running < self.slots:
            return 0.0
        return (self.waiting + 1) * (self._per_call_s or 0.0)  # it starts at the (waiting + 1)th completion

    async def run(self, fn: Callable[[], T], key: Hashable | None = None) -> T:
        """Return ``fn()`` run in a worker thread once admitted; a running call for ``key`` is joined."""
        loop = asyncio.get_running_loop()
        if loop is not self._loop:
            self._loop = loop
            self._reset()
        task = self._inflight.get(key) if key is not None else None
        if task is not None:
            self.joined += 1
        else:
            self._admit()
            self.waiting += 1  # counted now, not when the task first runs: the next arrival must see it
            task = loop.create_task(self._call(fn))
            task.add_done_callback(_consume)
            if key is not None:
                self._inflight[key] = task
                task.add_done_callback(lambda _t: self._inflight.pop(key, None))
        return await asyncio.shield(task)

    def _admit(self) -> None:
        if self.waiting + self.running < self.slots:
            return  # a slot is free
        queue_s = self.queue_s()
        if self.waiting >= self.max_waiting or (self.max_wait_s is not None and queue_s > self.max_wait_s):
            self.refused += 1
            # Retry when what is queued now should have drained.
            retry_s = max(queue_s, self._per_call_s or 0.0)
            raise Busy(self.what, self.waiting + self.running, max(1, math.ceil(retry_s)))

    async def _call(self, fn: Callable[[], Any]) -> Any:
        try:
            await self._slots.acquire()
        finally:
            self.waiting -= 1
        self.running += 1
        self.started += 1
        t0 = time.perf_counter()
        try:
            return await run_in_threadpool(fn)
        finally:
            now = time.perf_counter()
            sample = now - self._last_done if self._saturated else (now - t0) / self.slots
            self._per_call_s = sample if self._per_call_s is None else \
                (1 - _MEAN_WEIGHT) * self._per_call_s + _MEAN_WEIGHT * sample
            self._last_done, self._saturated = now, self.waiting > 0  # a waiting call takes the slot at once
            self.running -= 1
            self._slots.release()


def _consume(task: asyncio.Task) -> None:
    """Mark the task's outcome as seen (its callers may all have gone): no 'never retrieved' warning."""
    if not task.cancelled():
        task.exception()
