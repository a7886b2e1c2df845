"""The three drivers against scripted exchanges: transcripts in tests/data plus fault cases.

Each test fails if the driver writes a byte the script does not expect, or leaves part of
the script unused.
"""

from __future__ import annotations

import pytest

from daq.errors import DeviceAlarm, DeviceError, ProtocolError, SafetyLimitError, TransmissionError
from daq.instruments.balance import protocol as sics
from daq.instruments.balance.driver import MtSicsBalance
from daq.instruments.stepper.driver import GrblStepper
from daq.instruments.tapper.driver import TaprTapper
from daq.instruments.tapper.protocol import TapperError
from daq.instruments.transport import LineChannel
from tests.helpers.scripted_port import ManualClock, ScriptedPort, load_transcript


def balance(exchanges, initial=b""):
    port = ScriptedPort(exchanges, initial=initial)
    return MtSicsBalance(LineChannel(port, device="balance", eol=b"\r\n")), port


def stepper(exchanges, initial=b"", *, runaway_bar_um=None):
    # one jog per move by default: these scripts are about one jog's exchange; the two-leg move
    # (fast leg and final approach) is the transcript's, and the stage-safety tests'
    port = ScriptedPort(exchanges, initial=initial)
    return GrblStepper(LineChannel(port, device="stepper", eol=b"\n"), clock=ManualClock(),
                       runaway_bar_um=runaway_bar_um), port


def tapper(exchanges, initial=b""):
    port = ScriptedPort(exchanges, initial=initial)
    return TaprTapper(LineChannel(port, device="tapper", eol=b"\n"), clock=ManualClock()), port


# -- balance -------------------------------------------------------------------------------

def test_balance_session_transcript():
    initial, script = load_transcript("daq_mtsics_session.txt", eol_out=b"\r\n")
    drv, port = balance(script, initial)
    assert drv.identify() == {"model": "XS204 Excellence 220.0090 g", "software": "2.10 10.28.0.493.142",
                              "serial": "B021002593"}
    assert drv.read_mass() == sics.Weight(52.117, False)
    assert drv.read_mass() == sics.Weight(52.104, True)
    assert drv.read_stable_mass() == sics.Weight(52.104, True)
    drv.zero()
    assert drv.tare() == 0.0
    assert drv.reset() == "B021002593"
    port.assert_done()


@pytest.mark.parametrize("fault", [b"ET\r\n", b"S S 5\xff.1 g\r\n", b""], ids=["ET", "garbled", "lost"])
def test_balance_resends_a_reading_after_a_link_fault(fault):
    drv, port = balance([(b"SI\r\n", fault), (b"SI\r\n", b"S S      10.000 g\r\n")])
    assert drv.read_mass().mass_g == 10.0
    assert drv.link_stats.recovered == 1
    port.assert_done()


def test_balance_gives_up_after_bounded_retries():
    drv, port = balance([(b"SI\r\n", b"ET\r\n")] * 5)
    with pytest.raises(TransmissionError):
        drv.read_mass()
    port.assert_done()  # exactly 1 + 4 tries, no more


@pytest.mark.parametrize(("reply", "code"), [(b"S I\r\n", "I"), (b"S +\r\n", "+"), (b"S -\r\n", "-")])
def test_balance_device_refusals_are_not_retried(reply, code):
    drv, port = balance([(b"S\r\n", reply)])
    with pytest.raises(DeviceError) as info:
        drv.read_stable_mass()
    assert (info.value.code, info.value.command) == (code, "S")
    port.assert_done()


# -- stepper -------------------------------------------------------------------------------

def test_stepper_connect_and_lower_30um_transcript():
    initial, script = load_transcript("daq_grbl_lower_30um.txt", eol_out=b"\n")
    drv, port = stepper(script, initial, runaway_bar_um=5.0)
    info = drv.connect()
    assert (info["version"], info["build"], info["state"], info["z_um"]) == ("1.1h", "1.1h.20190825:", "Idle", 0.0)
    assert info["settings"]["$130"] == "200.000"
    assert drv.move_by_um(-30) == -30.0
    port.assert_done()


def _idle(z):
    return f"<Idle|MPos:0.000,0.000,{z:.3f}|FS:0,0>\r\n".encode()


def test_stepper_polls_again_when_a_false_idle_is_caught_by_the_dwell():
    # GRBL refuses G-code while jogging (error:9): the dwell is the check on a false Idle.
    drv, port = stepper([(b"?", _idle(0)), (b"?", _idle(0)), (b"$J=G91 G21 Z-0.030 F6\n", b"ok\r\n"),
                         (b"?", _idle(-0.029)), (b"G4 P0.01\n", b"error:9\r\n"),
                         (b"?", _idle(-0.030)), (b"G4 P0.01\n", b"ok\r\n"), (b"?", _idle(-0.030)),
                         (b"?", _idle(-0.030))])
    assert drv.move_by_um(-30) == -30.0
    port.assert_done()


