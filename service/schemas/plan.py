"""Response shape of ``GET /plan`` (checked against served JSON in tests/test_service/test_plan.py)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class ProposalRead(BaseModel):
    """One proposed batch of fills: M_t and Q (g), how many, the expected gain and the bench time (s)."""

    model_config = ConfigDict(extra="forbid")
    mass_total_g: float
    overload_g: float
    fills: int
    # ellipse_area_ratio, <param>_stderr_after for OSL's free parameters, delta_bic_<rival> per rival
    expected_gain: dict[str, float | None]
    bench_time_s: float
    score_per_hour: float  # progress towards the targets per hour of bench time


class PlanRead(BaseModel):
    """``GET /plan``: proposals at a density (g/cm3), the campaign's current state and the fits behind them."""

    model_config = ConfigDict(extra="forbid")
    density_g_cm3: float
    proposals: list[ProposalRead]
    # <param>_stderr and delta_bic_<rival> now; points, fills, time_per_fill_s
    current: dict[str, float | int | None]
    fits: dict[str, dict[str, float]]  # the parameters each proposal's gains were computed at
    basis: str
    generation: int  # the store generation the plan was computed on (changes when a run lands)
