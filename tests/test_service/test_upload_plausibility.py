"""POST /runs checks every step by the rules daq run applies, and is strict about JSON types.

Each impossible upload gets 422 naming the step's field, its value and the limit, and the store
holds nothing afterwards (counted with SQL on the file, not through the service).
"""

from __future__ import annotations

import math
import sqlite3

import pytest

from .conftest import AUTH

RUN = {"client_id": "plaus-1", "mass_total_g": 40.0, "diameter_cm": 3.8,
       "steps": [{"density_g_cm3": 1.50, "mass_apparent_g": 30.0}, {"density_g_cm3": 1.52, "mass_apparent_g": 31.0}]}


def _rows(db_url: str) -> tuple[int, int]:
    with sqlite3.connect(db_url.removeprefix("sqlite:///")) as con:
        count = [con.execute(f"select count(*) from {table}").fetchone()[0] for table in ("runs", "steps")]
    return count[0], count[1]


def _with(run: dict | None = None, step: int | None = None, **changes) -> dict:
    body = {**RUN, **(run or {}), "steps": [dict(s) for s in RUN["steps"]]}
    if step is not None:
        body["steps"][step].update(changes)
    return body


@pytest.mark.parametrize(("body", "loc", "value", "limit_text"), [
    # a kg typo: M_t 0.06 (for 60 g) under an M_e of 39.7 g; the window is [-0.5, 0.06 + 0 + 0.5 = 0.56] g
    (_with({"mass_total_g": 0.06}, 1, mass_apparent_g=39.7), ["body", "steps", 0, "mass_apparent_g"], 30.0,
     "0.56] g"),
    (_with(None, 1, mass_apparent_g=400.0), ["body", "steps", 1, "mass_apparent_g"], 400.0, "40.5] g"),
    (_with(None, 0, mass_apparent_g=-6.0), ["body", "steps", 0, "mass_apparent_g"], -6.0, "[-0.5,"),
    # glass of 2.5 g/cm3 packs to at most 0.7405 x 2.5 = 1.851 g/cm3
    (_with({"bead_density_g_cm3": 2.5}, 1, density_g_cm3=1.9), ["body", "steps", 1, "density_g_cm3"], 1.9,
     "1.851 g/cm3"),
    # ... and to at least 0.50 x 2.5 = 1.25 g/cm3: 1.1 means more grains than M_t (or M_t wrong)
    (_with({"bead_density_g_cm3": 2.5}, 0, density_g_cm3=1.1), ["body", "steps", 0, "density_g_cm3"], 1.1,
     "1.25 g/cm3"),
], ids=["kg-typo", "me-400-on-mt-40", "me-negative", "denser-than-any-packing", "looser-than-any-packing"])
def test_impossible_step_is_refused_by_name_and_nothing_is_stored(client, db_url, body, loc, value, limit_text):
    response = client.post("/runs", json=body, headers=AUTH)
    assert response.status_code == 422, response.text
    errors = response.json()["detail"]
    found = [e for e in errors if e["loc"] == loc]
    assert found, errors
    assert found[0]["type"] == "implausible" and found[0]["input"] == value
    assert limit_text in found[0]["msg"] and found[0]["msg"].startswith(f"steps[{loc[2]}].{loc[3]}: ")
    assert f"{value:.4g}" in found[0]["msg"] or f"{value:.3f}" in found[0]["msg"]
    assert _rows(db_url) == (0, 0)
    assert client.get("/runs").json()["total"] == 0


def test_the_kg_typo_names_every_step_it_spoils(client, db_url):
    body = _with({"mass_total_g": 0.06}, 1, mass_apparent_g=39.7)
    errors = client.post("/runs", json=body, headers=AUTH).json()["detail"]
    assert [e["loc"] for e in errors] == [["body", "steps", 0, "mass_apparent_g"],
                                         ["body", "steps", 1, "mass_apparent_g"]]
    assert "M_t = 0.06 g" in errors[0]["msg"]


def test_the_window_edges_are_accepted(client, db_url):
    # exactly M_t + Q + 0.5 and exactly -0.5 are possible readings (a zero drift of half a gram)
    body = _with({"overload_g": 10.0}, 0, mass_apparent_g=-0.5)
    body["steps"][1]["mass_apparent_g"] = 40.0 + 10.0 + 0.5
    body["steps"][1]["density_g_cm3"] = math.pi / (3 * math.sqrt(2)) * 2.5 - 1e-9
    body["steps"][0]["density_g_cm3"] = 0.50 * 2.5  # the loosest packing allowed, exactly
    body["bead_density_g_cm3"] = 2.5
    assert client.post("/runs", json=body, headers=AUTH).status_code == 201
    assert _rows(db_url) == (1, 2)


@pytest.mark.parametrize(("field", "where", "value"), [
    ("mass_total_g", None, True),
    ("overload_g", None, False),
    ("mass_total_g", None, "40"),
    ("mass_apparent_g", 0, True),
    ("density_g_cm3", 1, "1.5"),
    ("taps", 0, 5.0),
    ("taps", 0, True),
    ("relaxed", 0, 1),
    ("relaxed", 0, "yes"),
    ("bead_type", None, 5),
    ("operator", None, 1.5),
    ("client_id", None, 12345),
    ("started_at_utc", None, 1700000000),
], ids=lambda v: repr(v))
def test_types_are_strict(client, db_url, field, where, value):
    if where is None:
        body = _with({field: value})
        loc = ["body", field]
    else:
        body = _with(None, where, **{field: value})
        loc = ["body", "steps", where, field]
    response = client.post("/runs", json=body, headers=AUTH)
    assert response.status_code == 422, response.text
    assert [e["loc"] for e in response.json()["detail"]] == [loc]
    assert _rows(db_url) == (0, 0)


def test_integers_are_numbers_and_times_are_text(client):
    body = _with({"mass_total_g": 40, "started_at_utc": "2026-12-16T20:04:14Z"}, 0, density_g_cm3=1, taps=3)
    body["steps"][0]["density_g_cm3"] = 1.5
    response = client.post("/runs", json=body, headers=AUTH)
    assert response.status_code == 201, response.text
    assert response.json()["mass_total_g"] == 40.0 and response.json()["started_at_utc"] == "2026-12-16T20:04:14Z"


def test_an_upload_lists_its_real_step_count_in_daq_runs(client, db_url, capsys):
    from daq.cli import main

    assert client.post("/runs", json=RUN, headers=AUTH).status_code == 201
    assert main(["runs", "--db", db_url]) == 0
    line = capsys.readouterr().out.splitlines()[1]
    assert " 2/2 " in line and "None" not in line
