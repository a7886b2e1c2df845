"""Run-store queries and writes for the service.  Functions take a Session, flush, never commit.

The store's schema (``daq.store``) is the contract with ``daq``; the service writes only runs
posted over REST (``source='api'``) and exclusions, and never deletes anything.
"""

from __future__ import annotations

import hashlib
import json
from collections import defaultdict
from dataclasses import dataclass
from datetime import UTC, datetime

from sqlalchemy import ColumnElement, case, func, insert, select
from sqlalchemy.orm import Session

from daq.store import Rig, Run, RunEvent, RunStatus, Step, utc_now

# re-exported: the routes reach the store through this module
from daq.store.queries import get_run as get_run
from daq.store.queries import set_excluded as set_excluded

from .errors import ClientIdConflict


@dataclass(frozen=True)
class RunData:
    """One run as the analysis needs it: metadata and its relaxed steps, in step order."""

    run_id: int
    mass_total_g: float
    overload_g: float
    diameter_cm: float
    phi_w_deg: float | None
    phi_deg: float | None
    status: str
    excluded: bool
    exclusion_reason: str | None
    density_g_cm3: tuple[float, ...]
    mass_apparent_g: tuple[float, ...]
    relaxed: tuple[bool, ...]  # per step: the relaxation criterion was met (False: timed out)
    bench_time_s: float | None = None  # first step's start to last step's end, on the rig's clock
    rig: str | None = None  # the rig profile it was acquired on (``rigs.name``); uploaded runs have none


def fingerprint(session: Session) -> tuple:
    """Return a cheap value that changes whenever a run, a step or a run event lands.

    ``max(id)`` on primary keys is an index lookup; the counts catch rows written with
    explicit ids, and ``sum(excluded)`` catches an exclusion made without an event row.
    """
    n_excluded = func.coalesce(func.sum(case((Run.excluded.is_(True), 1), else_=0)), 0)
    runs = session.execute(select(func.count(Run.id), func.max(Run.id), n_excluded)).one()
    steps = session.execute(select(func.count(Step.id), func.max(Step.id))).one()
    events = session.execute(select(func.count(RunEvent.id), func.max(RunEvent.id))).one()
    return (*runs, *steps, *events)


def load_runs(session: Session) -> tuple[RunData, ...]:
    """Return every run with all its steps in order (two queries, no per-run round trips)."""
    curves: dict[int, tuple[list[float], list[float], list[bool]]] = defaultdict(lambda: ([], [], []))
    spans: dict[int, tuple[float, float]] = {}
    rows = session.execute(
        select(Step.run_id, Step.density_g_cm3, Step.mass_apparent_g, Step.relaxed, Step.t_start_s, Step.t_end_s)
        .order_by(Step.run_id, Step.step_index)
    )
    for run_id, density, mass, relaxed, t_start, t_end in rows:
        curve = curves[run_id]
        curve[0].append(density)
        curve[1].append(mass)
        curve[2].append(bool(relaxed))
        start, end = spans.get(run_id, (t_start, t_end))
        spans[run_id] = (min(start, t_start), max(end, t_end))
    rigs: dict[int, str] = {rig_id: name for rig_id, name in session.execute(select(Rig.id, Rig.name))}
    runs = session.execute(select(Run).order_by(Run.id)).scalars()
    return tuple(_run_data(run, curves.get(run.id, ([], [], [])), spans.get(run.id),
                           None if run.rig_id is None else rigs.get(run.rig_id))
                 for run in runs)


def _run_data(run: Run, curve: tuple[list[float], list[float], list[bool]],
              span: tuple[float, float] | None = None, rig: str | None = None) -> RunData:
    return RunData(
        run_id=run.id, mass_total_g=run.mass_total_g, overload_g=run.overload_g or 0.0,
        diameter_cm=run.diameter_cm, phi_w_deg=run.phi_w_deg, phi_deg=run.phi_deg,
        status=run.status, excluded=bool(run.excluded), exclusion_reason=run.exclusion_reason,
        density_g_cm3=tuple(curve[0]), mass_apparent_g=tuple(curve[1]), relaxed=tuple(curve[2]),
        bench_time_s=None if span is None else span[1] - span[0], rig=rig,
    )


