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


def _near_zero(stage) -> float:
    """Bring the stage to -60 um (machine frame), where a lowering has a fast leg no lost byte reverses."""
    assert stage.move_to_um(-60) == -60.0
    return -60.0


def test_a_single_fast_jog_could_not_stop_within_5_um_so_a_move_has_a_final_approach(sim_rig):
    rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    # one poll interval at least (half the tolerance of travel): the bar cannot hold for one jog at F6
    assert TOLERANCE_UM + _stopping_um(FAST_UM_S, 0.5 * TOLERANCE_UM / FAST_UM_S) > 5.0
    start_um = _near_zero(stage)
    sent = _corrupt_jog(stage, -1, "", "")  # records the lines, corrupts none
    assert stage.move_by_um(-30) == start_um - 30.0
    fast, final = sent
    # the fast leg ends the worst case short of -90 (at -82), but 'Z-0.022' loses its minus sign to a
    # jog up, and 'Z-0.082' its 8 to 'Z-0.02', above the start; so do -81 and -80 ('Z-0.01', 'Z-0.00').
    # 'Z-0.079' loses its 7 to 'Z-0.09', its 9 to 'Z-0.07', a 0 to 'Z-0.79' or 'Z-.079': all downwards;
    # its minus sign to 'Z0.079', above machine zero: refused (error:15, soft limits)
    assert fast == "$J=G53 G21 Z-0.079 F6"
    assert final.startswith("$J=G53 G21 Z-0.090 F")
    slow_um_s = float(final.rsplit("F", 1)[1]) * 1000.0 / 60.0
    assert TOLERANCE_UM + _stopping_um(slow_um_s, 0.5 * TOLERANCE_UM / slow_um_s) <= 5.0


def test_a_corrupted_fast_leg_stops_short_of_the_target_and_the_move_completes(sim_rig):
    rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    start_um = _near_zero(stage)
    start_phys_um = rig.world.stage_z_mm * 1000.0
    recovered = stage.link_stats.recovered
    sent = _corrupt_jog(stage, 0, "Z-0.0", "Z-0.")  # 'Z-0.079' read as 'Z-0.79': 790 um at 6 mm/min
    assert stage.move_by_um(-30) == start_um - 30.0  # caught, stopped short, finished by the final approach
    assert len(sent) == 2 and stage.link_stats.recovered >= recovered + 1
    assert abs(rig.world.stage_z_mm * 1000.0 - (start_phys_um - 30.0)) <= 1.0  # the plate is where it should be


def test_a_corrupted_final_approach_is_cancelled_within_5_um_of_its_target(sim_rig):
    rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    _near_zero(stage)
    start_phys_um = rig.world.stage_z_mm * 1000.0
    _corrupt_jog(stage, 1, "Z-0.090", "Z-0.90")  # read as 'Z-0.90': 810 um further down
    with pytest.raises(RunawayError, match=r"past the commanded") as info:
        stage.move_by_um(-30)
    over_um = (start_phys_um - 30.0) - rig.world.stage_z_mm * 1000.0  # physical, past the target, downwards
    assert 0.0 < over_um <= 5.0, info.value
    assert stage.status().state == "Idle"  # cancelled, not still running towards -0.900 mm


def test_a_fast_leg_that_loses_its_minus_sign_is_refused_by_the_soft_limits_and_sent_again(sim_rig):
    rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    start_um = _near_zero(stage)
    start_phys_um = rig.world.stage_z_mm * 1000.0
    sent = _corrupt_jog(stage, 0, "Z-", "Z")  # 'Z0.079': above machine zero, error:15, nothing moved
    assert stage.move_by_um(-30) == start_um - 30.0
    assert sent[:2] == ["$J=G53 G21 Z-0.079 F6"] * 2  # (as sent) refused, then sent again
    assert abs(rig.world.stage_z_mm * 1000.0 - (start_phys_um - 30.0)) <= 1.0


