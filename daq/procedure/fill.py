"""The acquisition procedure: one run = one fill of the column.

``run_fill(plan, devices, writer, clock=..., operator=...)`` does, in order:

1. commit the run row (status ``running``) with the plan and the device identities;
2. bring the stage back to its home position if a previous fill left it lowered (homing it
   first if it lost its position in an alarm and the rig allows it);
3. have the operator pour M_t (and put the overload Q on top); reset the tap counter;
   record a short baseline of balance readings;
4. up to K steps of: tap N times -> read the column height H -> density
   rho = M_t / (pi (D/2)^2 H) -> lower the plate by d -> read the balance until the apparent
   mass has relaxed (``daq/procedure/relax.py``) or the relaxation times out -> commit the step;
   stopping early, *completed*, when the next lowering would exceed the travel budget or
   the density has stopped increasing;
   at every step the column is checked to be the one poured (``daq/procedure/column_checks.py``):
   a height that rose after taps, a density outside the grains' packings, or M_e rising while it
   relaxes fails the run with a ``column_check`` event; a balance drift across the relaxations
   that timed out is a warning (and a ``balance_drift`` event) naming its rate and the steps;
5. in all cases (``finally``): stop what may be moving, commit the final status and reason
   (``completed``, ``aborted`` on a stop request or Ctrl-C, ``failed`` on a device fault);
   after a completed fill, return the plate to where the fill started.  A fill that ends with
   the plate away from its start (or with the stage not seen stopped) commits, with its final
   status, a ``plate_not_returned`` event saying where (``daq/store/plate.py``); ``daq run``
   refuses the next fill on that rig until the operator acknowledges it.

A stop request (``StopToken.request``, the CLI's first Ctrl-C) is honoured after the current
reading; a ``KeyboardInterrupt`` (the second Ctrl-C) stops at once.  Either way everything
acquired so far is committed.  The procedure marks where a second Ctrl-C may raise
(``StopToken.interruptible``: device I/O, waits, stopping the stage) and where it must wait
(a commit to the store, recording how the run ended): a ``KeyboardInterrupt`` cut into a
commit could leave the connection unusable and the run ``running``.  The safety limits were
checked when the plan was built; the stage driver checks its per-move limit again before each
move.
"""

from __future__ import annotations

import json
import logging
import math
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from daq.errors import (
    DaqError,
    DeviceAlarm,
    DeviceError,
    ImplausibleReading,
    ProtocolError,
    RecordingError,
    SafetyLimitError,
)
from daq.interfaces import Clock, Operator, RunRecorder
from daq.procedure.column_checks import (
    DriftReport,
    MassRiseWatch,
    StepTail,
    balance_drift,
    bare_plate_drift,
    height_rise_problem,
    late_slope_g_per_s,
)
from daq.procedure.devices import Devices
from daq.procedure.plan import FillPlan, RelaxCriterion
from daq.procedure.relax import RelaxState, RelaxTracker, density_has_plateaued
from daq.store.plate import PLATE_CHECKED, PLATE_NOT_RETURNED, PlateLeft, UncheckedPlate
from daq.store.plausibility import apparent_mass_problem, density_problem
from daq.store.record import RigInfo, RunHeader, RunStatus, StepRecord

log = logging.getLogger(__name__)

BASELINE_READINGS = 4
BARE_DRIFT_READINGS = 8  # readings of the bare plate after its zero, for its drift (column_checks.bare_plate_drift)
PLATE_AT_START_UM = 1.5  # the stage's own tolerance (one step, GRBL's 1 um print resolution, and a half)


def plate_left(where_um: float | None, start_um: float, *, moved: bool, stopped: bool) -> PlateLeft | None:
    """What to record of the plate at a fill's end: None when it is back at ``start_um`` (um).

    ``where_um`` is the last reported position (None: never reported). A plate within
    ``PLATE_AT_START_UM`` of its start counts as returned if it was seen stopped or never moved;
    an unknown position counts as returned only if the plate never moved."""
    off = None if where_um is None else where_um - start_um
    if off is not None and abs(off) <= PLATE_AT_START_UM and (stopped or not moved):
        return None
    if off is None and not moved:
        return None
    return PlateLeft(position_um=None if where_um is None else round(where_um, 3),
                     offset_um=None if off is None else round(off, 3), start_um=round(start_um, 3), stopped=stopped)
