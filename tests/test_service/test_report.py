"""Campaign report helpers: which densities are used, and the joint truth test."""

from __future__ import annotations

import pytest

from service import report
from service.repository import RunData
from service.schemas.results import FitRead


def _fit(**doc) -> FitRead:
    """A fit result with only the fields a test names (the rest: a successful fit with nothing else)."""
    params = {k: {"stderr": None, "bootstrap_stderr": None, "unit": "", "fixed": False, **p}
              for k, p in doc.pop("params", {}).items()}
    return FitRead.model_validate({"model": "osl", "version": "", "description": "", "success": True,
                                   "message": "", "n": 0, **doc, "params": params})


def _run(run_id: int, densities: tuple[float, ...]) -> RunData:
    return RunData(run_id, 50.0, 0.0, 3.8, 22.0, None, "completed", False, None, densities,
                   tuple(30.0 for _ in densities), tuple(True for _ in densities))


def test_edge_densities_that_few_fills_bracket_are_left_out() -> None:
    runs = [_run(i, (1.52, 1.55, 1.59)) for i in range(19)] + [_run(19, (1.52, 1.55, 1.585))]
    chosen, notes = report.choose_densities(runs, candidates=(1.51, 1.53, 1.59), min_fraction=0.96)
    assert chosen == [1.53]
    assert any("1.51 g/cm3 left out: only 0%" in n for n in notes)
    assert any("1.59 g/cm3 left out: only 95%" in n for n in notes)


def test_the_truth_test_is_the_joint_chi_square() -> None:
    # uncorrelated: chi2 = sum of squared pulls; correlated: the ellipse, by hand
    fit = _fit(free=["eta1", "eta2"], covariance=[[0.01**2, 0.0], [0.0, 0.1**2]],
               params={"eta1": {"value": 0.62, "stderr": 0.01}, "eta2": {"value": 1.05, "stderr": 0.1}})
    text = report._pulls(fit, {"eta1": 0.64, "eta2": 0.97})
    assert "chi2 4.6 for 2 parameters" in text and "within" in text  # (-2)^2 + 0.8^2 = 4.64
    rho = -0.9
    fit.covariance = [[1e-4, rho * 1e-3], [rho * 1e-3, 1e-2]]
    d1, d2 = -2.0, 0.8  # in units of the errors
    chi2 = (d1 * d1 - 2 * rho * d1 * d2 + d2 * d2) / (1 - rho * rho)
    assert f"chi2 {chi2:.1f}" in report._pulls(fit, {"eta1": 0.64, "eta2": 0.97})
    assert chi2 > 5.991 and "OUTSIDE" in report._pulls(fit, {"eta1": 0.64, "eta2": 0.97})


@pytest.mark.parametrize("fit", [{"free": [], "covariance": None, "params": {}}])
def test_no_errors_to_compare_with_is_said(fit) -> None:
    assert "no error to compare with" in report._pulls(_fit(**fit), {"eta1": 0.6})


def test_with_the_truths_chi2_the_joint_test_is_the_likelihood_ratio() -> None:
    # issue 18: the linearised ellipse missed the truth 4 times in 27 sparse demo fits; the likelihood-ratio
    # region 2 ln LR = chi2(truth) - chi2_min <= 5.99 follows the bent valley instead
    fit = _fit(free=["eta1", "eta2"], covariance=[[0.01**2, 0.0], [0.0, 0.1**2]], chi2=7.0, n=10,
               params={"eta1": {"value": 0.62, "stderr": 0.01}, "eta2": {"value": 1.05, "stderr": 0.1}})
    true = {"eta1": 0.64, "eta2": 0.97}  # the ellipse says chi2 4.6
    assert "within the 95% likelihood region: 2 ln LR 5.5 for 2" in report._pulls(fit, true, chi2_truth=12.5)
    assert "OUTSIDE the 95% likelihood region: 2 ln LR 6.5" in report._pulls(fit, true, chi2_truth=13.5)
    # a fit whose errors were scaled for misfit (chi2 40 for 8 dof, p < 0.01): the threshold carries the scale
    misfit = fit.model_copy(update={"chi2": 40.0})
    assert "within the 95% likelihood region: 2 ln LR 5.6 for 2" in report._pulls(misfit, true, chi2_truth=68.0)
