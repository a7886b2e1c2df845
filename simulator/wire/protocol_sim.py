"""pyserial URL handler: ``serial.serial_for_url("sim://RIG/DEVICE?scene=SCENE&seed=N")``.

``import simulator`` adds ``"simulator.wire"`` to ``serial.protocol_handler_packages``, so pyserial
finds this module for the ``sim`` scheme. The port behaves like a real one where a driver can
tell: reads return what has arrived within the timeout (possibly less, possibly ``b""``),
``in_waiting`` counts what is there, a wrong baud rate yields garbage, opening the port
toggles DTR (resetting GRBL and the tapper board), one port per device at a time.

Time: a read that cannot be satisfied from bytes already produced advances the rig's
simulated clock to when the device produces them, but never past the port's ``timeout``
(taken as simulated seconds); in realtime rigs the same waits pass on the wall clock.
``timeout=None`` waits up to a simulated day, then raises (a real port would hang).
"""

from __future__ import annotations

from collections.abc import Callable

from serial.serialutil import LF, PortNotOpenError, SerialBase, SerialException, to_bytes

from ..rig import PortBusy, Rig, RigClosed, RigMismatch, join_rig
from ..scenes.spec import SceneError
from .link import Link, LinkDead
from .urls import SimUrlError, parse_sim_url

FOREVER_S = 86400.0  # what timeout=None means in simulated time


