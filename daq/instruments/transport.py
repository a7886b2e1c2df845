"""The one way ``daq`` reaches a device: ``open_port`` (a URL) and ``LineChannel`` (lines on it).

``open_port`` goes through ``serial.serial_for_url``, so a device path (``/dev/ttyUSB0``), a
simulated device (``sim://bench1/balance?scene=paper``, registered by ``import simulator``)
and pyserial's own ``loop://`` are opened by the same call; nothing else in ``daq`` knows
which kind of port it talks to.

``LineChannel`` frames lines on a port: it writes a command plus the protocol's terminator,
and reads one reply line, accepting CR LF, CR or LF (MT-SICS allows all three), skipping
blank lines.  A reply whose terminator does not arrive before the port's timeout is a
``DeviceTimeout`` carrying the bytes that did arrive (pyserial returns short reads on
timeout, like the hardware does).  The timeout is the port's own (``port.timeout``), so on a
simulated rig it counts simulated seconds.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable
from typing import Protocol

import serial

from daq.errors import DeviceTimeout, PortError, ProtocolError, RecordingError

log = logging.getLogger(__name__)

_TERMINATORS = b"\r\n"
_EOL = re.compile(rb"[\r\n]")
MAX_LINE_BYTES = 4096  # no reply of our three protocols comes close; more means a runaway stream

TrafficHook = Callable[[str, str, bytes], None]  # (device, ">" sent | "<" received, bytes)


class SerialPort(Protocol):
    """What ``LineChannel`` needs from a pyserial port (``serial.SerialBase`` has all of it)."""

    timeout: float | None

    @property
    def in_waiting(self) -> int:
        """Bytes received and not yet read."""

    def read(self, size: int = 1) -> bytes:
        """Read up to ``size`` bytes, waiting at most ``timeout`` seconds."""

    def write(self, data: bytes) -> int | None:
        """Send ``data``; return the number of bytes written (None on some ports)."""

    def reset_input_buffer(self) -> None:
        """Discard bytes received and not yet read."""

    def close(self) -> None:
        """Close the port."""


def open_port(
    url: str,
    *,
    baudrate: int,
    timeout_s: float,
    bytesize: int = 8,
    parity: str = "N",
    stopbits: float = 1,
    xonxoff: bool = False,
) -> serial.SerialBase:
    """Open a serial port (device path or pyserial URL) with explicit line settings.

    Parameters
    ----------
    url : str
        ``/dev/ttyUSB0``, ``COM3``, ``sim://RIG/DEVICE?scene=...``, ``loop://``...
    baudrate : int
        Bits per second (MT-SICS 9600, GRBL and TAPR/1 115200 by default).
    timeout_s : float
        Read timeout in seconds (simulated seconds on a simulated rig).

    Raises
    ------
    PortError
        The port does not exist, is busy, or the URL scheme is unknown (for ``sim://``:
        the simulator was not imported).
    """
    try:
        return serial.serial_for_url(
            url, baudrate=baudrate, timeout=timeout_s, bytesize=bytesize, parity=parity,
            stopbits=stopbits, xonxoff=xonxoff, write_timeout=max(timeout_s, 1.0),
        )
    except (serial.SerialException, ValueError, OSError) as exc:
        hint = " (sim:// ports need the simulator: use --sim SCENE)" if url.lower().startswith("sim://") else ""
        raise PortError(f"cannot open {url!r}: {exc}{hint}") from exc


class LineChannel:
    """Send commands and read reply lines on one port.

    Parameters
    ----------
    port : SerialPort
        An open port (from ``open_port``, or a test's scripted port).
    device : str
        Name used in errors and logs (``"balance"``...).
    eol : bytes
        Terminator appended to every command (CR LF for MT-SICS, LF for GRBL and TAPR/1).
    traffic : callable, optional
        Called with ``(device, ">" or "<", bytes)`` for every write and every line read:
        the hook for a raw-traffic log.
    max_line_bytes : int
        A longer run of bytes without a terminator is a ``ProtocolError`` (runaway stream).
    """

    def __init__(self, port: SerialPort, *, device: str, eol: bytes, traffic: TrafficHook | None = None,
                 max_line_bytes: int = MAX_LINE_BYTES) -> None:
        self.port, self.device, self.eol, self._traffic = port, device, eol, traffic
        self.max_line_bytes = max_line_bytes
        self.traffic_error: str | None = None  # why the traffic hook failed (it is then no longer called)
        self._buf = b""
        self._timeout_s: float | None = port.timeout

    def send_line(self, text: str) -> None:
        """Write ``text`` plus the terminator (``text`` must be ASCII without line breaks)."""
        self.send_bytes(text.encode("ascii") + self.eol)

    def send_bytes(self, data: bytes) -> None:
        """Write raw bytes (e.g. a GRBL real-time byte, which takes no terminator).

        The bytes go out first and are logged after: a log that cannot be written (a full disk
        under the raw log) must never hold back a stop or jog-cancel byte (see ``_record``).
        """
        if log.isEnabledFor(logging.DEBUG):  # (checked here: every exchange passes, and debug is rarely on)
            log.debug("%s > %r", self.device, data)
        try:
            self.port.write(data)
        except (serial.SerialException, OSError) as exc:
            self._record(">", data)
            raise PortError(f"{self.device}: write failed: {exc}") from exc
        if self._traffic is not None:
            self._record(">", data)

    def read_line(self, timeout_s: float, waiting_for: str) -> bytes:
        """Return the next non-empty line, without its terminator.

        ``timeout_s`` bounds each wait for more bytes; a terminator that has not arrived
        when a wait comes back empty raises ``DeviceTimeout`` naming ``waiting_for``.
        """
        self._set_timeout(timeout_s)
        while True:
            line = self._pop_line()
            if line is not None:
                if self._traffic is not None:
                    self._record("<", line)
                if log.isEnabledFor(logging.DEBUG):
                    log.debug("%s < %r", self.device, line)
                return line
            self._fill(timeout_s, waiting_for)

    def _record(self, direction: str, data: bytes) -> None:
        """Give ``data`` to the traffic hook; if the hook fails, remember why and stop calling it.

        Never raises: the exchange goes on (the procedure checks ``traffic_error`` after every
        reading and ends the run ``failed`` with it, after making the rig safe).
        """
        if self._traffic is None:
            return
        try:
            self._traffic(self.device, direction, data)
        except RecordingError as exc:  # the raw log says what failed, in the words the run's status keeps
            self.traffic_error = str(exc)
            self._traffic = None
            log.warning("%s: %s", self.device, exc)  # the run's outcome reports it, in one line
        except Exception as exc:  # any other failure of the hook, e.g. OSError ENOSPC: the device comes first
            self.traffic_error = f"{self.device}: raw traffic log failed: {exc}"
            self._traffic = None
            log.error("%s", self.traffic_error)

    def has_input(self) -> bool:
        """Return whether a complete or partial line is already waiting (no blocking)."""
        return bool(self._buf.strip(_TERMINATORS)) or self._in_waiting() > 0

    def discard_input(self, quiet_s: float = 0.0) -> bytes:
        """Drop everything received so far (resync), then whatever arrives within ``quiet_s``.

        Returns the dropped bytes, for the log.
        """
        dropped, self._buf = self._buf, b""
        dropped += self._read_available()
        if quiet_s > 0:
            self._set_timeout(quiet_s)
            while chunk := self._read(1):
                dropped += chunk + self._read_available()
        if dropped:
            log.debug("%s dropped %r", self.device, dropped)
        return dropped

    def close(self) -> None:
        """Close the port (errors on close are logged, not raised: we are leaving anyway)."""
        try:
            self.port.close()
        except (serial.SerialException, OSError) as exc:
            log.warning("%s: close failed: %s", self.device, exc)

    def _pop_line(self) -> bytes | None:
        buf = self._buf.lstrip(_TERMINATORS)
        match = _EOL.search(buf)
        if match is None:
            self._buf = buf
            return None
        self._buf = buf[match.end():]
        return buf[:match.start()]

    def _fill(self, timeout_s: float, waiting_for: str) -> None:
        waiting = self._in_waiting()
        chunk = self._read(max(1, waiting))
        if not chunk:
            raise DeviceTimeout(self.device, waiting_for, timeout_s, partial=self._buf)
        if not waiting:  # the wait ended with a first byte: what arrived with it is taken now, not after a pass
            chunk += self._read_available()
        self._buf += chunk
        if len(self._buf) > self.max_line_bytes:
            raw, self._buf = self._buf[:80], b""
            raise ProtocolError(self.device, f"no line terminator in {self.max_line_bytes} bytes", raw)

    def _read_available(self) -> bytes:
        waiting = self._in_waiting()
        return self._read(waiting) if waiting else b""

    def _read(self, size: int) -> bytes:
        try:
            return self.port.read(size)
        except (serial.SerialException, OSError) as exc:
            raise PortError(f"{self.device}: read failed: {exc}") from exc

    def _in_waiting(self) -> int:
        try:
            return self.port.in_waiting
        except (serial.SerialException, OSError) as exc:
            raise PortError(f"{self.device}: port lost: {exc}") from exc

    def _set_timeout(self, timeout_s: float) -> None:
        # Reconfiguring a real port costs a system call; only do it when the value changes.
        if timeout_s != self._timeout_s:
            self.port.timeout = timeout_s
            self._timeout_s = timeout_s
