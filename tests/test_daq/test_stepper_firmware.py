"""daq's stepper driver against the real GRBL 1.1h firmware (not ours) on a pseudo-terminal.

Skipped, saying why, unless SILOLAB_GRBL_FIRMWARE names a folder holding the firmware's
Linux build and its pty bridge (``tests/helpers/grbl_firmware.py``).  The firmware is
configured as the simulated stage is (soft limits on, 3200 steps/mm, 60 mm/min, 5 mm/s2,
20 mm of Z travel); it cannot home, so it is unlocked (``$X``) at MPos 0, the top of its travel:
every lowering is inside the soft limits, and a return that overshoots 0 by a rounding error
is beyond them.
"""

from __future__ import annotations

import time

import pytest

from daq.errors import DeviceAlarm
from daq.instruments.stepper import protocol as grbl
from daq.procedure.clock import WallClock
from daq.procedure.fill import run_fill
from daq.procedure.plan import FillPlan, RelaxCriterion
from daq.rig.bench import open_bench
from daq.rig.operators import SimOperator
from daq.store import RunStatus
from tests.helpers.grbl_firmware import explain, restart, start_firmware


@pytest.fixture
def firmware(tmp_path_factory):
    """The real firmware's pty, configured as the simulated stage (a fresh bridge per test)."""
    yield from start_firmware(tmp_path_factory.mktemp("grbl-fw"))


# A fill voided by the firmware build itself (grbl-sim stops stepping mid-jog: a race of its simulated
# interrupts, reported by the driver as "stopped stepping", see explain()) is run again on a freshly
# restarted firmware (restarted here: the driver's own reopen can go unseen by the bridge); any other
# failure, and every wrong answer, fails at once.
FILL_ATTEMPTS = 4


def _fill_15_steps(firmware: str, db_path):
    """One 15-step fill on the firmware (reopening its pty restarts it); the result and the final report."""
    import simulator
    from daq.store import make_engine
    from daq.store.writer import RunWriter

    rig = simulator.open_rig("fw-fill", scene="ideal", seed=0, realtime=True)  # balance and tapper: simulated
    try:
        urls = {"balance": rig.urls["balance"], "tapper": rig.urls["tapper"], "stepper": firmware}
        bench = open_bench(urls, rig_name="fw", clock=WallClock(), operator=SimOperator(rig), unlock=True)
        devices = bench.devices
        try:
            assert devices.identities["stepper"]["settings"]["$20"] == "1"  # soft limits on
            assert devices.home_um == 0.0
            plan = FillPlan(mass_total_g=60.0, taps_per_step=1, lower_um=30, steps=15, density_plateau_g_cm3=0.0,
                            relax=RelaxCriterion(window_s=0.2, sample_period_s=0.05, timeout_s=2.0, min_wait_s=0.0))
            writer = RunWriter(make_engine(f"sqlite:///{db_path}"), heartbeat_interval_s=0)
            result = run_fill(plan, devices, writer, clock=bench.clock, operator=bench.operator)
            status = devices.stage.status() if result.status is RunStatus.COMPLETED else None
            return result, status
        finally:
            devices.close()
    finally:
        simulator.close_rig("fw-fill")


def test_a_15_step_fill_under_the_real_firmware_returns_to_its_start(firmware, tmp_path):
    stalls = []
    for attempt in range(FILL_ATTEMPTS):
        if attempt:
            restart(firmware)
        result, status = _fill_15_steps(firmware, tmp_path / f"fw{attempt}.db")
        if result.status is RunStatus.FAILED and "stopped stepping" in (result.reason or ""):
            stalls.append(explain(result.reason))
            print(f"fill {attempt + 1} voided by the firmware build, run again: {stalls[-1]}")  # (pytest -rP)
            continue
        break
    else:
        pytest.fail(f"the firmware build stalled in all {FILL_ATTEMPTS} fills: " + " | ".join(stalls))
    assert result.status is RunStatus.COMPLETED, explain(result.reason)
    assert [s.plate_position_um for s in result.steps] == [-30.0 * (k + 1) for k in range(15)]
    # the firmware's own report, after the fill
    assert status is not None and status.state == "Idle" and abs(status.z_mm) < 0.0005, status


