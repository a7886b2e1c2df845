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


def _corrupt_jog(stage, which: int, old: str, new: str) -> list[str]:
    """Make the ``which``-th jog line (0 = first) arrive with ``old`` read as ``new``.

    What a byte lost on the way does (GRBL has no checksum): ``Z-0.021`` read as ``Z-0.21``.
    Returns the jog lines as sent, for the test to check which legs there were.
    """
    send, sent = stage.channel.send_bytes, []

    def corrupting(data: bytes) -> None:
        if data.startswith(b"$J="):
            sent.append(data.decode().strip())
            if len(sent) - 1 == which:
                assert old.encode() in data, (old, data)
                data = data.replace(old.encode(), new.encode(), 1)
        send(data)

    stage.channel.send_bytes = corrupting
    return sent


# the ideal scene's stage: 3200 steps/mm ($102), 5 mm/s^2 ($122); lowering feed 6 mm/min (100 um/s)
TOLERANCE_UM = 1.0 + 0.5  # the larger of a step (0.31 um) and the 1 um print resolution, + 0.5
FAST_UM_S, ACCEL_UM_S2 = 100.0, 5000.0


def _stopping_um(speed_um_s: float, interval_s: float) -> float:
    # closed form, written here: one report interval, GRBL's 5 prepared segments of 10 ms, v^2 / 2a
    return speed_um_s * (interval_s + 0.05) + speed_um_s ** 2 / (2.0 * ACCEL_UM_S2)


def test_a_single_fast_jog_could_not_stop_within_5_um_so_a_move_has_a_final_approach(sim_rig):
    rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    # one poll interval at least (half the tolerance of travel): the bar cannot hold for one jog at F6
    assert TOLERANCE_UM + _stopping_um(FAST_UM_S, 0.5 * TOLERANCE_UM / FAST_UM_S) > 5.0
    sent = _corrupt_jog(stage, -1, "", "")  # records the lines, corrupts none
    start_um = stage.position_um()
    assert stage.move_by_um(-30) == start_um - 30.0
    fast, final = sent
    assert fast.startswith("$J=G91 G21 Z-0.0") and fast.endswith(" F6")
    assert final.startswith(f"$J=G53 G21 Z{(start_um - 30.0) / 1000.0:.3f} F")
    slow_um_s = float(final.rsplit("F", 1)[1]) * 1000.0 / 60.0
    assert TOLERANCE_UM + _stopping_um(slow_um_s, 0.5 * TOLERANCE_UM / slow_um_s) <= 5.0


def test_a_corrupted_fast_leg_stops_short_of_the_target_and_the_move_completes(sim_rig):
    rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    start_um, start_phys_um = stage.position_um(), rig.world.stage_z_mm * 1000.0
    sent = _corrupt_jog(stage, 0, "Z-0.0", "Z-0.")  # 'Z-0.021' read as 'Z-0.21': 210 um at 6 mm/min
    assert stage.move_by_um(-30) == start_um - 30.0  # caught, stopped short, finished by the final approach
    assert len(sent) == 2 and stage.link_stats.recovered >= 1
    assert abs(rig.world.stage_z_mm * 1000.0 - (start_phys_um - 30.0)) <= 1.0  # the plate is where it should be


def test_a_corrupted_final_approach_is_cancelled_within_5_um_of_its_target(sim_rig):
    rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    start_um = stage.position_um()
    start_phys_um = rig.world.stage_z_mm * 1000.0
    target = f"Z{(start_um - 30.0) / 1000.0:.3f}"  # Z-1.030 after homing
    _corrupt_jog(stage, 1, target, target.replace(".0", ".", 1))  # read as 'Z-1.30': 270 um further down
    with pytest.raises(RunawayError, match=r"past the commanded") as info:
        stage.move_by_um(-30)
    over_um = (start_phys_um - 30.0) - rig.world.stage_z_mm * 1000.0  # physical, past the target, downwards
    assert 0.0 < over_um <= 5.0, info.value
    assert stage.status().state == "Idle"  # cancelled, not still running towards -1.300 mm


def test_a_wrong_way_fast_leg_is_cancelled_within_its_stopping_distance(sim_rig):
    rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    stage.move_by_um(-100)
    start_phys_um = rig.world.stage_z_mm * 1000.0
    _corrupt_jog(stage, 0, "Z-", "Z")  # the minus sign lost: the fast leg goes up at 6 mm/min
    with pytest.raises(RunawayError, match="the wrong way"):
        stage.move_by_um(-30)
    # no final approach can help here: bounded by the tolerance and the stopping distance at full speed
    # (one poll interval of 7.5 ms plus the simulated link's few ms)
    assert rig.world.stage_z_mm * 1000.0 - start_phys_um <= TOLERANCE_UM + _stopping_um(FAST_UM_S, 0.0075 + 0.01)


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
    assert stage.link_stats.recovered >= 4  # the corrupted lines were met, and resent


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
    retries = stage.link_stats.recovered
    assert stage.move_by_um(-30) == start_um - 30.0
    assert corrupted, "no report was corrupted"
    assert abs(rig.world.stage_z_mm * 1000.0 - (start_phys_um - 30.0)) <= 1.0  # physically at the target
    assert stage.link_stats.recovered > retries  # the contradicted report is counted as a link fault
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
