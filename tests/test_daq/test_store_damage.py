"""A damaged store is written by nothing and read with a warning: the CLI's writers refuse it in one line
(back up, then ``daq recover``), its readers say so on stderr, the service refuses writes, marks every reply
with ``X-Store-Warning`` and reports the damage in ``/health``.

The damage is a bad sector's: the header of a leaf page of the ``readings`` table overwritten (found
with SQLite's ``dbstat``), a page none of the commands here reads, so that only the structural check can
find it; SQLite's own ``PRAGMA integrity_check`` reports it (checked here, with the sqlite3 module, as the
independent reference: "database disk image is malformed" here, "Page N: btreeInitPage() returns error
code 11" in the review that led here).
"""

from __future__ import annotations

import os
import sqlite3

import pytest
from fastapi.testclient import TestClient

from daq.store import engine as store_engine
from daq.store import make_engine
from service.main import create_app
from service.settings import Settings
from tests.test_daq.test_store_safety import SIM_RUN, damage_table, daq, sha
from tests.test_service.conftest import AUTH, TOKEN
from tests.test_service.test_write_path import upload


def damage_leaf(path, table):
    """Overwrite the b-tree header of the last leaf page of ``table``; return the file's hash afterwards."""
    with sqlite3.connect(path) as conn:
        conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")  # every page in the main file, none in the WAL
        page_size = conn.execute("PRAGMA page_size").fetchone()[0]
        pages = conn.execute("SELECT pageno FROM dbstat WHERE name = ? AND pagetype = 'leaf' ORDER BY pageno",
                             (table,)).fetchall()
    assert len(pages) >= 2, pages  # then its root is an interior page, and the leaf damaged is not it
    with open(path, "r+b") as handle:
        handle.seek((pages[-1][0] - 1) * page_size)
        handle.write(b"\xff" * 8)
    return sha(path)


@pytest.fixture
def damaged(capsys, tmp_path):
    """A store holding one completed run, then damaged where no command reads; (url, path, its hash)."""
    path = tmp_path / "runs.db"
    url = f"sqlite:///{path}"
    assert daq(capsys, *SIM_RUN, "--db", url)[0] == 0
    with sqlite3.connect(path) as conn:  # the readings of a longer run: a table of many pages, as in a lab's store
        conn.executemany("INSERT INTO readings (run_id, step_index, t_s, mass_g, stable, phase) "
                         "VALUES (1, 2, ?, 40.0, 1, 'relax')", [(100.0 + 0.1 * i,) for i in range(3000)])
    before = damage_leaf(path, "readings")
    conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:  # SQLite itself says it is damaged: in rows, or (this damage, this SQLite) by failing the check
        assert conn.execute("PRAGMA integrity_check").fetchall() != [("ok",)]
    except sqlite3.DatabaseError as exc:
        assert "malformed" in str(exc)
    finally:
        conn.close()
    return url, path, before


def test_every_cli_writer_refuses_a_damaged_store_in_one_line_saying_what_to_do(capsys, damaged):
    url, path, before = damaged
    for argv in (["exclude", "1", "--reason", "spilled"], ["include", "1", "--reason", "x"],
                 ["recover", str(path.parent / "runs.db.raw"), "--json"], SIM_RUN):
        code, out, err = daq(capsys, *argv, "--db", url)
        assert code == 1 and err.count("\n") == 1, (argv, err)
        assert "is damaged" in err and str(path) in err and "Back it up" in err and "daq recover" in err, err
        assert "Traceback" not in err and out == "", (argv, out)
    assert sha(path) == before


def test_every_cli_reader_reads_a_damaged_store_with_one_warning_and_changes_nothing(capsys, damaged):
    url, path, before = damaged
    for argv, shows in ((["runs"], "completed"), (["show", "1"], "run 1  completed"), (["export", "1"], "run_id,"),
                        (["runs", "--read-only"], "completed")):
        code, out, err = daq(capsys, *argv, "--db", url)
        assert code == 0 and shows in out, (argv, out, err)
        warnings = [line for line in err.splitlines() if "damaged" in line]
        assert len(warnings) == 1 and str(path) in warnings[0] and "daq recover" in warnings[0], err
    code, out, err = daq(capsys, "plan", "--db", url, "--density", "1.6")
    assert sum("damaged" in line for line in err.splitlines()) == 1 and str(path) in err, (code, err)
    assert sha(path) == before


def test_the_service_serves_a_damaged_store_with_a_warning_refuses_writes_and_health_says_so(damaged):
    url, path, before = damaged
    with TestClient(create_app(Settings(db_url=url, token=TOKEN))) as client:
        listed = client.get("/runs")
        assert listed.status_code == 200 and listed.json()["total"] == 1
        assert "damaged" in listed.headers["x-store-warning"]
        for route, body in (("/runs", upload()), ("/runs/1/exclude", {"reason": "spilled"})):
            refused = client.post(route, json=body, headers=AUTH)
            assert refused.status_code == 503 and "damaged" in refused.json()["detail"], refused.text
            assert "daq recover" in refused.json()["detail"] and str(path) not in refused.text
        health = client.get("/health")
        assert health.status_code == 503 and health.json()["status"] == "damaged"
        assert health.json()["store_damage"] and health.json()["writes_enabled"] is False
        assert "damaged" in health.headers["x-store-warning"]
    assert sha(path) == before


def test_a_store_damaged_while_served_is_found_by_health_and_then_written_by_nothing(tmp_path):
    path = tmp_path / "served.db"
    url = f"sqlite:///{path}"
    with TestClient(create_app(Settings(db_url=url, token=TOKEN))) as client:
        assert client.post("/runs", json=upload("first"), headers=AUTH).status_code == 201
        assert client.get("/health").json()["status"] == "ok"
        assert "x-store-warning" not in client.get("/runs").headers
        before = damage_table(path, "steps")  # the file changed: the next check runs quick_check again
        health = client.get("/health")
        assert health.status_code == 503 and health.json()["status"] == "damaged", health.text
        refused = client.post("/runs", json=upload("second"), headers=AUTH)
        assert refused.status_code == 503 and "damaged" in refused.json()["detail"]
        assert "damaged" in client.get("/health").headers["x-store-warning"]
    assert sha(path) == before


def test_the_check_is_kept_per_file_state_between_processes_and_run_again_when_the_file_changes(tmp_path):
    path = tmp_path / "kept.db"
    engine = make_engine(f"sqlite:///{path}")
    try:
        assert store_engine.store_damage(engine) is None
        (kept,) = store_engine.check_cache_dir().glob("*.json")
        # Another process (an empty in-process cache) believes what the cache file says for this
        # file state: forge a finding, which quick_check on this sound file could never give.
        forged = kept.read_text().replace('"found": "ok"', '"found": "forged finding"')
        assert forged != kept.read_text()
        kept.write_text(forged)
        store_engine._CHECKED.clear()
        assert store_engine.store_damage(engine) == "forged finding"
        st = path.stat()
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))  # the file changed: checked again
        assert store_engine.store_damage(engine) is None
    finally:
        engine.dispose()
