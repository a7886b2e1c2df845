"""``Client``: the blocking client, executing the plans of ``core`` with ``httpx.Client``."""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping
from types import TracebackType
from typing import Any

import httpx

from ..schemas import RunCreate, RunRead, RunSummary
from ..schemas.results import CampaignRead, EnsembleRead, FitsRead, PredictionsRead
from .core import ChangeEvent, Close, Core, Dropped, Emit, Open, Outcome, Plan, Read, Reply, Send, Sleep

INCLUDE_REASON = "included again from a lab script (silolab client)"


class Client:
    """A silolab service at ``base_url``, e.g. ``http://127.0.0.1:8000``; use it as a context manager.

    ``token`` is the service's ``SILOLAB_TOKEN`` (needed to write, and to read when reads are
    closed).  ``timeout_s`` bounds each request (a cold OSL fit may take seconds); ``retries``
    how many times a request is sent again after a 503 with ``Retry-After`` (waiting as told,
    at most ``max_retry_after_s`` each) or, for reads and uploads, after a dropped connection;
    ``reconnect_limit`` how many failed reconnections in a row end ``watch()``.  ``transport``
    is passed to httpx (e.g. ``httpx.ASGITransport(app)`` or ``httpx.MockTransport``).

    Every result is the service's own response model (``service.schemas``,
    ``service.schemas.results``).  A repeated read sends the last ``ETag`` as ``If-None-Match``
    and, on 304, returns the very object it returned before: treat results as read-only.  An
    error reply raises ``ServiceError``.
    """

    def __init__(self, base_url: str, token: str | None = None, *, timeout_s: float = 60.0, retries: int = 3,
                 max_retry_after_s: float = 30.0, reconnect_limit: int = 10,
                 transport: httpx.BaseTransport | None = None) -> None:
        self._core = Core(retries=retries, max_retry_after_s=max_retry_after_s, reconnect_limit=reconnect_limit)
        self._timeout_s = timeout_s
        self._http = httpx.Client(base_url=base_url, headers=Core.headers(token), timeout=timeout_s,
                                  transport=transport)

    def __enter__(self) -> Client:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Close the connections."""
        self._http.close()

    @property
    def stats(self) -> dict[str, int]:
        """503s waited out (``retried``), connections resumed (``reconnected``), 304s reused (``revalidated``)."""
        return {"retried": self._core.retried, "reconnected": self._core.reconnected,
                "revalidated": self._core.revalidated}

    # -- the methods (each runs one plan of core.Core) --------------------------------------

    def upload(self, run: RunCreate | Mapping[str, Any]) -> RunRead:
        """Store ``run`` (``POST /runs``); uploading the same ``client_id`` and content again returns the stored run."""
        return self._call(self._core.upload(run))

    def runs(self, *, page_size: int = 100, **filters: Any) -> Iterator[RunSummary]:
        """Every run matching ``filters`` (the query of ``GET /runs``: ``excluded=``, ``source=``, ...), oldest
        first, fetched ``page_size`` at a time."""
        return self._iterate(self._core.runs(filters, page_size))

    def run(self, run_id: int) -> RunRead:
        """One run with its steps and audit trail (``GET /runs/{run_id}``)."""
        return self._call(self._core.run(run_id))

    def exclude(self, run_id: int, *, reason: str) -> RunRead:
        """Leave a run out of every ensemble and fit, saying why (kept in its audit trail)."""
        return self._call(self._core.set_excluded(run_id, True, reason))

    def include(self, run_id: int, *, reason: str = INCLUDE_REASON) -> RunRead:
        """Undo an exclusion (the audit trail keeps both)."""
        return self._call(self._core.set_excluded(run_id, False, reason))

    def ensemble(self, **selection: Any) -> EnsembleRead:
        """``GET /ensemble`` with the REST query's keywords: ``density_g_cm3=``, ``overload_g=``, ..."""
        return self._call(self._core.ensemble(selection))

    def fits(self, **selection: Any) -> FitsRead:
        """``GET /fits``: as ``ensemble``, plus ``models=[...]`` and ``intervals=``."""
        return self._call(self._core.fits(selection))

    def predictions(self, **selection: Any) -> PredictionsRead:
        """``GET /predictions``: as ``fits``, plus ``mass_total_g=[...]`` (g)."""
        return self._call(self._core.predictions(selection))

    def campaign(self) -> CampaignRead:
        """``GET /campaign``: what the store holds and the suggested target density."""
        return self._call(self._core.campaign())

    def watch(self, *, last_event_id: str | None = None) -> Iterator[ChangeEvent]:
        """The store's changes as they happen (``UpdateEvent``, or ``GapEvent`` when some could not be
        replayed after a drop), forever; resumes by itself after a dropped connection."""
        return self._iterate(self._core.watch(last_event_id))

    # -- executing plans --------------------------------------------------------------------

    def _call(self, plan: Plan) -> Any:
        outcome: Outcome = None
        stream = _Stream()
        try:
            while True:
                try:
                    action = plan.send(outcome)
                except StopIteration as done:
                    return done.value
                if isinstance(action, Emit):
                    raise RuntimeError(f"a single call's plan emitted {action.value!r}")  # a bug of ours
                outcome = self._do(action, stream)
        finally:
            stream.close()

    def _iterate(self, plan: Plan) -> Iterator[Any]:
        outcome: Outcome = None
        stream = _Stream()
        try:
            while True:
                try:
                    action = plan.send(outcome)
                except StopIteration:
                    return
                if isinstance(action, Emit):
                    yield action.value
                    outcome = None
                else:
                    outcome = self._do(action, stream)
        finally:
            stream.close()
            plan.close()

    def _do(self, action: Any, stream: _Stream) -> Outcome:
        if isinstance(action, Send):
            try:
                r = self._http.request(action.method, action.path, params=action.params, json=action.json,
                                       headers=dict(action.headers))
            except httpx.TransportError as exc:
                return Dropped(_describe(exc))
            return Reply(r.status_code, r.headers, r.content)
        if isinstance(action, Sleep):
            time.sleep(action.seconds)
            return None
        if isinstance(action, Open):
            request = self._http.build_request(
                action.send.method, action.send.path, params=action.send.params, headers=dict(action.send.headers),
                timeout=httpx.Timeout(self._timeout_s, read=action.read_timeout_s))
            try:
                response = self._http.send(request, stream=True)
                if response.status_code != 200:
                    response.read()
                    response.close()
                    return Reply(response.status_code, response.headers, response.content)
            except httpx.TransportError as exc:
                return Dropped(_describe(exc))
            stream.open(response)
            return Reply(200, response.headers, b"")
        if isinstance(action, Read):
            return stream.read()
        if isinstance(action, Close):
            stream.close()
            return None
        raise TypeError(f"not an action: {action!r}")


class _Stream:
    """The one streamed response a plan may hold open."""

    def __init__(self) -> None:
        self._response: httpx.Response | None = None
        self._chunks: Iterator[bytes] | None = None

    def open(self, response: httpx.Response) -> None:
        self.close()
        self._response, self._chunks = response, response.iter_bytes()

    def read(self) -> bytes | Dropped:
        if self._chunks is None:
            return b""
        try:
            return next(self._chunks, b"")
        except httpx.TransportError as exc:
            return Dropped(_describe(exc))

    def close(self) -> None:
        response, self._response, self._chunks = self._response, None, None
        if response is not None:
            response.close()


def _describe(exc: httpx.TransportError) -> str:
    """One line for a failed connection: what failed, and where."""
    where = ""
    try:
        where = f" ({exc.request.method} {exc.request.url})"
    except RuntimeError:  # an exception raised before a request existed has none
        pass
    return f"{type(exc).__name__}: {exc or 'no detail'}{where}"
