"""GET /plan and ``daq plan``: proposals within the rig, bench time from the recorded steps, one document."""

from __future__ import annotations

import json

import pytest

import models
from daq.cli import main as daq_main
from service.schemas.plan import PlanRead

from .factories import add_run

DENSITIES = (1.50, 1.53, 1.56, 1.59)
RHO = 1.56
COLUMN = dict(density_g_cm3=RHO, diameter_cm=3.8, phi_w_deg=22.0)
OFFSETS_G = (-0.4, -0.2, 0.0, 0.2, 0.4)  # five fills per point: Delta = 0.316 g
LOADED_MAX_G = 30.0


def osl_campaign(session) -> None:
    """Five fills at each of five masses (Q = 0) and at two masses under a 20 g piston, OSL truth."""
    eta1, eta2 = models.osl_parameters_at(RHO)
    series = [(m, 0.0) for m in (11.0, 25.0, 50.0, 90.0, 140.0)] + [(m, 20.0) for m in (15.0, LOADED_MAX_G)]
    for m_t, q in series:
        m_e = float(models.predict("osl", {"eta1": eta1, "eta2": eta2}, mass_total_g=[m_t], overload_g=q,
                                   **COLUMN).mass_apparent_g[0])
        for off in OFFSETS_G:
            add_run(session, mass_total_g=m_t, overload_g=q, densities=DENSITIES,
                    masses=[m_e + off] * len(DENSITIES))
    session.commit()


def test_plan_proposes_fills_the_rig_can_make_with_their_bench_time(client, store):
    osl_campaign(store)
    r = client.get("/plan", params={"density_g_cm3": RHO, "fills": 3, "count": 50})
    assert r.status_code == 200, r.text
    doc = r.json()
    PlanRead.model_validate(doc)  # the documented shape is the served one
    assert doc["density_g_cm3"] == RHO and doc["basis"]
    assert doc["current"]["fills"] == 35 and doc["current"]["points"] == 7
    assert set(doc["fits"]) >= {"osl", "janssen"}
    assert doc["proposals"]
    for p in doc["proposals"]:
        assert 11.0 <= p["mass_total_g"] <= 140.0
        assert p["overload_g"] in (0.0, 20.0)
        assert p["overload_g"] == 0.0 or p["mass_total_g"] <= LOADED_MAX_G
        assert p["fills"] == 3
        # factories' steps run 0..9 s, 10..19 s, ... : 4 steps = 39 s per fill on the rig's clock
        assert p["bench_time_s"] == pytest.approx(3 * 39.0)
        gain = p["expected_gain"]
        assert 0.0 < gain["ellipse_area_ratio"] < 1.0
        assert gain["eta2_stderr_after"] < doc["current"]["eta2_stderr"]
        assert gain["delta_bic_janssen"] >= 0.0
    scores = [p["score_per_hour"] for p in doc["proposals"]]
    assert scores == sorted(scores, reverse=True)


@pytest.mark.slow  # fits every model twice
def test_daq_plan_json_prints_the_same_document(client, store, db_url, capsys):
    osl_campaign(store)
    served = client.get("/plan", params={"density_g_cm3": RHO}).json()
    assert daq_main(["plan", "--db", db_url, "--density", str(RHO), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["proposals"] == served["proposals"]
    assert daq_main(["plan", "--db", db_url, "--density", str(RHO)]) == 0
    table = capsys.readouterr().out
    assert "eta2 +- after" in table and "basis:" in table


def test_too_little_data_is_a_clear_422_and_exit_1(client, store, db_url, capsys):
    add_run(store, mass_total_g=20.0, densities=DENSITIES, masses=[15.0] * len(DENSITIES))
    store.commit()
    r = client.get("/plan", params={"density_g_cm3": RHO})
    assert r.status_code == 422 and "needs >= 3" in json.dumps(r.json())
    r = client.get("/plan", params={"density_g_cm3": RHO, "overloads_g": [5.0, 5e118]})  # found by the fuzzer
    assert r.status_code == 422 and r.json()["detail"][0]["msg"] == "overloads_g[1]=5e+118 g is outside [0, 1e+06] g"
    assert daq_main(["plan", "--db", db_url, "--density", str(RHO), "--json"]) == 1
    out = capsys.readouterr()
    assert "needs >= 3" in json.loads(out.out)["error"] and out.err.count("\n") == 1


@pytest.mark.parametrize("q", ["-1", "1e155"])
def test_daq_plan_refuses_an_overload_outside_its_range_naming_it(store, db_url, capsys, q):
    osl_campaign(store)  # GET /plan checks its query itself (test above); daq plan goes through planning.plan
    assert daq_main(["plan", "--db", db_url, "--density", str(RHO), "--overload", "20g", f"{q}g", "--json"]) == 1
    assert f"overload {float(q):g} g is outside [0, 1e+06] g" in json.loads(capsys.readouterr().out)["error"]
