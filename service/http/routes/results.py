"""Analysis results: campaign summary, ensemble, fits and overload predictions (cached JSON)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query, Request, Response

from ... import analysis, export
from ...analysis import predictions as overload
from ...cache import AnalysisCache, CachedReply
from ...errors import AnalysisInputError
from ...schemas import ErrorBody
from ...schemas.results import CampaignRead, EnsembleRead, FitsRead, PredictionsRead
from ..caching import respond
from ..deps import Reader
from ..negotiation import FILES, NOT_ACCEPTABLE, VARY, negotiated

router = APIRouter(tags=["analysis"], dependencies=[Reader])

MAX_PREDICTION_POINTS = 2000


def _doc(model: type, *, files: bool = False) -> dict:
    """OpenAPI entry for a route that serves cached JSON bytes shaped like ``model`` (and, with ``files``,
    CSV and netCDF by content negotiation)."""
    doc: dict = {200: {"model": model, "headers": ETAG_HEADER},
                 304: {"description": "not modified: the `If-None-Match` ETag is still current",
                       "headers": ETAG_HEADER},
                 422: {"description": "bad query, unknown model, or no data to choose rho*"}, **BUSY}
    if files:
        doc[200] = {**doc[200], **FILES}
        doc.update(NOT_ACCEPTABLE)
    return doc


BUSY: dict = {503: {"model": ErrorBody, "headers": {"Retry-After": {
    "description": "seconds after which the request should succeed (sent when the service is busy)",
    "schema": {"type": "integer"}}},
    "description": "busy: too many distinct uncached results are waiting to be computed; retry after "
                   "Retry-After seconds (or the store file is gone)"}}
ETAG_HEADER = {"ETag": {"description": "strong entity tag of the body; send it back as `If-None-Match`",
                        "schema": {"type": "string"}}}


@dataclass(frozen=True)
class Tube:
    """The tube filter of every analysis endpoint: only runs from this diameter (cm) and rig profile."""

    diameter_cm: float | None = None
    rig: str | None = None

    @property
    def campaign_key(self) -> tuple:
        """The cache key of the campaign summary of these runs (the unfiltered one stays ``("campaign",)``)."""
        return ("campaign",) if self.diameter_cm is None and self.rig is None else ("campaign", self.diameter_cm,
                                                                                    self.rig)


async def tube(
    diameter_cm: Annotated[float | None, Query(ge=0.1, le=1000.0, allow_inf_nan=False,
                                               description="only runs from the tube of this diameter (cm); needed "
                                                           "when the store holds runs from several tubes")] = None,
    rig: Annotated[str | None, Query(min_length=1, max_length=100,
                                     description="only runs acquired on this rig profile (daq rig add NAME); "
                                                 "uploaded runs record no rig")] = None,
) -> Tube:
    """Query parameters that select one tube: ``diameter_cm`` and ``rig``."""
    return Tube(None if diameter_cm is None else round(diameter_cm, 9), rig)


TubeDep = Annotated[Tube, Depends(tube)]


@dataclass(frozen=True)
class Target:
    """The common query: rho*, Q, grouping tolerance, wall friction."""

    density_g_cm3: float | None
    overload_g: float
    mass_tolerance_g: float
    phi_w_deg: float | None
    include_unrelaxed: bool = False
    overload_tolerance_g: float = 0.5
    tube: Tube = field(default_factory=lambda: Tube())

    async def resolve(self, request: Request) -> analysis.Selection:
        """Return the selection; only a missing density needs the (cached) campaign summary."""
        cache: AnalysisCache = request.app.state.cache
        if self.density_g_cm3 is None and cache.peek(self.tube.campaign_key) is None:
            return await request.app.state.computations.run(lambda: self.selection(cache),
                                                            key=(cache.generation, *self.tube.campaign_key))
        return self.selection(cache)

    def selection(self, cache: AnalysisCache) -> analysis.Selection:
        """Return the selection; the density defaults to the campaign's suggested one (422 if there is none yet)."""
        density = self.density_g_cm3
        if density is None:
            summary = cache.peek(self.tube.campaign_key) or campaign(cache, self.tube)
            density = summary["suggested_density_g_cm3"]
            if density is None and len(summary["tubes"]) > 1:
                analysis.one_tube([r for r in analysis.in_tube(cache.runs(), self.tube.diameter_cm, self.tube.rig)
                                   if not r.excluded])  # as the campaign's tubes: excluded runs do not count
            if density is None:
                raise AnalysisInputError("the store has no run with two or more steps yet; "
                                         "give density_g_cm3 explicitly or acquire runs first")
        return analysis.Selection(round(density, 9), round(self.overload_g, 9), round(self.mass_tolerance_g, 9),
                                  None if self.phi_w_deg is None else round(self.phi_w_deg, 9), self.include_unrelaxed,
                                  overload_tolerance_g=round(self.overload_tolerance_g, 9),
                                  diameter_cm=self.tube.diameter_cm, rig=self.tube.rig)




