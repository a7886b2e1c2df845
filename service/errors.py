"""Domain errors of the service and their one mapping to HTTP (registered by the app factory).

Routes and the analysis raise these (or ``ValueError`` from ``models``); nothing else turns
them into status codes.  Every error body is ``{"detail": ...}`` like FastAPI's own, in one of
two declared shapes (``schemas.ErrorBody``, ``schemas.ValidationErrorBody``): a string, except
for 422, whose detail is always a list of ``{loc, msg, type}`` -- for a refused query value as
for an analysis that cannot run (``loc`` is then empty) -- so that a client parses one shape.
"""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DatabaseError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeout

from daq.store.engine import redact_url, sqlite_path, store_error
from daq.store.errors import RunNotFound, StoreError

log = logging.getLogger(__name__)


class ServiceError(Exception):
    """Base of the service's domain errors; ``status_code`` is the HTTP mapping."""

    status_code = 400


class ClientIdConflict(ServiceError):
    """409: the client_id belongs to a stored run whose content differs."""

    status_code = 409

    def __init__(self, client_id: str, run_id: int) -> None:
        super().__init__(
            f"client_id {client_id!r} is already used by run {run_id} with different content; "
            "uploads are idempotent only for identical payloads"
        )


class AnalysisInputError(ServiceError):
    """The selection cannot be analysed as asked (no data, mixed rigs, unknown model...)."""

    status_code = 422


class NotAcceptable(ServiceError):
    """406: the Accept header names no media type the resource is served as."""

    status_code = 406


class WritesDisabled(ServiceError):
    """403: the service has no token, so it refuses every write."""

    status_code = 403

    def __init__(self) -> None:
        super().__init__(
            "writes are disabled: no token is configured. Start the service with "
            "SILOLAB_TOKEN=<secret> in its environment and send 'Authorization: Bearer <secret>'"
        )


class NotAuthorised(ServiceError):
    """401: a write without the right bearer token."""

    status_code = 401


class BodyTooLarge(ServiceError):
    """413: the request body exceeds ``max_body_bytes``."""

    status_code = 413


def register_exception_handlers(app: FastAPI) -> None:
    """Map domain errors, model ValueErrors and validation errors to JSON responses."""
    app.add_exception_handler(ServiceError, _service_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(ValueError, _value_error)
    app.add_exception_handler(StoreError, _store_error)
    app.add_exception_handler(PoolTimeout, _pool_timeout)
    app.add_exception_handler(DatabaseError, _database_error)
    app.add_exception_handler(RunNotFound, _run_not_found)


async def _service_error(_request: Request, exc: Exception) -> JSONResponse:
    headers = {"WWW-Authenticate": "Bearer"} if isinstance(exc, NotAuthorised) else None
    retry_after_s = getattr(exc, "retry_after_s", None)
    if retry_after_s is not None:  # a 503 for load says when to come back (RFC 9110 10.2.3)
        headers = {"Retry-After": str(retry_after_s)}
    status = getattr(exc, "status_code", 400)
    if status == 422:
        return _unprocessable(str(exc), "analysis_input")
    return JSONResponse({"detail": str(exc)}, status_code=status, headers=headers)


def _unprocessable(message: str, kind: str) -> JSONResponse:
    return JSONResponse({"detail": [{"loc": [], "msg": message, "type": kind}]}, status_code=422)


async def _validation_error(_request: Request, exc: Exception) -> JSONResponse:
    # FastAPI's shape (a list of {loc, msg, type}) with the offending input echoed only when it
    # is small: a 5 MB body must not come back in the error.
    # Starlette types every handler with Exception; this one is registered for RequestValidationError only.
    found = exc.errors() if isinstance(exc, RequestValidationError) else []
    errors = []
    for err in found:
        item = {"loc": list(err.get("loc", ())), "msg": err.get("msg", ""), "type": err.get("type", "")}
        if len(repr(err.get("input"))) <= 200:
            item["input"] = err.get("input")
        errors.append(item)
    return JSONResponse({"detail": jsonable_encoder(errors, custom_encoder={bytes: repr})}, status_code=422)


async def _value_error(_request: Request, exc: Exception) -> JSONResponse:
    # models validate their inputs with messages naming value, range and unit: pass them on.
    log.info("rejected input: %s", exc)
    return _unprocessable(str(exc), "value_error")


async def _run_not_found(_request: Request, exc: Exception) -> JSONResponse:
    return JSONResponse({"detail": f"run {getattr(exc, 'run_id', '?')} not found"}, status_code=404)


async def _store_error(request: Request, exc: Exception) -> JSONResponse:
    # The store file deleted or replaced under the server, a damaged file: loud, and not the client's fault.
    log.error("run store: %s", exc)
    return JSONResponse({"detail": _unlocated(str(exc), request)}, status_code=503)


def _unlocated(message: str, request: Request) -> str:
    """``message`` without the store's URL or file path: the log has them, a client is not told (as /health)."""
    url = request.app.state.engine.url
    path = sqlite_path(str(url))
    for where, said in ((f"the database file {path.resolve()}" if path else None, "the run store's file"),
                        (f"the database {redact_url(url)}", "the run store"),
                        (str(path) if path else None, "the run store's file")):
        if where:
            message = message.replace(where, said)
    return message


async def _pool_timeout(_request: Request, exc: Exception) -> JSONResponse:
    # No pooled connection came free in time.  The gates (service/http/gate.py) size the work to the
    # pool so this should not happen; if it does, it is load, not a server fault: 503, retry.
    log.warning("run store: %s", exc)
    return JSONResponse({"detail": "the server is busy: no database connection came free; retry in 1 s"},
                        status_code=503, headers={"Retry-After": "1"})


async def _database_error(request: Request, exc: Exception) -> JSONResponse:
    # The driver failed under a query after the store was opened: most often a damaged page that
    # only this query reached ("malformed", sqlite3's plain DatabaseError), or a table gone, a full
    # disk, a lost server (OperationalError).  The store's fault, not the client's, and not a crash
    # of the server: 503 with one line (password hidden), one line in the log.  An integrity or
    # programming error is a bug of ours and stays a 500 with its traceback.
    if not (isinstance(exc, OperationalError) or type(exc) is DatabaseError):
        raise exc
    error = store_error(exc, request.app.state.engine.url)
    log.error("run store: %s", error)
    return JSONResponse({"detail": _unlocated(str(error), request)}, status_code=503)
