"""A GRBL 1.1 session without I/O: bytes in, events out (the h11 shape).

``GrblSession`` knows the conversation, not the port: which lines were sent and are waiting for
their one ``ok``/``error:N`` (GRBL answers lines in order), what a received line means, and
what the controller's state is after it (an ``ALARM:N`` locks it; a start-up line means a
reset, which forgets every line not yet answered).  The driver (``driver.py``) moves the bytes;
tests feed the session recorded firmware output directly.

``JogWatch`` is the bookkeeping of one jog that the driver watches to its end: how often the
line was sent again, whether its reply came, when the stage last made progress.  It decides;
the driver acts (sends, polls, sleeps).  Neither class reads a clock: times are passed in.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from enum import Enum

from daq.errors import ProtocolError
from daq.instruments.stepper import protocol as grbl


@dataclass(frozen=True)
class Answered:
    """The reply (``Ok`` or ``ErrorReply``) to ``line``, the oldest line sent and not yet answered.

    ``line`` is None for a reply nothing was waiting for (a late reply after a reset).  GRBL has no
    sequence numbers: after a reply lost on the way, the replies that follow are matched one line
    too early until ``forget`` or a reset; the driver therefore decides by positions and states,
    and uses ``line`` only to know that a reply came.
    """

    line: str | None
    reply: grbl.Ok | grbl.ErrorReply


@dataclass(frozen=True)
class Reported:
    """A status report (the answer to ``?``)."""

    status: grbl.Status


@dataclass(frozen=True)
class Pushed:
    """A message the controller printed unasked: ``ALARM:N``, ``[MSG:...]``, a setting, the start-up line."""

    message: grbl.Message


@dataclass(frozen=True)
class Unreadable:
    """A line that is none of GRBL 1.1's formats (a byte changed on the way); ``error`` says why."""

    raw: bytes
    error: ProtocolError


Event = Answered | Reported | Pushed | Unreadable


class GrblSession:
    """The state of a conversation with one GRBL controller, fed with what it sends.

    ``pending`` holds the lines sent and not yet answered, oldest first; ``alarm`` the code of
    an ``ALARM:N`` not yet cleared (by the driver, once it has recovered); ``last_status`` the last
    report read.
    """

    def __init__(self) -> None:
        self.pending: deque[str] = deque()
        self.alarm: str | None = None
        self.last_status: grbl.Status | None = None
        self._buffer = b""

    def send(self, text: str) -> bytes:
        """Return the bytes of the line ``text`` (LF added; ``ValueError`` for a line GRBL would split)."""
        data = grbl.encode_line(text)
        self.pending.append(text)
        return data

    def realtime(self, byte: bytes) -> bytes:
        """Return a real-time byte to send (``?``, ``!``, ``~``, 0x85, 0x18); it gets no reply."""
        if byte == grbl.SOFT_RESET:
            self.pending.clear()  # a reset empties GRBL's line buffer: what was sent is never answered
        return byte

    def forget(self) -> None:
        """Give up waiting for every pending reply (the driver resynced the input after a fault)."""
        self.pending.clear()

    def receive(self, data: bytes) -> list[Event]:
        """Take bytes as they arrive (any chunking); return the events of the lines completed."""
        self._buffer += data
        *lines, self._buffer = self._buffer.split(b"\n")
        return [self.receive_line(line.rstrip(b"\r")) for line in lines if line.strip(b"\r")]

    def receive_line(self, line: bytes) -> Event:
        """Take one line (terminator removed) and return what it is."""
        try:
            message = grbl.parse(line)
        except ProtocolError as exc:
            return Unreadable(line, exc)
        if isinstance(message, (grbl.Ok, grbl.ErrorReply)):
            return Answered(self.pending.popleft() if self.pending else None, message)
        if isinstance(message, grbl.Status):
            self.last_status = message
            return Reported(message)
        if isinstance(message, grbl.Alarm):
            self.alarm = str(message.code)  # GRBL now answers nothing but a soft reset
        elif isinstance(message, grbl.Welcome):
            # it was reset (power, DTR, 0x18): lines sent before are lost; an alarm stays noted, since
            # GRBL boots into Alarm after a critical one, and the driver clears it once it has recovered
            self.pending.clear()
        return Pushed(message)


class IdleAction(Enum):
    """What to do when a report shows the stage Idle during a jog (``JogWatch.on_idle``)."""

    RESEND_IF_DWELL = "resend if a dwell is accepted"  # accepted, yet the stage has not moved
    WAIT = "wait"  # no reply yet and not at the target: the line may still be on its way
    RESEND = "resend"  # no reply for too long and not moved: the line was lost
    FINISH = "finish"  # sync with a dwell, read the position from two reports, check it


