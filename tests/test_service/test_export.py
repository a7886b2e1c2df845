"""Data out as files: ``/ensemble`` and ``/runs/{id}`` as CSV and netCDF (``Accept``), and ``daq export``.

The references: the service's own JSON (the files must carry the same numbers, read back with
pandas and xarray, not with our code), Janssen's closed form for the ensemble means (the
factory's campaign is built on it), and RFC 9110's rules for the Accept header.
"""

from __future__ import annotations

import io
import json
import math

import httpx
import pandas as pd
import pytest
import xarray as xr

from daq.cli import main
from daq.store import make_engine
from service import __version__
from service.export import negotiate
from service.main import create_app
from service.settings import Settings
from tests.test_service.conftest import TOKEN
from tests.test_service.factories import add_run, janssen_campaign, janssen_me
from tests.test_service.livesrv import serving

DENSITY = 1.54
ENSEMBLE = f"/ensemble?density_g_cm3={DENSITY}"
CSV, NETCDF = {"Accept": "text/csv"}, {"Accept": "application/x-netcdf"}
POINT_NUMBERS = ("mass_total_g", "overload_g", "mass_apparent_g", "delta_g", "sem_g", "n", "delta_used_g",
                 "sem_used_g")
MASSES_G = (10, 40, 80)


def _campaign(url: str) -> None:
    from sqlalchemy.orm import Session

    engine = make_engine(url)
    with Session(engine) as session:
        janssen_campaign(session, masses_g=MASSES_G)
        run = add_run(session, mass_total_g=120.0, densities=[1.50, 1.58], masses=[50.0, 51.0])
        run.note = "José's fill, tube knocked"  # non-ASCII text must survive netCDF-3 and CSV
        session.commit()
    engine.dispose()


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('export') / 'silolab.db'}"
    _campaign(url)
    with serving(create_app(Settings(db_url=url, token=TOKEN, poll_s=0.05))) as base:
        yield base


def _nc(content: bytes, tmp_path, name: str = "x.nc", **kw) -> xr.Dataset:
    path = tmp_path / name
    path.write_bytes(content)
    return xr.open_dataset(path, **kw).load()


def _csv(text: str) -> pd.DataFrame:
    return pd.read_csv(io.StringIO(text), comment="#")


def _ragged(ds: xr.Dataset) -> list[list[int]]:
    ids, counts = ds["run_id"].values.tolist(), ds["run_count"].values.tolist()
    out, start = [], 0
    for n in counts:
        out.append(ids[start:start + n])
        start += n
    return out


@pytest.mark.parametrize(("accept", "chosen"), [
    (None, "application/json"), ("", "application/json"), ("*/*", "application/json"),
    ("application/json", "application/json"), ("text/csv", "text/csv"), ("TEXT/CSV", "text/csv"),
    ("application/x-netcdf", "application/x-netcdf"), ("text/*", "text/csv"), ("application/*", "application/json"),
    ("text/csv;q=0.5, application/json;q=0.4", "text/csv"),  # the higher q wins
    ("application/x-netcdf;q=0, */*;q=0.1", "application/json"),  # q=0: "not this one"
    ("text/*;q=0.9, text/csv;q=0", None),  # the more specific range decides for text/csv
    ("text/html,application/xhtml+xml,application/xml;q=0.9,*/*;q=0.8", "application/json"),  # a browser
    ("image/png", None), ("application/json;q=0", None),
])
def test_accept_is_negotiated_by_rfc_9110(accept, chosen):
    assert negotiate(accept) == chosen


