"""A store with two tubes: every analysis endpoint answers per tube with a filter, and refuses by name without.

Tube A (3.8 cm, rig 'bench1'): a Janssen campaign of 21 runs (ids 1-21).  Tube B (38 cm, no rig,
as an upload): two runs (ids 22-23) whose M_e would shift tube A's means if they were averaged in.
"""

from __future__ import annotations

import pytest

from daq.store import Rig, Run, utc_now

from .factories import add_run, janssen_campaign

M_INF_G = 60.0
RHO = 1.54
BIG_TUBE_CM = 38.0

ENDPOINTS = ["/ensemble", "/fits", "/predictions", "/plan",
             pytest.param("/plots/ensemble.svg", marks=pytest.mark.slow),
             pytest.param("/plots/overload.svg", marks=pytest.mark.slow)]


@pytest.fixture
def two_tubes(store):
    expected = janssen_campaign(store, m_inf_g=M_INF_G)
    rig = Rig(name="bench1", diameter_cm=3.8, max_move_um=200.0, max_travel_um=3000.0, created_at_utc=utc_now())
    store.add(rig)
    store.flush()
    for run in store.query(Run):
        run.rig_id = rig.id
    for m_e in (49.0, 50.0):  # a ten times wider tube at M_t = 50 g: the walls carry almost nothing
        add_run(store, mass_total_g=50.0, densities=(1.50, 1.52, 1.54, 1.56, 1.58), masses=[m_e] * 5,
                diameter_cm=BIG_TUBE_CM)
    store.commit()
    return expected


@pytest.mark.parametrize("path", ENDPOINTS)
def test_a_mixed_selection_is_refused_naming_each_tube_and_the_filter(client, two_tubes, path):
    response = client.get(path, params={"density_g_cm3": RHO})
    assert response.status_code == 422, response.text[:300]
    msg = response.json()["detail"][0]["msg"]
    assert "diameter_cm=3.8: 21 run(s) [1-21] (rig bench1)" in msg
    assert "diameter_cm=38: 2 run(s) [22-23]" in msg
    assert "query parameter diameter_cm" in msg and "rig=NAME" in msg


@pytest.mark.parametrize("path", ["/ensemble", "/fits", "/predictions", "/plan"])
def test_a_mixed_selection_without_a_density_is_refused_by_name_too(client, two_tubes, path):
    response = client.get(path)
    assert response.status_code == 422
    assert "diameter_cm=38: 2 run(s) [22-23]" in response.json()["detail"][0]["msg"]


@pytest.mark.parametrize("path", ENDPOINTS)
@pytest.mark.parametrize("params", [{"diameter_cm": 3.8}, {"rig": "bench1"}], ids=["diameter", "rig"])
def test_each_filter_answers_for_one_tube(client, two_tubes, path, params):
    response = client.get(path, params={"density_g_cm3": RHO, **params})
    assert response.status_code == 200, response.text[:300]


@pytest.mark.parametrize("params", [{"diameter_cm": 3.8}, {"rig": "bench1"}, {"diameter_cm": 3.8, "rig": "bench1"}])
def test_the_ensemble_of_one_tube_holds_only_its_runs(client, two_tubes, params):
    doc = client.get("/ensemble", params={"density_g_cm3": RHO, **params}).json()
    by_mass = {p["mass_total_g"]: p for p in doc["points"]}
    assert set(by_mass) == set(two_tubes)
    for m_t, mean in two_tubes.items():  # exactly Janssen's mean: tube B's 50 g never averaged in
        assert by_mass[m_t]["mass_apparent_g"] == pytest.approx(mean, abs=1e-9)
        assert all(rid <= 21 for rid in by_mass[m_t]["run_ids"])


def test_the_other_tube_is_answered_on_its_own(client, two_tubes):
    doc = client.get("/ensemble", params={"density_g_cm3": RHO, "diameter_cm": BIG_TUBE_CM}).json()
    assert [(p["mass_total_g"], p["n"], p["run_ids"]) for p in doc["points"]] == [(50.0, 2, [22, 23])]
    assert doc["points"][0]["mass_apparent_g"] == pytest.approx(49.5, abs=1e-9)


def test_the_campaign_lists_each_tube_and_suggests_a_density_per_tube(client, two_tubes):
    doc = client.get("/campaign").json()
    assert doc["suggested_density_g_cm3"] is None
    assert [(t["diameter_cm"], t["n_runs"], t["run_ids"], t["rigs"]) for t in doc["tubes"]] == [
        (3.8, 21, list(range(1, 22)), ["bench1"]), (38.0, 2, [22, 23], [])]
    assert all(1.50 <= t["suggested_density_g_cm3"] <= 1.58 for t in doc["tubes"])
    one = client.get("/campaign", params={"diameter_cm": 38}).json()
    assert one["n_runs"] == 2 and len(one["tubes"]) == 1 and one["suggested_density_g_cm3"] is not None


def test_the_runs_list_filters_by_tube_and_rig(client, two_tubes):
    assert client.get("/runs", params={"diameter_cm": 38}).json()["total"] == 2
    assert client.get("/runs", params={"rig": "bench1"}).json()["total"] == 21
    assert client.get("/runs", params={"rig": "nowhere"}).json()["total"] == 0


@pytest.mark.parametrize(("param", "value", "allowed"), [
    ("source", "upload", "'daq' or 'api'"),
    ("status", "done", "'running', 'completed', 'aborted', 'failed' or 'interrupted'"),
])
def test_closed_filters_name_their_allowed_values(client, param, value, allowed):
    response = client.get("/runs", params={param: value})
    assert response.status_code == 422
    error = response.json()["detail"][0]
    assert error["loc"] == ["query", param] and allowed in error["msg"]


def test_the_status_filter_spells_every_run_status():
    from typing import get_args

    from daq.store import RunStatus
    from service.http.routes.runs import StatusName

    assert set(get_args(StatusName)) == {s.value for s in RunStatus}


def test_daq_plan_and_runs_select_one_tube(db_url, two_tubes, capsys):
    from daq.cli import main

    assert main(["plan", "--db", db_url, "--density", "1.54"]) == 1
    err = capsys.readouterr().err
    assert "diameter_cm=38: 2 run(s) [22-23]" in err and "--diameter" in err
    assert main(["plan", "--db", db_url, "--density", "1.54", "--diameter", "3.8cm", "--json"]) == 0
    capsys.readouterr()
    assert main(["runs", "--db", db_url, "--diameter", "38cm", "--json"]) == 0
    import json

    assert sorted(r["id"] for r in json.loads(capsys.readouterr().out)) == [22, 23]
    assert main(["runs", "--db", db_url, "--rig", "bench1", "--json", "--all"]) == 0
    assert len(json.loads(capsys.readouterr().out)) == 21


def test_a_diameter_out_of_range_is_one_line_naming_it(db_url, capsys):
    from daq.cli import main

    assert main(["runs", "--db", db_url, "--diameter", "20m"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--diameter=2000.0 is outside [0.1, 1000] cm" in err


def test_a_diameter_query_out_of_range_names_the_field(client):
    response = client.get("/ensemble", params={"density_g_cm3": RHO, "diameter_cm": 0})
    assert response.status_code == 422 and response.json()["detail"][0]["loc"] == ["query", "diameter_cm"]
