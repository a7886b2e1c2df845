"""ophyd-async devices over the rig's drivers: a balance, the plate stage and the tapper/gauge.

Each device holds the rig's ``RigContext`` (``context``) and reaches its driver only through the
driver's public methods (``daq.interfaces``), on the rig's one worker thread (``RigWorker``).

* ``Balance``: ``trigger()`` takes one reading, stable by default (``S``: the balance waits for
  stability), or as it is (``SI``) when ``wait_stable`` is set False; ``mass`` (g) and ``stable``
  are what it read.  They are soft signals set by ``trigger``, so a cached read is the reading.
* ``PlateStage``: a ``StandardMovable`` in um (machine Z, negative = lowered).  A move is the
  driver's ``move_to_um``: absolute jogs of at most ``max_move_um`` each, every one watched by
  the driver's runaway guard.  Before anything is sent, a target outside
  [home - max_travel_um, home] is refused in one line (``SafetyLimitError``): the plate never goes
  above where the rig was connected, nor lower than one fill's travel budget.  Its readback asks
  the controller (``?``) on every read: a getter-backed signal must be read uncached, or a scan
  gets the value cached at connect.  ``stop()`` cancels the jog and leaves the controller idle
  (``make_safe``), after the exchange in progress.
* ``Tapper``: ``set(n)`` taps n times (1..200) and completes once the controller reports them
  done; ``taps`` is the count given by the last set, ``taps_total`` since ``reset_count``;
  ``height`` (mm) asks the gauge on every read.
"""

from __future__ import annotations

from functools import cached_property
from typing import Any

from bluesky.protocols import Movable, Stoppable
from ophyd_async.core import (
    AsyncStatus,
    MovableLogic,
    StandardMovable,
    StandardReadable,
    TimeoutCalculator,
    soft_signal_r_and_setter,
    soft_signal_rw,
)
from ophyd_async.core import StandardReadableFormat as Format

from daq.bluesky.context import RigContext
from daq.errors import SafetyLimitError
from daq.procedure.fill import PLATE_AT_START_UM


class Balance(StandardReadable):
    """The balance under the plate: ``trigger()`` reads it, ``mass`` in g (hinted), ``stable``."""

    def __init__(self, context: RigContext, name: str = "") -> None:
        self.context = context
        with self.add_children_as_readables(Format.HINTED_SIGNAL):
            self.mass, self._set_mass = soft_signal_r_and_setter(float, float("nan"), units="g", precision=3)
        with self.add_children_as_readables(Format.UNCACHED_SIGNAL):
            self.stable, self._set_stable = soft_signal_r_and_setter(bool, False)
        with self.add_children_as_readables(Format.CONFIG_SIGNAL):
            self.wait_stable = soft_signal_rw(bool, True)
        super().__init__(name=name)

    @AsyncStatus.wrap
    async def trigger(self) -> None:
        """Take one reading: a stable one (``S``) unless ``wait_stable`` is False (``SI``)."""
        driver = self.context.devices.balance
        read = driver.read_stable_mass if await self.wait_stable.get_value() else driver.read_mass
        reading = await self.context.worker.run(read)
        self._set_mass(float(reading.mass_g))
        self._set_stable(bool(reading.stable))

    async def zero(self) -> None:
        """Zero the balance on the load it carries now (``Z``, once stable)."""
        await self.context.worker.run(self.context.devices.balance.zero)


class _StageLogic(MovableLogic[float]):
    """How the plate stage moves: the driver's guarded absolute jogs, within the rig's travel."""

    def __init__(self, stage: PlateStage) -> None:
        super().__init__(setpoint=stage.setpoint, readback=stage.position)
        self.stage = stage

    async def check_move(self, new_position: float) -> None:
        """Refuse a target above the rig's home or below its travel budget, before anything moves."""
        low, high = self.stage.travel_range_um()
        if not low <= new_position <= high:
            raise SafetyLimitError(f"stage target {new_position:g} um is outside [{low:g}, {high:g}] um: "
                                   f"from the rig's home {self.stage.home_um:g} um down by at most "
                                   f"{self.stage.context.limits.max_travel_um:g} um (max_travel_um)")

    async def move(self, new_position: float, timeout: TimeoutCalculator) -> None:
        """Jog there (the driver splits the move into legs of at most ``max_move_um``)."""
        context = self.stage.context
        await self.setpoint.set(new_position)
        try:
            await context.worker.run(context.devices.stage.move_to_um, new_position)
        finally:
            await self.readback.get_value()  # a fresh report for the watchers, also after a fault

    async def ensure_stopped(self) -> None:
        """Cancel any jog and wait until the controller is idle (after the exchange in progress)."""
        await self.stage.make_safe()

    if not hasattr(MovableLogic, "ensure_stopped"):  # ophyd-async 0.21 calls stop(); 0.22 renamed it

        async def stop(self) -> None:
            """Cancel any jog and wait until the controller is idle (ophyd-async 0.21's name)."""
            await self.ensure_stopped()


