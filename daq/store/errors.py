"""Errors of the run store: each one is reported in one line that names the database (password hidden)."""

from __future__ import annotations

from daq.errors import DaqError


class StoreError(DaqError):
    """The run store cannot be used as asked (CLI exit code 1, HTTP 503)."""


class StoreUnavailable(StoreError):
    """The URL names no usable database: bad URL, missing driver, unreachable server, no such file."""


class StoreUrlError(StoreUnavailable):
    """The URL itself is wrong: not a URL, an unknown database kind, a driver not installed (usage error)."""


class StoreDamaged(StoreError):
    """The file is not a database, or ``PRAGMA quick_check`` finds it damaged: nothing is written to it."""


class NotAStore(StoreError):
    """The database holds no silolab store: another program's tables, or (for reading) no tables at all."""

    def __init__(self, message: str, *, empty: bool) -> None:
        super().__init__(message)
        self.empty = empty  # no tables at all: a store may still be created in it


class StoreFileChanged(StoreError):
    """The SQLite file was deleted or replaced under an open engine: commits would go to a lost inode."""


class StoreReadOnly(StoreError):
    """A write was asked of a store opened read-only."""


class RunNotFound(LookupError):
    """No run with that id in the store (CLI: a usage error; HTTP 404, ``run N not found``)."""

    def __init__(self, run_id: int) -> None:
        self.run_id = run_id
        super().__init__(f"no run {run_id} in the store")
