"""Liveness and what the service is connected to."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from sqlalchemy.engine import make_url

from .. import __version__, analysis
from ..schemas import Health
from .results import campaign

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health)
async def health(request: Request) -> Health:
    """``ok`` with the database (password hidden), the cache generation and the run count."""
    state = request.app.state
    summary = await run_in_threadpool(campaign, state.cache)
    return Health(status="ok", version=__version__,
                  database=make_url(state.settings.db_url).render_as_string(hide_password=True),
                  generation=state.cache.generation, n_runs=summary["n_runs"],
                  writes_enabled=bool(state.settings.token), models=list(analysis.available_models()))
