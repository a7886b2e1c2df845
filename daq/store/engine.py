"""Database URL resolution and engine creation with the settings that keep data safe.

SQLite (the default):

* ``journal_mode=WAL`` (set once when the store is opened for writing; it is persistent),
  ``synchronous=FULL`` (each commit survives power loss, storage permitting), a busy
  timeout, and foreign keys on every connection (a ``connect`` event);
* transactions are ours, not pysqlite's: the driver's own transaction handling is switched
  off and SQLAlchemy emits ``BEGIN`` itself (SQLAlchemy's documented recipe for pysqlite), so a
  SAVEPOINT or a rolled-back transaction means what it says.  Writers use ``for_writing(engine)``,
  whose transactions start with ``BEGIN IMMEDIATE``: the write lock is taken at the start, so
  two writers queue on the busy timeout instead of one failing half-way with "database is
  locked" (a deferred transaction that read first cannot wait for the lock).  Plain
  transactions stay deferred: in WAL mode a reader never waits for a writer, and a reader
  that lingers blocks nobody;
* the engine knows its file: the device and inode of the path are recorded when it is
  opened and compared at every ``BEGIN`` and commit, so a file deleted or replaced under a
  running writer raises ``StoreFileChanged`` instead of committing into a lost inode;
* ``read_only`` opens the file with ``mode=ro`` and writes nothing, not even the schema.

Any other SQLAlchemy URL (e.g. PostgreSQL) is used as given.  Every failure to open is a
``StoreError`` with one line naming the database, password hidden (``redact_url``).
"""

from __future__ import annotations

import os
import re
import stat
import weakref
from datetime import UTC, datetime
from pathlib import Path
from typing import Literal
from urllib.parse import quote

from sqlalchemy import Engine, create_engine, event, inspect, select, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError, DBAPIError, NoSuchModuleError
from sqlalchemy.orm import Session

from .errors import NotAStore, StoreDamaged, StoreError, StoreFileChanged, StoreUnavailable, StoreUrlError
from .schema import SCHEMA_VERSION, Base, Meta

DB_ENV_VAR = "SILOLAB_DB"
DEFAULT_DB_URL = "sqlite:///silolab.db"
BUSY_TIMEOUT_MS = 10_000
PG_CONNECT_TIMEOUT_S = 10  # an unreachable server fails in seconds, not after the TCP timeout
SQLITE_MAGIC = b"SQLite format 3\x00"


def resolve_db_url(explicit: str | None = None) -> str:
    """Return the database URL: ``explicit`` (``--db``), else $SILOLAB_DB, else ./silolab.db."""
    if explicit:
        return explicit
    return os.environ.get(DB_ENV_VAR) or DEFAULT_DB_URL


def redact_url(url: object) -> str:
    """Return ``url`` as text with its password replaced by ``***`` (for every message and log)."""
    try:
        return make_url(str(url)).render_as_string(hide_password=True)
    except ArgumentError:  # not parseable as a URL: still never print what looks like a password
        return re.sub(r"(://[^:/@]*:)[^@/]*@", r"\1***@", str(url))


def sqlite_path(url: str) -> Path | None:
    """Return the file of a SQLite file URL (``sqlite:///x.db``, ``sqlite:///file:x.db?...&uri=true``), else None."""
    try:
        parsed = make_url(url)
    except ArgumentError:
        return None
    if parsed.get_backend_name() != "sqlite" or not parsed.database or parsed.database == ":memory:":
        return None
    database = parsed.database
    if database.startswith("file:"):
        database = database[len("file:"):].split("?", 1)[0]
        if "mode=memory" in url:
            return None
    return Path(database)


def is_read_only_file(path: Path) -> bool:
    """Return whether ``path`` is an archived (write-protected) file: no write bit, or not writable by us.

    The mode bits count even for root (who could write anyway): ``chmod a-w`` is how a lab
    marks an archived copy.
    """
    try:
        mode = path.stat().st_mode
    except OSError:
        return False
    return not (mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH)) or not os.access(path, os.W_OK)


