"""``daq run`` on real serial ports: the simulator serving its devices on pseudo-terminals.

This is the real-rig path end to end (device paths opened by pyserial's POSIX ``Serial``, the
wall clock, ``--home``, ``--yes``), against ``python -m simulator`` in its own process.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from contextlib import closing

import pytest

from tests.helpers.orphans import dies_with_parent

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(sys.platform != "linux", reason="pseudo-terminals as on the lab PC (Linux)")]


@pytest.fixture
def pty_rig(tmp_path):
    proc, paths = _start_simulator(tmp_path, "ideal")
    try:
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


def _start_simulator(tmp_path, scene: str):
    proc = subprocess.Popen(dies_with_parent([sys.executable, "-m", "simulator", "--scene", scene, "--seed", "3"]),
                            cwd=tmp_path, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    for line in proc.stdout:
        if line.startswith("{"):
            return proc, json.loads(line)
    proc.terminate()
    pytest.fail(f"the simulator printed no device paths: {proc.communicate(timeout=30)[1]}")


def _run_pouring(proc, paths, tmp_path, *extra, again_after_s: float | None = None):
    """``daq run`` on the pseudo-terminals; the operator pours when asked, and again ``again_after_s`` later."""
    daq = subprocess.Popen(_daq_run(paths, tmp_path / "pty.db", *extra), stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    said = []
    for line in daq.stderr:
        said.append(line)
        if "pour 60 g now" in line:
            proc.stdin.write("pour 60g\n")
            proc.stdin.flush()
            break
    if again_after_s is not None:
        time.sleep(again_after_s)  # not a timing assertion: when the operator's hand comes back
        proc.stdin.write("pour 60g\n")
        proc.stdin.flush()
    out, err = daq.communicate(timeout=120)
    return daq.returncode, json.loads(out), "".join(said) + err


def test_pouring_twice_on_the_console_fails_the_run(pty_rig, tmp_path):
    # the case, on real serial ports: the operator pours 60 g again mid-fill.  On 'ideal' a step
    # takes about 4.5 s after a 2 s baseline: 10 s lands the second pour in step 1 or 2 of 6, well after
    # the first height (a pour before it would be the fill itself) and before the last
    proc, paths = pty_rig
    code, result, said = _run_pouring(proc, paths, tmp_path, "--steps", "6", again_after_s=10.0)
    assert code == 1 and result["status"] == "failed", said
    assert "the column changed under the fill" in result["reason"]
    assert 1 <= len(result["steps"]) < 6  # the steps before the second pour are kept


def test_a_drifting_balance_on_the_pty_rig_completes_with_the_drift_named(tmp_path):
    scene = tmp_path / "drifting.toml"
    scene.write_text('extends = "ideal"\n[effects.drift]\nrate_g_per_h = 25.0\nwalk_g_per_sqrt_h = 0.0\n',
                     encoding="utf-8")
    proc, paths = _start_simulator(tmp_path, str(scene))
    try:
        code, result, said = _run_pouring(proc, paths, tmp_path, "--steps", "2", "--relax-timeout", "4s")
    finally:
        proc.terminate()
        proc.communicate(timeout=30)
    assert code == 0 and result["status"] == "completed", said
    # 25 g/h moves 0.014 g per 2 s window, above the 0.01 g criterion, yet only 3.5 mg per 0.5 s
    # stability window (a faster drift leaves the balance never stable, and the bare plate unzeroed)
    assert not any(s["relaxed"] for s in result["steps"])
    [warning] = [w for w in result["warnings"] if "balance drift" in w]
    assert "step(s) 0, 1" in warning  # a drift takes two timed-out steps
    # the scene's 25 g/h, measured over 2 s of wall-clock readings per step, to 1 mg
    assert float(warning.split("drift ")[1].split(" g/h")[0]) == pytest.approx(25.0, rel=0.15)
