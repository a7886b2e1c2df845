"""A fill that leaves the plate away from its start records where, and the next ``daq run`` on that
rig waits for ``--plate-checked``.

Real drivers over sim://; where the plate is comes from the simulator's physical stage
(``rig.world.stage_z_mm``), not from what the controller reported to the driver.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import asdict

import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session

from daq.cli import main
from daq.procedure.fill import StopToken, run_fill
from daq.procedure.plan import FillPlan
from daq.store import Run, RunEvent, RunStatus, make_engine
from daq.store.plate import PLATE_CHECKED, PLATE_NOT_RETURNED
from daq.store.plate_query import unchecked_plate
from daq.store.rawlog import RawLog
from daq.store.rebuild import read_journal, rebuild
from daq.store.writer import RunWriter

CLI_RUN = ["run", "--sim", "ideal", "--taps", "1", "--lower", "30um", "--steps", "2", "--no-raw-log"]


def _events(engine, run_id: int, kind: str) -> list[dict]:
    with Session(engine) as s:
        return [json.loads(d) for d in s.scalars(select(RunEvent.detail).where(RunEvent.run_id == run_id,
                                                                               RunEvent.kind == kind))]


def _physical_offset_um(rig, start_phys_um: float) -> float:
    return rig.world.stage_z_mm * 1000.0 - start_phys_um


def test_an_aborted_fill_records_the_plate_and_daq_run_waits_for_plate_checked(sim_rig, store, capsys):
    engine, writer, url = store
    rig, bench = sim_rig("ideal")
    bench.devices.rig_name = "sim-ideal"  # the name `daq run --sim ideal` stores its runs under
    start_phys_um = rig.world.stage_z_mm * 1000.0
    token = StopToken()
    result = run_fill(FillPlan(mass_total_g=60.0, steps=5), bench.devices, writer, clock=bench.clock,
                      operator=bench.operator, stop=token,
                      progress=lambda p: p.phase == "step" and p.step_index == 1 and token.request("stop"))
    assert result.status is RunStatus.ABORTED
    [record] = _events(engine, result.run_id, PLATE_NOT_RETURNED)
    assert record["offset_um"] == pytest.approx(_physical_offset_um(rig, start_phys_um), abs=1.5)
    assert record["offset_um"] == pytest.approx(-60.0, abs=1.5) and record["stopped"] is True
    assert record["position_um"] == pytest.approx(record["start_um"] + record["offset_um"], abs=1e-6)

    code = main([*CLI_RUN, "--db", url])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and err.count("\n") == 1
    assert f"run {result.run_id} " in err and "-60.000 um from its start" in err and "--plate-checked" in err
    code = main([*CLI_RUN, "--db", url, "--json"])
    refused = json.loads(capsys.readouterr().out)  # exactly one object
    assert code == 2 and refused["status"] == "refused" and refused["run_id"] is None
    assert refused["plate_left"] == {"run_id": result.run_id, **record}

    code = main([*CLI_RUN, "--db", url, "--json", "--plate-checked"])
    done = json.loads(capsys.readouterr().out)
    assert code == 0 and done["status"] == "completed" and done["plate_left"] is None
    [ack] = _events(engine, done["run_id"], PLATE_CHECKED)
    assert ack["run_id"] == result.run_id and ack["offset_um"] == record["offset_um"]
    assert unchecked_plate(engine, "sim-ideal") is None  # the completed run ended at its start
    assert main([*CLI_RUN, "--db", url, "--quiet"]) == 0  # no flag needed any more
    assert unchecked_plate(engine, "another-rig") is None


def test_a_second_ctrl_c_as_the_plate_starts_back_records_where_it_stayed(sim_rig, store):
    engine, writer, _ = store
    rig, bench = sim_rig("ideal")
    start_phys_um = rig.world.stage_z_mm * 1000.0

    def ctrl_c_on_the_way_home(p):  # type: ignore[no-untyped-def]
        if p.phase == "home" and p.step_index == -1 and p.plate_position_um < 0:
            raise KeyboardInterrupt

    result = run_fill(FillPlan(mass_total_g=60.0, steps=3), bench.devices, writer, clock=bench.clock,
                      operator=bench.operator, progress=ctrl_c_on_the_way_home)
    assert result.status is RunStatus.ABORTED and "stopped immediately" in result.reason
    [record] = _events(engine, result.run_id, PLATE_NOT_RETURNED)
    assert record["offset_um"] == pytest.approx(_physical_offset_um(rig, start_phys_um), abs=1.5)
    assert record["offset_um"] == pytest.approx(-90.0, abs=1.5)
    found = unchecked_plate(engine, bench.devices.rig_name)
    assert found is not None and found.run_id == result.run_id


class _CtrlCAfterTheCancelByte:
    """A raw log whose write of the jog-cancel byte is cut by a second Ctrl-C (the byte is already out)."""

    def __init__(self, path) -> None:  # type: ignore[no-untyped-def]
        self.log, self.armed = RawLog(path), False

    def __call__(self, device, direction, data):  # type: ignore[no-untyped-def]
        self.log(device, direction, data)
        if self.armed and device == "stepper" and data == b"\x85":
            self.armed = False
            raise KeyboardInterrupt


def test_a_stop_cut_short_by_a_second_ctrl_c_records_the_plate_as_not_seen_stopped(tmp_path, store):
    simulator = pytest.importorskip("simulator")
    from daq.rig.bench import open_sim_bench

    engine = store[0]
    rig = simulator.open_rig("plate-cut-short", scene="ideal", seed=0)
    hook = _CtrlCAfterTheCancelByte(tmp_path / "raw.jsonl")
    bench = open_sim_bench(rig, traffic=hook)
    try:
        token = StopToken()

        def stop_after_step_0(p):  # type: ignore[no-untyped-def]
            if p.phase == "step" and p.step_index == 0:
                token.request("stop")
                hook.armed = True

        writer = RunWriter(engine, heartbeat_interval_s=0, journal=hook.log)
        result = run_fill(FillPlan(mass_total_g=60.0, steps=3), bench.devices, writer, clock=bench.clock,
                          operator=bench.operator, stop=token, progress=stop_after_step_0)
    finally:
        bench.devices.close()
        simulator.close_rig("plate-cut-short")
        hook.log.close()
    assert result.status is RunStatus.ABORTED and "while making the rig safe" in result.reason
    [record] = _events(engine, result.run_id, PLATE_NOT_RETURNED)
    assert record["stopped"] is False and record["offset_um"] == pytest.approx(-30.0, abs=1.5)
    assert any("not seen stopped" in w for w in result.warnings), result.warnings

    # the raw log carries the record too: a store rebuilt from it (`daq recover`) still refuses the rig
    rebuilt = make_engine(f"sqlite:///{tmp_path / 'rebuilt.db'}")
    [done] = rebuild(rebuilt, read_journal(tmp_path / "raw.jsonl"))
    assert _events(rebuilt, done.run_id, PLATE_NOT_RETURNED) == [record]
    assert unchecked_plate(rebuilt, bench.devices.rig_name).run_id == done.run_id

    # the store lost the final commit (status and record; the run then reads interrupted): recover restores both
    with rebuilt.begin() as conn:
        conn.exec_driver_sql("DELETE FROM run_events WHERE run_id = ? AND kind != 'status'", (done.run_id,))
        conn.exec_driver_sql("DELETE FROM run_events WHERE run_id = ? AND detail NOT LIKE 'running%'",
                             (done.run_id,))
        conn.exec_driver_sql("UPDATE runs SET status = 'interrupted' WHERE id = ?", (done.run_id,))
    cut_off = unchecked_plate(rebuilt, bench.devices.rig_name)  # still refused, from the last step's position
    assert cut_off.writer_gone is not None and cut_off.plate.stopped is False
    assert cut_off.plate.offset_um == pytest.approx(record["offset_um"], abs=1.5)
    [again] = rebuild(rebuilt, read_journal(tmp_path / "raw.jsonl"))
    assert again.filled and again.status == "aborted"
    assert _events(rebuilt, done.run_id, PLATE_NOT_RETURNED) == [record]
    restored = unchecked_plate(rebuilt, bench.devices.rig_name)
    assert restored.writer_gone is None and asdict(restored.plate) == record


@pytest.mark.slow  # a daq run in its own process, killed
def test_a_run_killed_mid_fill_leaves_a_record_from_its_last_step_and_the_next_run_waits(tmp_path, capsys):
    # kill -9 records nothing at the end of the fill: the store's last step says where the plate was
    db = tmp_path / "runs.db"
    url = f"sqlite:///{db}"
    proc = subprocess.Popen([sys.executable, "-m", "daq", "run", "--sim", "ideal", "--taps", "1", "--lower", "30um",
                             "--steps", "400", "--max-travel", "20mm", "--no-raw-log", "--quiet", "--db", url],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 240  # a guard against a hung writer, not a speed assertion
        while time.monotonic() < deadline and proc.poll() is None and _committed_steps(db) < 2:
            time.sleep(0.1)
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
        if proc.stderr:
            proc.stderr.close()
    with sqlite3.connect(db) as conn:  # read independently of daq.store
        (run_id, status, config), = conn.execute("SELECT id, status, config_json FROM runs").fetchall()
        (last_offset_um,), = conn.execute("SELECT plate_position_um FROM steps WHERE run_id = ? "
                                          "ORDER BY step_index DESC LIMIT 1", (run_id,)).fetchall()
    assert status == "running" and last_offset_um <= -30.0 + 1.5  # killed with the plate lowered
    start_um = json.loads(config)["stage_home_um"]

    code = main([*CLI_RUN, "--db", url, "--json"])
    refused = json.loads(capsys.readouterr().out)
    assert code == 2 and refused["status"] == "refused"
    assert f"writer pid {proc.pid}" in refused["reason"] and "is gone" in refused["reason"]
    assert refused["plate_left"] == {"run_id": run_id, "position_um": pytest.approx(start_um + last_offset_um),
                                     "offset_um": pytest.approx(last_offset_um), "start_um": start_um,
                                     "stopped": False}
    code = main([*CLI_RUN, "--db", url, "--json", "--plate-checked"])
    done = json.loads(capsys.readouterr().out)
    assert code == 0 and done["status"] == "completed"
    engine = make_engine(url)
    [ack] = _events(engine, done["run_id"], PLATE_CHECKED)
    assert ack["run_id"] == run_id and ack["offset_um"] == pytest.approx(last_offset_um)
    with Session(engine) as s:  # the killed run was marked interrupted once the rig was connected
        assert s.get(Run, run_id).status == RunStatus.INTERRUPTED.value
    assert unchecked_plate(engine, "sim-ideal") is None
    engine.dispose()


def _committed_steps(db) -> int:
    try:
        with sqlite3.connect(db, timeout=10) as conn:
            return conn.execute("SELECT count(*) FROM steps").fetchone()[0]
    except sqlite3.OperationalError:
        return 0  # not created yet
