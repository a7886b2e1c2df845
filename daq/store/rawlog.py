"""A JSON Lines log of every byte exchanged with the devices: the backup beside the database.

docs/protocols/data-safety.md, 'Raw log': every line sent or received, timestamped, appended to a file that is
flushed to the operating system at every line (so it survives a crash or kill -9 of the
process) and fsync'ed at least every ``fsync_interval_s`` (so at most that much is lost on a
power cut).  From it a run can be rebuilt if the database is lost, and tests check that
the database holds a prefix of it.  One object per line::

    {"t_utc": "2026-12-13T10:00:00.123456", "dev": "balance", "dir": "<", "data": "S S      52.104 g"}

``dir`` is ``>`` for host to device, ``<`` for device to host; ``data`` is the bytes
decoded as Latin-1 (so every byte, even a corrupted one, round-trips), without the line
terminator for received lines.
"""

from __future__ import annotations

import errno
import json
import os
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

from daq.errors import RecordingError


class RawLogFailed(RecordingError):
    """The raw log could not be written (a full disk, an I/O error): the run stops, and says so.

    The message is the run's stored reason, e.g. ``raw log: no space left on /data/x.db.raw/run.jsonl``.
    """


def describe_failure(path: Path, exc: OSError) -> str:
    """Return the one-line reason for ``exc`` met writing the raw log at ``path``."""
    if exc.errno == errno.ENOSPC:
        return f"raw log: no space left on {path}"
    what = (exc.strerror or str(exc) or type(exc).__name__).lower()
    return f"raw log: {what} on {path}"


class RawLog:
    """Append-only raw traffic log; use the instance as a ``LineChannel`` traffic hook.

    Parameters
    ----------
    path : Path
        The file, created with its parent directory at the first record (so a rig that never
        answered leaves no empty folder); appended to if it exists.
    fsync_interval_s : float
        Longest wall-clock time between fsyncs.
    """

    def __init__(self, path: Path, *, fsync_interval_s: float = 1.0,
                 wall_clock: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        _check_can_create(self.path.parent)
        self._file: TextIO | None = None  # opened at the first record: no empty files
        self.fsync_interval_s, self._wall = fsync_interval_s, wall_clock
        self._last_sync = wall_clock()
        self.failure: str | None = None  # why the log stopped being written (it is then closed for good)

    def __call__(self, device: str, direction: str, data: bytes) -> None:
        """Record one exchange (the ``TrafficHook`` signature)."""
        self.note({"dev": device, "dir": direction, "data": data.decode("latin-1")})

    def note(self, record: dict[str, Any]) -> None:
        """Append any JSON-able record (e.g. ``{"event": "run", "run_id": 12}``), timestamped.

        Raises ``RawLogFailed`` (one line naming the file) if it cannot be written, and for every
        record after that: a log with a hole in it is no longer a record of the run.
        """
        if self.failure is not None:
            raise RawLogFailed(self.failure)
        stamp = datetime.now(UTC).replace(tzinfo=None).isoformat()
        try:
            if self._file is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._file = open(self.path, "a", encoding="utf-8")  # kept open for the life of the log
            self._file.write(json.dumps({"t_utc": stamp, **record}) + "\n")
            self._file.flush()
            if self._wall() - self._last_sync >= self.fsync_interval_s:
                os.fsync(self._file.fileno())
                self._last_sync = self._wall()
        except OSError as exc:
            self.failure = describe_failure(self.path, exc)
            self._abandon()
            raise RawLogFailed(self.failure) from None

    def _abandon(self) -> None:
        """Close the file after a failed write; what is still buffered cannot be written either."""
        if self._file is not None and not self._file.closed:
            try:
                self._file.close()
            except OSError:
                pass

    def close(self) -> None:
        """Sync and close the file (nothing to do after a failure: it was closed then)."""
        if self._file is not None and not self._file.closed:
            try:
                self._file.flush()
                os.fsync(self._file.fileno())
            finally:  # a full disk: the file is still closed (what could not be written is lost anyway)
                try:
                    self._file.close()
                except OSError:
                    pass


def _check_can_create(folder: Path) -> None:
    """Raise ``PermissionError`` now if ``folder`` could not be created or written later."""
    probe = folder.resolve()
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise PermissionError(13, "Permission denied", str(probe))


def default_raw_log_dir(db_url: str) -> Path | None:
    """Return ``<db file>.raw/`` beside a SQLite file database, else None (no obvious place)."""
    prefix = "sqlite:///"
    if not db_url.startswith(prefix) or db_url in (prefix, "sqlite://") or ":memory:" in db_url:
        return None
    db_path = Path(db_url[len(prefix):].split("?", 1)[0])
    return db_path.with_name(db_path.name + ".raw")
