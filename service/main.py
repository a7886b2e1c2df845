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
from .limits import BodySizeLimit
from .live import Broadcaster, StoreWatcher
from .routes import events, health, page, plots, results, runs
from .settings import Settings

log = logging.getLogger(__name__)

DESCRIPTION = """Ensemble averages, live model fits (Janssen, OSL, IFE, empirical) and overload
predictions for granular-column experiments, computed from the run store that `daq` writes.
Units are in every field name (`mass_total_g`, `density_g_cm3`, ...). Writes need
`Authorization: Bearer <SILOLAB_TOKEN>`; reads are open unless `SILOLAB_OPEN_READS=0`."""


def create_app(settings: Settings | None = None) -> FastAPI:
    """Return the service for ``settings`` (default: ``Settings.from_env()``)."""
    settings = settings or Settings.from_env()
    engine = make_engine(settings.db_url)
    session_factory = sessionmaker(engine, expire_on_commit=False)

    def load_runs() -> tuple[repository.RunData, ...]:
        with session_factory() as session, session.begin():
            return repository.load_runs(session)

    def fingerprint() -> tuple:
        with session_factory() as session, session.begin():
            return repository.fingerprint(session)

    cache = AnalysisCache(load_runs, hot_keys=settings.hot_keys)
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
            engine.dispose()

    app = FastAPI(title="silolab", version=__version__, description=DESCRIPTION, lifespan=lifespan)
    app.state.settings, app.state.engine, app.state.session_factory = settings, engine, session_factory
    app.state.cache, app.state.broadcaster, app.state.watcher = cache, broadcaster, watcher
    register_exception_handlers(app)
    for module in (health, runs, results, plots, events, page):
        app.include_router(module.router)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    return app
