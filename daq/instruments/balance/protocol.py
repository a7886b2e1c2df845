"""Sans-I/O codec for Mettler Toledo MT-SICS, level 0 and the level-1 tare commands.

Encode commands to bytes and parse reply lines into values or typed errors; no I/O here.
Formats from the MT-SICS reference manual (summarised in docs/protocols/mt-sics.md):

* Commands are upper case, parameters separated by one space, every command ends CR LF.
* A reply line is ``<ID> <status> [parameters]``; weights are ``<ID> <S|D> <value> <unit>``
  with the value right-aligned in a 10-character field: we split on whitespace, never on
  columns, because field width and decimals vary with model and readability.
* ``ES`` / ``ET`` / ``EL`` stand alone (syntax / transmission / logical error); command
  specific failures are the status letters ``I`` (not executable now), ``L`` (bad
  parameter), ``+`` / ``-`` (over- / underload, above / below a range).
* ``SI`` answers with ID ``S`` (not ``SI``); ``@`` answers like ``I4``.
"""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass

from daq.errors import DeviceError, ProtocolError, TransmissionError

DEVICE = "balance"
EOL = b"\r\n"

_UNIT_TO_G = {"g": 1.0, "mg": 1e-3, "kg": 1e3}
_GENERAL_ERRORS = {
    "ES": "syntax error: the balance did not recognise the command",
    "ET": "transmission error: the balance received a garbled command (parity/framing/overflow)",
    "EL": "logical error: the command cannot be executed (e.g. bad parameter)",
}
_STATUS_ERRORS = {
    "I": "command understood but not executable now (busy, or no stable reading in time)",
    "L": "logical error: parameter not allowed",
    "+": "overload: above the balance's weighing (or zero/tare) range",
    "-": "underload: below the balance's weighing (or zero/tare) range",
}
_COMMAND = re.compile(r"^[A-Z@][A-Z0-9]*$")
_NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)$")  # the manual's format: no exponent, no nan


@dataclass(frozen=True)
class Reply:
    """One parsed reply line: ``ident`` (e.g. ``S``), ``status`` (e.g. ``S``), ``params``."""

    ident: str
    status: str
    params: tuple[str, ...]
    line: str


@dataclass(frozen=True)
class Weight:
    """A weight value: ``mass_g`` in grams, ``stable`` True for ``S``, False for ``D``."""

    mass_g: float
    stable: bool


def encode(command: str, *params: str) -> bytes:
    """Return the bytes for ``command`` with ``params`` (e.g. ``encode("SI")`` -> ``b"SI\\r\\n"``).

    Raises ``ValueError`` for a command that is not upper-case MT-SICS or a parameter with
    a line break (which would split the command on the wire).
    """
    if not _COMMAND.match(command):
        raise ValueError(f"MT-SICS command {command!r} must be upper case letters/digits (e.g. 'SI')")
    for param in params:
        if any(c in param for c in "\r\n") or not param.isascii():
            raise ValueError(f"MT-SICS parameter {param!r} must be ASCII without line breaks")
    return " ".join((command, *params)).encode("ascii") + EOL


# What a GRBL 1.1 controller sends (docs/protocols/grbl.md): its answers to any line, its
# greeting, a status report, a bracketed message.  An MT-SICS reply never looks like these.
_GRBL_LINE = re.compile(rb"^(ok|error:\d+|ALARM:\d+|Grbl \d.*|<[A-Za-z]+(:\d)?[|,].*>|\[[A-Z]+:.*\])$")


def looks_like_grbl(line: bytes) -> bool:
    """Return whether ``line`` is what a GRBL controller sends (``ok``, ``error:9``, ``<Idle|...>``...)."""
    return bool(_GRBL_LINE.match(line.strip()))