@pytest.mark.slow  # a real server
def test_the_ensemble_as_csv_and_netcdf_equals_its_json_over_http(served, tmp_path):
    doc = httpx.get(served + ENSEMBLE).json()
    points = doc["points"]
    assert [p["mass_total_g"] for p in points] == [*map(float, MASSES_G), 120.0]
    # the factory's campaign: the mean is Janssen's closed form, Delta exactly the +-1 g spread
    assert all(math.isclose(p["mass_apparent_g"], janssen_me(p["mass_total_g"], 60.0), abs_tol=1e-9)
               for p in points[:3])

    r = httpx.get(served + ENSEMBLE, headers=CSV)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv") and r.headers["vary"] == "Accept"
    table = _csv(r.text)
    for key in POINT_NUMBERS:
        assert table[key].tolist() == [p[key] for p in points], key
    assert table["delta_g"].tolist()[:3] == [1.0] * len(MASSES_G)
    assert table["delta_from_model"].tolist() == [p["delta_from_model"] for p in points]
    assert [list(map(int, str(ids).split())) for ids in table["run_ids"]] == [p["run_ids"] for p in points]
    header = [line for line in r.text.splitlines() if line.startswith("#")]
    assert f"# silolab_version: {__version__}" in header
    assert any(line.startswith("# selection: density_g_cm3=1.54, overload_g=0.0") for line in header)
    assert f"# dispersion_model: {doc['dispersion']['form']}" in header
    assert "# column mass_apparent_g [g]: mean apparent mass M_e at the selected density" in header

    r = httpx.get(served + ENSEMBLE, headers=NETCDF)
    assert r.status_code == 200 and r.headers["content-type"] == "application/x-netcdf"
    ds = _nc(r.content, tmp_path)
    for key in POINT_NUMBERS:
        assert ds[key].values.tolist() == [p[key] for p in points], key
    assert ds["delta_from_model"].values.tolist() == [int(p["delta_from_model"]) for p in points]
    assert _ragged(ds) == [p["run_ids"] for p in points]
    for name, var in ds.variables.items():  # CF: every variable says its unit and what it is
        assert "units" in var.attrs and var.attrs.get("long_name"), name
    assert ds["mass_apparent_g"].attrs["units"] == "g" and ds["run_count"].attrs["sample_dimension"] == "member"
    used = sorted(i for p in points for i in p["run_ids"])
    assert ds.attrs["silolab_version"] == __version__ and ds.attrs["Conventions"].startswith("CF-")
    assert ds.attrs["run_ids"] == " ".join(map(str, used))
    assert ds.attrs["selection_density_g_cm3"] == DENSITY and ds.attrs["selection_overload_g"] == 0.0
    assert ds.attrs["dispersion_model"] == doc["dispersion"]["form"]
    assert ds.attrs["dispersion_amplitude_g"] == doc["dispersion"]["params"]["amplitude_g"]  # float64, not 32


@pytest.mark.slow  # a real server
def test_each_representation_has_its_etag_and_the_url_cache_never_mixes_them(served):
    with httpx.Client(base_url=served) as http:
        csv1 = http.get(ENSEMBLE, headers=CSV)
        assert http.get(ENSEMBLE, headers={**CSV, "If-None-Match": csv1.headers["etag"]}).status_code == 304
        as_json = http.get(ENSEMBLE)  # the same URL without Accept: JSON, not the CSV just filed under it
        assert as_json.headers["content-type"] == "application/json" and as_json.json()["points"]
        assert as_json.headers["etag"] != csv1.headers["etag"] and as_json.headers["vary"] == "Accept"
        nc = http.get(ENSEMBLE, headers=NETCDF)
        assert nc.content.startswith(b"CDF\x01") and nc.headers["etag"] not in (csv1.headers["etag"],
                                                                                as_json.headers["etag"])
        again = http.get(ENSEMBLE, headers=CSV)  # from the URL cache: the same bytes, ETag and Vary
        assert (again.content, again.headers["etag"], again.headers["vary"]) == (csv1.content, csv1.headers["etag"],
                                                                                 "Accept")
        assert http.get(ENSEMBLE, headers={**NETCDF, "If-None-Match": nc.headers["etag"]}).status_code == 304


@pytest.mark.slow  # a real server
@pytest.mark.parametrize("path", [ENSEMBLE, "/runs/1"])
def test_an_accept_nothing_fits_is_406_naming_the_allowed_types(served, path):
    r = httpx.get(served + path, headers={"Accept": "image/png"})
    assert r.status_code == 406
    detail = r.json()["detail"]
    assert "image/png" in detail and all(t in detail for t in ("application/json", "text/csv", "application/x-netcdf"))


@pytest.mark.slow  # a real server
def test_a_run_as_csv_and_netcdf_equals_its_json_over_http(served, tmp_path):
    run = httpx.get(served + "/runs/10").json()  # the run with a note
    steps = run["steps"]
    r = httpx.get(served + "/runs/10", headers=CSV)
    assert r.status_code == 200 and r.headers["vary"] == "Accept"
    table = _csv(r.text)
    assert table["run_id"].tolist() == [10] * len(steps)
    for key in ("step_index", "taps_total", "density_g_cm3", "mass_apparent_g", "plate_position_um", "relaxed"):
        assert table[key].tolist() == [s[key] for s in steps], key
    assert all(t.endswith("Z") for t in table["completed_at_utc"])  # StepRead has no time: checked in nc below
    assert "# note: José's fill, tube knocked" in r.text

    r = httpx.get(served + "/runs/10", headers=NETCDF)
    ds = _nc(r.content, tmp_path)
    for key in ("step_index", "taps_total", "density_g_cm3", "mass_apparent_g", "relax_time_s"):
        assert ds[key].values.tolist() == [s[key] for s in steps], key
    expected = pd.to_datetime(table["completed_at_utc"].tolist()).tz_convert(None)
    assert (pd.to_datetime(ds["completed_at_utc"].values) - expected).total_seconds().map(abs).max() < 1e-6
    raw = _nc(r.content, tmp_path, "raw.nc", decode_times=False)  # the undecoded CF time units
    assert raw["completed_at_utc"].attrs["units"].startswith("seconds since 1970-01-01")
    for name, var in raw.variables.items():
        assert "units" in var.attrs and var.attrs.get("long_name"), name
    assert ds.attrs["note"] == "José's fill, tube knocked" and ds.attrs["run_id"] == 10
    assert ds.attrs["mass_total_g"] == 120.0 and ds.attrs["started_at_utc"] == run["started_at_utc"]


