"""Server-sent events: ``update`` whenever runs land or are excluded and the results are fresh.

Frames carry SSE ``id:`` lines; a client that reconnects with ``Last-Event-ID`` (a browser's
``EventSource`` does so by itself) gets the events it missed, or one ``gap`` event saying that
they can no longer be told (``service.live.Broadcaster``).
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Query, Request
from fastapi.responses import StreamingResponse

from ..deps import Reader

router = APIRouter(tags=["live"], dependencies=[Reader])


@router.get("/events", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}},
                             "description": "`hello` first (current generation), then what was missed since "
                                            "`Last-Event-ID` (or one `gap` event when that is no longer held), "
                                            "then `update` events; data shapes: `service.schemas.events`"}})
async def events(request: Request,
                 max_events: Annotated[int | None, Query(ge=1, le=100_000,
                                                         description="close after this many events "
                                                                     "(hello included); default never")] = None,
                 last_event_id: Annotated[str | None, Header(alias="Last-Event-ID", max_length=100,
                                                             description="resume after this event id")] = None,
                 ) -> StreamingResponse:
    """Subscribe to updates: ``event: update`` with ``{"id": ..., "generation": N, ...}`` after each change."""
    state = request.app.state
    hello = {"generation": state.cache.generation}
    return StreamingResponse(state.broadcaster.stream(hello, max_events, last_event_id or None),
                             media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
