"""``fill_plan``: one fill of the column as a Bluesky plan, the procedure of ``daq run``.

The same steps as ``daq.procedure.fill.run_fill``, in the same order and with the same checks, built
on the procedure's own pieces (``FillPlan`` with its validation and safety limits, the relaxation
criterion ``RelaxTracker``, the ends ``travel_budget_reached`` and ``density_plateau_reached``, the
pour window and the plate tolerance): bring the stage home if a previous fill left it away; have the
operator empty the tube; zero the plate, only if it reads bare; have the operator pour (on a
simulated rig the simulator pours) and wait for the fill to show on the balance; a baseline; then up
to K steps of tap -> height -> density -> lower -> relax -> plausibility; finally the plate goes
back to where the fill started.

Documents, besides the start and stop:

* stream ``primary``: one event per step, its keys the fields of the run store's step record
  (``mass_apparent_g`` = M_e, ``density_g_cm3``, ``plate_position_um`` from the fill's start, ...);
* stream ``readings``: every balance reading, with its ``phase`` (bare, pour, baseline, relax),
  ``step_index`` (-1 outside a step) and ``t_s`` on the rig's clock;
* stream ``outcome``: one event saying how the fill ended (``status`` completed, aborted or
  failed; ``reason``; ``plate_left``, where the plate was left if not at its start, as JSON).

The start document's ``silolab`` entry holds the run's header (plan, rig, device identities);
``daq.bluesky.store.StoreWriter`` turns the documents into one stored run.

A fill cannot be rewound (the beads are poured, tapped, the plate lowered), so the plan clears
its checkpoint: a RunEngine pause ends it as an abort.  How a fill ends, and where the plate is:

* completed: the plate returns to the fill's start;
* ``RE.stop()``: after the exchange in progress the stage is stopped, then the plate returns to
  the fill's start; the run is stored ``aborted`` (its steps kept), exit status ``success``;
* ``RE.abort()``, a pause, a device fault or an implausible reading: the stage is stopped and the
  plate stays where it is, as after Ctrl-C in ``daq run``; the outcome (and the store) says where,
  and ``daq run`` refuses the next fill on that rig until ``--plate-checked``;
* ``RE.halt()``: no cleanup (Bluesky's meaning of halt): the RunEngine stops the stage, nothing
  returns it, and the store records the plate as left at an unknown position.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Generator, Sequence
from dataclasses import asdict, fields
from typing import Any, get_type_hints

import bluesky.plan_stubs as bps
from bluesky.utils import FailedPause, Msg, PlanHalt, RequestAbort, RequestStop
from ophyd_async.core import SignalR, soft_signal_r_and_setter

from daq.bluesky.context import RigContext
from daq.bluesky.devices import Balance, PlateStage, Tapper, shared_context
from daq.errors import (
    DaqError,
    DeviceAlarm,
    DeviceError,
    ImplausibleReading,
    ProtocolError,
    RecordingError,
    SafetyLimitError,
)
from daq.procedure.fill import (
    BASELINE_READINGS,
    PLATE_AT_START_UM,
    POUR_MIN_FRACTION,
    density_plateau_reached,
    plate_left,
    travel_budget_reached,
)
from daq.procedure.plan import FillMetadata, FillPlan, RelaxCriterion
from daq.procedure.relax import RelaxTracker
from daq.store.plate import PlateLeft
from daq.store.record import RunStatus, StepRecord, quantities

Plan = Generator[Msg, Any, Any]
HEADER_VERSION = 1
_UNITS = {name: q.unit or None for name, q in quantities(StepRecord).items()}


def fill_plan(balance: Balance, stage: PlateStage, tapper: Tapper, *, mass_total_g: float,
              taps: int | Sequence[int], lower_um: float, steps: int = 10, overload_g: float = 0.0,
              relax: RelaxCriterion | None = None, metadata: FillMetadata | None = None,
              campaign: str | None = None, plate_checked: bool = False, md: dict[str, Any] | None = None,
              **options: Any) -> Plan:
    """Return the plan of one fill on the rig of ``balance``, ``stage`` and ``tapper`` (from ``open_rig``).

    ``taps`` is the taps before each height reading, or one count per step (the list then sets
    the number of steps); ``options`` are any other ``FillPlan`` field (``density_plateau_g_cm3``,
    ``pour_timeout_s``, ``bare_tolerance_g``, ...).  The tube diameter and the stage's limits are
    the rig's.  Bad values raise ``PlanError`` (or ``SafetyLimitError``) here, naming the value,
    the range and the unit, before anything moves.  ``plate_checked`` says that the operator
    checked the plate a previous run left lowered (``StoreWriter`` refuses the fill otherwise, as
    ``daq run`` without ``--plate-checked``).  ``md`` is added to the start document.
    """
    context = shared_context(balance, stage, tapper)
    schedule = (int(taps),) if isinstance(taps, int) else tuple(int(t) for t in taps)
    given = {f.name: getattr(metadata, f.name) for f in fields(FillMetadata)} if metadata else {}
    merged = FillMetadata(**{**asdict(context.metadata), **{k: v for k, v in given.items() if v is not None}})
    plan = FillPlan(mass_total_g=mass_total_g, overload_g=overload_g, taps_per_step=schedule[0],
                    tap_schedule=schedule if len(schedule) > 1 else (), lower_um=lower_um, steps=steps,
                    diameter_cm=context.diameter_cm, limits=context.limits, relax=relax or RelaxCriterion(),
                    metadata=merged, **options)
    start_md = {"plan_name": "fill_plan",
                "silolab": {**_header(plan, context, campaign, balance), "plate_checked": bool(plate_checked)},
                "plan_args": {"mass_total_g": mass_total_g, "overload_g": overload_g, "taps": list(schedule),
                              "lower_um": lower_um, "steps": plan.steps}, **(md or {})}
    return _Fill(plan, context, balance, stage, tapper).run(start_md)


def _header(plan: FillPlan, context: RigContext, campaign: str | None, balance: Balance) -> dict[str, Any]:
    """The run's header for the store (``daq.store.record.RunHeader``, as ``run_fill`` builds it)."""
    devices = context.devices
    from importlib.metadata import PackageNotFoundError, version

    try:
        software = version("silolab")
    except PackageNotFoundError:
        software = "unknown"
    return {"version": HEADER_VERSION,
            "rig": {"name": devices.rig_name, "diameter_cm": plan.diameter_cm,
                    "max_move_um": plan.limits.max_move_um, "max_travel_um": plan.limits.max_travel_um,
                    "is_simulated": devices.is_simulated},
            "mass_total_g": plan.mass_total_g, "overload_g": plan.overload_g, "diameter_cm": plan.diameter_cm,
            "lower_um": plan.lower_um, "taps_per_step": None if plan.tap_schedule else plan.taps_per_step,
            "steps_planned": plan.steps, "devices": _jsonable(devices.identities),
            "config": _jsonable({**context.config, "plan": plan.to_dict(), "stage_home_um": devices.home_um,
                                 "bluesky": {"plan": "fill_plan"}}),
            "campaign": campaign, "metadata": asdict(plan.metadata), "software_version": software,
            "keys": {"mass_g": balance.mass.name, "stable": balance.stable.name}}


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return str(value)


