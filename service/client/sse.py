"""A server-sent-events parser without I/O: bytes in, complete events out (WHATWG HTML, 9.2.6).

Feed it chunks as they arrive, split anywhere; it returns each event once its blank line has
come.  It keeps what a reconnection needs: the last event id and the server's ``retry`` delay.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SseEvent:
    """One dispatched event: its name (``message`` when unnamed), its data and its id (None: none given)."""

    event: str
    data: str
    id: str | None


class SseParser:
    """Incremental parser; ``last_event_id`` and ``retry_s`` follow the stream as the spec says."""

    def __init__(self) -> None:
        self._buffer = b""
        self._event, self._data, self._id = "", [], None  # type: tuple[str, list[str], str | None]
        self.last_event_id: str | None = None
        self.retry_s: float | None = None

    def feed(self, chunk: bytes) -> list[SseEvent]:
        """Parse ``chunk``; return the events it completed, in order."""
        self._buffer += chunk
        out: list[SseEvent] = []
        while True:
            cut = min((i for i in (self._buffer.find(b"\n"), self._buffer.find(b"\r")) if i >= 0), default=-1)
            if cut < 0:
                return out
            line, rest = self._buffer[:cut], self._buffer[cut + 1:]
            if self._buffer[cut:cut + 2] == b"\r\n":
                rest = self._buffer[cut + 2:]
            elif self._buffer[cut:cut + 1] == b"\r" and not rest:
                return out  # a lone CR at the end of a chunk may be the first half of CRLF
            self._buffer = rest
            event = self._line(line.decode("utf-8", "replace"))
            if event is not None:
                out.append(event)

    def _line(self, line: str) -> SseEvent | None:
        if not line:  # a blank line dispatches the event gathered so far
            event, data, event_id = self._event, self._data, self._id
            self._event, self._data, self._id = "", [], None
            if event_id is not None:
                self.last_event_id = event_id
            if not data:
                return None
            return SseEvent(event or "message", "\n".join(data), event_id)
        if line.startswith(":"):
            return None  # a comment (the server's keep-alive)
        name, _, value = line.partition(":")
        value = value.removeprefix(" ")
        if name == "event":
            self._event = value
        elif name == "data":
            self._data.append(value)
        elif name == "id" and "\0" not in value:
            self._id = value
        elif name == "retry" and value.isdigit():
            self.retry_s = int(value) / 1000.0
        return None
