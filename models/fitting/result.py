"""The outcome of a fit: ``FitResult``, with ``to_dict()`` for the wire and ``report()`` for a reader.

One type from the optimiser to the service: the parameters and their errors, the curve, E and the
likelihood figures, the linearisation check and the intervals the fit vouches for, and every warning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

LINEAR_Z = {"68.3": 1.0, "95": 1.959964}  # the linearised interval's half-width in stderr


@dataclass(frozen=True)
class FitResult:
    """Outcome of one fit: parameters with errors, E, residuals, validity, success and message."""

    model: str
    version: str
    params: dict[str, float]
    stderr: dict[str, float | None]
    bootstrap_stderr: dict[str, float] | None
    fixed: tuple[str, ...]
    e: float | None  # None only when the model could not be evaluated at all
    n: int
    residuals: tuple[float, ...]  # (M_e_i - model_i) / Delta_i (floored)
    model_values_g: tuple[float, ...]
    success: bool
    message: str
    m_inf_g: float | None
    derived: dict[str, float] = field(default_factory=dict)
    converged: bool = True  # every model value is converged (OSL-3D validity)
    warnings: tuple[str, ...] = ()
    delta_floor_g: float = 0.0
    n_starts: int = 1
    axis_length_cm: float = 0.0
    error_model: str = "scaled"  # "sigma": from the points' standard errors; "scaled": reduced chi-square
    covariance: tuple[tuple[float, ...], ...] | None = None  # of the free parameters, in ``free`` order
    free: tuple[str, ...] = ()
    chi2: float | None = None  # sum ((M_e_i - model_i) / sigma_i)^2 (error_model "sigma"), else None
    minus_two_log_l: float | None = None  # -2 ln L up to a constant shared by every model on these points
    aic: float | None = None  # -2 ln L + 2 k
    bic: float | None = None  # -2 ln L + k ln N
    n_params: int = 0  # k: free parameters (+ 1 for the common error scale when it is estimated)
    # profile-likelihood intervals: {parameter: {"68.3": (low, high), "95": (low, high)}}; a limit at a
    # bound of the parameter is the bound itself (the interval is open there)
    profile: dict[str, dict[str, tuple[float, float]]] | None = None
    # per parameter and level, whether the (low, high) limit is the parameter's bound: one-sided there
    profile_at_bound: dict[str, dict[str, tuple[bool, bool]]] | None = None
    # how the covariance Jacobian was taken for a numerically solved model: {"step": {name: h},
    # "resolution": N (OSL), "max_error_share": max eps_i / sigma_i}; None: the optimiser's own Jacobian
    # (closed forms, where it is exact)
    jacobian: dict[str, Any] | None = None
    # the linearisation check: {parameter: {"68.3": (low, high), "95": (low, high)}}, each the rise of chi^2
    # at theta_hat -+ z along the linearised profile path over the z^2 a quadratic chi^2 gives (1 when
    # linear; None where the path leaves the bounds or the model cannot be evaluated there)
    linearity: dict[str, dict[str, tuple[float | None, float | None]]] | None = None
    linearised_trusted: bool | None = None  # every ratio within 1 +- LINEARITY_TOLERANCE; None: not checked
    # which intervals the fit vouches for: "linearised", "profile" (chi2(1) thresholds, Wilks),
    # "profile-calibrated" (thresholds from a parametric bootstrap of 2 ln LR, ``lr_calibration``) or
    # "profile-tested" (thresholds from a parametric bootstrap at each end, ``lr_tests``)
    interval_kind: str = "linearised"
    # the calibration (intervals.lr_calibration): {"replicates", "used", "seed", "thresholds": {name: {"68.3": q,
    # "95": q}}, "joint": {...}, "mean": {name: mean 2 ln LR}}, q in units of the errors' scale; None: Wilks
    lr_calibration: dict[str, Any] | None = None
    # the tested thresholds (intervals._tested: "profile-tested"): {"replicates", "seed", "thresholds":
    # {name: {"68.3": [at the low end, at the high end], "95": [...]}}, "used": {name: {level: [fitted, fitted]}}}
    lr_tests: dict[str, Any] | None = None

    def interval(self, name: str, level: str = "95") -> tuple[float, float] | None:
        """The ``level`` ("68.3" or "95") interval of parameter ``name`` that the fit vouches for: the
        profile-likelihood one where the fit has it, else value -+ z stderr; None without an error."""
        if self.profile is not None and name in self.profile:
            return self.profile[name][level]
        se = self.stderr.get(name)
        if se is None or name not in self.params:
            return None
        z = LINEAR_Z[level]
        return (self.params[name] - z * se, self.params[name] + z * se)

    def report(self) -> str:
        """A plain-text account of the fit, for a reader (lmfit's ``fit_report`` in spirit): the model and
        whether it converged, the goodness of fit, each parameter with its error and the 68 / 95 %
        intervals the fit vouches for (and which kind they are), then every warning."""
        lines = [f"[[fit]] {self.model} (version {self.version}): "
                 f"{'success' if self.success else 'FAILED'}: {self.message}",
                 f"    points {self.n}, free parameters {len(self.free)}, starts {self.n_starts}, "
                 f"error model {self.error_model}"]
        if self.e is not None:
            figures = [f"E = {self.e:.4g}"]
            dof = self.n - len(self.free)
            if self.chi2 is not None:
                figures.append(f"chi2 = {self.chi2:.4g} for {dof} dof")
            if self.bic is not None and self.aic is not None:
                figures.append(f"AIC = {self.aic:.4g}, BIC = {self.bic:.4g}")
            lines.append("    " + "; ".join(figures))
        if self.m_inf_g is not None:
            lines.append(f"    M_inf = {self.m_inf_g:.5g} g")
        lines.append(f"[[parameters]] intervals: {self.interval_kind}")
        for name, value in self.params.items():
            if name in self.fixed or name not in self.free:
                lines.append(f"    {name} = {value:.6g} (held)")
                continue
            se = self.stderr.get(name)
            text = f"    {name} = {value:.6g}" + (f" +- {se:.3g} (linearised 1 sigma)" if se is not None else
                                                   " (no error estimate)")
            for level in ("68.3", "95"):
                iv = self.interval(name, level)
                if iv is not None:
                    text += f"; {level} %: [{iv[0]:.6g}, {iv[1]:.6g}]"
            lines.append(text)
        if self.warnings:
            lines.append("[[warnings]]")
            lines += [f"    {w}" for w in self.warnings]
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-able dict (non-finite numbers as None)."""
        def clean(v: Any) -> Any:
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, (list, tuple)):
                return [clean(x) for x in v]
            return v

        return clean({
            "model": self.model, "version": self.version, "params": self.params, "stderr": self.stderr,
            "bootstrap_stderr": self.bootstrap_stderr, "fixed": list(self.fixed), "e": self.e, "n": self.n,
            "residuals": list(self.residuals), "model_values_g": list(self.model_values_g),
            "success": self.success, "message": self.message, "m_inf_g": self.m_inf_g,
            "derived": self.derived, "converged": self.converged, "warnings": list(self.warnings),
            "delta_floor_g": self.delta_floor_g, "n_starts": self.n_starts, "axis_length_cm": self.axis_length_cm,
            "error_model": self.error_model, "covariance": self.covariance, "free": list(self.free),
            "chi2": self.chi2, "minus_two_log_l": self.minus_two_log_l, "aic": self.aic, "bic": self.bic,
            "n_params": self.n_params, "profile": self.profile, "profile_at_bound": self.profile_at_bound,
            "jacobian": self.jacobian, "linearity": self.linearity, "linearised_trusted": self.linearised_trusted,
            "interval_kind": self.interval_kind, "lr_calibration": self.lr_calibration, "lr_tests": self.lr_tests,
        })
