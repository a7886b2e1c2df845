"""The fits' linearisation check and the intervals it selects (issue 18: intervals that cover by default).

References: the check's chi^2 rises recomputed by hand from Janssen's closed form (no code under test),
and the profile intervals computed on request by the same fit, which the automatic choice must return.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from models import fit_model, predict
from models.fitting import LINEARITY_TOLERANCE

RIG = dict(density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22.0)
MASSES = np.linspace(10.0, 120.0, 10)


def _janssen(m_t: np.ndarray, m_inf: float) -> np.ndarray:
    return m_inf * (1.0 - np.exp(-m_t / m_inf))  # Janssen's M_e without overload, by hand


def _osl_campaign(fills: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Means of ``fills`` fills per mass and their standard errors: OSL truth, the simulator's packing noise."""
    truth = predict("osl", {"eta1": 0.55, "eta2": 1.03}, mass_total_g=MASSES, tolerance=1e-3, **RIG)
    sd = 3.0 * (truth.mass_apparent_g / truth.m_inf_g) ** 2 + 1e-3
    draws = truth.mass_apparent_g[:, None] + sd[:, None] * np.random.default_rng(seed).standard_normal((10, fills))
    return draws.mean(axis=1), sd / math.sqrt(fills)


def test_the_check_is_the_chi2_rise_at_the_linearised_limits_over_the_quadratics() -> None:
    rng = np.random.default_rng(4)
    sem = 0.02 + 0.05 * _janssen(MASSES, 55.0)
    m_e = _janssen(MASSES, 55.0) + sem * rng.standard_normal(MASSES.size)
    fit = fit_model("janssen", MASSES, m_e, sem, sigma_g=sem, **RIG)
    best, se = fit.params["m_inf_g"], fit.stderr["m_inf_g"]
    chi2 = lambda m: float(np.sum(((m_e - _janssen(MASSES, m)) / sem) ** 2))  # noqa: E731
    for level, z in (("68.3", 1.0), ("95", 1.959964)):
        by_hand = tuple((chi2(best + side * z * se) - chi2(best)) / (z * z) for side in (-1.0, 1.0))
        assert fit.linearity["m_inf_g"][level] == pytest.approx(by_hand, rel=2e-3)
    ratios = [r for lv in fit.linearity["m_inf_g"].values() for r in lv]
    assert fit.linearised_trusted is all(abs(r - 1.0) <= LINEARITY_TOLERANCE for r in ratios)
    assert fit.interval_kind == "linearised" and fit.profile is None


@pytest.mark.slow
def test_sparse_osl_switches_to_its_profile_and_a_precise_campaign_keeps_the_linearised() -> None:
    truth = {"eta1": 0.55, "eta2": 1.03}
    m_e, sem = _osl_campaign(1, 1009)  # single fills
    delta = sem
    kw = dict(sigma_g=sem, **RIG)
    auto = fit_model("osl", MASSES, m_e, delta, auto_profile_levels=(0.6827, 0.95), **kw)
    assert auto.linearised_trusted is False and auto.interval_kind == "profile"
    asked = fit_model("osl", MASSES, m_e, delta, profile_levels=(0.6827, 0.95), **kw)
    for name in truth:
        for level in ("68.3", "95"):
            assert auto.profile[name][level] == pytest.approx(asked.profile[name][level], rel=1e-9)
    # the check measured a chi2 far off the quadratic somewhere (that is what it reports)
    worst = max(abs(math.log(r)) for lv in auto.linearity.values() for pair in lv.values() for r in pair if r)
    assert worst > math.log(1.0 + LINEARITY_TOLERANCE)
    plain = fit_model("osl", MASSES, m_e, delta, **kw)  # no profiles allowed: it must say so
    assert plain.profile is None and any("linearised errors are not reliable" in w for w in plain.warnings)

    m_e, sem = _osl_campaign(30, 30_002)  # 30 fills (errors known: the packing law)
    precise = fit_model("osl", MASSES, m_e, sem * math.sqrt(30), auto_profile_levels=(0.6827, 0.95), sigma_g=sem,
                        **RIG)
    assert precise.linearised_trusted is True and precise.interval_kind == "linearised" and precise.profile is None
    assert not any("not reliable" in w for w in precise.warnings)


