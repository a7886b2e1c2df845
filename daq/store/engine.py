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
* ``read_only`` opens the file with ``mode=ro`` and writes nothing, not even the schema; where
  SQLite cannot create the WAL's side files (a read-only mount, a folder of another user's) it
  opens it ``immutable=1`` instead (``read_only_reason`` says why a file can only be read);
* ``store_damage`` runs ``PRAGMA quick_check`` on its own read-only connection, once per file
  state (path, inode, size, mtime): writers refuse a damaged file, readers warn.

Any other SQLAlchemy URL (e.g. PostgreSQL) is used as given.  Every failure to open is a
``StoreError`` with one line naming the database, password hidden (``redact_url``).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import sqlite3
import stat
import tempfile
import time
import weakref
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal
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


def read_only_reason(path: Path) -> str | None:
    """Return why the existing SQLite file ``path`` can only be read, else None (also for a missing file).

    A read-only file system, a write-protected file (``is_read_only_file``), or a folder we
    cannot write (SQLite creates its journal or WAL side files there).
    """
    try:
        path.stat()
    except OSError:
        return None
    try:
        if os.statvfs(path).f_flag & os.ST_RDONLY:
            return "it is on a read-only file system"
    except OSError:
        pass
    if is_read_only_file(path):
        return "the file is write-protected"
    folder = path.resolve().parent
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"its folder {folder} is not writable"
    return None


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
    immutable = False
    while True:
        engine = _open_engine(_read_only_url(path, immutable=immutable) if read_only and path else url, shown,
                              read_only=read_only, path=path)
        try:
            _probe(engine, shown)
            break
        except DBAPIError as exc:
            engine.dispose()
            # A WAL file opened mode=ro still needs its -shm (and -wal) beside it; on a read-only
            # mount or in another user's folder SQLite cannot create them.  immutable=1 reads the
            # file without them (and without locks: nothing can be writing there anyway).
            if read_only and path is not None and not immutable and _side_files_refused(exc):
                immutable = True
                continue
            raise store_error(exc, shown, opening=True) from None
        except BaseException:
            engine.dispose()
            raise
    if path is not None:
        _MODES[engine] = "immutable" if immutable else "ro" if read_only else "rw"
    try:
        if check and path is not None:
            check_store(engine)
        _check_is_store(engine, shown, creating=create and not read_only)
        if create and not read_only:
            _create_schema(engine)
    except DBAPIError as exc:
        engine.dispose()
        raise store_error(exc, shown, opening=True) from None
    except BaseException:
        engine.dispose()
        raise
    identity = _IDENTITIES.get(engine)
    if identity is not None:
        identity.record()
    return engine


def _open_engine(url: str, shown: str, *, read_only: bool, path: Path | None) -> Engine:
    engine = _create(url, shown)
    identity = _FileIdentity(path) if path is not None else None
    if engine.dialect.name == "sqlite":
        _install_sqlite_events(engine, read_only=read_only, identity=identity)
    elif read_only:
        engine = engine.execution_options(postgresql_readonly=True) if engine.dialect.name == "postgresql" else engine
    if identity is not None:
        _IDENTITIES[engine] = identity
    return engine


def _side_files_refused(exc: DBAPIError) -> bool:
    text = str(exc.orig).lower()
    return "unable to open" in text or "readonly" in text or "read-only" in text