# The first reading after a pour must be at least this fraction of M_t + Q.  A Janssen column
# of the tallest fill the rig takes (180 g, M_inf ~ 50 g) still puts about 30 % on the plate.
POUR_MIN_FRACTION = 0.1
# Run events of the column checks (daq/procedure/column_checks.py), beside the plate's.
COLUMN_CHECK = "column_check"
BALANCE_DRIFT = "balance_drift"


class StopRequested(Exception):
    """Raised inside the procedure when a stop was requested; ends the run as aborted."""


class ReturnFailed(Exception):
    """The fill's data is complete but the plate did not get back to its start: the run fails."""


@dataclass
class StopToken:
    """Set by whoever wants the run to stop (signal handler, GUI, campaign loop).

    ``waiting_for_operator`` is true while the procedure is blocked on the operator (a
    prompt that waits for Enter): a signal handler should then raise ``StopRequested``
    itself, since there is no "current reading" to finish.

    ``interruptible`` is true while a ``KeyboardInterrupt`` (the second Ctrl-C) may be raised
    into the procedure; elsewhere the handler sets ``stop_now`` instead, and the procedure
    raises it itself as soon as it is safe (``interrupted`` then says it was delivered).
    """

    requested: bool = False
    reason: str = ""
    waiting_for_operator: bool = False
    interruptible: bool = False
    stop_now: bool = False
    interrupted: bool = False

    def request(self, reason: str) -> None:
        """Ask the procedure to stop after the current reading."""
        self.requested, self.reason = True, reason

    def deliver(self) -> None:
        """Raise the noted second Ctrl-C now, once (the procedure is at a point where it may)."""
        if self.stop_now and not self.interrupted:
            self.interrupted = True
            raise KeyboardInterrupt


class interruptible:  # noqa: N801 (used as a function: ``with interruptible(stop, False):``)
    """Mark a stretch where a second Ctrl-C may (``allowed``) or may not raise ``KeyboardInterrupt``.

    Leaving a stretch where it may not, back into one where it may, delivers a Ctrl-C noted
    meanwhile: a store write is never cut in half, yet the stop is only as late as the write.
    (A class, not a ``contextmanager`` generator: it wraps every reading, and a generator's
    set-up costs several times the work.)
    """

    __slots__ = ("stop", "allowed", "was")

    def __init__(self, stop: StopToken, allowed: bool = True) -> None:
        self.stop, self.allowed = stop, allowed

    def __enter__(self) -> None:
        self.was = self.stop.interruptible
        self.stop.interruptible = self.allowed

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        self.stop.interruptible = self.was
        if exc_type is None and self.was and not self.allowed:
            self.stop.deliver()


@dataclass(frozen=True)
class Progress:
    """What the procedure is doing, for a display: ``phase`` is tap/height/lower/relax/step/..."""

    phase: str
    step_index: int
    steps: int
    taps_total: int = 0
    density_g_cm3: float | None = None
    mass_g: float | None = None
    plate_position_um: float = 0.0
    relaxed: bool | None = None  # for "step": whether the criterion was met
    relax_time_s: float | None = None
    note: str = ""  # why the phase is still going on, e.g. "M_e still moving 0.42 g/min"


@dataclass
class FillResult:
    """How a fill ended: run id, status and reason, the committed steps, link statistics."""

    run_id: int
    status: RunStatus
    reason: str
    steps: list[StepRecord] = field(default_factory=list)
    readings: int = 0
    link_retries: dict[str, int] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    plate_left: PlateLeft | None = None  # where the fill left the plate, if not at its start


