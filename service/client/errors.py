"""What the client raises: ``ServiceError`` for an error reply, with the status and the server's words.

Not to be confused with ``service.errors.ServiceError``, the server's own base of domain errors:
this one is what a lab script catches when the server said no.
"""

from __future__ import annotations

import json
from collections.abc import Mapping

from pydantic import ValidationError

from ..schemas import ValidationErrorItem


class ServiceError(Exception):
    """The service answered an error (or could not be reached: ``ServiceUnreachable``).

    ``status`` is the HTTP status (None when no reply came), ``message`` the server's message
    (for a 422: each problem as ``field: message``), ``field`` the first field the server named
    (``density_g_cm3``, ``steps[0].mass_apparent_g``; None when it named none), ``errors`` every
    problem of a 422 as the service's own ``ValidationErrorItem``, and ``retry_after_s`` the
    server's ``Retry-After`` when it sent one.
    """

    def __init__(self, status: int | None, message: str, *, method: str, path: str, field: str | None = None,
                 errors: tuple[ValidationErrorItem, ...] = (), retry_after_s: float | None = None) -> None:
        self.status, self.message, self.field, self.errors = status, message, field, errors
        self.method, self.path, self.retry_after_s = method, path, retry_after_s
        what = f"HTTP {status}" if status is not None else "no reply"
        super().__init__(f"{method} {path}: {what}: {message}")


class ServiceUnreachable(ServiceError, ConnectionError):
    """No reply: the connection failed or dropped, and the retries allowed were spent (``status`` is None)."""

    def __init__(self, message: str, *, method: str, path: str) -> None:
        super().__init__(None, message, method=method, path=path)


def field_name(loc: list[str | int]) -> str | None:
    """``['body', 'steps', 0, 'mass_apparent_g']`` -> ``'steps[0].mass_apparent_g'``; None for ``[]``."""
    parts = list(loc[1:]) if loc and loc[0] in ("body", "query", "path", "header", "cookie") else list(loc)
    name = ""
    for part in parts:
        name += f"[{part}]" if isinstance(part, int) else (f".{part}" if name else str(part))
    return name or None


def error_from_reply(method: str, path: str, status: int, headers: Mapping[str, str], content: bytes,
                     retry_after_s: float | None = None) -> ServiceError:
    """Build the ``ServiceError`` for an error reply: ``{"detail": "..."}`` or a 422's list of problems."""
    try:
        detail = json.loads(content)["detail"]
    except (ValueError, KeyError, TypeError):
        text = content.decode("utf-8", "replace").strip()
        return ServiceError(status, " ".join(text.split())[:500] or "(empty reply)", method=method, path=path,
                            retry_after_s=retry_after_s)
    if isinstance(detail, list):
        try:
            items = tuple(ValidationErrorItem.model_validate(item) for item in detail)
        except ValidationError:
            items = ()
        if items:
            fields = [field_name(item.loc) for item in items]
            message = "; ".join(f"{f}: {item.msg}" if f else item.msg for f, item in zip(fields, items))
            first = next((f for f in fields if f), None)
            return ServiceError(status, message, method=method, path=path, field=first, errors=items,
                                retry_after_s=retry_after_s)
    return ServiceError(status, str(detail), method=method, path=path, retry_after_s=retry_after_s)