def _empirical_by_hand(m_t: np.ndarray, m_inf: float, m_b: float) -> np.ndarray:
    # the empirical model (Janssen above an unscreened bottom mass m_b) written out for m_b below every M_t;
    # the same formula continues to m_b < 0, which the model's bound m_b >= 0 excludes
    return m_b + m_inf * (1.0 - np.exp(-(m_t - m_b) / m_inf))


def test_an_estimate_at_its_bound_is_said_to_have_neither_interval_vouched_for_by_name() -> None:
    sem = 0.02 + 0.05 * _janssen(MASSES, 55.0)
    for seed, at_bound in ((2, True), (0, False)):
        m_e = _janssen(MASSES, 55.0) + sem * np.random.default_rng(seed).standard_normal(MASSES.size)
        # reference, without the code under test: the unconstrained least squares of the formula by hand puts
        # m_b below 0 (so the bounded optimum is the bound) for seed 2, above it for seed 0
        free = least_squares(lambda t, m_e=m_e: (m_e - _empirical_by_hand(MASSES, t[0], t[1])) / sem, [50.0, 5.0]).x
        assert bool(free[1] < 0.0) is at_bound
        fit = fit_model("empirical", MASSES, m_e, sem, sigma_g=sem, profile_levels=(0.6827, 0.95), **RIG)
        assert fit.linearised_trusted is False  # the linearised path leaves the bound m_b >= 0
        neither = [w for w in fit.warnings if w.startswith("neither interval")]
        if at_bound:
            assert fit.params["m_b_g"] < 1e-6 and len(neither) == 2, fit.warnings
            assert "neither interval of m_b_g can be vouched for" in neither[0] and "m_b_g = 0" in neither[0]
            assert "m_inf_g" not in neither[0]
            # m_inf_g's profile runs along m_b_g = 0: its level is only approximate too, and it is said so
            assert neither[1].startswith("neither interval of m_inf_g can be vouched for: the estimate of m_b_g = 0 ")
        else:
            assert fit.params["m_b_g"] > 0.1 and not neither, fit.warnings


@pytest.mark.slow
def test_a_profile_that_finds_a_lower_chi2_restarts_the_fit_from_there() -> None:
    # single fills in a 2D slab (sd = 20 mg + 5 % of M_e): the likelihood has two valleys, and from its three
    # starts the optimiser stops at (0.65, 0.25), where the truth itself has a lower chi^2
    truth = predict("osl", {"eta1": 0.55, "eta2": 1.03}, mass_total_g=MASSES, tolerance=1e-3, dimension=2, **RIG)
    sd = 0.02 + 0.05 * truth.mass_apparent_g
    m_e = truth.mass_apparent_g + sd * np.random.default_rng(1002).standard_normal(MASSES.size)
    kw = dict(sigma_g=sd, dimension=2, **RIG)
    plain = fit_model("osl", MASSES, m_e, sd, **kw)  # no profile: nothing looks beyond the optimiser's point
    chi2_truth = float(np.sum(((m_e - truth.mass_apparent_g) / sd) ** 2))
    assert chi2_truth < plain.chi2 - 0.1, (chi2_truth, plain.chi2, plain.params)
    auto = fit_model("osl", MASSES, m_e, sd, auto_profile_levels=(0.6827, 0.95), **kw)
    assert auto.chi2 <= chi2_truth and auto.n_starts > plain.n_starts
    # the served intervals are drawn around the new minimum: both hold it
    for name, value in auto.params.items():
        low, high = auto.profile[name]["68.3"]
        assert low <= value <= high