class PlateStage(StandardReadable, StandardMovable[float]):
    """The stepper stage under the plate, in um (machine Z; negative = lowered)."""

    def __init__(self, context: RigContext, name: str = "") -> None:
        self.context = context
        driver = context.devices.stage

        async def measured_um() -> float:
            return await context.worker.run(driver.position_um)

        # A getter-backed signal: read uncached, so that every read asks the controller.
        with self.add_children_as_readables(Format.HINTED_UNCACHED_SIGNAL):
            self.position = soft_signal_rw(float, context.devices.home_um, units="um", precision=3,
                                           getter=measured_um)
        self.setpoint = soft_signal_rw(float, context.devices.home_um, units="um", precision=3)
        super().__init__(name=name)

    @property
    def home_um(self) -> float:
        """Where the stage was when the rig was opened: the top of its travel, where every fill starts."""
        return self.context.devices.home_um

    def travel_range_um(self) -> tuple[float, float]:
        """The targets a move may have, um: [home - max_travel_um, home] (plus the stage's own tolerance)."""
        return (self.home_um - self.context.limits.max_travel_um, self.home_um + PLATE_AT_START_UM)

    @cached_property
    def logic(self) -> _StageLogic:
        """The stage's move, limits and stop (ophyd-async 0.22's name)."""
        return _StageLogic(self)

    @cached_property
    def movable_logic(self) -> _StageLogic:
        """The same logic under ophyd-async 0.21's name."""
        return self.logic

    async def make_safe(self) -> str | None:
        """Stop any motion and leave the controller idle (homing or unlocking only as the rig was opened)."""
        devices = self.context.devices
        return await self.context.worker.run(devices.stage.make_safe, home=devices.may_home,
                                             unlock=devices.may_unlock)


class Tapper(StandardReadable, Movable[int], Stoppable):
    """The tapper and column-height gauge: ``set(n)`` taps n times; ``height`` in mm."""

    def __init__(self, context: RigContext, name: str = "") -> None:
        self.context = context
        driver = context.devices.tapper

        async def measured_mm() -> float:
            return await context.worker.run(driver.height_mm)

        with self.add_children_as_readables(Format.HINTED_UNCACHED_SIGNAL):
            self.height = soft_signal_rw(float, 0.0, units="mm", precision=3, getter=measured_mm)
        with self.add_children_as_readables(Format.UNCACHED_SIGNAL):
            self.taps, self._set_taps = soft_signal_r_and_setter(int, 0, units="taps")
            self.taps_total, self._set_taps_total = soft_signal_r_and_setter(int, 0, units="taps")
        super().__init__(name=name)

    @AsyncStatus.wrap
    async def set(self, value: int) -> None:
        """Tap ``value`` times (1..200) and wait until the controller reports them done."""
        given = await self.context.worker.run(self.context.devices.tapper.tap, int(value))
        self._set_taps(int(given))
        self._set_taps_total(int(await self.taps_total.get_value()) + int(given))

    async def reset_count(self) -> None:
        """Set the controller's tap counter (and ``taps_total``) to zero."""
        await self.context.worker.run(self.context.devices.tapper.reset_count)
        self._set_taps_total(0)

    async def stop(self, success: bool = True) -> None:
        """Abort a tap sequence (after the exchange in progress: a sequence is at most 200 taps)."""
        await self.context.worker.run(self.context.devices.tapper.stop)


def shared_context(*devices: Any) -> RigContext:
    """Return the one ``RigContext`` the ``devices`` share (ValueError if they come from different rigs)."""
    contexts = {id(getattr(d, "context", None)): getattr(d, "context", None) for d in devices}
    if len(contexts) != 1 or None in contexts.values():
        raise ValueError("balance, stage and tapper must be the devices of one rig (from one open_rig call)")
    context = next(iter(contexts.values()))
    assert context is not None
    return context
