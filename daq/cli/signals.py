"""Ctrl-C for acquisitions: once asks the procedure to stop after the current reading, twice stops now.

A signal handler runs between any two bytecodes of the main thread, so where the second
Ctrl-C's ``KeyboardInterrupt`` lands decides what it can break.  It is raised only while the
procedure says it may be (``StopToken.interruptible``: waiting on a device, sleeping between
readings, stopping the stage), never in the middle of a commit to the run store or of the
code that records how the run ended; arriving there it is noted (``StopToken.stop_now``) and
delivered when the store write is whole.  Every signal after the second is ignored; with
``keep_ignoring`` (``daq run``), so is every signal after the context once one was received:
the process is on its way out, and must record the run and exit with the run's own exit code
whatever the operator presses.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from daq.procedure.fill import StopRequested, StopToken

SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def stop_on_signals(token: StopToken, *, keep_ignoring: bool = False, quiet: bool = False,
                    on_signal: Callable[[int], None] | None = None) -> Iterator[None]:
    """First SIGINT/SIGTERM: ask the procedure to stop; second: stop now; any later one: ignored.

    On leaving, the previous handlers come back, except with ``keep_ignoring`` once a signal was
    received: both then stay ignored until the process exits (a late second Ctrl-C must not turn
    a recorded run into a traceback, a second JSON object or exit code -2).  ``quiet`` says
    nothing on stderr (a bench worker of ``daq demo``: its parent says it once for all);
    ``on_signal`` is called with every signal received, first (the parent notes it for them).
    """
    received = 0
    say = (lambda _line: None) if quiet else _say

    def handler(signum: int, _frame: object) -> None:
        nonlocal received
        received += 1
        if on_signal is not None:
            on_signal(signum)
        name = signal.Signals(signum).name
        if received == 1:
            token.request(f"stopped by operator ({name})")
            if token.waiting_for_operator:  # blocked on a prompt: nothing to finish first
                raise StopRequested(f"{token.reason} while waiting for the fill")
            say("\ndaq: stopping after the current reading (Ctrl-C again to stop now)")
        elif received == 2:
            token.stop_now = True
            say(f"daq: stopping now ({name} again); further signals are ignored until the run is recorded")
            if token.interruptible:
                token.interrupted = True  # delivered, once
                raise KeyboardInterrupt
        # third and later: the run is being recorded; nothing to do

    previous = {sig: signal.signal(sig, handler) for sig in SIGNALS}
    try:
        yield
    finally:
        for sig in SIGNALS:  # first ignore: a signal now must not meet the previous handler half-restored
            signal.signal(sig, signal.SIG_IGN)
        if not (keep_ignoring and received):
            for sig, old in previous.items():
                signal.signal(sig, old)


def _say(line: str) -> None:
    """Write ``line`` to stderr from a signal handler.

    Straight to the file descriptor: the handler may run while the main thread is inside a
    write to ``sys.stderr`` (the progress display), and a buffered stream entered twice raises
    ``RuntimeError`` (reentrant call) at a random point of the procedure.
    """
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # stderr replaced (captured in a test): no descriptor
        print(line, file=sys.stderr, flush=True)
        return
    try:
        os.write(fd, (line + "\n").encode("utf-8", errors="replace"))
    except OSError:
        pass  # nowhere to say it; the run's reason will


@contextmanager
def signals_held() -> Iterator[None]:
    """While starting workers: SIGINT/SIGTERM blocked (kept pending, not lost) and ignored, so that the
    children start with them ignored (an ignored signal stays ignored across exec; a handled one would
    be the default again, and kill a worker before it listens).  The children inherit the mask too:
    each unblocks them once its own handlers (or its SIG_IGN) are in place."""
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    handlers = {sig: signal.signal(sig, signal.SIG_IGN) for sig in SIGNALS}
    try:
        yield
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)


def signals_released() -> None:
    """In a process started under ``signals_held`` (the mask is inherited), once its own handlers are in
    place: SIGINT/SIGTERM unblocked, so that one sent while it started is delivered now."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)