@pytest.mark.slow
def test_a_calibrated_threshold_of_a_nearly_linear_fit_is_wilks_chi2() -> None:
    # precise Janssen points (sd 2 % of M_e): chi^2 is quadratic over the interval, so 2 ln LR follows chi2(1)
    # (reference: its closed-form quantiles 1.00 and 3.84, and mean 1).  With B = 599 the order
    # statistics scatter by sqrt(L (1 - L) / B) / pdf(q): 0.08 at 68.3 % and 0.30 at 95 %; 4 of those allowed
    from scipy.stats import chi2 as chi2_dist

    sem = 0.02 * _janssen(MASSES, 55.0)
    m_e = _janssen(MASSES, 55.0) + sem * np.random.default_rng(3).standard_normal(MASSES.size)
    fit = fit_model("janssen", MASSES, m_e, sem, sigma_g=sem, profile_levels=(0.6827, 0.95), calibration=599, **RIG)
    cal = fit.lr_calibration
    assert fit.interval_kind == "profile-calibrated" and cal["used"] == 599
    q = cal["thresholds"]["m_inf_g"]
    assert q["68.3"] == pytest.approx(chi2_dist.ppf(0.6827, 1), abs=4 * 0.078)
    assert q["95"] == pytest.approx(chi2_dist.ppf(0.95, 1), abs=4 * 0.30)
    assert cal["mean"]["m_inf_g"] == pytest.approx(1.0, abs=4 * math.sqrt(2.0 / 599))
    # the served interval is the profile at that threshold: chi^2 rises by q there (by hand), times the Birge
    # ratio squared, since this campaign does not fit its errors (chi^2 27 for 9 dof, p = 0.001; its
    # replicates are drawn with errors that much larger)
    chi2 = lambda m: float(np.sum(((m_e - _janssen(MASSES, m)) / sem) ** 2))  # noqa: E731
    chi2_min = chi2(fit.params["m_inf_g"])
    assert chi2_dist.sf(chi2_min, 9) < 0.01
    for end in fit.profile["m_inf_g"]["95"]:
        assert chi2(end) - chi2_min == pytest.approx(q["95"] * chi2_min / 9, rel=1e-3)


@pytest.mark.slow
def test_a_calibrated_threshold_at_a_bound_follows_the_mixture_not_chi2() -> None:
    # noise-free points of Janssen (the empirical model with m_b = 0, its bound): at a parameter on its bound
    # 2 ln LR follows 1/2 chi2(0) + 1/2 chi2(1) (Self & Liang 1987), whose 68.3 % quantile is chi2(1)'s
    # 36.5 % quantile, 0.22, not 1; the bootstrap from the fit (m_b = 0) must find it.  Scatter of the
    # 68.3 % order statistic of B = 299: sqrt(0.683 0.317 / 299) / (pdf_chi2(1)(0.22) / 2) = 0.07
    from scipy.stats import chi2 as chi2_dist

    sem = 0.02 + 0.05 * _janssen(MASSES, 55.0)
    fit = fit_model("empirical", MASSES, _janssen(MASSES, 55.0), sem, sigma_g=sem, profile_levels=(0.6827, 0.95),
                    calibration=299, **RIG)
    assert fit.params["m_b_g"] < 1e-3
    q = fit.lr_calibration["thresholds"]["m_b_g"]
    mixture_68 = float(chi2_dist.ppf(2 * 0.6827 - 1, 1))
    assert mixture_68 == pytest.approx(0.22, abs=0.01)
    assert q["68.3"] == pytest.approx(mixture_68, abs=4 * 0.07)
    assert q["95"] == pytest.approx(chi2_dist.ppf(0.90, 1), abs=1.7)  # 2.71 (order statistic sd 0.42)
    high = fit.profile["m_b_g"]["68.3"][1]
    wilks = fit_model("empirical", MASSES, _janssen(MASSES, 55.0), sem, sigma_g=sem, profile_levels=(0.6827, 0.95),
                      **RIG)
    assert fit.profile["m_b_g"]["68.3"][0] == 0.0 and high < wilks.profile["m_b_g"]["68.3"][1]