def parse(line: bytes, command: str) -> Reply:
    """Parse one reply line (terminator removed) to ``command``.

    General errors (``ES``, ``ET``, ``EL``) raise ``DeviceError`` (``TransmissionError``
    for ``ET``).  A line that is not ASCII, or not ``<ID> <status> ...``, raises
    ``ProtocolError`` with the raw bytes.
    """
    try:
        text = line.decode("ascii").strip()
        # Weights (the hot path) never quote; identity strings do.
        tokens = shlex.split(text, posix=True) if '"' in text else text.split()
    except (UnicodeDecodeError, ValueError):
        raise ProtocolError(DEVICE, f"unreadable reply to {command!r}", line) from None
    if len(tokens) == 1 and tokens[0] in _GENERAL_ERRORS:
        cls = TransmissionError if tokens[0] == "ET" else DeviceError
        raise cls(DEVICE, command, tokens[0], _GENERAL_ERRORS[tokens[0]], text)
    if len(tokens) < 2:
        raise ProtocolError(DEVICE, f"reply to {command!r} is not '<ID> <status> ...'", line)
    return Reply(ident=tokens[0], status=tokens[1], params=tuple(tokens[2:]), line=text)


def expect(reply: Reply, command: str, ident: str, ok: tuple[str, ...]) -> Reply:
    """Return ``reply`` if its ID is ``ident`` and its status is one of ``ok``.

    A known failure status raises ``DeviceError`` (code = the status letter); anything else
    raises ``ProtocolError`` (the reply belongs to another command: the link is out of step).
    """
    if reply.ident != ident:
        raise ProtocolError(DEVICE, f"reply to {command!r} has ID {reply.ident!r}, expected {ident!r}",
                            reply.line.encode())
    if reply.status in ok:
        return reply
    if reply.status in _STATUS_ERRORS:
        raise DeviceError(DEVICE, command, reply.status, _STATUS_ERRORS[reply.status], reply.line)
    raise ProtocolError(DEVICE, f"reply to {command!r} has status {reply.status!r}", reply.line.encode())


def parse_weight(line: bytes, command: str = "SI") -> Weight:
    """Parse a weight reply to ``S``/``SI``/``SIR`` (``S S 100.00 g`` or ``S D ...``) to grams."""
    reply = expect(parse(line, command), command, "S", ("S", "D"))
    return Weight(mass_g=_mass_g(reply, command), stable=reply.status == "S")


def parse_tare(line: bytes, command: str) -> float:
    """Parse the reply to ``T`` / ``TI`` (``T S 12.50 g``) or ``TA`` (``TA A 12.50 g``): tare in g."""
    ok = ("A",) if command.startswith("TA") else ("S", "D")
    return _mass_g(expect(parse(line, command), command, command.split()[0], ok), command)


def parse_ack(line: bytes, command: str) -> None:
    """Check an acknowledgement: ``Z A``, ``ZI S``/``ZI D``, ``TAC A``."""
    ok = ("S", "D") if command == "ZI" else ("A",)
    expect(parse(line, command), command, command, ok)


def parse_text(line: bytes, command: str) -> tuple[str, ...]:
    """Parse an identity reply (``I1``..``I4``, ``@``) to its quoted strings.

    ``I2 A "XS204 Excellence 220.0090 g"`` -> ``("XS204 Excellence 220.0090 g",)``.
    ``@`` answers with ID ``I4`` (the serial number), per the manual.
    """
    ident = "I4" if command == "@" else command
    return expect(parse(line, command), command, ident, ("A",)).params


def _mass_g(reply: Reply, command: str) -> float:
    if len(reply.params) != 2:
        raise ProtocolError(DEVICE, f"weight reply to {command!r} is not '<value> <unit>'", reply.line.encode())
    value, unit = reply.params
    if unit not in _UNIT_TO_G:
        raise ProtocolError(DEVICE, f"balance reports in {unit!r}; set its unit to g (accepted: g, mg, kg)",
                            reply.line.encode())
    if not _NUMBER.match(value):
        raise ProtocolError(DEVICE, f"weight {value!r} in reply to {command!r} is not a number",
                            reply.line.encode())
    return float(value) * _UNIT_TO_G[unit]
