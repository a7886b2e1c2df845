"""Statistics of the served fits on simulated campaigns: sparse points, grouping, model comparison.

Campaigns come from the simulator's truth (OSL with the paper's Table 1 parameters) and its
packing-noise model (tests/helpers/campaign.py), as the analysis reads them from the store.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2 as chi2_dist

from service import analysis
from service.schemas.results import FitRead
from tests.helpers.campaign import simulated_runs

MASSES = (10, 25, 50, 75, 100, 125, 175, 200)
RHO = 1.55


@pytest.fixture(scope="module")
def campaign():
    runs = simulated_runs(MASSES, 8, seed=1)
    return runs, analysis.fits(runs, analysis.Selection(RHO), ("janssen", "osl"))


def _params(doc: dict) -> dict[str, dict[str, tuple[float, float]]]:
    return {f.model: {k: (p.value, p.stderr) for k, p in f.params.items() if not p.fixed}
            for f in doc.fits}


@pytest.mark.parametrize("extra_mass_g", [150.0, 50.0, 5.0])
def test_one_extra_fill_moves_no_parameter_by_more_than_a_third_of_its_error(campaign, extra_mass_g) -> None:
    # issue 11: one uploaded fill at a new mass used to move Janssen's M_inf by 4.6 standard errors
    runs, before = campaign
    extra = simulated_runs((extra_mass_g,), 1, seed=99, first_id=10_000)
    after = analysis.fits(runs + extra, analysis.Selection(RHO), ("janssen", "osl"))
    new = [p for p in after.ensemble.points if 10_000 in p.run_ids][0]
    if new.n == 1:  # a new point: its Delta comes from the dispersion model, not a floor
        assert new.delta_from_model and new.delta_used_g > 0.01
    p0, p1 = _params(before), _params(after)
    for model, params in p0.items():
        for name, (value, stderr) in params.items():
            moved = abs(p1[model][name][0] - value) / stderr
            assert moved <= 0.3, (model, name, extra_mass_g, moved)


def test_every_fit_reports_aic_bic_and_the_comparison_says_which_is_preferred(campaign) -> None:
    runs, doc = campaign
    pts = doc.ensemble.points
    n = len(pts)
    sem = np.array([p.sem_used_g for p in pts])
    m_e = np.array([p.mass_apparent_g for p in pts])
    for fit in doc.fits:
        chi2 = float(np.sum(((m_e - np.array(fit.model_values_g)) / sem) ** 2))  # by hand
        k = sum(not p.fixed for p in fit.params.values())
        assert fit.chi2 == pytest.approx(chi2, rel=1e-9)
        assert fit.n_params == k
        assert fit.aic == pytest.approx(chi2 + 2 * k, rel=1e-9)
        assert fit.bic == pytest.approx(chi2 + k * math.log(n), rel=1e-9)
    comp = doc.comparison
    bics = {f.model: f.bic for f in doc.fits}
    best = min(bics, key=bics.get)
    other = max(bics, key=bics.get)
    assert comp.best == best == "osl"  # the simulator's truth is OSL
    assert f"OSL preferred over JANSSEN by dBIC = {bics[other] - bics[best]:.1f}" in comp.statements[0]


def test_nested_models_get_a_likelihood_ratio_test(campaign) -> None:
    runs, _ = campaign
    doc = analysis.fits(runs, analysis.Selection(RHO), ("janssen", "empirical"))
    (test,) = doc.comparison.nested
    fits = {f.model: f for f in doc.fits}
    lr = fits["janssen"].chi2 - fits["empirical"].chi2
    assert test.lr_statistic == pytest.approx(max(lr, 0.0), rel=1e-9, abs=1e-9)
    # m_b >= 0 is a boundary: the null distribution is 1/2 chi2(0) + 1/2 chi2(1)
    expected = 1.0 if lr <= 0 else 0.5 * chi2_dist.sf(lr, 1)
    assert test.p_value == pytest.approx(expected, rel=1e-9)


def test_the_mass_tolerance_does_not_merge_overloads() -> None:
    runs = simulated_runs((50, 100), 3, seed=2) + simulated_runs((50, 100), 3, seed=3, overload_g=20.0, first_id=100)
    ens = analysis.ensemble(runs, analysis.Selection(RHO, mass_tolerance_g=25.0))
    assert [p.overload_g for p in ens.points] == [0.0, 0.0]
    assert [p.n for p in ens.points] == [3, 3]
    wide = analysis.ensemble(runs, analysis.Selection(RHO, mass_tolerance_g=25.0, overload_tolerance_g=25.0))
    assert sum(p.n for p in wide.points) == 12  # asked for: both overloads, then grouped by Q within 25 g


def test_a_missing_overload_is_named_as_the_cause() -> None:
    runs = simulated_runs((50, 100), 2, seed=4)
    doc = analysis.fits(runs, analysis.Selection(RHO, overload_g=7.0), ("janssen",))
    assert any("no runs at Q = 7 g" in w for w in doc.warnings), doc.warnings
    assert not any("phi_w_deg" in w for w in doc.warnings), doc.warnings


def _scored(model: str, chi2: float, k: int, n: int = 10) -> FitRead:
    return FitRead(model=model, version="", description="", success=True, message="", n=n, n_params=k,
                   minus_two_log_l=chi2, aic=chi2 + 2 * k, bic=chi2 + k * math.log(n), all_converged=True)


def test_osl_and_elastic_are_always_weighed_against_each_other() -> None:
    # a third model fits best: the OSL/elastic pair still gets its own statement (BIC difference by hand)
    fits = [_scored("janssen", 5.0, 1), _scored("osl", 20.0, 2), _scored("elastic", 6.0, 1)]
    d_bic = (20.0 + 2 * math.log(10)) - (6.0 + math.log(10))
    statements = analysis.compare(fits).statements
    assert statements[-1] == f"ELASTIC preferred over OSL by dBIC = {d_bic:.1f} (very strong)"
    # one of them is the best: its statement already weighs the pair, nothing is added
    fits = [_scored("janssen", 9.0, 1), _scored("osl", 2.0, 2), _scored("elastic", 6.0, 1)]
    statements = analysis.compare(fits).statements
    assert len(statements) == 2 and sum("OVER ELASTIC" in s.upper() for s in statements) == 1


def test_the_empirical_fit_of_an_elastic_world_says_its_m_b_interval_is_one_sided() -> None:
    # single fills of the simulator's elastic truth, no repeated fills (no dispersion model: unweighted,
    # errors scaled): the empirical fit used to fail in its profile ("f(a) and f(b) must have different signs")
    runs = simulated_runs((15, 30, 60, 120, 180), 1, seed=2, model="elastic", params={"nu": 0.45})
    (fit,) = analysis.fits(runs, analysis.Selection(1.53), ("empirical",)).fits
    assert fit.success, fit.message
    m_b = fit.params["m_b_g"]
    assert m_b.profile_interval_95[0] == 0.0 and m_b.profile_interval_95_at_bound == [True, False]
    lo, hi = m_b.profile_interval_68
    assert m_b.profile_interval_68_at_bound == [lo == 0.0, False] and hi > m_b.value
    assert fit.params["m_inf_g"].profile_interval_95_at_bound == [False, False]
    assert "one-sided there" in fit.interval and any("reaches the bound m_b_g = 0" in w for w in fit.warnings)


def test_single_fills_warn_that_osl_linearised_errors_do_not_cover_and_name_the_profile(campaign) -> None:
    # the coverage benchmark: with one fill per point OSL's linearised intervals miss their level
    single = simulated_runs(MASSES, 1, seed=5)
    doc = analysis.fits(single, analysis.Selection(RHO), ("osl",), intervals="linearised")
    assert [p.n for p in doc.ensemble.points] == [1] * len(doc.ensemble.points)
    assert any("single fills" in w and "intervals=auto serves its tested profile intervals" in w
               for w in doc.warnings), doc.warnings
    # the default (auto): this fit's linearisation check fails, so it serves its profile intervals itself
    auto = analysis.fits(single, analysis.Selection(RHO), ("osl",))
    (fit,) = auto.fits
    assert fit.linearised_trusted is False
    assert all(p.interval_kind == "profile-tested" for k, p in fit.params.items() if k in fit.free)
    assert not any("single fills" in w for w in auto.warnings), auto.warnings
    _, eight = campaign  # 8 fills per point: the linearised errors cover, no such warning
    assert not any("single fills" in w for w in eight.warnings), eight.warnings
    janssen = analysis.fits(single, analysis.Selection(RHO), ("janssen",))  # Janssen's do cover
    assert not any("single fills" in w for w in janssen.warnings), janssen.warnings


def test_a_single_fill_below_the_dispersion_groups_is_flagged_as_extrapolated(campaign) -> None:
    # issue 18: a single fill at 3 g, below the groups the dispersion model was fitted on, took a Delta of
    # 0.60-0.66 of the true one and nothing said the model was extrapolating
    runs, before = campaign
    groups = [p.mass_apparent_g for p in before.ensemble.points if p.n >= 2]
    low, high = before.ensemble.dispersion.calibrated_mass_range_g  # groups at rho* and its neighbours
    assert low <= min(groups) and high >= max(groups)
    assert not any(p.delta_extrapolated for p in before.ensemble.points)
    assert not [w for w in before.warnings if "extrapolating" in w]
    extra = simulated_runs((3.0,), 1, seed=5, first_id=20_000)
    after = analysis.fits(runs + extra, analysis.Selection(RHO), ("janssen",))
    new = [p for p in after.ensemble.points if 20_000 in p.run_ids][0]
    assert new.n == 1 and new.mass_apparent_g < min(groups)
    assert new.delta_from_model and new.delta_extrapolated
    flagged = [p for p in after.ensemble.points if p.delta_extrapolated]
    assert flagged == [new]  # the 8-fill points inside the range are not
    warning = [w for w in after.warnings if "extrapolating" in w]
    assert len(warning) == 1 and warning[0].startswith("1 point(s) at M_e = ")
