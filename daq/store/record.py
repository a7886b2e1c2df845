"""The run record, named once: every field of a rig, a run and a step with its unit and range.

``RigInfo``, ``FillMetadata``, ``RunHeader`` and ``StepRecord`` are what ``daq`` writes to the
store (``daq/store/writer.py``); each field is annotated with a ``Quantity``: its unit, what
it means and, for numbers, the ``Limit`` a value must lie in.  The rest is derived from here:

* the store's columns (``daq/store/schema.py``) carry these names (checked by a test);
* the fill plan (``daq/procedure/plan.py``) and with it ``daq run``, ``daq rig add`` and the
  rig profiles refuse a value with ``Limit.message``;
* the service's pydantic models (``service/schemas/__init__.py``) build their ``Field`` bounds and
  their error messages from the same ``Limit``.

The ranges are sanity limits for a bench-top column, not physics: they exist so that a typo
(``mass_total_g=1e30``) is refused, naming the field, the value, the allowed range and the unit.
A measured value is never refused for being outside them when it is acquired (nothing is lost);
they bound what is *asked for* (a plan, an upload).
"""

from __future__ import annotations

import enum
import math
import uuid
from dataclasses import dataclass, field, fields, replace
from typing import Annotated, Any, get_type_hints

from daq.errors import PlanError


class RunStatus(str, enum.Enum):
    """Life cycle of a run (one fill of the column)."""

    RUNNING = "running"  # a writer is (or was, if it died) acquiring it
    COMPLETED = "completed"  # all planned steps done, or a normal stop criterion was met
    ABORTED = "aborted"  # stopped on purpose (Ctrl-C); everything acquired is kept
    FAILED = "failed"  # stopped by a hardware / protocol fault; reason says which
    INTERRUPTED = "interrupted"  # found 'running' with no live writer (crash, kill -9, power)


@dataclass(frozen=True)
class Limit:
    """An allowed range ``low <= value <= high`` (``<`` at an open end), in ``unit``."""

    low: float
    high: float
    unit: str
    low_open: bool = False
    high_open: bool = False
    integer: bool = False

    def contains(self, value: object) -> bool:
        """Return whether ``value`` is a number (an ``int`` if ``integer``) inside the range."""
        if isinstance(value, bool) or not isinstance(value, int if self.integer else (int, float)):
            return False
        if not math.isfinite(value):
            return False
        above = self.low < value if self.low_open else self.low <= value
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    @property
    def range_text(self) -> str:
        """The range as written in every error message, e.g. ``(0, 90) deg`` or ``[1, 200] taps``."""
        low, high = (f"{int(x)}" if self.integer else f"{x:g}" for x in (self.low, self.high))
        text = f"{'(' if self.low_open else '['}{low}, {high}{')' if self.high_open else ']'}"
        return f"{text} {self.unit}".rstrip()

    def message(self, name: str, value: object) -> str:
        """The one-line refusal: ``name=value is outside RANGE UNIT`` (``(an integer)`` for counts)."""
        return f"{name}={value!r} is outside {self.range_text}" + (" (an integer)" if self.integer else "")

    def check(self, name: str, value: object) -> None:
        """Raise ``PlanError`` (a ``ValueError``) with ``message`` unless the range contains ``value``."""
        if not self.contains(value):
            raise PlanError(self.message(name, value))

    def narrowed(self, **changes: Any) -> Limit:
        """The same limit with some ends changed (a procedure that asks for less than the record holds)."""
        return replace(self, **changes)


@dataclass(frozen=True)
class Quantity:
    """What a record field is: its unit (``""`` for text and flags), its meaning, its range or length."""

    unit: str
    description: str
    limit: Limit | None = None
    max_length: int | None = None  # text: the longest string the store takes


def _q(unit: str, description: str, low: float | None = None, high: float | None = None, **ends: bool) -> Quantity:
    limit = None if low is None or high is None else Limit(low, high, unit, **ends)
    return Quantity(unit, description, limit)


def _text(description: str, max_length: int) -> Quantity:
    return Quantity("", description, max_length=max_length)


# Quantities shared by more than one record (a step's lowering and the run's planned one).
LOWER = _q("um", "commanded lowering of the bottom plate per step", 0.0, 1.0e5)
DIAMETER = _q("cm", "tube diameter D", 0.1, 1000.0)
TAPS = _q("taps", "taps given in this step", 0, 1_000_000, integer=True)
MAX_STEPS = 10_000


@dataclass(frozen=True)
class RigInfo:
    """The rig a run is acquired on (``rigs`` row, created on first use, limits kept current)."""

    name: Annotated[str, _text("rig name", 100)]
    diameter_cm: Annotated[float, DIAMETER]
    max_move_um: Annotated[float, _q("um", "per-move lowering limit", 0.0, 5000.0, low_open=True)]
    max_travel_um: Annotated[float, _q("um", "total lowering budget per fill", 0.0, 50000.0, low_open=True)]
    is_simulated: bool = False
    note: str | None = None