def test_the_calibration_is_reproducible_and_its_replicates_are_an_option() -> None:
    sem = 0.02 + 0.05 * _janssen(MASSES, 55.0)
    m_e = _janssen(MASSES, 55.0) + sem * np.random.default_rng(5).standard_normal(MASSES.size)
    a, b = (fit_model("janssen", MASSES, m_e, sem, sigma_g=sem, profile_levels=(0.95,), calibration=59, **RIG)
            for _ in range(2))
    assert a.lr_calibration == b.lr_calibration and a.profile == b.profile  # a fixed seed: a reply is cacheable
    assert set(a.lr_calibration["thresholds"]["m_inf_g"]) == {"95"}
    with pytest.raises(ValueError, match="calibration=-1"):
        fit_model("janssen", MASSES, m_e, sem, sigma_g=sem, calibration=-1, **RIG)


@pytest.mark.slow
def test_osl_with_eta2_at_its_bound_says_neither_interval_of_eta1_either() -> None:
    # the coverage benchmark's OSL row 4 (0.87, 0.49 at rho 1.59), single fills, seed 515: the eta1-eta2 valley
    # runs on past eta2's bound -3 (reference, by hand: chi^2 with eta2 = -10 and eta1 re-minimised is lower
    # still), so the fit sits at the bound, and eta1's profile runs along it
    from scipy.optimize import minimize_scalar

    rig = dict(density_g_cm3=1.59, diameter_cm=3.8, phi_w_deg=22.0)
    truth = predict("osl", {"eta1": 0.87, "eta2": 0.49}, mass_total_g=MASSES, tolerance=1e-3, **rig)
    sd = 3.0 * (truth.mass_apparent_g / truth.m_inf_g) ** 2 + 1e-3
    m_e = truth.mass_apparent_g + sd * np.random.default_rng(1515).standard_normal(MASSES.size)
    fit = fit_model("osl", MASSES, m_e, sd, sigma_g=sd, auto_profile_levels=(0.6827, 0.95), **rig)
    assert fit.params["eta2"] == pytest.approx(-3.0, abs=1e-6)

    def chi2_at(eta1: float, eta2: float) -> float:
        values = predict("osl", {"eta1": eta1, "eta2": eta2}, mass_total_g=MASSES, **rig).mass_apparent_g
        return float(np.sum(((m_e - values) / sd) ** 2))

    beyond = minimize_scalar(lambda e1: chi2_at(e1, -10.0), bounds=(2.0, 6.0), method="bounded")
    assert beyond.fun < fit.chi2 - 0.5
    neither = [w for w in fit.warnings if w.startswith("neither interval")]
    assert [w.split(" can ")[0] for w in neither] == ["neither interval of eta2", "neither interval of eta1"]
    assert "eta2 = -3 sits at its bound" in neither[1]


