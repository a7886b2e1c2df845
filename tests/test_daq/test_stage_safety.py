"""The stage is made safe whatever happens: runaway jogs are cancelled, alarms are reset.

Real drivers over sim:// against the simulated GRBL; over-travel is measured on the simulator's
physical stage (``rig.world.stage_z_mm``), not on what the controller reports.
"""

from __future__ import annotations

import pytest

from daq.errors import RunawayError
from daq.procedure.fill import run_fill
from daq.procedure.plan import FillPlan
from daq.store import RunStatus


def test_a_corrupted_jog_is_cancelled_within_5_um_of_its_target(sim_rig):
    # What a dropped byte does to '$J=G91 G21 Z-0.030 F6': the controller reads 'Z-0.30'.
    rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    start_um = stage.position_um()
    start_phys_um = rig.world.stage_z_mm * 1000.0
    with pytest.raises(RunawayError, match=r"past the commanded") as info:
        stage._guarded_jog("$J=G91 G21 Z-0.300 F6", 30.0, start_um, start_um - 30.0)
    over_um = (start_phys_um - 30.0) - rig.world.stage_z_mm * 1000.0  # physical, past the target, downwards
    assert 0.0 < over_um <= 5.0, info.value
    assert stage.status().state == "Idle"  # cancelled, not still running towards -300 um


def test_a_wrong_way_jog_is_cancelled(sim_rig):
    rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    stage.move_by_um(-100)
    start_um, start_phys_um = stage.position_um(), rig.world.stage_z_mm * 1000.0
    with pytest.raises(RunawayError, match="the wrong way"):
        stage._guarded_jog("$J=G91 G21 Z0.030 F6", 30.0, start_um, start_um - 30.0)  # the minus sign lost
    assert rig.world.stage_z_mm * 1000.0 - start_phys_um <= 5.0


def test_a_limit_alarm_fails_the_fill_and_the_stage_is_reset_and_homed(sim_rig, store, tmp_path):
    scene = tmp_path / "alarm.toml"
    scene.write_text('name = "alarm"\nextends = "ideal"\n[effects.limit_alarm]\nprobability = 1.0\n')
    rig, bench = sim_rig(str(scene))
    result = run_fill(FillPlan(mass_total_g=60.0, steps=3), bench.devices, store[1], clock=bench.clock,
                      operator=bench.operator)
    assert result.status is RunStatus.FAILED and "ALARM:1" in result.reason, result.reason
    assert any("reset after ALARM:1, homed" in w for w in result.warnings), result.warnings
    assert bench.devices.stage.status().state == "Idle"


@pytest.mark.parametrize("seed", [5, 55])
def test_a_stage_behind_a_line_corrupting_30_percent_of_commands_connects(sim_rig, seed):
    # These seeds of garbled-stepper corrupted '$I' (and '$H') four times in a row: with 3 resends
    # the rig never connected.  Connected, the controller must really be homed and Idle.
    rig, bench = sim_rig("garbled-stepper", seed)
    stage = bench.devices.stage
    assert stage.status().state == "Idle" and bench.devices.identities["stepper"]["version"] == "1.1h"
    assert stage.retry_count[0] >= 4  # the corrupted lines were met, and resent


def _corrupt_one_report(rig, *, state: bytes, at_or_below_mm: float, digit_at: int, digit: bytes, skip: int = 0):
    """Make the stepper's link deliver one status report with one digit of its Z changed.

    The first report in ``state`` with Z at or below ``at_or_below_mm``, after ``skip`` such,
    arrives with the character ``digit_at`` places after Z's decimal point replaced by ``digit``:
    what the real GRBL firmware on a loaded machine printed (a digit turned into ',', into another
    digit), and what a noisy line does to a protocol without a checksum.  Returns the
    (original, corrupted) pairs.
    """
    link, done, seen = rig.links["stepper"], [], [0]
    send = link.send

    def corrupting(data: bytes, delay_s: float = 0.0) -> None:
        if not done and data.startswith(b"<" + state + b"|"):
            head, _, rest = data.partition(b"MPos:")
            x, y, z_rest = rest.split(b",", 2)
            z, sep, tail = z_rest.partition(b"|")
            seen[0] += float(z) <= at_or_below_mm
            if seen[0] > skip:
                i = z.index(b".") + digit_at
                bad = z[:i] + digit + z[i + 1:]
                done.append((z, bad))
                data = head + b"MPos:" + x + b"," + y + b"," + bad + sep + tail
        send(data, delay_s)

    link.send = corrupting
    return done


@pytest.mark.parametrize("digit_at, digit", [(1, b"0"), (1, b"2")], ids=["the-wrong-way", "past-the-target"])
def test_a_jog_is_not_failed_on_one_corrupted_report_that_the_stage_at_rest_contradicts(sim_rig, digit_at, digit):
    # -1.110 mm read as -1.010 (90 um behind the start) or -1.210 (80 um past the target): the guard
    # cancels the jog at once, as for a real runaway; the stage, at rest, is inside its move, so the
    # report was wrong and the move is finished (on today's firmware tests this failed the fill).
    rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    start_um = stage.move_by_um(-100)
    start_phys_um = rig.world.stage_z_mm * 1000.0
    corrupted = _corrupt_one_report(rig, state=b"Jog", at_or_below_mm=(start_um - 10.0) / 1000.0,
                                    digit_at=digit_at, digit=digit)
    retries = stage.retry_count[0]
    assert stage.move_by_um(-30) == start_um - 30.0
    assert corrupted, "no report was corrupted"
    assert abs(rig.world.stage_z_mm * 1000.0 - (start_phys_um - 30.0)) <= 1.0  # physically at the target
    assert stage.retry_count[0] > retries  # the contradicted report is counted as a link fault
    assert stage.status().state == "Idle"


def test_a_corrupted_report_at_the_end_of_a_move_is_not_taken_for_its_position(sim_rig):
    # The position a move returns is recorded as the plate's; one report of it could be one digit off
    # ('-1.130' as '-1.120': a false stall, or a wrong plate position in the record).  The first Idle
    # report at the target ends the polling; the next one is the position read after the dwell.
    rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    start_um = stage.move_by_um(-100)
    corrupted = _corrupt_one_report(rig, state=b"Idle", at_or_below_mm=(start_um - 29.0) / 1000.0,
                                    digit_at=2, digit=b"2", skip=1)
    assert stage.move_by_um(-30) == start_um - 30.0
    assert corrupted == [(b"-1.130", b"-1.120")]


def test_a_corrupted_report_of_the_start_is_not_moved_from(sim_rig):
    # A wrong start would put the whole move (and the runaway guard's bounds) 10 um off.
    rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    start_um = stage.move_by_um(-100)
    corrupted = _corrupt_one_report(rig, state=b"Idle", at_or_below_mm=start_um / 1000.0, digit_at=2, digit=b"1")
    assert stage.move_by_um(-30) == start_um - 30.0
    assert corrupted == [(b"-1.100", b"-1.110")]
