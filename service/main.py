"""The app factory: ``create_app(settings)``; ``uvicorn --factory service.main:create_app`` uses the env.

No module-level app, engine or settings: everything is built here and hung on ``app.state``.
The lifespan starts the store watcher (new runs from ``daq`` -> new cache generation -> SSE)
and stops it, closing every SSE stream, on shutdown.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import AsyncIterator

from fastapi import FastAPI
from sqlalchemy.orm import sessionmaker

from daq.store import make_engine

from . import __version__, repository
from .cache import AnalysisCache
from .errors import register_exception_handlers
from .http import auth
from .http.caching import ServeCached
from .http.gate import Gate
from .http.headers import API_HEADERS, SecurityHeaders
from .http.limits import BodySizeLimit
from .http.routes import events, health, page, plan, plots, results, runs, session
from .live import Broadcaster, StoreWatcher
from .schemas import ErrorBody, ValidationErrorBody
from .settings import Settings
from .store_check import StoreCheck, StoreWarning
from .writes import WriteQueue

log = logging.getLogger(__name__)

DESCRIPTION = """Ensemble averages, live model fits (Janssen, OSL, IFE, empirical) and overload
predictions for granular-column experiments, computed from the run store that `daq` writes.
Units are in every field name (`mass_total_g`, `density_g_cm3`, ...). Writes need
`Authorization: Bearer <SILOLAB_TOKEN>`; reads are open unless `SILOLAB_OPEN_READS=0`, and then
need the same header or the cookie that `POST /session` sets.  Results carry a strong `ETag`;
send it back as `If-None-Match` to get 304 while nothing changed."""

# Statuses any operation may give, whatever the route: the body-size guard (400 malformed
# Content-Length, 413), validation (422), and the token checks (401 wrong/missing, 403 none
# configured) which apply to reads too when they are closed.
COMMON_RESPONSES: dict = {
    400: {"model": ErrorBody, "description": "malformed request (e.g. a non-numeric Content-Length)"},
    401: {"model": ErrorBody, "description": "missing or wrong bearer token"},
    403: {"model": ErrorBody, "description": "no token is configured, so this is refused"},
    413: {"model": ErrorBody, "description": "request body over SILOLAB_MAX_BODY_BYTES"},
    422: {"model": ValidationErrorBody, "description": "a parameter or the body is out of range, "
                                                       "or the analysis cannot run on the data"},
}


def create_app(settings: Settings | None = None) -> FastAPI:
    """Return the service for ``settings`` (default: ``Settings.from_env()``)."""
    settings = settings or Settings.from_env()
    engine = make_engine(settings.db_url, read_only=settings.read_only)
    store_check = StoreCheck(engine)
    store_check.refresh()  # a damaged store is served, with warnings, and never written (service/store_check.py)
    # Reads begin deferred (WAL: they never wait for a writer); writes go through the WriteQueue.
    session_factory = sessionmaker(engine, expire_on_commit=False)
    writes = WriteQueue(engine, settings.max_pending_writes)

    def load_runs() -> tuple[repository.RunData, ...]:
        with session_factory() as session, session.begin():
            return repository.load_runs(session)

    def fingerprint() -> tuple:
        with session_factory() as session, session.begin():
            return repository.fingerprint(session)

    cache = AnalysisCache(load_runs, hot_keys=settings.hot_keys, max_bytes=settings.cache_bytes)
    # Cache misses and database reads wait on the event loop, bounded (service/http/gate.py).
    computations = Gate("computations", slots=1, max_waiting=settings.max_queued_computations,
                        max_wait_s=settings.max_queue_s)
    reads = Gate("database reads", slots=settings.read_slots, max_waiting=settings.max_queued_reads,
                 max_wait_s=None)
    broadcaster = Broadcaster()
    watcher = StoreWatcher(cache, fingerprint, broadcaster, settings.poll_s)

    @contextlib.asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        task = asyncio.create_task(watcher.run(), name="silolab-store-watcher")
        try:
            yield
        finally:
            broadcaster.close()
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            await asyncio.to_thread(watcher.close)
            writes.close()
            engine.dispose()

    app = FastAPI(title="silolab", version=__version__, description=DESCRIPTION, lifespan=lifespan,
                  responses=COMMON_RESPONSES)
    app.state.settings, app.state.engine, app.state.session_factory = settings, engine, session_factory
    app.state.fingerprint = fingerprint
    app.state.cache, app.state.broadcaster, app.state.watcher = cache, broadcaster, watcher
    app.state.writes = writes
    app.state.store_check = store_check
    app.state.computations, app.state.reads = computations, reads
    register_exception_handlers(app)
    for module in (health, runs, results, plan, plots, events, session, page):
        app.include_router(module.router)
    # Added innermost first.  Outermost, the cached-reply bypass: a hit touches nothing else
    # (it sends the security headers itself; a GET it answers has no body to limit).
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(SecurityHeaders)
    app.add_middleware(ServeCached, cache=cache, extra_headers=API_HEADERS,
                       read_allowed=lambda authorization, cookie: auth.read_allowed(settings, authorization, cookie))
    app.add_middleware(StoreWarning, check=store_check)  # outermost: cached replies carry it too
    return app