def opened_immutable(engine: Engine) -> bool:
    """Return whether the engine reads its SQLite file with ``immutable=1`` (no WAL side files possible)."""
    return _MODES.get(engine) == "immutable"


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

    For writers: the one line names the file and what to do.  See ``store_damage``.
    """
    found = store_damage(engine)
    if found is not None:
        file = _shown_file(engine)
        raise StoreDamaged(f"the database {file} is damaged (quick_check: {found}); nothing was written to it. "
                           f"Back it up (copy it aside), then rebuild its runs from the raw logs into a new store: "
                           f"daq recover {file}.raw/ --db sqlite:///NEW.db")


def store_damage(engine: Engine) -> str | None:
    """Return what SQLite's ``PRAGMA quick_check`` finds wrong with the engine's file, in one line, or None.

    None too for a server database or an in-memory one.  ``quick_check`` verifies the b-tree
    pages and record formats but not index contents; its cost grows with the file (0.5 s on
    the 28 MB store of a ``daq demo`` campaign on a loaded 2-core machine, about 15 s per GB
    with the file in the page cache: ``benchmarks/bench_store_check.py``).  So its answer is
    kept per file state (path, device, inode, size, mtime of the database file), in this
    process and in the user's cache folder (``check_cache_dir``), and it runs again only when
    the file itself changed (a WAL checkpoint, a copy, a restore), not at every commit that
    only grows the WAL.  It runs on a connection of its own, read-only, so that no pooled
    connection's page cache hides what is on the disk.
    """
    if engine.dialect.name != "sqlite":
        return None
    path = sqlite_path(str(engine.url))
    if path is None:
        return None
    try:
        resolved = path.resolve()
        st = resolved.stat()
    except OSError:
        return None  # gone: the file-identity checks say so at the next transaction
    key = (str(resolved), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
    found = _CHECKED.get(key)
    if found is None:
        found = _cached_check(key)
    if found is None:
        found = _quick_check(resolved, immutable=opened_immutable(engine), shown=redact_url(engine.url))
        _remember_check(key, found)
    for old in [k for k in _CHECKED if k[0] == key[0] and k != key]:
        del _CHECKED[old]
    _CHECKED[key] = found
    return None if found == "ok" else found


CHECK_CACHE_ENV = "SILOLAB_CHECK_CACHE"
_CACHE_FILES_KEPT = 256


def check_cache_dir() -> Path | None:
    """Return the folder where ``store_damage`` keeps its answers between processes, or None (not kept).

    ``$SILOLAB_CHECK_CACHE`` (``off`` or empty: not kept), else ``$XDG_CACHE_HOME/silolab/store-checks``,
    else ``~/.cache/silolab/store-checks``: the user's own, so a reader of another user's store
    (or of a read-only mount) still has one.
    """
    given = os.environ.get(CHECK_CACHE_ENV)
    if given is not None:
        return None if given.strip() in ("", "off") else Path(given)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "silolab" / "store-checks"


def _cache_file(path: str) -> Path | None:
    folder = check_cache_dir()
    return None if folder is None else folder / (hashlib.sha256(path.encode()).hexdigest()[:32] + ".json")


def _cached_check(key: tuple[str, int, int, int, int]) -> str | None:
    file = _cache_file(key[0])
    if file is None:
        return None
    try:
        kept = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(kept, dict) or kept.get("key") != list(key) or not isinstance(kept.get("found"), str):
        return None
    return kept["found"]


def _remember_check(key: tuple[str, int, int, int, int], found: str) -> None:
    """Keep the answer for the next process (atomically; never an error: the cache is only a saving)."""
    file = _cache_file(key[0])
    if file is None:
        return
    try:
        file.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=file.parent, prefix=".check.")
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            json.dump({"key": list(key), "found": found}, handle)
        os.replace(tmp, file)
        kept = sorted(file.parent.glob("*.json"), key=lambda f: f.stat().st_mtime)
        for stale in kept[:-_CACHE_FILES_KEPT]:
            stale.unlink(missing_ok=True)
    except OSError:
        pass


def _quick_check(path: Path, *, immutable: bool, shown: str) -> str:
    uri = f"file:{quote(str(path))}?mode=ro" + ("&immutable=1" if immutable else "")
    try:
        conn = sqlite3.connect(uri, uri=True, timeout=BUSY_TIMEOUT_MS / 1000)
        try:
            rows = conn.execute("PRAGMA quick_check(5)").fetchall()
        finally:
            conn.close()
    except sqlite3.DatabaseError as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        if "malformed" in first or "not a database" in first:
            return first
        if "unable to open" in first and not immutable:
            return _quick_check(path, immutable=True, shown=shown)
        raise StoreUnavailable(f"cannot check the database {shown}: {first}") from None
    return "; ".join(" ".join(str(row[0]).split()) for row in rows) or "no answer"


_CHECKED: dict[tuple[str, int, int, int, int], str] = {}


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


def _read_only_url(path: Path, *, immutable: bool = False) -> str:
    # SQLite URI filename; `immutable` also skips locking, which would be wrong if a writer were live:
    # used only where SQLite cannot create the WAL's side files, so no writer can be there.
    return f"sqlite:///file:{quote(str(path.resolve()))}?mode=ro" + ("&immutable=1" if immutable else "") + "&uri=true"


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


def _probe(engine: Engine, shown: str) -> None:
    """Connect once and read the schema (so a bad file or an unreachable server fails here, in one line)."""
    with engine.connect() as conn:
        conn.exec_driver_sql("SELECT 1").all()
        if engine.dialect.name == "sqlite":
            conn.exec_driver_sql("SELECT count(*) FROM sqlite_master").all()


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
_MODES: weakref.WeakKeyDictionary[Engine, Literal["rw", "ro", "immutable"]] = weakref.WeakKeyDictionary()


LOCK_POLL_S = 0.0005  # how often a writer waiting for another's write lock tries again


def _begin_immediate(conn: Any) -> None:
    """``BEGIN IMMEDIATE`` on ``conn``, waiting for another connection's write lock in steps of ``LOCK_POLL_S``.

    SQLite's own busy handler waits 1, 2, 5, 10, 15 ... ms between its tries: a writer that finds
    the lock held through another bench's commit (its fsync, a few ms) sleeps past its release, up
    to twice as long as the commit held it.  Here the lock is tried again every half millisecond, up
    to the same ``BUSY_TIMEOUT_MS``; the last try raises SQLite's "database is locked" as before
    (through SQLAlchemy, wrapped as every store error is).  Only the wait changes: the transaction,
    its commit and its fsync are the same, and its statements wait on SQLite's handler as before.
    """
    raw = conn.connection.driver_connection
    deadline = time.monotonic() + BUSY_TIMEOUT_MS / 1000.0
    raw.execute("PRAGMA busy_timeout=0")
    try:
        while time.monotonic() < deadline:
            try:
                raw.execute("BEGIN IMMEDIATE")
                return
            except sqlite3.OperationalError as exc:
                if "locked" not in str(exc):
                    break  # not a wait: the try below raises it the usual way
            time.sleep(LOCK_POLL_S)
        conn.exec_driver_sql("BEGIN IMMEDIATE")
    finally:
        raw.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")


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
        if immediate:
            _begin_immediate(conn)
        else:
            conn.exec_driver_sql("BEGIN")

    def commit(_conn) -> None:
        if identity is not None:
            identity.check()

    event.listen(engine, "do_connect", do_connect)
    event.listen(engine, "connect", connect)
    event.listen(engine, "begin", begin)
    event.listen(engine, "commit", commit)
