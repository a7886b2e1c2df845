"""``GET /``: the live page (static HTML + a little JavaScript that listens to /events)."""

from __future__ import annotations

from importlib import resources

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from ..deps import Reader

router = APIRouter(tags=["page"], dependencies=[Reader])


@router.get("/", response_class=HTMLResponse, include_in_schema=False)
def page() -> HTMLResponse:
    """The live page: Fig. 1, Fig. 2 and the fit table, refreshed on every ``update`` event."""
    html = resources.files("service").joinpath("page.html").read_text(encoding="utf-8")
    return HTMLResponse(html, headers={"Cache-Control": "no-cache"})
