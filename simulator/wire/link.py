"""The serial line between a host port and one simulated device.

A :class:`Link` carries bytes both ways on the rig's clock: a byte takes 10 bit times (8N1)
at the device's baud rate, replies queue behind each other on the device's transmitter, and
what arrives waits in a 4 kB receive buffer (overflow drops bytes, as an OS tty would) until
the host reads it. It also applies what goes wrong on real lines: a host port at the wrong
baud rate (the device sees only framing errors, the host only garbage), and the scene's
``serial_faults`` for this device (corrupted, dropped and late lines; a disconnect after N
commands). Nothing here imports pyserial: :mod:`simulator.wire.protocol_sim` wraps a Link in a
``SerialBase`` and tests drive Links directly.
"""

from __future__ import annotations

from typing import Protocol

from ..scenes.effects import SerialFaults
from ..world.clock import SimClock
from ..world.streams import RandomStreams

RX_BUFFER_BYTES = 4096
BITS_PER_BYTE = 10  # start + 8 data + stop


class LinkDead(Exception):
    """The device is unreachable (fault ``disconnect_after_commands``, or the rig was closed)."""


class Endpoint(Protocol):
    """What a Link needs of the device at its far end (simulator.devices.base.Device is one).

    Declared here, so that the wire does not import the devices: devices use links, not the
    other way round.
    """

    name: str
    baudrate: int
    link: Link

    def receive(self, data: bytes, errors: tuple[int, ...] = ()) -> None:
        """Take bytes from the host; ``errors`` indexes bytes garbled on the line (wrong baud rate, noise)."""

    def dtr_reset(self) -> None:
        """The host asserted DTR: reset as an Arduino-style board does."""


class Link:
    """Byte pipe between a host port and ``device`` (see the module docstring).

    Parameters
    ----------
    device : Endpoint
        The device at the far end; the Link sets ``device.link`` to itself.
    faults : SerialFaults or None
        The scene's serial faults if they apply to this device.
    """

    def __init__(self, device: Endpoint, clock: SimClock, streams: RandomStreams, faults: SerialFaults | None) -> None:
        self.device = device
        self.clock = clock
        self.rx = bytearray()  # arrived at the host, not read yet
        self.host_baud: int | None = None  # None while no port is open
        self.port: object | None = None
        self.dead_reason: str | None = None
        self.dropped_bytes = 0
        self._faults = faults
        self._streams = streams
        self._stream_name = f"serial_faults.{device.name}"
        self._tx_free_s = 0.0
        self._commands = 0
        self._generation = 0
        device.link = self

    # -- host side ------------------------------------------------------------------------
    def attach(self, port: object, baudrate: int, *, dtr: bool) -> None:
        """A host port opens the line; DTR high resets Arduino-style devices."""
        self.port = port
        self.host_baud = baudrate
        self.dead_reason = None
        self._commands = 0
        self.rx.clear()
        if dtr:
            self.device.dtr_reset()

    def detach(self) -> None:
        """The host port closes: nobody listens any more."""
        self.port = None
        self.host_baud = None
        self.rx.clear()

    def set_host_baud(self, baudrate: int) -> None:
        """The host port changed its baud rate."""
        self.host_baud = baudrate

    def host_write(self, data: bytes) -> None:
        """Bytes from the host; they reach the device after their transmission time."""
        self.check_alive()
        errors, dies = ((), False) if self._faults is None else self._command_faults(data)
        if self.host_baud == self.device.baudrate:  # else its UART sees only framing errors
            delay = len(data) * BITS_PER_BYTE / self.host_baud
            self.clock.call_later(delay, lambda: self.device.receive(data, errors))
        if dies:
            self.kill(f"{self.device.name} disconnected after {self._commands} commands "
                      "(scene effect serial_faults.disconnect_after_commands)")

    def take(self, size: int) -> bytes:
        """Remove and return up to ``size`` bytes that have arrived at the host."""
        out = bytes(self.rx[:size])
        del self.rx[:size]
        return out

    def check_alive(self) -> None:
        """Raise LinkDead if the line is down."""
        if self.dead_reason is not None:
            raise LinkDead(self.dead_reason)

    def kill(self, reason: str) -> None:
        """Take the line down (fault or rig closed); host I/O raises until it is re-opened."""
        self.dead_reason = reason
        self.rx.clear()

    # -- device side ------------------------------------------------------------------------
    def send(self, data: bytes, delay_s: float = 0.0) -> None:
        """Transmit ``data`` (one line) to the host ``delay_s`` from now, after earlier lines."""
        drop, late_s, garble_at = (False, 0.0, None) if self._faults is None else self._reply_faults(len(data))
        start = max(self.clock.now_s + delay_s + late_s, self._tx_free_s)
        self._tx_free_s = start + len(data) * BITS_PER_BYTE / self.device.baudrate
        if drop:
            return
        if garble_at is not None:
            data = data[:garble_at] + bytes([0x80 | data[garble_at]]) + data[garble_at + 1:]
        generation = self._generation
        self.clock.call_at(self._tx_free_s, lambda: self._arrive(data, generation))

    def flush_pending(self) -> None:
        """The device reset: lines it had scheduled but not started sending are lost."""
        self._generation += 1
        self._tx_free_s = self.clock.now_s

    def _arrive(self, data: bytes, generation: int) -> None:
        if generation != self._generation or self.port is None or self.dead_reason is not None:
            return
        if self.host_baud != self.device.baudrate:
            data = bytes(0x80 | (b ^ 0x2A) for b in data)  # wrong baud rate: garbage, never ASCII
        room = RX_BUFFER_BYTES - len(self.rx)
        if len(data) > room:
            self.dropped_bytes += len(data) - max(room, 0)
            data = data[:max(room, 0)]
        self.rx += data

    # -- faults --------------------------------------------------------------------------
    def _command_faults(self, data: bytes) -> tuple[tuple[int, ...], bool]:
        """Per command line: maybe one corrupted byte; count lines toward the disconnect.

        Returns the positions of corrupted bytes and whether the line dies after this write.
        """
        fx = self._faults
        if fx is None:
            return (), False
        errors = []
        start = 0
        for end in _line_ends(data):
            u, where = self._streams.generator(self._stream_name).random(2)
            if u < fx.garble_command_probability and end > start:
                errors.append(start + int(where * (end - start)))
            start = end + 1
            self._commands += 1
        dies = bool(fx.disconnect_after_commands) and self._commands >= fx.disconnect_after_commands
        return tuple(errors), dies

    def _reply_faults(self, size: int) -> tuple[bool, float, int | None]:
        fx = self._faults
        if fx is None:
            return False, 0.0, None
        u_drop, u_late, u_garble, where = self._streams.generator(self._stream_name).random(4)
        late = fx.late_reply_s if u_late < fx.late_reply_probability else 0.0
        body = max(size - 2, 1)  # never the CR LF, so the line stays a line
        garble = int(where * body) if u_garble < fx.garble_reply_probability else None
        return u_drop < fx.drop_reply_probability, late, garble


def _line_ends(data: bytes) -> list[int]:
    """Positions of the bytes that end a command line (LF, or a CR not followed by LF)."""
    ends = []
    for i, b in enumerate(data):
        if b == 0x0A or (b == 0x0D and (i + 1 >= len(data) or data[i + 1] != 0x0A)):
            ends.append(i)
    return ends
