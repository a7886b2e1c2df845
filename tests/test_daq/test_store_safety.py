"""The store under faults and bad files: atomic records, serialised schema creation, a file deleted
under its writer, read-only archives, one-line errors that touch nothing, hidden passwords."""

from __future__ import annotations

import hashlib
import os
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sqlalchemy import event, func, select
from sqlalchemy.orm import Session

from daq.cli import main
from daq.store import Reading, Run, RunEvent, Step, make_engine
from daq.store.engine import redact_url
from daq.store.errors import StoreFileChanged
from daq.store.writer import RunWriter
from tests.test_daq.test_store_writer import FakeWall, header, step
from tests.test_service.livesrv import free_port

SIM_RUN = ["run", "--sim", "ideal", "--taps", "5", "--lower", "30um", "--steps", "3", "--quiet"]


def daq(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def counts(url):
    engine = make_engine(url, create=False)
    with Session(engine) as s:
        found = tuple(s.scalar(select(func.count()).select_from(t)) for t in (Run, Step, Reading, RunEvent))
    engine.dispose()
    return found


def fail_before(engine, table):
    """Make the next INSERT INTO ``table`` on ``engine`` raise, as a crash between two statements would."""

    def hook(_conn, _cursor, statement, *_args):
        if statement.lstrip().upper().startswith(f"INSERT INTO {table.upper()}"):
            raise RuntimeError(f"injected fault before INSERT INTO {table}")

    event.listen(engine, "before_cursor_execute", hook)
    return lambda: event.remove(engine, "before_cursor_execute", hook)


def raw_logs_of(folder):
    return sorted((p.name, p.stat().st_size) for p in folder.iterdir())


def sha(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture
def url(tmp_path):
    return f"sqlite:///{tmp_path / 'runs.db'}"


# --- atomic records ----------------------------------------------------------------------------------------


def test_a_run_row_never_commits_without_its_start_event(url):
    engine = make_engine(url)
    undo = fail_before(engine, "run_events")
    with pytest.raises(RuntimeError, match="injected"):
        RunWriter(engine, heartbeat_interval_s=0).start_run(header())
    undo()
    assert counts(url) == (0, 0, 0, 0)


def test_a_step_and_its_readings_commit_together_or_not_at_all(url):
    engine = make_engine(url)
    writer = RunWriter(engine, wall_clock=FakeWall(), heartbeat_interval_s=0)
    writer.start_run(header())
    writer.add_reading(t_s=1.0, mass_g=49.0, stable=True, phase="relax", step_index=0)
    undo = fail_before(engine, "steps")
    with pytest.raises(RuntimeError, match="injected"):
        writer.add_step(step(0))
    undo()
    assert counts(url) == (1, 0, 0, 1)  # the reading went back with the step


# --- schema creation ---------------------------------------------------------------------------------------


@pytest.mark.slow  # eight interpreters
def test_eight_processes_creating_the_schema_on_a_fresh_file_all_succeed(tmp_path):
    url = f"sqlite:///{tmp_path / 'fresh.db'}"
    start_at = time.time() + 2.0  # every process waits for the same moment, then opens the store
    code = ("import sys, time; from daq.store import make_engine\n"
            "time.sleep(max(0.0, float(sys.argv[2]) - time.time())); make_engine(sys.argv[1]).dispose()")
    procs = [subprocess.Popen([sys.executable, "-c", code, url, str(start_at)], stderr=subprocess.PIPE, text=True)
             for _ in range(8)]
    errors = [p.communicate(timeout=120)[1] for p in procs]
    assert [p.returncode for p in procs] == [0] * 8, errors
    with sqlite3.connect(tmp_path / "fresh.db") as conn:
        assert conn.execute("SELECT count(*) FROM meta").fetchone() == (1,)
        assert conn.execute("PRAGMA journal_mode").fetchone() == ("wal",)


# --- the store knows its file ------------------------------------------------------------------------------


@pytest.mark.parametrize("how", ["deleted", "replaced"])
def test_a_file_deleted_or_replaced_under_the_writer_stops_it_loudly(tmp_path, url, how):
    path = tmp_path / "runs.db"
    engine = make_engine(url)
    writer = RunWriter(engine, wall_clock=FakeWall(), heartbeat_interval_s=0)
    writer.start_run(header())
    if how == "deleted":
        path.unlink()
    else:
        make_engine(f"sqlite:///{tmp_path / 'other.db'}").dispose()
        os.replace(tmp_path / "other.db", path)
    with pytest.raises(StoreFileChanged, match=f"was {how}"):
        writer.add_step(step(0))


# --- read-only archives ------------------------------------------------------------------------------------


def test_a_write_protected_archive_can_be_listed_and_shown_and_is_left_as_it_is(capsys, tmp_path, url):
    assert daq(capsys, *SIM_RUN, "--db", url)[0] == 0
    archive = tmp_path / "archive.db"
    with sqlite3.connect(tmp_path / "runs.db") as live, sqlite3.connect(archive) as copy:
        live.backup(copy)  # the way to copy a live WAL database
    archive.chmod(0o444)
    before = sha(archive)
    code, out, err = daq(capsys, "runs", "--db", f"sqlite:///{archive}")
    assert code == 0 and "completed" in out, err
    code, out, err = daq(capsys, "show", "1", "--db", f"sqlite:///{archive}")
    assert code == 0 and "run 1  completed" in out, err
    assert sha(archive) == before


def test_a_read_only_engine_refuses_writes(url):
    make_engine(url).dispose()
    engine = make_engine(url, read_only=True)
    with Session(engine) as s:
        assert s.scalar(select(func.count()).select_from(Run)) == 0
    with pytest.raises(Exception, match="readonly|read-only|query_only"), Session(engine) as s, s.begin():
        s.add(RunEvent(run_id=1, at_utc=None, kind="x", detail=""))


# --- one line, nothing touched -----------------------------------------------------------------------------


def test_a_file_that_is_not_a_database_is_refused_in_one_line_and_not_touched(capsys, tmp_path):
    junk = tmp_path / "notes.db"
    junk.write_text("weighing notes, not a database\n")
    before = sha(junk)
    for argv in (["runs"], SIM_RUN):
        code, out, err = daq(capsys, *argv, "--db", f"sqlite:///{junk}")
        assert code == 1 and err.count("\n") == 1 and "is not a SQLite database" in err, err
    assert sha(junk) == before and sorted(p.name for p in tmp_path.iterdir()) == ["notes.db"]


def test_a_damaged_database_is_refused_by_daq_run_before_acquiring(capsys, tmp_path, url):
    assert daq(capsys, *SIM_RUN, "--db", url)[0] == 0
    path = tmp_path / "runs.db"
    with sqlite3.connect(path) as conn:
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")  # every page in the main file, none in the WAL
        page_size = conn.execute("PRAGMA page_size").fetchone()[0]
    with open(path, "r+b") as handle:  # a b-tree page header overwritten, as a bad sector would
        handle.seek(2 * page_size)
        handle.write(b"\xff" * 8)
    before, raw_logs = sha(path), raw_logs_of(tmp_path / "runs.db.raw")
    code, out, err = daq(capsys, *SIM_RUN, "--db", url)
    assert code == 1 and err.count("\n") == 1 and "damaged" in err, err
    assert sha(path) == before
    assert raw_logs_of(tmp_path / "runs.db.raw") == raw_logs  # refused before any port opened


def test_daq_run_does_not_write_into_a_write_protected_archive(capsys, tmp_path, url):
    assert daq(capsys, *SIM_RUN, "--db", url)[0] == 0
    path = tmp_path / "runs.db"
    path.chmod(0o444)  # how a lab marks an archived copy; root could still write to it
    before, raw_logs = sha(path), raw_logs_of(tmp_path / "runs.db.raw")
    for argv in (SIM_RUN, ["exclude", "1", "--reason", "x"]):
        code, out, err = daq(capsys, *argv, "--db", url)
        assert code == 2 and err.count("\n") == 1 and "write-protected" in err, err  # a read-only store: exit 2
    assert sha(path) == before and raw_logs_of(tmp_path / "runs.db.raw") == raw_logs


@pytest.mark.parametrize("db, code, words", [
    ("mysql://lab:hunter2@db.example/silolab", 2, "no driver"),
    ("postgresql+psycopg://lab:hunter2@127.0.0.1:1/silolab", 1, "cannot open the database"),
    ("nosuchdb://lab:hunter2@host/x", 2, "unknown database kind"),
])
def test_unusable_urls_get_one_line_an_exit_code_and_no_password(capsys, tmp_path, db, code, words):
    for argv in (["runs"], SIM_RUN, ["serve", "--port", str(free_port())]):  # not 8000: another server may hold it
        got, out, err = daq(capsys, *argv, "--db", db)
        assert got == code and err.count("\n") == 1 and words in err, err
        assert "hunter2" not in out + err and "lab:***@" in err


def test_a_port_that_will_not_open_leaves_no_database_and_no_raw_log(capsys, tmp_path):
    url = f"sqlite:///{tmp_path / 'new.db'}"
    code, out, err = daq(capsys, "run", "--taps", "5", "--lower", "30um", "--mass", "100g", "--yes",
                         "--balance", str(tmp_path / "no-such-port"), "--stepper", "b", "--tapper", "c", "--db", url)
    assert code == 1 and err.count("\n") == 1, err
    assert list(tmp_path.iterdir()) == []


def test_redact_url_hides_passwords_even_in_what_is_not_a_url():
    assert redact_url("postgresql+psycopg://lab:hunter2@db/silolab") == "postgresql+psycopg://lab:***@db/silolab"
    assert "hunter2" not in redact_url("post gres://lab:hunter2@db/x")


# --- another program's database, an empty file, a store damaged where a query reads ---------------------


def test_another_programs_sqlite_database_is_refused_in_one_line_and_not_touched(capsys, tmp_path):
    foreign = tmp_path / "notes.db"
    with sqlite3.connect(foreign) as conn:
        conn.execute("CREATE TABLE weighings (mass_g REAL)")
    before = sha(foreign)
    for argv in (["runs"], ["show", "1"], ["export", "1"], ["exclude", "1", "--reason", "x"], SIM_RUN):
        code, out, err = daq(capsys, *argv, "--db", f"sqlite:///{foreign}")
        assert code == 1 and err.count("\n") == 1 and "not a silolab store" in err and "weighings" in err, err
    assert sha(foreign) == before and sorted(p.name for p in tmp_path.iterdir()) == ["notes.db"]


def test_reading_commands_create_no_tables_in_an_empty_file(capsys, tmp_path):
    empty = tmp_path / "silolab.db"
    empty.touch()
    for argv in (["runs"], ["show", "1"], ["export", "1"], ["include", "1", "--reason", "x"], ["plan"]):
        code, out, err = daq(capsys, *argv, "--db", f"sqlite:///{empty}")
        assert code == 1 and err.count("\n") == 1 and "holds no silolab store" in err, err
    assert empty.stat().st_size == 0 and sorted(p.name for p in tmp_path.iterdir()) == ["silolab.db"]


def test_daq_plan_on_a_missing_file_says_so_and_creates_nothing(capsys, tmp_path):
    code, out, err = daq(capsys, "plan", "--db", f"sqlite:///{tmp_path / 'typo.db'}")
    assert code == 2 and err.count("\n") == 1 and "there is no file" in err and "typo.db" in err, err
    assert list(tmp_path.iterdir()) == []


def damage_table(path, table):
    """Overwrite the root page of ``table`` as a bad sector would; return the file's hash afterwards."""
    with sqlite3.connect(path) as conn:
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")  # every page in the main file, none in the WAL
        page_size = conn.execute("PRAGMA page_size").fetchone()[0]
        root = conn.execute("SELECT rootpage FROM sqlite_master WHERE name = ?", (table,)).fetchone()[0]
    with open(path, "r+b") as handle:
        handle.seek((root - 1) * page_size)
        handle.write(b"\xee" * page_size)
    return sha(path)


@pytest.mark.parametrize("table", ["runs", "steps"])
def test_a_store_damaged_where_a_query_reads_gives_reading_commands_one_line(capsys, tmp_path, url, table):
    assert daq(capsys, *SIM_RUN, "--db", url)[0] == 0
    before = damage_table(tmp_path / "runs.db", table)
    for argv in (["show", "1"], ["export", "1"]):
        code, out, err = daq(capsys, *argv, "--db", url)
        assert code == 1 and err.count("\n") == 1 and "is damaged" in err and "daq recover" in err, err
    assert sha(tmp_path / "runs.db") == before
