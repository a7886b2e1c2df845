"""The query of the analysis endpoints: which tube (``Tube``) and which target (``Target``), as FastAPI dependencies.

A ``Target`` resolves to an ``analysis.Selection``; only a missing density needs the (cached)
campaign summary, to take its suggested rho*.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal

from fastapi import Depends, Query, Request

from .. import analysis
from ..cache import AnalysisCache
from ..errors import AnalysisInputError
from ..results import campaign_key, campaign_of
from ..schemas.results import CampaignRead


@dataclass(frozen=True)
class Tube:
    """The tube filter of every analysis endpoint: only runs from this diameter (cm) and rig profile."""

    diameter_cm: float | None = None
    rig: str | None = None

    @property
    def campaign_key(self) -> tuple:
        """The cache key of the campaign summary of these runs (the unfiltered one stays ``("campaign",)``)."""
        return campaign_key(self.diameter_cm, self.rig)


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
            density = summary.suggested_density_g_cm3
            if density is None and len(summary.tubes) > 1:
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
IntervalsQuery = Annotated[Literal["auto", "linearised", "profile", "calibrated"], Query(
    description="auto (default): profile-likelihood intervals for the closed forms and for every fit whose "
                "linearisation check fails (OSL with sparse points: tested, their thresholds drawn at each end by "
                "59 parametric-bootstrap replicates, seconds per fit), the linearised stderr elsewhere; each "
                "parameter's interval_68/95 and interval_kind say which.  linearised: stderr for every model, "
                "profiles for the closed forms only; profile: profile-likelihood intervals for every model with "
                "free parameters (OSL: seconds per fit, cached like the rest); calibrated: those profiles at "
                "likelihood-ratio thresholds from 59 parametric-bootstrap replicates per fit instead of chi2(1) "
                "(lr_threshold_68/95; OSL: tens of seconds per fit)")]


def campaign(cache: AnalysisCache, t: Tube | None = None) -> CampaignRead:
    """The cached campaign summary of the runs in tube ``t`` (default: all; ``service.results.campaign_of``)."""
    t = t or Tube()
    return campaign_of(cache, t.diameter_cm, t.rig)