@dataclass
class JogWatch:
    """The bookkeeping of one watched jog, from its sending to its end.

    Parameters
    ----------
    line : str
        The jog line now in force (replaced when an interrupted move is finished by another).
    origin_um : float
        Where the stage was when ``line`` was sent.
    target_um : float
        Where the jog ends.
    tolerance_um : float
        How close to a point counts as there (one step plus the print resolution).
    retries : int
        How often a line may be sent again, over the whole jog.
    expected_s, poll_s, now_s : float
        The move's expected duration, the pause between polls, and the time the line was sent.
    """

    line: str
    origin_um: float
    target_um: float
    tolerance_um: float
    retries: int
    expected_s: float
    poll_s: float
    now_s: float
    resends: int = 0
    replied: bool = False
    idle_without_reply: int = 0
    last_status: grbl.Status | None = None
    last_z_um: float = field(init=False)
    last_progress_s: float = field(init=False)
    deadline_s: float = field(init=False)
    hard_deadline_s: float = field(init=False)

    def __post_init__(self) -> None:
        self.last_z_um, self.last_progress_s = self.origin_um, self.now_s
        # Past the deadline, a move still making progress may go on (a controller stepping slower than
        # its settings say), up to the hard one; one that has stopped progressing is a fault.
        self.deadline_s = self.now_s + self.soft_timeout_s
        self.hard_deadline_s = self.now_s + 10.0 * self.expected_s + 30.0

    @property
    def soft_timeout_s(self) -> float:
        """How long the move may take before a stage that makes no progress is a fault."""
        return 2.0 * self.expected_s + 5.0

    @property
    def can_resend(self) -> bool:
        """Whether the line may be sent once more."""
        return self.resends < self.retries

    def resent(self, *, after_error: bool = False) -> None:
        """Note that the line was sent again: its reply is awaited anew.

        After an ``error:N`` the count of Idle reports without a reply goes on (the line was
        answered, just refused); after a lost line it starts again.
        """
        self.resends += 1
        self.replied = False
        if not after_error:
            self.idle_without_reply = 0

    def on_error(self, z_um: float | None) -> bool:
        """An ``error:N`` to the line: return True to send it again (refused before the stage moved).

        GRBL has no checksum: a line it refuses before the stage moved may have been corrupted on
        the way in (even error:15, ``Z-0.030`` read as ``Z-0030``), and it was not executed.  A
        correct line refused for the machine's state is refused again, with the same code.
        """
        moved = z_um is not None and abs(z_um - self.origin_um) > self.tolerance_um
        return not moved and self.can_resend

    def restart(self, line: str | None, rest_z_um: float, now_s: float) -> None:
        """The jog was cancelled on a wrong report with the stage at rest inside the move; go on from there.

        ``line`` is the jog that finishes the move (None: the stage is at the target already).
        """
        self.resends += 1
        self.origin_um, self.last_progress_s = rest_z_um, now_s
        if line is None:
            self.replied = True  # nothing to send: the end-of-move sync decides
        else:
            self.line, self.replied, self.idle_without_reply = line, False, 0

    def on_report(self, status: grbl.Status, now_s: float) -> None:
        """Note a report: the stage made progress if it moved more than half a micrometre."""
        self.last_status = status
        if abs(status.z_mm * 1000.0 - self.last_z_um) > 0.5:
            self.last_z_um, self.last_progress_s = status.z_mm * 1000.0, now_s

    def on_idle(self, z_um: float) -> IdleAction:
        """The stage reports Idle at ``z_um``: decide what that means for the jog."""
        at_target = abs(z_um - self.target_um) <= self.tolerance_um
        at_start = abs(z_um - self.origin_um) <= self.tolerance_um
        if self.replied and at_start and not at_target and self.can_resend:
            # accepted but not moved at all: Z-0.030 read as Z-0.00 (a dropped digit), or a stage
            # that does not move; once more, then the stall check decides
            self.idle_without_reply = 0
            return IdleAction.RESEND_IF_DWELL
        if not self.replied and (not at_target or (at_start and self.can_resend)):
            # no reply and not moved: the line may still be on its way, or lost (a move shorter than
            # the tolerance is at its target before it starts: its reply is waited for, or a dwell
            # now would take the jog's late 'ok' for its own)
            self.idle_without_reply += 1
            if self.idle_without_reply > 3 + self.expected_s / self.poll_s and self.can_resend:
                return IdleAction.RESEND
            return IdleAction.WAIT
        return IdleAction.FINISH

    def overdue(self, now_s: float) -> bool:
        """Whether the move has run out of time: past the hard deadline, or past the soft one without progress."""
        return now_s > self.hard_deadline_s or (now_s > self.deadline_s and now_s - self.last_progress_s > 2.0)
