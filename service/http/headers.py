"""Security headers on every response, as plain ASGI middleware (no per-request Python objects).

Every reply gets ``X-Content-Type-Options: nosniff``, ``X-Frame-Options: DENY``,
``Referrer-Policy: no-referrer`` and a Content-Security-Policy.  The API's JSON and images get
the strictest policy (nothing may load, nothing may frame them).  A route may set its own
policy (the live page allows exactly its inline script and style by their SHA-256 hashes, see
``page_policy``); the middleware then leaves it alone.  FastAPI's ``/docs`` and ``/redoc`` load
Swagger UI / ReDoc from a CDN and run an inline script, so they get a policy that allows that
CDN and inline code, and nothing else.
"""

from __future__ import annotations

import base64
import hashlib
import re

API_POLICY = "default-src 'none'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
DOCS_CDN = "https://cdn.jsdelivr.net"
DOCS_POLICY = (f"default-src 'none'; script-src 'unsafe-inline' {DOCS_CDN}; style-src 'unsafe-inline' {DOCS_CDN} "
               "https://fonts.googleapis.com; font-src https://fonts.gstatic.com; "
               "img-src 'self' data: https://fastapi.tiangolo.com; "
               "connect-src 'self'; worker-src blob:; frame-ancestors 'none'; base-uri 'none'")
DOCS_PATHS = frozenset({"/docs", "/redoc", "/docs/oauth2-redirect"})
_FIXED = [(b"x-content-type-options", b"nosniff"), (b"x-frame-options", b"DENY"),
          (b"referrer-policy", b"no-referrer")]


API_HEADERS = [*_FIXED, (b"content-security-policy", API_POLICY.encode())]


def page_policy(html: str) -> str:
    """CSP for a page whose only code is its inline ``<script>`` and ``<style>`` blocks (hashed)."""
    scripts = " ".join(_hash(s) for s in re.findall(r"<script>(.*?)</script>", html, re.S))
    styles = " ".join(_hash(s) for s in re.findall(r"<style>(.*?)</style>", html, re.S))
    return (f"default-src 'none'; script-src {scripts}; style-src {styles}; img-src 'self'; connect-src 'self'; "
            "form-action 'none'; frame-ancestors 'none'; base-uri 'none'")


def _hash(code: str) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(code.encode()).digest()).decode() + "'"


class SecurityHeaders:
    """Add the security headers to every HTTP response that does not set them itself."""

    def __init__(self, app) -> None:
        self.app = app
        self._api = API_HEADERS
        self._docs = [*_FIXED, (b"content-security-policy", DOCS_POLICY.encode())]

    async def __call__(self, scope, receive, send) -> None:
        """ASGI entry: add the security headers to every HTTP response start."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        extra = self._docs if scope["path"] in DOCS_PATHS else self._api

        async def send_with_headers(message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", ()))
                present = {name.lower() for name, _ in headers}
                headers.extend(h for h in extra if h[0] not in present)
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_with_headers)
