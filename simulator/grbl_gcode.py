"""GRBL 1.1 line pre-parsing and the part of its G-code parser the rig uses, as pure functions.

Written from the GRBL 1.1 documentation (doc/markdown/commands.md, jogging.md,
doc/csv/error_codes_en_US.csv): the pre-parser drops spaces and control characters, strips
``(...)`` and ``;`` comments and upper-cases letters; a block is a sequence of words, a letter
followed by a number. Supported: G0 G1 G4 G17 G20 G21 G53 G54 G90 G91 G94, M3 M4 M5 M8 M9
(accepted, no effect), words F N P S T X Y Z. Other G/M codes answer ``error:20`` (arcs,
probing, offsets are not simulated). Jog blocks (``$J=...``) accept only G20/G21, G90/G91,
G53, axis words, F and N, as GRBL does.
"""

from __future__ import annotations

from dataclasses import dataclass, field

# GRBL 1.1 status codes used here (doc/csv/error_codes_en_US.csv)
EXPECTED_COMMAND_LETTER = 1
BAD_NUMBER_FORMAT = 2
INVALID_STATEMENT = 3
NEGATIVE_VALUE = 4
INVALID_JOG_COMMAND = 16
UNSUPPORTED_COMMAND = 20
MODAL_GROUP_VIOLATION = 21
UNDEFINED_FEED_RATE = 22
COMMAND_VALUE_NOT_INTEGER = 23
WORD_REPEATED = 25
VALUE_WORD_MISSING = 28
UNUSED_WORDS = 36

MM_PER_INCH = 25.4
AXES = "XYZ"
_MODAL_GROUP = {0: "motion", 1: "motion", 4: "non_modal", 53: "non_modal", 17: "plane", 20: "units",
                21: "units", 54: "coord", 90: "distance", 91: "distance", 94: "feed_mode"}
_M_GROUP = {3: "spindle", 4: "spindle", 5: "spindle", 8: "coolant", 9: "coolant"}
_VALUE_LETTERS = "FNPSTXYZ"
_NON_NEGATIVE = "FNPST"


@dataclass
class Block:
    """One parsed G-code block: command codes by modal group, and value words."""

    g: dict[str, int] = field(default_factory=dict)  # modal group -> G code
    m: dict[str, int] = field(default_factory=dict)
    words: dict[str, float] = field(default_factory=dict)

    def axes(self) -> dict[str, float]:
        """The axis words (X/Y/Z) present in the block."""
        return {a: self.words[a] for a in AXES if a in self.words}


def preparse(raw: bytes) -> tuple[str, bool]:
    """Return (cleaned line, overflowed) as GRBL's protocol layer builds it.

    Spaces, control characters and bytes >= 0x80 are dropped, comments removed, lower case
    raised; a line longer than 80 characters after cleaning is an overflow (``error:11``).
    """
    out: list[str] = []
    in_paren = in_semicolon = False
    for b in raw:
        c = chr(b)
        if in_semicolon:
            continue
        if in_paren:
            in_paren = c != ")"
            continue
        if c == "(":
            in_paren = True
        elif c == ";":
            in_semicolon = True
        elif b <= 0x20 or b >= 0x7F:
            continue
        else:
            out.append(c.upper())
    line = "".join(out)
    return line, len(line) > 80


def parse_block(text: str) -> tuple[int, Block | None]:
    """Parse the words of a cleaned block; return (status, Block). Status 0 means ok."""
    block = Block()
    i = 0
    while i < len(text):
        letter = text[i]
        if not ("A" <= letter <= "Z"):
            return EXPECTED_COMMAND_LETTER, None
        j = i + 1
        while j < len(text) and (text[j].isdigit() or text[j] in ".-+"):
            j += 1
        number = _number(text[i + 1:j])
        if number is None:
            return BAD_NUMBER_FORMAT, None
        status = _add_word(block, letter, number)
        if status:
            return status, None
        i = j
    return 0, block


def _number(text: str) -> float | None:
    """GRBL's read_float: optional sign, digits with at most one point, no exponent."""
    body = text[1:] if text[:1] in "+-" else text
    if not body or body.count(".") > 1 or not body.replace(".", "").isdigit():
        return None
    return float(text)


def _add_word(block: Block, letter: str, value: float) -> int:
    if letter in "GM":
        code = int(value)
        if abs(value - code) > 1e-6:
            return COMMAND_VALUE_NOT_INTEGER if letter == "M" else UNSUPPORTED_COMMAND
        groups, target = (_MODAL_GROUP, block.g) if letter == "G" else (_M_GROUP, block.m)
        group = groups.get(code)
        if group is None:
            return UNSUPPORTED_COMMAND
        if group in target:
            return MODAL_GROUP_VIOLATION
        target[group] = code
        return 0
    if letter not in _VALUE_LETTERS:
        return UNSUPPORTED_COMMAND
    if letter in block.words:
        return WORD_REPEATED
    if letter in _NON_NEGATIVE and value < 0.0:
        return NEGATIVE_VALUE
    block.words[letter] = value
    return 0


def check_jog(block: Block) -> int:
    """Return GRBL's status for a jog block (0 = acceptable); see jogging.md."""
    if block.words.get("F", 0.0) <= 0.0:
        return UNDEFINED_FEED_RATE  # GRBL only checks presence; F0 would never finish
    if set(block.words) - set("FN" + AXES):
        return UNUSED_WORDS
    if block.m or set(block.g) - {"units", "distance", "non_modal"}:
        return INVALID_JOG_COMMAND
    if block.g.get("non_modal", 53) != 53:
        return INVALID_JOG_COMMAND
    return 0


def check_gcode(block: Block, modal_motion: int, modal_feed_mm_min: float) -> int:
    """Return GRBL's status for a G-code block (0 = acceptable), given the modal state."""
    dwell = block.g.get("non_modal") == 4
    if dwell and "P" not in block.words:
        return VALUE_WORD_MISSING
    motion = block.g.get("motion", modal_motion)
    if motion == 1 and block.axes() and block.words.get("F", modal_feed_mm_min) <= 0.0:
        return UNDEFINED_FEED_RATE
    leftover = set(block.words) - set("FNST" + AXES) - ({"P"} if dwell else set())
    return UNUSED_WORDS if leftover else 0


def to_mm(value: float, inches: bool) -> float:
    """Convert a length word to mm under G20 (inches) / G21 (mm)."""
    return value * MM_PER_INCH if inches else value
