"""Database URL resolution and engine creation with the pragmas that keep data safe.

SQLite (the default) is opened in WAL mode with ``synchronous=FULL`` (each commit survives
power loss, storage permitting), a busy timeout so that the service can read while ``daq``
writes, and foreign keys on.  The pragmas are set on every pooled connection through a
``connect`` event.  Any other SQLAlchemy URL (e.g. PostgreSQL) is used as given.
"""

from __future__ import annotations

import os
from datetime import UTC, datetime

from sqlalchemy import Engine, create_engine, event, select, text
from sqlalchemy.orm import Session

from .schema import SCHEMA_VERSION, Base, Meta

DB_ENV_VAR = "SILOLAB_DB"
DEFAULT_DB_URL = "sqlite:///silolab.db"
BUSY_TIMEOUT_MS = 10_000


def resolve_db_url(explicit: str | None = None) -> str:
    """Return the database URL: ``explicit`` (``--db``), else $SILOLAB_DB, else ./silolab.db."""
    if explicit:
        return explicit
    return os.environ.get(DB_ENV_VAR) or DEFAULT_DB_URL


def make_engine(url: str, *, create: bool = True) -> Engine:
    """Return an engine for ``url``; with ``create`` the tables are created if missing."""
    engine = create_engine(url)
    if engine.dialect.name == "sqlite":
        event.listen(engine, "connect", _sqlite_pragmas)
    if create:
        _create_schema(engine)
    return engine


# Any 64-bit key, the same in every process: serialises schema creation on PostgreSQL.
_SCHEMA_LOCK_KEY = 0x5110_1AB0


def _create_schema(engine: Engine) -> None:
    """Create missing tables and the schema-version row, once, even with several writers starting
    together: PostgreSQL does not serialise concurrent CREATE TABLE (two rigs starting at the same
    moment collide on its catalog), so there a transaction-level advisory lock is taken first.
    SQLite serialises writers by itself."""
    with engine.begin() as conn:
        if engine.dialect.name == "postgresql":
            conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": _SCHEMA_LOCK_KEY})
        Base.metadata.create_all(conn)
        with Session(bind=conn) as session:
            if session.scalar(select(Meta).where(Meta.key == "schema_version")) is None:
                session.add(Meta(key="schema_version", value=str(SCHEMA_VERSION)))
                session.flush()


def utc_now() -> datetime:
    """Return the current UTC time as a naive datetime (the store's timestamp convention)."""
    return datetime.now(UTC).replace(tzinfo=None)


def _sqlite_pragmas(dbapi_connection, _record) -> None:  # type: ignore[no-untyped-def]
    cursor = dbapi_connection.cursor()
    cursor.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA synchronous=FULL")
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.close()
