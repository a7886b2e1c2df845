"""The client's logic without I/O, shared by ``Client`` and ``AsyncClient``.

Each method of the client is a *plan*: a generator that yields what to do next and is sent
back what came of it.  The two clients only execute the actions (``sync.py`` with
``httpx.Client`` and ``time.sleep``, ``aio.py`` with ``httpx.AsyncClient`` and
``asyncio.sleep``); everything else -- query encoding, paging, ETag revalidation, retries
after 503 and dropped connections, the error mapping, the SSE stream and its resumption --
is written once, here.

Actions a plan yields and what the executor sends back:

* ``Send``: one request; back comes a ``Reply``, or ``Dropped`` if no reply came;
* ``Sleep``: wait that long; back comes None;
* ``Open``: a streamed GET; back comes a ``Reply`` whose content is empty when the status is
  200 (the body is then read with ``Read``), or ``Dropped``;
* ``Read``: the next chunk of the open stream; back comes bytes (``b""`` at its end) or
  ``Dropped``;
* ``Close``: close the open stream; back comes None;
* ``Emit``: an item for the caller of an iterator (``runs``, ``watch``); back comes None.
"""

from __future__ import annotations

import email.utils
import json
import threading
import time
from collections import OrderedDict
from collections.abc import Generator, Iterable, Mapping
from dataclasses import dataclass
from datetime import datetime
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from ..schemas import Health, RunCreate, RunList, RunRead
from ..schemas.events import GapEvent, UpdateEvent
from ..schemas.results import CampaignRead, EnsembleRead, FitsRead, PredictionsRead
from .errors import ServiceError, ServiceUnreachable, error_from_reply
from .sse import SseParser

M = TypeVar("M", bound=BaseModel)
Params = tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class Send:
    """Send one request (``path`` relative to the base URL)."""

    method: str
    path: str
    params: Params = ()
    json: Any = None
    headers: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class Reply:
    """What came back: status, headers (a case-insensitive mapping) and body."""

    status: int
    headers: Mapping[str, str]
    content: bytes


@dataclass(frozen=True)
class Dropped:
    """No reply: the connection failed, timed out or was cut; ``reason`` says how."""

    reason: str


@dataclass(frozen=True)
class Sleep:
    """Wait ``seconds`` before the next action."""

    seconds: float


@dataclass(frozen=True)
class Open:
    """Start a streamed request; reading may wait up to ``read_timeout_s`` for each chunk."""

    send: Send
    read_timeout_s: float


@dataclass(frozen=True)
class Read:
    """Read the next chunk of the open stream."""


@dataclass(frozen=True)
class Close:
    """Close the open stream."""


@dataclass(frozen=True)
class Emit:
    """Hand ``value`` to the caller of an iterator."""

    value: Any


Action = Send | Sleep | Open | Read | Close | Emit
Outcome = Reply | Dropped | bytes | None
Plan = Generator[Action, Any, Any]
ChangeEvent = UpdateEvent | GapEvent
CHANGE_EVENTS: dict[str, type[UpdateEvent] | type[GapEvent]] = {"update": UpdateEvent, "gap": GapEvent}
ETAG_ENTRIES = 256  # replies kept for If-None-Match revalidation, least recently used dropped first
RECONNECT_S = 2.0  # until the server's own ``retry:`` arrives
# Three of the server's keep-alive comments (service.live.KEEPALIVE_S, 15 s): a silent connection
# for longer is dead, and is resumed like a dropped one.
STREAM_READ_TIMEOUT_S = 45.0


def encode_query(selection: Mapping[str, Any]) -> Params:
    """Query parameters for ``selection``: None left out, lists repeated, ``models`` as a comma list.

    Names are passed through as given, so a filter the server learns later works without a new
    client; the plans check them against the server's own OpenAPI description first.
    """
    params: list[tuple[str, str]] = []
    for name in sorted(selection):
        value = selection[name]
        if value is None:
            continue
        if name == "models" and not isinstance(value, str):
            value = ",".join(value)
        for item in (value if isinstance(value, list | tuple | set | frozenset) else (value,)):
            params.append((name, _text(item)))
    return tuple(params)


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, datetime):
        return value.isoformat()
    return str(value)


def retry_after_s(headers: Mapping[str, str], now_s: float | None = None) -> float | None:
    """``Retry-After`` in seconds (delay-seconds or an HTTP date, RFC 9110 10.2.3); None if absent or unreadable."""
    text = (headers.get("retry-after") or "").strip()
    if text.isdigit():
        return float(text)
    if not text:
        return None
    try:
        when = email.utils.parsedate_to_datetime(text)
    except (TypeError, ValueError):
        return None
    return max(0.0, when.timestamp() - (time.time() if now_s is None else now_s))


