"""Analysis results: campaign summary, ensemble, fits and overload predictions (cached JSON).

Thin: each route parses its query (``service.http.query``), names the cached result
(``service.results``) and serves its bytes (``service.http.caching.cached_json``)."""

from __future__ import annotations

import dataclasses
from typing import Annotated

from fastapi import APIRouter, Query, Request, Response

from ... import analysis, export
from ...cache import AnalysisCache, CachedReply
from ...errors import AnalysisInputError
from ...results import ensemble_of, fits_key, fits_of, predictions_key, predictions_of
from ...schemas.results import CampaignRead, EnsembleRead, FitsRead, PredictionsRead
from ..caching import cached_json, respond
from ..deps import Reader
from ..negotiation import VARY, negotiated
from ..query import IntervalsQuery, ModelsQuery, TargetDep, TubeDep, campaign
from ..responses import result_responses

router = APIRouter(tags=["analysis"], dependencies=[Reader])

MAX_PREDICTION_POINTS = 2000


@router.get("/campaign", responses=result_responses(CampaignRead))
async def get_campaign(request: Request, t: TubeDep) -> Response:
    """What the store holds: run counts, overloads with data, density span, suggested rho*, and per tube
    (diameter) its runs and suggested rho*.  Across several tubes the top-level suggestion is null."""
    return await cached_json(request, t.campaign_key, lambda c: campaign(c, t))


@router.get("/ensemble", responses=result_responses(EnsembleRead, files=True))
async def get_ensemble(request: Request, t: TargetDep) -> Response:
    """The ensemble at rho* and Q: per M_t group the mean M_e, Delta (std), sem, n and run ids.

    As JSON, or (``Accept``) as CSV or netCDF with units, long names and provenance."""
    media = negotiated(request)
    sel = await t.resolve(request)
    if media == export.JSON:
        return await cached_json(request, ("ensemble", sel), lambda c: ensemble_of(c, sel), vary=True)

    def render(c: AnalysisCache) -> CachedReply:
        document = export.ensemble_document(ensemble_of(c, sel))
        body, media_type = export.render(document, media)
        return dataclasses.replace(CachedReply.of(body, media_type), headers=VARY)

    cache: AnalysisCache = request.app.state.cache
    key = ("file", media, "ensemble", sel)
    reply: CachedReply | None = cache.peek(key)
    if reply is None:
        reply = await request.app.state.computations.run(lambda: cache.get(key, render),
                                                         key=(cache.generation, *key))
    return respond(request, reply)


@router.get("/fits", responses=result_responses(FitsRead))
async def get_fits(request: Request, t: TargetDep, models: ModelsQuery = None,
                   intervals: IntervalsQuery = "auto") -> Response:
    """Each model fitted to the ensemble at rho* and Q: parameters +- errors, E, N, residuals, flags.
    Each fit's ``interval`` says which interval each number is."""
    names = analysis.parse_models(models)
    sel = await t.resolve(request)
    return await cached_json(request, fits_key(sel, names, intervals), lambda c: fits_of(c, sel, names, intervals))


@router.get("/predictions", responses=result_responses(PredictionsRead))
async def get_predictions(
    request: Request, t: TargetDep, models: ModelsQuery = None,
    mass_total_g: Annotated[list[float] | None, Query(max_length=MAX_PREDICTION_POINTS,
                                                      description="poured masses M_t (repeat the parameter)")]
    = None,
) -> Response:
    """The Q = 0 fits' predictions at overload Q, compared point by point with the measured ensemble at Q."""
    names = analysis.parse_models(models)
    masses = tuple(_check_masses(mass_total_g or []))
    sel = await t.resolve(request)
    return await cached_json(request, predictions_key(sel, names, masses),
                             lambda c: predictions_of(c, sel, names, masses))


def _check_masses(masses: list[float]) -> list[float]:
    for i, m in enumerate(masses):
        if not (0.0 <= m <= 1.0e6):
            raise AnalysisInputError(f"mass_total_g[{i}]={m!r} g is outside [0, 1e6] g")
    return [round(m, 9) for m in masses]
