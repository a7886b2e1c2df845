"""The run store schema: rigs, campaigns, runs, steps, raw readings and run events.

This is the contract between ``daq`` (which writes runs as it acquires them) and ``service``
(which reads them, accepts whole runs over REST and records exclusions).  Every number
carries its unit in the column name; the fields a writer fills, their units and their ranges
are named once in ``daq/store/record.py`` (tests/test_daq/test_record.py checks these columns
against it).  Timestamps are UTC (naive ``datetime`` columns named
``*_at_utc``); times within a run are seconds on the acquisition clock since the run started
(``t_s``), which is the simulated clock when the rig is simulated.

Nothing is ever deleted by the software: a run is excluded from analysis by setting
``excluded`` with a reason, and every status change or exclusion is appended to
``run_events``.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import (
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

from .record import RunStatus  # a run's life cycle is part of the record (no database needed to name it)

SCHEMA_VERSION = 1


class Base(DeclarativeBase):
    """Declarative base of the store's tables (one metadata; ``make_engine`` creates the tables)."""


class Meta(Base):
    """Key/value facts about the database itself (schema version)."""

    __tablename__ = "meta"
    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    value: Mapped[str] = mapped_column(Text)


class Rig(Base):
    """A physical (or simulated) column with its safety limits."""

    __tablename__ = "rigs"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    diameter_cm: Mapped[float] = mapped_column(Float)
    max_move_um: Mapped[float] = mapped_column(Float)  # per-move lowering limit
    max_travel_um: Mapped[float] = mapped_column(Float)  # total lowering budget per run
    is_simulated: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at_utc: Mapped[datetime] = mapped_column(DateTime)
    note: Mapped[str | None] = mapped_column(Text, default=None)


class Campaign(Base):
    """A named series of runs (e.g. one bead batch, or a demo campaign)."""

    __tablename__ = "campaigns"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    rig_id: Mapped[int | None] = mapped_column(ForeignKey("rigs.id"), default=None)
    created_at_utc: Mapped[datetime] = mapped_column(DateTime)
    note: Mapped[str | None] = mapped_column(Text, default=None)


class Run(Base):
    """One fill of the column: metadata, status, and its steps and raw readings."""

    __tablename__ = "runs"
    id: Mapped[int] = mapped_column(primary_key=True)
    # Unique id chosen by the writer (uuid4 hex for daq; the client's id for POST /runs),
    # which makes uploads idempotent.
    client_id: Mapped[str] = mapped_column(String(100), unique=True)
    campaign_id: Mapped[int | None] = mapped_column(ForeignKey("campaigns.id"), default=None)
    rig_id: Mapped[int | None] = mapped_column(ForeignKey("rigs.id"), default=None)
    source: Mapped[str] = mapped_column(String(20), default="daq")  # 'daq' | 'api'

    status: Mapped[str] = mapped_column(String(20), default=RunStatus.RUNNING.value)
    status_reason: Mapped[str | None] = mapped_column(Text, default=None)
    started_at_utc: Mapped[datetime] = mapped_column(DateTime)
    ended_at_utc: Mapped[datetime | None] = mapped_column(DateTime, default=None)
    # Liveness of the writer, used to tell a crashed run from a running one.
    heartbeat_at_utc: Mapped[datetime | None] = mapped_column(DateTime, default=None)
    writer_host: Mapped[str | None] = mapped_column(String(200), default=None)
    writer_pid: Mapped[int | None] = mapped_column(Integer, default=None)

    # Metadata of the fill.
    mass_total_g: Mapped[float] = mapped_column(Float)  # poured mass M_t
    overload_g: Mapped[float] = mapped_column(Float, default=0.0)  # piston mass Q
    diameter_cm: Mapped[float] = mapped_column(Float)
    bead_type: Mapped[str | None] = mapped_column(String(200), default=None)
    bead_density_g_cm3: Mapped[float | None] = mapped_column(Float, default=None)  # grain material
    bead_diameter_mm: Mapped[float | None] = mapped_column(Float, default=None)
    phi_w_deg: Mapped[float | None] = mapped_column(Float, default=None)
    phi_deg: Mapped[float | None] = mapped_column(Float, default=None)
    operator: Mapped[str | None] = mapped_column(String(200), default=None)
    note: Mapped[str | None] = mapped_column(Text, default=None)

    # The procedure as planned.
    taps_per_step: Mapped[int | None] = mapped_column(Integer, default=None)
    lower_um: Mapped[float | None] = mapped_column(Float, default=None)
    steps_planned: Mapped[int | None] = mapped_column(Integer, default=None)
    devices_json: Mapped[str] = mapped_column(Text, default="{}")  # identities read at connect
    config_json: Mapped[str] = mapped_column(Text, default="{}")  # full settings, scene, seed
    software_version: Mapped[str] = mapped_column(String(50), default="")

    excluded: Mapped[bool] = mapped_column(Boolean, default=False)
    exclusion_reason: Mapped[str | None] = mapped_column(Text, default=None)

    steps: Mapped[list[Step]] = relationship(
        back_populates="run", order_by="Step.step_index", cascade="save-update, merge"
    )


class Step(Base):
    """One tap -> measure height -> lower -> relax cycle, committed when it completes."""

    __tablename__ = "steps"
    __table_args__ = (UniqueConstraint("run_id", "step_index"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), index=True)
    step_index: Mapped[int] = mapped_column(Integer)  # 0-based
    taps: Mapped[int] = mapped_column(Integer)  # taps given in this step
    taps_total: Mapped[int] = mapped_column(Integer)  # taps since the fill
    height_mm: Mapped[float] = mapped_column(Float)  # column height from the gauge
    density_g_cm3: Mapped[float] = mapped_column(Float)  # M_t / (pi R^2 H)
    lower_um: Mapped[float] = mapped_column(Float)  # commanded lowering in this step
    plate_position_um: Mapped[float] = mapped_column(Float)  # reported, from the fill start; negative = lowered
    mass_apparent_g: Mapped[float] = mapped_column(Float)  # relaxed M_e
    relaxed: Mapped[bool] = mapped_column(Boolean)  # stability criterion met (False: timeout)
    relax_time_s: Mapped[float] = mapped_column(Float)
    t_start_s: Mapped[float] = mapped_column(Float)
    t_end_s: Mapped[float] = mapped_column(Float)
    completed_at_utc: Mapped[datetime] = mapped_column(DateTime)

    run: Mapped[Run] = relationship(back_populates="steps")


class Reading(Base):
    """Every raw balance reading, written in batches at least once per second."""

    __tablename__ = "readings"
    __table_args__ = (Index("ix_readings_run_t", "run_id", "t_s"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    step_index: Mapped[int | None] = mapped_column(Integer, default=None)
    t_s: Mapped[float] = mapped_column(Float)
    mass_g: Mapped[float] = mapped_column(Float)
    stable: Mapped[bool] = mapped_column(Boolean)  # balance said S (stable) vs D (dynamic)
    phase: Mapped[str] = mapped_column(String(20))  # 'baseline' | 'tap' | 'lower' | 'relax'


class RunEvent(Base):
    """Append-only audit trail: status changes, exclusions, re-inclusions, recoveries."""

    __tablename__ = "run_events"
    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), index=True)
    at_utc: Mapped[datetime] = mapped_column(DateTime)
    # status, excluded, included, recovered; plate_not_returned, plate_checked (daq/store/plate.py);
    # column_check, balance_drift (daq/procedure/fill.py, daq/procedure/column_checks.py)
    kind: Mapped[str] = mapped_column(String(30))
    detail: Mapped[str] = mapped_column(Text, default="")
