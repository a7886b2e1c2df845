"""What every line-protocol driver shares: its channel, its retry policy and its link statistics.

The balance (MT-SICS), stepper (GRBL) and tapper (TAPR/1) drivers each speak one protocol on
one ``LineChannel``.  Opening the port with the protocol's line settings, resending an exchange
that is safe to repeat (``daq/instruments/retry.py``), counting the link faults recovered from
(reported with every run) and closing the port are the same for the three and live here; what
a device's commands mean, and how a command with effects is checked instead of resent, stays in
its own driver.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar, TypeVar

from daq.instruments.retry import LinkStats, with_retries
from daq.instruments.transport import LineChannel, TrafficHook, open_port

T = TypeVar("T")


class LineDevice:
    """Base of the drivers: ``channel``, ``reply_timeout_s``, ``retries`` and ``link_stats``.

    Parameters
    ----------
    channel : LineChannel
        The device's channel (from ``open_channel``, or a test's scripted port).
    reply_timeout_s : float
        Longest wait for one reply line, s (on a simulated rig: simulated seconds).
    retries : int
        Extra tries of an exchange that is safe to repeat, after a link fault.
    """

    DEVICE: ClassVar[str]  # name in errors, logs and the traffic log ("balance", ...)
    EOL: ClassVar[bytes]  # the protocol's line terminator
    RESYNC_QUIET_S: ClassVar[float] = 0.05  # quiet time for stragglers before a resend

    def __init__(self, channel: LineChannel, *, reply_timeout_s: float, retries: int) -> None:
        self.channel, self.reply_timeout_s, self.retries = channel, reply_timeout_s, retries
        self.link_stats = LinkStats()  # reported with the run

    @classmethod
    def open_channel(cls, url: str, *, baudrate: int, timeout_s: float, traffic: TrafficHook | None) -> LineChannel:
        """Open the port at ``url`` (8N1 at ``baudrate``) and frame the protocol's lines on it."""
        port = open_port(url, baudrate=baudrate, timeout_s=timeout_s)
        return LineChannel(port, device=cls.DEVICE, eol=cls.EOL, traffic=traffic)

    def retried(self, attempt: Callable[[], T], what: str) -> T:
        """Run ``attempt`` (an exchange safe to repeat), resyncing and resending after a link fault."""
        return with_retries(attempt, channel=self.channel, retries=self.retries, quiet_s=self.RESYNC_QUIET_S,
                            what=f"{self.DEVICE} {what}", stats=self.link_stats)

    def close(self) -> None:
        """Close the port."""
        self.channel.close()
