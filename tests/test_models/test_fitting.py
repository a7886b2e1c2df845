"""Fits: round trips with seeded noise, the E criterion by hand, hard inputs, and failure reporting."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models import fit_model, predict

RIG = dict(density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22.0)
M_T = np.linspace(5.0, 190.0, 24)


def _data(model: str, params: dict, seed: int, n_runs: int = 30):
    """An ensemble curve: truth + the noise of the mean of n_runs fills (Delta = spread of one fill)."""
    truth = predict(model, params, mass_total_g=M_T, **RIG).mass_apparent_g
    delta = 0.05 + 0.04 * truth
    noisy = truth + np.random.default_rng(seed).normal(0.0, delta / math.sqrt(n_runs))
    return noisy, delta / math.sqrt(n_runs)


@pytest.mark.parametrize("model, params", [
    ("janssen", {"m_inf_g": 61.9}),
    ("empirical", {"m_inf_g": 45.0, "m_b_g": 8.0}),
    ("osl", {"eta1": 0.55, "eta2": 1.03}),
    ("osl", {"eta1": 0.87, "eta2": 0.49}),
])
def test_round_trip_recovers_parameters_within_reported_errors(model: str, params: dict) -> None:
    pulls = []
    for seed in range(4):
        m_e, delta = _data(model, params, seed)
        fit = fit_model(model, M_T, m_e, delta, **RIG)
        assert fit.success, fit.message
        assert fit.e == pytest.approx(1.0, abs=0.45)  # noise of the size of the error bars
        for name, true in params.items():
            pulls.append((fit.params[name] - true) / fit.stderr[name])
    pulls = np.array(pulls)
    assert np.all(np.abs(pulls) < 4.0), pulls  # never wildly outside the reported errors
    assert np.sqrt(np.mean(pulls**2)) < 2.0, pulls  # and about the right size on average


def test_osl_beats_janssen_on_osl_data() -> None:
    m_e, delta = _data("osl", {"eta1": 0.55, "eta2": 1.03}, seed=7)
    osl = fit_model("osl", M_T, m_e, delta, **RIG)
    janssen = fit_model("janssen", M_T, m_e, delta, **RIG)
    assert janssen.e > 3 * osl.e
    # Janssen misses systematically (seed paper, Fig. 1b): it over-estimates screening at small M_t
    # (data above the model) and under-estimates it at large M_t (data below)
    r = np.array(janssen.residuals)
    assert r[:4].mean() > 0 and r[-6:].mean() < 0


def test_e_is_the_papers_criterion_computed_by_hand() -> None:
    m_t, m_e, delta = np.array([10.0, 50.0, 100.0]), np.array([9.0, 30.0, 45.0]), np.array([0.5, 1.0, 2.0])
    fit = fit_model("janssen", m_t, m_e, delta, fixed={"m_inf_g": 50.0}, **RIG)
    model = 50.0 * (1 - np.exp(-m_t / 50.0))
    assert fit.e == pytest.approx(math.sqrt(np.mean(((m_e - model) / delta) ** 2)), rel=1e-12)
    assert fit.params["m_inf_g"] == 50.0 and fit.stderr["m_inf_g"] is None and fit.success


def test_bootstrap_errors_are_of_the_jacobian_errors_size() -> None:
    m_e, delta = _data("janssen", {"m_inf_g": 55.0}, seed=3)
    fit = fit_model("janssen", M_T, m_e, delta, bootstrap=60, seed=1, **RIG)
    assert 0.4 < fit.bootstrap_stderr["m_inf_g"] / fit.stderr["m_inf_g"] < 2.5


def test_tiny_deltas_are_floored_and_reported() -> None:
    m_e, delta = _data("janssen", {"m_inf_g": 55.0}, seed=2)
    delta = delta.copy()
    delta[:3] = 0.0
    fit = fit_model("janssen", M_T, m_e, delta, **RIG)
    assert fit.success and math.isfinite(fit.e) and fit.delta_floor_g > 0
    assert any("raised to the floor" in w for w in fit.warnings)


def test_all_zero_deltas_fall_back_to_unweighted() -> None:
    fit = fit_model("janssen", [10.0, 50.0, 100.0], [9.0, 30.0, 45.0], [0.0, 0.0, 0.0], **RIG)
    assert fit.success and any("unweighted" in w for w in fit.warnings)


def test_single_point_and_duplicate_masses_do_not_raise() -> None:
    one = fit_model("osl", [50.0], [30.0], [1.0], **RIG)
    assert math.isfinite(one.e) and all(v is None for v in one.stderr.values())
    dup = fit_model("janssen", [50.0, 50.0, 50.0, 100.0], [30.0, 31.0, 29.5, 40.0], [1.0, 1.0, 1.0, 1.5], **RIG)
    assert dup.success and dup.stderr["m_inf_g"] is not None


def test_overload_points_fit_with_the_same_parameters() -> None:
    q = np.where(np.arange(M_T.size) % 2 == 0, 0.0, 30.0)
    truth = predict("janssen", {"m_inf_g": 55.0}, mass_total_g=M_T, overload_g=q, **RIG).mass_apparent_g
    fit = fit_model("janssen", M_T, truth, np.full(M_T.size, 0.1), overload_g=q, **RIG)
    assert fit.params["m_inf_g"] == pytest.approx(55.0, rel=1e-6)


def test_osl_fit_stays_admissible() -> None:
    m_e, delta = _data("osl", {"eta1": 0.55, "eta2": 1.03}, seed=5)
    fit = fit_model("osl", M_T, m_e, delta, bounds={"eta2": (0.0, 5.0)}, **RIG)
    assert fit.params["eta2"] * math.tan(math.radians(22)) < 1.0


@pytest.mark.parametrize("kwargs, match", [
    (dict(fixed={"nope": 1.0}), "has no parameter 'nope'"),
    (dict(free=("m_inf_g",), fixed={"m_inf_g": 3.0}), "both free and fixed"),
    (dict(bounds={"m_inf_g": (10.0, 5.0)}), "bounds for m_inf_g are empty"),
])
def test_invalid_requests_raise_value_error(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        fit_model("janssen", [10.0, 20.0], [9.0, 15.0], [1.0, 1.0], **RIG, **kwargs)


def test_mismatched_arrays_raise() -> None:
    with pytest.raises(ValueError, match="equal, non-zero numbers"):
        fit_model("janssen", [10.0, 20.0], [9.0], [1.0, 1.0], **RIG)


def test_a_fit_that_cannot_succeed_says_so_instead_of_raising() -> None:
    # data that no admissible OSL curve can follow within 3 evaluations: success False, not an exception
    from models import fitting

    m_e, delta = _data("osl", {"eta1": 0.55, "eta2": 1.03}, seed=1)
    fit = fitting.fit_model("osl", M_T, m_e * 3.0, delta, tolerance=1e-15, start={"eta1": 5.0, "eta2": -2.0},
                            **RIG)
    assert isinstance(fit.success, bool) and isinstance(fit.message, str) and fit.message
    assert math.isfinite(fit.e)
    assert fit.to_dict()["model"] == "osl"


def test_ife_is_parameter_free_by_default_and_can_free_its_angles() -> None:
    m_e, delta = _data("osl", {"eta1": 0.55, "eta2": 1.03}, seed=4)
    measured = fit_model("ife", M_T, m_e, delta, fixed={"phi_deg": 25.0}, **RIG)
    assert measured.success and measured.params == {"phi_deg": 25.0, "phi_w_deg": 22.0}
    free = fit_model("ife", M_T, m_e, delta, free=("phi_deg", "phi_w_deg"), **RIG)
    # IFE over-predicts M_inf: freeing the angles pushes the wall friction up, to the clamp phi_w = phi
    assert free.e < measured.e and free.params["phi_w_deg"] > 22.0


def test_given_point_errors_the_parameter_error_is_the_closed_form() -> None:
    # Janssen, one parameter: var(M_inf) = 1 / sum_i (dM_e_i/dM_inf)^2 / sigma_i^2, independent of the residuals
    m_t = np.array([10.0, 40.0, 80.0, 150.0])
    m_inf = 50.0
    exact = m_inf * -np.expm1(-m_t / m_inf)  # noise-free: the scaled errors would be ~0
    delta, sigma = np.array([0.2, 0.8, 1.5, 2.0]), np.array([0.05, 0.1, 0.3, 0.4])
    fit = fit_model("janssen", m_t, exact, delta, sigma_g=sigma, **RIG)
    x = m_t / m_inf
    d_model = -np.expm1(-x) - x * np.exp(-x)
    assert fit.error_model == "sigma"
    assert fit.stderr["m_inf_g"] == pytest.approx(1 / math.sqrt(np.sum(d_model**2 / sigma**2)), rel=1e-4)
    scaled = fit_model("janssen", m_t, exact, delta, **RIG)
    assert scaled.error_model == "scaled" and scaled.stderr["m_inf_g"] < 1e-4 * fit.stderr["m_inf_g"]


def test_point_errors_of_single_fill_groups_follow_the_floor() -> None:
    fit = fit_model("janssen", [10.0, 50.0, 100.0], [9.0, 30.0, 45.0], [0.0, 1.0, 2.0], sigma_g=[0.0, 0.2, 0.4],
                    **RIG)
    assert fit.success and fit.stderr["m_inf_g"] is not None and fit.error_model == "sigma"


@pytest.mark.parametrize("sigma_g", [None, [0.1]])
def test_a_single_point_fit_never_contradicts_itself(sigma_g) -> None:
    fit = fit_model("janssen", [50.0], [40.0], [0.5], sigma_g=sigma_g, **RIG)
    has_error = fit.stderr["m_inf_g"] is not None
    says_none = any("no error estimate" in w for w in fit.warnings)
    assert has_error != says_none, (fit.stderr, fit.warnings)
    assert has_error == (sigma_g is not None)


def test_profile_interval_matches_a_brute_force_scan_of_chi2() -> None:
    # Janssen written out here: chi2(M_inf) on a fine grid; the interval is where it is within 1 (3.84) of its minimum
    m_t = np.linspace(10.0, 150.0, 8)
    sigma = 0.05 + 0.02 * m_t / 10.0
    rng = np.random.default_rng(7)
    m_e = 50.0 * -np.expm1(-m_t / 50.0) + rng.normal(0.0, sigma)
    fit = fit_model("janssen", m_t, m_e, sigma * 3, sigma_g=sigma, profile_levels=(0.6827, 0.95), **RIG)
    grid = np.linspace(45.0, 55.0, 200_001)
    chi2 = (((m_e[None, :] - grid[:, None] * -np.expm1(-m_t[None, :] / grid[:, None])) / sigma) ** 2).sum(axis=1)
    for key, q in (("68.3", 1.0), ("95", 3.841459)):
        inside = grid[chi2 <= chi2.min() + q]
        lo, hi = fit.profile["m_inf_g"][key]
        assert lo == pytest.approx(inside.min(), abs=1e-3) and hi == pytest.approx(inside.max(), abs=1e-3)


def test_empirical_profile_limits_match_a_brute_force_scan_and_a_limit_at_m_b_0_is_flagged() -> None:
    # single fills of the elastic world (nu = 0.45) at 1.53 g/cm3, errors 4 g (chi2 2.3 for 3 dof: no
    # rescaling).  chi2 over (M_inf, m_b) has two valleys along m_b (M_t on either side of m_b), and the
    # root search used to fail here ("f(a) and f(b) must have different signs").
    m_t = np.array([15.0, 30.0, 60.0, 120.0, 180.0])
    m_e = np.array([12.9134577, 21.8463357, 36.1147834, 47.5287349, 41.4146062])
    sigma = np.full(5, 4.0)
    fit = fit_model("empirical", m_t, m_e, sigma, sigma_g=sigma, profile_levels=(0.6827, 0.95), **RIG)
    assert fit.success and fit.profile is not None and fit.profile_at_bound is not None
    # the candidate form written out here: M_e = M_t below m_b, m_b + M_inf (1 - e^-y) above, y = (M_t - m_b)/M_inf
    m_inf = np.linspace(5.0, 65.0, 1201)[:, None, None]
    m_b = np.linspace(0.0, 40.0, 801)[None, :, None]
    y = (m_t - m_b) / m_inf
    model = np.where(m_t <= m_b, m_t, m_b - m_inf * np.expm1(-np.maximum(y, 0.0)))
    chi2 = (((m_e - model) / sigma) ** 2).sum(axis=2)
    grids = {"m_inf_g": (m_inf.ravel(), chi2.min(axis=1)), "m_b_g": (m_b.ravel(), chi2.min(axis=0))}
    for name, (grid, prof) in grids.items():
        for key, q in (("68.3", 1.0), ("95", 3.841459)):
            inside = grid[prof <= chi2.min() + q]
            lo, hi = fit.profile[name][key]
            assert lo == pytest.approx(inside.min(), abs=0.1) and hi == pytest.approx(inside.max(), abs=0.1), name
    # m_b's intervals reach m_b = 0 (the scan's edge is the parameter's bound): one-sided there, and said so
    assert fit.profile["m_b_g"]["68.3"][0] == fit.profile["m_b_g"]["95"][0] == 0.0
    assert fit.profile_at_bound["m_b_g"] == {"68.3": (True, False), "95": (True, False)}
    assert fit.profile_at_bound["m_inf_g"] == {"68.3": (False, False), "95": (False, False)}
    assert any("m_b_g: the profile interval (68.3 % and 95 %) reaches the bound m_b_g = 0: one-sided" in w
               for w in fit.warnings), fit.warnings
