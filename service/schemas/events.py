"""The data of the ``/events`` server-sent events: one model per event name, shared by server and client.

Every event but ``hello`` carries the SSE ``id`` of its frame in its data as well (``id``), so
that a typed event says where a stream stands: a client that stored it may resume from it
later with ``Last-Event-ID``.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class HelloEvent(_Strict):
    """``hello``: the first frame of every stream, with the results' current generation."""

    generation: int


class UpdateEvent(_Strict):
    """``update``: runs landed or were excluded, and the most asked-for results are fresh again."""

    id: str = Field(description="the SSE id of this event ('<server start>.<sequence>')")
    generation: int = Field(description="the results' generation now; a GET returns results of it")
    changed_in: int = Field(description="the generation whose results the change made stale")
    refreshed: int = Field(description="cached results recomputed before this event was sent")
    fingerprint: list[int | None] = Field(description="the store's counts and last ids that changed")


class GapEvent(_Strict):
    """``gap``: the stream resumed after ``last_event_id`` but the events since cannot all be replayed.

    Sent right after ``hello`` on a resumed stream when the server no longer holds what was
    missed (it keeps only the last events, in memory, and none across a restart).  Anything may
    have changed meanwhile: read again what you follow.
    """

    id: str = Field(description="the SSE id of the latest event; the stream goes on from here")
    generation: int
    last_event_id: str = Field(description="the Last-Event-ID the client sent")
    reason: str


EVENTS: dict[str, type[BaseModel]] = {"hello": HelloEvent, "update": UpdateEvent, "gap": GapEvent}
