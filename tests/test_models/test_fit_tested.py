"""Tested profile intervals (issue 18): the likelihood-ratio test inverted with critical values drawn at each end.

References, none from the code under test: chi2(1)'s closed-form quantiles where chi^2 is quadratic; the
mixture 1/2 chi2(0) + 1/2 chi2(1) at a parameter on its bound (Self & Liang 1987); the order statistics'
scatter from the Beta law of the k-th of B uniforms; and chi^2 profiled by hand (scipy's bounded scalar
minimiser on the model written out) at the served ends.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from scipy.stats import beta, chi2

from models import fit_model
from models.fitting import FitOptions
from models.fitting.intervals import data_seed, lr_test_thresholds
from models.fitting.solve import bounds_of, prepare
from models.registry import Column, get_model

RIG = dict(density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22.0)
COLUMN = Column(1.51, 3.8, 22.0, 3)
MASSES = np.linspace(10.0, 120.0, 10)


def _janssen(m_t: np.ndarray, m_inf: float) -> np.ndarray:
    return m_inf * (1.0 - np.exp(-m_t / m_inf))


def _empirical(m_t: np.ndarray, m_inf: float, m_b: float) -> np.ndarray:
    # Janssen above an unscreened bottom mass m_b, for m_b below every M_t (as the model defines it)
    return m_b + m_inf * (1.0 - np.exp(-(m_t - m_b) / m_inf))


def _order_range(level: float, replicates: int, law, p: float = 1e-4) -> tuple[float, float]:
    """Where the k-th smallest of ``replicates`` draws of ``law`` (k = ceil(level (B + 1))) falls, with
    probability 1 - 2p: the k-th of B uniforms follows Beta(k, B + 1 - k)."""
    k = math.ceil(level * (replicates + 1) - 1e-9)
    u = beta(k, replicates + 1 - k)
    return float(law(u.ppf(p))), float(law(u.ppf(1.0 - p)))


def _problem(model: str, m_e: np.ndarray, sem: np.ndarray):
    problem, _, _ = prepare(get_model(model), COLUMN, MASSES, m_e, sem, 0.0, sem, FitOptions())
    lo, hi = bounds_of(problem.spec, COLUMN, problem.free, {})
    return problem, lo, hi


@pytest.mark.slow
def test_each_end_is_tested_for_its_own_parameter_where_the_value_is_tested_not_where_the_fit_landed() -> None:
    # noise-free Janssen points fitted by the empirical model: its m_b sits on its bound 0.  An end of m_b at 0
    # (on the bound) is tested where 2 ln LR follows the mixture, whose 68.3 % and 95 % quantiles are chi2(1)'s
    # 36.5 % and 90 % (0.22, 2.71); an end at m_b = 8 g, inside, with m_inf re-minimised there, where it follows
    # chi2(1) (1.00, 3.84).  A threshold drawn at the fit would give the mixture's at both ends, and one for
    # m_inf's hypothesis chi2(1)'s at both.
    sem = 0.02 + 0.01 * _janssen(MASSES, 55.0)
    problem, lo, hi = _problem("empirical", _janssen(MASSES, 55.0), sem)
    best = np.array([55.0, 0.0]) if problem.free == ("m_inf_g", "m_b_g") else np.array([0.0, 55.0])
    mixture = lambda u: chi2.ppf(2.0 * u - 1.0, 1) if u > 0.5 else 0.0  # noqa: E731
    limits = {"m_b_g": {"68.3": (0.0, 8.0), "95": (0.0, 8.0)}}
    q, used = lr_test_thresholds(problem, best, lo, hi, limits, (0.6827, 0.95), 399, 11, 1e-10)
    assert used["m_b_g"] == {"68.3": [399, 399], "95": [399, 399]}
    assert all(pair == [None, None] for pair in q["m_inf_g"].values())  # no end of m_inf asked: none tested
    for level in (0.6827, 0.95):
        key = f"{100 * level:.3g}"
        for k, law in ((0, mixture), (1, lambda u: chi2.ppf(u, 1))):
            low, high = _order_range(level, 399, law)
            assert low <= q["m_b_g"][key][k] <= high, (key, k, q, low, high)


def test_the_replicates_follow_the_data_so_a_reply_repeats_and_campaigns_differ() -> None:
    sem = 0.02 + 0.05 * _janssen(MASSES, 55.0)
    a = _janssen(MASSES, 55.0) + sem * np.random.default_rng(1).standard_normal(MASSES.size)
    b = a.copy()
    b[3] += 1e-9  # another campaign, however close
    seeds = [data_seed(_problem("janssen", m_e, sem)[0], None) for m_e in (a, a.copy(), b)]
    assert seeds[0] == seeds[1] and seeds[0] != seeds[2]
    assert data_seed(_problem("janssen", a, sem)[0], 7)[0] == 7  # the fit's seed option still counts
    with pytest.raises(ValueError, match="lr_test_replicates=-2"):
        fit_model("janssen", MASSES, a, sem, sigma_g=sem, lr_test_replicates=-2, **RIG)


@pytest.mark.slow
def test_a_fit_on_its_bound_gets_tested_ends_where_chi2_by_hand_rises_by_each_end_s_threshold() -> None:
    # the empirical model with m_b on its bound 0 (seed 2: the free least squares puts m_b below 0): the
    # linearisation check fails, so the profile is drawn at thresholds tested at each end
    sem = 0.02 + 0.05 * _janssen(MASSES, 55.0)
    m_e = _janssen(MASSES, 55.0) + sem * np.random.default_rng(2).standard_normal(MASSES.size)
    kw = dict(sigma_g=sem, auto_profile_levels=(0.6827,), **RIG)  # one level: half the ends to test
    wilks = fit_model("empirical", MASSES, m_e, sem, **kw)
    fit = fit_model("empirical", MASSES, m_e, sem, lr_test_replicates=59, **kw)
    assert wilks.interval_kind == "profile" and fit.interval_kind == "profile-tested"
    assert fit.params == wilks.params and fit.params["m_b_g"] < 1e-6
    tests = fit.lr_tests
    assert tests["replicates"] == 59 and tests["used"]["m_inf_g"]["68.3"] == [59, 59] and tests["open"] == 0
    # on the bound neither fit vouches for its intervals' level: the tested one says so too
    for one in (wilks, fit):
        assert any(w.startswith("neither interval of m_b_g") for w in one.warnings), one.warnings

    def chi2_by_hand(m_inf: float, m_b: float) -> float:
        return float(np.sum(((m_e - _empirical(MASSES, m_inf, m_b)) / sem) ** 2))

    chi2_min = chi2_by_hand(fit.params["m_inf_g"], fit.params["m_b_g"])
    dof = MASSES.size - 2
    scale = chi2_min / dof if chi2.sf(chi2_min, dof) < 0.01 else 1.0

    def rise_by_hand(m_inf: float) -> float:  # m_b re-minimised by hand, within its bound m_b >= 0
        return minimize_scalar(lambda m_b: chi2_by_hand(m_inf, m_b), bounds=(0.0, 30.0), method="bounded",
                               options={"xatol": 1e-10}).fun - chi2_min

    # Wilks' ends first: chi^2 rises by 1 and 3.84 there.  The held fits start from the optimum, on m_b's bound;
    # they used to stay on it, and the low end's rise was 1.00 on the bound but 0.55 re-minimised.
    for level, q in (("68.3", 1.0),):
        for end in wilks.profile["m_inf_g"][level]:
            assert rise_by_hand(end) == pytest.approx(q * scale, rel=2e-3), (level, end)
    for level in ("68.3",):
        ends = fit.profile["m_inf_g"][level]
        thresholds = tests["thresholds"]["m_inf_g"][level]
        for end, q in zip(ends, thresholds):
            assert rise_by_hand(end) == pytest.approx(q * scale, rel=2e-3), (level, end, q)
        # the tested thresholds are not Wilks' (which would give Wilks' ends back)
        assert any(abs(q - chi2.ppf(float(level) / 100, 1)) > 1e-3 for q in thresholds)
    again = fit_model("empirical", MASSES, m_e, sem, lr_test_replicates=59, **kw)
    assert again.profile == fit.profile and again.lr_tests == fit.lr_tests  # cacheable: the same reply
