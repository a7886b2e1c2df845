"""/fits?intervals=profile: OSL's profile-likelihood intervals on request, labelled, cached.

The check of the served limits is written here: at each 68.3 % limit of eta1 (eta2), chi^2 minimised
over the other parameter by scipy's bounded scalar minimiser, on M_e from ``predict`` and the points'
sem as /fits serves them, lies 1 above the minimum (the definition of the interval).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

import models
from tests.test_service.factories import DIAMETER_CM, add_run

RHO = 1.53
RIG = dict(density_g_cm3=RHO, diameter_cm=DIAMETER_CM, phi_w_deg=22.0)
TRUTH = {"eta1": 0.7, "eta2": 0.8}
MASSES_G = (5.0, 10.0, 20.0, 30.0, 45.0, 60.0, 80.0)  # x < 1.8, before the first front return: cheap


@pytest.fixture
def osl_store(store):
    values = models.predict("osl", TRUTH, mass_total_g=list(MASSES_G), **RIG).mass_apparent_g
    for m_t, m_e in zip(MASSES_G, values):
        spread = 0.05 + 0.01 * m_e  # grows with M_e, as packing noise does
        for offset in (-1.0, 0.0, 1.0, 0.5):  # mean m_e + spread/8, never exactly the model
            add_run(store, mass_total_g=m_t, densities=[1.50, 1.56], masses=[m_e + offset * spread] * 2)
    store.commit()
    return store


def _profile_rise(doc: dict, fit: dict):
    """chi^2 profiled by hand on the served points: at ``name`` = limit, the other parameter re-minimised by
    scipy's bounded scalar minimiser within 3 stderr of its estimate, less the minimum."""
    points = doc["ensemble"]["points"]
    m_t = np.array([p["mass_total_g"] for p in points])
    m_e = np.array([p["mass_apparent_g"] for p in points])
    sem = np.array([p["sem_used_g"] for p in points])

    def chi2(eta1: float, eta2: float) -> float:
        pred = models.predict("osl", {"eta1": eta1, "eta2": eta2}, mass_total_g=m_t, resolution=64, **RIG)
        return float(np.sum(((m_e - pred.mass_apparent_g) / sem) ** 2))

    best = {k: p["value"] for k, p in fit["params"].items()}
    chi2_min = chi2(best["eta1"], best["eta2"])

    def rise(name: str, limit: float) -> float:
        other = "eta2" if name == "eta1" else "eta1"
        width = 3.0 * fit["params"][other]["stderr"]
        admissible = {"eta1": (1e-3, 20.0), "eta2": (-3.0, 0.999 / math.tan(math.radians(22.0)))}[other]
        res = minimize_scalar(lambda v: chi2(**{name: limit, other: v}), method="bounded",
                              bounds=(max(best[other] - width, admissible[0]), min(best[other] + width, admissible[1])),
                              options={"xatol": 1e-7})
        return res.fun - chi2_min

    return rise


def test_osl_profile_intervals_are_served_on_request_and_say_what_they_are(client, osl_store) -> None:
    query = {"density_g_cm3": RHO, "models": "osl"}
    fast = client.get("/fits", params={**query, "intervals": "linearised"}).json()
    (fit,) = fast["fits"]
    assert fast["intervals"] == "linearised"
    assert all(p["profile_interval_68"] is None for p in fit["params"].values())
    assert "not computed (request /fits?intervals=profile)" in fit["interval"]
    # chi2 rises 1.2-1.7 times the quadratic's at the linearised 95 % limits of this campaign: the check says so
    assert fit["linearised_trusted"] is False and "NOT reliable here" in fit["interval"]
    assert any("linearised errors are not reliable intervals here" in w for w in fit["warnings"])
    for p in fit["params"].values():  # the linearised interval, value -+ 1.96 stderr, labelled as such
        assert p["interval_kind"] == "linearised"
        assert p["interval_95"] == pytest.approx([p["value"] - 1.959964 * p["stderr"],
                                                  p["value"] + 1.959964 * p["stderr"]], rel=1e-12)
    # the default (auto) therefore serves the profile intervals, the same as ?intervals=profile (below)
    auto = client.get("/fits", params=query).json()
    assert auto["intervals"] == "auto" and auto["fits"][0]["linearised_trusted"] is False
    assert "because the linearisation check failed" in auto["fits"][0]["interval"]

    reply = client.get("/fits", params={**query, "intervals": "profile"})
    doc = reply.json()
    (fit,) = doc["fits"]
    assert doc["intervals"] == "profile" and "profile-likelihood intervals (chi2 rise 1 and 3.84)" in fit["interval"]
    assert all(p["interval_kind"] == "profile" and p["interval_95"] == p["profile_interval_95"]
               for p in fit["params"].values())
    assert auto["fits"][0]["params"] == fit["params"]  # four fills per point: Wilks' profile, not tested
    rise = _profile_rise(doc, fit)
    for name in ("eta1", "eta2"):
        p = fit["params"][name]
        lo68, hi68 = p["profile_interval_68"]
        lo95, hi95 = p["profile_interval_95"]
        assert lo95 < lo68 < p["value"] < hi68 < hi95
        for limit in (lo68, hi68):
            assert rise(name, limit) == pytest.approx(1.0, abs=0.05), (name, limit)
    # cached like the other analyses: the same bytes and entity tag again, without refitting
    again = client.get("/fits", params={**query, "intervals": "profile"})
    assert again.headers["etag"] == reply.headers["etag"] and again.content == reply.content


