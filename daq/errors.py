"""The ``daq`` error hierarchy, rooted in built-ins (CONTRIBUTING.md, 'Conventions').

Local vs remote (h11's split): asking for something invalid is a ``ValueError`` raised
before any byte is sent (``PlanError``, ``SafetyLimitError``); a device that answered with
an error code is a ``DeviceError`` carrying the command and the code; a device that answered
garbage is a ``ProtocolError`` carrying the raw bytes; no (complete) answer in time is a
``DeviceTimeout`` carrying what arrived so far.
"""

from __future__ import annotations


class DaqError(Exception):
    """Base of every hardware / run failure reported by ``daq`` (CLI exit code 1)."""


class PortError(DaqError):
    """A serial port could not be opened, or was lost while in use."""


class DeviceError(DaqError):
    """A device answered a command with an error reply.

    Parameters
    ----------
    device : str
        Which device answered (``"balance"``, ``"stepper"``, ``"tapper"``).
    command : str
        The command as sent, without its line terminator.
    code : str
        The device's own error code (``"ET"``, ``"I"``, ``"+"``, ``"15"``, ``"3"``...).
    detail : str
        What the code means, in words.
    reply : str
        The reply line as received.
    """

    def __init__(self, device: str, command: str, code: str, detail: str, reply: str = "") -> None:
        self.device, self.command, self.code, self.detail, self.reply = device, command, code, detail, reply
        super().__init__(f"{device}: {command!r} -> {reply or code!r}: {detail}")

    @property
    def is_transmission_error(self) -> bool:
        """Get whether resending the same command may succeed (a garbled line on the way in)."""
        return False


class TransmissionError(DeviceError):
    """The device reports it received a garbled command (MT-SICS ``ET``); safe to resend."""

    @property
    def is_transmission_error(self) -> bool:
        """Always True: the device saw a garbled line, so the same command may be sent again."""
        return True


class DeviceAlarm(DeviceError):
    """The stepper controller raised an alarm (GRBL ``ALARM:N``); motion is locked."""


class ImplausibleReading(DaqError):
    """A reading that the physics of the rig rules out (a loaded plate where it must be bare, a
    mass outside [-tolerance, M_t + Q + tolerance]...): the data would be wrong, so the run stops."""


class RecordingError(DaqError):
    """The run cannot be recorded as it goes (raw traffic log or run store not writable): it stops."""


class RunawayError(DaqError):
    """The stage ran past its target (or the wrong way): the jog was cancelled and the fill stops."""


class ProtocolError(DaqError):
    """A device answered something the protocol does not allow (garbled or unexpected)."""

    def __init__(self, device: str, message: str, raw: bytes = b"") -> None:
        self.device, self.raw = device, raw
        super().__init__(f"{device}: {message}" + (f" (received {raw!r})" if raw else ""))


class WrongDevice(DaqError):
    """A port answers in another device's protocol (the balance's port answered by the GRBL: swapped ports).

    Not a link fault, so never retried; ``raw`` is the line that gave it away."""

    def __init__(self, device: str, message: str, raw: bytes = b"") -> None:
        self.device, self.raw = device, raw
        super().__init__(f"{device}: {message}" + (f" (received {raw!r})" if raw else ""))


class DeviceTimeout(DaqError, TimeoutError):
    """No complete reply in time; ``partial`` holds the bytes that did arrive."""

    def __init__(self, device: str, waiting_for: str, timeout_s: float, partial: bytes = b"") -> None:
        self.device, self.waiting_for, self.timeout_s, self.partial = device, waiting_for, timeout_s, partial
        got = f"; received only {partial!r}" if partial else "; nothing received"
        super().__init__(f"{device}: no reply to {waiting_for} within {timeout_s:g} s{got}")


class PlanError(ValueError):
    """An acquisition plan value is out of range: the message names value, range and unit."""


class SafetyLimitError(PlanError):
    """A requested motion would exceed a rig safety limit; refused before anything moves."""
