"""The demo's lab-time table in a process of its own, while the demo's own process fits the summary.

The table is a bootstrap (fills per mass x draws, an OSL and a Janssen fit each): a third of the
report's computing, and independent of the summary and the figures, so on a machine with a second
core it is computed beside them, from the same runs, with the same seed: the same table, sooner.
The process is started with the benches, so that its imports (the service, the models, their
compiled curves) are done by the time the campaign ends; it ignores SIGINT and SIGTERM (the
parent stops it by closing its pipe) and ends with its parent.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


class LabTimeWorker:
    """A started worker: ``submit`` the runs once, then ``table`` waits for the text."""

    def __init__(self) -> None:
        import multiprocessing

        from daq.cli.signals import signals_held

        ctx = multiprocessing.get_context("spawn")  # a fresh interpreter (this one has threads and connections)
        self._conn, child = ctx.Pipe()
        with signals_held():  # started ignoring them: a Ctrl-C is the parent's to handle
            self._process = ctx.Process(target=_serve, args=(child,), name="daq-demo-lab-time", daemon=True)
            self._process.start()
        child.close()
        self._submitted = False

    def submit(self, runs: Sequence[Any], density_g_cm3: float, time_per_fill_s: float) -> None:
        """Start computing ``service.report.lab_time_table(runs, density_g_cm3, time_per_fill_s)``."""
        try:
            self._conn.send((list(runs), density_g_cm3, time_per_fill_s))
            self._submitted = True
        except OSError:  # it is gone: ``table`` computes it here
            pass
        self._job = (runs, density_g_cm3, time_per_fill_s)

    def table(self) -> str:
        """The table's text; raises ``ValueError`` as ``lab_time_table`` does (too few masses).

        If the worker died, the table is computed in this process instead (the same table)."""
        from service import report

        if self._submitted:
            try:
                kind, text = self._conn.recv()
            except (EOFError, OSError):
                kind, text = "lost", ""
            if kind == "ok":
                return text
            if kind == "error":
                raise ValueError(text)
        return report.lab_time_table(*self._job)

    def close(self) -> None:
        """End the worker (at once if it is idle) and wait for it."""
        self._conn.close()
        self._process.join(timeout=30)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()


def _serve(conn: Any) -> None:
    import signal

    from daq.cli.signals import SIGNALS, signals_released

    for sig in SIGNALS:  # the parent's to handle; it closes the pipe to stop this
        signal.signal(sig, signal.SIG_IGN)
    signals_released()  # (blocked while it started)
    from service import report  # now, while the campaign is acquired

    try:
        runs, density_g_cm3, time_per_fill_s = conn.recv()
    except (EOFError, OSError):  # closed without a job: the campaign ended without a report
        return
    try:
        conn.send(("ok", report.lab_time_table(runs, density_g_cm3, time_per_fill_s)))
    except ValueError as exc:
        conn.send(("error", str(exc)))
