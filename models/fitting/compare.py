"""The comparison of fits to the same points: AIC/BIC, the best model, and likelihood ratios of nested pairs.

All fits compared in one call must use the same points and errors: their -2 ln L then share one
constant (result.py), and differences are meaningful.  The wording of a BIC difference follows Kass &
Raftery (1995).  ``compare_fits`` takes ``FitResult``s, or the service's fit documents (mappings with the
same names: model, success, n_params, minus_two_log_l, aic, bic, all_converged).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from .result import FitResult

CRITERION = "BIC = -2 ln L + k ln N; AIC = -2 ln L + 2 k (Gaussian errors, the points' sem)"

# Rival explanations a lab wants weighed against each other even when a third model fits best: OSL
# (the paper's) against the isotropic elastic column.  When one of them is the best model its
# statement already says it; otherwise the pair gets a statement of its own.
RIVALS = (("osl", "elastic"),)

# Nested pairs (smaller model, larger model, the constraint that turns the larger into the smaller,
# whether that constraint sits on the boundary of the larger model's parameter space).
NESTED = (("janssen", "empirical", "m_b_g = 0", True),)


@dataclass(frozen=True)
class ModelScore:
    """One successful fit's likelihood figures, and its distance to the best."""

    model: str
    n_params: int
    minus_two_log_l: float
    aic: float
    bic: float
    delta_aic: float
    delta_bic: float
    all_converged: bool | None


@dataclass(frozen=True)
class NestedTest:
    """The likelihood-ratio test of a smaller model nested in a larger one."""

    smaller: str
    larger: str
    constraint: str
    lr_statistic: float
    df: int
    p_value: float
    boundary: bool
    statement: str


@dataclass(frozen=True)
class Comparison:
    """Every successful fit by BIC (best first), the best, the statements to print, the nested tests."""

    criterion: str
    best: str | None
    models: tuple[ModelScore, ...]
    statements: tuple[str, ...]
    nested: tuple[NestedTest, ...]

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict (the service's ``comparison``)."""
        return {"criterion": self.criterion, "best": self.best, "models": [asdict(m) for m in self.models],
                "statements": list(self.statements), "nested": [asdict(t) for t in self.nested]}


def strength(d_bic: float) -> str:
    """Kass & Raftery's words for a BIC difference."""
    if d_bic > 10:
        return "very strong"
    if d_bic > 6:
        return "strong"
    if d_bic > 2:
        return "positive"
    return "not worth more than a mention"


def _scores(fit: FitResult | Mapping[str, Any]) -> Mapping[str, Any]:
    if isinstance(fit, FitResult):
        return {"model": fit.model, "success": fit.success, "n_params": fit.n_params,
                "minus_two_log_l": fit.minus_two_log_l, "aic": fit.aic, "bic": fit.bic, "all_converged": fit.converged}
    return fit


def compare_fits(fits: Sequence[FitResult | Mapping[str, Any]]) -> Comparison:
    """Compare fits of several models to the same points (failed fits and fits without BIC are left out)."""
    ok = sorted((f for f in map(_scores, fits) if f.get("success") and f.get("bic") is not None),
                key=lambda f: f["bic"])
    models = tuple(ModelScore(f["model"], f["n_params"], f["minus_two_log_l"], f["aic"], f["bic"],
                              f["aic"] - min(g["aic"] for g in ok), f["bic"] - ok[0]["bic"], f.get("all_converged"))
                   for f in ok)
    statements = [_preferred(ok[0], f) for f in ok[1:]]
    by_name = {f["model"]: f for f in ok}
    for one, other in RIVALS:
        if one in by_name and other in by_name and ok[0]["model"] not in (one, other):
            statements.append(_preferred(*sorted((by_name[one], by_name[other]), key=lambda f: f["bic"])))
    nested = tuple(_nested(by_name[small], by_name[big], constraint, boundary)
                   for small, big, constraint, boundary in NESTED if small in by_name and big in by_name)
    if ok and any(not f.get("all_converged", True) for f in ok):
        statements.append("some model values are not converged: their -2 ln L is approximate")
    return Comparison(CRITERION, ok[0]["model"] if ok else None, models, tuple(statements), nested)


def _preferred(win: Mapping[str, Any], lose: Mapping[str, Any]) -> str:
    d_bic = lose["bic"] - win["bic"]
    return f"{win['model'].upper()} preferred over {lose['model'].upper()} by dBIC = {d_bic:.1f} ({strength(d_bic)})"


def _nested(small: Mapping[str, Any], big: Mapping[str, Any], constraint: str, boundary: bool) -> NestedTest:
    """2 ln LR of ``big`` over ``small``; on a boundary constraint (m_b >= 0) the statistic follows
    1/2 chi2(0) + 1/2 chi2(1) (Self & Liang 1987), so the p-value is halved."""
    from scipy.stats import chi2 as chi2_dist  # here, not at import: scipy.stats is slow to load

    lr = max(small["minus_two_log_l"] - big["minus_two_log_l"], 0.0)
    df = big["n_params"] - small["n_params"]
    if boundary:
        p = 1.0 if lr <= 0.0 else float(0.5 * chi2_dist.sf(lr, df))
    else:
        p = float(chi2_dist.sf(lr, df))
    s, b = small["model"], big["model"]
    return NestedTest(s, b, constraint, lr, df, p, boundary,
                      f"likelihood ratio {b.upper()} vs {s.upper()} ({constraint}): 2 ln LR = {lr:.2f} on {df} df, "
                      f"p = {p:.3g}")
