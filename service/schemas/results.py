"""Response shapes of the analysis endpoints, for the OpenAPI reference (/docs) and for tests.

The routes serve cached JSON bytes built by ``analysis``/``overload``; these models describe
those bytes exactly (``extra="forbid"``), and a test validates real responses against them so
the documentation cannot drift from what is served.  ``None`` stands for "not applicable" or
"never" (e.g. a validity limit that does not exist is ``null``, not infinity).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class EnsemblePointRead(_Strict):
    """One ensemble point: M_t, Q, mean M_e, dispersion Delta and standard error (all g), from n runs."""

    mass_total_g: float
    overload_g: float
    mass_apparent_g: float
    delta_g: float  # ensemble dispersion (sample std, ddof=1; 0 when n == 1)
    sem_g: float
    n: int
    run_ids: list[int]
    delta_used_g: float | None = None  # the Delta the fits weigh with: own spread, or the model's (few fills)
    sem_used_g: float | None = None  # delta_used_g / sqrt(n): the point's standard error in the fits
    delta_from_model: bool | None = None  # True: n < dispersion.sparse_n, Delta from the dispersion model
    delta_extrapolated: bool | None = None  # True: that Delta lies outside dispersion.calibrated_mass_range_g


class RunReason(_Strict):
    """A run left out, with why."""

    run_id: int
    reason: str


class DispersionParams(_Strict):
    """The dispersion law's parameters (see DispersionRead); None where not determined."""

    amplitude_g: float | None
    exponent: float | None
    density_slope_cm3_g: float | None


class DispersionRead(_Strict):
    """Delta(M_e, rho) fitted to the campaign's groups with two or more fills (models.dispersion)."""

    available: bool
    message: str
    form: str
    params: DispersionParams
    reference_mass_g: float
    reference_density_g_cm3: float | None
    floor_g: float
    n_groups: int
    n_densities: int
    dof: float
    deviance_per_dof: float | None
    sparse_n: int  # points with fewer fills take their Delta from the model
    calibrated_mass_range_g: list[float] | None = None  # [lowest, highest] M_e of the fitted groups


class EnsembleRead(_Strict):
    """``GET /ensemble``: the averaged M_e(M_t) points at the selected density and overload."""

    density_g_cm3: float
    overload_g: float
    mass_tolerance_g: float  # M_t grouping tolerance
    overload_tolerance_g: float | None = None  # Q selection/grouping tolerance (independent of M_t's)
    dispersion: DispersionRead | None = None
    n_runs_used: int
    points: list[EnsemblePointRead]
    skipped: list[RunReason]  # runs that do not bracket rho*
    excluded: list[RunReason]
    include_unrelaxed: bool
    unrelaxed_steps: int  # steps of the selected runs whose relaxation timed out
    unrelaxed_steps_left_out: int
    generation: int | None = None


class ParamRead(_Strict):
    """A fitted parameter: value, standard errors (curvature, bootstrap), unit, and profile-likelihood intervals."""

    value: float | None
    stderr: float | None
    bootstrap_stderr: float | None
    unit: str
    fixed: bool
    # profile-likelihood 68.3 % / 95 % intervals (chi2 + 1 / + 3.84), [low, high]; a limit is null where
    # the search did not find it (the fit's warnings say why)
    profile_interval_68: list[float | None] | None = None
    profile_interval_95: list[float | None] | None = None
    # [low, high]: that limit is the parameter's bound (chi2 does not rise enough before it): one-sided there
    profile_interval_68_at_bound: list[bool] | None = None
    profile_interval_95_at_bound: list[bool] | None = None
    # the intervals this reply vouches for, [low, high]: the profile's where interval_kind is "profile", else
    # value -+ 1 and 1.96 stderr ("linearised"); null without an error
    interval_68: list[float | None] | None = None
    interval_95: list[float | None] | None = None
    # "profile", "profile-tested" (the default's for OSL where the linearisation check fails), "profile-calibrated"
    # (?intervals=calibrated) or "linearised"
    interval_kind: str | None = None
    # the rise of chi^2 (in units of the errors' scale) at the profile interval's ends: 1 and 3.84 (chi2(1),
    # Wilks), or those calibrated by a parametric bootstrap (?intervals=calibrated); null without a profile
    lr_threshold_68: float | None = None
    lr_threshold_95: float | None = None
    # [at the low end, at the high end]: the same, per end; where interval_kind is "profile-tested" each end has
    # its own (the likelihood-ratio test's critical value drawn at that end) and lr_threshold_68/95 are null
    lr_threshold_68_ends: list[float] | None = None
    lr_threshold_95_ends: list[float] | None = None


class ValidityRead(_Strict):
    """Where a fitted model stops holding, as M_t (g), and why."""

    singular_mass_total_g: list[float | None] | None = None
    field_unbounded_from_mass_total_g: float | None = None
    undefined_from_mass_total_g: float | None = None
    reason: str
    points_beyond_field_bound: int | None = None


