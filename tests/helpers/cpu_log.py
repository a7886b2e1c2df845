"""Where the suite's CPU goes: a pytest plugin that logs each test's CPU seconds, its own and its children's.

Wall-clock durations mix a test's computing with its waiting (a real-time firmware, a server
starting, a sleep), and on a loaded machine with other jobs. A test's CPU time (user + system, of
the test process and of the processes it waited for, such as ``daq`` subprocesses) says what it
costs the two cores. Use it with::

    python -m pytest -q -n 3 -p tests.helpers.cpu_log -p no:cacheprovider
    sort -rn "$TMPDIR/silolab-cpu-gw*.tsv" | head -40   # seconds, wall seconds, node id

Each worker writes ``silolab-cpu-<worker>.tsv`` in the temporary folder (``SILOLAB_CPU_LOG_DIR`` to
choose another); a line is ``cpu_s<TAB>wall_s<TAB>node_id`` for setup, call and teardown together.
"""

from __future__ import annotations

import os
import resource
import tempfile
import time
from pathlib import Path

import pytest


def _cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    cpu, wall = _cpu_s(), time.perf_counter()
    yield
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    folder = Path(os.environ.get("SILOLAB_CPU_LOG_DIR", tempfile.gettempdir()))
    with open(folder / f"silolab-cpu-{worker}.tsv", "a") as log:
        log.write(f"{_cpu_s() - cpu:.3f}\t{time.perf_counter() - wall:.3f}\t{item.nodeid}\n")
