"""The simulated GRBL reproduces answers recorded from the real GRBL 1.1h firmware.

The expected lines below were recorded by driving the real firmware (grbl-sim build, see
docs/protocols/simulator-vs-firmware.md) with the same bytes; test_vs_firmware.py re-checks them
against the firmware itself when it is available. These run everywhere, on the simulated
clock, in milliseconds.
"""

from __future__ import annotations

import numpy as np
import pytest

from .harness import exchange, new_rig, read_line, ready

BANNER = ["", "Grbl 1.1h ['$' for help]"]
LOCKED = "[MSG:'$H'|'$X' to unlock]"


def unlocked():
    rig = new_rig("ideal")
    stepper = ready(rig, "stepper")
    assert exchange(rig, stepper, b"$X\n", 2) == ["[MSG:Caution: Unlocked]", "ok"]
    return rig, stepper


def silent(rig, link, seconds: float) -> bool:
    return read_line(rig, link, timeout_s=seconds) is None


@pytest.mark.parametrize("line, reply", [
    (b"$Q", "error:2"), (b"5", "error:1"), (b"G", "error:2"), (b"G41", "error:20"),
    (b"G1 G0 Z-0.01", "error:24"), (b"G1 Z-0.01 Z-0.02 F6", "error:25"), (b"G4", "error:28"),
    (b"G1 Z-0.01 F-5", "error:4"), (b"G91 G1 Z-0.01", "error:22"), (b"G1.5", "error:23"), (b"M3.5", "error:23"),
    (b"G256", "error:23"), (b"G-1", "error:20"), (b"T256", "error:38"), (b"N10000001", "error:27"),
    (b"N10000000 G4 P0", "ok"), (b"G4 G4 P0", "error:21"), (b"Z1-2", "error:1"), (b"G80 Z-1", "error:31"),
    (b"\x7f", "error:1"), (b"G1 Z-1 R5 F10", "error:36"), (b"G2 Z-1 F10", "error:20"),  # firmware: 32 (arcs)
    (b"$J=G91 Z-0.030", "error:22"), (b"$J=G91 G1 Z-0.030 F6", "error:16"), (b"$JG91 Z-0.030 F6", "error:3"),
    (b"$J=G91 Z-0.01 F6 S10", "error:36"), (b"$J=G91 G21 Z-0.030 F0", "error:22"),
    (b"$=1", "error:2"), (b"$1=", "error:2"), (b"$1=-1", "error:4"),
    (b"$99=1", "error:3"), (b"$103=1", "error:3"), (b"$0=2", "error:6"), (b"$102=1000000", "ok"),
    (b"$102=0", "ok"), (b"$SLPX", "error:3"), (b"$RST=x", "error:3"), (b"$XX", "error:3"), (b"X" * 85, "error:11"),
])
def test_error_codes_as_the_firmware(line, reply) -> None:
    rig, stepper = unlocked()
    assert exchange(rig, stepper, line + b"\n") == [reply]


def test_settings_are_stored_as_the_firmware_stores_them() -> None:
    rig, stepper = unlocked()
    for line in (b"$1.5=3", b"$20=7", b"$10=259"):  # $1 via truncation; a switch; a byte mask
        assert exchange(rig, stepper, line + b"\n") == ["ok"]
    listing = exchange(rig, stepper, b"$$\n", 35)
    assert {"$1=3", "$20=1", "$10=3", "$30=1000", "$31=0", "$102=3200.000"} <= set(listing)
    assert listing[-1] == "ok"


