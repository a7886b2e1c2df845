"""The ``daq`` CLI in-process: every bad-input path (exit 2, one line, nothing written), and the
run -> runs -> show -> export -> exclude/include round trip on a simulated rig."""

from __future__ import annotations

import csv
import io
import json
import sqlite3
from datetime import UTC, datetime

import pytest

from daq.cli import main

RUN = ["run", "--taps", "5", "--lower", "30um"]
REAL = ["--balance", "a", "--stepper", "b", "--tapper", "c"]
SIM = ["--sim", "ideal", "--steps", "3"]


def daq(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def db(tmp_path):
    return f"sqlite:///{tmp_path / 'cli.db'}"


BAD_RUNS = {
    "no-unit": (["run", "--taps", "5", "--lower", "30", *SIM], "has no unit"),
    "beyond-per-move-limit": (["run", "--taps", "5", "--lower", "30mm", *SIM], "per-move limit (--max-move) of 200 um"),
    "beyond-travel-limit": ([*RUN, "--max-move", "5mm", "--lower", "4mm", *SIM], "total-travel limit (--max-travel)"),
    "fraction-of-um": (["run", "--taps", "5", "--lower", "30.5um", *SIM], "whole number of um"),
    "negative-lowering": (["run", "--taps", "5", "--lower=-30um", *SIM], "--lower lower_um=-30.0 is outside (0"),
    "zero-taps": (["run", "--taps", "0", "--lower", "30um", *SIM], "--taps=0 is outside [1, 200] taps"),
    "too-many-taps": (["run", "--taps", "500", "--lower", "30um", *SIM], "--taps=500 is outside [1, 200] taps"),
    "taps-not-a-number": (["run", "--taps", "x", "--lower", "30um", *SIM],
                          "--taps='x' is not a whole number of taps (allowed: [1, 200] taps)"),
    "taps-in-float-notation": (["run", "--taps", "1e9", "--lower", "30um", *SIM],
                               "--taps=1e9 is outside [1, 200] taps"),
    "taps-fraction": (["run", "--taps", "2.5", "--lower", "30um", *SIM],
                      "not a whole number of taps (allowed: [1, 200]"),
    "taps-schedule-beyond": (["run", "--taps", "1,2,1e3", "--lower", "30um", *SIM], "--taps=1e3 is outside [1, 200]"),
    "zero-steps": ([*RUN, "--sim", "ideal", "--steps", "0"], "--steps=0 is outside"),
    "zero-mass": ([*RUN, *SIM, "--mass", "0g"], "--mass mass_total_g=0.0 is outside [0.001, 1e+06] g"),
    "negative-overload": ([*RUN, *SIM, "--overload=-1g"], "--overload overload_g=-1.0 is outside [0"),
    "mass-unit-wrong": ([*RUN, *SIM, "--mass", "120um"], "unknown mass unit 'um'"),
    "beyond-the-truth-model": ([*RUN, "--sim", "paper", "--mass", "500g"], "vouches for no more"),
    "unknown-scene": ([*RUN, "--sim", "no-such-scene"], "no-such-scene"),
    "sim-and-urls": ([*RUN, *SIM, "--balance", "/dev/ttyUSB0"], "not both"),
    "missing-urls": ([*RUN, "--balance", "/dev/ttyUSB0"], "needs --stepper, --tapper"),
    "real-rig-without-mass": ([*RUN, *REAL, "--yes"], "--mass is required"),
    "seed-on-real-rig": ([*RUN, *REAL, "--seed", "1"], "--seed only"),
    "zero-max-move": ([*RUN, *SIM, "--max-move", "0um"], "--max-move max_move_um=0.0 is outside (0"),
    "relax-timeout-below-window": ([*RUN, *SIM, "--relax-timeout", "1s"], "--relax-timeout timeout_s=1.0"),
    "sample-period-too-short": ([*RUN, *SIM, "--sample-period", "1ms"], "--sample-period sample_period_s=0.001"),
    "diameter-disagrees-with-scene": ([*RUN, *SIM, "--diameter", "5cm"], "disagrees with scene"),
    "bead-density-zero": ([*RUN, *SIM, "--bead-density", "0"], "bead_density_g_cm3=0.0 is outside (0"),
    "unknown-option": ([*RUN, *SIM, "--frobnicate"], "unrecognized arguments: --frobnicate"),
    "missing-lower": (["run", "--taps", "5", *SIM], "required: --lower"),
}


@pytest.mark.parametrize("case", sorted(BAD_RUNS), ids=sorted(BAD_RUNS))
def test_bad_run_input_exits_2_with_one_line_and_writes_nothing(capsys, tmp_path, case):
    argv, expected = BAD_RUNS[case]
    db_file = tmp_path / "never.db"
    code, out, err = daq(capsys, *argv, "--db", f"sqlite:///{db_file}")
    assert code == 2
    assert err.startswith("daq: error: ") and err.count("\n") == 1, err
    assert expected in err
    assert "Traceback" not in err and out == ""
    if db_file.exists():  # only checks that cannot run before the store is opened may open it
        assert sqlite3.connect(db_file).execute("select count(*) from runs").fetchone() == (0,)


BAD_OTHER = {
    "db-not-a-url": (["runs", "--db", "nonsense"], "is not a database URL"),
    "db-unopenable": (["runs", "--db", "sqlite:////nonexistent-dir/x.db"], "cannot open the database"),
    "show-unknown-run": (["show", "99"], "no run 99"),
    "export-unknown-format": (["export", "1", "--format", "xml"], "invalid choice: 'xml'"),
    "export-unwritable": (["export", "1", "--output", "/nonexistent-dir/x.csv"], "cannot write there"),
    "exclude-without-reason": (["exclude", "1"], "required: --reason"),
    "exclude-empty-reason": (["exclude", "1", "--reason", "  "], "a reason is required"),
    "exclude-unknown-run": (["exclude", "42", "--reason", "x"], "no run 42"),
    "runs-limit-zero": (["runs", "--limit", "0"], "--limit=0 is outside"),
    "run-id-not-a-number": (["show", "first"], "not a whole number"),
    "no-command": ([], "required: command"),
}


@pytest.mark.parametrize("case", sorted(BAD_OTHER), ids=sorted(BAD_OTHER))
def test_bad_store_command_input_exits_2_with_one_line(capsys, db, case, sim_run_id):
    argv, expected = BAD_OTHER[case]
    if "--db" not in argv and argv:
        argv = [*argv, "--db", db]
    code, out, err = daq(capsys, *argv)
    assert code == 2 and err.startswith("daq: error: ") and err.count("\n") == 1, err
    assert expected in err and "Traceback" not in err


@pytest.fixture
def sim_run_id(capsys, db):
    code, out, err = daq(capsys, *RUN, *SIM, "--mass", "90g", "--db", db, "--json")
    assert code == 0, err
    return json.loads(out)["run_id"]


def test_run_json_then_runs_show_export_exclude_include(capsys, db, sim_run_id, tmp_path):
    code, out, _ = daq(capsys, "runs", "--db", db, "--json")
    [row] = json.loads(out)
    assert (row["id"], row["status"], row["steps"], row["mass_total_g"]) == (sim_run_id, "completed", 3, 90.0)

    code, out, _ = daq(capsys, "show", str(sim_run_id), "--db", db, "--json")
    record = json.loads(out)
    assert [s["step_index"] for s in record["steps"]] == [0, 1, 2]
    assert record["rig"]["is_simulated"] and record["config"]["sim"]["scene"] == "ideal"
    # what the scene knows of beads and wall is recorded (the paper's rig: 2.6 g/cm3, 2 mm, 22 deg)
    assert (record["bead_density_g_cm3"], record["bead_diameter_mm"], record["phi_w_deg"]) == (2.6, 2.0, 22.0)

    code, out, _ = daq(capsys, "export", str(sim_run_id), "--db", db)
    assert out.startswith(f"# silolab run {sim_run_id}\n")  # the commented header: units and provenance
    rows = list(csv.DictReader(line for line in io.StringIO(out) if not line.startswith("#")))
    assert [float(r["mass_apparent_g"]) for r in rows] == [s["mass_apparent_g"] for s in record["steps"]]
    assert "density_g_cm3" in rows[0] and "plate_position_um" in rows[0]  # units in the header

    target = tmp_path / "run.json"
    assert daq(capsys, "export", str(sim_run_id), "--format", "json", "-o", str(target), "--db", db)[0] == 0
    exported = json.loads(target.read_text())
    assert len(exported["readings"]) >= 4 + 3 * 5 and exported["steps"] == record["steps"]

    assert daq(capsys, "exclude", str(sim_run_id), "--reason", "tube knocked", "--db", db)[0] == 0
    assert daq(capsys, "include", str(sim_run_id), "--reason", "knock was before the pour", "--db", db)[0] == 0
    code, out, _ = daq(capsys, "show", str(sim_run_id), "--db", db, "--json")
    events = [(e["kind"], e["detail"]) for e in json.loads(out)["events"]]
    assert events[-2:] == [("excluded", "tube knocked"), ("included", "knock was before the pour")]
    assert json.loads(out)["excluded"] is False


def test_human_output_names_the_run_and_its_range(capsys, db):
    code, out, err = daq(capsys, *RUN, *SIM, "--db", db)
    assert code == 0
    assert out.startswith("run 1 completed: 3 step(s) done as planned")
    assert err.count("step ") == 3  # one line per committed step on stderr (not a terminal here)
    code, out, _ = daq(capsys, "runs", "--db", db)
    assert out.splitlines()[1].split()[:2] == ["1", "completed"]


def test_times_are_printed_in_utc_with_z(capsys, db, sim_run_id):
    # the store keeps naive UTC: what sqlite holds, plus "Z", is what every output must say
    stored = sqlite3.connect(db.removeprefix("sqlite:///")).execute(
        "select started_at_utc, ended_at_utc from runs where id = ?", (sim_run_id,)).fetchone()
    started, ended = (datetime.fromisoformat(t) for t in stored)
    code, out, _ = daq(capsys, "show", str(sim_run_id), "--db", db, "--json")
    record = json.loads(out)
    assert datetime.fromisoformat(record["started_at_utc"]) == started.replace(tzinfo=UTC)
    assert record["started_at_utc"].endswith("Z") and record["ended_at_utc"].endswith("Z")
    assert datetime.fromisoformat(record["ended_at_utc"]) == ended.replace(tzinfo=UTC)
    assert all(e["at_utc"].endswith("Z") for e in record["events"])
    assert all(s["completed_at_utc"].endswith("Z") for s in record["steps"])
    code, out, _ = daq(capsys, "show", str(sim_run_id), "--db", db)
    assert f"started_at_utc   {record['started_at_utc']}" in out and " event 20" in out and "Z status" in out
    code, out, _ = daq(capsys, "runs", "--db", db, "--json")
    assert json.loads(out)[0]["started_at_utc"] == record["started_at_utc"]
    code, out, _ = daq(capsys, "runs", "--db", db)
    assert out.splitlines()[1].split()[2] == f"{started:%Y-%m-%dT%H:%M:%S}Z"


def test_raw_log_beside_the_database_holds_every_balance_reading(capsys, tmp_path):
    db_file = tmp_path / "lab.db"
    code, out, _ = daq(capsys, *RUN, *SIM, "--db", f"sqlite:///{db_file}", "--json")
    [log] = list((tmp_path / "lab.db.raw").glob("*.jsonl"))
    records = [json.loads(line) for line in log.read_text().splitlines()]
    weights = [r["data"] for r in records
               if r.get("dev") == "balance" and r["dir"] == "<" and r["data"].startswith("S ")]
    stored = sqlite3.connect(db_file).execute("select mass_g from readings order by id").fetchall()
    assert [float(w.split()[2]) for w in weights] == [m for (m,) in stored]
    # the writer's own records of the same readings, noted before each commit (what daq recover replays)
    assert [r["mass_g"] for r in records if r.get("event") == "reading"] == [m for (m,) in stored]
    assert json.loads(out)["readings"] == len(stored)
