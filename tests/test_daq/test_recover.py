"""``daq recover``: a run killed with SIGKILL while its raw log was ahead of its database.

Deleted database: the reference is what the database held at the moment of the kill (read
before deleting it): the rebuilt run must hold every committed step and reading, the same
values, plus at most the readings that were not committed yet.  Surviving database: the run
gets exactly the readings of its raw log that it lacked (the raw log's own reading records
are the reference), once, however often ``recover`` runs.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

from daq.cli import main

STEP_COLUMNS = "step_index, taps, taps_total, height_mm, density_g_cm3, lower_um, plate_position_um, " \
               "mass_apparent_g, relaxed, relax_time_s, t_start_s, t_end_s, completed_at_utc"
RUN_COLUMNS = "client_id, mass_total_g, overload_g, diameter_cm, taps_per_step, lower_um, steps_planned, " \
              "devices_json, config_json, started_at_utc, writer_pid"


def snapshot(path):
    with sqlite3.connect(path) as conn:
        run = conn.execute(f"SELECT {RUN_COLUMNS} FROM runs").fetchall()
        steps = conn.execute(f"SELECT {STEP_COLUMNS} FROM steps ORDER BY step_index").fetchall()
        readings = conn.execute("SELECT step_index, t_s, mass_g, stable, phase FROM readings ORDER BY id").fetchall()
        status = conn.execute("SELECT status FROM runs").fetchall()
    return run, steps, readings, status


def logged_readings(raw_log):
    """The reading records of a raw log, read here independently of daq.store.rebuild."""
    out = []
    for line in raw_log.read_text().splitlines():
        try:
            record = json.loads(line)
        except ValueError:
            continue  # a line cut by the kill
        if record.get("event") == "reading":
            out.append((record["step_index"], record["t_s"], record["mass_g"], record["stable"], record["phase"]))
    return out


def db_readings(path):
    with sqlite3.connect(path, timeout=10) as conn:
        return conn.execute("SELECT count(*) FROM readings").fetchone()[0]


@pytest.mark.slow  # a daq run in its own process, killed
def test_a_killed_run_is_rebuilt_or_completed_from_its_raw_log(capsys, tmp_path):
    db, err = tmp_path / "runs.db", tmp_path / "stderr.txt"
    with err.open("w") as stderr:
        proc = subprocess.Popen([sys.executable, "-m", "daq", "run", "--sim", "paper", "--taps", "5", "--lower",
                                 "30um", "--steps", "600", "--max-travel", "20mm", "--db", f"sqlite:///{db}",
                                 "--quiet"],
                                stdout=subprocess.DEVNULL, stderr=stderr)
    try:
        deadline = time.monotonic() + 240  # a guard against a hung writer, not a speed assertion
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                with sqlite3.connect(db, timeout=10) as conn:
                    if conn.execute("SELECT count(*) FROM steps").fetchone()[0] >= 3:
                        break
            except sqlite3.OperationalError:
                pass  # not created yet
            time.sleep(0.2)
        assert proc.poll() is None, err.read_text()
        # Kill it while the raw log is ahead: stopped, the writer commits nothing more; the readings
        # it noted but did not commit yet (it commits about once a second) are in the raw log only.
        (raw_log,) = (tmp_path / "runs.db.raw").glob("*.jsonl")
        while time.monotonic() < deadline:
            os.kill(proc.pid, signal.SIGSTOP)
            if len(logged_readings(raw_log)) > db_readings(db):
                break
            os.kill(proc.pid, signal.SIGCONT)
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    run, steps, readings, status = snapshot(db)
    assert len(steps) >= 3 and status == [("running",)]
    kept = tmp_path / "kept.db"  # the database as the kill left it, for the second half
    with sqlite3.connect(db) as src, sqlite3.connect(kept) as dst:
        src.backup(dst)
    logged = logged_readings(raw_log)
    assert len(logged) > len(readings) and logged[:len(readings)] == readings  # the raw log is ahead
    for suffix in ("", "-wal", "-shm"):
        (tmp_path / f"runs.db{suffix}").unlink(missing_ok=True)

    target = tmp_path / "rebuilt.db"
    assert main(["recover", str(raw_log), "--db", f"sqlite:///{target}", "--json"]) == 0
    outcome = json.loads(capsys.readouterr().out)
    assert outcome["status"] == "interrupted" and outcome["skipped"] is None

    run2, steps2, readings2, status2 = snapshot(target)
    assert run2 == run and status2 == [("interrupted",)]
    assert steps2[:len(steps)] == steps and len(steps2) - len(steps) <= 1  # at most the step being committed
    assert readings2[:len(readings)] == readings  # every committed reading, then the uncommitted tail
    # the raw traffic in the same log agrees: one balance reply per recovered reading, at least
    replies = [json.loads(line) for line in raw_log.read_text().splitlines() if '"dir": "<"' in line]
    assert sum(r.get("dev") == "balance" for r in replies) >= len(readings2)

    # recovering again changes nothing: the run is already there
    assert main(["recover", str(raw_log), "--db", f"sqlite:///{target}", "--json"]) == 0
    assert "already in the store" in json.loads(capsys.readouterr().out)["skipped"]
    assert snapshot(target) == (run2, steps2, readings2, status2)

    # the database survived: its run gets the raw log's tail, once
    assert main(["recover", str(raw_log), "--db", f"sqlite:///{kept}", "--json"]) == 0
    filled = json.loads(capsys.readouterr().out)
    assert filled["filled"] and filled["readings"] == len(logged) - len(readings) and filled["skipped"] is None
    run3, steps3, readings3, status3 = snapshot(kept)
    assert run3 == run and readings3 == logged and status3 == [("interrupted",)]
    assert steps3[:len(steps)] == steps and steps3 == steps2  # the same steps as the full rebuild
    assert main(["recover", str(raw_log), "--db", f"sqlite:///{kept}", "--json"]) == 0
    assert "with everything its raw log holds" in json.loads(capsys.readouterr().out)["skipped"]
    assert snapshot(kept) == (run3, steps3, readings3, status3)


def test_recover_refuses_what_is_not_a_raw_log_in_one_line(capsys, tmp_path):
    bogus = tmp_path / "notes.jsonl"
    bogus.write_text('{"dev": "balance", "dir": "<", "data": "S S 1.0 g"}\n')
    target = tmp_path / "t.db"
    assert main(["recover", str(bogus), "--db", f"sqlite:///{target}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds no run records" in err and not target.exists()
    assert main(["recover", str(tmp_path / "missing.jsonl")]) == 2
    assert "no such file" in capsys.readouterr().err




@pytest.mark.slow  # a simulated fill
def test_a_raw_log_without_run_records_is_skipped_in_one_line_and_the_others_recovered(capsys, tmp_path):
    db = tmp_path / "lab.db"
    assert main(["run", "--sim", "ideal", "--taps", "5", "--lower", "30um", "--steps", "3", "--db",
                 f"sqlite:///{db}", "--quiet"]) == 0
    raw = tmp_path / "lab.db.raw"
    (good,) = raw.glob("*.jsonl")
    # what daq leaves for a start that failed before its first run (swapped ports): serial traffic only
    failed_start = raw / "00000000-failed-start.jsonl"
    failed_start.write_text('{"dev": "balance", "dir": ">", "data": "I2"}\n'
                            '{"dev": "balance", "dir": "<", "data": "error:9"}\n')
    with sqlite3.connect(db) as conn:
        steps = conn.execute(f"SELECT {STEP_COLUMNS} FROM steps ORDER BY step_index").fetchall()
    capsys.readouterr()

    target = tmp_path / "rebuilt.db"
    assert main(["recover", str(raw), "--db", f"sqlite:///{target}", "--json"]) == 0
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and str(failed_start) in err and "holds no run records" in err and "skipped" in err
    [outcome] = [json.loads(line) for line in out.splitlines()]
    assert outcome["raw_log"] == str(good) and outcome["status"] == "completed" and outcome["steps"] == 3
    with sqlite3.connect(target) as conn:
        assert conn.execute(f"SELECT {STEP_COLUMNS} FROM steps ORDER BY step_index").fetchall() == steps