class Core:
    """The state both clients share: retry policy, ETag cache, the server's parameter lists, counters.

    Counters (for scripts that want to know, and for the benchmark): ``retried`` 503s waited
    out, ``reconnected`` dropped connections or streams resumed, ``revalidated`` 304s answered
    from the cache.
    """

    def __init__(self, *, retries: int, max_retry_after_s: float, reconnect_limit: int) -> None:
        if retries < 0 or max_retry_after_s < 0 or reconnect_limit < 0:
            raise ValueError(f"retries={retries}, max_retry_after_s={max_retry_after_s} s and "
                             f"reconnect_limit={reconnect_limit} must be >= 0")
        self.retries, self.max_retry_after_s, self.reconnect_limit = retries, max_retry_after_s, reconnect_limit
        self._etags: OrderedDict[tuple[str, Params], tuple[str, BaseModel]] = OrderedDict()
        self._lock = threading.Lock()  # a Client may be shared by threads: the cache's order must hold
        self._parameters: dict[str, frozenset[str]] | None = None  # GET path -> query names, from /openapi.json
        self.retried = self.reconnected = self.revalidated = 0

    @staticmethod
    def headers(token: str | None) -> dict[str, str]:
        """Headers sent with every request (the token goes with reads too: reads may be closed)."""
        headers = {"Accept": "application/json", "User-Agent": "silolab-client"}
        if token:
            headers["Authorization"] = f"Bearer {token}"
        return headers

    # -- one request ------------------------------------------------------------------------

    def call(self, method: str, path: str, model: type[M], *, params: Params = (), json_body: Any = None,
             idempotent: bool = True) -> Plan:
        """Plan one call returning ``model``: revalidate a GET with its ETag, wait out 503s, retry drops.

        A 503 is retried only when it says when (``Retry-After``, at most ``max_retry_after_s``):
        the service sends that for load, and nothing was done; a 503 without it (the store is
        gone) is an error at once.  A request that got no reply is sent again only if it is
        ``idempotent`` (GETs, and uploads: a second copy of a ``client_id`` is a no-op).
        """
        key = (path, params) if method == "GET" else None
        with self._lock:
            cached = self._etags.get(key) if key is not None else None
        headers = (("If-None-Match", cached[0]),) if cached is not None else ()
        attempt = 0
        while True:
            reply = yield Send(method, path, params, json_body, headers)
            if isinstance(reply, Dropped):
                if idempotent and attempt < self.retries:
                    attempt += 1
                    self.reconnected += 1
                    yield Sleep(min(0.25 * 2 ** attempt, 4.0))
                    continue
                raise ServiceUnreachable(f"{reply.reason} (after {attempt + 1} attempt(s))", method=method,
                                         path=path)
            if reply.status == 304 and cached is not None and key is not None:
                with self._lock:
                    if key in self._etags:
                        self._etags.move_to_end(key)
                    self.revalidated += 1
                return cached[1]
            wait_s = retry_after_s(reply.headers) if reply.status == 503 else None
            if wait_s is not None and attempt < self.retries and wait_s <= self.max_retry_after_s:
                attempt += 1
                self.retried += 1
                yield Sleep(wait_s)
                continue
            if reply.status >= 400 or reply.status == 304:
                raise error_from_reply(method, path, reply.status, reply.headers, reply.content, wait_s)
            value = _parse(model, reply, method, path)
            etag = reply.headers.get("etag")
            if key is not None and etag:
                with self._lock:
                    self._etags[key] = (etag, value)
                    self._etags.move_to_end(key)
                    while len(self._etags) > ETAG_ENTRIES:
                        self._etags.popitem(last=False)
            return value

    def check_selection(self, path: str, given: Iterable[str], reserved: frozenset[str] = frozenset()) -> Plan:
        """Plan: refuse (``TypeError``) a keyword that ``GET path`` does not take, by the server's /openapi.json.

        The server ignores unknown query parameters, so a misspelt filter would silently select
        everything.  Read once per client; if the description cannot be had, nothing is checked.
        """
        given = sorted(set(given) - reserved)
        if not given:
            return
        if self._parameters is None:
            reply = yield Send("GET", "/openapi.json")
            self._parameters = _query_parameters(reply) if isinstance(reply, Reply) and reply.status == 200 else {}
        allowed = self._parameters.get(path)
        if allowed is None:
            return
        unknown = [name for name in given if name not in allowed]
        if unknown:
            raise TypeError(f"GET {path} takes no selection keyword {', '.join(map(repr, unknown))}; it takes "
                            f"{', '.join(sorted(allowed - reserved))}")

    # -- the methods ------------------------------------------------------------------------

    def upload(self, run: RunCreate | Mapping[str, Any]) -> Plan:
        """Plan ``POST /runs``: stored (201) or already there with the same content (200), both a ``RunRead``."""
        body = run.model_dump(mode="json") if isinstance(run, RunCreate) else dict(run)
        return (yield from self.call("POST", "/runs", RunRead, json_body=body, idempotent=True))

    def runs(self, filters: Mapping[str, Any], page_size: int) -> Plan:
        """Plan: every run matching ``filters``, page after page, emitted one ``RunSummary`` at a time."""
        if not 1 <= page_size <= 1000:
            raise ValueError(f"page_size={page_size} is outside [1, 1000] runs")
        yield from self.check_selection("/runs", filters, frozenset({"limit", "offset"}))
        params, offset = encode_query(filters), 0
        while True:
            page = yield from self.call("GET", "/runs", RunList,
                                        params=(*params, ("limit", str(page_size)), ("offset", str(offset))))
            for run in page.runs:
                yield Emit(run)
            offset += len(page.runs)
            if not page.runs or offset >= page.total:
                return

    def run(self, run_id: int) -> Plan:
        """Plan ``GET /runs/{run_id}``."""
        return (yield from self.call("GET", f"/runs/{int(run_id)}", RunRead))

    def set_excluded(self, run_id: int, excluded: bool, reason: str) -> Plan:
        """Plan ``POST /runs/{run_id}/exclude`` or ``/include`` (not resent after a drop: each appends an event)."""
        verb = "exclude" if excluded else "include"
        return (yield from self.call("POST", f"/runs/{int(run_id)}/{verb}", RunRead, json_body={"reason": reason},
                                     idempotent=False))

    def result(self, path: str, model: type[M], selection: Mapping[str, Any]) -> Plan:
        """Plan a GET of an analysis result with the REST query's own selection keywords."""
        yield from self.check_selection(path, selection)
        return (yield from self.call("GET", path, model, params=encode_query(selection)))

    def ensemble(self, selection: Mapping[str, Any]) -> Plan:
        """Plan ``GET /ensemble``."""
        return (yield from self.result("/ensemble", EnsembleRead, selection))

    def fits(self, selection: Mapping[str, Any]) -> Plan:
        """Plan ``GET /fits``."""
        return (yield from self.result("/fits", FitsRead, selection))

    def predictions(self, selection: Mapping[str, Any]) -> Plan:
        """Plan ``GET /predictions``."""
        return (yield from self.result("/predictions", PredictionsRead, selection))

    def campaign(self) -> Plan:
        """Plan ``GET /campaign``."""
        return (yield from self.call("GET", "/campaign", CampaignRead))

    def health(self) -> Plan:
        """Plan ``GET /health``."""
        return (yield from self.call("GET", "/health", Health))

    def watch(self, last_event_id: str | None = None) -> Plan:
        """Plan: the change events of ``/events`` (``UpdateEvent``, ``GapEvent``), emitted as they come.

        The greeting (``hello``) is not emitted.  When the stream drops or ends, it is opened
        again after the server's ``retry`` delay with ``Last-Event-ID``, so the server replays what
        was missed (or sends a ``gap`` event when it cannot).  ``reconnect_limit`` reconnections
        in a row without a greeting end it with ``ServiceUnreachable``.
        """
        retry_s, failures = RECONNECT_S, 0
        while True:
            headers = [("Accept", "text/event-stream")]
            if last_event_id:
                headers.append(("Last-Event-ID", last_event_id))
            head = yield Open(Send("GET", "/events", headers=tuple(headers)), read_timeout_s=STREAM_READ_TIMEOUT_S)
            why: str
            if isinstance(head, Dropped):
                why = head.reason
            elif head.status != 200:
                wait_s = retry_after_s(head.headers) if head.status == 503 else None
                if wait_s is None or wait_s > self.max_retry_after_s:
                    raise error_from_reply("GET", "/events", head.status, head.headers, head.content, wait_s)
                why, retry_s = f"HTTP 503, Retry-After {wait_s:g} s", max(retry_s, wait_s)
            else:
                parser = SseParser()
                why = "the stream ended"
                while True:
                    chunk = yield Read()
                    if isinstance(chunk, Dropped) or not chunk:
                        why = chunk.reason if isinstance(chunk, Dropped) else why
                        break
                    for event in parser.feed(chunk):
                        if event.event == "hello":
                            failures = 0
                        elif event.event in CHANGE_EVENTS:
                            yield Emit(CHANGE_EVENTS[event.event].model_validate_json(event.data))
                        if event.id is not None:  # the position moves on once the event has been handed over
                            last_event_id = event.id
                    last_event_id = parser.last_event_id or last_event_id  # (an id may also come without data)
                    retry_s = parser.retry_s if parser.retry_s is not None else retry_s
                # (a caller that stops iterating never gets here: the executor closes the stream then)
                yield Close()
            failures += 1
            if failures > self.reconnect_limit:
                raise ServiceUnreachable(f"the event stream could not be resumed {self.reconnect_limit} times in a "
                                         f"row (last: {why})", method="GET", path="/events")
            self.reconnected += 1
            yield Sleep(retry_s)


def _parse(model: type[M], reply: Reply, method: str, path: str) -> M:
    try:
        return model.model_validate_json(reply.content)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "(the whole reply)"
        raise ServiceError(reply.status, f"the reply is not a {model.__name__} ({where}: {first['msg']}): is the "
                           "server a different silolab version?", method=method, path=path) from None


def _query_parameters(reply: Reply) -> dict[str, frozenset[str]]:
    """``{path: query parameter names}`` of every GET in an OpenAPI document."""
    try:
        paths = json.loads(reply.content)["paths"]
        return {path: frozenset(p["name"] for p in ops["get"].get("parameters", []) if p.get("in") == "query")
                for path, ops in paths.items() if "get" in ops}
    except (ValueError, KeyError, TypeError):
        return {}
