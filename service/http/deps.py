"""Request helpers: one read transaction per request (in one worker call), and the bearer-token checks."""

from __future__ import annotations

import hmac
from collections.abc import Callable
from typing import TypeVar

from fastapi import Depends, Request
from fastapi.concurrency import run_in_threadpool
from sqlalchemy.orm import Session

from ..errors import NotAuthorised, WritesDisabled
from ..settings import Settings
from ..writes import ReadOnlyService
from . import auth

T = TypeVar("T")


async def in_read_session(request: Request, work: Callable[[Session], T]) -> T:
    """Return ``work(session)``, run in one read transaction (a deferred ``BEGIN``: readers never wait
    for writers) inside one worker-thread call, admitted by ``app.state.reads`` (``service/http/gate.py``).

    Not a ``yield`` dependency: its teardown would need a second worker call to give the
    connection back, and under a burst the workers all waited for connections held by
    teardowns waiting for workers.  Build the reply inside ``work`` (lazy loads need the session).
    Writes do not come through here: they go to ``app.state.writes`` (``service/writes.py``).
    """
    factory = request.app.state.session_factory

    def call() -> T:
        with factory() as session, session.begin():
            return work(session)

    return await request.app.state.reads.run(call)


def _bearer(request: Request) -> str | None:
    scheme, _, credentials = request.headers.get("authorization", "").partition(" ")
    return credentials.strip() if scheme.lower() == "bearer" and credentials.strip() else None


def _check_token(settings: Settings, request: Request) -> None:
    given = _bearer(request)
    if given is None:
        raise NotAuthorised("missing 'Authorization: Bearer <token>' header")
    if not hmac.compare_digest(given.encode(), (settings.token or "").encode()):
        raise NotAuthorised("the bearer token is not valid")


async def require_writer(request: Request) -> None:
    """Allow a write only with the configured token; on a read-only store or with no token, refuse (403);
    on a damaged store (``PRAGMA quick_check``, checked again if the file changed), 503."""
    settings: Settings = request.app.state.settings
    if settings.read_only:
        raise ReadOnlyService()
    if not settings.token:
        raise WritesDisabled()
    _check_token(settings, request)
    check = request.app.state.store_check
    await run_in_threadpool(check.refresh)
    check.refuse_writes()


async def require_reader(request: Request) -> None:
    """Allow reads freely unless the operator closed them (``SILOLAB_OPEN_READS=0``).

    Closed reads accept the bearer token or a read-session cookie (``service.http.auth``).
    """
    settings: Settings = request.app.state.settings
    if settings.open_reads:
        return
    if not settings.token:
        raise WritesDisabled()
    if auth.session_valid(settings, request.cookies.get(auth.COOKIE)):
        return
    _check_token(settings, request)


Writer = Depends(require_writer)
Reader = Depends(require_reader)
