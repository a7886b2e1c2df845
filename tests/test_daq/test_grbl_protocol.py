"""GRBL 1.1 codec against gnea/grbl's documented formats (docs/protocols/grbl.md)."""

from __future__ import annotations

import pytest

from daq.errors import DeviceAlarm, DeviceError, ProtocolError
from daq.instruments.stepper import protocol as grbl


def test_jog_line_for_a_30um_lowering_matches_the_documented_form():
    assert grbl.jog_z_command(-0.030, 6.0) == "$J=G91 G21 Z-0.030 F6"
    assert grbl.encode_line(grbl.jog_z_command(-0.030, 6.0)) == b"$J=G91 G21 Z-0.030 F6\n"
    assert grbl.jog_z_command(0.2, 12.5) == "$J=G91 G21 Z0.200 F12.5"


@pytest.mark.parametrize(("dz", "feed", "match"), [
    (-0.0305, 6.0, "whole number of micrometres"), (0.0, 6.0, "non-zero"), (float("nan"), 6.0, "finite"),
    (-0.03, 0.0, "feed_mm_min"), (-0.03, -1.0, "feed_mm_min"),
])
def test_jog_refuses_values_it_would_have_to_round_or_cannot_send(dz, feed, match):
    with pytest.raises(ValueError, match=match):
        grbl.jog_z_command(dz, feed)


def test_lines_that_would_split_or_overflow_are_refused():
    for bad in ("G4 P0.01\n", "?", "G1 " + "X1 " * 30):
        with pytest.raises(ValueError):
            grbl.encode_line(bad)


def test_status_reports_with_optional_fields_in_any_order():
    s = grbl.parse(b"<Idle|MPos:0.000,0.000,-0.030|FS:0,0>")
    assert (s.state, s.substate, s.z_mm, s.frame) == ("Idle", None, -0.030, "MPos")
    s = grbl.parse(b"<Jog|Bf:15,128|FS:6,0|WPos:1.000,2.000,-0.250|WCO:0.000,0.000,0.000>")
    assert (s.state, s.z_mm, s.frame, s.fields["Bf"]) == ("Jog", -0.25, "WPos", "15,128")
    s = grbl.parse(b"<Hold:0|MPos:0.000,0.000,-1.234|FS:0,0|Pn:Z>")
    assert (s.state, s.substate, s.z_mm, s.fields["Pn"]) == ("Hold", "0", -1.234, "Z")


@pytest.mark.parametrize("line", [b"<Walking|MPos:0,0,0>", b"<Idle|FS:0,0>", b"<Idle|MPos:0.000,0.000>",
                                  b"okay", b"error:x", b"\xff"])
def test_malformed_lines_are_protocol_errors(line):
    with pytest.raises(ProtocolError):
        grbl.parse(line)


# Reports as the real GRBL 1.1h firmware (grbl-sim build, on a loaded machine) printed them, one byte
# corrupted: the first was read as Z = -0.0 mm while the stage was at -0.279 mm, and the runaway
# guard cancelled a good jog.  A coordinate that is not a whole number must not be half-read.
@pytest.mark.parametrize("line", [b"<Jog|MPos:0.000,0.000,-0.,79|FS:6,0|Pn:PXYZRHS>",
                                  b"<Jog|MPos:0.000,0.000,,0.018|FS:6,0|Pn:PXYZRHS|Ov:100,100,100>",
                                  b"<Jog|MPos:0.000,:.000,-0.018|FS:6,0|Pn:PXYZRHS>",
                                  b"<Jog|MPos:0.000,0.000,-0.083,FS:6,0|Pn:PXYZRHS>",
                                  b"<Idle|MPos:0.000,0.000,-0.240,|FS:0,0>",
                                  b"<Idle|MPos:0.000,0.000,-0.240.5|FS:0,0>"])
def test_a_status_report_with_a_corrupted_coordinate_is_a_protocol_error(line):
    with pytest.raises(ProtocolError, match="unreadable MPos"):
        grbl.parse(line)


def test_coordinates_in_inches_and_of_more_axes_are_read():
    assert grbl.parse(b"<Idle|MPos:0.0000,0.0000,-0.0118|FS:0,0>").z_mm == -0.0118  # $13=1
    assert grbl.parse(b"<Idle|MPos:0.000,0.000,-0.030,1.000|FS:0,0>").z_mm == -0.030  # a 4-axis build


def test_messages_by_kind():
    assert grbl.parse(b"ok") == grbl.Ok()
    assert grbl.parse(b"error:15") == grbl.ErrorReply(15)
    assert grbl.parse(b"ALARM:2") == grbl.Alarm(2)
    assert grbl.parse(b"Grbl 1.1h ['$' for help]") == grbl.Welcome("1.1h")
    assert grbl.parse(b"[MSG:'$H'|'$X' to unlock]") == grbl.Feedback("MSG", "'$H'|'$X' to unlock")
    assert grbl.parse(b"[VER:1.1h.20190825:]") == grbl.Feedback("VER", "1.1h.20190825:")
    assert grbl.parse(b"$132=200.000") == grbl.Setting(132, "200.000")


def test_error_and_alarm_become_typed_errors_with_command_and_code():
    with pytest.raises(DeviceError, match="exceeds machine travel") as info:
        grbl.raise_for(grbl.ErrorReply(15), "$J=G91 G21 Z-9.000 F6")
    assert (info.value.code, info.value.command) == ("15", "$J=G91 G21 Z-9.000 F6")
    with pytest.raises(DeviceAlarm, match="hard limit") as info:
        grbl.raise_for(grbl.Alarm(1), "?")
    assert info.value.code == "1"
    grbl.raise_for(grbl.Ok(), "?")  # not an error: no exception
