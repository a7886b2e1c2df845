"""The store's damage as last checked (SQLite ``PRAGMA quick_check``), and the header that reports it.

Checked when the app starts, again by ``GET /health`` and before every write (each time only
if the database file changed since: ``daq.store.engine.store_damage`` keeps its answer per
file state).  While the store is damaged every write is refused (503, saying what to do) and
every reply carries ``X-Store-Warning``; ``/health`` says ``"status": "damaged"``.
"""

from __future__ import annotations

import logging

from sqlalchemy import Engine

from daq.store.engine import store_damage
from daq.store.errors import StoreDamaged, StoreError

log = logging.getLogger(__name__)

HEADER = b"x-store-warning"


class StoreCheck:
    """The last known result of the structural check of the app's store (None: not damaged)."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self.damage: str | None = None

    def refresh(self) -> str | None:
        """Check again (cheap unless the file changed); return and remember what is wrong, or None."""
        try:
            found = store_damage(self.engine)
        except StoreError as exc:  # cannot even be checked: the reads will say why
            log.warning("run store: %s", exc)
            return self.damage
        if found is not None and found != self.damage:
            log.error("run store: the database is damaged (quick_check: %s); writes are refused", found)
        self.damage = found
        return found

    def refuse_writes(self) -> None:
        """Raise ``StoreDamaged`` (503, one line saying what to do) if the store is damaged."""
        if self.damage is not None:
            raise StoreDamaged(f"the run store is damaged (quick_check: {self.damage}); nothing was written. "
                               "Back up its file, then rebuild its runs from the raw logs with `daq recover`")

    def warning(self) -> str | None:
        """The ``X-Store-Warning`` value while the store is damaged (ASCII, one line), else None."""
        if self.damage is None:
            return None
        return f"damaged (quick_check: {self.damage}); writes are refused".encode("ascii", "replace").decode()


class StoreWarning:
    """ASGI middleware: while the store is damaged, every HTTP reply carries ``X-Store-Warning``."""

    def __init__(self, app, check: StoreCheck) -> None:
        self.app, self.check = app, check

    async def __call__(self, scope, receive, send) -> None:
        """ASGI entry: add the header to the response start when there is something to say."""
        if scope["type"] != "http" or self.check.damage is None:
            await self.app(scope, receive, send)
            return
        value = (self.check.warning() or "").encode("latin-1")

        async def send_with_warning(message) -> None:
            if message["type"] == "http.response.start":
                message = {**message, "headers": [*message.get("headers", ()), (HEADER, value)]}
            await send(message)

        await self.app(scope, receive, send_with_warning)
