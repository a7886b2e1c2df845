"""The simulated GRBL answers byte scripts exactly as the real GRBL 1.1h firmware does.

Each script is sent twice: to the real firmware (grbl-sim build on a pseudo-terminal, wall
clock; see tests/helpers/grbl_firmware.py, skipped without ``SILOLAB_GRBL_FIRMWARE``) and to
the simulator (a fresh ``ideal`` rig, simulated clock). The reply lines must be equal after
normalising only what must differ: the firmware's ``Pn:`` field (grbl-sim reads every pin as
triggered) and, in steps marked ``moving``, the position and feed numbers of a report taken
while the stage moves or just after motion was interrupted (the firmware's clock is the
host's; its timing is not the AVR's). Waits are generous: grbl-sim runs slower than real time.

The scripts are the case table of docs/protocols/simulator-vs-firmware.md.
"""

from __future__ import annotations

import re
import time

import pytest

from tests.helpers.grbl_firmware import (  # noqa: F401 - the fixture
    FirmwareCorrupted,
    FirmwareStalled,
    corrupted_reports,
    grbl_firmware,
    open_port,
    read_until,
    wait_for_rest,
)

from .harness import connect, new_rig

FIRMWARE_ATTEMPTS = 3  # runs voided by the firmware build (FirmwareCorrupted, FirmwareStalled) before the case fails
SETTLE = 0.15  # wall/simulated seconds after a plain command (late replies still count: see DRAIN)
DRAIN = 1.0  # after the last step, what is still on its way is read too
# GRBL answers every line it reads with one ok or error:N, and every '?' with a report (at its next
# pass through its main loop: late, on a loaded machine).  A step ends once its lines are answered
# (on the firmware at its own pace: a loaded machine answers late, and a line sent before the one ahead
# is read can overflow its 128-byte buffer) and its wait is over, on both sides alike.  A line that gets
# no answer (in a hold, asleep, locked by an alarm) is waited for ANSWER_MARGIN times the slowest answer
# of this run so far (the firmware's own pace: about 5 ms on a quiet machine, under 0.1 s at load 10),
# and never less than ANSWER_MIN_S (simulated seconds on ours).
ANSWER_MARGIN = 10.0
ANSWER_MIN_S = 1.0


class _Pace:
    """How long the slowest step of a run took to be answered: the bound for a step that is not."""

    def __init__(self) -> None:
        self.slowest_s = 0.0

    def answered(self, after_s: float) -> None:
        self.slowest_s = max(self.slowest_s, after_s)

    @property
    def unanswered_s(self) -> float:
        return max(ANSWER_MIN_S, ANSWER_MARGIN * self.slowest_s)


Step = tuple[bytes, float, bool, bytes | None]


def S(data: bytes, wait: float = SETTLE, *, moving: bool = False, until: bytes | None = None) -> Step:
    """One step: send ``data``, wait ``wait`` s and for the answers, and for the line ``until`` if given."""
    return data, wait, moving, until


# A line GRBL prints at a moment of its own clock, which on a loaded machine runs slower than the
# host's: a step that must not go on before it (GRBL drops a reset that comes before it has printed
# "Reset to continue"; it loses what comes before the end of a reset's start-up) waits for it, up to
# UNTIL_MAX_S (the comparison then fails on the missing line, as it should).
RESET_TO_CONTINUE = b"[MSG:Reset to continue]"
LOCKED = b"[MSG:'$H'|'$X' to unlock]"  # the last line of a start-up into the alarm lock
UNTIL_MAX_S = 30.0


# wait until the motion is over: poll ? until the state is at rest; these polls are not compared
# (the answers read meanwhile are: a G4 is answered when the motion ends, which on a loaded machine
# can be after the step's wait), and in a script with SYNC the intermittent WCO/Ov fields (which
# count polls) are dropped
SYNC: Step = (b"", -1.0, False, None)
RESTING = ("Idle", "Alarm", "Hold:0", "Check", "Sleep")


