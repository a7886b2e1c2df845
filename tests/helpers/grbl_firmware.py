"""The real GRBL 1.1h firmware (grbl-sim build) on a pseudo-terminal, for tests that compare.

``SILOLAB_GRBL_FIRMWARE`` names a folder holding ``grbl_sim.exe`` and ``grbl_pty_bridge.py``
(the bridge serves the firmware on a pty and restarts it whenever the pty is opened, like a
DTR reset). Without it, tests using :func:`grbl_firmware` are skipped, saying why.

The bridge runs in its own process group with a temporary working directory (its EEPROM
file lives there, so a read-only firmware folder is fine); the stage settings of the
simulator's scenes are written once, then the port is reopened so that they take effect.
Only that process group is stopped at the end.

Usage in a test module::

    from tests.helpers.grbl_firmware import grbl_firmware  # noqa: F401  (the fixture)

    def test_x(grbl_firmware):
        port = serial.Serial(grbl_firmware, 115200, timeout=0.1)
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import serial

from tests.helpers.orphans import dies_with_parent

ENV = "SILOLAB_GRBL_FIRMWARE"
# the simulator's stage (simulator.scenes.StepperSpec defaults): homing, soft limits, Z axis
STAGE_SETTINGS = (b"$22=1", b"$20=1", b"$102=3200", b"$112=60", b"$122=5", b"$132=20")
BANNER = b"Grbl 1.1h ['$' for help]\r\n"


def firmware_dir() -> Path | None:
    """The firmware folder named by the environment, if it holds the firmware and the bridge."""
    value = os.environ.get(ENV)
    if not value:
        return None
    folder = Path(value)
    if not ((folder / "grbl_sim.exe").is_file() and (folder / "grbl_pty_bridge.py").is_file()):
        return None
    return folder


def skip_reason() -> str:
    value = os.environ.get(ENV)
    if not value:
        return f"real GRBL firmware not available: set {ENV} to the folder with grbl_sim.exe and grbl_pty_bridge.py"
    return f"{ENV}={value!r} does not hold grbl_sim.exe and grbl_pty_bridge.py"


def read_until(port: serial.Serial, token: bytes, timeout_s: float) -> bytes:
    """Read until ``token`` has arrived or ``timeout_s`` (wall clock) has passed."""
    got, deadline = b"", time.monotonic() + timeout_s
    while token not in got and time.monotonic() < deadline:
        got += port.read(4096)
    return got


STALLED_S = 10.0  # a report in motion that does not change for this long: the firmware stopped stepping
MOVING = ("Run", "Jog", "Home", "Hold:1")


_N = r"-?\d+\.\d+"  # a coordinate: 3 decimals in mm, 4 in inches
_R = r"\d+(\.\d)?"  # a feed rate: no decimals in mm/min, one in inch/min
_REPORT = re.compile(rf"<(Idle|Run|Hold:[01]|Jog|Alarm|Door:[0-3]|Check|Home|Sleep)\|[MW]Pos:{_N},{_N},{_N}"
                     rf"(\|(Bf:\d+,\d+|Ln:\d+|FS:{_R},\d+|F:{_R}|WCO:{_N},{_N},{_N}|Ov:\d+,\d+,\d+|A:[SCFM]+"
                     r"|Pn:[XYZPDHRS]+))*>")


def corrupted_reports(lines: list[str]) -> list[str]:
    """The status reports among ``lines`` that are not GRBL 1.1's format (a byte changed on the way).

    grbl-sim on a loaded machine prints such lines (``Pn,PXYZRHS``, ``MPoso0.000``, ``-0.,79``):
    its main loop and its simulated transmit interrupt share the output buffer without locking.
    """
    return [line for line in lines if line.startswith("<") and not _REPORT.fullmatch(line)]


def explain(reason: str) -> str:
    """``reason`` (why a run against the firmware failed), with the firmware's fault named if it is one."""
    if "stopped stepping" in reason:
        return (f"{reason} [the firmware build stopped stepping: grbl-sim's known race on a loaded machine, "
                "see docs/protocols/simulator-vs-firmware.md; not a fault of daq]")
    return reason


class FirmwareCorrupted(AssertionError):
    """The firmware printed a status report with a byte changed (see :func:`corrupted_reports`)."""


class FirmwareStalled(AssertionError):
    """The firmware reports motion but its position has stopped changing (see :func:`wait_for_rest`)."""


