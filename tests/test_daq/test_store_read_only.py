"""Read-only stores are readable: a WAL-mode store on a read-only mount, and a write-protected (0444) file
read by an unprivileged user.  Every reading command reads them and says in one line that the store is
read-only; every writer refuses (exit 2, the service 403); nothing is written beside them.

Before, the read-only mount gave "unable to open database file" and the unprivileged reader "attempt to
write a readonly database" (SQLite cannot create the WAL's -shm file there): exit 1 for both.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sqlite3
import subprocess
import sys
import time

import httpx
import pytest
from fastapi.testclient import TestClient

from service.main import create_app
from service.settings import Settings
from tests.helpers.mounts import remount_read_only, tmpfs
from tests.test_daq.test_store_safety import SIM_RUN, daq, sha
from tests.test_service.conftest import AUTH, TOKEN
from tests.test_service.livesrv import free_port
from tests.test_service.test_write_path import upload

READERS = ((["runs"], "completed"), (["show", "1"], "run 1  completed"), (["export", "1"], "run_id,"),
           (["runs", "--read-only"], "completed"))
WRITERS = (["exclude", "1", "--reason", "spilled"], ["include", "1", "--reason", "x"], SIM_RUN)


def wal_store(capsys, folder):
    """A store with one completed run in ``folder``, in WAL mode, closed (no -wal or -shm beside it)."""
    path = folder / "runs.db"
    assert daq(capsys, *SIM_RUN, "--db", f"sqlite:///{path}", "--raw-log", str(folder / "raw"))[0] == 0
    with contextlib.closing(sqlite3.connect(path)) as conn:  # closing the last connection removes -wal, -shm
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert sorted(p.name for p in folder.iterdir() if p.name.startswith("runs.db")) == ["runs.db"]
    return path


def test_a_wal_store_on_a_read_only_mount_is_read_by_every_reader_and_written_by_nothing(capsys, tmp_path):
    with tmpfs(tmp_path / "archive", size_kib=4096) as mount:
        path = wal_store(capsys, mount)
        url = f"sqlite:///{path}"
        remount_read_only(mount)
        before = sha(path)
        for argv, shows in READERS:
            code, out, err = daq(capsys, *argv, "--db", url)
            assert code == 0 and shows in out, (argv, out, err)
            assert err.count("\n") == 1 and "read-only" in err and str(path) in err, (argv, err)
        code, _, err = daq(capsys, "plan", "--db", url, "--density", "1.55")
        assert "read-only" in err.splitlines()[0] and "Traceback" not in err, err
        for argv in (*WRITERS, ["recover", str(mount / "raw")]):
            code, out, err = daq(capsys, *argv, "--db", url)
            assert code == 2 and err.count("\n") == 1 and "read-only file system" in err, (argv, err)
        with TestClient(create_app(Settings(db_url=url, token=TOKEN, read_only=True))) as client:
            assert client.get("/runs").json()["total"] == 1
            assert client.get("/health").json()["status"] == "ok"
            refused = client.post("/runs", json=upload(), headers=AUTH)
            assert refused.status_code == 403 and "read-only" in refused.json()["detail"]
        assert sha(path) == before and sorted(p.name for p in mount.iterdir()) == ["raw", "runs.db"]


@pytest.mark.slow  # a whole `daq serve` process
def test_daq_serve_read_only_serves_a_wal_store_on_a_read_only_mount(capsys, tmp_path):
    with tmpfs(tmp_path / "archive", size_kib=4096) as mount:
        path = wal_store(capsys, mount)
        remount_read_only(mount)
        port = free_port()
        proc = subprocess.Popen([sys.executable, "-m", "daq", "serve", "--read-only", "--port", str(port),
                                 "--db", f"sqlite:///{path}", "--log-level", "warning"],
                                env={**os.environ, "SILOLAB_TOKEN": TOKEN}, stderr=subprocess.PIPE, text=True)
        try:
            health = None
            deadline = time.monotonic() + 60  # start-up guard only; not a speed assertion
            while health is None and time.monotonic() < deadline and proc.poll() is None:
                try:
                    health = httpx.get(f"http://127.0.0.1:{port}/health", timeout=2).json()
                except httpx.TransportError:
                    time.sleep(0.1)
            assert health is not None, "daq serve --read-only did not answer /health"
            assert health["status"] == "ok" and health["read_only"] is True and health["n_runs"] == 1, health
            assert httpx.get(f"http://127.0.0.1:{port}/runs", timeout=10).json()["total"] == 1
            refused = httpx.post(f"http://127.0.0.1:{port}/runs", json=upload(), headers=AUTH, timeout=10)
            assert refused.status_code == 403
        finally:
            proc.terminate()
            _, err = proc.communicate(timeout=30)
    assert "read-only (it is on a read-only file system)" in err and "Traceback" not in err, err


def _as_nobody() -> list[str]:
    """A command prefix running as the unprivileged user ``nobody`` who can read (and search) every file
    but write none that is not theirs (CAP_DAC_READ_SEARCH: tmp_path's parents are root's, mode 0700)."""
    setpriv = shutil.which("setpriv")
    if setpriv is None or os.geteuid() != 0:
        pytest.skip("needs root and setpriv to run a reader as the unprivileged user nobody")
    prefix = [setpriv, "--reuid=65534", "--regid=65534", "--clear-groups", "--inh-caps=+dac_read_search",
              "--ambient-caps=+dac_read_search"]
    probe = subprocess.run([*prefix, sys.executable, "-c", "import os; print(os.getuid())"], capture_output=True,
                           text=True, timeout=60)
    if probe.returncode != 0 or probe.stdout.strip() != "65534":
        pytest.skip(f"cannot run a process as nobody here: {probe.stderr.strip()[:200]}")
    return prefix


@pytest.mark.slow  # several `daq` processes
def test_a_write_protected_wal_store_is_read_by_an_unprivileged_user_and_written_by_nobody(capsys, tmp_path):
    prefix = _as_nobody()
    archive = tmp_path / "archive"
    archive.mkdir()
    path = wal_store(capsys, archive)
    path.chmod(0o444)
    archive.chmod(0o755)  # root's folder: nobody cannot create the -shm beside the file
    before = sha(path)

    def daq_as_nobody(*argv):
        done = subprocess.run([*prefix, sys.executable, "-m", "daq", *argv, "--db", f"sqlite:///{path}"],
                              capture_output=True, text=True, timeout=120)
        return done.returncode, done.stdout, done.stderr

    for argv, shows in READERS[:3]:
        code, out, err = daq_as_nobody(*argv)
        assert code == 0 and shows in out, (argv, out, err)
        assert err.count("\n") == 1 and "read-only (the file is write-protected)" in err, (argv, err)
    code, out, err = daq_as_nobody(*WRITERS[0])
    assert code == 2 and err.count("\n") == 1 and "read-only" in err, err
    assert sha(path) == before and sorted(p.name for p in archive.iterdir()) == ["raw", "runs.db"]