@pytest.mark.slow
def test_a_nearly_singular_covariance_does_not_collapse_the_profile_interval() -> None:
    # the coverage benchmark's 2D slab (truth 0.55, 1.03 from its own tracer), single fills, seed 28: the fit
    # lands far along the eta1-eta2 valley (eta2 ~ -0.27), where the Jacobian is nearly rank-deficient and the
    # linearised errors exceed the whole span between the bounds.  Used as the profile's step and tolerance
    # they made eta1's 68 % interval the estimate itself, and "at its bound" reach 0.001 and -3.
    # Reference: chi^2 re-minimised over eta2 by a scan and a bounded 1D minimiser (no code under test).
    from scipy.optimize import minimize_scalar

    rig = dict(density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22.0, dimension=2)
    m_e = np.array([9.221846, 17.773854, 23.376618, 29.677978, 28.803981, 37.139501, 39.820702, 37.440713,
                    37.185191, 40.120728])
    sem = np.array([0.475948, 0.913568, 1.219576, 1.426812, 1.584941, 1.694471, 1.769552, 1.826663, 1.865834,
                    1.893076])
    fit = fit_model("osl", MASSES, m_e, sem, sigma_g=sem, auto_profile_levels=(0.6827, 0.95), **rig)
    assert fit.stderr["eta1"] > 20.0 and -1.0 < fit.params["eta2"] < 0.5  # the case: errors beyond eta1's span
    eta2_high = (1.0 - 1e-3) / math.tan(math.radians(22.0))

    def profile_by_scan(eta1: float) -> float:
        def chi2(eta2: float) -> float:
            values = predict("osl", {"eta1": eta1, "eta2": eta2}, mass_total_g=MASSES, **rig).mass_apparent_g
            return float(np.sum(((m_e - values) / sem) ** 2))

        grid = np.linspace(-3.0, eta2_high, 12)
        k = int(np.argmin([chi2(v) for v in grid]))
        cell = (grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)])
        return float(minimize_scalar(chi2, bounds=cell, method="bounded", options={"xatol": 1e-5}).fun) - fit.chi2

    low, high = fit.profile["eta1"]["68.3"]
    assert high - low > 0.1  # it was 0 (both ends at the estimate 0.676)
    for end, outward in ((low, -1.0), (high, 1.0)):
        assert profile_by_scan(end - outward * 0.01) < 1.0 < profile_by_scan(end + outward * 0.01)
    assert not [w for w in fit.warnings if w.startswith("neither interval")]  # no bound is near the estimate


@pytest.mark.slow
def test_a_second_valley_inside_the_threshold_widens_the_interval_to_both_pieces() -> None:
    # the coverage benchmark's 2D slab (truth 0.55, 1.03), means of 30 fills, seed 2: the fit lands at eta2 ~ -2.7
    # with eta1 ~ 1.07, and a second valley near the truth fits as well.  The profile follows its own valley, so
    # the served interval used to leave the truth's piece out (the served intervals held the truth in 1 of 100
    # such campaigns at 68 %).  Reference: least_squares on predict's residuals from the truth (no code under
    # test) finds the other valley; its chi^2 is within 1 of the fit's, so both 68 % intervals must reach it.
    rig = dict(density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22.0, dimension=2)
    m_e = np.array([9.050929, 18.079761, 23.684440, 28.522891, 31.667332, 33.645990, 35.327062, 35.744330,
                    37.196043, 37.717515])
    sem = np.array([0.078584, 0.164467, 0.219407, 0.267560, 0.299157, 0.319150, 0.336198, 0.340438, 0.355216,
                    0.360534])
    fit = fit_model("osl", MASSES, m_e, sem * math.sqrt(30.0), sigma_g=sem, auto_profile_levels=(0.6827, 0.95),
                    **rig)

    def residuals(theta: np.ndarray) -> np.ndarray:
        values = predict("osl", {"eta1": theta[0], "eta2": theta[1]}, mass_total_g=MASSES, **rig).mass_apparent_g
        return (m_e - values) / sem

    other = least_squares(residuals, [0.55, 1.03], bounds=([1e-3, -3.0], [20.0, 2.4])).x
    assert fit.params["eta2"] < -1.0 and other[1] > 0.5  # two valleys, far apart
    assert float(np.sum(residuals(other) ** 2)) < fit.chi2 + 1.0  # the other one inside the 68 % threshold
    for name, value in zip(("eta1", "eta2"), other):
        low, high = fit.interval(name, "68.3")
        assert low <= value <= high, (name, value, low, high)
        assert any(w.startswith(f"{name}: the 68.3 % likelihood region has a second piece") for w in fit.warnings)
