"""A simulator or firmware bridge started by a test does not outlive a test run that is killed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from tests.helpers.orphans import dies_with_parent

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")

# A stand-in for pytest: starts a long-lived child the way the fixtures do, prints its pid, waits.
PARENT = """
import subprocess, sys, time
from tests.helpers.orphans import dies_with_parent
child = subprocess.Popen(dies_with_parent([sys.executable, "-c", "import time; time.sleep(600)"]),
                         start_new_session=True)
print(child.pid, flush=True)
time.sleep(600)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_the_child_of_a_killed_test_process_is_terminated(tmp_path):
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True,
                              cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    child_pid = int(parent.stdout.readline())
    try:
        assert _alive(child_pid)
        parent.send_signal(signal.SIGKILL)  # no finally, no atexit: what a killed pytest does
        parent.wait()
        for _ in range(200):  # the kernel signals the child at once; give a loaded machine 20 s
            if not _alive(child_pid):
                break
            time.sleep(0.1)
        assert not _alive(child_pid), f"child {child_pid} outlived its killed parent"
    finally:
        if _alive(child_pid):
            os.kill(child_pid, signal.SIGKILL)
        parent.stdout.close()


def test_the_command_is_run_unchanged():
    out = subprocess.run(dies_with_parent([sys.executable, "-c", "import sys; print(sys.argv[1:])", "a b", "c"]),
                         capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['a b', 'c']"
