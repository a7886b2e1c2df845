"""Who may read: the bearer token, or a short-lived signed session cookie made from it.

A browser's ``EventSource`` cannot send an ``Authorization`` header, so with closed reads
(``SILOLAB_OPEN_READS=0``) the live page first trades the token for a cookie
(``POST /session``).  The cookie holds only an expiry time and an HMAC-SHA256 of it under a key
derived from the token: nothing to store server-side, it dies at its expiry, and changing
``SILOLAB_TOKEN`` invalidates every cookie.  It is ``HttpOnly`` (page scripts cannot read it)
and ``SameSite=Strict`` (other sites cannot make the browser send it), and it authorises
reads only: writes always need the bearer header, so a cookie cannot be used for CSRF.
"""

from __future__ import annotations

import hashlib
import hmac
import time

from ..settings import Settings

COOKIE = "silolab_session"


def bearer(authorization: str | None) -> str | None:
    """Return the credentials of an ``Authorization: Bearer <token>`` header, else None."""
    scheme, _, credentials = (authorization or "").partition(" ")
    return credentials.strip() if scheme.lower() == "bearer" and credentials.strip() else None


def token_matches(settings: Settings, given: str | None) -> bool:
    """True if ``given`` is the configured token (constant-time compare; no token configured: False)."""
    if not settings.token or given is None:
        return False
    return hmac.compare_digest(given.encode(), settings.token.encode())


def make_session(settings: Settings, now_s: float | None = None) -> tuple[str, int]:
    """Return (cookie value, expiry as Unix seconds) for a read session of ``settings.session_s``."""
    expires = int((time.time() if now_s is None else now_s) + settings.session_s)
    return f"{expires}.{_sign(settings, expires)}", expires


def session_valid(settings: Settings, value: str | None, now_s: float | None = None) -> bool:
    """True if ``value`` is an unexpired session cookie signed with the current token."""
    if not value or not settings.token:
        return False
    expires_text, _, signature = value.partition(".")
    if not expires_text.isdigit() or len(expires_text) > 12:
        return False
    expires = int(expires_text)
    if expires < (time.time() if now_s is None else now_s):
        return False
    return hmac.compare_digest(signature, _sign(settings, expires))


def read_allowed(settings: Settings, authorization: str | None, session_cookie: str | None) -> bool:
    """True if a read may proceed: reads are open, or the token or a valid session cookie is given."""
    return (settings.open_reads or token_matches(settings, bearer(authorization))
            or session_valid(settings, session_cookie))


def _sign(settings: Settings, expires: int) -> str:
    key = hashlib.sha256(b"silolab-read-session\0" + (settings.token or "").encode()).digest()
    return hmac.new(key, f"read:{expires}".encode(), hashlib.sha256).hexdigest()
