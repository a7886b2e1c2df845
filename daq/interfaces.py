"""What the acquisition procedure needs from the world, as small ``typing.Protocol`` classes.

The procedure (``daq/procedure.py``) is written against these, not against the drivers, so
that a different balance or stage only needs a driver with the same few methods (bluesky's
``protocols.py`` idea).  The MT-SICS, GRBL and TAPR/1 drivers implement them.
"""

from __future__ import annotations

from typing import Protocol


class Clock(Protocol):
    """Time for the procedure: the wall clock at the bench, the simulated clock for a sim rig."""

    def monotonic(self) -> float:
        """Return seconds since an arbitrary origin; never goes back."""
        ...

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` (on a simulated rig: advance simulated time)."""
        ...


class MassReading(Protocol):
    """One balance reading: ``mass_g`` and whether the balance flagged it stable."""

    mass_g: float
    stable: bool


class MassSensor(Protocol):
    """The balance under the bottom plate."""

    def read_mass(self) -> MassReading:
        """Measure the mass on the plate now, stable or not."""
        ...


class Stage(Protocol):
    """The stepper stage that lowers the bottom plate (negative = lowered)."""

    def position_um(self) -> float:
        """Measure the stage position in micrometres."""
        ...

    def move_by_um(self, dz_um: float) -> float:
        """Move by ``dz_um`` and wait until the move has ended; return the new position (um)."""
        ...

    def stop(self) -> None:
        """Stop any motion now and leave the stage in a safe, idle state."""
        ...

    def needs_homing(self) -> bool:
        """Measure whether the stage has lost its position (e.g. after a limit alarm)."""
        ...

    def reset_and_home(self) -> float:
        """Recover from an alarm by resetting and homing; return the position (um)."""
        ...


class TapperGauge(Protocol):
    """The tapper solenoid and the column-height gauge (one controller)."""

    def reset_count(self) -> None:
        """Set the controller's tap counter to zero."""
        ...

    def tap(self, n: int) -> int:
        """Tap the tube ``n`` times; return the taps actually given, once they are done."""
        ...

    def height_mm(self) -> float:
        """Measure the column height in millimetres."""
        ...

    def stop(self) -> None:
        """Abort a tap sequence in progress (no-op when idle)."""
        ...


class Operator(Protocol):
    """The person at the bench (or, on a simulated rig, the simulator's ``Rig.pour``)."""

    def empty_tube(self) -> None:
        """Empty the tube (and take the piston off), leaving the bare plate on the balance."""
        ...

    def prepare_fill(self, mass_total_g: float, overload_g: float) -> None:
        """Pour ``mass_total_g`` loosely into the empty tube, put the overload ``overload_g`` on top."""
        ...