def test_stepper_resends_a_line_rejected_as_malformed_but_not_a_travel_error():
    # the jog's reply is read with the first status poll; still at the start, so it was not executed
    drv, port = stepper([(b"?", _idle(0)), (b"?", _idle(0)), (b"$J=G91 G21 Z-0.030 F6\n", b"error:2\r\n"),
                         (b"?", _idle(0)), (b"$J=G91 G21 Z-0.030 F6\n", b"ok\r\n"), (b"?", _idle(-0.030)),
                         (b"G4 P0.01\n", b"error:20\r\n"), (b"G4 P0.01\n", b"ok\r\n"), (b"?", _idle(-0.030)),
                         (b"?", _idle(-0.030))])
    assert drv.move_by_um(-30) == -30.0
    assert drv.link_stats.recovered == 2
    port.assert_done()


def test_stepper_homes_at_connect_when_asked():
    welcome = b"Grbl 1.1h ['$' for help]\r\n[MSG:'$H'|'$X' to unlock]\r\n"
    drv, port = stepper([(b"$I\n", b"ok\r\n"), (b"$$\n", b"ok\r\n"),
                         (b"?", b"<Alarm|MPos:0.000,0.000,-5.000|FS:0,0>\r\n"), (b"$H\n", b"ok\r\n"),
                         (b"?", _idle(-1.0)), (b"?", _idle(-1.0))], welcome)
    assert drv.connect(home=True)["z_um"] == -1000.0
    port.assert_done()


def test_stepper_system_line_refused_as_corrupted_is_resent_then_fails_saying_so():
    # error:9 (G-code locked in Alarm) to '$I' means it arrived as 'I': never executed, so resent
    welcome = b"Grbl 1.1h ['$' for help]\r\n[MSG:'$H'|'$X' to unlock]\r\n"
    drv, port = stepper([(b"$I\n", b"error:9\r\n")] * 5 + [(b"$I\n", b"ok\r\n"), (b"$$\n", b"ok\r\n"),
                        (b"?", _idle(0))], welcome)
    assert drv.connect()["state"] == "Idle" and drv.link_stats.recovered == 5
    port.assert_done()
    drv, port = stepper([(b"$I\n", b"error:9\r\n")] * (drv.resends + 1), welcome)
    with pytest.raises(DeviceError, match=r"refused 9 times in a row.*serial line to the stepper"):
        drv.connect()
    port.assert_done()  # bounded: exactly 1 + resends lines, then the error


def test_stepper_out_of_travel_jog_is_a_typed_error():
    # refused before the stage moved: sent again in case it was corrupted on the way; refused again: raised
    script = [(b"?", _idle(-0.1))] * 2 + [(b"$J=G91 G21 Z-0.200 F6\n", b"error:15\r\n"), (b"?", _idle(-0.1))] * 4
    drv, port = stepper(script)
    with pytest.raises(DeviceError, match="exceeds machine travel") as info:
        drv.move_by_um(-200)
    assert info.value.code == "15"
    port.assert_done()


def test_stepper_refuses_a_move_beyond_its_limit_before_writing_anything():
    drv, port = stepper([])
    with pytest.raises(SafetyLimitError, match="per-move limit of 200 um"):
        drv.move_by_um(-30000)
    assert port.written == []


def test_stepper_detects_a_stall():
    drv, port = stepper([(b"?", _idle(0)), (b"?", _idle(0)), (b"$J=G91 G21 Z-0.030 F6\n", b"ok\r\n"),
                         (b"?", _idle(-0.012)), (b"G4 P0.01\n", b"ok\r\n"), (b"?", _idle(-0.012)),
                         (b"?", _idle(-0.012))])
    with pytest.raises(DeviceError, match="stall"):
        drv.move_by_um(-30)
    port.assert_done()


def test_stepper_lost_ok_is_resolved_from_the_position_without_a_second_jog():
    drv, port = stepper([(b"?", _idle(0)), (b"?", _idle(0)), (b"$J=G91 G21 Z-0.030 F6\n", b""),
                         (b"?", _idle(-0.030)), (b"G4 P0.01\n", b"ok\r\n"), (b"?", _idle(-0.030)),
                         (b"?", _idle(-0.030))])
    assert drv.move_by_um(-30) == -30.0
    assert sum(w.startswith(b"$J") for w in port.written) == 1
    port.assert_done()


def test_stepper_alarm_pushed_during_a_move_is_raised():
    drv, port = stepper([(b"?", _idle(0)), (b"?", _idle(0)), (b"$J=G91 G21 Z-0.030 F6\n", b"ok\r\n"),
                         (b"?", b"ALARM:1\r\n<Alarm|MPos:0.000,0.000,-0.010|FS:0,0>\r\n")])
    with pytest.raises(DeviceAlarm, match="hard limit"):
        drv.move_by_um(-30)


