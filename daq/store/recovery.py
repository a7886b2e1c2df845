"""At start-up: runs left ``running`` by a writer that is gone are marked ``interrupted``.

A run's row names its writer (``writer_host``, ``writer_pid``) and carries a heartbeat.  On
the same host the writer is gone when its pid is no longer a live process (a zombie counts
as gone).  For a run written from another host (a shared PostgreSQL store) we cannot see
its processes, so it is gone when its heartbeat is older than ``stale_after_s``.  The
reason recorded says which, with the last heartbeat and the number of committed steps.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable
from datetime import datetime, timedelta
from pathlib import Path

from sqlalchemy import Engine, func, select, update
from sqlalchemy.orm import Session

from .engine import utc_now
from .schema import Run, RunEvent, RunStatus, Step

STALE_AFTER_S = 600.0  # heartbeats come every few seconds; ten minutes of silence is a dead writer


def pid_alive(pid: int) -> bool:
    """Return whether ``pid`` is a live (non-zombie) process on this host."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by someone else
    stat = Path(f"/proc/{pid}/stat")
    try:
        return stat.read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True  # no /proc (not Linux): kill(0) said it exists


def mark_interrupted_runs(engine: Engine, *, host: str | None = None, stale_after_s: float = STALE_AFTER_S,
                          is_alive: Callable[[int], bool] = pid_alive, now: datetime | None = None) -> list[int]:
    """Mark every ``running`` run whose writer is gone as ``interrupted``; return their ids."""
    host = host or socket.gethostname()
    now = now or utc_now()
    marked = []
    with Session(engine) as session, session.begin():
        for run in session.scalars(select(Run).where(Run.status == RunStatus.RUNNING.value)):
            why = _why_gone(run, host, stale_after_s, is_alive, now)
            if why is None:
                continue
            steps = session.scalar(select(func.count()).select_from(Step).where(Step.run_id == run.id))
            reason = f"{why}; last heartbeat {run.heartbeat_at_utc:%Y-%m-%d %H:%M:%S} UTC; {steps} step(s) committed"
            session.execute(update(Run).where(Run.id == run.id, Run.status == RunStatus.RUNNING.value)
                            .values(status=RunStatus.INTERRUPTED.value, status_reason=reason))
            session.add(RunEvent(run_id=run.id, at_utc=now, kind="status", detail=f"interrupted: {reason}"))
            marked.append(run.id)
    return marked


def _why_gone(run: Run, host: str, stale_after_s: float, is_alive: Callable[[int], bool],
              now: datetime) -> str | None:
    if run.writer_host == host and run.writer_pid is not None:
        if run.writer_pid == os.getpid() or is_alive(run.writer_pid):
            return None
        return f"writer pid {run.writer_pid} on {host} is gone"
    beat = run.heartbeat_at_utc or run.started_at_utc
    if now - beat > timedelta(seconds=stale_after_s):
        return f"writer on {run.writer_host or 'an unknown host'} silent for more than {stale_after_s:g} s"
    return None