class FitRead(_Strict):
    """One model's fit to the ensemble: success, chi2 per point, parameters, validity and warnings."""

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
    interval: str | None = None  # which interval each stderr is
    # the linearisation check: per parameter and level ("68.3", "95"), [low, high] rise of chi2 at value -+ z
    # stderr (along the linearised profile path) over the z^2 a quadratic chi2 gives; ~1 where linear
    linearity: dict[str, dict[str, list[float | None]]] | None = None
    linearised_trusted: bool | None = None  # every ratio within 1 +- 0.25 (models.fitting.LINEARITY_TOLERANCE)
    chi2: float | None = None  # sum ((M_e - model) / sem_used)^2
    minus_two_log_l: float | None = None  # -2 ln L up to a constant shared by the fits of one response
    aic: float | None = None
    bic: float | None = None
    n_params: int | None = None  # k in AIC/BIC


class ModelScore(_Strict):
    """One model's information criteria (-2 ln L, AIC, BIC and their differences to the best)."""

    model: str
    n_params: int
    minus_two_log_l: float | None
    aic: float | None
    bic: float | None
    delta_aic: float | None
    delta_bic: float | None  # BIC - the best BIC (0 for the preferred model)
    all_converged: bool | None


class NestedTest(_Strict):
    """Likelihood-ratio test of a model against a larger one that contains it."""

    smaller: str
    larger: str
    constraint: str  # what turns the larger model into the smaller
    lr_statistic: float | None  # 2 ln(L_larger / L_smaller)
    df: int
    p_value: float | None
    boundary: bool  # constraint on the parameter-space boundary: p from 1/2 chi2(0) + 1/2 chi2(df)
    statement: str


class ComparisonRead(_Strict):
    """The models ranked by BIC, with plain-language statements and the nested tests."""

    criterion: str
    best: str | None  # lowest BIC
    models: list[ModelScore]  # sorted by BIC
    statements: list[str]  # e.g. "OSL preferred over JANSSEN by dBIC = 12.3 (very strong)"
    nested: list[NestedTest]


class FitsRead(_Strict):
    """``GET /fits``: the ensemble and every requested model's fit, with their comparison."""

    density_g_cm3: float
    overload_g: float
    diameter_cm: float
    phi_w_deg: float
    warnings: list[str]
    # "auto" (default): profile intervals for the closed forms and wherever the linearisation check fails;
    # "linearised": stderr for every model, profile intervals for the closed forms only; "profile":
    # profile intervals for every model with free parameters (?intervals=profile); "calibrated": those
    # profiles at likelihood-ratio thresholds calibrated by a parametric bootstrap (lr_threshold_68/95)
    intervals: str | None = None
    ensemble: EnsembleRead
    fits: list[FitRead]
    comparison: ComparisonRead | None = None
    generation: int | None = None


# How a predicted point's standard error was obtained, or why it is null (service.analysis.predictions).
ErrorMethod = Literal["delta_method", "no_free_parameters", "unconverged", "parameter_at_bound", "no_covariance",
                      "derivative_failed"]


class PredictionPoint(_Strict):
    """One predicted point: M_e (g, None where not computed) at M_t and Q (g), and its standard error (g).

    ``mass_apparent_stderr_g`` is propagated from the fit's parameter covariance; ``error_method``
    says how (``delta_method``; ``no_free_parameters``: 0, nothing fitted) or why it is null
    (``unconverged``, ``parameter_at_bound``, ``no_covariance``, ``derivative_failed``)."""

    mass_total_g: float
    overload_g: float
    mass_apparent_g: float | None
    converged: bool
    mass_apparent_stderr_g: float | None
    error_method: ErrorMethod


class ComparisonRow(_Strict):
    """Measured against predicted M_e at one M_t (g), and the deviation in units of Delta."""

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
    """Where M_e(M_t) peaks under the overload (g), or why this is not known."""

    max_mass_apparent_g: float | None = None
    at_mass_total_g: float | None = None
    converged: bool | None = None
    message: str | None = None


class ModelPrediction(_Strict):
    """One fitted model's predictions: parameters, M_inf (g), points, comparison and overshoot."""

    model: str
    fitted_params: dict[str, float | None]
    available: bool
    message: str | None = None
    m_inf_g: float | None = None
    points: list[PredictionPoint] | None = None
    all_converged: bool | None = None
    stderr_note: str | None = None  # how the points' mass_apparent_stderr_g were obtained, or why they are null
    comparison: list[ComparisonRow] | None = None
    overshoot: OvershootRead | None = None


class PredictionsRead(_Strict):
    """``GET /predictions``: the measured ensemble and each fitted model's predictions at the selected overload."""

    density_g_cm3: float
    diameter_cm: float
    phi_w_deg: float
    overload_g: float
    warnings: list[str]
    measured: EnsembleRead
    predictions: list[ModelPrediction]
    generation: int | None = None


class TubeRead(_Strict):
    """One tube the runs come from: its diameter (cm), its unexcluded runs, their rig profiles, its suggested rho*."""

    diameter_cm: float
    n_runs: int
    run_ids: list[int]
    rigs: list[str]  # rig profiles of its runs (uploaded runs record none)
    suggested_density_g_cm3: float | None


class CampaignRead(_Strict):
    """``GET /campaign``: run counts, overloads (g) with data, density range and suggested target (g/cm3).

    ``suggested_density_g_cm3`` is null when the runs come from several tubes (``tubes``): select
    one with ``diameter_cm`` or ``rig``."""

    n_runs: int
    n_excluded: int
    n_usable: int
    overloads_g: list[float]
    density_range_g_cm3: list[float] | None
    suggested_density_g_cm3: float | None
    tubes: list[TubeRead]
    models: list[str]
    generation: int | None = None