def make_engine(url: str, *, create: bool = True, read_only: bool = False, must_exist: bool = False,
                check: bool = False) -> Engine:
    """Return an engine for ``url``, opened and ready; raise ``StoreError`` (one line) if it cannot be.

    Parameters
    ----------
    create : bool
        Create missing tables and the schema-version row (never with ``read_only``).
    read_only : bool
        SQLite: open the file with ``mode=ro``; any database: every transaction is read-only.
    must_exist : bool
        SQLite: refuse (instead of creating) a file that does not exist.
    check : bool
        SQLite: run ``PRAGMA quick_check`` before anything is written; damage raises ``StoreDamaged``.
    """
    shown = redact_url(url)
    path = sqlite_path(url)
    if path is not None:
        _check_sqlite_file(path, shown, must_exist=must_exist or read_only)
        if read_only:
            url = _read_only_url(path)
    engine = _create(url, shown)
    identity = _FileIdentity(path) if path is not None else None
    if engine.dialect.name == "sqlite":
        _install_sqlite_events(engine, read_only=read_only, identity=identity)
    elif read_only:
        engine = engine.execution_options(postgresql_readonly=True) if engine.dialect.name == "postgresql" else engine
    try:
        _probe(engine, shown, check=check and path is not None)
        _check_is_store(engine, shown, creating=create and not read_only)
        if create and not read_only:
            _create_schema(engine)
    except DBAPIError as exc:
        engine.dispose()
        raise store_error(exc, shown, opening=True) from None
    except BaseException:
        engine.dispose()
        raise
    if identity is not None:
        identity.record()
        _IDENTITIES[engine] = identity
    return engine


def check_url(url: str) -> None:
    """Raise ``StoreError`` now if ``url`` cannot name a usable store; connect to nothing, create nothing.

    For ``daq run``: a bad URL, a missing driver or a file that is not a database fails before
    any port is opened, while the store itself is created only once the rig is connected.
    """
    shown = redact_url(url)
    path = sqlite_path(url)
    if path is not None:
        _check_sqlite_file(path, shown, must_exist=False)
    _create(url, shown).dispose()


def check_store(engine: Engine) -> None:
    """Raise ``StoreDamaged`` if SQLite's ``PRAGMA quick_check`` finds the file damaged (no-op elsewhere).

    ``quick_check`` verifies the b-tree pages and record formats but not index contents;
    its cost grows with the file (see ``benchmarks/bench_store_check.py``).
    """
    if engine.dialect.name != "sqlite":
        return
    try:
        with engine.connect() as conn:
            found = [" ".join(str(row[0]).split()) for row in conn.exec_driver_sql("PRAGMA quick_check(5)")]
    except DBAPIError as exc:
        raise store_error(exc, redact_url(engine.url), opening=True) from None
    if found != ["ok"]:
        raise StoreDamaged(f"the database {_shown_file(engine)} is damaged (quick_check: {'; '.join(found)}); "
                           "nothing was written to it. Keep it aside and rebuild runs with `daq recover`")


def for_writing(engine: Engine) -> Engine:
    """Return ``engine`` with every transaction opened by ``BEGIN IMMEDIATE`` on SQLite (same pool)."""
    return engine.execution_options(immediate=True)


def store_file_problem(engine: Engine) -> str | None:
    """Return why the engine's SQLite file is no longer the one it opened (deleted, replaced), else None."""
    identity = _IDENTITIES.get(engine)
    return identity.problem() if identity is not None else None


FileState = Literal["deleted", "replaced", "unreadable"]


def store_file_state(engine: Engine) -> FileState | None:
    """Return ``"deleted"``, ``"replaced"`` or ``"unreadable"`` if the engine's SQLite file is not the one it
    opened, else None (also for servers): ``store_file_problem`` in one word, without the path."""
    identity = _IDENTITIES.get(engine)
    return identity.state() if identity is not None else None


def utc_now() -> datetime:
    """Return the current UTC time as a naive datetime (the store's timestamp convention)."""
    return datetime.now(UTC).replace(tzinfo=None)


# --- opening -----------------------------------------------------------------------------------------------


