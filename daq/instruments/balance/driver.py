"""Driver for an MT-SICS balance (the balance under the bottom plate).

One command at a time, each answered by one line (docs/protocols/mt-sics.md).  Readings (``SI``,
``S``) and identity queries are idempotent, so link faults (``ET``, a garbled or lost reply)
are retried a bounded number of times after a resync; zero and tare are not retried.
"""

from __future__ import annotations

import logging

from daq.errors import DeviceError, DeviceTimeout, ProtocolError, WrongDevice
from daq.instruments.balance import protocol as sics
from daq.instruments.device import LineDevice
from daq.instruments.transport import LineChannel, TrafficHook

log = logging.getLogger(__name__)

BAUDRATE = 9600


class MtSicsBalance(LineDevice):
    """An MT-SICS balance on a line channel.

    Parameters
    ----------
    channel : LineChannel
        The balance's channel (CR LF terminator).
    reply_timeout_s : float
        Longest wait for the reply to an immediate command (``SI``, ``I4``...).
    stable_timeout_s : float
        Longest wait for ``S`` / ``Z`` / ``T``, which wait for stability on the balance.
    retries : int
        Resends after a link fault, for idempotent commands.  A relaxation reads the balance
        hundreds of times per fill, so a link that loses a few per cent of its lines must
        not end the fill: five tries make a lost reading rarer than one in a million.
    """

    DEVICE, EOL = sics.DEVICE, sics.EOL
    url: str | None = None  # the port it was opened on (``open``), named when the wrong device answers

    def __init__(self, channel: LineChannel, *, reply_timeout_s: float = 2.0, stable_timeout_s: float = 10.0,
                 retries: int = 4) -> None:
        super().__init__(channel, reply_timeout_s=reply_timeout_s, retries=retries)
        self.stable_timeout_s = stable_timeout_s

    @classmethod
    def open(cls, url: str, *, baudrate: int = BAUDRATE, traffic: TrafficHook | None = None,
             reply_timeout_s: float = 2.0, stable_timeout_s: float = 10.0) -> MtSicsBalance:
        """Open the balance at ``url`` (9600 8N1 by default) and return the driver."""
        channel = cls.open_channel(url, baudrate=baudrate, timeout_s=reply_timeout_s, traffic=traffic)
        balance = cls(channel, reply_timeout_s=reply_timeout_s, stable_timeout_s=stable_timeout_s)
        balance.url = url
        return balance

    def identify(self) -> dict[str, str]:
        """Measure the balance's identity: ``I2`` (type, capacity), ``I3`` (software), ``I4`` (serial).

        The first exchange with a device: a reply that is not MT-SICS names the port, and says so
        when a GRBL controller answers (the balance and stepper ports swapped)."""
        ident = {}
        port = f"the port {self.url}" if self.url else "the balance's port"
        for command, key in (("I2", "model"), ("I3", "software"), ("I4", "serial")):
            heard: list[bytes] = []  # what each try's timeout received: the garbage shows on the first only

            def once(command: str = command, heard: list[bytes] = heard) -> tuple[str, ...]:
                try:
                    return self._once(command, sics.parse_text, self.reply_timeout_s)
                except DeviceTimeout as exc:
                    heard.append(exc.partial)
                    raise
                except ProtocolError as exc:  # a GRBL's answer is no link fault: said at once, not retried
                    if sics.looks_like_grbl(exc.raw):
                        raise WrongDevice(self.DEVICE, f"{port} is answered by a GRBL stepper controller, not an "
                                          f"MT-SICS balance (its reply to {command!r}); are the balance and "
                                          "stepper ports swapped?", exc.raw) from None
                    raise

            try:
                ident[key] = " ".join(self.retried(once, command))
            except ProtocolError as exc:
                raise ProtocolError(self.DEVICE, f"{port}: {str(exc).removeprefix(self.DEVICE + ': ')}") from None
            except DeviceTimeout as exc:
                # Bytes >= 0x80 are what a UART makes of a device talking at another baud rate: a
                # GRBL (115200) or tapper on the balance's port (9600) reads as exactly that.
                garbled = any(b >= 0x80 for partial in heard for b in partial)
                hint = (" (bytes >= 0x80 received: a device at another baud rate; the balance talks at 9600 "
                        "baud: are the ports swapped?)" if garbled else "")
                where = f"{command!r} on the port {self.url}" if self.url else f"{command!r}"
                raise DeviceTimeout(self.DEVICE, where + hint, exc.timeout_s, exc.partial) from None
        return ident

    def read_mass(self) -> sics.Weight:
        """Measure the mass now, stable or not (``SI``)."""
        return self._query("SI", sics.parse_weight, self.reply_timeout_s)

    def read_stable_mass(self) -> sics.Weight:
        """Measure the stable mass (``S``: the balance waits for stability; ``S I`` if it never comes)."""
        return self._query("S", sics.parse_weight, self.stable_timeout_s)

    def zero(self) -> None:
        """Zero the balance once stable (``Z``)."""
        self._once("Z", sics.parse_ack, self.stable_timeout_s)

    def clear_tare(self) -> None:
        """Clear any tare (``TAC``), so that readings are gross minus zero; a level-0 balance without
        ``TAC`` (``ES``) is reset with ``@`` instead, which clears the tare too."""
        try:
            self._query("TAC", sics.parse_ack, self.reply_timeout_s)
        except DeviceError as exc:
            if exc.code != "ES":
                raise
            self.reset()

    def tare(self) -> float:
        """Tare once stable (``T``) and return the tare in grams."""
        return self._once("T", sics.parse_tare, self.stable_timeout_s)

    def reset(self) -> str:
        """Reset (``@``): cancel pending commands and streams, clear the tare; return the serial number."""
        return " ".join(self._query("@", sics.parse_text, self.reply_timeout_s))

    def _query(self, command: str, parse, timeout_s: float):
        return self.retried(lambda: self._once(command, parse, timeout_s), command)

    def _once(self, command: str, parse, timeout_s: float):
        self.channel.send_bytes(sics.encode(command))
        line = self.channel.read_line(timeout_s, waiting_for=f"balance {command!r}")
        return parse(line, command)