def travel_budget_reached(plan: FillPlan, k: int, position_um: float) -> str | None:
    """Why the fill ends before step ``k``: one more lowering from ``position_um`` (um, below 0) would
    pass the travel budget; None while it would not.  Used by ``run_fill`` and the Bluesky plan."""
    if -position_um + plan.lower_um > plan.limits.max_travel_um:
        return f"travel budget reached: {k} step(s), {-position_um:g} of {plan.limits.max_travel_um:g} um used"
    return None


def density_plateau_reached(plan: FillPlan, densities_g_cm3: list[float]) -> str | None:
    """Why the fill ends after the steps so far: their density has plateaued; None while it has not."""
    if not density_has_plateaued(densities_g_cm3, rises=plan.plateau_steps,
                                 threshold_g_cm3=plan.density_plateau_g_cm3):
        return None
    return (f"density plateau: fitted rise surely below {plan.density_plateau_g_cm3:g} g/cm3 "
            f"over the last {plan.plateau_steps} step(s) ({len(densities_g_cm3)} step(s) done)")


def run_fill(plan: FillPlan, devices: Devices, writer: RunRecorder, *, clock: Clock, operator: Operator,
             stop: StopToken | None = None, progress: Callable[[Progress], None] | None = None,
             campaign: str | None = None, config: dict[str, Any] | None = None,
             software_version: str = "", acknowledged: UncheckedPlate | None = None) -> FillResult:
    """Acquire one fill according to ``plan``; return how it ended (never raises a device error).

    Parameters
    ----------
    plan : FillPlan
        The validated plan.
    devices : Devices
        The rig's connected drivers (``daq.rig.bench.open_bench`` / ``open_sim_bench``).
    writer : RunRecorder
        Where the run goes, as it is acquired (``daq.store.writer.RunWriter``).
    clock : Clock
        All waits and run times (``t_s``); the simulated clock on a simulated rig.
    operator : Operator
        Pours the fill.
    stop : StopToken, optional
        Checked after every reading; a request ends the run as aborted.
    progress : callable, optional
        Receives a ``Progress`` at every phase and reading.
    campaign, config, software_version
        Stored with the run (``config`` is merged into the run's ``config_json``).
    acknowledged : UncheckedPlate, optional
        The earlier run's plate record the operator has checked; stored as a ``plate_checked``
        event with the run row.

    Raises
    ------
    Exception
        Only unexpected errors (bugs), after the run has been marked failed with the traceback.
    """
    header = _header(plan, devices, campaign, {**(config or {}), "plan": plan.to_dict()}, software_version)
    ack = [(PLATE_CHECKED, acknowledged.acknowledgement())] if acknowledged is not None else []
    run_id = writer.start_run(header, ack)
    fill = _Fill(plan, devices, writer, clock, stop or StopToken(), progress)
    result = FillResult(run_id=run_id, status=RunStatus.FAILED, reason="")
    unexpected: BaseException | None = None
    try:
        with interruptible(fill.stop):
            result.reason = fill.acquire(operator)
            result.status = RunStatus.COMPLETED
            if plan.return_to_start:
                fill.return_to_start()
    except StopRequested as exc:
        result.status, result.reason = RunStatus.ABORTED, str(exc)
    except KeyboardInterrupt:
        result.status, result.reason = RunStatus.ABORTED, "stopped immediately (interrupted twice)"
    except ReturnFailed as exc:
        result.status, result.reason = RunStatus.FAILED, f"{result.reason}, but {exc}"
    except RecordingError as exc:  # the raw log (or traffic hook) failed: its message is the reason
        result.status, result.reason = RunStatus.FAILED, str(exc)
    except (DaqError, ValueError) as exc:
        result.status, result.reason = RunStatus.FAILED, f"{type(exc).__name__}: {exc}"
    except writer.store_errors as exc:  # the run store cannot be written (disk full, database gone)
        result.status, result.reason = RunStatus.FAILED, f"RecordingError: the run store failed: {exc}"
    except Exception as exc:
        unexpected = exc
        result.reason = f"internal error: {exc!r}\n{traceback.format_exc()}"
    finally:
        drift = fill.drift()
        if drift is not None:  # whatever the status: the steps acquired so far are off by it
            result.warnings.append(drift.describe())
            fill.events.append((BALANCE_DRIFT, json.dumps({"rate_g_per_h": round(drift.rate_g_per_h, 3),
                                                           "steps": list(drift.steps), "source": drift.source})))
        try:
            result.warnings += fill.make_safe(result.status)
        except KeyboardInterrupt:  # the second Ctrl-C, while the stage was being stopped: record, then go
            result.reason = f"stopped immediately (interrupted twice) while making the rig safe; {result.reason}"
            result.warnings.append("the stage may still be in motion or in alarm: check it before the next run")
            if fill.plate_left is not None:
                result.warnings.append(f"plate {fill.plate_left.describe()}")
        result.plate_left = fill.plate_left
        events = [(PLATE_NOT_RETURNED, fill.plate_left.detail())] if fill.plate_left is not None else []
        events += fill.events
        _finish(writer, result, events)
    if unexpected is not None:
        raise unexpected
    result.steps, result.readings, result.link_retries = fill.steps, fill.readings, devices.link_retries()
    return result