def wait_for_rest(port: serial.Serial, resting: tuple[str, ...], *, timeout_s: float = 120.0,
                  poll_s: float = 0.05, stalled_s: float = STALLED_S, heard: list[bytes] | None = None) -> bytes:
    """Poll ``?`` every ``poll_s`` until a report's state is one of ``resting``; return that report.

    ``heard``, if given, gets every complete line read meanwhile that is not a status report
    (an ``ok`` to a line sent before, which the firmware may send only when the motion ends).

    Fails (``FirmwareStalled``, an AssertionError naming the report) instead of waiting on when the
    firmware reports motion with a position that has not changed for ``stalled_s`` seconds, or is
    still not at rest after ``timeout_s``.  The first is a fault of the grbl-sim build, seen on a
    loaded machine: it runs GRBL's main loop and its simulated interrupts in two threads without
    locking, and can be left with its global interrupt bit clear (read as 0x00 in a stopped one);
    it then answers ``?`` for ever with the same
    ``<Jog|MPos:...>``, ignores jog cancel (0x85) and soft reset (0x18), and steps again only when
    restarted (the bridge restarts it when the port is opened).  Polls are paced, not sent as fast as
    replies come: every ``?`` goes through the simulated receive interrupt, where that race lives.
    """
    start = time.monotonic()
    last, since = b"", start  # the last report in motion, and since when its state and position are unchanged
    pending = b""  # the start of a line whose end has not arrived yet
    while True:
        port.write(b"?")
        *lines, pending = (pending + read_until(port, b">\r\n", 2.0)).split(b"\r\n")
        reports = [line for line in lines if line.startswith(b"<")]
        if heard is not None:
            heard += [line for line in lines if not line.startswith(b"<")]
        if reports:
            report = reports[-1]
            state = report[1:].split(b"|")[0].decode("latin-1")
            if state in resting:
                return report
            if report.split(b"|")[:2] != last.split(b"|")[:2]:  # the state or the position changed
                last, since = report, time.monotonic()
            elif state in MOVING and time.monotonic() - since > stalled_s:
                raise FirmwareStalled(
                    f"the real GRBL firmware stopped stepping: it has reported {report.decode('latin-1')} for "
                    f"{time.monotonic() - since:.0f} s without moving (grbl-sim's race between its two threads, "
                    "on a loaded machine: its simulated interrupts are off, and it ignores 0x85 and 0x18 until "
                    "restarted). A fault of the firmware build, not of the script or of the simulator")
        if time.monotonic() - start > timeout_s:
            raise FirmwareStalled(f"the real GRBL firmware is still not at rest after {timeout_s:.0f} s (last "
                                  f"report {last.decode('latin-1') or 'none'}; waiting for {', '.join(resting)})")
        time.sleep(poll_s)


# the transcript of each running bridge, by its pty path (see await_close)
_TRANSCRIPTS: dict[str, Path] = {}


def _last_open_or_close(transcript: Path) -> str | None:
    """The bridge's latest ``open`` or ``close`` record in its transcript (None: no open yet)."""
    if not transcript.exists():  # (the bridge creates it just after printing its pty path)
        return None
    with open(transcript, "rb") as log:
        size = log.seek(0, os.SEEK_END)
        offset = size
        while offset > 0:  # read back in blocks until one holds such a record
            offset = max(0, offset - 65536)
            log.seek(offset)
            found = re.findall(rb'"d": "(open|close)"', log.read(size - offset))
            if found:
                return found[-1].decode()
    return None


def await_close(path: str, timeout_s: float = 10.0) -> None:
    """Wait until the bridge behind ``path`` has seen the pty closed (its transcript says ``close``).

    The bridge notices an open by polling for the end of the pty's hang-up, every 20 ms: a close
    and re-open quicker than its poll goes unseen (no restart, no banner).  Waiting for its own
    record of the close, rather than for a fixed pause, makes the next open a restart at once.
    A pty not served by a bridge of this module gets a pause of 0.5 s.
    """
    transcript = _TRANSCRIPTS.get(path)
    if transcript is None:
        time.sleep(0.5)
        return
    deadline = time.monotonic() + timeout_s
    while _last_open_or_close(transcript) == "open":
        if time.monotonic() > deadline:
            raise RuntimeError(f"the firmware's bridge has not seen {path} closed within {timeout_s:.0f} s")
        time.sleep(0.01)


def open_port(path: str, *, timeout_s: float = 20.0, attempts: int = 3) -> serial.Serial:
    """Open the firmware's pty and wait for its banner (the bridge restarts it on every open).

    The previous close is waited for (``await_close``); a banner that does not come is
    retried, in case the bridge still missed the reopen.
    """
    got = b""
    for _ in range(attempts):
        await_close(path)
        port = serial.Serial(path, 115200, timeout=0.05)
        got = read_until(port, BANNER, timeout_s)
        if BANNER in got:
            read_until(port, b"unlock]\r\n", 0.3)  # the alarm-lock line, when homing is enabled
            return port
        port.close()
    raise RuntimeError(f"GRBL firmware printed no banner within {attempts} x {timeout_s} s (got {got!r})")