def test_openapi_declares_the_file_media_types(client):
    spec = client.get("/openapi.json").json()
    for path in ("/ensemble", "/runs/{run_id}"):
        responses = spec["paths"][path]["get"]["responses"]
        assert set(responses["200"]["content"]) == {"application/json", "text/csv", "application/x-netcdf"}
        assert "406" in responses


# --- daq export: the same serialisers, the same points as GET /ensemble ------------------------------------------


@pytest.fixture
def filled(db_url):
    _campaign(db_url)
    return db_url


def _daq(capsys, *argv) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_daq_export_ensemble_gives_the_points_of_get_ensemble(filled, client, capsys, tmp_path):
    served = client.get(ENSEMBLE).json()
    served.pop("generation")
    code, out, err = _daq(capsys, "export", "--ensemble", "--density", "1.54", "--format", "json", "--db", filled)
    assert code == 0, err
    assert json.loads(out) == served

    csv_file, nc_file = tmp_path / "ens.csv", tmp_path / "ens.nc"
    assert _daq(capsys, "export", "--ensemble", "--density", "1.54", "-o", str(csv_file), "--db", filled)[0] == 0
    assert csv_file.read_bytes() == client.get(ENSEMBLE, headers=CSV).content  # one serialiser
    table = _csv(csv_file.read_text())
    assert table["mass_apparent_g"].tolist() == [p["mass_apparent_g"] for p in served["points"]]

    assert _daq(capsys, "export", "--ensemble", "--density", "1.54", "--format", "nc", "-o", str(nc_file),
                "--db", filled)[0] == 0
    assert nc_file.read_bytes() == client.get(ENSEMBLE, headers=NETCDF).content
    ds = xr.open_dataset(nc_file).load()
    assert ds["sem_used_g"].values.tolist() == [p["sem_used_g"] for p in served["points"]]


def test_daq_export_one_run_as_netcdf_and_csv(filled, client, capsys, tmp_path):
    code, out, _ = _daq(capsys, "show", "10", "--json", "--db", filled)
    record = json.loads(out)
    assert record["started_at_utc"].endswith("Z") and all(s["completed_at_utc"].endswith("Z")
                                                          for s in record["steps"])
    nc_file = tmp_path / "run10.nc"
    assert _daq(capsys, "export", "10", "--format", "nc", "--readings", "-o", str(nc_file), "--db", filled)[0] == 0
    ds = xr.open_dataset(nc_file).load()
    assert ds["mass_apparent_g"].values.tolist() == [s["mass_apparent_g"] for s in record["steps"]]
    assert ds.sizes["reading"] == 0 and ds.attrs["note"] == record["note"]  # the factory stores no readings

    code, out, _ = _daq(capsys, "export", "10", "--db", filled)
    assert out.encode() == client.get("/runs/10", headers=CSV).content
    assert _csv(out)["height_mm"].tolist() == [s["height_mm"] for s in record["steps"]]


@pytest.mark.parametrize(("argv", "expected"), [
    (["export"], "give a run ID, or --ensemble"),
    (["export", "1", "--ensemble"], "not both"),
    (["export", "--ensemble", "--readings"], "--readings is for one run"),
    (["export", "1", "--format", "hdf5"], "invalid choice: 'hdf5'"),
])
def test_daq_export_refuses_bad_usage_in_one_line(filled, capsys, argv, expected):
    code, out, err = _daq(capsys, *argv, "--db", filled)
    assert code == 2 and err.count("\n") == 1 and expected in err and out == ""


def test_an_empty_ensemble_is_a_file_with_no_points_and_says_why(filled, client, tmp_path):
    url = "/ensemble?density_g_cm3=2.5"  # no run brackets it
    doc = client.get(url).json()
    assert doc["points"] == [] and doc["skipped"]
    table = _csv(client.get(url, headers=CSV).text)
    assert len(table) == 0 and "mass_apparent_g" in table.columns
    ds = _nc(client.get(url, headers=NETCDF).content, tmp_path)
    assert ds.sizes["point"] == 0 and ds.sizes["member"] == 0
    assert f"run {doc['skipped'][0]['run_id']}: " in ds.attrs["skipped"]