class _Fill:
    """The state of one fill while it is acquired (steps done, travel used, taps given)."""

    def __init__(self, plan: FillPlan, devices: Devices, writer: RunRecorder, clock: Clock, stop: StopToken,
                 report: Callable[[Progress], None] | None) -> None:
        self.plan, self.dev, self.writer, self.clock = plan, devices, writer, clock
        self.stop = stop
        # Progress is only built for someone who listens: a campaign without a display reads thousands
        # of times a minute, and each Progress (with its note) costs more than the rest of the bookkeeping.
        self.listening = report is not None
        self.report: Callable[[Progress], None] = report or (lambda _p: None)
        self.t0 = clock.monotonic()
        self.steps: list[StepRecord] = []
        self.readings = 0
        self.taps_total = 0
        self.start_um = devices.home_um
        self.position_um = 0.0  # relative to start_um: negative = lowered
        self.phase = "start"
        self.moved = False  # a motion was commanded during this fill
        self.plate_left: PlateLeft | None = None  # set by make_safe
        self.events: list[tuple[str, str]] = []  # stored with the final status (column checks)
        self.tails: list[StepTail] = []  # the late slope of each step's relaxation (balance drift)
        self.bare_drift_g_per_h: float | None = None  # the bare plate's drift after its zero, if any
        self.last_height_mm: float | None = None

    def acquire(self, operator: Operator) -> str:
        """Run the fill; return why it ended normally (raises on faults and stop requests)."""
        self._go_home()
        self._phase("pour", -1)
        self._ask(operator.empty_tube)
        # Zero the bare plate before every fill: the load cell's zero drifts (a campaign lasts days),
        # and an unzeroed drift goes straight into M_e (measured: +1 g by the end of the demo campaign).
        self._zero_bare_plate()
        self._phase("pour", -1)
        self._ask(lambda: operator.prepare_fill(self.plan.mass_total_g, self.plan.overload_g))
        self._await_fill()
        self.dev.tapper.reset_count()
        self._phase("baseline", -1)
        for _ in range(BASELINE_READINGS):
            self._read("baseline", None)
            self.clock.sleep(self.plan.relax.sample_period_s)
        for k in range(self.plan.steps):
            if (ended := travel_budget_reached(self.plan, k, self.position_um)) is not None:
                return ended
            self.steps.append(self._step(k))
            if (ended := density_plateau_reached(self.plan, [s.density_g_cm3 for s in self.steps])) is not None:
                return ended
        return f"{len(self.steps)} step(s) done as planned"

    @property
    def load_g(self) -> float:
        """M_t + Q (g): the most the plate can carry."""
        return self.plan.mass_total_g + self.plan.overload_g

    def _zero_bare_plate(self, attempts: int = 5, wait_s: float = 2.0) -> None:
        """Zero the emptied plate, and only a plate that reads bare.

        A plate that still carries beads (the fill poured before daq started, with ``--yes``)
        must never become the zero: every M_e would then be short by that load.  So the plate
        must read within ``bare_tolerance_g`` of the balance's zero first, and a zero the
        balance refuses as out of its range (``Z +``/``Z -``) is a failure, never a tare.  A plate
        still ringing after the emptying answers ``Z I`` (no stable reading in time): wait and
        try again a few times before calling it a fault.
        """
        self._phase("zero", -1)
        self.clock.sleep(self.plan.relax.sample_period_s)  # a balance shows a change one display update late
        for attempt in range(attempts):
            try:
                bare = self._keep(self.dev.balance.read_stable_mass(), "bare", None).mass_g
                if abs(bare) > self.plan.bare_tolerance_g:
                    raise ImplausibleReading(
                        f"the emptied plate reads {bare:.3f} g, beyond +-{self.plan.bare_tolerance_g:g} g of zero: "
                        "it is "
                        "not bare, and daq zeroes only a bare plate (empty the tube, start daq run, pour when asked)")
                self.dev.balance.zero()
                self._measure_bare_drift()
                return
            except DeviceError as exc:
                if exc.code in ("+", "-"):
                    raise ImplausibleReading(
                        f"the plate should be bare but the balance reports it out of range or refuses to zero it "
                        f"({exc.reply or exc.code}); nothing was zeroed or tared") from exc
                if exc.code != "I" or attempt == attempts - 1:
                    raise
                self.clock.sleep(wait_s)

    def _await_fill(self) -> None:
        """Wait, up to ``pour_timeout_s``, for the poured fill to show on the plate.

        The first reading after the pour must lie in [POUR_MIN_FRACTION (M_t + Q), M_t + Q +
        tolerance]: the walls may carry part of a fresh column but never almost all of it, and
        the plate cannot carry more than was poured.  A reading near zero means no fill is on
        the plate (or the plate was zeroed loaded); a stable reading above the window means a
        wrong --mass or a plate that was not bare.
        """
        low, high = POUR_MIN_FRACTION * self.load_g, self.load_g + self.plan.mass_tolerance_g
        deadline = self.clock.monotonic() + self.plan.pour_timeout_s
        self._phase("pour", -1)
        while True:
            reading = self._keep(self.dev.balance.read_mass(), "pour", None)
            if low <= reading.mass_g <= high:
                return
            if reading.mass_g > high and reading.stable:
                raise ImplausibleReading(f"after the pour the plate reads {reading.mass_g:.3f} g, more than "
                                         f"M_t + Q + tolerance = {high:g} g (check --mass/--overload)")
            if self.clock.monotonic() >= deadline:
                raise ImplausibleReading(
                    f"the fill does not show on the plate: {reading.mass_g:.3f} g after "
                    f"{self.plan.pour_timeout_s:g} s, "
                    f"expected {low:g}..{high:g} g for M_t + Q = {self.load_g:g} g")
            self._check_stop()
            self.clock.sleep(self.plan.relax.sample_period_s)

    def _ask(self, action: Callable[[], None]) -> None:
        """Wait for the operator (a stop request then ends the fill at once: nothing to finish)."""
        self.stop.waiting_for_operator = True
        try:
            action()
        finally:
            self.stop.waiting_for_operator = False

    def make_safe(self, status: RunStatus) -> list[str]:
        """Leave the rig idle after an abort or a fault; return what was done or could not be done.

        The stage gets its jog cancelled; one in alarm, or not answering, is reset and homed or
        unlocked as the rig allows (bounded in time).  Its position is then reported, so that
        nobody has to guess where an aborted fill left the plate.
        """
        if status is RunStatus.COMPLETED:
            return []
        problems = []
        stopped = False
        try:
            with interruptible(self.stop):  # a second Ctrl-C may cut the stop short (the cancel byte goes first)
                try:
                    done = self.dev.stage.make_safe(home=self.dev.may_home, unlock=self.dev.may_unlock)
                    stopped = True
                    if done:
                        problems.append(done)
                except (DaqError, ValueError) as exc:
                    problems.append(f"could not stop the stage: {exc}")
                if self.phase == "tap":
                    try:
                        self.dev.tapper.stop()
                    except (DaqError, ValueError) as exc:
                        problems.append(f"could not stop the tapper: {exc}")
        finally:  # also when a second Ctrl-C cut the stop short: the record still says what is known
            self.plate_left = self._plate_left(stopped)
        where = self.dev.stage.last_z_um
        if self.plate_left is not None and where is not None:
            # Nothing moves after a stop or a fault: the plate stays, and the record says where.
            problems.append(f"plate left at {where:.3f} um, {where - self.start_um:+.3f} um from the fill's start "
                            f"{self.start_um:.3f} um" + ("" if stopped else " (last reported; the stage was not "
                                                         "seen stopped)"))
        try:
            self.writer.flush()
        except Exception as exc:  # the final status commit below still tries
            problems.append(f"could not commit buffered readings: {exc}")
        return problems

    def _plate_left(self, stopped: bool) -> PlateLeft | None:
        """Where the plate is, from the last status report, if not at the fill's start (or not known to be)."""
        return plate_left(self.dev.stage.last_z_um, self.start_um, moved=self.moved, stopped=stopped)

    def return_to_start(self) -> None:
        """Move the plate back to where the fill started (absolute jog).

        Raise ``ReturnFailed`` if it does not get there."""
        self.phase = "home"  # not _phase: a stop request must not stop the plate going back
        if self.listening:
            self.report(Progress("home", -1, self.plan.steps, self.taps_total, None, None, self.position_um))
        self.moved = True
        try:
            self.dev.stage.move_to_um(self.start_um)
        except (DaqError, ValueError) as exc:
            where = self.dev.stage.last_z_um
            at = f"; plate at {where:.3f} um" if where is not None else ""
            raise ReturnFailed(f"the plate did not return to its start {self.start_um:.3f} um: {exc}{at}") from exc

    def _go_home(self) -> None:
        if self.dev.stage.needs_homing():
            if not (self.dev.may_home or self.dev.may_unlock):
                raise DeviceAlarm("stepper", "?", "Alarm", "stage is in Alarm (position lost); home it before "
                                  "the next fill (daq run --home)", "<Alarm|...>")
            self._phase("home", -1)
            self.moved = True
            log.info("stage in Alarm before the fill: resetting, then homing or unlocking")
            log.info("%s", self.dev.stage.recover(home=self.dev.may_home, unlock=self.dev.may_unlock))
        where = self.dev.stage.position_um()
        if abs(where - self.dev.home_um) > 1.5:
            log.info("stage at %.3f um, home %.3f um: returning before the fill", where, self.dev.home_um)
            self._phase("home", -1)
            self.moved = True
            self.dev.stage.move_to_um(self.dev.home_um)

    def _step(self, k: int) -> StepRecord:
        t_start = self._t()
        self._phase("tap", k)
        taps = self.dev.tapper.tap(self.plan.taps_for_step(k))  # what the tube got (see TaprTapper.tap)
        self.taps_total += taps
        self._phase("height", k)
        height_mm = self.dev.tapper.height_mm()
        density = self._density(height_mm)
        # Before the plate moves: a column that grew, or is looser or denser than its grains allow,
        # is no longer the one poured (daq/procedure/column_checks.py).
        bead_density = self.plan.metadata.bead_density_g_cm3
        self._column_check(k, "height", height_rise_problem(self.last_height_mm, height_mm), changed=True)
        self._column_check(k, "density", density_problem(density, bead_density))
        self.last_height_mm = height_mm
        self._phase("lower", k, density)
        self._check_move()
        self.moved = True
        self.position_um = self.dev.stage.move_by_um(-self.plan.lower_um) - self.start_um
        mass_g, relaxed, relax_s = self._relax(k, density)
        # the rules an upload is checked by too (daq.store.plausibility)
        why = (apparent_mass_problem(mass_g, self.plan.mass_total_g, self.plan.overload_g, self.plan.mass_tolerance_g)
               or density_problem(density, self.plan.metadata.bead_density_g_cm3))
        if why is not None:
            raise ImplausibleReading(f"step {k}: {why}; the step is not recorded")
        step = StepRecord(step_index=k, taps=taps, taps_total=self.taps_total,
                          height_mm=height_mm, density_g_cm3=density, lower_um=self.plan.lower_um,
                          plate_position_um=round(self.position_um, 3), mass_apparent_g=round(mass_g, 6),
                          relaxed=relaxed, relax_time_s=round(relax_s, 6), t_start_s=t_start, t_end_s=self._t())
        with interruptible(self.stop, False):  # the step and its readings, committed whole
            self.writer.add_step(step)
        if self.listening:
            self.report(Progress("step", k, self.plan.steps, self.taps_total, density, mass_g, self.position_um,
                                 relaxed, relax_s))
        return step

    def _measure_bare_drift(self) -> None:
        """Read the zeroed bare plate for a few seconds: its slope is the balance's own drift.

        Nothing on the plate moves then, so a drift shows here even where the relaxations hide it
        (a drift up while the column relaxes down).
        """
        times: list[float] = []
        masses: list[float] = []
        for _ in range(BARE_DRIFT_READINGS):
            self.clock.sleep(self.plan.relax.sample_period_s)
            masses.append(self._read("bare", None).mass_g)
            times.append(self._t())
        self.bare_drift_g_per_h = bare_plate_drift(times, masses)

    def _relax(self, k: int, density: float) -> tuple[float, bool, float]:
        criterion = self.plan.relax
        t_moved = self._t()
        tracker = RelaxTracker(criterion, t_moved)
        rise = MassRiseWatch()
        times: list[float] = []
        masses = rise.masses_g  # the readings, in order
        while True:
            reading = self._read("relax", k)
            t_s = self._t()
            times.append(t_s)
            self._column_check(k, "mass_rise", rise.add(reading.mass_g), changed=True)
            state = tracker.add(t_s, reading.mass_g)
            waited = t_s - t_moved
            if self.listening:
                self.report(Progress("relax", k, self.plan.steps, self.taps_total, density, reading.mass_g,
                                     self.position_um, note=_waiting_note(state, criterion, waited)))
            if state.relaxed or waited >= criterion.timeout_s:
                slope = late_slope_g_per_s(times, masses)
                if slope is not None:
                    self.tails.append(StepTail(k, slope, state.relaxed))
                return state.mass_g, state.relaxed, waited
            self.clock.sleep(criterion.sample_period_s)

    def _column_check(self, k: int, check: str, why: str | None, *, changed: bool = False) -> None:
        """Fail the fill, with a ``column_check`` event, when a column check found a problem.

        ``changed`` says the problem can only be a change of the column (a density out of bounds
        may also be wrong metadata or a wrong M_t, so its sentence says so itself).
        """
        if why is None:
            return
        self.events.append((COLUMN_CHECK, json.dumps({"step_index": k, "check": check, "problem": why})))
        said = f"the column changed under the fill: {why}" if changed else why
        raise ImplausibleReading(f"step {k}: {said}; the step is not recorded")

    def drift(self) -> DriftReport | None:
        """Return the balance drift the relaxations so far show, else the bare plate's (``DriftReport``), or None."""
        found = balance_drift(self.tails)
        if found is None and self.bare_drift_g_per_h is not None:
            return DriftReport(self.bare_drift_g_per_h, tuple(s.step_index for s in self.steps), "bare plate")
        return found

    def _read(self, phase: str, k: int | None):
        reading = self._keep(self.dev.balance.read_mass(), phase, k)
        self._check_stop()  # after the reading is safely buffered: "finish the current reading"
        return reading

    def _keep(self, reading, phase: str, k: int | None):
        """Buffer a reading for the store (every balance reading is kept: phase says what it was)."""
        with interruptible(self.stop, False):  # may commit the buffered readings
            self.writer.add_reading(t_s=self._t(), mass_g=reading.mass_g, stable=reading.stable, phase=phase,
                                    step_index=k)
        self.readings += 1
        return reading

    def _density(self, height_mm: float) -> float:
        if not height_mm > 0:
            raise ProtocolError("tapper", f"gauge reports a column height of {height_mm!r} mm")
        radius_cm = self.plan.diameter_cm / 2.0
        return self.plan.mass_total_g / (math.pi * radius_cm**2 * height_mm / 10.0)

    def _check_move(self) -> None:
        # The plan was checked when built; check again against where the stage really is.
        travel = -self.position_um + self.plan.lower_um
        if self.plan.lower_um > self.plan.limits.max_move_um or travel > self.plan.limits.max_travel_um:
            raise SafetyLimitError(f"lowering to {travel:g} um would exceed the rig's limits "
                                   f"({self.plan.limits.max_move_um:g} um per move, "
                                   f"{self.plan.limits.max_travel_um:g} um in total)")

    def _check_stop(self) -> None:
        self.stop.deliver()  # a second Ctrl-C noted where it could not be raised (e.g. before the fill began)
        broken_log = self.dev.traffic_error()
        if broken_log:  # the bytes still went out; the run is no longer fully recorded, so it stops
            raise RecordingError(broken_log)
        if self.stop.requested:
            raise StopRequested(f"{self.stop.reason or 'stop requested'}; stopped after the current reading")

    def _phase(self, phase: str, k: int, density: float | None = None) -> None:
        self.phase = phase
        self._check_stop()
        if self.listening:
            self.report(Progress(phase, k, self.plan.steps, self.taps_total, density, None, self.position_um))

    def _t(self) -> float:
        return round(self.clock.monotonic() - self.t0, 6)