async def target(
    t: TubeDep,
    density_g_cm3: Annotated[float | None, Query(ge=0.01, le=30.0, allow_inf_nan=False,
                                                 description="target density rho*; default: the density "
                                                             "bracketed by the most runs")] = None,
    overload_g: Annotated[float, Query(ge=0.0, le=1.0e6, allow_inf_nan=False, description="overload Q")] = 0.0,
    mass_tolerance_g: Annotated[float, Query(gt=0.0, le=1.0e4, allow_inf_nan=False,
                                             description="runs whose M_t agree within this (g) are one "
                                                         "ensemble point (Q has its own tolerance)")
                                ] = 0.5,
    overload_tolerance_g: Annotated[float, Query(ge=0.0, le=1.0e4, allow_inf_nan=False,
                                                 description="runs whose Q is within this (g) of overload_g "
                                                             "are used; independent of mass_tolerance_g")
                                    ] = 0.5,
    phi_w_deg: Annotated[float | None, Query(gt=0.0, lt=90.0, allow_inf_nan=False,
                                             description="wall friction; default: as recorded with the runs")]
    = None,
    include_unrelaxed: Annotated[bool, Query(description="also use steps whose relaxation timed out")] = False,
) -> Target:
    """Query parameters of the results endpoints: target density, overload, grouping tolerances, tube."""
    return Target(density_g_cm3, overload_g, mass_tolerance_g, phi_w_deg, include_unrelaxed, overload_tolerance_g, t)


TargetDep = Annotated[Target, Depends(target)]
ModelsQuery = Annotated[str | None, Query(max_length=200, description="comma list, e.g. janssen,osl; default all")]
IntervalsQuery = Annotated[Literal["auto", "linearised", "profile"], Query(
    description="auto (default): profile-likelihood intervals for the closed forms and for every fit whose "
                "linearisation check fails (OSL with sparse points), the linearised stderr elsewhere; each "
                "parameter's interval_68/95 and interval_kind say which.  linearised: stderr for every model, "
                "profiles for the closed forms only; profile: profile-likelihood intervals for every model with "
                "free parameters (OSL: seconds per fit, cached like the rest)")]


def campaign(cache: AnalysisCache, t: Tube | None = None) -> dict:
    """The cached campaign summary (``analysis.campaign``) of the runs in tube ``t`` (default: all)."""
    t = t or Tube()
    return cache.get(t.campaign_key, lambda c: analysis.campaign(analysis.in_tube(c.runs(), t.diameter_cm, t.rig)))


def ensemble_of(cache: AnalysisCache, sel: analysis.Selection) -> dict:
    """The cached ensemble (``analysis.ensemble``) for this selection."""
    return cache.get(("ensemble", sel), lambda c: analysis.ensemble(c.runs(), sel))


def fits_key(sel: analysis.Selection, names: tuple[str, ...], intervals: str = "auto") -> tuple:
    """The cache key of a /fits answer; the default (auto) one is shared with the plots."""
    return ("fits", sel, names) if intervals == "auto" else ("fits", sel, names, intervals)


def fits_of(cache: AnalysisCache, sel: analysis.Selection, names: tuple[str, ...],
            intervals: str = "auto") -> dict:
    """The cached fits (``analysis.fits``) of the models ``names`` for this selection, with ``intervals``."""
    return cache.get(fits_key(sel, names, intervals), lambda c: analysis.fits(c.runs(), sel, names, intervals))


def predictions_of(cache: AnalysisCache, sel: analysis.Selection, names: tuple[str, ...],
                   masses: tuple[float, ...]) -> dict:
    """The cached predictions of the fitted models at ``masses`` (g) for this selection's overload."""
    q0 = dataclasses.replace(sel, overload_g=0.0)
    return cache.get(("predictions", sel, names, masses), lambda c: overload.predictions(
        fits_of(c, q0, names), ensemble_of(c, sel), masses, sel.overload_g))


async def cached_json(request: Request, key: tuple, compute, *, vary: bool = False) -> Response:
    """Serve fresh cached bytes straight from the event loop; compute a miss once, admitted by the gate.

    Identical misses meanwhile join that one computation; too many distinct ones waiting get
    503 with ``Retry-After`` (``service/http/gate.py``).
    """
    cache: AnalysisCache = request.app.state.cache
    reply: CachedReply | None = cache.peek(("json", key))
    if reply is None:
        reply = await request.app.state.computations.run(lambda: cache.get_json(key, compute),
                                                         key=(cache.generation, "json", key))
    if vary:  # a negotiated resource: its JSON says so too, for caches between us and the client
        reply = dataclasses.replace(reply, headers=VARY)
    return respond(request, reply)


@router.get("/campaign", responses=_doc(CampaignRead))
async def get_campaign(request: Request, t: TubeDep) -> Response:
    """What the store holds: run counts, overloads with data, density span, suggested rho*, and per tube
    (diameter) its runs and suggested rho*.  Across several tubes the top-level suggestion is null."""
    return await cached_json(request, t.campaign_key, lambda c: campaign(c, t))


@router.get("/ensemble", responses=_doc(EnsembleRead, files=True))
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


@router.get("/fits", responses=_doc(FitsRead))
async def get_fits(request: Request, t: TargetDep, models: ModelsQuery = None,
                   intervals: IntervalsQuery = "auto") -> Response:
    """Each model fitted to the ensemble at rho* and Q: parameters +- errors, E, N, residuals, flags.
    Each fit's ``interval`` says which interval each number is."""
    names = analysis.parse_models(models)
    sel = await t.resolve(request)
    return await cached_json(request, fits_key(sel, names, intervals), lambda c: fits_of(c, sel, names, intervals))


@router.get("/predictions", responses=_doc(PredictionsRead))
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
    key = ("predictions", sel, names, masses)
    return await cached_json(request, key, lambda c: predictions_of(c, sel, names, masses))


def _check_masses(masses: list[float]) -> list[float]:
    for i, m in enumerate(masses):
        if not (0.0 <= m <= 1.0e6):
            raise AnalysisInputError(f"mass_total_g[{i}]={m!r} g is outside [0, 1e6] g")
    return [round(m, 9) for m in masses]
