"""A reader that closes the pipe early (``daq runs --all | head -1``) ends every command quietly.

The pipe's read end is closed before ``daq`` starts, so its first write to stdout fails with
EPIPE whatever the buffer sizes: a deterministic stand-in for ``head`` exiting early.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from sqlalchemy.orm import Session

from daq.store import make_engine
from tests.test_service.factories import add_run

pytestmark = pytest.mark.slow  # a daq process per case


@pytest.fixture(scope="module")
def db(tmp_path_factory) -> str:
    url = f"sqlite:///{tmp_path_factory.mktemp('pipe') / 'runs.db'}"
    engine = make_engine(url)
    with Session(engine) as session:
        for m_t in (10.0, 20.0, 40.0):
            add_run(session, mass_total_g=m_t, densities=[1.50, 1.55], masses=[0.5 * m_t, 0.6 * m_t])
        session.commit()
    engine.dispose()
    return url


@pytest.mark.parametrize("argv", [["runs", "--all"], ["show", "1"], ["export", "1"], ["export", "1", "--format", "nc"],
                                  ["runs", "--help"], ["predict", "--model", "janssen", "--mass", "10g", "20g",
                                                       "--density", "1.5", "--m-inf", "50g"]],
                         ids=["runs", "show", "export", "export-nc", "help", "predict"])
def test_a_closed_pipe_ends_quietly(db, argv):
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the first line
    try:
        proc = subprocess.run([sys.executable, "-m", "daq", *argv, *(["--db", db] if argv[0] != "predict" else [])],
                              stdout=write_end, stderr=subprocess.PIPE, timeout=120)
    finally:
        os.close(write_end)
    assert proc.stderr == b"" and proc.returncode == 0