def test_an_unknown_interval_kind_is_refused_by_name(client, osl_store) -> None:
    reply = client.get("/fits", params={"density_g_cm3": RHO, "intervals": "bootstrap"})
    assert reply.status_code == 422
    text = reply.text
    assert "intervals" in text and "linearised" in text and "profile" in text


@pytest.mark.slow
def test_calibrated_intervals_are_served_on_request_with_their_thresholds(client, osl_store) -> None:
    # Janssen's profile at the thresholds of 59 bootstrap replicates: reference by hand, Janssen's closed form on
    # the served points and sem, where chi^2 at each 95 % end rises by the served threshold (times the Birge
    # ratio squared, where the model does not follow the points within their errors)
    from scipy.stats import chi2 as chi2_dist

    query = {"density_g_cm3": RHO, "models": "janssen"}
    wilks = client.get("/fits", params=query).json()["fits"][0]["params"]["m_inf_g"]
    assert wilks["interval_kind"] == "profile" and (wilks["lr_threshold_68"], wilks["lr_threshold_95"]) == (
        1.0, pytest.approx(3.841459, rel=1e-6))
    reply = client.get("/fits", params={**query, "intervals": "calibrated"})
    doc = reply.json()
    (fit,) = doc["fits"]
    p = fit["params"]["m_inf_g"]
    assert doc["intervals"] == "calibrated" and p["interval_kind"] == "profile-calibrated"
    assert "calibrated by 59 parametric-bootstrap replicates" in fit["interval"]
    assert p["interval_95"] == p["profile_interval_95"] and p["lr_threshold_95"] != wilks["lr_threshold_95"]
    points = doc["ensemble"]["points"]
    m_t = np.array([q["mass_total_g"] for q in points])
    m_e = np.array([q["mass_apparent_g"] for q in points])
    sem = np.array([q["sem_used_g"] for q in points])
    chi2 = lambda m: float(np.sum(((m_e - m * (1.0 - np.exp(-m_t / m))) / sem) ** 2))  # noqa: E731
    chi2_min, dof = chi2(p["value"]), len(points) - 1
    birge2 = chi2_min / dof if chi2_dist.sf(chi2_min, dof) < 0.01 else 1.0
    for end in p["interval_95"]:
        assert chi2(end) - chi2_min == pytest.approx(p["lr_threshold_95"] * birge2, rel=2e-3)
    again = client.get("/fits", params={**query, "intervals": "calibrated"})  # a fixed seed: cached, same bytes
    assert again.headers["etag"] == reply.headers["etag"] and again.content == reply.content


@pytest.mark.slow
def test_single_fills_get_tested_intervals_by_default_whose_ends_rise_by_their_own_thresholds(client, store) -> None:
    # mostly single fills (4 of 7 points; 2 fills at the others, for the dispersion model): OSL's check fails,
    # so the default (auto) tests each profile end (its likelihood-ratio threshold drawn there) instead of using
    # chi2(1)'s 1 and 3.84
    values = models.predict("osl", TRUTH, mass_total_g=list(MASSES_G), **RIG).mass_apparent_g
    for k, (m_t, m_e) in enumerate(zip(MASSES_G, values)):
        spread = 0.05 + 0.01 * m_e
        for offset in ((-1.0, 1.0) if k % 2 == 0 and k < 6 else ((-1.0) ** k * 0.5,)):
            add_run(store, mass_total_g=m_t, densities=[1.50, 1.56], masses=[m_e + offset * spread] * 2)
    store.commit()
    query = {"density_g_cm3": RHO, "models": "osl"}
    doc = client.get("/fits", params=query).json()
    (fit,) = doc["fits"]
    assert [p["n"] for p in doc["ensemble"]["points"]] == [2, 1, 2, 1, 2, 1, 1]
    assert fit["linearised_trusted"] is False and "tested: chi2 rise lr_threshold_68/95_ends" in fit["interval"]
    wilks = client.get("/fits", params={**query, "intervals": "profile"}).json()["fits"][0]
    rise = _profile_rise(doc, fit)
    for name, p in fit["params"].items():
        assert p["interval_kind"] == "profile-tested" and p["lr_threshold_68"] is None
        assert (p["value"], p["stderr"]) == (wilks["params"][name]["value"], wilks["params"][name]["stderr"])
        for level in ("68", "95"):
            ends, thresholds = p[f"interval_{level}"], p[f"lr_threshold_{level}_ends"]
            assert ends == p[f"profile_interval_{level}"] and len(thresholds) == 2
            for limit, q, at_bound in zip(ends, thresholds, p[f"profile_interval_{level}_at_bound"]):
                if not at_bound:  # chi^2 rises there by the threshold served for that end
                    assert rise(name, limit) == pytest.approx(q, abs=0.05), (name, level, limit, q)
        assert p["interval_68"] != wilks["params"][name]["interval_68"]  # other thresholds, other ends