@dataclass(frozen=True)
class FillMetadata:
    """What is known about the fill besides the numbers the procedure needs (all optional).

    Checked when built: a value outside its range raises ``PlanError`` naming it.
    """

    bead_type: Annotated[str | None, _text("bead material and size, free text", 200)] = None
    bead_density_g_cm3: Annotated[float | None, _q("g/cm3", "grain material density", 0.0, 30.0,
                                                   low_open=True)] = None
    bead_diameter_mm: Annotated[float | None, _q("mm", "grain diameter", 0.0, 1000.0, low_open=True)] = None
    phi_w_deg: Annotated[float | None, _q("deg", "wall friction angle", 0.0, 90.0, low_open=True,
                                          high_open=True)] = None
    phi_deg: Annotated[float | None, _q("deg", "internal friction angle", 0.0, 90.0, low_open=True,
                                        high_open=True)] = None
    operator: Annotated[str | None, _text("who ran it", 200)] = None
    note: Annotated[str | None, _text("free text", 2000)] = None

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class RunHeader:
    """Everything known about a run before its first motion (the columns of ``runs`` it fills)."""

    rig: RigInfo
    mass_total_g: Annotated[float, _q("g", "poured mass M_t", 1.0e-3, 1.0e6)]
    overload_g: Annotated[float, _q("g", "piston mass Q", 0.0, 1.0e6)]
    diameter_cm: Annotated[float, DIAMETER]
    taps_per_step: Annotated[int | None, _q("taps", "taps before each height reading (None: a schedule)",
                                            0, 1_000_000, integer=True)]
    lower_um: Annotated[float, LOWER]
    steps_planned: Annotated[int, _q("steps", "most steps the fill may take", 1, MAX_STEPS, integer=True)]
    devices: dict[str, object] = field(default_factory=dict)
    config: dict[str, object] = field(default_factory=dict)
    campaign: str | None = None
    metadata: FillMetadata = field(default_factory=FillMetadata)
    software_version: str = ""
    client_id: str = field(default_factory=lambda: uuid.uuid4().hex)


@dataclass(frozen=True)
class StepRecord:
    """One completed step, as the procedure measured it (the columns of ``steps``, in order)."""

    step_index: Annotated[int, _q("", "0-based position of the step in its run")]
    taps: Annotated[int, TAPS]
    taps_total: Annotated[int, _q("taps", "taps since the fill", 0, 100_000_000, integer=True)]
    height_mm: Annotated[float, _q("mm", "column height from the gauge", 0.0, 1.0e5, low_open=True)]
    density_g_cm3: Annotated[float, _q("g/cm3", "bulk density M_t / (pi R^2 H) after the taps", 0.01, 30.0)]
    lower_um: Annotated[float, LOWER]
    plate_position_um: Annotated[float, _q("um", "plate position from the fill start; negative = lowered",
                                           -1.0e7, 1.0e7)]
    mass_apparent_g: Annotated[float, _q("g", "relaxed apparent mass M_e", -1.0e6, 1.0e6)]
    relaxed: Annotated[bool, _q("", "the relaxation criterion was met (False: it timed out)")]
    relax_time_s: Annotated[float, _q("s", "time from the end of the lowering to relaxed", 0.0, 1.0e6)]
    t_start_s: Annotated[float, _q("s", "step start on the acquisition clock", 0.0, 1.0e8)]
    t_end_s: Annotated[float, _q("s", "step end on the acquisition clock", 0.0, 1.0e8)]


def quantities(record: type) -> dict[str, Quantity]:
    """Return ``{field name: Quantity}`` for the annotated fields of ``record``, in field order."""
    hints = get_type_hints(record, include_extras=True)
    found = {}
    for f in fields(record):
        meta = [m for m in getattr(hints[f.name], "__metadata__", ()) if isinstance(m, Quantity)]
        if meta:
            found[f.name] = meta[0]
    return found


def limit_of(table: dict[str, Quantity], name: str) -> Limit:
    """Return the limit of field ``name`` in ``table`` (``RUN``, ``STEP``, ``RIG``); KeyError if it has none."""
    limit = table[name].limit
    if limit is None:
        raise KeyError(f"{name} has no range")
    return limit


def check_fields(record: object) -> None:
    """Raise ``PlanError`` for the first field of ``record`` outside its limit or too long (None passes)."""
    for name, quantity in quantities(type(record)).items():
        value = getattr(record, name)
        if value is None:
            continue
        if quantity.limit is not None:
            quantity.limit.check(name, value)
        if quantity.max_length is not None and (not isinstance(value, str) or len(value) > quantity.max_length):
            raise PlanError(f"{name}={_short(value)} is longer than {quantity.max_length} characters")


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:30]}...' ({len(str(value))} characters)"


RIG = quantities(RigInfo)
RUN = {**quantities(RunHeader), **quantities(FillMetadata)}
STEP = quantities(StepRecord)
STEP_FIELDS = tuple(f.name for f in fields(StepRecord))
# The columns of ``runs`` that a RunHeader fills, in the order ``daq show`` prints them.
RUN_FIELDS = ("mass_total_g", "overload_g", "diameter_cm", *(f.name for f in fields(FillMetadata)),
              "taps_per_step", "lower_um", "steps_planned")
