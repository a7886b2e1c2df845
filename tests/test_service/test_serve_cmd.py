"""``daq serve`` starts the real server (uvicorn) on the given database; bad options exit 2."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import httpx
import pytest

from daq.cli import main


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_serve_answers_health_on_the_given_database(tmp_path):
    port, db = _free_port(), tmp_path / "served.db"
    env = {**os.environ, "SILOLAB_TOKEN": ""}
    proc = subprocess.Popen([sys.executable, "-m", "daq", "serve", "--port", str(port), "--db", f"sqlite:///{db}",
                             "--log-level", "warning"], env=env, stderr=subprocess.PIPE, text=True)
    try:
        health = None
        deadline = time.monotonic() + 60  # start-up guard only; not a speed assertion
        while health is None and time.monotonic() < deadline and proc.poll() is None:
            try:
                reply = httpx.get(f"http://127.0.0.1:{port}/health", timeout=2)
                health = reply.json()
            except httpx.TransportError:
                time.sleep(0.1)
        assert health is not None, "daq serve did not answer /health"
        assert health["status"] == "ok" and health["database"] == {"kind": "sqlite", "ok": True}
        assert "served.db" not in reply.text  # /health names the kind of store, never its path
        assert health["writes_enabled"] is False
        assert db.exists()  # the store was created with daq's schema
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=30)
    assert "writes are disabled" in err


def test_serve_rejects_a_bad_port(capsys):
    assert main(["serve", "--port", "70000"]) == 2
    assert "--port 70000 is outside 1..65535" in capsys.readouterr().err


@pytest.mark.slow
def test_a_second_ctrl_c_stops_serve_in_one_line_without_a_traceback(tmp_path):
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "daq", "serve", "--port", str(port), "--db",
                             f"sqlite:///{tmp_path / 'served.db'}"], stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60  # start-up guard only; not a speed assertion
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                if httpx.get(f"http://127.0.0.1:{port}/health", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                time.sleep(0.1)
        proc.send_signal(signal.SIGINT)  # Ctrl-C twice, as an impatient operator (or `timeout -s INT`) does:
        said = []
        for line in proc.stderr:  # the second one while uvicorn is shutting down
            said.append(line)
            if "Shutting down" in line:
                proc.send_signal(signal.SIGINT)
                break
        _, err = proc.communicate(timeout=60)
        err = "".join(said) + err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0 and "Traceback" not in err, err
