"""A writer waiting for another connection's write lock: it gets it once released, or fails as SQLite does.

Real SQLite files; the other writer is a plain ``sqlite3`` connection holding ``BEGIN IMMEDIATE``.
"""

from __future__ import annotations

import sqlite3
import threading

import pytest
from sqlalchemy import text
from sqlalchemy.exc import OperationalError

from daq.store import engine as store_engine
from daq.store import make_engine
from daq.store.engine import for_writing


def _hold_lock(path) -> sqlite3.Connection:
    other = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    other.execute("BEGIN IMMEDIATE")  # the write lock, as another bench's commit holds it
    return other


def test_a_writer_gets_the_lock_once_the_other_releases_it_and_its_busy_timeout_is_kept(tmp_path):
    path = tmp_path / "runs.db"
    engine = for_writing(make_engine(f"sqlite:///{path}"))
    other = _hold_lock(path)
    other.execute("INSERT INTO meta (key, value) VALUES ('other', 'first')")
    release = threading.Timer(0.05, lambda: other.execute("COMMIT"))
    release.start()
    try:
        with engine.begin() as conn:  # waits for the other's commit, then writes after it
            conn.execute(text("INSERT INTO meta (key, value) VALUES ('writer', 'second')"))
            busy_ms = conn.exec_driver_sql("PRAGMA busy_timeout").scalar()
    finally:
        release.join()
        other.close()
    assert busy_ms == store_engine.BUSY_TIMEOUT_MS  # the statements inside still wait as SQLite waits
    with engine.connect() as conn:
        rows = dict(conn.execute(text("SELECT key, value FROM meta WHERE key IN ('other', 'writer')")).all())
    assert rows == {"other": "first", "writer": "second"}


def test_a_lock_held_past_the_busy_timeout_fails_the_transaction_as_sqlite_would(tmp_path, monkeypatch):
    monkeypatch.setattr(store_engine, "BUSY_TIMEOUT_MS", 100)
    path = tmp_path / "runs.db"
    engine = for_writing(make_engine(f"sqlite:///{path}"))
    other = _hold_lock(path)
    try:
        with pytest.raises(OperationalError, match="database is locked"), engine.begin() as conn:
            conn.execute(text("INSERT INTO meta (key, value) VALUES ('writer', 'never')"))
    finally:
        other.execute("ROLLBACK")
        other.close()
    with engine.begin() as conn:  # the connection is usable again, with its busy timeout back
        assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() == 100
        assert conn.execute(text("SELECT count(*) FROM meta WHERE key = 'writer'")).scalar() == 0