def test_relative_jogs_summing_to_zero_end_above_zero_and_the_last_is_refused() -> None:
    # the parser adds float32: an independent float32 sum says where the last jog would end
    total = np.float32(0.0)
    for step in ["-0.030"] * 15 + ["0.200", "0.200", "0.050"]:
        total = np.float32(total + np.float32(float(step)))
    assert total > 0.0  # a few 1e-9 mm above the soft limit at 0

    rig, stepper = unlocked()
    for _ in range(15):
        assert exchange(rig, stepper, b"$J=G91 G21 Z-0.030 F6\n") == ["ok"]
        rig.clock.sleep(0.5)
    assert exchange(rig, stepper, b"$J=G91 G21 Z0.200 F60\n") == ["ok"]
    assert exchange(rig, stepper, b"$J=G91 G21 Z0.200 F60\n") == ["ok"]
    assert exchange(rig, stepper, b"$J=G91 G21 Z0.050 F60\n") == ["error:15"]
    rig.clock.sleep(1.0)
    assert exchange(rig, stepper, b"?")[0].startswith("<Idle|MPos:0.000,0.000,-0.050|")
    # an absolute machine-coordinate jog gets back to 0 exactly
    assert exchange(rig, stepper, b"$J=G53 Z0 F60\n") == ["ok"]
    rig.clock.sleep(1.0)
    assert exchange(rig, stepper, b"?")[0].startswith("<Idle|MPos:0.000,0.000,0.000|")


def test_a_g1_beyond_the_soft_limit_is_a_critical_alarm_silent_until_reset() -> None:
    rig, stepper = unlocked()
    assert exchange(rig, stepper, b"G91 G1 Z5 F60\n") == ["ALARM:2"]
    assert silent(rig, stepper, 0.4)  # the firmware pauses 500 ms after every ALARM line
    assert read_line(rig, stepper, timeout_s=0.2) == b"[MSG:Reset to continue]\r\n"
    stepper.host_write(b"?$X\n?")
    assert silent(rig, stepper, 3.0)  # not even a status report
    assert exchange(rig, stepper, b"\x18", 4) == ["ok", *BANNER, LOCKED]  # the G1's ok, after the reset
    assert exchange(rig, stepper, b"?") == ["<Alarm|MPos:0.000,0.000,0.000|FS:0,0|WCO:0.000,0.000,0.000>"]


def test_a_reset_while_jogging_loses_what_is_sent_during_the_alarm_pause() -> None:
    rig, stepper = unlocked()
    assert exchange(rig, stepper, b"$J=G91 Z-1 F60\n") == ["ok"]
    rig.clock.sleep(0.3)
    assert exchange(rig, stepper, b"\x18") == ["ALARM:3"]
    stepper.host_write(b"?")  # inside the 500 ms pause: lost
    assert silent(rig, stepper, 0.4)
    assert [read_line(rig, stepper, 0.5) for _ in range(3)] == [b"\r\n", b"Grbl 1.1h ['$' for help]\r\n",
                                                                  (LOCKED + "\r\n").encode()]
    assert silent(rig, stepper, 1.0)


def test_a_poll_just_after_the_last_step_still_sees_jog_at_the_target() -> None:
    rig, stepper = unlocked()
    assert exchange(rig, stepper, b"$J=G91 Z-0.010 F6\n") == ["ok"]
    states = []
    for _ in range(200):  # poll every 2 ms
        fields = exchange(rig, stepper, b"?")[0].strip("<>").split("|")
        states.append(tuple(fields[:3]))
        if states[-1][0] == "Idle":
            break
        rig.clock.sleep(0.002)
    assert ("Jog", "MPos:0.000,0.000,-0.010", "FS:0,0") in states
    assert states[-1] == ("Idle", "MPos:0.000,0.000,-0.010", "FS:0,0")


@pytest.mark.parametrize("p, dwell_s", [("0.01", 0.05), ("0.05", 0.05), ("0.07", 0.10), ("0", 0.0), ("0.3", 0.3)])
def test_dwell_runs_in_50_ms_steps(p, dwell_s) -> None:
    rig, stepper = unlocked()
    stepper.host_write(f"G4 P{p}\n".encode())
    t0 = rig.clock.monotonic()
    assert read_line(rig, stepper) == b"ok\r\n"
    took = rig.clock.monotonic() - t0
    assert dwell_s <= took < dwell_s + 0.01  # plus the line's transmission and processing time


