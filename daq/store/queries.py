"""Read runs back for the CLI (``daq runs``, ``show``, ``export``) and record exclusions.

Excluding a run never deletes anything: it sets ``excluded`` with the reason and appends a
``run_events`` row; including it again is recorded the same way.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from .engine import utc_now
from .errors import RunNotFound
from .record import RUN_FIELDS, STEP_FIELDS
from .schema import Campaign, Reading, Rig, Run, RunEvent, Step

STEP_COLUMNS = (*STEP_FIELDS, "completed_at_utc")
READING_COLUMNS = ("step_index", "t_s", "mass_g", "stable", "phase")
RUN_COLUMNS = ("id", "client_id", "source", "status", "status_reason", "started_at_utc", "ended_at_utc",
               "heartbeat_at_utc", "writer_host", "writer_pid", *RUN_FIELDS, "software_version", "excluded",
               "exclusion_reason")


@dataclass(frozen=True)
class RunRow:
    """One line of ``daq runs``."""

    id: int
    status: str
    started_at_utc: datetime
    rig: str | None
    mass_total_g: float
    overload_g: float
    steps: int
    steps_planned: int | None
    density_first_g_cm3: float | None
    density_last_g_cm3: float | None
    excluded: bool


def list_runs(session: Session, *, status: str | None = None, limit: int | None = None,
              diameter_cm: float | None = None, rig: str | None = None) -> list[RunRow]:
    """Return runs, newest first, with their step count and density range; ``diameter_cm`` (within 1e-6 cm)
    and ``rig`` (a rig profile's name) select one tube."""
    stats = (select(Step.run_id, func.count().label("n"), func.min(Step.density_g_cm3).label("lo"),
                    func.max(Step.density_g_cm3).label("hi")).group_by(Step.run_id).subquery())
    query = (select(Run, Rig.name, stats.c.n, stats.c.lo, stats.c.hi)
             .outerjoin(Rig, Rig.id == Run.rig_id).outerjoin(stats, stats.c.run_id == Run.id)
             .order_by(Run.id.desc()))
    if status:
        query = query.where(Run.status == status)
    if diameter_cm is not None:
        query = query.where(Run.diameter_cm.between(diameter_cm - 1e-6, diameter_cm + 1e-6))
    if rig is not None:
        query = query.where(Rig.name == rig)
    if limit:
        query = query.limit(limit)
    return [RunRow(run.id, run.status, run.started_at_utc, rig, run.mass_total_g, run.overload_g, n or 0,
                   run.steps_planned, lo, hi, run.excluded)
            for run, rig, n, lo, hi in session.execute(query)]


def get_run(session: Session, run_id: int) -> Run:
    """Return the run ``run_id`` or raise ``RunNotFound``."""
    run = session.get(Run, run_id)
    if run is None:
        raise RunNotFound(run_id)
    return run


def run_record(session: Session, run_id: int, *, readings: bool = True) -> dict[str, Any]:
    """Return the whole run as JSON-able values: metadata, rig, campaign, steps, events, readings."""
    run = get_run(session, run_id)
    record: dict[str, Any] = {name: _plain(getattr(run, name)) for name in RUN_COLUMNS}
    rig = session.get(Rig, run.rig_id) if run.rig_id else None
    campaign = session.get(Campaign, run.campaign_id) if run.campaign_id else None
    record["rig"] = None if rig is None else {"name": rig.name, "diameter_cm": rig.diameter_cm,
                                              "max_move_um": rig.max_move_um, "max_travel_um": rig.max_travel_um,
                                              "is_simulated": rig.is_simulated}
    record["campaign"] = campaign.name if campaign else None
    record["devices"], record["config"] = _json(run.devices_json), _json(run.config_json)
    record["steps"] = [{c: _plain(getattr(s, c)) for c in STEP_COLUMNS} for s in step_rows(session, run_id)]
    record["events"] = [{"at_utc": _plain(e.at_utc), "kind": e.kind, "detail": e.detail}
                        for e in session.scalars(select(RunEvent).where(RunEvent.run_id == run_id)
                                                 .order_by(RunEvent.id))]
    if readings:
        record["readings"] = [dict(zip(READING_COLUMNS, row, strict=True)) for row in reading_rows(session, run_id)]
    return record


def step_rows(session: Session, run_id: int) -> list[Step]:
    """Return the run's steps in order."""
    return list(session.scalars(select(Step).where(Step.run_id == run_id).order_by(Step.step_index)))


def reading_rows(session: Session, run_id: int) -> list[tuple[Any, ...]]:
    """Return the run's raw readings in time order, as ``READING_COLUMNS`` tuples."""
    columns = [getattr(Reading, c) for c in READING_COLUMNS]
    query = select(*columns).where(Reading.run_id == run_id).order_by(Reading.t_s, Reading.id)
    return [tuple(row) for row in session.execute(query)]


def set_excluded(session: Session, run_id: int, *, excluded: bool, reason: str) -> Run:
    """Exclude (or include again) a run, with the reason; appended to ``run_events``."""
    reason = reason.strip()
    if not reason:
        raise ValueError("a reason is required (e.g. --reason 'tube knocked during step 4')")
    run = get_run(session, run_id)
    run.excluded = excluded
    run.exclusion_reason = reason if excluded else None
    session.add(RunEvent(run_id=run_id, at_utc=utc_now(), kind="excluded" if excluded else "included",
                         detail=reason))
    return run


def utc_text(moment: datetime) -> str:
    """RFC 3339 in UTC with ``Z`` (``2026-12-16T20:04:14.123456Z``): the store keeps naive UTC times."""
    moment = moment if moment.tzinfo is None else moment.astimezone(UTC).replace(tzinfo=None)
    return moment.isoformat() + "Z"


def _plain(value: Any) -> Any:
    return utc_text(value) if isinstance(value, datetime) else value


def _json(text: str) -> Any:
    try:
        return json.loads(text or "{}")
    except ValueError:
        return {"unparsed": text}