def restart(path: str) -> None:
    """Restart the firmware behind ``path`` and wait until the fresh one has printed its banner.

    A driver that closes the port and opens it again at once may do so between two of the
    bridge's polls, unseen: no restart, and a firmware that stopped stepping (see
    :func:`wait_for_rest`) stays stopped and answers nothing.  The banner proves a fresh process.
    """
    with open_port(path):
        pass
    await_close(path)  # the bridge sees this close before the caller's open


def _fair_share() -> None:
    """In the bridge's process (before exec): undo the niceness a test run was started with.

    The suite is run under ``nice`` on a shared machine; the firmware inherits it, and grbl-sim,
    whose step timer is the host's clock, then runs many times slower than a board, which is what
    made its motion stall and its output buffer race.  Niceness 0 is the machine's fair share
    (a process may only lower its niceness with the privilege to; without it, nothing changes).
    """
    try:
        if os.getpriority(os.PRIO_PROCESS, 0) > 0:
            os.setpriority(os.PRIO_PROCESS, 0, 0)
    except OSError:
        pass
    _one_cpu()


def _one_cpu() -> None:
    """In the bridge's process (before exec): run it, and the firmware it starts, on one CPU only.

    grbl-sim's two threads (GRBL's main loop; the simulated interrupts) save, clear and restore
    the simulated status register with no lock, and write and read the serial output buffer with
    none: on two CPUs at once, two such sections overlap whenever they happen together, which
    clears the interrupt bit for good (the firmware stops stepping) or changes a byte of a report.
    On one CPU they overlap only if a thread is preempted inside a section of a few instructions.
    It costs the firmware little: GRBL's thread sleeps in its serial poll nearly all the time.
    The CPU is chosen by process id, so that the bridges of parallel test workers spread.
    """
    if not hasattr(os, "sched_setaffinity"):
        return
    cpus = sorted(os.sched_getaffinity(0))
    try:
        os.sched_setaffinity(0, {cpus[os.getpid() % len(cpus)]})
    except OSError:
        pass


class FirmwareBridge:
    """One bridge process (own process group) serving the firmware on a pty."""

    def __init__(self, folder: Path, workdir: Path) -> None:
        self.workdir = workdir
        self.proc = subprocess.Popen(
            dies_with_parent([sys.executable, str(folder / "grbl_pty_bridge.py"), str(workdir),
                              str(workdir / "traffic.jsonl")]),
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, text=True,
            start_new_session=True, preexec_fn=_fair_share)
        self.path = self.proc.stdout.readline().strip()
        if not self.path:
            self.stop()
            raise RuntimeError("grbl_pty_bridge.py printed no pty path")
        _TRANSCRIPTS[self.path] = workdir / "traffic.jsonl"

    def configure(self) -> None:
        """Write the stage settings once (they persist in the bridge's EEPROM file)."""
        with open_port(self.path) as port:
            for line in STAGE_SETTINGS:
                port.write(line + b"\n")
                reply = read_until(port, b"\r\n", 3.0)
                if b"ok" not in reply:
                    raise RuntimeError(f"firmware refused {line!r}: {reply!r}")
        await_close(self.path)  # the bridge notices the close before the next open

    def stop(self) -> None:
        _TRANSCRIPTS.pop(self.path, None)
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self.proc.stdout.close()


def start_firmware(workdir: Path | None = None) -> Iterator[str]:
    """Start a configured bridge; yield its pty path; stop it (a generator for fixtures).

    ``workdir`` (a test's temporary folder) keeps the bridge's EEPROM file and its transcript
    ``traffic.jsonl`` after the test, for reading what the firmware was sent and answered when
    a test failed; without it, a temporary folder is used and removed.
    """
    folder = firmware_dir()
    if folder is None:
        pytest.skip(skip_reason())
    with tempfile.TemporaryDirectory(prefix="grbl-fw-") as scratch:
        bridge = FirmwareBridge(folder, workdir or Path(scratch))
        try:
            bridge.configure()
            yield bridge.path
        finally:
            bridge.stop()


@pytest.fixture(scope="module")
def grbl_firmware(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """Pty path of the real GRBL firmware with the simulator's stage settings (module-scoped)."""
    yield from start_firmware(tmp_path_factory.mktemp("grbl-fw"))
