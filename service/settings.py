"""Service settings: built explicitly or read from the environment, never at import time.

Environment variables (all optional):

``SILOLAB_DB``              SQLAlchemy URL of the run store (default ``sqlite:///silolab.db``)
``SILOLAB_TOKEN``           bearer token that authorises writes; unset = writes refused (403)
``SILOLAB_OPEN_READS``      ``1`` (default) reads need no token; ``0`` reads need it too
``SILOLAB_MAX_BODY_BYTES``  request body limit in bytes (default 8 MiB)
``SILOLAB_POLL_S``          how often to look for runs written by other processes (default 0.25 s)
``SILOLAB_CACHE_BYTES``     memory bound of the result cache in bytes (default 64 MiB)
``SILOLAB_SESSION_S``       lifetime of a read-session cookie from ``POST /session`` (default 12 h)
``SILOLAB_READ_ONLY``       ``1``: open the store read-only (SQLite ``mode=ro``); every write is refused (403)
``SILOLAB_MAX_QUEUED_COMPUTATIONS``  distinct uncached results that may wait for the one running (default 4);
                            past it a new one gets 503 + ``Retry-After`` (identical ones join the running one)
``SILOLAB_MAX_QUEUE_S``     nor may they wait longer than this, estimated from recent durations (default 15 s)
"""

from __future__ import annotations

import os
from collections.abc import Mapping

from pydantic import BaseModel, ConfigDict, Field

DEFAULT_DB_URL = "sqlite:///silolab.db"  # the same default as daq.store (./silolab.db)


class Settings(BaseModel):
    """Everything the app factory needs; immutable once built."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    db_url: str = DEFAULT_DB_URL
    token: str | None = Field(default=None, description="bearer token for writes; None refuses all writes")
    open_reads: bool = True
    max_body_bytes: int = Field(default=8 * 1024 * 1024, gt=0)
    poll_s: float = Field(default=0.25, gt=0.0, le=60.0)
    # Keys recomputed eagerly when runs land (the ones clients asked for most recently).
    hot_keys: int = Field(default=16, ge=0, le=1000)
    cache_bytes: int = Field(default=64 * 1024 * 1024, ge=1024 * 1024, le=2**40,
                             description="bound on the result cache's memory (bytes)")
    session_s: int = Field(default=12 * 3600, ge=60, le=30 * 24 * 3600,
                           description="lifetime of a read-session cookie (s)")
    read_only: bool = False
    # Writes waiting for the writer thread beyond which a write is refused with 503.
    max_pending_writes: int = Field(default=1024, ge=1)
    # Cache misses (service.http.gate): one computation at a time (CPU-bound fits; the cache has one
    # computation lock anyway), a few distinct ones waiting, none past max_queue_s.
    max_queued_computations: int = Field(default=4, ge=0, le=10_000)
    max_queue_s: float = Field(default=15.0, gt=0.0, le=3600.0)
    # Database reads (GET /runs...): a few at once, fewer than the pool's connections, so none
    # waits for a connection while holding a worker thread.
    read_slots: int = Field(default=4, ge=1, le=64)
    max_queued_reads: int = Field(default=1024, ge=0, le=100_000)

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None, **overrides: object) -> Settings:
        """Return settings from ``environ`` (default ``os.environ``); ``overrides`` win."""
        env = os.environ if environ is None else environ
        values: dict[str, object] = {}
        if env.get("SILOLAB_DB"):
            values["db_url"] = env["SILOLAB_DB"]
        if env.get("SILOLAB_TOKEN"):
            values["token"] = env["SILOLAB_TOKEN"]
        if "SILOLAB_OPEN_READS" in env:
            values["open_reads"] = _parse_bool("SILOLAB_OPEN_READS", env["SILOLAB_OPEN_READS"])
        if env.get("SILOLAB_MAX_BODY_BYTES"):
            values["max_body_bytes"] = env["SILOLAB_MAX_BODY_BYTES"]
        for key, field in (("SILOLAB_POLL_S", "poll_s"), ("SILOLAB_CACHE_BYTES", "cache_bytes"),
                           ("SILOLAB_SESSION_S", "session_s"),
                           ("SILOLAB_MAX_QUEUED_COMPUTATIONS", "max_queued_computations"),
                           ("SILOLAB_MAX_QUEUE_S", "max_queue_s")):
            if env.get(key):
                values[field] = env[key]
        if "SILOLAB_READ_ONLY" in env:
            values["read_only"] = _parse_bool("SILOLAB_READ_ONLY", env["SILOLAB_READ_ONLY"])
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls.model_validate(values)


def _parse_bool(name: str, text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in {"1", "true", "yes", "on"}:
        return True
    if lowered in {"0", "false", "no", "off"}:
        return False
    raise ValueError(f"{name}={text!r} is not a boolean; use 1 or 0")
