"""Progress of a fill for people: a live status line on a terminal, one line per step otherwise.

Fed ``daq.procedure.fill.Progress`` events.  On a terminal the status line (step k of K, taps,
density, the relaxing M_e, and why a phase is still waiting: "relaxing: M_e still moving
0.42 g/min") is redrawn in place, at most ``max_rate_hz`` times per second of
wall time (a new phase is always shown); every completed step also prints a permanent line.  Off a terminal (a log
file) only the per-step lines are written.
"""

from __future__ import annotations

import time
from typing import TextIO

from daq.procedure.fill import Progress

_PHASE_TEXT = {"home": "returning the plate", "pour": "waiting for the fill", "zero": "zeroing the bare plate",
               "baseline": "reading the poured fill",
               "tap": "tapping",
               "height": "reading the height", "lower": "lowering the plate", "relax": "relaxing"}


class ProgressDisplay:
    """Write progress to ``stream`` (stderr); ``live`` redraws a status line (a terminal)."""

    def __init__(self, stream: TextIO, *, live: bool, run_label: str = "", max_rate_hz: float = 10.0) -> None:
        self.stream, self.live, self.run_label = stream, live, run_label
        self.min_interval_s = 1.0 / max_rate_hz
        self._last_draw = 0.0
        self._last_phase = ""
        self._drawn = False

    def __call__(self, event: Progress) -> None:
        """Show ``event``."""
        if event.phase == "step":
            self._clear()
            self.stream.write(self._step_line(event) + "\n")
            self.stream.flush()
        elif self.live and (event.phase != self._last_phase or self._due()):
            self._draw(self._status_line(event))
            self._last_phase = event.phase

    def close(self) -> None:
        """Remove the status line (before the final summary is printed)."""
        self._clear()

    def _status_line(self, e: Progress) -> str:
        parts = [self.run_label, f"step {e.step_index + 1}/{e.steps}" if e.step_index >= 0 else "",
                 f"taps {e.taps_total}",
                 _PHASE_TEXT.get(e.phase, e.phase) + (f": {e.note}" if e.note else "")]
        if e.density_g_cm3 is not None:
            parts.append(f"rho {e.density_g_cm3:.4f} g/cm3")
        if e.mass_g is not None:
            parts.append(f"M_e {e.mass_g:.3f} g")
        return "  ".join(p for p in parts if p)

    def _step_line(self, e: Progress) -> str:
        how = f"relaxed in {e.relax_time_s:.1f} s" if e.relaxed else f"NOT relaxed after {e.relax_time_s:.1f} s"
        return (f"{self.run_label}  step {e.step_index + 1}/{e.steps}: taps {e.taps_total}, "
                f"rho {e.density_g_cm3:.4f} g/cm3, plate {e.plate_position_um:+.0f} um, "
                f"M_e {e.mass_g:.3f} g ({how})").lstrip()

    def _due(self) -> bool:
        return time.monotonic() - self._last_draw >= self.min_interval_s

    def _draw(self, line: str) -> None:
        self.stream.write("\r\x1b[K" + line)
        self.stream.flush()
        self._last_draw, self._drawn = time.monotonic(), True

    def _clear(self) -> None:
        if self._drawn:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self._drawn = False
