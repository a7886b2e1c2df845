"""The sans-I/O GRBL session against the golden transcripts, and a jog's bookkeeping without a port.

The transcripts (tests/data/grbl_*.txt, written from GRBL's documentation and replayed against
the firmware's answers in tests/test_simulator) are fed to ``GrblSession`` as the controller's
bytes, cut into chunks of every size a serial read may return.  The expected events are read off
the transcript text: an ``ok``/``error:N`` answers the command it follows, a ``<...>`` line is a
report whose Z is the third coordinate written in it, a start-up line forgets unanswered lines.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from daq.instruments.stepper import protocol as grbl
from daq.instruments.stepper.session import Answered, GrblSession, IdleAction, JogWatch, Pushed, Reported, Unreadable
from tests.helpers import transcript
from tests.helpers.transcript import DATA

TRANSCRIPTS = sorted(DATA.glob("grbl_*.txt")) + [DATA / "daq_grbl_lower_30um.txt"]


def _play(path: Path, chunk: int) -> list[tuple[str | None, str, object]]:
    """Feed the transcript to a session; return (command it follows, reply line, event) per reply line."""
    session, seen = GrblSession(), []
    for command, replies in transcript.exchanges(transcript.load(path)):
        if command is not None:
            raw = transcript.unescape(command)
            if len(raw) == 1 and (raw in b"?!~" or raw[0] >= 0x80 or raw == grbl.SOFT_RESET):
                session.realtime(raw)
            else:
                session.send(command)
        data = b"".join(line.encode("ascii") + b"\r\n" for line in replies)
        events = [e for k in range(0, len(data), chunk) for e in session.receive(data[k:k + chunk])]
        assert len(events) == len(replies), (path.name, command, replies)
        seen += [(command, line, event) for line, event in zip(replies, events, strict=True)]
    return seen


@pytest.mark.parametrize("chunk", [1, 7, 4096])
@pytest.mark.parametrize("path", TRANSCRIPTS, ids=lambda p: p.name)
def test_the_session_reads_every_transcript_line_as_its_text_says(path, chunk):
    seen = _play(path, chunk)
    answered = 0
    for command, line, event in seen:
        if line == "ok" or line.startswith("error:"):
            assert isinstance(event, Answered), line
            assert event.reply == (grbl.Ok() if line == "ok" else grbl.ErrorReply(int(line.split(":")[1])))
            if event.line is not None:
                assert event.line == command, (path.name, command, line)  # the line it follows
                answered += 1
        elif line.startswith("<"):
            assert isinstance(event, Reported), line
            z_text = re.search(r"Pos:[^,]+,[^,]+,([-0-9.]+)", line).group(1)
            assert event.status.z_mm == pytest.approx(float(z_text), abs=1e-9)
        else:
            assert isinstance(event, (Pushed, Unreadable)), line
    assert answered > 0 or all(not line.startswith(("ok", "error")) for _, line, _ in seen)


def test_replies_are_matched_to_lines_in_order_and_a_reset_forgets_the_unanswered():
    session = GrblSession()
    session.send("$J=G91 G21 Z-0.030 F6")
    session.send("$J=G91 G21 Z-0.030 F6 ")  # (a second, distinguishable line queued behind it)
    events = session.receive(b"ok\r\nerror:15\r\n")
    assert [e.line for e in events] == ["$J=G91 G21 Z-0.030 F6", "$J=G91 G21 Z-0.030 F6 "]
    session.send("G4 P0.01")
    session.realtime(grbl.SOFT_RESET)
    late = session.receive(b"ALARM:3\r\n\r\nGrbl 1.1h ['$' for help]\r\nok\r\n")
    assert isinstance(late[0], Pushed) and session.alarm == "3"
    assert isinstance(late[-1], Answered) and late[-1].line is None  # nothing was waiting any more


def test_a_report_with_a_byte_changed_is_unreadable_not_a_position():
    # grbl-sim on a loaded machine printed '-0.,79' for '-0.279': no well-formed prefix is taken for Z
    (event,) = GrblSession().receive(b"<Jog|MPos:0.000,0.000,-0.,79|FS:100,0>\r\n")
    assert isinstance(event, Unreadable) and event.raw.startswith(b"<Jog")


def _watch(**kw) -> JogWatch:
    args = dict(line="$J=G91 G21 Z-0.030 F6", origin_um=0.0, target_um=-30.0, tolerance_um=1.3125, retries=3,
                expected_s=0.32, poll_s=0.0075, now_s=100.0)
    return JogWatch(**(args | kw))


def test_a_jog_accepted_without_moving_is_resent_once_a_dwell_confirms_and_then_finished():
    watch = _watch()
    watch.replied = True
    assert watch.on_idle(0.0) is IdleAction.RESEND_IF_DWELL  # 'ok', Idle at the start: Z-0.030 read as Z-0.00
    for _ in range(3):
        watch.resent()
    watch.replied = True
    assert watch.on_idle(0.0) is IdleAction.FINISH  # resends spent: the stall check decides
    assert _watch(replied=True).on_idle(-30.0) is IdleAction.FINISH


def test_a_lost_line_is_resent_after_its_expected_time_in_polls_not_before():
    watch = _watch()
    polls = 3 + int(0.32 / 0.0075)  # the move's time in polls, and three more: 45
    assert all(watch.on_idle(0.0) is IdleAction.WAIT for _ in range(polls))
    assert watch.on_idle(0.0) is IdleAction.RESEND


def test_an_error_is_resent_only_while_the_stage_has_not_moved():
    watch = _watch()
    assert watch.on_error(None) and watch.on_error(-1.0)  # within one step and the print resolution
    assert not watch.on_error(-2.0)  # it moved: the refusal is real


def test_a_move_is_overdue_past_its_deadline_only_without_progress():
    watch = _watch()
    soft = 100.0 + 2 * 0.32 + 5.0
    status = grbl.Status("Jog", None, -0.010, "MPos")
    watch.on_report(status, soft - 0.5)
    assert not watch.overdue(soft + 1.0)  # progress 1.5 s ago
    assert watch.overdue(soft + 2.0)
    assert watch.overdue(100.0 + 10 * 0.32 + 30.0 + 0.01)  # the hard limit, whatever the progress