UNLOCK = S(b"$X\n")
SCRIPTS = {
    "errors_and_settings": [
        S(b"?"), UNLOCK, S(b"?"), S(b"$102=0\n"), S(b"$$\n", 0.5), S(b"$102=3200\n"), S(b"$Q\n"), S(b"5\n"),
        S(b"G\n"), S(b"G41\n"), S(b"$J=G91 Z-0.030\n"), S(b"$J=G91 G1 Z-0.030 F6\n"), S(b"$JG91 Z-0.030 F6\n"),
        S(b"G1 G0 Z-0.01\n"), S(b"G1 Z-0.01 Z-0.02 F6\n"), S(b"G4\n"), S(b"G1 Z-0.01 F-5\n"), S(b"\n"),
        S(b"G21\n"), S(b"G91 G1 Z-0.01\n"), S(b"$G\n"), S(b"$#\n"), S(b"$I\n"), S(b"$N\n"), S(b"$\n"),
        S(b"G1.5\n"), S(b"M3.5\n"), S(b"G256\n"), S(b"G-1\n"), S(b"T256\n"), S(b"N10000001\n"),
        S(b"G4 G4 P0\n"), S(b"Z1-2\n"), S(b"G80 Z-1\n"), S(b"\x7f\n"), S(b"G1 Z-1 R5 F10\n"), S(b"$1=-1\n"),
        S(b"$=1\n"), S(b"$1=\n"), S(b"$99=1\n"), S(b"$103=1\n"), S(b"$0=2\n"), S(b"$102=1000000\n"),
        S(b"$10=259\n"), S(b"?"), S(b"$10=1\n"), S(b"$20=7\n"), S(b"$1.5=3\n"), S(b"$1=25\n"), S(b"$SLPX\n"),
        S(b"$RST=x\n"), S(b"$HX\n"), S(b"$XX\n"), S(b"X" * 85 + b"\n"),
    ],
    "float_return_refused": [UNLOCK] + [S(b"$J=G91 G21 Z-0.030 F6\n"), SYNC] * 15 + [
        S(b"?"), S(b"$J=G91 G21 Z0.200 F60\n"), SYNC, S(b"$J=G91 G21 Z0.200 F60\n"), SYNC,
        S(b"$J=G91 G21 Z0.050 F60\n"), S(b"?"), S(b"$J=G53 Z0 F60\n"), SYNC, S(b"?"),
    ],
    "soft_limit_jog": [
        UNLOCK, S(b"$J=G91 Z0.001 F60\n"), S(b"$J=G53 Z-20.001 F60\n"), S(b"$J=G53 Z-0.001 F60\n"), SYNC,
        S(b"?"), S(b"$J=G90 Z0.0001 F60\n"), S(b"$J=G91 Z0.0005 F60\n"), SYNC, S(b"?"),
        S(b"$J=G91 Z-0.1 F60\n"), SYNC, S(b"?"), S(b"$J=G91 F60\n"), SYNC, S(b"?"),
    ],
    "soft_limit_g1_alarm": [
        UNLOCK, S(b"G91 G1 Z5 F60\n", 1.2, until=RESET_TO_CONTINUE), S(b"?", 0.5), S(b"$X\n?", 0.5),
        S(b"\x18", 1.5, until=LOCKED), S(b"?"),
        UNLOCK, S(b"?"),
    ],
    "reset_while_jogging": [
        # after ALARM:3 the firmware pauses 0.5 s (longer on a loaded machine) and loses what comes meanwhile
        UNLOCK, S(b"$J=G91 Z-1 F60\n", 0.3), S(b"\x18", 3.0, until=LOCKED), S(b"?", moving=True), UNLOCK,
        S(b"\x18", 1.0),
        S(b"?", moving=True),
    ],
    "feed_hold_and_resume": [
        UNLOCK, S(b"G91 G1 Z-0.5 F30\n", 0.3), S(b"!"), SYNC, S(b"?", moving=True), S(b"~", 0.1),
        S(b"G4 P0\n"), SYNC, S(b"?"), S(b"$G\n"),
    ],
    "jog_cancel": [
        UNLOCK, S(b"$J=G91 Z-1 F60\n", 0.3), S(b"\x85"), SYNC, S(b"?", moving=True),
        S(b"$J=G91 Z-1 F60\n", 0.3), S(b"!"), SYNC, S(b"?", moving=True), S(b"~"), S(b"$G\n"),
    ],
    "check_mode": [
        UNLOCK, S(b"$C\n"), S(b"G1 Z-1 F60\n"), S(b"?"), S(b"$J=G91 Z-1 F60\n"), S(b"G4 P1\n"),
        S(b"G1 Z5 F60\n", 1.2, until=RESET_TO_CONTINUE), S(b"\x18", 1.5, until=LOCKED), S(b"?"), UNLOCK,
        S(b"$C\n"), S(b"?"), S(b"$C\n", 1.5, until=b"Grbl 1.1h ['$' for help]"), S(b"?"),
    ],
    "sleep": [UNLOCK, S(b"$SLP\n", 0.5, until=b"[MSG:Sleeping]"), S(b"?"), S(b"$X\n"), S(b"\x18", 1.5, until=LOCKED),
              S(b"?")],
    "startup_lines": [
        UNLOCK, S(b"$N0=G91\n"), S(b"$N1=G4P0.1\n"), S(b"$N\n"), S(b"\x18", 1.5, until=b">G4P0.1:ok"), S(b"$G\n"),
        S(b"$N0=\n"), S(b"$N1=\n"), S(b"$N\n"), S(b"$N2=G20\n"), S(b"$N0=G5\n"), S(b"$N\n"),
    ],
    # $13=1: positions in inches with 4 decimals, feeds in in/min with 1 (settings stay in mm); restored,
    # since the module's firmware keeps its settings in its EEPROM file
    "report_inches": [
        UNLOCK, S(b"$13=1\n"), S(b"?"), S(b"$J=G91 G21 Z-0.030 F6\n"), SYNC, S(b"?"), S(b"$G\n"), S(b"$#\n"),
        S(b"$13=0\n"), S(b"?"),
    ],
    "jog_feed_zero": [UNLOCK, S(b"$J=G91 G21 Z-0.030 F0\n"), S(b"$J=G53 Z-0.030 F0\n"), S(b"?")],
    # once a feed hold is complete (Hold:0) no line is answered until '~'; then '$$' and '$J=' are
    # refused (error:8: running again), '$G' answered, and the G4 waits for the motion's end
    "lines_in_a_hold": [
        UNLOCK, S(b"G91 G1 Z-0.5 F30\n", 0.3), S(b"!"), SYNC, S(b"$$\n", 0.5), S(b"$J=G91 Z-0.01 F6\n", 0.5),
        S(b"$G\n", 0.5), S(b"G4 P0\n", 0.5), S(b"?", moving=True), S(b"~", 0.5), SYNC, S(b"?"), S(b"$G\n"),
    ],
    # an override byte gets no reply; the next report carries Ov: with the new values
    "override_report": [
        # (one byte per step: bytes of one kind arriving before the firmware's main loop looks are one change)
        UNLOCK, S(b"?"), S(b"\x91"), S(b"?"), S(b"?"), S(b"\x91"), S(b"\x97"), S(b"?"), S(b"\x90"), S(b"\x95"),
        S(b"?"), S(b"?"),
    ],
    "zero_steps_per_mm": [
        UNLOCK, S(b"$102=0\n"), S(b"$J=G91 Z-0.01 F6\n", 0.6), S(b"?"), S(b"$102=3200\n"), S(b"?"),
        S(b"$J=G53 Z-0.0003 F6\n", 0.6), S(b"?"),
    ],
}
_PN = re.compile(r"\|Pn:[A-Z]*")
_INTERMITTENT = re.compile(r"\|(WCO|Ov):[-0-9.,]*")
_NUMBERS = re.compile(r"-?\d+\.\d+|\d+")