def test_stepper_in_alarm_at_connect_is_refused_unless_unlocked():
    script = [(b"$I\n", b"[VER:1.1h.20190825:]\r\nok\r\n"), (b"$$\n", b"ok\r\n"),
              (b"?", b"<Alarm|MPos:0.000,0.000,0.000|FS:0,0>\r\n")]
    welcome = b"Grbl 1.1h ['$' for help]\r\n[MSG:'$H'|'$X' to unlock]\r\n"
    drv, _ = stepper(list(script), welcome)
    with pytest.raises(DeviceError, match=r"--home .*--unlock"):
        drv.connect()
    drv, port = stepper(script + [(b"$X\n", b"[MSG:Caution: Unlocked]\r\nok\r\n"), (b"?", _idle(0))], welcome)
    assert drv.connect(unlock=True)["state"] == "Idle"
    port.assert_done()


def test_stepper_move_to_splits_a_return_into_absolute_moves_within_the_limit():
    # absolute machine-frame jogs: the last one targets exactly 0, whatever rounding came before
    script = [(b"?", _idle(-0.350))] * 2
    for z_to in (-0.150, 0.0):
        script += [(f"$J=G53 G21 Z{z_to:.3f} F6\n".encode(), b"ok\r\n"),
                   (b"?", _idle(z_to)), (b"G4 P0.01\n", b"ok\r\n"), (b"?", _idle(z_to)), (b"?", _idle(z_to))]
    drv, port = stepper(script)
    assert drv.move_to_um(0.0) == 0.0
    port.assert_done()


# -- tapper --------------------------------------------------------------------------------

def test_tapper_step_transcript():
    initial, script = load_transcript("daq_tapr_step.txt", eol_out=b"\n")
    drv, port = tapper(script, initial)
    assert drv.connect() == {"model": "silolab-tapper", "version": "1.0", "serial": "T0042"}
    drv.reset_count()
    assert drv.tap(5) == 5
    assert drv.height_mm() == 52.31
    assert drv.tap_count() == 5
    port.assert_done()


def test_tapper_asks_the_gauge_again_after_a_transient_dropout():
    drv, port = tapper([(b"H?\n", b"ERR 3 gauge out of range\r\n")] * 2 + [(b"H?\n", b"H 48.02 mm\r\n")])
    assert drv.height_mm() == 48.02
    port.assert_done()


def test_tapper_lost_tap_reply_is_checked_against_the_counter_not_retapped():
    drv, port = tapper([(b"N0\n", b"OK N0\r\n"), (b"TAP 5\n", b""), (b"N?\n", b"N 5\r\n")])
    drv.reset_count()
    drv.tap(5)
    assert sum(w.startswith(b"TAP") for w in port.written) == 1
    port.assert_done()


def test_tapper_garbled_tap_reply_reports_the_taps_the_counter_saw():
    drv, port = tapper([(b"N0\n", b"OK N0\r\n"), (b"TAP 5\n", b"OK T\xffP 5\r\n"), (b"N?\n", b"N 3\r\n")])
    drv.reset_count()
    assert drv.tap(5) == 3  # what the tube really got, not what was asked
    port.assert_done()


def test_tapper_lost_tap_with_nothing_tapped_is_sent_again():
    drv, port = tapper([(b"N0\n", b"OK N0\r\n"), (b"TAP 5\n", b""), (b"N?\n", b"N 0\r\n"),
                        (b"TAP 5\n", b"OK TAP 5\r\n")])
    drv.reset_count()
    assert drv.tap(5) == 5
    port.assert_done()


def test_tapper_lost_tap_reply_without_a_known_count_fails():
    drv, port = tapper([(b"TAP 5\n", b""), (b"N?\n", b"N 17\r\n")])
    with pytest.raises(ProtocolError, match="cannot be told"):
        drv.tap(5)


def test_tapper_command_rejected_as_garbled_is_sent_again():
    drv, port = tapper([(b"TAP 5\n", b"ERR 1 unknown command\r\n"), (b"TAP 5\n", b"OK TAP 5\r\n"),
                        (b"H?\n", b"ERR 2 bad argument\r\n"), (b"H?\n", b"H 50.00 mm\r\n")])
    assert drv.tap(5) == 5
    assert drv.height_mm() == 50.0
    port.assert_done()


def test_tapper_fault_and_bad_counts():
    drv, port = tapper([(b"TAP 5\n", b"ERR 6 tapper fault\r\n")])
    with pytest.raises(TapperError, match="tapper fault") as info:
        drv.tap(5)
    assert info.value.code == "6"
    with pytest.raises(ValueError, match="taps=0"):
        drv.tap(0)
    assert port.written == [b"TAP 5\n"]  # the bad count never reached the wire


def test_tapper_stop_consumes_the_pending_tap_reply():
    drv, port = tapper([(b"STOP\n", b"ERR 5 stopped after 2\r\nOK STOP\r\n")])
    drv.stop()
    port.assert_done()
    assert not drv.channel.has_input()
