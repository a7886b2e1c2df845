"""``GET /``: the live page (static HTML + a little JavaScript that listens to /events).

The page itself holds no data, so it is served without a token; with closed reads its script
asks for the token once and trades it for a session cookie (``POST /session``).  Its CSP
allows exactly its own inline script and style (by hash) and same-origin fetches and images.
"""

from __future__ import annotations

from functools import cache
from importlib import resources

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from ..headers import page_policy

router = APIRouter(tags=["page"])


@cache
def _page() -> tuple[str, str]:
    html = resources.files("service").joinpath("page.html").read_text(encoding="utf-8")
    return html, page_policy(html)


@router.get("/", response_class=HTMLResponse, include_in_schema=False)
def page() -> HTMLResponse:
    """The live page: Fig. 1, Fig. 2 and the fit table, refreshed on every ``update`` event."""
    html, policy = _page()
    return HTMLResponse(html, headers={"Cache-Control": "no-cache", "Content-Security-Policy": policy})