def normalise(lines: list[str], moving: bool, synced: bool) -> list[str]:
    out = []
    for line in lines:
        line = _PN.sub("", line)
        if synced:
            line = _INTERMITTENT.sub("", line)
        if moving and line.startswith("<"):
            state, _, rest = line[1:].partition("|")
            line = "<" + state + "|" + _NUMBERS.sub("#", rest)
        out.append(line)
    return out


class _Lines:
    """Complete reply lines, each normalised with the flag of the step in which it arrived."""

    def __init__(self, script) -> None:
        self.lines: list[str] = []
        self.raw: list[str] = []  # as received, for the check of the firmware's own output
        self._partial = b""
        self._synced = SYNC in script

    def add(self, chunk: bytes, moving: bool) -> None:
        *complete, self._partial = (self._partial + chunk).split(b"\r\n")
        self.raw += [c.decode("latin-1") for c in complete]
        self.lines += normalise(self.raw[len(self.raw) - len(complete):], moving, self._synced)

    @staticmethod
    def resting(chunk: bytes) -> bool:
        reports = [line for line in chunk.split(b"\r\n") if line.startswith(b"<")]
        return bool(reports) and reports[-1][1:].split(b"|")[0].decode("latin-1") in RESTING


def run_on_firmware(path: str, script) -> list[str]:
    out, pace = _Lines(script), _Pace()
    with open_port(path) as port:
        for data, wait, moving, until in script:
            if wait < 0:  # (fails, naming the report, if the firmware stops stepping)
                heard: list[bytes] = []
                wait_for_rest(port, RESTING, heard=heard)
                out.add(b"".join(line + b"\r\n" for line in heard), False)  # an ok that came with the rest
                continue
            port.write(data)
            chunk, start, answered_s = b"", time.monotonic(), None
            while True:
                chunk += port.read(4096)
                waited = time.monotonic() - start
                if answered_s is None and _answered(chunk, data):
                    answered_s = waited
                    pace.answered(answered_s)
                if (waited >= wait and (answered_s is not None or waited >= pace.unanswered_s)
                        and (_heard(chunk, until) or waited >= UNTIL_MAX_S)):
                    break
            out.add(chunk, moving)
        out.add(read_until(port, b"\x00", DRAIN), script[-1][2])
    bad = corrupted_reports(out.raw)
    if bad:  # a fault of the firmware build, not a difference to compare (docs/protocols/simulator-vs-firmware.md)
        raise FirmwareCorrupted(f"the real GRBL firmware printed {bad[0]!r}, not a GRBL 1.1 status report (grbl-sim's "
                                "unlocked output buffer, on a loaded machine): this comparison is void")
    return out.lines


