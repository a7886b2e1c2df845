"""Bounded retries with resync, for idempotent exchanges only.

A transmission error reported by the device (MT-SICS ``ET``), a garbled reply
(``ProtocolError``) or a lost reply (``DeviceTimeout``) are worth one or two more tries of
a command that is safe to repeat (a reading, a status query): drop whatever is in the input
buffer, wait a short quiet time for stragglers, send again.  Commands with effects (a tap, a
move) are never blindly resent; their drivers find out what happened instead.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

from daq.errors import DeviceError, DeviceTimeout, ProtocolError
from daq.instruments.transport import LineChannel

log = logging.getLogger(__name__)
T = TypeVar("T")

RETRYABLE = (ProtocolError, DeviceTimeout)


@dataclass
class LinkStats:
    """A link's statistics for the run's record: ``recovered``, the faults recovered from.

    A fault is recovered by a resend (a line refused as corrupted, a reply lost or garbled) or by
    a check (a position or a count read back instead of repeating a command with effects).
    """

    recovered: int = 0

    def count(self) -> None:
        """Note one fault recovered from."""
        self.recovered += 1


def is_retryable(exc: Exception) -> bool:
    """Return whether ``exc`` is a link fault (not a device refusal) worth a resend."""
    if isinstance(exc, DeviceError):
        return exc.is_transmission_error
    return isinstance(exc, RETRYABLE)


def with_retries(attempt: Callable[[], T], *, channel: LineChannel, retries: int, quiet_s: float,
                 what: str, stats: LinkStats | None = None) -> T:
    """Run ``attempt`` up to ``1 + retries`` times, resyncing ``channel`` between tries.

    ``stats`` counts each retry, for the run's link statistics.
    The last error is re-raised unchanged when every try failed.
    """
    for n in range(retries + 1):
        try:
            return attempt()
        except (DeviceError, ProtocolError, DeviceTimeout) as exc:
            if n == retries or not is_retryable(exc):
                raise
            log.warning("%s: %s; resync and retry (%d of %d)", what, exc, n + 1, retries)
            channel.discard_input(quiet_s)
            if stats is not None:
                stats.count()
    raise AssertionError("unreachable")