def _check_sqlite_file(path: Path, shown: str, *, must_exist: bool) -> None:
    """Refuse, before SQLite touches anything, a path that is not (or cannot become) a database."""
    if path.is_dir():
        raise StoreUrlError(f"cannot open the database {shown}: {path} is a folder, not a file")
    if not path.exists():
        if must_exist:
            raise StoreUrlError(f"cannot open the database {shown}: there is no file {path}")
        if not path.parent.is_dir():
            raise StoreUrlError(f"cannot open the database {shown}: the folder {path.parent} does not exist")
        return
    try:
        with open(path, "rb") as handle:
            head = handle.read(len(SQLITE_MAGIC))
    except OSError as exc:
        raise StoreUnavailable(f"cannot read the database {shown}: {exc.strerror}") from None
    if head and head != SQLITE_MAGIC:
        raise StoreDamaged(f"{path} is not a SQLite database (it starts with {head[:16]!r}); it was not touched")


def _read_only_url(path: Path) -> str:
    # SQLite URI filename; `immutable` would also skip locking, which is wrong if a writer is live.
    return f"sqlite:///file:{quote(str(path.resolve()))}?mode=ro&uri=true"


def _create(url: str, shown: str) -> Engine:
    try:
        parsed = make_url(url)
    except ArgumentError:
        raise StoreUrlError(f"{shown!r} is not a database URL (e.g. sqlite:///silolab.db or "
                               "postgresql+psycopg://user@host/db)") from None
    connect_args: dict[str, object] = {}
    if parsed.get_backend_name() == "postgresql" and "connect_timeout" not in parsed.query:
        connect_args["connect_timeout"] = PG_CONNECT_TIMEOUT_S
    try:
        return create_engine(parsed, connect_args=connect_args)
    except NoSuchModuleError:
        raise StoreUrlError(f"unknown database kind in {shown} (use sqlite:///FILE, or "
                               "postgresql+psycopg://... with the 'postgres' extra installed)") from None
    except ImportError as exc:
        raise StoreUrlError(f"no driver for {shown}: Python module {exc.name!r} is not installed (supported: "
                               "sqlite:///FILE, postgresql+psycopg://... with the 'postgres' extra)") from None
    except ArgumentError as exc:
        raise StoreUrlError(f"bad database URL {shown}: {exc}") from None


def _probe(engine: Engine, shown: str, *, check: bool) -> None:
    """Connect once (so a bad file or an unreachable server fails here, in one line), then maybe check."""
    with engine.connect() as conn:
        conn.exec_driver_sql("SELECT 1").all()
    if check:
        check_store(engine)


def store_error(exc: DBAPIError, url: object, *, opening: bool = False) -> StoreError:
    """Return the one-line ``StoreError`` for a driver error met opening (or later using) the store at ``url``.

    A damaged file is usually found only when a query reaches the bad page, long after the
    store was opened: the reading commands and the service report that in one line too.
    """
    shown = redact_url(url)
    first = str(exc.orig).strip().splitlines()[0] if str(exc.orig).strip() else type(exc.orig).__name__
    if "not a database" in first or "malformed" in first:
        if opening:
            return StoreDamaged(f"the database {shown} is damaged or not a database ({first}); nothing was written")
        return StoreDamaged(f"the database {shown} is damaged ({first}): keep the file aside, check it with "
                            "PRAGMA integrity_check, and rebuild its runs from their raw logs with `daq recover`")
    if opening:
        return StoreUnavailable(f"cannot open the database {shown}: {first}")
    return StoreUnavailable(f"the database {shown} failed: {first}")


def _check_is_store(engine: Engine, shown: str, *, creating: bool) -> None:
    """Refuse a database that holds another program's tables (SQLite), or, for reading, no store at all.

    A SQLite file is one program's: adding our tables to someone else's file would change a
    file we were not given.  A PostgreSQL database may be shared with other applications, so
    there only reading a database without our tables is refused.
    """
    with engine.connect() as conn:
        tables = set(inspect(conn).get_table_names())
    if "meta" in tables:  # our schema-version table, created in the same transaction as the others
        return
    if not tables:
        if creating:
            return
        raise NotAStore(f"the database {shown} holds no silolab store yet (no tables, no runs); it was not touched",
                        empty=True)
    if creating and engine.dialect.name != "sqlite":
        return
    listed = ", ".join(sorted(tables)[:5]) + (", ..." if len(tables) > 5 else "")
    raise NotAStore(f"the database {shown} is not a silolab store (it holds other tables: {listed}); "
                    "it was not touched", empty=False)


def _shown_file(engine: Engine) -> str:
    path = sqlite_path(str(engine.url))
    return str(path) if path is not None else redact_url(engine.url)


