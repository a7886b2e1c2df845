"""``daq run`` on real serial ports: the simulator serving its devices on pseudo-terminals.

This is the real-rig path end to end (device paths opened by pyserial's POSIX ``Serial``, the
wall clock, ``--home``, ``--yes``), against ``python -m simulator`` in its own process.
"""

from __future__ import annotations

import json
import subprocess
import sys
from contextlib import closing

import pytest

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="pseudo-terminals as on the lab PC (Linux)")


@pytest.fixture
def pty_rig(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "simulator", "--scene", "ideal", "--seed", "3"], cwd=tmp_path,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stdout:
            if line.startswith("{"):
                paths = json.loads(line)
                break
        else:
            pytest.fail(f"the simulator printed no device paths: {proc.stderr.read()}")
        yield proc, paths
    finally:
        proc.terminate()
        proc.communicate(timeout=30)


def test_a_fill_over_pseudo_terminals_with_the_wall_clock(pty_rig, tmp_path):
    proc, paths = pty_rig
    proc.stdin.write("pour 60g\n")  # the operator pours, then tells daq with --yes
    proc.stdin.flush()
    db = tmp_path / "pty.db"
    run = subprocess.run(
        [sys.executable, "-m", "daq", "run", "--balance", paths["balance"], "--stepper", paths["stepper"],
         "--tapper", paths["tapper"], "--home", "--yes", "--mass", "60g", "--taps", "2", "--lower", "30um",
         "--steps", "2", "--db", f"sqlite:///{db}", "--json"],
        capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    assert result["status"] == "completed" and len(result["steps"]) == 2
    import sqlite3

    with closing(sqlite3.connect(db)) as conn:
        devices = json.loads(conn.execute("select devices_json from runs").fetchone()[0])
        rig = conn.execute("select name, is_simulated from rigs").fetchone()
    assert devices["urls"]["balance"] == paths["balance"]
    assert devices["stepper"]["version"] == "1.1h" and devices["tapper"]["model"] == "silolab-tapper"
    assert rig == ("bench1", 0)  # a real-rig run: the software cannot tell, and does not pretend to
    assert [s["plate_position_um"] for s in result["steps"]] == [-30.0, -60.0]
