"""Server-sent events: ``update`` whenever runs land or are excluded and the results are fresh."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import StreamingResponse

from ..deps import Reader

router = APIRouter(tags=["live"], dependencies=[Reader])


@router.get("/events", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}},
                             "description": "`hello` first (current generation), then `update` events"}})
async def events(request: Request,
                 max_events: Annotated[int | None, Query(ge=1, le=100_000,
                                                         description="close after this many events "
                                                                     "(hello included); default never")] = None
                 ) -> StreamingResponse:
    """Subscribe to updates: ``event: update`` with ``{"generation": N, ...}`` after each change."""
    state = request.app.state
    hello = {"generation": state.cache.generation}
    return StreamingResponse(state.broadcaster.stream(hello, max_events), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
