"""What the acquisition procedure needs from the world, as small ``typing.Protocol`` classes.

The procedure (``daq/procedure/fill.py``) and the rig it runs on (``daq.procedure.devices.Devices``)
are typed with these, not with the drivers, so that another balance, stage or tapper only needs
a driver with the same few methods (bluesky's ``protocols.py`` idea).  The MT-SICS, GRBL and
TAPR/1 drivers implement them; tests/test_daq/test_interfaces.py checks that they do, member by
member and parameter by parameter.  Members are read-only properties where a driver may keep
the value in a plain attribute or a frozen dataclass field.

The store is reached the same way: the procedure writes a run through ``RunRecorder``, which
``daq.store.writer.RunWriter`` implements, and names what it writes with the run record's
types (``daq.store.record``, plain dataclasses); it never imports the database.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:  # the record's types only: plain dataclasses and an enum
    from daq.store.record import RunHeader, RunStatus, StepRecord


class Clock(Protocol):
    """Time for the procedure: the wall clock at the bench, the simulated clock for a sim rig."""

    def monotonic(self) -> float:
        """Return seconds since an arbitrary origin; never goes back."""
        ...

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` (on a simulated rig: advance simulated time)."""
        ...


class TrafficStatus(Protocol):
    """A device's link, as far as the run's record needs it."""

    @property
    def traffic_error(self) -> str | None:
        """Why the raw traffic log stopped being written on this link (None: it is written)."""
        ...


class LinkStatistics(Protocol):
    """A device's link statistics, as the run's record reports them."""

    @property
    def recovered(self) -> int:
        """Link faults recovered by a resend or a check."""
        ...


class Device(Protocol):
    """What every device of a rig has besides its own commands: link statistics and ``close``."""

    @property
    def link_stats(self) -> LinkStatistics:
        """The link's statistics (reported with the run)."""
        ...

    @property
    def channel(self) -> TrafficStatus:
        """The device's link."""
        ...

    def close(self) -> None:
        """Close the port."""
        ...


class MassReading(Protocol):
    """One balance reading: ``mass_g`` and whether the balance flagged it stable."""

    @property
    def mass_g(self) -> float:
        """The net mass on the plate (g)."""

    @property
    def stable(self) -> bool:
        """True if the balance flagged the reading stable."""


class MassSensor(Device, Protocol):
    """The balance under the bottom plate."""

    def read_mass(self) -> MassReading:
        """Measure the mass on the plate now, stable or not."""
        ...

    def read_stable_mass(self) -> MassReading:
        """Measure the mass once the balance reports it stable."""
        ...

    def zero(self) -> None:
        """Set the balance's zero to the load on it now (the bare plate)."""
        ...


class Stage(Device, Protocol):
    """The stepper stage that lowers the bottom plate (negative = lowered)."""

    @property
    def last_z_um(self) -> float | None:
        """The last position a status report gave, um (None: none yet); no I/O."""
        ...

    def position_um(self) -> float:
        """Measure the stage position in micrometres."""
        ...

    def move_by_um(self, dz_um: float) -> float:
        """Move by ``dz_um`` and wait until the move has ended; return the new position (um)."""
        ...

    def move_to_um(self, target_um: float) -> float:
        """Move to ``target_um`` and wait until the move has ended; return the new position (um)."""
        ...

    def needs_homing(self) -> bool:
        """Measure whether the stage has lost its position (e.g. after a limit alarm)."""
        ...

    def recover(self, *, home: bool = False, unlock: bool = False) -> str:
        """Bring a stage in (or after) an alarm back to idle, homing or unlocking as allowed; say what was done."""
        ...

    def make_safe(self, *, home: bool = False, unlock: bool = False) -> str | None:
        """Stop any motion and leave the stage idle; return what had to be done, if anything."""
        ...


class TapperGauge(Device, Protocol):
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


class RunRecorder(Protocol):
    """Where the procedure writes a run as it is acquired (``daq.store.writer.RunWriter``).

    ``events`` are (kind, detail) pairs appended to the run's audit trail with the run row or
    with its final status, in the same transaction.
    """

    @property
    def store_errors(self) -> tuple[type[Exception], ...]:
        """The exceptions that mean the store cannot be written (disk full, database gone): the run fails on them."""
        ...

    def start_run(self, header: RunHeader, events: Sequence[tuple[str, str]] = ()) -> int:
        """Commit the run row (status ``running``) and ``events``; return the run's id."""
        ...

    def add_reading(self, *, t_s: float, mass_g: float, stable: bool, phase: str, step_index: int | None) -> None:
        """Buffer one raw balance reading (committed with the next step, or sooner)."""
        ...

    def add_step(self, step: StepRecord) -> None:
        """Commit a completed step together with the readings buffered so far."""
        ...

    def flush(self) -> None:
        """Commit the buffered readings now."""
        ...

    def finish(self, status: RunStatus, reason: str, events: Sequence[tuple[str, str]] = ()) -> None:
        """Commit what is buffered, the final ``status``, ``reason`` and ``events``; close the run."""
        ...
