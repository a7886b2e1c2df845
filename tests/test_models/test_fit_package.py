"""The fitting package's seams: one options object, the result's report, the comparison beside the fits.

References: Janssen's and the empirical model's closed forms written out by hand, chi^2, AIC and BIC
recomputed from them, and the linearised interval value -+ z stderr (no code under test).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from models import FitOptions, compare_fits, fit_model

RIG = dict(density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22.0)
MASSES = np.linspace(10.0, 120.0, 10)


def _janssen(m_t: np.ndarray, m_inf: float) -> np.ndarray:
    return m_inf * (1.0 - np.exp(-m_t / m_inf))


def _empirical(m_t: np.ndarray, m_inf: float, m_b: float) -> np.ndarray:
    above = m_b + m_inf * (1.0 - np.exp(-(m_t - m_b) / m_inf))
    return np.where(m_t <= m_b, m_t, above)


def _campaign(seed: int) -> tuple[np.ndarray, np.ndarray]:
    sem = 0.02 + 0.05 * _janssen(MASSES, 55.0)
    truth = _empirical(MASSES, 55.0, 12.0)
    return truth + sem * np.random.default_rng(seed).standard_normal(MASSES.size), sem


def test_an_options_object_fits_as_the_keywords_do_and_keywords_override_it() -> None:
    m_e, sem = _campaign(1)
    options = FitOptions(start={"m_inf_g": 40.0}, profile_levels=(0.6827, 0.95))
    by_object = fit_model("janssen", MASSES, m_e, sem, sigma_g=sem, options=options, **RIG)
    by_keywords = fit_model("janssen", MASSES, m_e, sem, sigma_g=sem, start={"m_inf_g": 40.0},
                            profile_levels=(0.6827, 0.95), **RIG)
    assert by_object.to_dict() == by_keywords.to_dict()
    held = fit_model("janssen", MASSES, m_e, sem, sigma_g=sem, options=options, fixed={"m_inf_g": 50.0},
                     free=[], **RIG)
    assert held.params["m_inf_g"] == 50.0 and held.free == ()


def test_an_unknown_option_is_one_line_naming_it_and_the_allowed_ones() -> None:
    m_e, sem = _campaign(1)
    with pytest.raises(ValueError, match=r"unknown fit option\(s\) profile_level: allowed .*profile_levels"):
        fit_model("janssen", MASSES, m_e, sem, profile_level=(0.95,), **RIG)
    with pytest.raises(ValueError, match="jacobian='exact' must be 'solver' or 'optimiser'"):
        FitOptions(jacobian="exact")


def test_the_report_gives_each_parameter_its_value_error_and_the_intervals_the_fit_vouches_for() -> None:
    m_e, sem = _campaign(3)
    fit = fit_model("janssen", MASSES, m_e, sem, sigma_g=sem, **RIG)
    text = fit.report()
    m_inf, se = fit.params["m_inf_g"], fit.stderr["m_inf_g"]
    chi2 = float(np.sum(((m_e - _janssen(MASSES, m_inf)) / sem) ** 2))  # by hand
    assert f"chi2 = {chi2:.4g} for 9 dof" in text
    assert "intervals: linearised" in text
    assert (f"m_inf_g = {m_inf:.6g} +- {se:.3g} (linearised 1 sigma); 68.3 %: [{m_inf - se:.6g}, {m_inf + se:.6g}]; "
            f"95 %: [{m_inf - 1.959964 * se:.6g}, {m_inf + 1.959964 * se:.6g}]") in text
    profiled = fit_model("janssen", MASSES, m_e, sem, sigma_g=sem, profile_levels=(0.6827, 0.95), **RIG)
    low, high = profiled.profile["m_inf_g"]["95"]
    assert "intervals: profile" in profiled.report() and f"95 %: [{low:.6g}, {high:.6g}]" in profiled.report()
    # every warning is in the report, under its heading
    warned = fit_model("empirical", MASSES, m_e, sem, sigma_g=sem, profile_levels=(0.6827, 0.95), **RIG)
    assert warned.warnings and all(f"    {w}" in warned.report() for w in warned.warnings)
    assert "[[warnings]]" in warned.report()


def test_compare_fits_ranks_by_bic_and_tests_the_nested_pair_as_recomputed_by_hand() -> None:
    from scipy.stats import chi2 as chi2_dist

    m_e, sem = _campaign(5)  # an unscreened bottom mass of 12 g: the empirical model should win
    janssen = fit_model("janssen", MASSES, m_e, sem, sigma_g=sem, **RIG)
    empirical = fit_model("empirical", MASSES, m_e, sem, sigma_g=sem, **RIG)
    chi2_j = float(np.sum(((m_e - _janssen(MASSES, janssen.params["m_inf_g"])) / sem) ** 2))
    chi2_e = float(np.sum(((m_e - _empirical(MASSES, empirical.params["m_inf_g"], empirical.params["m_b_g"]))
                           / sem) ** 2))
    bic_j, bic_e = chi2_j + math.log(10), chi2_e + 2 * math.log(10)
    assert bic_e < bic_j
    comparison = compare_fits([janssen, empirical])
    assert comparison.best == "empirical" and [m.model for m in comparison.models] == ["empirical", "janssen"]
    assert comparison.models[1].delta_bic == pytest.approx(bic_j - bic_e, rel=1e-6)
    assert comparison.statements[0].startswith(f"EMPIRICAL preferred over JANSSEN by dBIC = {bic_j - bic_e:.1f}")
    (nested,) = comparison.nested
    lr = chi2_j - chi2_e  # m_b = 0 sits on the boundary: half the chi2(1) tail (Self & Liang)
    assert nested.lr_statistic == pytest.approx(lr, rel=1e-6)
    assert nested.p_value == pytest.approx(0.5 * chi2_dist.sf(lr, 1), rel=1e-4)
    # the service's documents give the same comparison as the results themselves
    docs = [{"model": f.model, "success": f.success, "n_params": f.n_params, "minus_two_log_l": f.minus_two_log_l,
             "aic": f.aic, "bic": f.bic, "all_converged": f.converged} for f in (janssen, empirical)]
    assert compare_fits(docs).to_dict() == comparison.to_dict()
    # a failed fit is left out
    assert compare_fits([*docs, {"model": "osl", "success": False}]).to_dict() == comparison.to_dict()