def test_after_a_soft_limit_alarm_the_stage_is_reset_and_unlocked(firmware):
    # daq never sends G1; a third-party client might. GRBL then alarms (ALARM:2), says
    # "[MSG:Reset to continue]" and answers no '?' until a soft reset.
    from daq.instruments.stepper.driver import GrblStepper

    stage = GrblStepper.open(firmware, clock=WallClock())
    try:
        stage.connect(unlock=True)
        stage.channel.send_bytes(grbl.encode_line("G91 G1 Z5 F60"))  # 5 mm up from the top of travel
        with pytest.raises(DeviceAlarm, match="ALARM:2"):
            stage._command_once("G4 P0", timeout_s=3.0)  # whatever is read next: the alarm
        assert stage.needs_homing()
        done = stage.make_safe(unlock=True)
        assert "reset after ALARM:2" in done and "unlocked" in done, done
        status = stage.status()
        assert status.state == "Idle" and status.z_mm == 0.0
        assert stage.move_by_um(-30) == -30.0  # usable again
    finally:
        stage.close()


# the bridge restarts grbl-sim when the port is opened; on a loaded machine its banner takes seconds
BOOT_S = 30.0


def _write_setting(path: str, line: bytes) -> None:
    from tests.helpers.grbl_firmware import await_close, open_port, read_until

    with open_port(path) as port:
        port.write(line + b"\n")
        assert b"ok" in read_until(port, b"ok\r\n", 5.0)
    await_close(path)  # the driver's open, next, is then a restart (a reopen at once can go unseen)


def test_a_firmware_reporting_inches_is_refused_in_one_line_before_anything_moves(firmware):
    from daq.errors import DeviceError
    from daq.instruments.stepper.driver import GrblStepper

    _write_setting(firmware, b"$13=1")  # kept in the bridge's EEPROM file, as on the board
    stage = GrblStepper.open(firmware, clock=WallClock())
    try:
        with pytest.raises(DeviceError) as info:
            stage.connect(unlock=True, welcome_timeout_s=BOOT_S)
        text = str(info.value)
        assert "$13=1" in text and "inches" in text and "\n" not in text, text
        status = stage.status()  # still locked where it booted: nothing was unlocked or moved
        assert status.state == "Alarm" and status.z_mm == 0.0
    finally:
        stage.close()


def _corrupting(stage, which: set[int], old: bytes, new: bytes) -> list[bytes]:
    """Jog lines numbered in ``which`` reach the firmware with ``old`` read as ``new`` (a lost byte)."""
    send, sent = stage.channel.send_bytes, []

    def corrupt(data: bytes) -> None:
        if data.startswith(b"$J="):
            if len(sent) in which and old in data:
                data = data.replace(old, new, 1)
            sent.append(data)
        send(data)

    stage.channel.send_bytes = corrupt
    return sent


@pytest.mark.slow
def test_on_the_firmware_a_corrupted_lowering_stops_within_5_um_or_short_of_its_target(firmware):
    # every third jog line loses a byte: a fast leg 'Z-0.021' read as 'Z-0.21' is stopped short and
    # finished; a final approach 'Z-0.xx0' read as 'Z-0.x0' runs on and is cancelled within the bar
    from daq.errors import RunawayError
    from daq.instruments.stepper.driver import GrblStepper

    stage = GrblStepper.open(firmware, clock=WallClock())
    try:
        stage.connect(unlock=True, welcome_timeout_s=BOOT_S)
        sent = _corrupting(stage, {0, 3, 6}, b"Z-0.0", b"Z-0.")
        target_um, over_um = 0.0, []
        for _ in range(3):
            target_um -= 30.0
            try:
                stage.move_by_um(-30)
            except RunawayError as exc:
                print(exc)
            for _ in range(600):  # grbl-sim on a loaded machine runs slower than the board: wait for rest
                if stage.status().state == "Idle":
                    break
                time.sleep(0.1)
            rest_um = stage.position_um()  # the firmware's own step count, at rest
            over_um.append(target_um - rest_um)  # > 0: past the target (downwards)
            target_um = rest_um
        assert len(sent) >= 4
        assert all(o <= 5.0 for o in over_um), (over_um, sent)
    finally:
        stage.close()
