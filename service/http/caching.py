"""Cached replies at the HTTP edge: strong ETags, ``If-None-Match`` -> 304, and a router bypass.

The routes validate the query, compute (or find) the result and file the finished reply under
the exact request URL (``AnalysisCache.remember_url``).  ``ServeCached`` is plain ASGI in front
of FastAPI: a later GET of the same path and query string in the same generation is answered
from those bytes without routing, dependency injection, query validation or serialization,
which is most of the cost of a cached GET.  It checks the read permission exactly as the
route would; anything it cannot answer (no entry, a stale generation, a refused read) goes on
to FastAPI unchanged, which gives the proper reply or error.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from fastapi import Request, Response
from starlette.requests import cookie_parser

from ..cache import AnalysisCache, CachedReply
from . import auth
from .negotiation import VARY

CACHE_CONTROL = "no-cache"  # clients may keep a copy but must revalidate (cheap: a 304)


def etag_matches(if_none_match: str | None, etag: str) -> bool:
    """RFC 9110 13.1.2: ``*`` or any listed tag equal to ``etag`` under weak comparison."""
    if not if_none_match:
        return False
    bare = etag.removeprefix("W/")
    for tag in if_none_match.split(","):
        tag = tag.strip()
        if tag == "*" or tag.removeprefix("W/") == bare:
            return True
    return False


def reply_headers(reply: CachedReply) -> dict[str, str]:
    """The ETag and Cache-Control headers that go with a cached reply, and its own (``Vary``)."""
    return {"ETag": reply.etag, "Cache-Control": CACHE_CONTROL, **dict(reply.headers)}


def accept_header(scope) -> bytes:
    """The request's raw Accept header (``b""`` if none): part of the URL cache's key."""
    for name, value in scope["headers"]:
        if name == b"accept":
            return value
    return b""


def respond(request: Request, reply: CachedReply) -> Response:
    """The route-side reply: 304 if the client holds this ETag, else the cached bytes."""
    request.app.state.cache.remember_url(request.url.path, request.scope["query_string"], reply,
                                         accept_header(request.scope))
    if etag_matches(request.headers.get("if-none-match"), reply.etag):
        return Response(status_code=304, headers=reply_headers(reply))
    return Response(reply.body, media_type=reply.media_type, headers=reply_headers(reply))


class ServeCached:
    """ASGI middleware answering GETs whose exact URL has a fresh cached reply."""

    def __init__(self, app, cache: AnalysisCache, read_allowed: Callable[[str | None, str | None], bool],
                 extra_headers: list[tuple[bytes, bytes]]) -> None:
        self.app = app
        self.cache = cache
        self.read_allowed = read_allowed
        self.extra_headers = extra_headers  # it sits outside SecurityHeaders: it adds them itself

    async def __call__(self, scope, receive, send) -> None:
        """ASGI entry: answer a GET from the URL cache (200 or 304) when allowed, else pass it on."""
        if scope["type"] == "http" and scope["method"] == "GET":
            reply = self.cache.peek_url(scope["path"], scope["query_string"], accept_header(scope))
            if reply is not None:
                authorization = cookie = if_none_match = None
                for name, value in scope["headers"]:
                    if name == b"if-none-match":
                        if_none_match = value.decode("latin-1")
                    elif name == b"authorization":
                        authorization = value.decode("latin-1")
                    elif name == b"cookie":
                        cookie = cookie_parser(value.decode("latin-1")).get(auth.COOKIE)
                if self.read_allowed(authorization, cookie):
                    await _send(send, reply, etag_matches(if_none_match, reply.etag), self.extra_headers)
                    return
        await self.app(scope, receive, send)


async def _send(send, reply: CachedReply, not_modified: bool,
                extra: list[tuple[bytes, bytes]]) -> None:
    headers = [(b"etag", reply.etag.encode()), (b"cache-control", CACHE_CONTROL.encode()), *extra,
               *((name.lower().encode(), value.encode()) for name, value in reply.headers)]
    if not_modified:
        await send({"type": "http.response.start", "status": 304, "headers": headers})
        await send({"type": "http.response.body", "body": b""})
        return
    headers += [(b"content-type", reply.media_type.encode()), (b"content-length", str(len(reply.body)).encode())]
    await send({"type": "http.response.start", "status": 200, "headers": headers})
    await send({"type": "http.response.body", "body": reply.body})


async def cached_json(request: Request, key: tuple, compute, *, vary: bool = False) -> Response:
    """Serve fresh cached bytes straight from the event loop; compute a miss once, admitted by the gate.

    Identical misses meanwhile join that one computation; too many distinct ones waiting get
    503 with ``Retry-After`` (``service/http/gate.py``).
    """
    cache: AnalysisCache = request.app.state.cache
    reply: CachedReply | None = cache.peek(("json", key))
    if reply is None:
        reply = await request.app.state.computations.run(lambda: cache.get_json(key, compute),
                                                         key=(cache.generation, "json", key))
    if vary:  # a negotiated resource: its JSON says so too, for caches between us and the client
        reply = dataclasses.replace(reply, headers=VARY)
    return respond(request, reply)
