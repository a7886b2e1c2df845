"""Response shapes of the analysis endpoints, for the OpenAPI reference (/docs) and for tests.

The routes serve cached JSON bytes built by ``analysis``/``overload``; these models describe
those bytes exactly (``extra="forbid"``), and a test validates real responses against them so
the documentation cannot drift from what is served.  ``None`` stands for "not applicable" or
"never" (e.g. a validity limit that does not exist is ``null``, not infinity).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class EnsemblePointRead(_Strict):
    mass_total_g: float
    overload_g: float
    mass_apparent_g: float
    delta_g: float  # ensemble dispersion (sample std, ddof=1; 0 when n == 1)
    sem_g: float
    n: int
    run_ids: list[int]


class RunReason(_Strict):
    run_id: int
    reason: str


class EnsembleRead(_Strict):
    density_g_cm3: float
    overload_g: float
    mass_tolerance_g: float
    n_runs_used: int
    points: list[EnsemblePointRead]
    skipped: list[RunReason]  # runs that do not bracket rho*
    excluded: list[RunReason]
    include_unrelaxed: bool
    unrelaxed_steps: int  # steps of the selected runs whose relaxation timed out
    unrelaxed_steps_left_out: int
    generation: int | None = None


class ParamRead(_Strict):
    value: float | None
    stderr: float | None
    bootstrap_stderr: float | None
    unit: str
    fixed: bool


class ValidityRead(_Strict):
    singular_mass_total_g: list[float | None] | None = None
    field_unbounded_from_mass_total_g: float | None = None
    undefined_from_mass_total_g: float | None = None
    reason: str
    points_beyond_field_bound: int | None = None


class FitRead(_Strict):
    model: str
    version: str
    description: str
    success: bool
    message: str
    n: int
    e: float | None = None
    params: dict[str, ParamRead] | None = None
    m_inf_g: float | None = None
    derived: dict[str, float | None] | None = None
    residuals: list[float | None] | None = None
    model_values_g: list[float | None] | None = None
    delta_floor_g: float | None = None
    all_converged: bool | None = None
    converged: list[bool] | None = None  # per ensemble point
    warnings: list[str] | None = None
    validity: ValidityRead | None = None
    free: list[str] | None = None  # the fitted parameters, in the order of ``covariance``
    covariance: list[list[float | None]] | None = None
    error_model: str | None = None  # "sigma": errors from the points' sem; "scaled": reduced chi-square


class FitsRead(_Strict):
    density_g_cm3: float
    overload_g: float
    diameter_cm: float
    phi_w_deg: float
    warnings: list[str]
    ensemble: EnsembleRead
    fits: list[FitRead]
    generation: int | None = None


class PredictionPoint(_Strict):
    mass_total_g: float
    overload_g: float
    mass_apparent_g: float | None
    converged: bool


class ComparisonRow(_Strict):
    mass_total_g: float
    measured_mass_apparent_g: float
    delta_g: float
    n: int
    predicted_mass_apparent_g: float | None
    deviation_g: float | None
    deviation_over_delta: float | None
    converged: bool
    collapse: float | None  # (M_e - M_inf f0)/Q, Fig. 2 inset; None at Q = 0


class OvershootRead(_Strict):
    max_mass_apparent_g: float | None = None
    at_mass_total_g: float | None = None
    converged: bool | None = None
    message: str | None = None


class ModelPrediction(_Strict):
    model: str
    fitted_params: dict[str, float | None]
    available: bool
    message: str | None = None
    m_inf_g: float | None = None
    points: list[PredictionPoint] | None = None
    all_converged: bool | None = None
    comparison: list[ComparisonRow] | None = None
    overshoot: OvershootRead | None = None


class PredictionsRead(_Strict):
    density_g_cm3: float
    diameter_cm: float
    phi_w_deg: float
    overload_g: float
    warnings: list[str]
    measured: EnsembleRead
    predictions: list[ModelPrediction]
    generation: int | None = None


class CampaignRead(_Strict):
    n_runs: int
    n_excluded: int
    n_usable: int
    overloads_g: list[float]
    density_range_g_cm3: list[float] | None
    suggested_density_g_cm3: float | None
    models: list[str]
    generation: int | None = None
