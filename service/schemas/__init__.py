"""Pydantic I/O models.  Inputs forbid unknown fields; every number carries its unit in its name.

The fields of an uploaded run and its steps are the run record's (``daq.store.record``): their
bounds are generated from the record's limits (``bounded``) and a value outside them is refused
with the same message ``daq run`` gives -- the field, the value, the allowed range and the unit.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any, ClassVar, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    ValidatorFunctionWrapHandler,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError, PydanticUndefined

from daq.store.record import MAX_STEPS, RUN, STEP, Quantity

_RANGE_ERRORS = frozenset({"greater_than", "greater_than_equal", "less_than", "less_than_equal"})


def _as_utc(value: datetime) -> datetime:
    # The store keeps UTC without an offset (SQLite has no time-zone type): say so on the wire.
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


# Read back as RFC 3339 with an explicit offset ("2026-12-16T20:04:14.123456Z"); uploads may
# carry any offset (converted to UTC) or none (taken as UTC).
UtcTime = Annotated[datetime, AfterValidator(_as_utc)]
Text = Annotated[str, Field(max_length=2000)]


def _text_only(value: Any) -> Any:
    # pydantic reads a number as seconds since 1970; an upload's time is RFC 3339 text (no number for a string)
    if not isinstance(value, (str, datetime)):
        raise PydanticCustomError("datetime_type", "Input should be an RFC 3339 date-time string, "
                                                   "e.g. 2026-12-16T20:04:14Z")
    return value


UtcTimeText = Annotated[UtcTime, BeforeValidator(_text_only)]


def bounded(quantity: Quantity, default: Any = PydanticUndefined, *, description: str | None = None) -> Any:
    """A ``Field`` with the record's bounds for ``quantity`` (``daq.store.record``): range, finiteness, length."""
    bounds: dict[str, Any] = {}
    if quantity.limit is not None:
        limit = quantity.limit
        bounds["gt" if limit.low_open else "ge"] = limit.low
        bounds["lt" if limit.high_open else "le"] = limit.high
        if not limit.integer:
            bounds["allow_inf_nan"] = False
    if quantity.max_length is not None:
        bounds["max_length"] = quantity.max_length
    # strict: a JSON true is not 1.0 g, "5" is not 5 taps, and 5 is not a bead type
    return Field(default, description=description, strict=True, **bounds)


class _RecordInput(BaseModel):
    """An upload of record fields: a value out of range is refused in the record's own words.

    The bounds are pydantic's (``bounded``), so /openapi.json states them; only the message is
    replaced by ``Limit.message`` -- ``diameter_cm=2000 is outside [0.1, 1000] cm`` -- which is
    what ``daq run`` says of the same value.  The error ``type`` stays pydantic's.
    """

    model_config = ConfigDict(extra="forbid")
    record: ClassVar[dict[str, Quantity]] = {}

    @field_validator("*", mode="wrap")
    @classmethod
    def _range_in_the_records_words(cls, value: Any, handler: ValidatorFunctionWrapHandler,
                                    info: ValidationInfo) -> Any:
        try:
            return handler(value)
        except ValidationError as exc:
            quantity = cls.record.get(info.field_name or "")
            errors = exc.errors()
            if quantity is None or quantity.limit is None or len(errors) != 1 or errors[0]["loc"] != () \
                    or errors[0]["type"] not in _RANGE_ERRORS:
                raise
            message = quantity.limit.message(info.field_name or "", value)
            raise PydanticCustomError(errors[0]["type"], "{message}", {"message": message}) from None