def test_deeper_than_1_mm_a_lowering_is_one_slow_jog_and_a_wrong_way_one_is_stopped_within_5_um(sim_rig, caplog):
    rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    start_um = stage.move_to_um(-1100)
    start_phys_um = rig.world.stage_z_mm * 1000.0
    # every fast leg from -1100 loses its leading 1 to a target near machine zero ('Z-1.122' read as
    # 'Z-.122'): the move is one absolute jog at the approach feed, here losing exactly that byte
    sent = _corrupt_jog(stage, 0, "Z-1.1", "Z-.1")
    with caplog.at_level("WARNING", logger="daq.instruments.stepper.driver"):
        assert stage.move_by_um(-30) == start_um - 30.0  # stopped the wrong way, then finished
    assert len(sent) == 2 and all(line.startswith("$J=G53 G21 Z-1.130 F") for line in sent)  # (as sent)
    feed_um_s = float(sent[0].rsplit("F", 1)[1]) * 1000.0 / 60.0
    assert feed_um_s < FAST_UM_S
    (warning,) = [r.getMessage() for r in caplog.records if "the wrong way" in r.getMessage()]
    rest_um = float(warning.split("stopped at ")[1].split(" um")[0])
    assert 0.0 < rest_um - start_um <= 5.0  # the wrong way, stopped within the bar
    assert abs(rig.world.stage_z_mm * 1000.0 - (start_phys_um - 30.0)) <= 1.0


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


def _count_polls(stage) -> list[int]:
    """Count the status queries ('?') the driver sends from now on (one element, updated in place)."""
    send, count = stage.channel.send_bytes, [0]

    def counting(data: bytes) -> None:
        count[0] += data.count(b"?")
        send(data)

    stage.channel.send_bytes = counting
    return count


def test_a_long_leg_is_polled_as_its_room_needs_and_a_corrupted_one_still_stops_within_5_um(sim_rig):
    rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    start_um = _near_zero(stage)
    polls = _count_polls(stage)
    assert stage.move_to_um(start_um - 200) == start_um - 200  # a fast leg of 191 um at 100 um/s, then 9 um
    # polled every half tolerance of travel (7.5 ms, and a report's 4 ms on the line) the fast leg alone
    # would take 1.9 s / 11.5 ms = 166 polls; with pauses as long as its room allows (<= 0.2 s), far fewer
    assert polls[0] < 60, polls
    start_um, start_phys_um = start_um - 200, rig.world.stage_z_mm * 1000.0
    recovered = stage.link_stats.recovered
    sent = _corrupt_jog(stage, 0, "Z-0.4", "Z-0.")  # the fast leg 'Z-0.451' read as 'Z-0.51': 59 um too far
    assert stage.move_to_um(start_um - 200) == start_um - 200  # caught, stopped short, finished by the approach
    assert len(sent) == 2 and sent[0] == "$J=G53 G21 Z-0.451 F6" and stage.link_stats.recovered >= recovered + 1
    assert abs(rig.world.stage_z_mm * 1000.0 - (start_phys_um - 200.0)) <= 1.0


def test_a_corrupted_report_cannot_lengthen_the_pause_beyond_what_the_report_before_allows(sim_rig):
    from daq.instruments.stepper.driver import _Anchor
    from daq.instruments.stepper.guard import RunawayGuard
    from daq.instruments.stepper.protocol import Status

    _rig, bench = sim_rig("ideal")
    stage = bench.devices.stage
    rule = RunawayGuard(start_um=0.0, target_um=-200.0, tolerance_um=1.5)
    now = stage.clock.monotonic()
    jog = Status("Jog", None, -0.100, "MPos")  # 100 um along: 100 um of room, 1 s at 100 um/s
    # the first report of a jog: dense, whatever room it shows
    pause, anchor = stage._poll_pause(rule, jog, None, now, 100.0, 0.0075)
    assert pause == 0.0075 and anchor is not None and anchor.room_um == pytest.approx(101.5)
    # a report before at -195 um (6.5 um of room, sent 10 ms ago): this one's 100 um cannot be trusted
    before = _Anchor(rule, rule.room_um(-195.0), now - 0.010)
    pause, _ = stage._poll_pause(rule, jog, before, now, 100.0, 0.0075)
    assert pause == pytest.approx(max(0.0075, (6.5 - 100.0 * 0.010) / 100.0))
    # two reports that agree: the pause is the room's, at most the driver's longest (0.2 s)
    agreed = _Anchor(rule, rule.room_um(-98.0), now - 0.010)
    pause, _ = stage._poll_pause(rule, jog, agreed, now, 100.0, 0.0075)
    assert pause == pytest.approx(0.2)
    # a stage at rest, or a lost report: dense, and the next pause starts afresh
    assert stage._poll_pause(rule, Status("Idle", None, -0.1, "MPos"), agreed, now, 100.0, 0.0075) == (0.0075, None)
    assert stage._poll_pause(rule, None, agreed, now, 100.0, 0.0075) == (0.0075, None)
