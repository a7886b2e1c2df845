"""OpenAPI entries the result routes share: their 200 (ETag), 304, 422 and 503 (busy) replies."""

from __future__ import annotations

from ..schemas import ErrorBody
from .negotiation import FILES, NOT_ACCEPTABLE


def result_responses(model: type, *, files: bool = False) -> dict:
    """OpenAPI entry for a route that serves cached JSON bytes shaped like ``model`` (and, with ``files``,
    CSV and netCDF by content negotiation)."""
    doc: dict = {200: {"model": model, "headers": ETAG_HEADER},
                 304: {"description": "not modified: the `If-None-Match` ETag is still current",
                       "headers": ETAG_HEADER},
                 422: {"description": "bad query, unknown model, or no data to choose rho*"}, **BUSY}
    if files:
        doc[200] = {**doc[200], **FILES}
        doc.update(NOT_ACCEPTABLE)
    return doc


BUSY: dict = {503: {"model": ErrorBody, "headers": {"Retry-After": {
    "description": "seconds after which the request should succeed (sent when the service is busy)",
    "schema": {"type": "integer"}}},
    "description": "busy: too many distinct uncached results are waiting to be computed; retry after "
                   "Retry-After seconds (or the store file is gone)"}}
ETAG_HEADER = {"ETag": {"description": "strong entity tag of the body; send it back as `If-None-Match`",
                        "schema": {"type": "string"}}}
