"""RunWriter: writes one run as it is acquired, so that a crash loses at most the last second.

The data-safety plan of docs/protocols/data-safety.md, on the schema of ``daq/store/schema.py``:

* the run row (status ``running``, plan, device identities, writer host/pid) is committed
  before the first motion;
* every step is committed, with the raw readings buffered so far, when it completes;
* raw readings are also committed in batches at least every ``flush_interval_s`` seconds of
  wall-clock time (or every ``max_batch`` readings), whichever comes first;
* a heartbeat thread refreshes ``heartbeat_at_utc`` while the run is open, so that another
  host can tell a live writer from a dead one (``daq/store/recovery.py``);
* ``finish`` records the final status and reason; every status change is appended to
  ``run_events``, and so are the events a caller hands to ``start_run`` or ``finish`` (e.g.
  where a fill left the plate, ``daq/store/plate.py``), in the same transaction;
* with a ``journal`` (the run's raw log, ``daq/store/rawlog.py``) the run's header, every
  reading, every step and the final status are also appended there, each *before* it is
  committed to the database, so the raw log always holds at least what the database holds
  and ``daq recover`` can rebuild the run from it (``daq/store/rebuild.py``).

The engine should come from ``daq.store.make_engine`` (WAL, ``synchronous=FULL``, busy
timeout).  Nothing here deletes or rewrites acquired data.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from datetime import datetime
from typing import Any, Protocol

from sqlalchemy import Connection, Engine, bindparam, insert, select, update
from sqlalchemy.exc import IntegrityError, SQLAlchemyError
from sqlalchemy.orm import Session

from daq.errors import RecordingError

from .engine import for_writing, utc_now
from .record import RUN_FIELDS, RigInfo, RunHeader, RunStatus, StepRecord
from .schema import Campaign, Reading, Rig, Run, RunEvent, Step

log = logging.getLogger(__name__)

JOURNAL_VERSION = 1

# The statements of every step's commit, built once: building and hashing them again at each of a
# campaign's thousands of steps cost more than executing them (SQLAlchemy caches the compiled SQL by
# the statement's structure, but the structure has to be built to be looked up).
_INSERT_READINGS = insert(Reading)
_INSERT_STEP = insert(Step)
_HEARTBEAT = update(Run).where(Run.id == bindparam("_run_id")).values(heartbeat_at_utc=bindparam("_at"))


class Journal(Protocol):
    """Where the writer mirrors what it commits (``RawLog.note``): one JSON-able record per call."""

    def note(self, record: dict[str, Any]) -> None:
        """Append one JSON-able record (called before the database commit it mirrors)."""


class RunWriter:
    """Write runs to the store as they are acquired (one run open at a time); a ``daq.interfaces.RunRecorder``.

    Parameters
    ----------
    engine : Engine
        From ``daq.store.make_engine``.
    flush_interval_s : float
        Longest wall-clock time buffered readings wait before being committed.
    max_batch : int
        Buffered readings that trigger a commit regardless of time.
    heartbeat_interval_s : float
        Period of the heartbeat thread; 0 disables it (heartbeats then ride on commits).
    wall_clock : callable
        Monotonic wall clock for the flush cadence (injectable for tests).
    journal : Journal, optional
        The raw log: header, readings, steps and status are noted there before each commit.
    """

    # What a failed write raises (a full disk, a database gone): the procedure ends the run failed
    # on these, without knowing the database (daq.interfaces.RunRecorder).
    store_errors: tuple[type[Exception], ...] = (OSError, SQLAlchemyError)

    def __init__(self, engine: Engine, *, flush_interval_s: float = 1.0, max_batch: int = 500,
                 heartbeat_interval_s: float = 5.0, wall_clock: Callable[[], float] = time.monotonic,
                 journal: Journal | None = None) -> None:
        # Every transaction here writes: BEGIN IMMEDIATE, so it waits for the lock instead of failing.
        self.engine, self.flush_interval_s, self.max_batch = for_writing(engine), flush_interval_s, max_batch
        self.journal = journal
        self.client_id: str | None = None
        self.heartbeat_interval_s, self._wall = heartbeat_interval_s, wall_clock
        self.run_id: int | None = None
        self._pending: list[dict[str, object]] = []
        self._last_flush = wall_clock()
        self._heartbeat: _Heartbeat | None = None
        self.readings_written = 0

    def start_run(self, header: RunHeader, events: Sequence[tuple[str, str]] = ()) -> int:
        """Insert the run row (status ``running``) and ``events`` ((kind, detail) pairs), commit; return its id.

        Two writers creating the same rig or campaign at once (PostgreSQL; SQLite serialises
        them with ``BEGIN IMMEDIATE``) collide on a unique name: the loser tries once more
        and finds the winner's row.
        """
        if self.run_id is not None:
            raise RuntimeError(f"run {self.run_id} is still open; finish it before starting another")
        now = utc_now()
        try:
            self.run_id = self._insert_run(header, now, events)
        except IntegrityError:
            self.run_id = self._insert_run(header, now, events)
        self.client_id = header.client_id
        self._note("run_start", run=_journal_header(header, now), events=[list(e) for e in events])
        self._pending, self._last_flush = [], self._wall()
        if self.heartbeat_interval_s > 0:
            self._heartbeat = _Heartbeat(self.engine, self.run_id, self.heartbeat_interval_s)
        return self.run_id

    def _insert_run(self, header: RunHeader, now: datetime, events: Sequence[tuple[str, str]]) -> int:
        with Session(self.engine) as session, session.begin():
            rig_id = _ensure_rig(session, header.rig, now)
            campaign_id = _ensure_campaign(session, header.campaign, rig_id, now) if header.campaign else None
            run = Run(client_id=header.client_id, campaign_id=campaign_id, rig_id=rig_id, source="daq",
                      status=RunStatus.RUNNING.value, started_at_utc=now, heartbeat_at_utc=now,
                      writer_host=socket.gethostname(), writer_pid=os.getpid(), **_run_columns(header))
            session.add(run)
            session.flush()
            session.add(RunEvent(run_id=run.id, at_utc=now, kind="status", detail="running: started"))
            session.add_all(RunEvent(run_id=run.id, at_utc=now, kind=kind, detail=detail) for kind, detail in events)
            return run.id

    def add_reading(self, *, t_s: float, mass_g: float, stable: bool, phase: str, step_index: int | None) -> None:
        """Buffer one raw balance reading; commit the buffer if it is due."""
        reading = {"step_index": step_index, "t_s": t_s, "mass_g": mass_g, "stable": stable, "phase": phase}
        self._pending.append({"run_id": self._open_run(), **reading})
        if self.journal is not None:
            self._note("reading", **reading)
        if len(self._pending) >= self.max_batch or self._wall() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def add_step(self, step: StepRecord) -> None:
        """Commit a completed step together with the readings buffered so far."""
        run_id = self._open_run()
        row = {"completed_at_utc": utc_now(), **asdict(step)}
        self._note("step", **{**row, "completed_at_utc": row["completed_at_utc"].isoformat()})
        # Core statements on one connection: the ORM's unit of work would cost more than the
        # fsync for these append-only rows.
        with self.engine.begin() as conn:
            self._write_pending(conn)
            conn.execute(_INSERT_STEP, [{"run_id": run_id, **row}])

    def flush(self) -> None:
        """Commit the buffered readings (and refresh the heartbeat) now."""
        if self.run_id is None:
            return
        with self.engine.begin() as conn:
            self._write_pending(conn)

    def finish(self, status: RunStatus, reason: str, events: Sequence[tuple[str, str]] = ()) -> None:
        """Commit what is buffered, the final ``status`` and ``reason`` and ``events``; close the run."""
        run_id = self._open_run()
        if self._heartbeat:
            self._heartbeat.stop()
            self._heartbeat = None
        now = utc_now()
        try:
            self._note("run_end", status=status.value, reason=reason, ended_at_utc=now.isoformat(),
                       events=[list(e) for e in events])
        except (OSError, RecordingError):  # the raw log failed (the run's reason says so): the store still
            pass                           # gets the final status, or the run would stay `running`
        with self.engine.begin() as conn:
            self._write_pending(conn)
            conn.execute(update(Run).where(Run.id == run_id).values(
                status=status.value, status_reason=reason, ended_at_utc=now, heartbeat_at_utc=now))
            conn.execute(insert(RunEvent), [{"run_id": run_id, "at_utc": now, "kind": "status",
                                             "detail": f"{status.value}: {reason}"}]
                         + [{"run_id": run_id, "at_utc": now, "kind": kind, "detail": detail}
                            for kind, detail in events])
        self.run_id = None

    def _note(self, kind: str, **fields: Any) -> None:
        if self.journal is not None:
            self.journal.note({"event": kind, "client_id": self.client_id, **fields})

    def _write_pending(self, conn: Connection) -> None:
        if self._pending:
            conn.execute(_INSERT_READINGS, self._pending)
            self.readings_written += len(self._pending)
        conn.execute(_HEARTBEAT, {"_run_id": self.run_id, "_at": utc_now()})
        self._pending, self._last_flush = [], self._wall()

    def _open_run(self) -> int:
        if self.run_id is None:
            raise RuntimeError("no run is open: call start_run first")
        return self.run_id


class _Heartbeat:
    """A daemon thread that refreshes the run's ``heartbeat_at_utc`` every ``interval_s``."""

    def __init__(self, engine: Engine, run_id: int, interval_s: float) -> None:
        self.engine, self.run_id, self.interval_s = engine, run_id, interval_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, name=f"heartbeat-run-{run_id}", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=self.interval_s + 10.0)

    def _beat(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                with self.engine.begin() as conn:
                    conn.execute(update(Run).where(Run.id == self.run_id, Run.status == RunStatus.RUNNING.value)
                                 .values(heartbeat_at_utc=utc_now()))
            except Exception as exc:  # a missed beat must never take the acquisition down
                log.warning("heartbeat for run %s failed: %s", self.run_id, exc)


def _run_columns(header: RunHeader) -> dict[str, object]:
    metadata = asdict(header.metadata)
    columns: dict[str, object] = {name: metadata[name] if name in metadata else getattr(header, name)
                                  for name in RUN_FIELDS}
    columns["software_version"] = header.software_version
    columns["devices_json"] = json.dumps(header.devices, sort_keys=True, default=str)
    columns["config_json"] = json.dumps(header.config, sort_keys=True, default=str)
    return columns


def _journal_header(header: RunHeader, started_at_utc: Any) -> dict[str, Any]:
    """The run as ``daq/store/rebuild.py`` needs it to insert the row again."""
    return {"version": JOURNAL_VERSION, "client_id": header.client_id, "started_at_utc": started_at_utc.isoformat(),
            "writer_host": socket.gethostname(), "writer_pid": os.getpid(), "rig": asdict(header.rig),
            "campaign": header.campaign, "columns": _run_columns(header)}


def _ensure_rig(session: Session, info: RigInfo, now: object) -> int:
    rig = session.scalar(select(Rig).where(Rig.name == info.name))
    if rig is None:
        rig = Rig(name=info.name, created_at_utc=now)
        session.add(rig)
    # The rig row shows the limits in force now; each run keeps its own in config_json.
    rig.diameter_cm, rig.max_move_um, rig.max_travel_um = info.diameter_cm, info.max_move_um, info.max_travel_um
    rig.is_simulated, rig.note = info.is_simulated, info.note if info.note is not None else rig.note
    session.flush()
    return rig.id


def _ensure_campaign(session: Session, name: str, rig_id: int, now: object) -> int:
    campaign = session.scalar(select(Campaign).where(Campaign.name == name))
    if campaign is None:
        campaign = Campaign(name=name, rig_id=rig_id, created_at_utc=now)
        session.add(campaign)
        session.flush()
    return campaign.id
