"""Driver for the TAPR/1 tapper and column-height gauge controller (docs/protocols/tapr.md).

``TAP <n>`` is not idempotent, so a lost or garbled reply is never answered by tapping
again: the driver reads the controller's tap counter (``N?``) and compares it with the count
it expects.  Queries (``H?``, ``N?``, ``ID?``) are retried after a resync; a gauge that
reports ``ERR 3 gauge out of range`` is asked again a few times (a bead on the sensor, a
transient dropout) before the error is raised.
"""

from __future__ import annotations

import logging

from daq.errors import DeviceTimeout, ProtocolError
from daq.instruments.device import LineDevice
from daq.instruments.tapper import protocol as tapr
from daq.instruments.transport import LineChannel, TrafficHook
from daq.interfaces import Clock

log = logging.getLogger(__name__)

BAUDRATE = 115200
BUSY, GAUGE_OUT_OF_RANGE = "4", "3"
REJECTED = ("1", "2")  # unknown command / bad argument: our commands are valid, so a byte was corrupted


class TaprTapper(LineDevice):
    """The tapper/gauge controller.

    Parameters
    ----------
    channel : LineChannel
        The controller's channel (LF terminator).
    clock : Clock
        Used for the short waits between gauge retries.
    max_tap_s : float
        Upper bound on the duration of one tap, which sets the ``TAP n`` reply timeout.
    gauge_retries : int
        Extra ``H?`` tries after ``ERR 3`` before giving up.
    """

    DEVICE, EOL = tapr.DEVICE, tapr.EOL

    def __init__(self, channel: LineChannel, *, clock: Clock, reply_timeout_s: float = 2.0, max_tap_s: float = 1.0,
                 retries: int = 3, gauge_retries: int = 3) -> None:
        super().__init__(channel, reply_timeout_s=reply_timeout_s, retries=retries)
        self.clock, self.max_tap_s, self.gauge_retries = clock, max_tap_s, gauge_retries
        self._count: int | None = None  # taps the controller should have counted, once known

    @classmethod
    def open(cls, url: str, *, clock: Clock, baudrate: int = BAUDRATE, traffic: TrafficHook | None = None,
             max_tap_s: float = 1.0) -> TaprTapper:
        """Open the controller at ``url`` (115200 8N1) and return the driver (call ``connect`` next)."""
        channel = cls.open_channel(url, baudrate=baudrate, timeout_s=2.0, traffic=traffic)
        return cls(channel, clock=clock, max_tap_s=max_tap_s)

    def connect(self, *, ready_timeout_s: float = 2.5) -> dict[str, str]:
        """Wait for ``TAPR/1 ready`` (printed after the DTR reset on open) and read the identity."""
        try:
            while not tapr.is_ready(self.channel.read_line(ready_timeout_s, waiting_for="'TAPR/1 ready'")):
                pass
        except DeviceTimeout:
            log.info("tapper: no 'TAPR/1 ready' on open (no reset on DTR); carrying on")
        ident = self._query("ID?", tapr.parse_ident)
        return {"model": ident.model, "version": ident.version, "serial": ident.serial}

    def reset_count(self) -> None:
        """Reset the controller's tap counter (``N0``)."""
        self._query("N0", lambda line: tapr.parse_ok(line, "N0"))
        self._count = 0

    def tap_count(self) -> int:
        """Measure the taps counted by the controller since power-up or ``N0``."""
        return self._query("N?", tapr.parse_count)

    def tap(self, n: int) -> int:
        """Tap ``n`` times (1..200); return the taps given, once the controller reports them done.

        The count returned differs from ``n`` only if the command was corrupted on the way
        and the controller executed another count: it is what the tube really got.
        """
        command = tapr.encode_tap(n)  # validates n before anything is sent
        for attempt in range(self.retries + 1):
            before = self._count
            self.channel.send_bytes(command)
            try:
                given = tapr.parse_tap(self.channel.read_line(self.reply_timeout_s + n * self.max_tap_s,
                                                              waiting_for=f"tapper 'TAP {n}'"), n)
            except tapr.TapperError as exc:
                if exc.code not in REJECTED or attempt == self.retries:
                    raise
                self._note_retry(exc, "the command was rejected unexecuted; sending it again")
                continue
            except (ProtocolError, DeviceTimeout) as exc:
                given = self._taps_from_counter(n, before, exc)
                if given == 0 and attempt < self.retries:
                    continue  # the command never arrived: nothing was tapped, send it again
            if given != n:
                log.warning("tapper: asked for %d taps, the controller gave %d", n, given)
            self._count = None if before is None else before + given
            return given
        raise AssertionError("unreachable")

    def height_mm(self) -> float:
        """Measure the column height in mm (``H?``), asking again after transient gauge errors."""
        for attempt in range(self.gauge_retries + 1):
            try:
                return self._query("H?", tapr.parse_height_mm)
            except tapr.TapperError as exc:
                if exc.code != GAUGE_OUT_OF_RANGE or attempt == self.gauge_retries:
                    raise
                log.warning("tapper: %s; asking the gauge again", exc)
                self.link_stats.count()
                self.clock.sleep(0.2)
        raise AssertionError("unreachable")

    def stop(self) -> None:
        """Abort a tap sequence (``STOP``) and consume the replies up to ``OK STOP``.

        Safe to call at any time, also after an interrupted exchange: stale lines (the
        pending ``ERR 5 stopped after <k>``, a late ``OK TAP n``) are skipped.
        """
        self._count = None  # a stopped sequence leaves the count unknown until reset
        self.channel.discard_input()
        self.channel.send_bytes(tapr.encode("STOP"))
        for _ in range(3):
            line = self.channel.read_line(self.reply_timeout_s, waiting_for="tapper 'STOP'")
            if line.strip() == b"OK STOP":
                return
            log.info("tapper: skipped %r while stopping", line)
        raise ProtocolError(tapr.DEVICE, "no 'OK STOP' after STOP", line)

    def _query(self, command: str, parse):
        def once():
            self.channel.send_bytes(tapr.encode(command))
            try:
                return parse(self.channel.read_line(self.reply_timeout_s, waiting_for=f"tapper {command!r}"))
            except tapr.TapperError as exc:
                if exc.code in REJECTED:  # corrupted on the way in: retried like a garbled reply
                    raise ProtocolError(tapr.DEVICE, f"{command!r} rejected: {exc.detail}") from exc
                raise

        return self.retried(once, command)

    def _taps_from_counter(self, n: int, before: int | None, exc: Exception) -> int:
        """The TAP reply was lost or garbled: the counter says how many taps were given."""
        self._note_retry(exc, "reading the tap counter")
        self.channel.discard_input(0.05)
        count = self._count_when_idle(n)
        if before is None or not 0 <= count - before <= tapr.TAPS_MAX:
            raise ProtocolError(tapr.DEVICE, f"reply to 'TAP {n}' lost and the taps given cannot be told "
                                f"(counter reads {count}, before {before})") from exc
        return count - before

    def _note_retry(self, exc: Exception, action: str) -> None:
        log.warning("tapper: %s; %s", exc, action)
        self.link_stats.count()

    def _count_when_idle(self, n: int) -> int:
        # A reply lost mid-sequence: the controller may still be tapping (ERR 4 busy).
        deadline = self.clock.monotonic() + n * self.max_tap_s + self.reply_timeout_s
        while True:
            try:
                return self.tap_count()
            except tapr.TapperError as exc:
                if exc.code != BUSY or self.clock.monotonic() > deadline:
                    raise
                self.clock.sleep(0.2)
