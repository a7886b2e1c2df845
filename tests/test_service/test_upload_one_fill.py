"""Issue 11's sparse-point target through the service: one fill POSTed into a stored campaign.

The campaign (the simulator's OSL truth and packing noise, 8 poured masses x 8 fills) sits in a real
SQLite file, written through the ORM as ``daq`` would.  Each case copies that file, POSTs one more fill
to /runs as a lab script would, and compares GET /fits (every default model) before and after: no
free parameter may move by more than 0.3 of its standard error.  The extra fill reads the truth
+- 1 packing sd (a typical fill, chosen, not drawn).

Where the target does not hold -- fills outside the campaign's span of masses, where one fill carries
much of what pins a parameter -- see ``benchmarks/bench_one_fill.py`` and docs/guide/statistics.md.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator

import pytest
from sqlalchemy.orm import Session

from daq.store import make_engine
from tests.helpers.campaign import offset_fill, simulated_runs
from tests.test_service.conftest import AUTH, TOKEN, make_client
from tests.test_service.factories import add_run

MASSES_G = (10, 25, 50, 75, 100, 125, 175, 200)
RHO = 1.55
TARGET = 0.3  # the issue's: one extra fill moves no parameter by more than 0.3 standard errors


def _params(doc: dict) -> dict[tuple[str, str], tuple[float, float]]:
    """(model, parameter) -> (value, stderr) of every free parameter of every successful fit."""
    return {(f["model"], k): (p["value"], p["stderr"]) for f in doc["fits"] if f["success"]
            for k, p in f["params"].items() if k in f["free"]}


@pytest.fixture(scope="module")
def stored_campaign(tmp_path_factory) -> Iterator[tuple[str, dict]]:
    """(path of the campaign's SQLite file, GET /fits on it)."""
    path = tmp_path_factory.mktemp("campaign") / "silolab.db"
    engine = make_engine(f"sqlite:///{path}")
    with Session(engine) as session:
        for run in simulated_runs(MASSES_G, 8, seed=1):
            add_run(session, mass_total_g=run.mass_total_g, densities=run.density_g_cm3,
                    masses=run.mass_apparent_g, phi_w_deg=run.phi_w_deg)
        session.commit()
    engine.dispose()
    with make_client(f"sqlite:///{path}", token=TOKEN) as client:
        before = client.get("/fits", params={"density_g_cm3": RHO})
    assert before.status_code == 200, before.text
    yield str(path), before.json()


def test_the_stored_campaign_is_fitted_by_every_default_model(stored_campaign) -> None:
    _, before = stored_campaign
    fitted = {f["model"] for f in before["fits"] if f["success"] and f["free"]}
    assert {"janssen", "osl", "empirical", "elastic"} <= fitted
    assert sum(p["n"] for p in before["ensemble"]["points"]) == 8 * len(MASSES_G)


@pytest.mark.parametrize(("mass_g", "z"), [(150.0, 1.0), (150.0, -1.0), (50.0, 1.0), (50.0, -1.0)],
                         ids=["new-mass-high", "new-mass-low", "existing-mass-high", "existing-mass-low"])
def test_one_uploaded_fill_moves_no_parameter_by_more_than_0_3_stderr(stored_campaign, tmp_path, mass_g, z) -> None:
    source, before = stored_campaign
    copy = tmp_path / "silolab.db"
    with sqlite3.connect(source) as src, sqlite3.connect(copy) as dst:
        src.backup(dst)
    fill = offset_fill(mass_g, z, run_id=0)
    body = {"client_id": "lab-script-extra", "mass_total_g": mass_g, "diameter_cm": fill.diameter_cm,
            "phi_w_deg": fill.phi_w_deg,
            "steps": [{"density_g_cm3": d, "mass_apparent_g": m, "taps": 5, "lower_um": 30.0}
                      for d, m in zip(fill.density_g_cm3, fill.mass_apparent_g)]}
    with make_client(f"sqlite:///{copy}", token=TOKEN) as client:
        posted = client.post("/runs", json=body, headers=AUTH)
        assert posted.status_code == 201, posted.text
        after = client.get("/fits", params={"density_g_cm3": RHO}).json()
    new_id = posted.json()["id"]
    (point,) = [p for p in after["ensemble"]["points"] if new_id in p["run_ids"]]
    assert point["n"] == (1 if mass_g not in MASSES_G else 9)
    if point["n"] == 1:  # its error comes from the dispersion model, not from a floor
        assert point["delta_from_model"] and point["delta_used_g"] > 0.1
    p0, p1 = _params(before), _params(after)
    assert p1.keys() == p0.keys()
    moved = {key: abs(p1[key][0] - value) / stderr for key, (value, stderr) in p0.items()}
    assert max(moved.values()) <= TARGET, {k: round(v, 3) for k, v in moved.items()}
