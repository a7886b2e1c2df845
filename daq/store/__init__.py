"""The run store shared by ``daq`` (writer) and ``service`` (reader). No serial I/O here."""

from .engine import DB_ENV_VAR, DEFAULT_DB_URL, make_engine, resolve_db_url, utc_now
from .record import RunStatus
from .schema import Base, Campaign, Meta, Reading, Rig, Run, RunEvent, Step

__all__ = [
    "DB_ENV_VAR",
    "DEFAULT_DB_URL",
    "Base",
    "Campaign",
    "Meta",
    "Reading",
    "Rig",
    "Run",
    "RunEvent",
    "RunStatus",
    "Step",
    "make_engine",
    "resolve_db_url",
    "utc_now",
]