def _waiting_note(state: RelaxState, criterion: RelaxCriterion, waited_s: float) -> str:
    """Say why a relaxation is still waiting (for the progress line); empty once it has relaxed."""
    if state.relaxed:
        return ""
    if waited_s < criterion.min_wait_s or state.n < 3 or not math.isfinite(state.drift_g):
        return f"filling the {criterion.window_s:g} s window"
    rate = state.drift_g / criterion.window_s * 60.0
    limit = criterion.tolerance_g / criterion.window_s * 60.0
    return f"M_e still moving {rate:.3g} g/min (relaxed at <= {limit:.3g} g/min)"


def _finish(writer: RunRecorder, result: FillResult, events: list[tuple[str, str]]) -> None:
    """Commit the final status and reason, with ``events`` (where the plate was left), in one transaction.

    Under ``daq.cli.signals.stop_on_signals`` no Ctrl-C is raised here (``run_fill`` calls this
    outside every ``interruptible`` stretch).  A caller without it gets Python's default handler:
    a KeyboardInterrupt landing in this commit rolls it back, so it is tried once more, and the
    status says what the data is (a run whose steps were all done is completed).
    """
    reason = result.reason + "".join(f"; {w}" for w in result.warnings)
    try:
        try:
            writer.finish(result.status, reason, events)
        except KeyboardInterrupt:
            writer.finish(result.status, reason, events)
    except writer.store_errors as exc:  # the store is gone: say so; the next start marks it interrupted
        result.warnings.append(f"could not record the final status in the run store: {exc}")


def _header(plan: FillPlan, devices: Devices, campaign: str | None, config: dict[str, Any],
            software_version: str) -> RunHeader:
    rig = RigInfo(name=devices.rig_name, diameter_cm=plan.diameter_cm, max_move_um=plan.limits.max_move_um,
                  max_travel_um=plan.limits.max_travel_um, is_simulated=devices.is_simulated)
    return RunHeader(rig=rig, mass_total_g=plan.mass_total_g, overload_g=plan.overload_g,
                     diameter_cm=plan.diameter_cm, lower_um=plan.lower_um,
                     taps_per_step=None if plan.tap_schedule else plan.taps_per_step,
                     steps_planned=plan.steps, devices=devices.identities,
                     config={**config, "stage_home_um": devices.home_um}, campaign=campaign,
                     metadata=plan.metadata, software_version=software_version)
