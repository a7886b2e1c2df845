"""``GET /plan``: the next fills to make, each with what it is expected to buy and its bench time."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request, Response

from ... import analysis
from ...analysis import planning
from ...errors import AnalysisInputError
from ...schemas.plan import PlanRead
from ..caching import cached_json
from ..deps import Reader
from ..query import TargetDep
from ..responses import BUSY

router = APIRouter(tags=["analysis"], dependencies=[Reader])
MAX_OVERLOAD_G = 1.0e6  # the bound on overload_g everywhere else


@router.get("/plan", responses={200: {"model": PlanRead},
                                422: {"description": "bad query, or not enough data to plan from"}, **BUSY})
async def get_plan(
    request: Request, t: TargetDep,
    fills: Annotated[int, Query(ge=1, le=100, description="fills per proposed batch")] = 5,
    count: Annotated[int, Query(ge=1, le=50, description="how many proposals")] = 5,
    eta2_stderr: Annotated[float, Query(gt=0.0, le=10.0, allow_inf_nan=False,
                                        description="target standard error of OSL's eta2")] = 0.03,
    delta_bic: Annotated[float, Query(gt=0.0, le=1e4, allow_inf_nan=False,
                                      description="target BIC gap of every rival over OSL")] = 10.0,
    overloads_g: Annotated[list[float] | None, Query(max_length=20, description="the piston set, g (repeat the "
                                                     "parameter); default: the overloads used so far")] = None,
    overload_mass_total_max_g: Annotated[float | None, Query(ge=0.0, le=1e6, allow_inf_nan=False,
                                                             description="heaviest column a piston may sit on, g; "
                                                             "default: the heaviest loaded so far")] = None,
) -> Response:
    """Proposed fills (poured mass, overload, how many), ranked by progress per bench hour towards the
    targets, each with its expected shrink of the OSL (eta1, eta2) error ellipse, its expected Delta BIC
    against each rival model, and its bench time from the rig's recorded step timings."""
    sel = await t.resolve(request)
    for i, q in enumerate(overloads_g or []):  # an unbounded piston mass overflowed the planner's determinants
        if not (0.0 <= q <= MAX_OVERLOAD_G):
            raise AnalysisInputError(f"overloads_g[{i}]={q!r} g is outside [0, {MAX_OVERLOAD_G:g}] g")
    pistons = None if overloads_g is None else tuple(sorted({round(q, 9) for q in overloads_g}))
    key = ("plan", sel, fills, count, eta2_stderr, delta_bic, pistons, overload_mass_total_max_g)
    return await cached_json(request, key, lambda c: planning.plan(
        analysis.in_tube(c.runs(), sel.diameter_cm, sel.rig), density_g_cm3=sel.density_g_cm3,
        phi_w_deg=sel.phi_w_deg, fills=fills, count=count,
        mass_tolerance_g=sel.mass_tolerance_g, eta2_stderr=eta2_stderr, delta_bic=delta_bic, overloads_g=pistons,
        overload_mass_total_max_g=overload_mass_total_max_g))
