"""Rebuild runs from raw logs: what ``daq recover`` does when the database is lost or damaged.

``RunWriter`` notes every run it writes in the run's raw log (``daq/store/rawlog.py``), each
record *before* the matching commit: ``run_start`` (the whole header), one ``reading`` per
balance reading, one ``step`` per completed step and ``run_end`` (final status).  The raw log
is flushed to the OS at every line, so after a crash or kill -9 it holds everything the
database held, and usually a little more (the readings not yet committed).  The serial
traffic lines in the same file are left alone here: they are the evidence, the journal
records are what is replayed.

A run without ``run_end`` is stored as ``interrupted``.

A run whose ``client_id`` is already in the target store (the database survived, but the
writer was killed before its last commit) gets its missing tail from the raw log, and nothing
else is changed: the readings the store lacks (the store holds a prefix of the raw log's
readings, in order, because each is noted before it is committed), the steps it lacks (by
``step_index``), and, if the store says ``interrupted`` while the raw log ends with the run's
final status, that status.  Readings have no natural key, so the prefix is checked value by
value first; a store whose readings are not a prefix of the raw log's is left as it is and the
run reported as skipped.  Running it again adds nothing.  A run still ``running`` in the store
(its writer alive) is never touched.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, insert, select
from sqlalchemy.orm import Session

from .engine import for_writing
from .record import RunStatus
from .schema import Reading, Run, RunEvent, Step
from .writer import RigInfo, _ensure_campaign, _ensure_rig

_READING_KEYS = ("step_index", "t_s", "mass_g", "stable", "phase")
_STEP_KEYS = ("step_index", "taps", "taps_total", "height_mm", "density_g_cm3", "lower_um", "plate_position_um",
              "mass_apparent_g", "relaxed", "relax_time_s", "t_start_s", "t_end_s")


@dataclass
class JournalRun:
    """One run as its raw log tells it."""

    client_id: str
    header: dict[str, Any]
    readings: list[dict[str, Any]] = field(default_factory=list)
    steps: dict[int, dict[str, Any]] = field(default_factory=dict)
    end: dict[str, Any] | None = None
    last_record_at_utc: str = ""
    events: list[tuple[str, str]] = field(default_factory=list)  # (kind, detail) beyond status changes


@dataclass(frozen=True)
class Journal:
    """What a raw log file holds: the runs, and how many lines could not be read (a cut last line)."""

    path: Path
    runs: list[JournalRun]
    unreadable_lines: int


@dataclass(frozen=True)
class Rebuilt:
    """The outcome for one run: its id and what was written (all of it, or the tail an existing run lacked),
    or why nothing was."""

    client_id: str
    run_id: int | None
    status: str
    steps: int
    readings: int
    skipped: str | None = None
    filled: bool = False  # True: the run was already in the store; ``steps``/``readings`` are what was added


class NoRunRecords(ValueError):
    """A raw log without a single run record: a start that failed before its first run (swapped
    ports, a device that would not connect), one written before journalling, or not a raw log."""


def read_journal(path: Path) -> Journal:
    """Parse a raw log; raise ``OSError`` if it cannot be read, ``NoRunRecords`` if it holds no journal."""
    runs: dict[str, JournalRun] = {}
    bad = 0
    with open(path, encoding="utf-8", errors="replace") as handle:
        for line in handle:
            try:
                record = json.loads(line)
            except ValueError:
                bad += 1  # kill -9 can cut the last line
                continue
            if not isinstance(record, dict) or "event" not in record:
                continue  # serial traffic
            _apply(runs, record)
    if not runs:
        raise NoRunRecords(f"{path} holds no run records (a start that failed before its first run, a raw log "
                           "written before journalling, or not a raw log)")
    return Journal(Path(path), list(runs.values()), bad)


def _apply(runs: dict[str, JournalRun], record: dict[str, Any]) -> None:
    kind, client_id = record.get("event"), record.get("client_id")
    if not isinstance(client_id, str):
        return  # every journal record names its run; one that does not belongs to none
    if kind == "run_start" and isinstance(record.get("run"), dict):
        runs[client_id] = JournalRun(client_id=client_id, header=record["run"])
    run = runs.get(client_id)
    if run is None:
        return
    if kind in ("run_start", "run_end"):  # e.g. where the fill left the plate (daq/store/plate.py)
        run.events += _events(record)
    run.last_record_at_utc = record.get("t_utc", run.last_record_at_utc)
    if kind == "reading":
        run.readings.append({k: record.get(k) for k in _READING_KEYS})
    elif kind == "step":
        run.steps[int(record["step_index"])] = record
    elif kind == "run_end":
        run.end = record


def rebuild(engine: Engine, journal: Journal) -> list[Rebuilt]:
    """Insert every run of ``journal`` not already in the store, each in one transaction."""
    return [_rebuild_one(engine, journal.path, run) for run in journal.runs]


def _rebuild_one(engine: Engine, source: Path, jr: JournalRun) -> Rebuilt:
    with Session(for_writing(engine)) as session, session.begin():
        existing = session.scalar(select(Run).where(Run.client_id == jr.client_id))
        if existing is not None:
            return _fill_tail(session, source, existing, jr)
        header = jr.header
        started = _time(header["started_at_utc"])
        rig_id = _ensure_rig(session, RigInfo(**header["rig"]), started)
        campaign = header.get("campaign")
        campaign_id = _ensure_campaign(session, campaign, rig_id, started) if campaign else None
        last = _time(jr.last_record_at_utc) if jr.last_record_at_utc else started
        if jr.end is not None:
            status, reason = jr.end["status"], jr.end["reason"]
            ended = _time(jr.end["ended_at_utc"])
        else:
            status = RunStatus.INTERRUPTED.value
            reason = (f"writer stopped without a final status; last raw-log record {last:%Y-%m-%d %H:%M:%S} UTC; "
                      f"{len(jr.steps)} step(s) in the raw log")
            ended = None
        run = Run(client_id=jr.client_id, campaign_id=campaign_id, rig_id=rig_id, source="daq", status=status,
                  status_reason=reason, started_at_utc=started, ended_at_utc=ended, heartbeat_at_utc=last,
                  writer_host=header.get("writer_host"), writer_pid=header.get("writer_pid"), **header["columns"])
        session.add(run)
        session.flush()
        if jr.steps:
            session.execute(insert(Step), [{"run_id": run.id, "completed_at_utc": _time(s["completed_at_utc"]),
                                            **{k: s[k] for k in _STEP_KEYS}}
                                           for _, s in sorted(jr.steps.items())])
        if jr.readings:
            session.execute(insert(Reading), [{"run_id": run.id, **r} for r in jr.readings])
        session.add(RunEvent(run_id=run.id, at_utc=started, kind="status", detail="running: started"))
        session.add_all(RunEvent(run_id=run.id, at_utc=ended or last, kind=kind, detail=detail)
                        for kind, detail in jr.events)
        session.add(RunEvent(run_id=run.id, at_utc=last, kind="recovered",
                             detail=f"{status}: rebuilt by `daq recover` from raw log {source.name}"))
        return Rebuilt(jr.client_id, run.id, status, len(jr.steps), len(jr.readings))


def _fill_tail(session: Session, source: Path, run: Run, jr: JournalRun) -> Rebuilt:
    """Add to ``run`` (already in the store) the readings, steps and final status only the raw log holds."""
    if run.status == RunStatus.RUNNING.value:
        return Rebuilt(jr.client_id, run.id, run.status, 0, 0,
                       skipped=f"run {run.id} is still running in the store (its writer is alive); left alone")
    stored = [tuple(row) for row in session.execute(
        select(*(getattr(Reading, k) for k in _READING_KEYS)).where(Reading.run_id == run.id).order_by(Reading.id))]
    logged = [tuple(r[k] for k in _READING_KEYS) for r in jr.readings]
    if stored != logged[:len(stored)]:
        return Rebuilt(jr.client_id, run.id, run.status, 0, 0,
                       skipped=f"run {run.id}'s {len(stored)} readings in the store are not the first of the raw "
                               f"log's {len(logged)}; left as they are")
    readings = jr.readings[len(stored):]
    have = set(session.scalars(select(Step.step_index).where(Step.run_id == run.id)))
    steps = [s for i, s in sorted(jr.steps.items()) if i not in have]
    final = jr.end if jr.end is not None and run.status == RunStatus.INTERRUPTED.value else None
    if not readings and not steps and final is None:
        return Rebuilt(jr.client_id, run.id, run.status, 0, 0,
                       skipped=f"already in the store as run {run.id}, with everything its raw log holds")
    if steps:
        session.execute(insert(Step), [{"run_id": run.id, "completed_at_utc": _time(s["completed_at_utc"]),
                                        **{k: s[k] for k in _STEP_KEYS}} for s in steps])
    if readings:
        session.execute(insert(Reading), [{"run_id": run.id, **r} for r in readings])
    what = f"{len(readings)} reading(s) and {len(steps)} step(s)"
    if final is not None:
        run.status, run.status_reason, run.ended_at_utc = final["status"], final["reason"], _time(final["ended_at_utc"])
        what += f" and the final status {final['status']}"
        # committed with the final status, so lost with it (e.g. where the fill left the plate)
        session.add_all(RunEvent(run_id=run.id, at_utc=run.ended_at_utc, kind=kind, detail=detail)
                        for kind, detail in _events(final))
    at = _time(jr.last_record_at_utc) if jr.last_record_at_utc else run.started_at_utc
    session.add(RunEvent(run_id=run.id, at_utc=at, kind="recovered",
                         detail=f"{what} restored by `daq recover` from raw log {source.name}"))
    return Rebuilt(jr.client_id, run.id, run.status, len(steps), len(readings), filled=True)


def _events(record: dict[str, Any]) -> list[tuple[str, str]]:
    """The (kind, detail) events a ``run_start`` or ``run_end`` record carries beside the status."""
    return [(str(e[0]), str(e[1])) for e in record.get("events") or () if isinstance(e, list | tuple) and len(e) == 2]


def _time(text: str) -> datetime:
    return datetime.fromisoformat(text)
