"""Liveness and what the service is connected to (the kind of store, never its path or password)."""

from __future__ import annotations

import logging
from typing import Literal

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from sqlalchemy.engine import make_url

from daq.store.engine import store_file_state

from ... import __version__, analysis
from ...schemas import CacheHealth, DatabaseHealth, GateHealth, Health
from ..query import campaign

router = APIRouter(tags=["health"])
log = logging.getLogger(__name__)


@router.get("/health", response_model=Health,
            responses={503: {"model": Health, "description": "the run store cannot be read, or is damaged"}})
async def health(request: Request) -> Health | JSONResponse:
    """``ok`` with the kind of database, the cache generation and the run count; 503 if the store is
    unreadable, or ``damaged`` (SQLite ``PRAGMA quick_check``, run again when the file changed)."""
    state = request.app.state
    kind = make_url(state.settings.db_url).get_backend_name()
    file_problem = store_file_state(state.engine)  # deleted or replaced under us: never "ok"
    n_runs, ok = 0, False
    if file_problem is None:  # a deleted file is not read again: SQLite would create an empty one at its path
        try:
            await run_in_threadpool(state.fingerprint)  # a real read now, not a cached result
            n_runs = (await run_in_threadpool(campaign, state.cache)).n_runs
            ok = True
        except Exception as exc:  # the reason goes to the log; the reply names no path
            log.warning("health: the run store cannot be read: %s", exc)
    damage = await run_in_threadpool(state.store_check.refresh) if ok else None
    status: Literal["ok", "unavailable", "damaged"] = "unavailable" if not ok else "damaged" if damage else "ok"
    doc = Health(status=status, version=__version__, database=DatabaseHealth(kind=kind, ok=ok),
                 read_only=state.settings.read_only, store_file=file_problem, store_damage=damage,
                 cache=CacheHealth(entries=len(state.cache), bytes=state.cache.nbytes,
                                   max_bytes=state.cache.max_bytes),
                 generation=state.cache.generation, n_runs=n_runs,
                 writes_enabled=bool(state.settings.token) and not state.settings.read_only and not damage,
                 models=list(analysis.available_models()),
                 computations=GateHealth(**state.computations.stats()), reads=GateHealth(**state.reads.stats()))
    return doc if doc.status == "ok" else JSONResponse(doc.model_dump(mode="json"), status_code=503)
