"""``daq run`` as a real process: SIGKILL at random points, SIGINT once and twice.

The data-safety plan (docs/protocols/data-safety.md, 'How it is tested'): kill the writer at random
points; the database must pass ``PRAGMA integrity_check``, hold whole steps only (every committed step with its
readings), hold a prefix of the readings in the raw JSONL log, and the next start must mark
the run interrupted.  Kill points come from a seeded generator, so a failure can be replayed.
"""

from __future__ import annotations

import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from contextlib import closing, contextmanager
from pathlib import Path

import pytest

from tests.helpers.orphans import dies_with_parent

pytestmark = pytest.mark.slow  # see pyproject.toml: `pytest -m "not slow"` is the quick subset

# Long enough (600 steps, 18 mm of the simulated stage's 19) that a kill within 1.5 s of the
# run row never finds it finished, whatever the machine's load.
LONG_RUN = ["run", "--taps", "5", "--lower", "30um", "--steps", "600", "--max-travel", "18mm", "--plateau", "0",
            "--quiet"]


def start(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen, Path]:
    db = tmp_path / "kill.db"
    argv = [sys.executable, "-m", "daq", *LONG_RUN, "--db", f"sqlite:///{db}", *extra]
    proc = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    return proc, db


def query(db: Path, sql: str, *args):
    with closing(sqlite3.connect(db, timeout=10)) as conn:
        return conn.execute(sql, args).fetchall()


def wait_for(db: Path, sql: str, at_least: int, proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"daq exited early ({proc.returncode}): {proc.communicate()[1]}")
        try:
            if db.exists() and query(db, sql)[0][0] >= at_least:
                return
        except sqlite3.OperationalError:
            pass  # tables not created yet
        time.sleep(0.01)
    pytest.fail(f"timed out waiting for {sql} >= {at_least}")


@pytest.mark.parametrize("seed", range(3))
def test_sigkill_at_a_random_point_leaves_a_consistent_store_and_is_marked_interrupted(tmp_path, seed):
    proc, db = start(tmp_path, "--sim", "paper", "--seed", str(seed))
    wait_for(db, "select count(*) from runs", 1, proc)
    time.sleep(random.Random(seed).uniform(0.0, 1.5))
    proc.send_signal(signal.SIGKILL)
    proc.communicate()

    assert query(db, "PRAGMA integrity_check") == [("ok",)]
    [(run_id, status)] = query(db, "select id, status from runs")
    assert status == "running"  # killed: nobody could write the final status
    steps = [k for (k,) in query(db, "select step_index from steps where run_id = ? order by step_index", run_id)]
    assert steps == list(range(len(steps)))  # whole steps, in order, none missing
    for k in steps:  # each committed step came with its readings
        assert query(db, "select count(*) from readings where run_id = ? and step_index = ?", run_id, k)[0][0] >= 5
    # the committed readings are a prefix of what the balance sent (the raw log is written first)
    [log] = list((tmp_path / "kill.db.raw").glob("*.jsonl"))
    sent = []
    for line in log.read_text(encoding="utf-8").splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:  # the very last line may have been cut by the kill
            continue
        if record.get("dev") == "balance" and record.get("dir") == "<" and record["data"].startswith("S "):
            sent.append(float(record["data"].split()[2]))
    stored = [m for (m,) in query(db, "select mass_g from readings where run_id = ? order by id", run_id)]
    assert stored == sent[: len(stored)]

    marked = subprocess.run([sys.executable, "-m", "daq", "runs", "--db", f"sqlite:///{db}", "--json"],
                            capture_output=True, text=True, cwd=tmp_path, check=True)
    assert json.loads(marked.stdout)[0]["status"] == "interrupted"
    [(reason,)] = query(db, "select status_reason from runs")
    assert f"writer pid {proc.pid}" in reason and f"{len(steps)} step(s) committed" in reason
    assert query(db, "select count(*) from steps")[0][0] == len(steps)  # recovery deleted nothing


def test_sigint_once_finishes_the_reading_marks_aborted_and_keeps_everything(tmp_path):
    proc, db = start(tmp_path, "--sim", "paper")
    wait_for(db, "select count(*) from steps", 2, proc)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert "stopping after the current reading" in err and "Traceback" not in err
    [(status, reason)] = query(db, "select status, status_reason from runs")
    assert status == "aborted" and "SIGINT" in reason and "after the current reading" in reason
    n_steps = query(db, "select count(*) from steps")[0][0]
    assert n_steps >= 2
    # the readings of the step that was interrupted are kept too
    assert query(db, "select max(step_index) from readings")[0][0] in (n_steps - 1, n_steps)
    assert query(db, "PRAGMA integrity_check") == [("ok",)]