class Serial(SerialBase):
    """A serial port on a simulated device (see the module docstring)."""

    is_open: bool  # set by SerialBase.__init__ (pyserial has no type hints)
    BAUDRATES = (600, 1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400)

    def __init__(self, *args, **kwargs) -> None:
        self._rig: Rig | None = None
        self._link: Link | None = None
        self._last_dtr = False
        super().__init__(*args, **kwargs)

    # -- open / close ---------------------------------------------------------------------
    def open(self) -> None:
        """Open the port: find or create the rig, attach to the device, toggle DTR."""
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        try:
            url = parse_sim_url(self._port)
            self._rig = join_rig(url.rig, url.scene, url.seed, url.realtime)
            self._link = self._rig.attach(url.device, self, baudrate=self._checked_baud(), dtr=self._dtr_state)
        except (SimUrlError, RigMismatch, SceneError, PortBusy, RigClosed, ValueError) as exc:
            raise SerialException(f"could not open port {self._port}: {exc}") from None
        self._last_dtr = self._dtr_state
        self.is_open = True

    def close(self) -> None:
        """Close the port (the device stays powered; what it sends meanwhile is lost)."""
        if self.is_open and self._rig is not None and self._link is not None:
            with self._rig.lock:
                if self._link.port is self:
                    self._link.detach()
        self.is_open = False

    def _checked_baud(self) -> int:
        if not isinstance(self._baudrate, int) or self._baudrate <= 0:
            raise ValueError(f"invalid baudrate: {self._baudrate!r}")
        return self._baudrate

    def _reconfigure_port(self, force_update: bool = False) -> None:
        """Apply a changed baud rate (bytesize, parity, stop bits are accepted as they are)."""
        if self.is_open and self._rig is not None and self._link is not None:
            with self._rig.lock:
                self._link.set_host_baud(self._checked_baud())

    # -- data -------------------------------------------------------------------------------
    @property
    def in_waiting(self) -> int:
        """Bytes that have arrived and not been read."""
        rig, link = self._rig, self._link  # (_live, inline: this and read run several times per reply)
        if not self.is_open or rig is None or link is None:
            raise PortNotOpenError()
        with rig.lock:
            if rig.sim_clock.realtime:
                rig.sim_clock.catch_up()
            return len(link.rx)

    def read(self, size: int = 1) -> bytes:
        """Read up to ``size`` bytes, waiting at most ``timeout`` simulated seconds."""
        rig, link = self._rig, self._link
        if not self.is_open or rig is None or link is None:
            raise PortNotOpenError()
        clock = rig.sim_clock
        with rig.lock:  # bytes already there (the rest of a line after its first byte): no waiting
            if clock.realtime:
                clock.catch_up()
            self._check(link)
            rx = link.rx
            if len(rx) >= size or self._timeout == 0:
                return link.take(size)
            deadline = clock.now_s + (FOREVER_S if self._timeout is None else self._timeout)
        self._advance(lambda: len(rx) >= size, rig, link, deadline)
        with rig.lock:
            return link.take(size)

    def read_until(self, expected: bytes = LF, size: int | None = None) -> bytes:
        """Read up to and including ``expected`` (or ``size`` bytes), within ``timeout``."""
        rig, link = self._live()
        expected = to_bytes(expected)

        def ready() -> bool:
            return link.rx.find(expected) >= 0 or (size is not None and len(link.rx) >= size)

        self._wait_for(ready, rig, link)
        with rig.lock:
            end = link.rx.find(expected)
            n = len(link.rx) if end < 0 else end + len(expected)
            return link.take(n if size is None else min(n, size))

    def readline(self, size: int = -1) -> bytes:
        """Read one line ending in LF (within ``timeout``)."""
        return self.read_until(LF, None if size is None or size < 0 else size)

    def write(self, data: bytes) -> int:
        """Send ``data`` to the device; returns the number of bytes written."""
        rig, link = self._live()
        data = to_bytes(data)
        with rig.lock:
            if rig.sim_clock.realtime:
                rig.sim_clock.catch_up()
            try:
                link.host_write(data)
            except LinkDead as exc:
                raise SerialException(str(exc)) from None
        return len(data)

    def flush(self) -> None:
        """Nothing is buffered on the host side."""

    def reset_input_buffer(self) -> None:
        """Discard bytes that have arrived and not been read."""
        rig, link = self._live()
        with rig.lock:
            rig.sim_clock.catch_up()
            link.rx.clear()

    def reset_output_buffer(self) -> None:
        """Nothing waits in the host's output buffer (writes reach the line at once)."""

    @property
    def out_waiting(self) -> int:
        """Always 0."""
        return 0

    def _wait_for(self, ready: Callable[[], bool], rig: Rig, link: Link) -> None:
        """Advance the rig's clock event by event until ``ready()`` or the port's timeout.

        The rig lock is held for each step only, never across a wall-clock sleep (realtime
        rigs), so other threads can use the rig's other ports meanwhile.
        """
        clock = rig.sim_clock
        with rig.lock:
            clock.catch_up()
            self._check(link)
            if ready() or self._timeout == 0:
                return
            deadline = clock.now_s + (FOREVER_S if self._timeout is None else self._timeout)
        self._advance(ready, rig, link, deadline)

    def _advance(self, ready: Callable[[], bool], rig: Rig, link: Link, deadline: float) -> None:
        """The waiting part of ``_wait_for``: event by event up to ``deadline`` (simulated s)."""
        clock = rig.sim_clock
        while True:
            with rig.lock:
                nxt = clock.next_event_s()
                target = deadline if nxt is None or nxt > deadline else nxt
                if not clock.realtime:  # simulated time: advance and look in one hold of the lock
                    clock.advance_to(target)
                    if self._arrived(ready, link, target >= deadline):
                        return
                    continue
            clock.wait_until(target)  # realtime: outside the lock
            with rig.lock:
                clock.catch_up()
                if self._arrived(ready, link, target >= deadline):
                    return

    def _arrived(self, ready: Callable[[], bool], link: Link, at_deadline: bool) -> bool:
        """Whether a wait is over: ``ready()``, or the deadline reached (``timeout=None`` then raises)."""
        self._check(link)
        if ready():
            return True
        if at_deadline:
            if self._timeout is None:
                raise SerialException(f"{self._port}: nothing arrived in {FOREVER_S:g} s of simulated "
                                      "time (timeout=None would wait forever)")
            return True
        return False

    def _check(self, link: Link) -> None:
        if link.dead_reason is not None:  # (Link.check_alive, without raising and converting LinkDead)
            raise SerialException(link.dead_reason)

    def _live(self) -> tuple[Rig, Link]:
        if not self.is_open or self._rig is None or self._link is None:
            raise PortNotOpenError()
        return self._rig, self._link

    # -- modem lines ---------------------------------------------------------------------------
    def _update_dtr_state(self) -> None:
        """Asserting DTR resets the Arduino-style boards (stepper, tapper), as on hardware."""
        if self.is_open and self._rig is not None and self._link is not None:
            with self._rig.lock:
                if self._dtr_state and not self._last_dtr:
                    self._rig.sim_clock.catch_up()
                    self._link.device.dtr_reset()
                self._last_dtr = self._dtr_state

    def _update_rts_state(self) -> None:
        """RTS is not wired on these devices."""

    def _update_break_state(self) -> None:
        """A break condition is ignored."""

    @property
    def cts(self) -> bool:
        """Clear To Send (always asserted)."""
        return True

    @property
    def dsr(self) -> bool:
        """Data Set Ready (always asserted)."""
        return True

    @property
    def ri(self) -> bool:
        """Ring Indicator (never)."""
        return False

    @property
    def cd(self) -> bool:
        """Carrier Detect (always asserted)."""
        return True

    def cancel_read(self) -> None:
        """Reads never block for real in simulated time."""

    def cancel_write(self) -> None:
        """Writes never block."""

