"""The real-firmware helper fails, naming the report, when the firmware stops stepping.

A stand-in for the firmware on a pseudo-terminal answers every ``?`` with the next report of a
list (the last one for ever): what grbl-sim printed for minutes when it stopped stepping on a
loaded machine, and a firmware that does reach rest.
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import threading
import tty
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import serial

from tests.helpers.grbl_firmware import FirmwareStalled, corrupted_reports, wait_for_rest

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty") or sys.platform == "darwin",
                                reason="pseudo-terminals as on the lab PC (Linux)")
FROZEN = b"<Jog|MPos:0.000,0.000,-0.420|FS:6,0>"


@contextmanager
def answering(reports: list[bytes]) -> Iterator[serial.Serial]:
    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()

    def serve() -> None:
        left = list(reports)
        while not stop.is_set():
            if select.select([master], [], [], 0.02)[0]:
                for _ in range(os.read(master, 256).count(b"?")):
                    os.write(master, (left.pop(0) if len(left) > 1 else left[0]) + b"\r\n")

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    port = serial.Serial(os.ttyname(slave), 115200, timeout=0.05)
    try:
        yield port
    finally:
        stop.set()
        thread.join()
        port.close()
        os.close(slave)
        os.close(master)


def test_a_firmware_that_reports_jog_without_moving_fails_naming_its_report():
    with answering([b"<Jog|MPos:0.000,0.000,-0.390|FS:6,0>", FROZEN]) as port:
        with pytest.raises(FirmwareStalled, match=r"stopped stepping: it has reported <Jog\|MPos:0.000,0.000,-0.420"):
            wait_for_rest(port, ("Idle",), stalled_s=0.5, poll_s=0.01)


def test_a_firmware_that_moves_then_rests_is_waited_for():
    moving = [f"<Jog|MPos:0.000,0.000,{-0.001 * k:.3f}|FS:6,0>".encode() for k in range(30)]
    with answering([*moving, b"<Idle|MPos:0.000,0.000,-0.030|FS:0,0>"]) as port:
        assert wait_for_rest(port, ("Idle",), stalled_s=0.5, poll_s=0.01).startswith(b"<Idle|")


def test_the_answers_read_while_waiting_for_rest_are_kept():
    # a G4 is answered when the motion ends: its ok comes with the polls that wait for that end
    moving = b"<Jog|MPos:0.000,0.000,-0.010|FS:6,0>"
    with answering([moving, b"ok\r\n" + moving, b"<Idle|MPos:0.000,0.000,-0.030|FS:0,0>\r\nok"]) as port:
        heard: list[bytes] = []
        assert wait_for_rest(port, ("Idle",), stalled_s=0.5, poll_s=0.01, heard=heard).startswith(b"<Idle|")
    assert heard[0] == b"ok"  # the second's ok, whole; the last one's ok may come after the report


def test_the_bridge_and_its_firmware_are_held_to_one_cpu():
    # run in a child, as the bridge's pre-exec step is: the affinity is inherited by the firmware
    code = ("import os; from tests.helpers.grbl_firmware import _one_cpu; _one_cpu(); "
            "print(len(os.sched_getaffinity(0)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.stdout.strip() == "1"


def test_the_firmwares_corrupted_reports_are_told_from_well_formed_ones():
    # the first four as grbl-sim printed them on a loaded machine; the others well formed
    corrupted = ["<Jog|MPos:0.000,0.000,-0.,79|FS:6,0|Pn:PXYZRHS>", "<Idle|MPoss0.000,0.000,-0.240|FS:0,0|Pn:PXYZRHS>",
                 "<Idle|MPos:0.000,0.000,0.000|FS:0,0|Pn,PXYZRHS|WCO:0.000,0.000,0.000>",
                 "<Jog|MPos:0.000,0.000,-0.010|FS:600|Pn:PXYZRHS>"]
    good = ["<Idle|MPos:0.000,0.000,-0.030|FS:0,0>", "<Hold:0|WPos:0.0000,0.0000,-0.0118|Bf:15,128|FS:0.2,0|Pn:Z"
            "|WCO:0.000,0.000,0.000|Ov:100,100,100|A:F>", "<Alarm|MPos:0.000,0.000,-1.000|FS:0,0|Pn:PXYZRHS>", "ok"]
    assert corrupted_reports(corrupted + good) == corrupted
