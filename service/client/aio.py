"""``AsyncClient``: ``Client``'s methods, awaitable, executing the same plans of ``core`` with ``httpx.AsyncClient``."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Mapping
from types import TracebackType
from typing import Any

import httpx

from ..schemas import RunCreate, RunRead, RunSummary
from ..schemas.results import CampaignRead, EnsembleRead, FitsRead, PredictionsRead
from .core import ChangeEvent, Close, Core, Dropped, Emit, Open, Outcome, Plan, Read, Reply, Send, Sleep
from .sync import INCLUDE_REASON, _describe


class AsyncClient:
    """``Client`` for asyncio: the same arguments and methods; calls are awaited and iterators are ``async for``.

    Use it as ``async with AsyncClient(url, token) as client``: leaving the block closes any
    stream still open (an ``async for`` left with ``break`` does not close its iterator at once;
    ``contextlib.aclosing`` does).
    """

    def __init__(self, base_url: str, token: str | None = None, *, timeout_s: float = 60.0, retries: int = 3,
                 max_retry_after_s: float = 30.0, reconnect_limit: int = 10,
                 transport: httpx.AsyncBaseTransport | None = None) -> None:
        self._core = Core(retries=retries, max_retry_after_s=max_retry_after_s, reconnect_limit=reconnect_limit)
        self._timeout_s = timeout_s
        self._http = httpx.AsyncClient(base_url=base_url, headers=Core.headers(token), timeout=timeout_s,
                                       transport=transport)
        self._streams: set[_AsyncStream] = set()

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                        tb: TracebackType | None) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        """Close every open stream and the connections."""
        for stream in list(self._streams):
            await stream.close()
        await self._http.aclose()

    @property
    def stats(self) -> dict[str, int]:
        """As ``Client.stats``."""
        return {"retried": self._core.retried, "reconnected": self._core.reconnected,
                "revalidated": self._core.revalidated}

    async def upload(self, run: RunCreate | Mapping[str, Any]) -> RunRead:
        """As ``Client.upload``."""
        return await self._call(self._core.upload(run))

    def runs(self, *, page_size: int = 100, **filters: Any) -> AsyncIterator[RunSummary]:
        """As ``Client.runs``, an async iterator."""
        return self._iterate(self._core.runs(filters, page_size))

    async def run(self, run_id: int) -> RunRead:
        """As ``Client.run``."""
        return await self._call(self._core.run(run_id))

    async def exclude(self, run_id: int, *, reason: str) -> RunRead:
        """As ``Client.exclude``."""
        return await self._call(self._core.set_excluded(run_id, True, reason))

    async def include(self, run_id: int, *, reason: str = INCLUDE_REASON) -> RunRead:
        """As ``Client.include``."""
        return await self._call(self._core.set_excluded(run_id, False, reason))

    async def ensemble(self, **selection: Any) -> EnsembleRead:
        """As ``Client.ensemble``."""
        return await self._call(self._core.ensemble(selection))

    async def fits(self, **selection: Any) -> FitsRead:
        """As ``Client.fits``."""
        return await self._call(self._core.fits(selection))

    async def predictions(self, **selection: Any) -> PredictionsRead:
        """As ``Client.predictions``."""
        return await self._call(self._core.predictions(selection))

    async def campaign(self) -> CampaignRead:
        """As ``Client.campaign``."""
        return await self._call(self._core.campaign())

    def watch(self, *, last_event_id: str | None = None) -> AsyncIterator[ChangeEvent]:
        """As ``Client.watch``, an async iterator."""
        return self._iterate(self._core.watch(last_event_id))

    async def _call(self, plan: Plan) -> Any:
        outcome: Outcome = None
        stream = self._stream()
        try:
            while True:
                try:
                    action = plan.send(outcome)
                except StopIteration as done:
                    return done.value
                if isinstance(action, Emit):
                    raise RuntimeError(f"a single call's plan emitted {action.value!r}")  # a bug of ours
                outcome = await self._do(action, stream)
        finally:
            await stream.close()

    async def _iterate(self, plan: Plan) -> AsyncIterator[Any]:
        outcome: Outcome = None
        stream = self._stream()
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
                    outcome = await self._do(action, stream)
        finally:
            await stream.close()
            plan.close()

    def _stream(self) -> _AsyncStream:
        stream = _AsyncStream(self._streams)
        self._streams.add(stream)
        return stream

    async def _do(self, action: Any, stream: _AsyncStream) -> Outcome:
        if isinstance(action, Send):
            try:
                r = await self._http.request(action.method, action.path, params=action.params, json=action.json,
                                             headers=dict(action.headers))
            except httpx.TransportError as exc:
                return Dropped(_describe(exc))
            return Reply(r.status_code, r.headers, r.content)
        if isinstance(action, Sleep):
            await asyncio.sleep(action.seconds)
            return None
        if isinstance(action, Open):
            request = self._http.build_request(
                action.send.method, action.send.path, params=action.send.params, headers=dict(action.send.headers),
                timeout=httpx.Timeout(self._timeout_s, read=action.read_timeout_s))
            try:
                response = await self._http.send(request, stream=True)
                if response.status_code != 200:
                    await response.aread()
                    await response.aclose()
                    return Reply(response.status_code, response.headers, response.content)
            except httpx.TransportError as exc:
                return Dropped(_describe(exc))
            await stream.open(response)
            return Reply(200, response.headers, b"")
        if isinstance(action, Read):
            return await stream.read()
        if isinstance(action, Close):
            await stream.close()
            return None
        raise TypeError(f"not an action: {action!r}")


class _AsyncStream:
    """The one streamed response a plan may hold open (registered with its client until closed)."""

    def __init__(self, registry: set[_AsyncStream]) -> None:
        self._registry = registry
        self._response: httpx.Response | None = None
        self._chunks: AsyncIterator[bytes] | None = None

    async def open(self, response: httpx.Response) -> None:
        await self.close()
        self._registry.add(self)
        self._response, self._chunks = response, response.aiter_bytes()

    async def read(self) -> bytes | Dropped:
        if self._chunks is None:
            return b""
        try:
            return await anext(self._chunks, b"")
        except httpx.TransportError as exc:
            return Dropped(_describe(exc))

    async def close(self) -> None:
        response, self._response, self._chunks = self._response, None, None
        self._registry.discard(self)
        if response is not None:
            await response.aclose()
