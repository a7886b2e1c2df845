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

from tests.helpers.orphans import dies_with_parent

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(sys.platform != "linux", reason="pseudo-terminals as on the lab PC (Linux)")]


@pytest.fixture
def pty_rig(tmp_path):
    proc = subprocess.Popen(dies_with_parent([sys.executable, "-m", "simulator", "--scene", "ideal", "--seed", "3"]),
                            cwd=tmp_path,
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


def _daq_run(paths, db, *extra):
    return [sys.executable, "-m", "daq", "run", "--balance", paths["balance"], "--stepper", paths["stepper"],
            "--tapper", paths["tapper"], "--home", "--yes", "--mass", "60g", "--taps", "2", "--lower", "30um",
            "--steps", "3", "--db", f"sqlite:///{db}", "--json", *extra]


def test_the_pseudo_terminal_recipe_records_the_masses_sim_records(pty_rig, tmp_path):
    # The documented recipe: daq starts on the empty tube, zeroes it, says "pour now"; the operator
    # pours on the simulator's console.  The masses must be those the same scene and seed give
    # over sim:// (an independent path: simulated clock, in-process ports, SimOperator pours).
    proc, paths = pty_rig
    db = tmp_path / "pty.db"
    daq = subprocess.Popen(_daq_run(paths, db), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           cwd=tmp_path)
    said = []
    for line in daq.stderr:
        said.append(line)
        if "pour 60 g now" in line:
            proc.stdin.write("pour 60g\n")
            proc.stdin.flush()
            break
    out, err = daq.communicate(timeout=120)
    assert daq.returncode == 0, "".join(said) + err
    result = json.loads(out)
    sim = subprocess.run([sys.executable, "-m", "daq", "run", "--sim", "ideal", "--seed", "3", "--mass", "60g",
                          "--taps", "2", "--lower", "30um", "--steps", "3", "--json",
                          "--db", f"sqlite:///{tmp_path / 'sim.db'}"], capture_output=True, text=True, timeout=120)
    reference = json.loads(sim.stdout)
    assert result["status"] == reference["status"] == "completed"
    masses = [s["mass_apparent_g"] for s in result["steps"]]
    assert masses == pytest.approx([s["mass_apparent_g"] for s in reference["steps"]], abs=0.005)
    assert 30.0 < min(masses) and max(masses) < 60.0  # a column's walls carry part of M_t, never all of it
    assert [s["plate_position_um"] for s in result["steps"]] == [-30.0, -60.0, -90.0]
    import sqlite3

    with closing(sqlite3.connect(db)) as conn:
        devices = json.loads(conn.execute("select devices_json from runs").fetchone()[0])
        rig = conn.execute("select name, is_simulated from rigs").fetchone()
    assert devices["urls"]["balance"] == paths["balance"]
    assert devices["stepper"]["version"] == "1.1h" and devices["tapper"]["model"] == "silolab-tapper"
    assert rig == ("bench1", 0)  # a real-rig run: the software cannot tell, and does not pretend to


def test_a_fill_poured_before_daq_started_is_refused_not_zeroed(pty_rig, tmp_path):
    proc, paths = pty_rig
    proc.stdin.write("pour 60g\n")  # the old recipe: poured first, then --yes
    proc.stdin.flush()
    run = subprocess.run(_daq_run(paths, tmp_path / "pty.db"), capture_output=True, text=True, cwd=tmp_path,
                         timeout=120)
    result = json.loads(run.stdout)
    assert run.returncode == 1 and result["status"] == "failed" and result["steps"] == []
    assert "not bare" in result["reason"] and "39.3" in result["reason"]  # the load it saw, in the reason
    failure = [line for line in run.stderr.splitlines() if line.startswith("daq: run")]
    assert len(failure) == 1
