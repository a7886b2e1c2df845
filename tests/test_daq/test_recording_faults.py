"""Nothing about recording may stop the rig being made safe, and every fault path ends with a status.

A full disk is /dev/full (every write fails with ENOSPC), under the real raw-log writer; the rig is
the simulated one through the real drivers (sim://).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from daq.procedure.fill import StopToken, run_fill
from daq.procedure.plan import FillPlan
from daq.rig.bench import open_sim_bench
from daq.store import Run, RunStatus
from daq.store.rawlog import RawLog
from daq.store.writer import RunWriter

FULL = Path("/dev/full")
pytestmark = pytest.mark.skipif(not FULL.exists(), reason="needs /dev/full (a disk that is always full)")


class _DiskFillsAtFirstJog:
    """The raw log on a good disk until the first jog line is sent, then on a full one."""

    def __init__(self, good: Path) -> None:
        self.log, self.full = RawLog(good), False

    def __call__(self, device, direction, data):
        if not self.full and device == "stepper" and data.startswith(b"$J"):
            self.log(device, direction, data)
            self.log.close()
            self.log, self.full = RawLog(FULL), True
        self.log(device, direction, data)


def test_a_raw_log_that_fills_up_mid_move_fails_the_run_and_the_stage_is_left_idle(tmp_path, store):
    simulator = pytest.importorskip("simulator")
    rig = simulator.open_rig("full-disk", scene="ideal", seed=0)
    hook = _DiskFillsAtFirstJog(tmp_path / "raw.jsonl")
    bench = open_sim_bench(rig, traffic=hook)
    try:
        result = run_fill(FillPlan(mass_total_g=60.0, steps=3), bench.devices, store[1], clock=bench.clock,
                          operator=bench.operator)
        assert result.status is RunStatus.FAILED
        assert result.reason == f"raw log: no space left on {FULL}", result.reason  # what failed, and where
        status = bench.devices.stage.status()  # the bytes after the failure still went out: it answers
        assert status.state == "Idle"
        assert any("plate left at" in w for w in result.warnings), result.warnings
        logged = [json.loads(line) for line in (tmp_path / "raw.jsonl").read_text().splitlines()]
        assert any(r["data"].startswith("$J") for r in logged)  # logged up to the moment the disk filled
    finally:
        bench.devices.close()
        simulator.close_rig("full-disk")
        hook.log.close()  # the file was closed when its write failed: what it held unwritten is dropped then
        assert hook.log.failure == f"raw log: no space left on {FULL}"


def test_a_store_that_fails_mid_run_ends_it_failed_not_with_a_traceback(sim_rig, store):
    engine = store[0]
    _, bench = sim_rig("ideal")

    class FullDatabase(RunWriter):  # the real writer; its disk fills when the first step is committed
        def add_step(self, step):
            raise OperationalError("INSERT INTO steps", {}, OSError(28, "database or disk is full"))

    result = run_fill(FillPlan(mass_total_g=60.0, steps=3), bench.devices, FullDatabase(engine, heartbeat_interval_s=0),
                      clock=bench.clock, operator=bench.operator)
    assert result.status is RunStatus.FAILED and "run store failed" in result.reason, result.reason
    assert bench.devices.stage.status().state == "Idle"


def test_a_stopped_or_interrupted_fill_records_where_it_left_the_plate(sim_rig, store):
    _, bench = sim_rig("ideal")
    home_um = bench.devices.home_um
    token = StopToken()
    result = run_fill(FillPlan(mass_total_g=60.0, steps=5), bench.devices, store[1], clock=bench.clock,
                      operator=bench.operator, stop=token,
                      progress=lambda p: p.phase == "step" and p.step_index == 1 and token.request("stop"))
    assert result.status is RunStatus.ABORTED
    assert any(f"plate left at {home_um - 60.0:.3f} um" in w for w in result.warnings), result.warnings

    def second_ctrl_c(p):
        if p.phase == "step" and p.step_index == 2:
            raise KeyboardInterrupt

    result = run_fill(FillPlan(mass_total_g=60.0, steps=5), bench.devices, store[1], clock=bench.clock,
                      operator=bench.operator, progress=second_ctrl_c)  # starts by bringing the plate home
    assert result.status is RunStatus.ABORTED
    assert any(f"plate left at {home_um - 90.0:.3f} um" in w for w in result.warnings), result.warnings
    with Session(store[0]) as s:  # and the stored reason says so too
        assert f"plate left at {home_um - 90.0:.3f} um" in s.get(Run, result.run_id).status_reason


def _daq_json(*args: str) -> tuple[int, str]:
    run = subprocess.run([sys.executable, "-m", "daq", "run", "--json", *args], capture_output=True, text=True,
                         timeout=120)
    assert "Traceback" not in run.stderr, run.stderr
    return run.returncode, run.stdout


@pytest.mark.slow  # two daq processes
def test_json_prints_one_object_when_the_connect_is_refused_or_the_disk_is_full(tmp_path):
    db = f"sqlite:///{tmp_path / 'j.db'}"
    code, out = _daq_json("--balance", str(tmp_path / "no-such-port"), "--stepper", "/dev/null", "--tapper",
                          "/dev/null", "--mass", "60g", "--yes", "--taps", "2", "--lower", "30um", "--db", db)
    [line] = out.splitlines()
    result = json.loads(line)
    assert code == 1 and result["status"] == "failed" and "no-such-port" in result["reason"]
    code, out = _daq_json("--sim", "ideal", "--taps", "2", "--lower", "30um", "--db", db, "--raw-log", "/dev/full")
    [line] = out.splitlines()
    result = json.loads(line)
    assert code == 2 and result["status"] == "refused" and "/dev/full" in result["reason"]