class StepCreate(_RecordInput):
    """One tap -> lower -> relax step of an uploaded run.  Only density and M_e are required."""

    record = STEP

    density_g_cm3: float = bounded(STEP["density_g_cm3"], description="bulk density after the taps")
    mass_apparent_g: float = bounded(STEP["mass_apparent_g"], description="relaxed M_e")
    taps: int = bounded(STEP["taps"], 0, description="taps in this step")
    taps_total: int | None = bounded(STEP["taps_total"], None, description="default: running sum of taps")
    height_mm: float | None = bounded(STEP["height_mm"], None, description="default: M_t / (density pi R^2)")
    lower_um: float = bounded(STEP["lower_um"], 0.0)
    plate_position_um: float | None = bounded(STEP["plate_position_um"], None,
                                              description="default: minus the running sum of lower_um")
    relaxed: bool = Field(True, strict=True)
    relax_time_s: float = bounded(STEP["relax_time_s"], 0.0)
    t_start_s: float = bounded(STEP["t_start_s"], 0.0)
    t_end_s: float = bounded(STEP["t_end_s"], 0.0)


class RunCreate(_RecordInput):
    """A whole run posted by a lab script.  ``client_id`` makes the upload idempotent."""

    record = RUN

    client_id: str = Field(min_length=1, max_length=100, strict=True, pattern=r"^[A-Za-z0-9._:@/+-]+$",
                           description="unique id chosen by the client; re-posting the same run is a no-op")
    mass_total_g: float = bounded(RUN["mass_total_g"], description="poured mass M_t")
    overload_g: float = bounded(RUN["overload_g"], 0.0, description="piston mass Q")
    diameter_cm: float = bounded(RUN["diameter_cm"])
    phi_w_deg: float | None = bounded(RUN["phi_w_deg"], None)
    phi_deg: float | None = bounded(RUN["phi_deg"], None)
    bead_type: str | None = bounded(RUN["bead_type"], None)
    bead_density_g_cm3: float | None = bounded(RUN["bead_density_g_cm3"], None)
    bead_diameter_mm: float | None = bounded(RUN["bead_diameter_mm"], None)
    operator: str | None = bounded(RUN["operator"], None)
    note: str | None = bounded(RUN["note"], None)
    status: Literal["completed", "aborted", "failed"] = "completed"
    status_reason: Annotated[Text | None, Field(strict=True)] = None
    taps_per_step: int | None = bounded(RUN["taps_per_step"], None)
    lower_um: float | None = bounded(RUN["lower_um"], None)
    started_at_utc: UtcTimeText | None = None
    ended_at_utc: UtcTimeText | None = None
    steps: list[StepCreate] = Field(min_length=1, max_length=MAX_STEPS)

    @model_validator(mode="after")
    def _times_in_order(self) -> RunCreate:
        if self.started_at_utc and self.ended_at_utc and self.ended_at_utc < self.started_at_utc:
            raise ValueError("ended_at_utc must not be before started_at_utc")
        return self


class ExcludeRequest(BaseModel):
    """Body of ``POST /runs/{run_id}/exclude``: why the run is left out of the analysis."""

    model_config = ConfigDict(extra="forbid", str_strip_whitespace=True)

    # stripped first, so a reason of blanks is refused here as the CLI refuses it
    reason: str = Field(min_length=1, max_length=2000, strict=True,
                        description="why the run is left out (kept in the audit)")


class StepRead(BaseModel):
    """One step of a run: taps, column height (mm), density (g/cm3), plate lowering (um), M_e (g) and relaxation."""

    model_config = ConfigDict(from_attributes=True)

    step_index: int
    taps: int
    taps_total: int
    height_mm: float
    density_g_cm3: float
    lower_um: float
    plate_position_um: float
    mass_apparent_g: float
    relaxed: bool
    relax_time_s: float
    t_start_s: float
    t_end_s: float


class RunEventRead(BaseModel):
    """Something that happened to a run (a status change, exclusion, re-inclusion, recovery), with when (UTC)."""

    model_config = ConfigDict(from_attributes=True)

    at_utc: UtcTime
    kind: str
    detail: str


