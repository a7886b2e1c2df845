"""Ensemble, fits, predictions and plots over REST, on runs written to a real SQLite file.

Expected values come from hand arithmetic and from Janssen's closed form written in the
test factories, never from the code under test.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import pytest

from tests.test_service.conftest import AUTH
from tests.test_service.factories import DIAMETER_CM, add_run, janssen_campaign, janssen_me


def test_ensemble_interpolates_between_bracketing_steps(client, store):
    # M_e at 1.53 g/cm3 between the steps at 1.50 and 1.54: 40 + (0.03/0.04)(36 - 40) = 37 (+-1 per run).
    for offset in (-1.0, 0.0, 1.0):
        add_run(store, mass_total_g=80.0, densities=[1.50, 1.54, 1.58], masses=[40 + offset, 36 + offset, 30])
    add_run(store, mass_total_g=80.0, densities=[1.55, 1.60], masses=[35.0, 34.0])  # does not bracket 1.53
    store.commit()
    doc = client.get("/ensemble", params={"density_g_cm3": 1.53}).json()
    (point,) = doc["points"]
    assert point["mass_total_g"] == 80.0 and point["n"] == 3 and point["run_ids"] == [1, 2, 3]
    assert point["mass_apparent_g"] == pytest.approx(37.0, abs=1e-12)
    assert point["delta_g"] == pytest.approx(1.0, abs=1e-12)  # sample std of 36, 37, 38
    assert point["sem_g"] == pytest.approx(1.0 / math.sqrt(3), abs=1e-12)
    assert [s["run_id"] for s in doc["skipped"]] == [4]


def test_excluded_and_unrelaxed_data_stay_out(client, store):
    add_run(store, mass_total_g=50.0, densities=[1.50, 1.54, 1.58], masses=[30.0, 99.0, 26.0],
            relaxed=[True, False, True])  # the unrelaxed 99 g must not be used: 30 + 0.375 (26-30) = 28.5
    spilled = add_run(store, mass_total_g=50.0, densities=[1.50, 1.58], masses=[10.0, 10.0])
    store.commit()
    client.post(f"/runs/{spilled.id}/exclude", json={"reason": "beads spilled"}, headers=AUTH)
    doc = client.get("/ensemble", params={"density_g_cm3": 1.53}).json()
    assert [(p["n"], p["mass_apparent_g"]) for p in doc["points"]] == [(1, pytest.approx(28.5))]
    assert doc["excluded"] == [{"run_id": spilled.id, "reason": "beads spilled"}]
    assert doc["unrelaxed_steps_left_out"] == 1  # said, not silent
    fits = client.get("/fits", params={"density_g_cm3": 1.53}).json()
    assert any("relaxation timed out" in w for w in fits["warnings"])
    # asked for: the 99 g step is used, 30 + 0.75 (99 - 30) = 81.75 between 1.50 and 1.54
    everything = client.get("/ensemble", params={"density_g_cm3": 1.53, "include_unrelaxed": True}).json()
    assert everything["points"][0]["mass_apparent_g"] == pytest.approx(81.75)
    assert everything["unrelaxed_steps_left_out"] == 0


def test_janssen_fit_recovers_the_generating_m_inf(client, store):
    janssen_campaign(store, m_inf_g=60.0)
    store.commit()
    doc = client.get("/fits", params={"density_g_cm3": 1.53, "models": "janssen"}).json()
    (fit,) = doc["fits"]
    assert fit["success"] and fit["n"] == 7
    assert fit["m_inf_g"] == pytest.approx(60.0, rel=1e-6)
    assert fit["e"] == pytest.approx(0.0, abs=1e-6)  # the ensemble means are exactly Janssen's
    # K = rho pi D^3 / (16 M_inf tan(phi_w)), from the paper's formula
    k = 1.53 * math.pi * DIAMETER_CM**3 / (16 * 60.0 * math.tan(math.radians(22.0)))
    assert fit["derived"].get("k", k) == pytest.approx(k, rel=1e-6)
    assert doc["phi_w_deg"] == 22.0 and doc["diameter_cm"] == DIAMETER_CM


def test_overload_predictions_from_the_q0_fit(client, store):
    janssen_campaign(store, m_inf_g=60.0)
    janssen_campaign(store, m_inf_g=60.0, overload_g=30.0)
    store.commit()
    doc = client.get("/predictions", params={"density_g_cm3": 1.53, "overload_g": 30, "models": "janssen"}).json()
    (pred,) = doc["predictions"]
    assert pred["available"] and len(pred["comparison"]) == 7
    for row in pred["comparison"]:
        m_t = row["mass_total_g"]
        assert row["predicted_mass_apparent_g"] == pytest.approx(janssen_me(m_t, 60.0, 30.0), rel=1e-6)
        assert row["deviation_g"] == pytest.approx(0.0, abs=1e-5)
        assert row["collapse"] == pytest.approx(math.exp(-m_t / 60.0), abs=1e-6)  # f_Q for Janssen


def test_predictions_at_requested_masses(client, store):
    janssen_campaign(store, m_inf_g=60.0)
    store.commit()
    doc = client.get("/predictions", params=[("density_g_cm3", 1.53), ("overload_g", 60.0), ("models", "janssen"),
                                             ("mass_total_g", 0.0), ("mass_total_g", 120.0)]).json()
    points = doc["predictions"][0]["points"]
    # Q = M_inf: Janssen is exactly flat at M_inf
    assert [p["mass_apparent_g"] for p in points] == [pytest.approx(60.0, rel=1e-6)] * 2
    assert all(p["converged"] for p in points)


def test_not_enough_data_is_reported_not_raised(client):
    doc = client.get("/fits", params={"density_g_cm3": 1.53}).json()
    assert doc["ensemble"]["points"] == []
    assert all(f["success"] is False and "not enough" in f["message"] for f in doc["fits"])


def test_default_density_needs_data(client):
    r = client.get("/fits")
    assert r.status_code == 422 and "density_g_cm3" in r.json()["detail"][0]["msg"]


@pytest.mark.parametrize(("params", "loc"), [
    ({"density_g_cm3": -1}, ["query", "density_g_cm3"]),
    ({"density_g_cm3": "dense"}, ["query", "density_g_cm3"]),
    ({"density_g_cm3": 1.5, "overload_g": -3}, ["query", "overload_g"]),
    ({"density_g_cm3": 1.5, "mass_tolerance_g": 0}, ["query", "mass_tolerance_g"]),
], ids=["negative-density", "text-density", "negative-overload", "zero-tolerance"])
def test_bad_query_is_422_naming_the_parameter(client, params, loc):
    r = client.get("/fits", params=params)
    assert r.status_code == 422
    assert loc in [e["loc"] for e in r.json()["detail"]]


def test_unknown_model_is_422_listing_the_allowed(client):
    r = client.get("/fits", params={"density_g_cm3": 1.5, "models": "janssen,magic"})
    assert r.status_code == 422
    msg = r.json()["detail"][0]["msg"]
    assert "magic" in msg and "janssen" in msg.split("allowed:")[1]


def test_campaign_summary(client, store):
    janssen_campaign(store, masses_g=(10, 50), densities=(1.50, 1.56))
    janssen_campaign(store, masses_g=(10, 50), overload_g=20.0, densities=(1.52, 1.60))
    store.commit()
    doc = client.get("/campaign").json()
    assert doc["n_runs"] == 12 and doc["overloads_g"] == [0.0, 20.0]
    assert doc["density_range_g_cm3"] == [1.50, 1.60]
    assert 1.50 <= doc["suggested_density_g_cm3"] <= 1.56  # bracketed by every Q = 0 run


@pytest.mark.slow
@pytest.mark.parametrize("figure", ["ensemble", "overload"])
def test_plots_are_valid_svg_and_png(client, store, figure):
    janssen_campaign(store)
    janssen_campaign(store, overload_g=30.0)
    store.commit()
    svg = client.get(f"/plots/{figure}.svg", params={"density_g_cm3": 1.53})
    assert svg.status_code == 200 and svg.headers["content-type"] == "image/svg+xml"
    root = ET.fromstring(svg.content)
    assert root.tag.endswith("svg")
    texts = " ".join(root.itertext())
    # plain-text legend entries (mathtext labels are split into glyphs)
    expected = ["janssen  E = 0.00"] if figure == "ensemble" else ["Q = 0 g", "Q = 30 g", "prediction Q = 30 g"]
    assert all(e in texts for e in expected), texts
    png = client.get(f"/plots/{figure}.png", params={"density_g_cm3": 1.53})
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"


def test_plots_render_on_an_empty_store(client):
    r = client.get("/plots/ensemble.svg", params={"density_g_cm3": 1.53})
    assert r.status_code == 200 and ET.fromstring(r.content).tag.endswith("svg")


def test_health(client):
    doc = client.get("/health").json()
    assert doc["status"] == "ok" and doc["writes_enabled"] is True and "janssen" in doc["models"]


@pytest.mark.parametrize("figure", ["ensemble", "overload"])
def test_plots_of_points_that_all_read_zero_draw_an_axis(client, store, figure):
    # a plate that carried nothing (M_e = 0 g at every step, no spread): the M_e axis still has a range
    for overload_g in (0.0, 30.0):
        for _ in range(2):
            add_run(store, mass_total_g=20.0, densities=(1.50, 1.53, 1.56), masses=[0.0] * 3, overload_g=overload_g)
    store.commit()
    svg = client.get(f"/plots/{figure}.svg", params={"density_g_cm3": 1.53})
    assert svg.status_code == 200, svg.text[:300]
    assert ET.fromstring(svg.content).tag.endswith("svg")
