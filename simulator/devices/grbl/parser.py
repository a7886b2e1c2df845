"""GRBL 1.1h line pre-parsing and the part of its G-code parser the rig uses, as pure functions.

Written from GRBL 1.1h's protocol.c and gcode.c (and checked against the firmware itself,
docs/protocols/simulator-vs-firmware.md): the protocol layer drops spaces, control characters and
``/``, strips ``(...)`` and ``;`` comments and upper-cases letters; a block is a sequence of
words, a letter followed by a number read by GRBL's own ``read_float`` (single precision,
see :mod:`simulator.devices.grbl.floats`). Checks run in the firmware's order, so a bad block gets the
firmware's error code.

Supported: G0 G1 G4 G17 G18 G19 G20 G21 G53 G54..G59 (all offsets zero) G80 G90 G91 G94,
M0 M1 M2 M30 M3 M4 M5 M7 M8 M9 (accepted, no effect), words F I J K L N P R S T X Y Z.
Not simulated (``error:20``): arcs G2/G3, probing G38.x, G10/G28/G30/G92 offsets, G93,
tool length offsets G43.1/G49, G61. Jog blocks (``$J=...``) accept only G20/G21, G90/G91,
G53, axis words, F and N, as GRBL does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .floats import f32, read_float, trunc_u8

# GRBL 1.1 status codes (doc/csv/error_codes_en_US.csv in gnea/grbl)
EXPECTED_COMMAND_LETTER = 1
BAD_NUMBER_FORMAT = 2
INVALID_STATEMENT = 3
NEGATIVE_VALUE = 4
INVALID_JOG_COMMAND = 16
UNSUPPORTED_COMMAND = 20
MODAL_GROUP_VIOLATION = 21
UNDEFINED_FEED_RATE = 22
COMMAND_VALUE_NOT_INTEGER = 23
AXIS_COMMAND_CONFLICT = 24
WORD_REPEATED = 25
INVALID_LINE_NUMBER = 27
VALUE_WORD_MISSING = 28
G53_INVALID_MOTION_MODE = 30
AXIS_WORDS_EXIST = 31
UNUSED_WORDS = 36
MAX_VALUE_EXCEEDED = 38

MM_PER_INCH = 25.4
MAX_LINE_NUMBER = 10000000
MAX_TOOL_NUMBER = 255
LINE_BUFFER_SIZE = 80  # a cleaned line of 79 characters fits, 80 overflow (error:11)
AXES = "XYZ"
MOTION_NONE = 80
# G code -> modal group (the "motion" codes are axis commands: two in a block is error:24)
_G_GROUP = {0: "motion", 1: "motion", 80: "motion", 4: "non_modal", 53: "non_modal",
            17: "plane", 18: "plane", 19: "plane", 20: "units", 21: "units",
            54: "coord", 55: "coord", 56: "coord", 57: "coord", 58: "coord", 59: "coord",
            90: "distance", 91: "distance", 94: "feed_mode"}
_M_GROUP = {0: "flow", 1: "flow", 2: "flow", 30: "flow", 3: "spindle", 4: "spindle", 5: "spindle",
            7: "coolant", 8: "coolant", 9: "coolant"}
_VALUE_LETTERS = "FIJKLNPRSTXYZ"
_NON_NEGATIVE = "FNPST"


@dataclass
class Block:
    """One parsed G-code block: command codes by modal group, and value words (float32)."""

    g: dict[str, int] = field(default_factory=dict)  # modal group -> G code
    m: dict[str, int] = field(default_factory=dict)
    words: dict[str, float] = field(default_factory=dict)

    def axes(self) -> dict[str, float]:
        """The axis words (X/Y/Z) present in the block."""
        return {a: self.words[a] for a in AXES if a in self.words}


def preparse(raw: bytes) -> tuple[str, bool]:
    """Return (cleaned line, overflowed) as GRBL's protocol loop builds it.

    Bytes <= 0x20 and ``/`` are dropped, ``(...)`` and ``;`` comments removed, lower case
    raised (other bytes, 0x7F included, are kept). Bytes >= 0x80 never get here: the serial
    interrupt takes them as real-time commands or drops them.
    """
    out: list[str] = []
    paren = semicolon = overflow = False
    for b in raw:
        c = chr(b)
        if paren or semicolon or overflow:
            if c == ")" and paren:
                paren = False
            continue
        if b <= 0x20 or c == "/":
            continue
        if c == "(":
            paren = True
        elif c == ";":
            semicolon = True
        elif len(out) >= LINE_BUFFER_SIZE - 1:
            overflow = True
        else:
            out.append(c.upper() if "a" <= c <= "z" else c)
    return "".join(out), overflow


def parse_block(text: str) -> tuple[int, Block | None]:
    """Parse the words of a cleaned block (STEP 2 of gc_execute_line); return (status, Block)."""
    block = Block()
    i = 0
    axis_command = False
    while i < len(text):
        letter = text[i]
        if not ("A" <= letter <= "Z"):
            return EXPECTED_COMMAND_LETTER, None
        value, i = read_float(text, i + 1)
        if value is None:
            return BAD_NUMBER_FORMAT, None
        int_value = trunc_u8(value)
        mantissa = round(100.0 * f32(value - int_value)) & 0xFFFF if math.isfinite(value) else 0
        if letter == "G":
            group = _G_GROUP.get(int_value)
            if group is None:
                return UNSUPPORTED_COMMAND, None
            if group == "motion" and int_value != MOTION_NONE:
                if axis_command:
                    return AXIS_COMMAND_CONFLICT, None
                axis_command = True
            if mantissa > 0:
                return COMMAND_VALUE_NOT_INTEGER, None
            if group in block.g:
                return MODAL_GROUP_VIOLATION, None
            block.g[group] = int_value
        elif letter == "M":
            if mantissa > 0:
                return COMMAND_VALUE_NOT_INTEGER, None
            group = _M_GROUP.get(int_value)
            if group is None:
                return UNSUPPORTED_COMMAND, None
            if group in block.m:
                return MODAL_GROUP_VIOLATION, None
            block.m[group] = int_value
        else:
            if letter not in _VALUE_LETTERS:
                return UNSUPPORTED_COMMAND, None
            if letter == "T" and value > MAX_TOOL_NUMBER:
                return MAX_VALUE_EXCEEDED, None
            if letter in block.words:
                return WORD_REPEATED, None
            if letter in _NON_NEGATIVE and value < 0.0:
                return NEGATIVE_VALUE, None
            block.words[letter] = value
    return 0, block


def check_jog(block: Block, modal_motion: int) -> int:
    """Return GRBL's status for a jog block (0 = acceptable), in gc_execute_line's order."""
    if "N" in block.words and block.words["N"] > MAX_LINE_NUMBER:
        return INVALID_LINE_NUMBER
    if "F" not in block.words:
        return UNDEFINED_FEED_RATE
    if block.g.get("non_modal") == 53 and modal_motion not in (0, 1):
        return G53_INVALID_MOTION_MODE
    if block.axes() and block.words["F"] == 0.0:
        return UNDEFINED_FEED_RATE  # a jog is a G1: 'F0' with axis words is no feed (gcode.c step 20)
    if set(block.words) - set("FN" + AXES):
        return UNUSED_WORDS
    if block.m or set(block.g) - {"units", "distance", "non_modal"}:
        return INVALID_JOG_COMMAND
    if block.g.get("non_modal", 53) != 53:
        return INVALID_JOG_COMMAND
    return 0


def check_gcode(block: Block, modal_motion: int, modal_feed_mm_min: float) -> int:
    """Return GRBL's status for a G-code block (0 = acceptable), given the modal state."""
    if "N" in block.words and block.words["N"] > MAX_LINE_NUMBER:
        return INVALID_LINE_NUMBER
    dwell = block.g.get("non_modal") == 4
    if dwell and "P" not in block.words:
        return VALUE_WORD_MISSING
    motion = block.g.get("motion", modal_motion)
    axis_command = bool(block.axes()) or "motion" in block.g
    if block.g.get("non_modal") == 53 and motion not in (0, 1):
        return G53_INVALID_MOTION_MODE
    if motion == MOTION_NONE:
        if block.axes():
            return AXIS_WORDS_EXIST
    elif axis_command and motion == 1 and block.words.get("F", modal_feed_mm_min) == 0.0:
        return UNDEFINED_FEED_RATE
    leftover = set(block.words) - set("FNST" + AXES) - ({"P"} if dwell else set())
    return UNUSED_WORDS if leftover else 0


def to_mm(value: float, inches: bool) -> float:
    """Convert a length word to mm under G20 (``*= MM_PER_INCH`` in double, then float)."""
    return f32(value * MM_PER_INCH) if inches else value