class RunSummary(BaseModel):
    """One run without its steps: status, M_t and Q (g), column (cm, deg), times (UTC), exclusion, densities (g/cm3)."""

    model_config = ConfigDict(from_attributes=True)

    id: int
    client_id: str
    source: str
    status: str
    status_reason: str | None
    mass_total_g: float
    overload_g: float
    diameter_cm: float
    phi_w_deg: float | None
    started_at_utc: UtcTime
    ended_at_utc: UtcTime | None
    excluded: bool
    exclusion_reason: str | None
    n_steps: int = 0
    density_min_g_cm3: float | None = None
    density_max_g_cm3: float | None = None


class RunRead(RunSummary):
    """One run with its metadata, steps and events."""

    bead_type: str | None
    operator: str | None
    note: str | None
    taps_per_step: int | None
    lower_um: float | None
    steps: list[StepRead]
    events: list[RunEventRead] = []


class RunList(BaseModel):
    """A page of runs: ``total`` matching, this page's ``limit`` and ``offset``."""

    total: int
    limit: int
    offset: int
    runs: list[RunSummary]


class DatabaseHealth(BaseModel):
    """What the store is, without its location or credentials."""

    kind: str = Field(description="SQLAlchemy dialect, e.g. sqlite or postgresql")
    ok: bool = Field(description="the last read of the store succeeded")


class CacheHealth(BaseModel):
    """The result cache: entries and memory (bytes)."""

    entries: int
    bytes: int = Field(description="estimated memory held by cached results and replies")
    max_bytes: int = Field(description="SILOLAB_CACHE_BYTES: least-recently-used entries go beyond this")


class GateHealth(BaseModel):
    """Work admitted by one of the service's gates since start-up (``service/http/gate.py``)."""

    running: int
    waiting: int = Field(description="admitted, waiting for a slot")
    started: int = Field(description="calls run since start-up")
    joined: int = Field(description="requests served by an identical call already under way (not run again)")
    refused: int = Field(description="requests answered 503 + Retry-After because too many were waiting")


class Health(BaseModel):
    """``GET /health``: status, version, store and cache state, generation, run count, whether writes are possible."""

    status: Literal["ok", "unavailable", "damaged"]
    version: str
    database: DatabaseHealth
    cache: CacheHealth
    read_only: bool = Field(default=False, description="served read-only: every write is refused (403)")
    store_file: Literal["deleted", "replaced", "unreadable"] | None = Field(
        default=None, description="SQLite: the file the server opened is no longer at its path (status is then "
                                  "unavailable; restart the server on the right file)")
    store_damage: str | None = Field(
        default=None, description="SQLite: what PRAGMA quick_check finds wrong with the file (status is then damaged, "
                                  "every write is refused and every reply carries X-Store-Warning); back the file up "
                                  "and rebuild its runs from the raw logs with daq recover")
    generation: int
    n_runs: int
    writes_enabled: bool
    models: list[str]
    computations: GateHealth | None = Field(default=None, description="uncached results computed")
    reads: GateHealth | None = Field(default=None, description="database reads (GET /runs...)")


class ErrorBody(BaseModel):
    """Every error but 422: one line saying what was wrong, with the value and the allowed range."""

    detail: str


class ValidationErrorItem(BaseModel):
    """One problem of a 422: where it is, what is wrong, and the value when small."""

    loc: list[str | int] = Field(description="where: e.g. ['query', 'density_g_cm3']; [] for the request as a whole")
    msg: str
    type: str
    input: Any = Field(default=None, description="the refused value, when it is small")


class ValidationErrorBody(BaseModel):
    """422: the request was understood but cannot be processed; one item per problem."""

    detail: list[ValidationErrorItem]


class SessionRead(BaseModel):
    """A read session: the cookie is set in the reply (HttpOnly, SameSite=Strict)."""

    cookie: str = Field(description="the cookie's name (its value is not readable by page scripts)")
    expires_at_utc: UtcTime
    max_age_s: int