def test_a_jog_without_axis_words_goes_to_machine_zero() -> None:
    rig, stepper = unlocked()
    assert exchange(rig, stepper, b"$J=G91 Z-0.1 F60\n") == ["ok"]
    rig.clock.sleep(1.0)
    assert exchange(rig, stepper, b"$J=G91 F60\n") == ["ok"]
    rig.clock.sleep(1.0)
    assert exchange(rig, stepper, b"?")[0].startswith("<Idle|MPos:0.000,0.000,0.000|")


def test_check_mode_parses_without_moving_and_still_checks_soft_limits() -> None:
    rig, stepper = unlocked()
    assert exchange(rig, stepper, b"$C\n", 2) == ["[MSG:Enabled]", "ok"]
    assert exchange(rig, stepper, b"G1 Z-1 F60\n") == ["ok"]
    assert exchange(rig, stepper, b"?")[0].startswith("<Check|MPos:0.000,0.000,0.000|")
    assert exchange(rig, stepper, b"$J=G91 Z-1 F60\n") == ["error:8"]
    assert exchange(rig, stepper, b"$C\n", 4) == ["[MSG:Disabled]", "ok", *BANNER]
    assert exchange(rig, stepper, b"?")[0].startswith("<Idle|")
    assert exchange(rig, stepper, b"$C\n", 2) == ["[MSG:Enabled]", "ok"]
    assert exchange(rig, stepper, b"G1 Z5 F60\n", 2) == ["ALARM:2", "[MSG:Reset to continue]"]


def test_sleep_answers_status_ignores_lines_and_wakes_locked_on_reset() -> None:
    rig, stepper = unlocked()
    assert exchange(rig, stepper, b"$SLP\n", 2) == ["ok", "[MSG:Sleeping]"]
    assert exchange(rig, stepper, b"?")[0].startswith("<Sleep|")
    stepper.host_write(b"$X\n")
    assert silent(rig, stepper, 1.0)
    assert exchange(rig, stepper, b"\x18", 3) == [*BANNER, LOCKED]


def test_startup_lines_run_after_a_reset_into_idle() -> None:
    rig, stepper = unlocked()
    assert exchange(rig, stepper, b"$N0=G91\n") == ["ok"]
    assert exchange(rig, stepper, b"$N1=G4P0.1\n") == ["ok"]
    assert exchange(rig, stepper, b"$N\n", 3) == ["$N0=G91", "$N1=G4P0.1", "ok"]
    assert exchange(rig, stepper, b"\x18", 4) == [*BANNER, ">G91:ok", ">G4P0.1:ok"]
    assert exchange(rig, stepper, b"$G\n", 2) == ["[GC:G0 G54 G17 G21 G91 G94 M5 M9 T0 F0 S0]", "ok"]
    assert exchange(rig, stepper, b"$N0=G5\n") == ["error:20"]  # checked by running it


def test_reports_in_inches_with_13_as_the_firmware() -> None:
    # recorded from the firmware: after $13=1 and a 30 um jog, 4 decimals of inches and feeds in in/min
    rig, stepper = unlocked()
    assert exchange(rig, stepper, b"$13=1\n") == ["ok"]
    assert exchange(rig, stepper, b"$J=G91 G21 Z-0.030 F6\n") == ["ok"]
    assert exchange(rig, stepper, b"?")[0].startswith("<Jog|MPos:0.0000,0.0000,")  # 4 decimals, moving
    rig.clock.sleep(1.0)
    # 0.030 mm x 0.0393701 in/mm = 0.00118 in
    report = exchange(rig, stepper, b"?")[0]
    assert report.startswith("<Idle|MPos:0.0000,0.0000,-0.0012|FS:0.0,0"), report
    assert exchange(rig, stepper, b"$G\n", 2) == ["[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0.0 S0]", "ok"]
    assert exchange(rig, stepper, b"$13=0\n") == ["ok"]
    assert exchange(rig, stepper, b"?")[0].startswith("<Idle|MPos:0.000,0.000,-0.030|FS:0,0")