def _answered(chunk: bytes, data: bytes) -> bool:
    """Whether ``chunk`` holds an answer to each line of ``data`` (``ok``/``error:N``) and a report to each ``?``."""
    lines = chunk.split(b"\r\n")[:-1]  # complete ones
    answers = sum(1 for line in lines if line == b"ok" or line.startswith(b"error:"))
    reports = sum(1 for line in lines if line.startswith(b"<"))
    return answers >= data.count(b"\n") and reports >= data.count(b"?")


def _heard(chunk: bytes, until: bytes | None) -> bool:
    """Whether the complete lines of ``chunk`` include ``until`` (True if there is none to wait for)."""
    return until is None or until in chunk.split(b"\r\n")[:-1]


def run_on_simulator(script) -> list[str]:
    rig = new_rig("ideal")
    link = connect(rig, "stepper")
    rig.clock.sleep(0.2)
    link.rx.clear()  # the banner (the firmware side reads it in open_port)
    out = _Lines(script)
    for data, wait, moving, until in script:
        if wait < 0:
            for _ in range(600):
                rig.clock.sleep(0.1)
                heard = link.take(len(link.rx))
                link.host_write(b"?")
                rig.clock.sleep(0.01)
                heard += link.take(len(link.rx))
                out.add(b"".join(line + b"\r\n" for line in heard.split(b"\r\n")[:-1]
                                 if not line.startswith(b"<")), False)  # as on the firmware: answers only
                if _Lines.resting(heard):
                    break
            continue
        link.host_write(data)
        rig.clock.sleep(wait)
        chunk, waited = link.take(len(link.rx)), wait
        # as on the firmware, whose slowest answer is ours (one simulated step of 10 ms): ANSWER_MIN_S
        while ((not _answered(chunk, data) and waited < ANSWER_MIN_S)
               or (not _heard(chunk, until) and waited < UNTIL_MAX_S)):
            rig.clock.sleep(0.01)
            waited += 0.01
            chunk += link.take(len(link.rx))
        out.add(chunk, moving)
    rig.clock.sleep(DRAIN)
    out.add(link.take(len(link.rx)), script[-1][2])
    return out.lines


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_simulator_answers_as_the_firmware(grbl_firmware, name) -> None:  # noqa: F811 - fixture
    script = SCRIPTS[name]
    # only a run the firmware build itself voided (a status report with a byte changed: grbl-sim's
    # unlocked output buffer; or a stall, its step timer stopped by a race) is run again; a reply
    # that differs is never retried
    for attempt in range(FIRMWARE_ATTEMPTS):
        try:
            real = run_on_firmware(grbl_firmware, script)
            break
        except (FirmwareCorrupted, FirmwareStalled) as exc:
            if attempt == FIRMWARE_ATTEMPTS - 1:
                raise
            print(f"run {attempt + 1} voided by the firmware build, run again: {exc}")  # (pytest -rP shows it)
    simulated = run_on_simulator(script)
    assert simulated == real