class _Signals:
    """Soft signals named after what they hold, read into one stream's events."""

    def __init__(self, spec: dict[str, tuple[type, Any, str | None]]) -> None:
        self.signals: dict[str, SignalR[Any]] = {}
        self._setters: dict[str, Callable[[Any], None]] = {}
        for name, (datatype, initial, units) in spec.items():
            self.signals[name], self._setters[name] = soft_signal_r_and_setter(datatype, initial, name=name,
                                                                              units=units)

    def note(self, **values: Any) -> None:
        for name, value in values.items():
            self._setters[name](value)

    def connect(self) -> Plan:
        for signal in self.signals.values():
            yield from _await(signal.connect)


def _await(factory: Callable[[], Any]) -> Plan:
    """Await ``factory()`` in the RunEngine's loop and return its result (its error is raised here)."""
    box: dict[str, Any] = {}

    async def go() -> None:
        box["value"] = await factory()

    tasks = yield from bps.wait_for([go])
    for task in tasks or ():
        error = task.exception()
        if error is not None:  # the RunEngine hands back the task; its error is the plan's to raise
            raise error
    return box.get("value")


class _Fill:
    """One fill being acquired as a plan: the state ``run_fill``'s ``_Fill`` keeps, in plan form."""

    def __init__(self, plan: FillPlan, context: RigContext, balance: Balance, stage: PlateStage,
                 tapper: Tapper) -> None:
        self.plan, self.context = plan, context
        self.balance, self.stage, self.tapper = balance, stage, tapper
        self.driver = context.devices.stage
        self.start_um = context.devices.home_um
        self.position_um = 0.0  # from the fill's start; negative = lowered
        self.taps_total = 0
        self.densities: list[float] = []
        self.phase = "start"
        self.moved = False
        self.t0 = 0.0
        self.steps = _Signals(_step_spec())
        self.reading = _Signals({"phase": (str, "", None), "step_index": (int, -1, None),
                                 "t_s": (float, 0.0, "s")})
        self.outcome = _Signals({"status": (str, "", None), "reason": (str, "", None), "plate_left": (str, "", None)})

    # -- the run and how it ends -------------------------------------------------------------------

    def run(self, md: dict[str, Any]) -> Plan:
        for group in (self.steps, self.reading, self.outcome):
            yield from group.connect()
        yield from bps.open_run(md)
        yield from bps.clear_checkpoint()  # not rewindable: a pause aborts the fill (see the module docstring)
        status, reason, going_back = RunStatus.FAILED, "", False
        raised: BaseException | None = None  # raised again once the plate is safe and the outcome emitted
        try:
            self.t0 = yield from self._call(self.context.clock.monotonic)
            reason = yield from self._acquire()
            status = RunStatus.COMPLETED
            if self.plan.return_to_start:
                try:
                    yield from self._return_to_start()
                except (DaqError, ValueError) as exc:
                    status, reason = RunStatus.FAILED, f"{reason}, but {self._not_returned(exc)}"
        except (PlanHalt, GeneratorExit):
            raise  # no cleanup on a halt: the RunEngine stops the stage; the store says "unknown position"
        except RequestStop as exc:  # Bluesky's graceful stop: the cleanup returns the plate; exit status success
            status, reason, going_back, raised = RunStatus.ABORTED, "stopped by the RunEngine (RE.stop)", True, exc
        except (RequestAbort, FailedPause) as exc:
            status, reason, raised = RunStatus.ABORTED, "aborted by the RunEngine (RE.abort or a pause)", exc
        except (DaqError, ValueError) as exc:
            status, reason, raised = RunStatus.FAILED, f"{type(exc).__name__}: {exc}", exc
        except asyncio.CancelledError as exc:
            status, reason, raised = RunStatus.ABORTED, "cancelled", exc
        except Exception as exc:
            status, reason, raised = RunStatus.FAILED, f"internal error: {exc!r}", exc
        plate_left, warnings = None, []
        if status is not RunStatus.COMPLETED:  # as run_fill: a completed fill has nothing to make safe
            plate_left, warnings = yield from self._make_safe(return_to_start=going_back)
        self.outcome.note(status=status.value, reason=reason + "".join(f"; {w}" for w in warnings),
                          plate_left=plate_left.detail() if plate_left is not None else "")
        yield from self._event("outcome", self.outcome)
        if raised is not None:
            raise raised
        # A completed fill whose plate did not get back is a failure, though nothing was raised.
        yield from bps.close_run(exit_status="success" if status is RunStatus.COMPLETED else "fail", reason=reason)
        return status.value

    def _not_returned(self, exc: Exception) -> str:
        where = self.driver.last_z_um
        at = f"; plate at {where:.3f} um" if where is not None else ""
        return f"the plate did not return to its start {self.start_um:.3f} um: {exc}{at}"

    def _make_safe(self, *, return_to_start: bool) -> Plan:
        """Stop the stage (and the tapper if it was tapping); return the plate if asked; say where it is."""
        problems: list[str] = []
        stopped = False
        try:
            done = yield from _await(self.stage.make_safe)
            stopped = True
            if done:
                problems.append(done)
        except (DaqError, ValueError) as exc:
            problems.append(f"could not stop the stage: {exc}")
        if self.phase == "tap":
            try:
                yield from _await(self.tapper.stop)
            except (DaqError, ValueError) as exc:
                problems.append(f"could not stop the tapper: {exc}")
        if return_to_start and stopped:
            try:
                yield from self._return_to_start()
            except (DaqError, ValueError) as exc:
                problems.append(self._not_returned(exc))
        plate_left = self._plate_left(stopped)
        where = self.driver.last_z_um
        if plate_left is not None and where is not None:
            problems.append(f"plate left at {where:.3f} um, {where - self.start_um:+.3f} um from the fill's start "
                            f"{self.start_um:.3f} um")
        return plate_left, problems

    def _plate_left(self, stopped: bool) -> PlateLeft | None:
        """Where the plate is, from the last status report, if not at the fill's start (as ``run_fill``)."""
        return plate_left(self.driver.last_z_um, self.start_um, moved=self.moved, stopped=stopped)

    def _return_to_start(self) -> Plan:
        self.phase = "home"
        self.moved = True
        yield from bps.mv(self.stage, self.start_um)
        self.position_um = self.driver.last_z_um - self.start_um if self.driver.last_z_um is not None else 0.0

    # -- the procedure -----------------------------------------------------------------------------

    def _acquire(self) -> Plan:
        yield from self._go_home()
        self.phase = "pour"
        yield from self._operator(self.context.operator.empty_tube)
        yield from self._zero_bare_plate()
        self.phase = "pour"
        yield from self._operator(self.context.operator.prepare_fill, self.plan.mass_total_g, self.plan.overload_g)
        yield from self._await_fill()
        yield from _await(self.tapper.reset_count)
        self.phase = "baseline"
        for _ in range(BASELINE_READINGS):
            yield from self._read("baseline", None, stable=False)
            yield from self._sleep(self.plan.relax.sample_period_s)
        for k in range(self.plan.steps):
            if (ended := travel_budget_reached(self.plan, k, self.position_um)) is not None:
                return ended
            yield from self._step(k)
            if (ended := density_plateau_reached(self.plan, self.densities)) is not None:
                return ended
        return f"{len(self.densities)} step(s) done as planned"

    @property
    def load_g(self) -> float:
        """M_t + Q (g): the most the plate can carry."""
        return self.plan.mass_total_g + self.plan.overload_g

    def _go_home(self) -> Plan:
        devices = self.context.devices
        needs = yield from self._call(self.driver.needs_homing)
        if needs:
            if not (devices.may_home or devices.may_unlock):
                raise DeviceAlarm("stepper", "?", "Alarm", "stage is in Alarm (position lost); home it before "
                                  "the next fill (open_rig(..., home=True))", "<Alarm|...>")
            self.phase, self.moved = "home", True
            yield from self._call(self.driver.recover, home=devices.may_home, unlock=devices.may_unlock)
        where = yield from self._call(self.driver.position_um)
        if abs(where - self.start_um) > PLATE_AT_START_UM:
            self.phase, self.moved = "home", True
            yield from bps.mv(self.stage, self.start_um)

    def _zero_bare_plate(self, attempts: int = 5, wait_s: float = 2.0) -> Plan:
        """Zero the emptied plate, and only a plate that reads bare (as ``run_fill``)."""
        self.phase = "zero"
        yield from self._sleep(self.plan.relax.sample_period_s)
        for attempt in range(attempts):
            try:
                bare, _ = yield from self._read("bare", None, stable=True)
                if abs(bare) > self.plan.bare_tolerance_g:
                    raise ImplausibleReading(
                        f"the emptied plate reads {bare:.3f} g, beyond +-{self.plan.bare_tolerance_g:g} g of zero: "
                        "it is not bare, and daq zeroes only a bare plate (empty the tube, start the plan, pour "
                        "when asked)")
                yield from _await(self.balance.zero)
                return
            except DeviceError as exc:
                if exc.code in ("+", "-"):
                    raise ImplausibleReading(
                        f"the plate should be bare but the balance reports it out of range or refuses to zero it "
                        f"({exc.reply or exc.code}); nothing was zeroed or tared") from exc
                if exc.code != "I" or attempt == attempts - 1:
                    raise
                yield from self._sleep(wait_s)

    def _await_fill(self) -> Plan:
        """Wait, up to ``pour_timeout_s``, for the poured fill to show on the plate (as ``run_fill``)."""
        low, high = POUR_MIN_FRACTION * self.load_g, self.load_g + self.plan.mass_tolerance_g
        deadline = (yield from self._call(self.context.clock.monotonic)) + self.plan.pour_timeout_s
        while True:
            mass_g, stable = yield from self._read("pour", None, stable=False)
            if low <= mass_g <= high:
                return
            if mass_g > high and stable:
                raise ImplausibleReading(f"after the pour the plate reads {mass_g:.3f} g, more than "
                                         f"M_t + Q + tolerance = {high:g} g (check mass_total_g/overload_g)")
            if (yield from self._call(self.context.clock.monotonic)) >= deadline:
                raise ImplausibleReading(
                    f"the fill does not show on the plate: {mass_g:.3f} g after {self.plan.pour_timeout_s:g} s, "
                    f"expected {low:g}..{high:g} g for M_t + Q = {self.load_g:g} g")
            yield from self._sleep(self.plan.relax.sample_period_s)

    def _step(self, k: int) -> Plan:
        t_start = yield from self._t()
        self.phase = "tap"
        yield from bps.mv(self.tapper, self.plan.taps_for_step(k))
        taps = yield from _await(self.tapper.taps.get_value)
        self.taps_total += taps
        self.phase = "height"
        height_mm = yield from _await(self.tapper.height.get_value)
        if not height_mm > 0:
            raise ProtocolError("tapper", f"gauge reports a column height of {height_mm!r} mm")
        density = self.plan.mass_total_g / (math.pi * (self.plan.diameter_cm / 2.0) ** 2 * height_mm / 10.0)
        self.phase = "lower"
        travel = -self.position_um + self.plan.lower_um
        if self.plan.lower_um > self.plan.limits.max_move_um or travel > self.plan.limits.max_travel_um:
            raise SafetyLimitError(f"lowering to {travel:g} um would exceed the rig's limits "
                                   f"({self.plan.limits.max_move_um:g} um per move, "
                                   f"{self.plan.limits.max_travel_um:g} um in total)")
        self.moved = True
        yield from bps.mv(self.stage, self.start_um + self.position_um - self.plan.lower_um)
        end_um = self.driver.last_z_um
        self.position_um = (end_um if end_um is not None else (yield from self._call(self.driver.position_um))) \
            - self.start_um
        mass_g, relaxed, relax_s = yield from self._relax(k)
        tolerance = self.plan.mass_tolerance_g
        if not -tolerance <= mass_g <= self.load_g + tolerance:
            raise ImplausibleReading(
                f"step {k}: apparent mass {mass_g:.3f} g is outside [-{tolerance:g}, "
                f"M_t + Q + {tolerance:g} = {self.load_g + tolerance:g}] g; the step is not recorded")
        t_end = yield from self._t()
        self.densities.append(density)
        self.steps.note(step_index=k, taps=taps, taps_total=self.taps_total, height_mm=height_mm,
                        density_g_cm3=density, lower_um=self.plan.lower_um,
                        plate_position_um=round(self.position_um, 3), mass_apparent_g=round(mass_g, 6),
                        relaxed=relaxed, relax_time_s=round(relax_s, 6), t_start_s=t_start, t_end_s=t_end)
        yield from self._event("primary", self.steps)

    def _relax(self, k: int) -> Plan:
        criterion = self.plan.relax
        self.phase = "relax"
        t_moved = yield from self._t()
        tracker = RelaxTracker(criterion, t_moved)
        while True:
            mass_g, _ = yield from self._read("relax", k, stable=False)
            now = yield from self._t()
            state = tracker.add(now, mass_g)
            waited = now - t_moved
            if state.relaxed or waited >= criterion.timeout_s:
                return state.mass_g, state.relaxed, waited
            yield from self._sleep(criterion.sample_period_s)

    # -- helpers -----------------------------------------------------------------------------------

    def _read(self, phase: str, k: int | None, *, stable: bool) -> Plan:
        """Take one balance reading and emit it in the ``readings`` stream; return (mass_g, stable)."""
        yield from bps.mv(self.balance.wait_stable, stable)
        yield from bps.trigger(self.balance, wait=True)
        t_s = yield from self._t()
        self.reading.note(phase=phase, step_index=-1 if k is None else k, t_s=t_s)
        yield from bps.create("readings")
        reading = yield from bps.read(self.balance)
        for signal in self.reading.signals.values():
            yield from bps.read(signal)
        yield from bps.save()
        broken = self.context.devices.traffic_error()
        if broken:  # the bytes went out, but the run is no longer fully recorded: it stops
            raise RecordingError(broken)
        return reading[self.balance.mass.name]["value"], reading[self.balance.stable.name]["value"]

    def _event(self, stream: str, group: _Signals) -> Plan:
        yield from bps.create(stream)
        for signal in group.signals.values():
            yield from bps.read(signal)
        yield from bps.save()

    def _call(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Plan:
        return (yield from _await(lambda: self.context.worker.run(fn, *args, **kwargs)))

    def _sleep(self, seconds: float) -> Plan:
        yield from self._call(self.context.clock.sleep, seconds)

    def _t(self) -> Plan:
        now = yield from self._call(self.context.clock.monotonic)
        return round(now - self.t0, 6)

    def _operator(self, action: Callable[..., None], *args: Any) -> Plan:
        # Its own thread, not the rig's worker: a prompt waiting for Enter must not hold up a stop of the stage.
        yield from _await(lambda: asyncio.to_thread(action, *args))


def _step_spec() -> dict[str, tuple[type, Any, str | None]]:
    """One soft signal per field of the store's step record: its Python type and its unit."""
    hints = get_type_hints(StepRecord)
    return {f.name: (hints[f.name], hints[f.name](), _UNITS.get(f.name)) for f in fields(StepRecord)}
