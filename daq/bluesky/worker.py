"""One thread for all of a rig's serial I/O, awaited from the RunEngine's event loop.

The drivers block (a serial exchange waits for its reply) and are not meant to be used from
two threads at once; a simulated rig's clock also advances only in the thread that sleeps.  So
every driver call of one rig, and every wait on its clock, runs on this rig's single worker
thread, in the order the plan asks for them.  A cancelled await (a RunEngine pause, stop or
abort) does not cut a call short: the exchange in progress finishes, and whatever is asked next
(stopping the stage) runs after it, as the first Ctrl-C of ``daq run`` finishes the current
reading.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")


class RigWorker:
    """Runs a rig's blocking driver calls one at a time on one thread."""

    def __init__(self, name: str) -> None:
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"silolab-{name}")

    async def run(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """Run ``fn(*args, **kwargs)`` on the worker thread and return its result (or raise its error)."""
        return await asyncio.wrap_future(self._pool.submit(fn, *args, **kwargs))

    def call(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """Run ``fn`` on the worker thread from outside the event loop, waiting for it."""
        return self._pool.submit(fn, *args, **kwargs).result()

    def close(self) -> None:
        """Let the call in progress and those queued finish, then end the thread."""
        self._pool.shutdown(wait=True)
