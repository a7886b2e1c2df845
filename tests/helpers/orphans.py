"""Command lines for child processes that must not outlive the test run (Linux).

A simulator or firmware bridge started by a test is stopped by the test's ``finally``; if pytest
itself dies (kill -9, an OOM kill, a CI timeout) nothing runs, and the orphan keeps its pseudo-
terminals and a core busy for the next run.  :func:`dies_with_parent` wraps a command so that the
kernel sends the child SIGTERM when the process that started it dies (``prctl(PR_SET_PDEATHSIG)``,
set in a small Python trampoline that then ``exec``\\ s the command: the setting survives exec;
a ``preexec_fn`` would do the same but is unsafe while the test process runs threads).
Elsewhere than on Linux the command is returned unchanged.
"""

from __future__ import annotations

import sys

PR_SET_PDEATHSIG = 1
_TRAMPOLINE = (
    "import ctypes, os, signal, sys\n"
    "parent = int(sys.argv[1])\n"
    "if ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM) != 0: raise OSError(ctypes.get_errno(), 'prctl')\n"
    "if os.getppid() != parent: sys.exit('parent died before the child started')\n"
    "os.execv(sys.argv[2], sys.argv[2:])\n"
)


def dies_with_parent(argv: list[str]) -> list[str]:
    """Return ``argv`` (its first item an absolute path) run so that it gets SIGTERM when this process dies."""
    if not sys.platform.startswith("linux"):
        return list(argv)
    import os

    return [sys.executable, "-c", _TRAMPOLINE, str(os.getpid()), *argv]
