"""Sans-I/O codec for a GRBL 1.1 stepper controller (gnea/grbl doc/markdown; docs/protocols/grbl.md).

Lines go out terminated by LF; replies come back terminated by CR LF.  Every line sent gets
exactly one response, ``ok`` or ``error:N``; everything else the controller prints is a push
message (``ALARM:N``, ``<status>``, ``[MSG:...]``, the welcome line...).  Real-time bytes
(``?`` status, ``!`` hold, ``~`` resume, 0x18 reset, 0x85 jog cancel) take no terminator and
get no ``ok``.

``ok`` after a jog means *queued*, not *done*: the driver syncs on the move's end (see
``daq/instruments/stepper/driver.py``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from daq.errors import DeviceAlarm, DeviceError, ProtocolError

DEVICE = "stepper"
EOL = b"\n"
MAX_LINE_CHARS = 80  # GRBL's LINE_BUFFER_SIZE; a longer line is rejected with error:11
RESOLUTION_MM = 0.001  # positions are printed with 3 decimals: 1 um
INCH_DECIMALS = 4  # with $13=1 (report inches) positions have 4 decimals (config.h N_DECIMAL_COORDVALUE_INCH)

STATUS_QUERY = b"?"
FEED_HOLD = b"!"
CYCLE_START = b"~"
SOFT_RESET = b"\x18"
JOG_CANCEL = b"\x85"
DWELL_SYNC = "G4 P0.01"  # its ok arrives only once the planner is empty (docs/protocols/grbl.md, 'Lowering the plate')

# doc/csv/error_codes_en_US.csv (the codes a jog/sync/settings exchange can produce, and more)
ERROR_CODES = {
    1: "expected command letter (a G-code word with no letter)", 2: "bad or missing numeric value",
    3: "'$' command not recognised",
    4: "negative value where a positive one is expected", 5: "homing is not enabled",
    8: "'$' command only valid when Idle", 9: "G-code locked out during alarm or jog state",
    10: "soft limits need homing enabled", 11: "line too long (max 80 characters)",
    13: "safety door open", 15: "jog target exceeds machine travel", 16: "invalid jog command",
    20: "unsupported G-code command", 22: "feed rate not set", 24: "two axis-word commands in one block",
    25: "G-code word repeated", 26: "axis words missing", 28: "missing P or L word",
}
# Parse errors: GRBL rejected the line without executing it.  Our lines are well formed, so
# one of these means a byte was corrupted on the way in, and the line may be sent again.
# (Not 8/9/10/15: those are about the machine's state, and resending would not help.)
REJECTED_AS_MALFORMED = frozenset({1, 2, 3, 4, 11, 16, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32, 33,
                                   34, 35, 36, 37, 38})
# doc/csv/alarm_codes_en_US.csv
ALARM_CODES = {
    1: "hard limit triggered; position likely lost, re-homing advised",
    2: "motion target exceeds machine travel (soft limit); position retained",
    3: "reset while in motion; position lost, re-homing advised",
    4: "probe fail: not in the expected initial state", 5: "probe fail: no contact",
    6: "homing fail: reset during homing", 7: "homing fail: safety door opened during homing",
    8: "homing fail: could not clear the limit switch", 9: "homing fail: limit switch not found",
}


@dataclass(frozen=True)
class Ok:
    """``ok``: the line was accepted (for motion: queued)."""


@dataclass(frozen=True)
class ErrorReply:
    """``error:N``: the line was rejected."""

    code: int


@dataclass(frozen=True)
class Alarm:
    """``ALARM:N`` push message: motion stopped and locked until ``$X`` or ``$H``."""

    code: int


@dataclass(frozen=True)
class Status:
    """A ``<...>`` report: ``state`` (``Idle``, ``Jog``, ``Hold`` ...), ``substate``, Z in mm.

    ``z_mm`` is the machine position (``MPos``) when reported, else the work position
    (``WPos``); differences between reports are what the procedure uses, and are the same
    in both frames.  ``fields`` keeps every other field as text (``FS``, ``Bf``, ``Pn``...),
    and ``inches`` = ``1`` when the position was printed with 4 decimals (``$13=1``: then
    ``z_mm`` holds inches, and the driver refuses the controller).
    """

    state: str
    substate: str | None
    z_mm: float
    frame: str  # "MPos" | "WPos"
    fields: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Welcome:
    """The start-up line ``Grbl 1.1h ['$' for help]`` (after power-up, DTR reset or 0x18)."""

    version: str


@dataclass(frozen=True)
class Feedback:
    """A bracketed message: ``[MSG:...]``, ``[VER:...]``, ``[OPT:...]``, ``[GC:...]``..."""

    kind: str
    text: str


@dataclass(frozen=True)
class Setting:
    """A settings line from ``$$``: ``$130=200.000``."""

    number: int
    value: str


Message = Ok | ErrorReply | Alarm | Status | Welcome | Feedback | Setting

_WELCOME = re.compile(r"^Grbl (\S+) \['\$' for help\]$")
_SETTING = re.compile(r"^\$(\d+)=(\S*)$")
_STARTUP_BLOCK = re.compile(r"^\$N(\d)=(.*)$")  # $N listing: the blocks run at start-up
_CODE = re.compile(r"^(error|ALARM):(\d+)$")
_STATES = {"Idle", "Run", "Hold", "Jog", "Alarm", "Door", "Check", "Home", "Sleep"}
# GRBL prints every coordinate with a fixed number of decimals (3 in mm, 4 in inches), one per axis
_COORDINATES = re.compile(r"^-?\d+\.\d+(,-?\d+\.\d+){2,}$")


def encode_line(text: str) -> bytes:
    """Return ``text`` + LF, refusing what GRBL would reject or mis-split (ValueError)."""
    if not text.isascii() or any(c in text for c in "\r\n?!~"):
        raise ValueError(f"GRBL line {text!r} must be ASCII without line breaks or real-time characters")
    if len(text) > MAX_LINE_CHARS:
        raise ValueError(f"GRBL line of {len(text)} characters exceeds {MAX_LINE_CHARS}")
    return text.encode("ascii") + EOL


def jog_z_command(dz_mm: float, feed_mm_min: float) -> str:
    """Return the jog line for a relative Z move (``$J=G91 G21 Z-0.030 F6``).

    ``dz_mm`` must be a whole number of micrometres (GRBL's 3-decimal resolution): a value
    that would be rounded is refused rather than silently changed.
    """
    if not math.isfinite(dz_mm) or dz_mm == 0:
        raise ValueError(f"dz_mm={dz_mm!r} must be a finite, non-zero distance in mm")
    if abs(dz_mm / RESOLUTION_MM - round(dz_mm / RESOLUTION_MM)) > 1e-6:
        raise ValueError(f"dz_mm={dz_mm!r} is not a whole number of micrometres (resolution 0.001 mm)")
    if not math.isfinite(feed_mm_min) or feed_mm_min <= 0:
        raise ValueError(f"feed_mm_min={feed_mm_min!r} must be a positive feed rate in mm/min")
    return f"$J=G91 G21 Z{dz_mm:.3f} F{feed_mm_min:g}"


def jog_z_absolute_command(z_mm: float, feed_mm_min: float, *, machine: bool = True) -> str:
    """Return the jog line to an absolute Z (``$J=G53 G21 Z0.000 F6``; ``G90``, work frame, if not ``machine``).

    An absolute target survives GRBL's single-precision arithmetic: the firmware parses the
    target itself, whereas relative jogs that sum to zero can land a few 1e-8 mm off, which
    is beyond a soft limit at 0 (``error:15``).
    """
    if not math.isfinite(z_mm) or abs(z_mm / RESOLUTION_MM - round(z_mm / RESOLUTION_MM)) > 1e-6:
        raise ValueError(f"z_mm={z_mm!r} is not a whole number of micrometres (resolution 0.001 mm)")
    if not math.isfinite(feed_mm_min) or feed_mm_min <= 0:
        raise ValueError(f"feed_mm_min={feed_mm_min!r} must be a positive feed rate in mm/min")
    z_text = f"{z_mm:.3f}".replace("-0.000", "0.000")
    return f"$J={'G53' if machine else 'G90'} G21 Z{z_text} F{feed_mm_min:g}"


def parse(line: bytes) -> Message:
    """Parse one line from the controller (terminator removed) into a message.

    Raises ``ProtocolError`` for bytes that are not one of GRBL 1.1's line formats.
    """
    try:
        text = line.decode("ascii").strip()
    except UnicodeDecodeError:
        raise ProtocolError(DEVICE, "unreadable line", line) from None
    if text == "ok":
        return Ok()
    if text.startswith("<") and text.endswith(">"):
        return parse_status(text)
    if text.startswith("[") and text.endswith("]"):
        kind, _, rest = text[1:-1].partition(":")
        return Feedback(kind=kind, text=rest)
    for pattern, build in ((_CODE, _code_message), (_WELCOME, lambda m: Welcome(m.group(1))),
                           (_SETTING, lambda m: Setting(int(m.group(1)), m.group(2))),
                           (_STARTUP_BLOCK, lambda m: Feedback(f"N{m.group(1)}", m.group(2)))):
        match = pattern.match(text)
        if match:
            return build(match)
    if text.startswith(">") and text.endswith(":ok"):  # a start-up block ran ($N lines)
        return Feedback(kind="startup", text=text[1:-3])
    raise ProtocolError(DEVICE, "not a GRBL 1.1 message", line)


def parse_status(text: str) -> Status:
    """Parse ``<Idle|MPos:0.000,0.000,-0.030|FS:0,0>`` (optional fields in any order)."""
    parts = text[1:-1].split("|")
    state, _, substate = parts[0].partition(":")
    if state not in _STATES:
        raise ProtocolError(DEVICE, f"unknown machine state {state!r}", text.encode())
    fields = dict(part.partition(":")[::2] for part in parts[1:])
    frame = "MPos" if "MPos" in fields else "WPos" if "WPos" in fields else None
    if frame is None:
        raise ProtocolError(DEVICE, "status report without MPos or WPos", text.encode())
    coordinates = fields.pop(frame)
    # GRBL has no checksum: a byte corrupted on the way ('-0.279' arriving as '-0.,79') must not
    # leave a well-formed prefix ('-0.', read as 0) that the runaway guard would take for the stage
    if not _COORDINATES.match(coordinates):
        raise ProtocolError(DEVICE, f"unreadable {frame} in status report", text.encode())
    z_text = coordinates.split(",")[2]
    z_mm = float(z_text)
    if len(z_text.partition(".")[2]) == INCH_DECIMALS:  # $13=1: GRBL prints inches with 4 decimals, mm with 3
        fields["inches"] = "1"
    return Status(state=state, substate=substate or None, z_mm=z_mm, frame=frame, fields=fields)


def raise_for(message: Message, command: str) -> None:
    """Raise the typed error for an ``error:N`` or ``ALARM:N`` message answering ``command``."""
    if isinstance(message, ErrorReply):
        detail = ERROR_CODES.get(message.code, "see GRBL's error_codes_en_US.csv")
        raise DeviceError(DEVICE, command, str(message.code), detail, f"error:{message.code}")
    if isinstance(message, Alarm):
        detail = ALARM_CODES.get(message.code, "see GRBL's alarm_codes_en_US.csv")
        raise DeviceAlarm(DEVICE, command, str(message.code), detail, f"ALARM:{message.code}")


def _code_message(match: re.Match[str]) -> Message:
    code = int(match.group(2))
    return ErrorReply(code) if match.group(1) == "error" else Alarm(code)
