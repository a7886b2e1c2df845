"""Runs: upload a whole run (idempotent), list, read one, exclude / re-include.

Writes are ``async`` routes that hand one unit of work to the app's ``WriteQueue``
(``service/writes.py``): it runs in one transaction on the writer thread, and the response is
built inside that transaction, so what the client is told is what was committed.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from fastapi import APIRouter, Path, Query, Request, Response, status
from fastapi.exceptions import RequestValidationError
from sqlalchemy.orm import Session

from daq.store.plausibility import run_problems
from daq.store.queries import run_record

from ... import export, repository
from ...schemas import (
    ErrorBody,
    ExcludeRequest,
    RunCreate,
    RunEventRead,
    RunList,
    RunRead,
    RunSummary,
    StepRead,
    ValidationErrorBody,
)
from ..deps import Reader, Writer, in_read_session
from ..negotiation import FILES, NOT_ACCEPTABLE, negotiated

router = APIRouter(tags=["runs"])
NOT_FOUND: dict = {404: {"model": ErrorBody, "description": "no run with this id"}}
STORE_BUSY: dict = {503: {"model": ErrorBody, "description": "too many writes waiting, or the store file is gone"}}
# daq.store.RunStatus's values, spelled out for the schema (a test checks they agree)
StatusName = Literal["running", "completed", "aborted", "failed", "interrupted"]
RunId = Annotated[int, Path(ge=1, le=2**62, description="run id")]


@router.post("/runs", response_model=RunRead, status_code=status.HTTP_201_CREATED, dependencies=[Writer],
             responses={200: {"description": "the same run was already uploaded (idempotent)", "model": RunRead},
                        409: {"model": ErrorBody, "description": "client_id already used for a different run"},
                        422: {"model": ValidationErrorBody,
                              "description": "a field out of its range or of the wrong type, or a step the physics "
                                             "rules out (M_e outside [-0.5, M_t + Q + 0.5] g, a density above the "
                                             "densest packing of its grains): loc names the step's field, msg the "
                                             "value and the limit; nothing is stored"},
                        **STORE_BUSY})
async def post_run(body: RunCreate, request: Request, response: Response) -> RunRead:
    """Store a whole run from a lab script; posting the same ``client_id`` and payload again is a no-op.

    Every step is checked by the rules ``daq run`` applies (``daq.store.plausibility``) before
    anything is written."""
    _check_plausible(body)

    def work(session: Session) -> tuple[RunRead, bool]:
        payload = body.model_dump(mode="json")
        header = body.model_dump(exclude={"steps"})
        steps = _steps(body)
        run, event = repository.add_api_run(session, header, steps, repository.payload_digest(payload))
        if event is None:
            return _read(session, run), False
        # Built from the rows just written, not read back: on the one writer thread, reading the
        # steps and events again took a third of each upload's time (py-spy, bench_uploads).
        return _reply(run, steps, [event]), True

    doc, created = await request.app.state.writes.run(work)
    if created:
        request.app.state.watcher.poke()
    else:
        response.status_code = status.HTTP_200_OK
    return doc


def _check_plausible(body: RunCreate) -> None:
    """422, naming each impossible step's field with its value and limit, before anything is stored."""
    problems = run_problems(body.mass_total_g, body.overload_g, body.bead_density_g_cm3,
                            ((s.density_g_cm3, s.mass_apparent_g) for s in body.steps))
    if problems:
        raise RequestValidationError([
            {"loc": ("body", *(int(p) if p.isdigit() else p for p in _path(found.field))), "msg": found.message,
             "type": "implausible", "input": found.value, "ctx": {"limit": found.limit}}
            for found in problems[:MAX_REPORTED]])


MAX_REPORTED = 20  # a 10 000-step upload with every step wrong gets the first ones, not a 1 MB reply


def _path(field: str) -> list[str]:
    """``steps[3].mass_apparent_g`` -> ``['steps', '3', 'mass_apparent_g']``."""
    return field.replace("[", ".").replace("]", "").split(".")


def _steps(body: RunCreate) -> list[dict]:
    """Fill the documented defaults: running tap sum, height from M_t and density, plate position."""
    area_cm2 = math.pi * (body.diameter_cm / 2.0) ** 2
    steps, taps_total, lowered_um = [], 0, 0.0
    for index, step in enumerate(body.steps):
        taps_total += step.taps
        lowered_um += step.lower_um
        row = step.model_dump()
        row["step_index"] = index
        row["taps_total"] = step.taps_total if step.taps_total is not None else taps_total
        if step.height_mm is None:
            row["height_mm"] = 10.0 * body.mass_total_g / (step.density_g_cm3 * area_cm2)
        if step.plate_position_um is None:
            row["plate_position_um"] = -lowered_um
        steps.append(row)
    return steps


