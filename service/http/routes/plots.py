"""The paper's figures as SVG or PNG: Fig. 1 (ensemble and fits) and Fig. 2 (overloads, collapse)."""

from __future__ import annotations

import dataclasses
from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request, Response

from ... import analysis
from ...cache import AnalysisCache, CachedReply
from ...errors import AnalysisInputError
from ...results import ensemble_of, fits_of
from ..caching import respond
from ..deps import Reader
from ..query import TargetDep, Tube, campaign
from ..responses import BUSY, ETAG_HEADER

router = APIRouter(tags=["plots"], dependencies=[Reader])
MEDIA = {"svg": "image/svg+xml", "png": "image/png"}
Fmt = Literal["svg", "png"]
PLOT_RESPONSES: dict = {
    200: {"content": {"image/svg+xml": {"schema": {"type": "string"}},
                      "image/png": {"schema": {"type": "string", "format": "binary"}}}, "headers": ETAG_HEADER},
    304: {"description": "not modified: the `If-None-Match` ETag is still current", "headers": ETAG_HEADER},
    422: {"description": "bad query or unknown model"}, **BUSY}


async def _cached_plot(request: Request, key: tuple, compute, fmt: str) -> Response:
    cache: AnalysisCache = request.app.state.cache
    fresh: CachedReply | None = cache.peek(key)
    if fresh is not None:
        return respond(request, fresh)
    reply: CachedReply = await request.app.state.computations.run(
        lambda: cache.get(key, lambda c: CachedReply.of(compute(c), MEDIA[fmt])), key=(cache.generation, key))
    return respond(request, reply)


@router.get("/plots/ensemble.{fmt}", response_class=Response,
            responses=PLOT_RESPONSES)
async def ensemble_plot(fmt: Fmt, request: Request, t: TargetDep) -> Response:
    """Fig. 1: ensemble M_e(M_t) with fits; insets (a) dispersion Delta and (b) residuals / Delta."""
    sel = await t.resolve(request)
    names = analysis.default_models()

    def draw(c: AnalysisCache) -> bytes:
        from ... import plots  # matplotlib (0.6 s of CPU) is loaded by the first figure, not by every daq serve

        return plots.render(plots.ensemble_figure(fits_of(c, sel, names)), fmt)

    return await _cached_plot(request, ("plot", "ensemble", fmt, sel), draw, fmt)


@router.get("/plots/overload.{fmt}", response_class=Response,
            responses=PLOT_RESPONSES)
async def overload_plot(fmt: Fmt, request: Request, t: TargetDep,
                        model: Annotated[str | None, Query(max_length=40, description="default osl")] = None
                        ) -> Response:
    """Fig. 2: M_e(M_t) for every overload Q with data, the Q = 0 fit's predictions, and the collapse inset."""
    names = analysis.default_models()
    chosen = model or ("osl" if "osl" in names else "janssen")
    if chosen not in names:
        raise AnalysisInputError(f"model={chosen!r} is unknown; allowed: {', '.join(names)}")
    sel = await t.resolve(request)
    q0 = dataclasses.replace(sel, overload_g=0.0)

    def draw(c: AnalysisCache) -> bytes:
        from ... import plots

        by_q = [(q, ensemble_of(c, dataclasses.replace(sel, overload_g=q)))
                for q in campaign(c, Tube(sel.diameter_cm, sel.rig)).overloads_g]
        return plots.render(plots.overload_figure(fits_of(c, q0, names), by_q, chosen), fmt)

    return await _cached_plot(request, ("plot", "overload", fmt, q0, chosen), draw, fmt)