def list_runs(
    session: Session, *, limit: int, offset: int, excluded: bool | None = None, source: str | None = None,
    status: str | None = None, diameter_cm: float | None = None, rig: str | None = None,
) -> tuple[int, list[tuple[Run, int, float | None, float | None]]]:
    """Return (total, rows) where each row is (run, n_steps, min density, max density).

    The step statistics are grouped for the page's runs only, so a page costs the same
    whatever the store holds.  ``diameter_cm`` matches within 1e-6 cm; ``rig`` is the rig profile's name.
    """
    query, count = select(Run), select(func.count(Run.id))
    conditions: list[ColumnElement[bool]] = []
    if excluded is not None:
        conditions.append(Run.excluded.is_(excluded))
    if source is not None:
        conditions.append(Run.source == source)
    if status is not None:
        conditions.append(Run.status == status)
    if diameter_cm is not None:
        conditions.append(Run.diameter_cm.between(diameter_cm - 1e-6, diameter_cm + 1e-6))
    if rig is not None:
        conditions.append(Run.rig_id.in_(select(Rig.id).where(Rig.name == rig)))
    if conditions:
        query, count = query.where(*conditions), count.where(*conditions)
    total = session.scalar(count) or 0
    runs = list(session.scalars(query.order_by(Run.id).limit(limit).offset(offset)))
    stats: dict[int, tuple[int, float | None, float | None]] = {
        run_id: (n, lo, hi) for run_id, n, lo, hi in session.execute(
            select(Step.run_id, func.count(Step.id), func.min(Step.density_g_cm3), func.max(Step.density_g_cm3))
            .where(Step.run_id.in_([run.id for run in runs])).group_by(Step.run_id))} if runs else {}
    rows = []
    for run in runs:
        n_steps, density_min, density_max = stats.get(run.id, (0, None, None))
        rows.append((run, n_steps, density_min, density_max))
    return total, rows


def run_events(session: Session, run_id: int) -> list[RunEvent]:
    """Return the run's audit trail, oldest first."""
    return list(session.scalars(select(RunEvent).where(RunEvent.run_id == run_id).order_by(RunEvent.id)))


def payload_digest(payload: dict) -> str:
    """Return the SHA-256 of a canonical JSON rendering of an uploaded run."""
    return hashlib.sha256(json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def add_api_run(session: Session, header: dict, steps: list[dict], digest: str) -> tuple[Run, RunEvent | None]:
    """Store a run posted over REST; return (run, its audit event if it was created now, else None).

    Flushes; the caller's transaction commits.

    The run, its steps and its audit event are added in the caller's one transaction, so they
    commit together or not at all (no savepoint: under pysqlite's own transaction handling a
    savepoint's release could commit by itself).  Idempotent on ``client_id``: the same
    payload again returns the stored run (and no event); a different payload under a
    used id raises ClientIdConflict.  Two uploads racing from different processes: the
    loser's flush raises IntegrityError, which rolls back its whole transaction; the caller
    (``service.writes.WriteQueue``) runs it again and then it finds the winner's run.
    """
    existing = session.scalar(select(Run).where(Run.client_id == header["client_id"]))
    if existing is not None:
        return _same_upload(existing, digest), None
    now = utc_now()
    header = {**header, "started_at_utc": _naive_utc(header.get("started_at_utc")) or now,
              "ended_at_utc": _naive_utc(header.get("ended_at_utc")) or now}
    # an uploaded run is whole: its steps are all it was planned to have ("steps 3/3", not "3/None")
    run = Run(**header, source="api", steps_planned=len(steps),
              config_json=json.dumps({"uploaded_via": "POST /runs", "payload_sha256": digest}))
    session.add(run)
    session.flush()
    if steps:  # one executemany: the ORM's unit of work costs more than the rows for append-only steps
        session.execute(insert(Step), [{**step, "run_id": run.id, "completed_at_utc": now} for step in steps])
    event = RunEvent(run_id=run.id, at_utc=now, kind="status", detail=f"{run.status}: uploaded via POST /runs")
    session.add(event)
    session.flush()
    return run, event


def _naive_utc(moment: datetime | None) -> datetime | None:
    """Return ``moment`` as naive UTC (the store's convention); naive input is taken as UTC."""
    if moment is None or moment.tzinfo is None:
        return moment
    return moment.astimezone(UTC).replace(tzinfo=None)


def _same_upload(run: Run, digest: str) -> Run:
    stored = json.loads(run.config_json or "{}").get("payload_sha256")
    if stored != digest:
        raise ClientIdConflict(run.client_id, run.id)
    return run


TERMINAL_STATUSES = (RunStatus.COMPLETED.value, RunStatus.ABORTED.value, RunStatus.FAILED.value)