def test_an_override_byte_is_reported_at_the_next_status_report() -> None:
    rig, stepper = unlocked()
    assert exchange(rig, stepper, b"?") == ["<Idle|MPos:0.000,0.000,0.000|FS:0,0|WCO:0.000,0.000,0.000>"]
    stepper.host_write(b"\x91")  # feed override +10 %: no reply of its own
    assert silent(rig, stepper, 0.1)
    assert exchange(rig, stepper, b"?") == ["<Idle|MPos:0.000,0.000,0.000|FS:0,0|Ov:110,100,100>"]
    assert exchange(rig, stepper, b"?") == ["<Idle|MPos:0.000,0.000,0.000|FS:0,0>"]
    stepper.host_write(b"\x91" * 12 + b"\x97")  # the feed override stops at 200 %; rapid 25 %
    rig.clock.sleep(0.1)
    assert exchange(rig, stepper, b"?") == ["<Idle|MPos:0.000,0.000,0.000|FS:0,0|Ov:200,25,100>"]


def test_in_a_completed_feed_hold_no_line_is_answered_until_resumed() -> None:
    # as the firmware: decelerating (Hold:1) lines are answered; once stopped (Hold:0), none until '~'
    rig, stepper = unlocked()
    assert exchange(rig, stepper, b"G91 G1 Z-0.5 F30\n") == ["ok"]
    rig.clock.sleep(0.3)
    assert exchange(rig, stepper, b"!$$\n") == ["error:8"]  # at once: still decelerating
    rig.clock.sleep(0.5)
    stepper.host_write(b"$$\n$J=G91 Z-0.01 F6\n$G\nG4 P0\n")
    assert silent(rig, stepper, 2.0)  # the main loop waits in protocol_exec_rt_suspend
    assert exchange(rig, stepper, b"?")[0].startswith("<Hold:0|")  # real-time bytes are still heard
    gc = "[GC:G1 G54 G17 G21 G91 G94 M5 M9 T0 F30 S0]"
    assert exchange(rig, stepper, b"~", 4) == ["error:8", "error:8", gc, "ok"]
    assert read_line(rig, stepper, 3.0) == b"ok\r\n"  # the dwell, once the resumed move is over
    assert exchange(rig, stepper, b"?")[0].startswith("<Idle|MPos:0.000,0.000,-0.500|")


def test_no_line_is_answered_while_a_jog_cancel_decelerates() -> None:
    rig, stepper = unlocked()
    assert exchange(rig, stepper, b"$J=G91 Z-0.300 F6\n") == ["ok"]
    rig.clock.sleep(0.5)
    stepper.host_write(b"\x85$G\n")
    assert read_line(rig, stepper, 0.05) is None  # 50 ms of segments and 20 ms of deceleration
    assert read_line(rig, stepper, 0.5) == b"[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0]\r\n"


def test_a_jog_cancel_runs_the_prepared_segments_then_decelerates() -> None:
    # at 6 mm/min (100 um/s) and $122=5 mm/s^2: 50 ms of prepared segments (5 um), then v^2/2a = 1 um
    rig, stepper = unlocked()
    assert exchange(rig, stepper, b"$J=G91 G21 Z-0.300 F6\n") == ["ok"]
    rig.clock.sleep(1.0)
    at_cancel = exchange(rig, stepper, b"?")[0]
    stepper.host_write(b"\x85")
    rig.clock.sleep(0.03)  # the preparation decelerates at once: 100 um/s at 5 mm/s^2 is 20 ms
    after = exchange(rig, stepper, b"?")[0]
    assert after.startswith("<Jog|") and "|FS:0," in after  # still moving, the speed being prepared is 0
    rig.clock.sleep(1.0)
    rest = exchange(rig, stepper, b"?")[0]
    z_cancel = float(at_cancel.split("|")[1].split(",")[2])
    z_rest = float(rest.split("|")[1].split(",")[2])
    assert rest.startswith("<Idle|")
    assert (z_cancel - z_rest) * 1000.0 == pytest.approx(100.0 * 0.05 + 100.0 ** 2 / (2 * 5000.0), abs=1.0)
