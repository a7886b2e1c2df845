"""A full disk under the raw log (a small tmpfs) while the database's disk has room: the run ends
``failed`` in the database with the true reason, ``daq run`` says so in one line, the rig made safe first.

Before, the run stayed ``running`` (its final status could not be noted in the raw log, so it was not
committed either) and stderr had six lines blaming the run store.
"""

from __future__ import annotations

import sqlite3
import subprocess
import sys

import pytest

from daq.store.plate import PLATE_NOT_RETURNED
from tests.helpers.mounts import fill_up, tmpfs


@pytest.mark.slow  # a whole `daq run` process (its stderr is what is checked, logging included)
def test_a_full_raw_log_disk_fails_the_run_in_the_database_with_the_true_reason_in_one_line(tmp_path):
    db = tmp_path / "runs.db"
    with tmpfs(tmp_path / "small", size_kib=64) as disk:
        fill_up(disk, leave_kib=16)  # room for the run's header and its first exchanges, not for the fill
        run = subprocess.run([sys.executable, "-m", "daq", "run", "--sim", "ideal", "--taps", "5", "--lower", "30um",
                              "--steps", "5", "--quiet", "--db", f"sqlite:///{db}", "--raw-log", str(disk / "raw")],
                             capture_output=True, text=True, timeout=300)
        logs = sorted((disk / "raw").glob("*.jsonl"))
    assert len(logs) == 1, logs
    said = f"raw log: no space left on {logs[0]}"
    assert run.returncode == 1 and run.stderr.count("\n") == 1, run.stderr
    assert run.stderr.startswith(f"daq: run 1 failed: {said}") and "run store" not in run.stderr, run.stderr
    with sqlite3.connect(db) as conn:  # read with SQLite itself, not with daq
        status, reason = conn.execute("SELECT status, status_reason FROM runs WHERE id = 1").fetchone()
        kinds = [k for (k,) in conn.execute("SELECT kind FROM run_events WHERE run_id = 1")]
    assert status == "failed" and reason.startswith(said), (status, reason)
    # made safe first: the stage stopped, and where it left the plate is recorded with the status
    assert "plate left at" in reason and PLATE_NOT_RETURNED in kinds and "status" in kinds, (reason, kinds)
