"""Each point of /predictions carries the standard error of M_e propagated from the fit's covariance.

References: Janssen's closed-form derivative in M_inf (written here), and a Monte Carlo over the
two-parameter empirical model's covariance, evaluated through ``models.predict`` (a second
method: sampling, not linearisation).  Where the linearisation does not hold the error is null
with the reason.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import models
from service.analysis.predictions import propagated_stderr
from service.schemas.results import FitRead

from .factories import add_run, janssen_campaign

RHO = 1.54
Q_G = 20.0
MASSES = [20.0, 40.0, 80.0, 150.0, 300.0]  # above M_b (the empirical model's kink) by many sigma
RIG = {"density_g_cm3": RHO, "diameter_cm": 3.8, "phi_w_deg": 22.0}


def _fit(**doc) -> FitRead:
    """A fit result with only the fields a test names (the rest: a successful fit with nothing else)."""
    params = {k: {"stderr": None, "bootstrap_stderr": None, "unit": "", "fixed": False, **p}
              for k, p in doc.pop("params", {}).items()}
    return FitRead.model_validate({"version": "", "description": "", "success": True, "message": "", "n": 0,
                                   **doc, "params": params})


def _janssen_dme_dminf(m_t: float, m_inf: float, q: float) -> float:
    """d/dM_inf of M_inf (1 - e^-x) + Q e^-x, x = M_t / M_inf."""
    x = m_t / m_inf
    return (1.0 - math.exp(-x)) - x * math.exp(-x) + q * x / m_inf * math.exp(-x)


@pytest.fixture
def campaign(store):
    janssen_campaign(store, m_inf_g=60.0, spread_g=1.0)
    store.commit()


def _empirical_me(m_t: float, m_inf: float, m_b: float) -> float:
    """Janssen screening above an unscreened bottom mass M_b (Q = 0), for M_t > M_b."""
    return m_b + m_inf * (1.0 - math.exp(-(m_t - m_b) / m_inf))


@pytest.fixture
def bottom_mass_campaign(store):
    """Three runs per M_t at the empirical model's M_e with M_b = 6 g (so m_b_g is not at its bound 0)."""
    for m_t in (15, 25, 50, 75, 100, 150, 200):
        for offset in (-1.0, 0.0, 1.0):
            add_run(store, mass_total_g=m_t, densities=(1.50, 1.54, 1.58),
                    masses=[_empirical_me(m_t, 50.0, 6.0) + offset] * 3)
    store.commit()


def _prediction(client, model: str) -> tuple[dict, dict]:
    params = {"density_g_cm3": RHO, "overload_g": Q_G, "models": model, "mass_total_g": MASSES}
    doc = client.get("/predictions", params=params).json()
    fit = client.get("/fits", params={"density_g_cm3": RHO, "models": model}).json()["fits"][0]
    return doc["predictions"][0], fit


def test_janssen_errors_follow_the_closed_form_derivative(client, campaign):
    pred, fit = _prediction(client, "janssen")
    m_inf, sigma = fit["params"]["m_inf_g"]["value"], fit["params"]["m_inf_g"]["stderr"]
    assert sigma > 0
    for p in pred["points"]:
        assert p["error_method"] == "delta_method"
        expected = abs(_janssen_dme_dminf(p["mass_total_g"], m_inf, Q_G)) * sigma
        assert p["mass_apparent_stderr_g"] == pytest.approx(expected, rel=1e-4)
    assert "delta method" in pred["stderr_note"]


def test_empirical_errors_agree_with_a_monte_carlo_over_the_covariance(client, bottom_mass_campaign):
    pred, fit = _prediction(client, "empirical")
    free = fit["free"]
    m_b = fit["params"]["m_b_g"]
    assert sorted(free) == ["m_b_g", "m_inf_g"] and m_b["value"] > 5 * m_b["stderr"]
    mean = np.array([fit["params"][k]["value"] for k in free])
    cov = np.array(fit["covariance"])
    draws = np.random.default_rng(7).multivariate_normal(mean, cov, size=4000)
    fixed = {k: p["value"] for k, p in fit["params"].items() if k not in free}
    samples = np.array([models.predict("empirical", {**fixed, **dict(zip(free, d))}, mass_total_g=MASSES,
                                       overload_g=Q_G, **RIG).mass_apparent_g for d in draws])
    spread = samples.std(axis=0, ddof=1)
    got = np.array([p["mass_apparent_stderr_g"] for p in pred["points"]])
    # the standard deviation of 4000 draws is itself known to ~1.1 %; the model is near-linear over 1 sigma
    np.testing.assert_allclose(got, spread, rtol=0.05)


def test_no_number_is_made_up_where_the_linearisation_does_not_hold():
    grid = np.array([10.0, 50.0])
    me = np.array([9.0, 30.0])
    fit = _fit(model="janssen", free=["m_inf_g"], covariance=[[4.0]], params={"m_inf_g": {"value": 60.0}})
    stderr, methods, _ = propagated_stderr(fit, RIG, grid, 0.0, me, np.array([True, False]))
    assert stderr[1] is None and methods == ["delta_method", "unconverged"]

    at_bound = _fit(model="janssen", free=["m_inf_g"], covariance=[[4.0]],
                    params={"m_inf_g": {"value": 1e-3}})  # the lower end of M_inf's range
    stderr, methods, note = propagated_stderr(at_bound, RIG, grid, 0.0, me, np.array([True, True]))
    assert stderr == [None, None] and methods == ["parameter_at_bound"] * 2 and "m_inf_g" in note

    stderr, methods, _ = propagated_stderr(fit.model_copy(update={"covariance": None}), RIG, grid, 0.0, me,
                                           np.array([True, True]))
    assert stderr == [None, None] and methods == ["no_covariance"] * 2


def test_a_model_with_nothing_fitted_has_no_parameter_error(client, campaign):
    pred, fit = _prediction(client, "ife")
    if not fit.get("success") or fit["free"]:
        pytest.skip(f"IFE fitted with free parameters {fit.get('free')}: not the case this test is about")
    assert {p["error_method"] for p in pred["points"]} <= {"no_free_parameters", "unconverged"}
    assert all(p["mass_apparent_stderr_g"] in (0.0, None) for p in pred["points"])