BUSY: dict = {503: {"model": ErrorBody, "description": "too many reads waiting (see Retry-After), or the store "
                                                   "file is gone"}}


@router.get("/runs", response_model=RunList, dependencies=[Reader], responses=BUSY)
async def list_runs(request: Request,
                    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
                    offset: Annotated[int, Query(ge=0, le=2**62)] = 0,
                    excluded: Annotated[bool | None, Query(description="only excluded (true) or included (false)")]
                    = None,
                    source: Annotated[Literal["daq", "api"] | None, Query(
                        description="'daq' (acquired by daq run) or 'api' (uploaded with POST /runs)")] = None,
                    status: Annotated[StatusName | None, Query(description="only runs with this status")] = None,
                    diameter_cm: Annotated[float | None, Query(ge=0.1, le=1000.0, allow_inf_nan=False,
                                                               description="only runs from this tube (cm)")] = None,
                    rig: Annotated[str | None, Query(min_length=1, max_length=100,
                                                     description="only runs acquired on this rig profile")] = None,
                    ) -> RunList:
    """List runs (oldest first) with their step count and density span."""

    def work(session: Session) -> RunList:
        total, rows = repository.list_runs(session, limit=limit, offset=offset, excluded=excluded, source=source,
                                           status=status, diameter_cm=diameter_cm, rig=rig)
        runs = [_summary(run, n, lo, hi) for run, n, lo, hi in rows]
        return RunList(total=total, limit=limit, offset=offset, runs=runs)

    return await in_read_session(request, work)


def _summary(run, n: int, lo: float | None, hi: float | None) -> RunSummary:
    summary = RunSummary.model_validate(run)
    return summary.model_copy(update={"n_steps": n, "density_min_g_cm3": lo, "density_max_g_cm3": hi})


@router.get("/runs/{run_id}", response_model=RunRead, dependencies=[Reader],
            responses={200: FILES, **NOT_FOUND, **NOT_ACCEPTABLE, **BUSY})
async def get_run(run_id: RunId, request: Request) -> RunRead | Response:
    """One run with every step and its audit trail; as CSV (its steps) or netCDF by ``Accept``."""
    media = negotiated(request)
    if media == export.JSON:
        return await in_read_session(request, lambda session: _read(session, repository.get_run(session, run_id)))

    def work(session: Session) -> tuple[bytes, str]:
        record = run_record(session, run_id, readings=False)
        return export.render(export.run_document(record), media, leading=[("run_id", record["id"])])

    body, media_type = await in_read_session(request, work)
    return Response(body, media_type=media_type, headers={"Vary": "Accept"})


@router.post("/runs/{run_id}/exclude", response_model=RunRead, dependencies=[Writer],
             responses={**NOT_FOUND, **STORE_BUSY})
async def exclude_run(run_id: RunId, body: ExcludeRequest, request: Request) -> RunRead:
    """Leave a run out of every ensemble and fit; the run and the reason stay in the store."""
    return await _set_excluded(request, run_id, excluded=True, reason=body.reason)


@router.post("/runs/{run_id}/include", response_model=RunRead, dependencies=[Writer],
             responses={**NOT_FOUND, **STORE_BUSY})
async def include_run(run_id: RunId, body: ExcludeRequest, request: Request) -> RunRead:
    """Undo an exclusion (the audit trail keeps both events)."""
    return await _set_excluded(request, run_id, excluded=False, reason=body.reason)


async def _set_excluded(request: Request, run_id: int, *, excluded: bool, reason: str) -> RunRead:
    def work(session: Session) -> RunRead:
        return _read(session, repository.set_excluded(session, run_id, excluded=excluded, reason=reason))

    doc = await request.app.state.writes.run(work)
    request.app.state.watcher.poke()
    return doc


def _read(session, run) -> RunRead:
    return _reply(run, run.steps, repository.run_events(session, run.id))


def _reply(run, steps, events) -> RunRead:
    """The run with ``steps`` (rows or dicts, in order) and ``events`` (its audit trail)."""
    columns = {name: getattr(run, name) for name in RunRead.model_fields
               if name not in ("steps", "events", "n_steps", "density_min_g_cm3", "density_max_g_cm3")}
    densities = [s["density_g_cm3"] if isinstance(s, dict) else s.density_g_cm3 for s in steps]
    return RunRead.model_validate({
        **columns, "steps": [StepRead.model_validate(s) for s in steps], "n_steps": len(steps),
        "density_min_g_cm3": min(densities, default=None), "density_max_g_cm3": max(densities, default=None),
        "events": [RunEventRead.model_validate(e) for e in events]})
