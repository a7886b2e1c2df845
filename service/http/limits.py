"""Request body size limit, as plain ASGI middleware (works for Content-Length and chunked bodies).

A declared ``Content-Length`` over the limit is refused before anything is read.  A chunked
body (``Transfer-Encoding``, no length) is read here up to the limit and refused with 413 as
soon as it goes over; otherwise the buffered body is handed on, so the app never starts
parsing a body that will turn out too large (which would end as a 400 parse error).
"""

from __future__ import annotations

import json

from ..errors import BodyTooLarge


class BodySizeLimit:
    """Refuse request bodies over ``max_bytes`` with 413 before they are parsed."""

    def __init__(self, app, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope, receive, send) -> None:
        """ASGI entry: refuse with 413 a body longer than ``max_bytes`` (declared or streamed)."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers") or ()).get(b"content-length")
        if declared is not None:
            if not declared.strip().isdigit():
                await _reply(send, 400, f"Content-Length {declared.decode(errors='replace')!r} is not a number")
                return
            if int(declared) > self.max_bytes:
                await _reply(send, 413, self._message(int(declared)))
                return
        if declared is None and any(name == b"transfer-encoding" for name, _ in scope.get("headers") or ()):
            await self._chunked(scope, receive, send)
            return
        received = 0

        async def limited_receive():
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    raise BodyTooLarge(self._message(received))
            return message

        await self.app(scope, limited_receive, send)

    async def _chunked(self, scope, receive, send) -> None:
        parts, received = [], 0
        while True:
            message = await receive()
            if message["type"] != "http.request":  # the client went away
                return
            received += len(message.get("body", b""))
            if received > self.max_bytes:
                await _reply(send, 413, f"chunked request body of more than {self.max_bytes} bytes exceeds the "
                                        f"limit of {self.max_bytes} bytes (SILOLAB_MAX_BODY_BYTES)")
                return
            parts.append(message.get("body", b""))
            if not message.get("more_body", False):
                break
        replayed = False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": b"".join(parts), "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    def _message(self, size: int) -> str:
        return f"request body of {size} bytes exceeds the limit of {self.max_bytes} bytes (SILOLAB_MAX_BODY_BYTES)"


async def _reply(send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})
