"""The progress display: a redrawn status line on a terminal, one permanent line per step."""

from __future__ import annotations

import io

from daq.cli.progress import ProgressDisplay
from daq.procedure.fill import Progress

EVENTS = [Progress("tap", 0, 10, 0), Progress("relax", 0, 10, 5, 1.5312, 48.2134, -30.0),
          Progress("step", 0, 10, 5, 1.5312, 48.21, -30.0, True, 4.25)]


def test_off_a_terminal_only_the_steps_are_written():
    out = io.StringIO()
    display = ProgressDisplay(out, live=False)
    for event in EVENTS:
        display(event)
    assert out.getvalue() == ("step 1/10: taps 5, rho 1.5312 g/cm3, plate -30 um, M_e 48.210 g "
                              "(relaxed in 4.2 s)\n")


def test_on_a_terminal_the_status_line_is_redrawn_then_cleared_for_the_step_line():
    out = io.StringIO()
    display = ProgressDisplay(out, live=True)
    for event in EVENTS:
        display(event)
    text = out.getvalue()
    assert "\r\x1b[Kstep 1/10  taps 5  relaxing  rho 1.5312 g/cm3  M_e 48.213 g" in text
    assert text.endswith("\r\x1b[Kstep 1/10: taps 5, rho 1.5312 g/cm3, plate -30 um, M_e 48.210 g (relaxed in 4.2 s)\n")
    display(Progress("step", 1, 10, 10, 1.54, 47.0, -60.0, False, 60.0))
    assert out.getvalue().endswith("(NOT relaxed after 60.0 s)\n")


def test_the_status_line_says_why_a_relaxation_is_still_waiting():
    out = io.StringIO()
    display = ProgressDisplay(out, live=True)
    display(Progress("relax", 2, 10, 15, 1.55, 40.125, -90.0, note="M_e still moving 0.417 g/min"))
    assert "relaxing: M_e still moving 0.417 g/min  rho 1.5500 g/cm3  M_e 40.125 g" in out.getvalue()