# Any 64-bit key, the same in every process: serialises schema creation on PostgreSQL.
_SCHEMA_LOCK_KEY = 0x5110_1AB0


def _create_schema(engine: Engine) -> None:
    """Create missing tables and the schema-version row, once, even with several writers starting together.

    On SQLite the transaction starts with ``BEGIN IMMEDIATE``: the first process to start holds
    the write lock while it creates the tables, the others wait on the busy timeout and then
    find them.  PostgreSQL does not serialise concurrent CREATE TABLE, so there a
    transaction-level advisory lock is taken first.
    """
    if engine.dialect.name == "sqlite":
        _set_wal(engine)
    with for_writing(engine).begin() as conn:
        if engine.dialect.name == "postgresql":
            conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": _SCHEMA_LOCK_KEY})
        Base.metadata.create_all(conn)
        with Session(bind=conn) as session:
            if session.scalar(select(Meta).where(Meta.key == "schema_version")) is None:
                session.add(Meta(key="schema_version", value=str(SCHEMA_VERSION)))
                session.flush()


def _set_wal(engine: Engine) -> None:
    # journal_mode is persistent and cannot change inside a transaction: set it on the raw
    # connection (the driver opens no transaction of its own, see _install_sqlite_events).
    raw = engine.raw_connection()
    try:
        driver = raw.driver_connection
        if driver is None:  # only a detached or closed proxy has none; this one was just opened
            raise StoreUnavailable("SQLite gave no connection to set WAL on")
        driver.execute("PRAGMA journal_mode=WAL").fetchall()
    finally:
        raw.close()


# --- SQLite connection and transaction events ----------------------------------------------------------------


class _FileIdentity:
    """The (device, inode) of the SQLite file an engine opened, to notice it being deleted or replaced."""

    def __init__(self, path: Path) -> None:
        self.path = path.resolve()
        self.opened: tuple[int, int] | None = None

    def record(self) -> None:
        st = self.path.stat()
        self.opened = (st.st_dev, st.st_ino)

    def state(self) -> FileState | None:
        if self.opened is None:
            return None
        try:
            st = self.path.stat()
        except FileNotFoundError:
            return "deleted"
        except OSError:
            return "unreadable"
        return "replaced" if (st.st_dev, st.st_ino) != self.opened else None

    def problem(self) -> str | None:
        state = self.state()
        if state == "unreadable":
            return f"the database file {self.path} cannot be checked any more"
        if state == "replaced":
            return f"the database file {self.path} was replaced by another file while it was open"
        return f"the database file {self.path} was deleted while it was open" if state else None

    def check(self) -> None:
        problem = self.problem()
        if problem:
            raise StoreFileChanged(f"{problem}; nothing more is written to it (restart on the right file; "
                                   "runs in progress can be rebuilt from their raw log with `daq recover`)")


_IDENTITIES: weakref.WeakKeyDictionary[Engine, _FileIdentity] = weakref.WeakKeyDictionary()


def _install_sqlite_events(engine: Engine, *, read_only: bool, identity: _FileIdentity | None) -> None:
    def connect(dbapi_connection, _record) -> None:
        dbapi_connection.isolation_level = None  # no implicit BEGIN/COMMIT by pysqlite: ours below
        cursor = dbapi_connection.cursor()
        cursor.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
        cursor.execute("PRAGMA foreign_keys=ON")
        if read_only:
            cursor.execute("PRAGMA query_only=ON")
        else:
            cursor.execute("PRAGMA synchronous=FULL")
        cursor.close()

    def do_connect(_dialect, _record, _cargs, _cparams) -> None:
        # Once the file is open, a new pooled connection opens that file or fails: SQLite would
        # otherwise create an empty database where a deleted one was (a poll of the service did),
        # and the deletion would read as "replaced".
        if identity is not None:
            identity.check()

    def begin(conn) -> None:
        if identity is not None:
            identity.check()
        immediate = not read_only and conn.get_execution_options().get("immediate", False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    def commit(_conn) -> None:
        if identity is not None:
            identity.check()

    event.listen(engine, "do_connect", do_connect)
    event.listen(engine, "connect", connect)
    event.listen(engine, "begin", begin)
    event.listen(engine, "commit", commit)
