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


def _janssen_runs(fills_per_mass: tuple[int, ...]) -> list[RunData]:
    """Fills of a Janssen column (M_inf 45 g) at 20, 40, 60 ... g, each with its own small offset."""
    import math

    runs, offsets = [], iter([0.31, -0.22, 0.17, -0.08, 0.26, -0.29, 0.12, 0.05])
    for i, n in enumerate(fills_per_mass):
        m_t = 20.0 * (i + 1)
        for _ in range(n):
            m_e = 45.0 * (1.0 - math.exp(-m_t / 45.0)) + next(offsets)
            runs.append(RunData(len(runs), m_t, 0.0, 3.8, 22.0, None, "completed", False, None, (1.52, 1.56, 1.59),
                                (m_e, m_e, m_e), (True, True, True)))
    return runs


def test_a_mass_with_a_single_fill_and_no_dispersion_model_is_summarised_without_a_warning() -> None:
    import warnings

    simulator = pytest.importorskip("simulator")
    rig = simulator.open_rig("report-single-fill", scene="paper")
    try:
        truth = report.truth_for(rig.truth_at, 1.56)
    finally:
        simulator.close_rig("report-single-fill")
    runs = _janssen_runs((2, 2, 1))  # a campaign stopped after the first fill of its third mass
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's divide-by-zero on the single fill's zero sem, before
        text, doc = report.summary(runs, 1.56, truth)
    assert [p.n for p in doc.ensemble.points] == [2, 2, 1] and doc.ensemble.points[2].sem_used_g == 0.0
    assert "1 of 3 point(s) without a spread of their own (a single fill)" in text
    assert "2 ln LR inf" not in text and "likelihood region: 2 ln LR" in text


def test_the_truths_chi2_is_on_the_fits_own_weights() -> None:
    # the fit's own parameters as the "truth": its chi^2 is the fit's chi2_min, single fill and floor included
    runs = _janssen_runs((2, 2, 1))
    _, doc = report.summary(runs, 1.56, None)
    fit = next(f for f in doc.fits if f.model == "janssen")
    own = {"model": "janssen", "params": {k: p.value for k, p in fit.params.items()}}
    assert report._chi2_at_truth(fit, own, doc) == pytest.approx(fit.chi2, rel=1e-6)