@contextmanager
def pty_simulator(tmp_path: Path):  # type: ignore[no-untyped-def]
    """``python -m simulator`` in its own process, serving the rig on pseudo-terminals; yields (proc, paths)."""
    proc = subprocess.Popen(dies_with_parent([sys.executable, "-m", "simulator", "--scene", "ideal", "--seed", "3"]),
                            cwd=tmp_path,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        paths = next((json.loads(line) for line in proc.stdout if line.startswith("{")), None)
        assert paths is not None, proc.stderr.read()
        yield proc, paths
    finally:
        proc.send_signal(signal.SIGCONT)  # harmless if it was never stopped
        proc.terminate()
        proc.communicate(timeout=30)


def read_until(stream, text: str) -> list[str]:  # type: ignore[no-untyped-def]
    """The lines read from ``stream`` up to the first that contains ``text`` (fails at end of stream)."""
    seen = []
    for line in stream:
        seen.append(line)
        if text in line:
            return seen
    pytest.fail(f"{text!r} never came; got: {''.join(seen)}")


@pytest.mark.skipif(sys.platform != "linux", reason="pseudo-terminals as on the lab PC (Linux)")
def test_sigint_twice_stops_at_once_and_still_keeps_everything(tmp_path):
    # Deterministic: the rig is the simulator in its own process, frozen (SIGSTOP) before the first
    # SIGINT. daq then cannot finish a reading, a move or a stop before it is let go, so the second
    # SIGINT always lands while the first is still being acted on, whatever the load; each signal is
    # sent only once daq has said it took the one before.
    db = tmp_path / "twice.db"
    with pty_simulator(tmp_path) as (sim, paths):
        argv = [sys.executable, "-m", "daq", "run", "--balance", paths["balance"], "--stepper", paths["stepper"],
                "--tapper", paths["tapper"], "--home", "--yes", "--mass", "60g", "--taps", "2", "--lower", "30um",
                "--steps", "20", "--plateau", "0", "--db", f"sqlite:///{db}", "--no-raw-log"]
        daq = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "PYTHONUNBUFFERED": "1"})
        read_until(daq.stderr, "pour 60 g now")
        sim.stdin.write("pour 60g\n")
        sim.stdin.flush()
        read_until(daq.stderr, "step 1/20")  # one lowering done: the plate is 30 um down
        sim.send_signal(signal.SIGSTOP)
        daq.send_signal(signal.SIGINT)
        read_until(daq.stderr, "stopping after the current reading")
        daq.send_signal(signal.SIGINT)
        read_until(daq.stderr, "stopping now")
        daq.send_signal(signal.SIGINT)  # a third: ignored until the run is recorded and daq exits
        sim.send_signal(signal.SIGCONT)
        _, err = daq.communicate(timeout=120)
        assert daq.returncode == 1 and "Traceback" not in err, err
        [(run_id, status, reason)] = query(db, "select id, status, status_reason from runs")
        assert status == "aborted" and "stopped immediately" in reason, reason
        assert query(db, "select count(*) from steps")[0][0] >= 1
        assert query(db, "select count(*) from readings where step_index is not null")[0][0] >= 1
        assert query(db, "PRAGMA integrity_check") == [("ok",)]
        [(detail,)] = query(db, "select detail from run_events where run_id = ? and kind = 'plate_not_returned'",
                            run_id)
        assert -90.0 <= json.loads(detail)["offset_um"] <= -28.5  # one or two 30 um lowerings, never back up

        # the next run on this rig waits for --plate-checked: one line, exit 2, before any port opens
        again = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=120)
        assert again.returncode == 2 and again.stderr.count("\n") == 1, again.stderr
        assert f"run {run_id} on rig 'bench1'" in again.stderr and "--plate-checked" in again.stderr
        assert query(db, "select count(*) from runs") == [(1,)]


def test_sigterm_is_a_graceful_stop(tmp_path):
    proc, db = start(tmp_path, "--sim", "ideal")
    wait_for(db, "select count(*) from steps", 1, proc)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert query(db, "select status from runs") == [("aborted",)]
