"""``POST /session``: trade the bearer token for a read-session cookie (for the live page's EventSource)."""

from __future__ import annotations

from datetime import UTC, datetime

from fastapi import APIRouter, Request, Response, status

from ...errors import NotAuthorised, WritesDisabled
from ...schemas import ErrorBody, SessionRead
from .. import auth

router = APIRouter(tags=["session"])


@router.post("/session", response_model=SessionRead,
             responses={401: {"model": ErrorBody, "description": "missing or wrong bearer token"},
                        403: {"model": ErrorBody, "description": "no token is configured"}})
def open_session(request: Request, response: Response) -> SessionRead:
    """Set an ``HttpOnly; SameSite=Strict`` cookie that authorises reads (not writes) until it expires.

    Needed only with closed reads (``SILOLAB_OPEN_READS=0``): a browser's ``EventSource``
    cannot send ``Authorization``, but it does send same-site cookies.
    """
    settings = request.app.state.settings
    if not settings.token:
        raise WritesDisabled()
    given = auth.bearer(request.headers.get("authorization"))
    if given is None:
        raise NotAuthorised("missing 'Authorization: Bearer <token>' header")
    if not auth.token_matches(settings, given):
        raise NotAuthorised("the bearer token is not valid")
    value, expires = auth.make_session(settings)
    response.set_cookie(auth.COOKIE, value, max_age=settings.session_s, path="/", httponly=True, samesite="strict",
                        secure=request.url.scheme == "https")
    return SessionRead(cookie=auth.COOKIE, expires_at_utc=datetime.fromtimestamp(expires, UTC),
                       max_age_s=settings.session_s)


@router.delete("/session", status_code=status.HTTP_204_NO_CONTENT, response_class=Response)
def close_session() -> Response:
    """Forget the read-session cookie in this browser."""
    response = Response(status_code=status.HTTP_204_NO_CONTENT)
    response.delete_cookie(auth.COOKIE, path="/", httponly=True, samesite="strict")
    return response
