"""At start-up: runs left ``running`` by a writer that is gone are marked ``interrupted``.

A run's row names its writer (``writer_host``, ``writer_pid``) and carries a heartbeat that
the writer refreshes every few seconds.  On the same host the writer is gone when

* the host booted after the last heartbeat (``btime`` in /proc/stat), or
* its pid is no longer a live process (a zombie counts as gone), or
* the process now holding that pid started after the run did (the pid was reused, which
  after a reboot is likely: pids restart from 1), or
* its heartbeat is older than ``stale_after_s`` although the pid lives (not our writer).

A pid alone is not enough: a reused pid would otherwise keep a run ``running`` forever.
For a run written from another host (a shared PostgreSQL store) we cannot see its
processes, so it is gone when its heartbeat is older than ``stale_after_s``.  The reason
recorded says which, with the last heartbeat and the number of committed steps.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from pathlib import Path

from sqlalchemy import Engine, func, select, update
from sqlalchemy.orm import Session

from .engine import for_writing, utc_now
from .record import RunStatus
from .schema import Run, RunEvent, Step

STALE_AFTER_S = 600.0  # heartbeats come every few seconds; ten minutes of silence is a dead writer
PID_START_SLACK_S = 2.0  # /proc gives whole-second boot time and 10 ms ticks; the row is written after start


def boot_time_utc() -> datetime | None:
    """Return when this host booted (naive UTC, from ``btime`` in /proc/stat), or None off Linux."""
    try:
        for line in Path("/proc/stat").read_text().splitlines():
            if line.startswith("btime "):
                return datetime.fromtimestamp(int(line.split()[1]), UTC).replace(tzinfo=None)
    except (OSError, ValueError):
        pass
    return None


def process_start_utc(pid: int) -> datetime | None:
    """Return when process ``pid`` started (naive UTC), or None if unknown (no /proc, gone)."""
    boot = boot_time_utc()
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        ticks = int(fields[19])  # field 22 of stat(5): starttime, clock ticks after boot
    except (OSError, IndexError, ValueError):
        return None
    if boot is None:
        return None
    return boot + timedelta(seconds=ticks / os.sysconf("SC_CLK_TCK"))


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
                          is_alive: Callable[[int], bool] = pid_alive, now: datetime | None = None,
                          started_at: Callable[[int], datetime | None] = process_start_utc,
                          booted_at: datetime | None = None, writer_pid: int | None = None) -> list[int]:
    """Mark every ``running`` run whose writer is gone as ``interrupted`` (only those written by
    ``writer_pid`` on this host, if given); return their ids."""
    host = host or socket.gethostname()
    now = now or utc_now()
    booted_at = booted_at or boot_time_utc()
    marked = []
    running = select(Run).where(Run.status == RunStatus.RUNNING.value)
    if writer_pid is not None:
        running = running.where(Run.writer_pid == writer_pid, Run.writer_host == host)
    with Session(for_writing(engine)) as session, session.begin():
        for run in session.scalars(running):
            why = _why_gone(run, host, stale_after_s, is_alive, now, started_at, booted_at)
            if why is None:
                continue
            steps = session.scalar(select(func.count()).select_from(Step).where(Step.run_id == run.id))
            reason = f"{why}; last heartbeat {run.heartbeat_at_utc:%Y-%m-%d %H:%M:%S} UTC; {steps} step(s) committed"
            session.execute(update(Run).where(Run.id == run.id, Run.status == RunStatus.RUNNING.value)
                            .values(status=RunStatus.INTERRUPTED.value, status_reason=reason))
            session.add(RunEvent(run_id=run.id, at_utc=now, kind="status", detail=f"interrupted: {reason}"))
            marked.append(run.id)
    return marked


def runs_by_writer(engine: Engine, writer_pid: int, since_utc: datetime) -> list[tuple[int, str]]:
    """(id, status) of the runs that process ``writer_pid`` on this host started since ``since_utc``
    (naive UTC), in id order: what a writer that died had stored."""
    with Session(engine) as session:
        rows = session.execute(select(Run.id, Run.status).where(
            Run.writer_pid == writer_pid, Run.writer_host == socket.gethostname(),
            Run.started_at_utc >= since_utc).order_by(Run.id)).all()
    return [(run_id, status) for run_id, status in rows]


def writer_gone(run: Run) -> str | None:
    """Why the writer of the ``running`` run is gone, by the rules above; None if it may still be writing."""
    return _why_gone(run, socket.gethostname(), STALE_AFTER_S, pid_alive, utc_now(), process_start_utc,
                     boot_time_utc())


def _why_gone(run: Run, host: str, stale_after_s: float, is_alive: Callable[[int], bool], now: datetime,
              started_at: Callable[[int], datetime | None], booted_at: datetime | None) -> str | None:
    beat = run.heartbeat_at_utc or run.started_at_utc
    silent = now - beat > timedelta(seconds=stale_after_s)
    if run.writer_host == host and run.writer_pid is not None:
        pid = run.writer_pid
        if booted_at is not None and beat < booted_at:
            return f"{host} rebooted at {booted_at:%Y-%m-%d %H:%M:%S} UTC, after the writer's last heartbeat"
        if pid != os.getpid() and not is_alive(pid):
            return f"writer pid {pid} on {host} is gone"
        began = started_at(pid)
        if began is not None and began > run.started_at_utc + timedelta(seconds=PID_START_SLACK_S):
            return (f"pid {pid} on {host} now belongs to a process started at {began:%Y-%m-%d %H:%M:%S} UTC, "
                    "after the run began (the writer is gone, its pid reused)")
        if silent:
            return f"writer pid {pid} on {host} lives but has not beaten for more than {stale_after_s:g} s"
        return None
    if silent:
        return f"writer on {run.writer_host or 'an unknown host'} silent for more than {stale_after_s:g} s"
    return None
