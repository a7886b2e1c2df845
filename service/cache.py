"""Results cached per generation of the run store, recomputed when runs land or are excluded.

A *generation* is bumped whenever the store's fingerprint changes (``service.live``).  A
cached value is served only for the generation it was computed in; the keys clients asked
for most recently are recomputed eagerly after a change, so that the next GET (and the SSE
event announcing the change) finds them ready.

The cache is bounded in bytes, not in entries: one fit result of a large campaign weighs
hundreds of kB, one ensemble a few kB, so an entry count bounds nothing.  Each value is
weighed once when it is stored (``approx_size``) and least-recently-used entries are dropped
until the total is under ``max_bytes``.  Finished HTTP replies (``CachedReply``: the JSON or
image bytes with their strong ETag) live in the same budget, so that a hit costs a dict
lookup and no serialization.
"""

from __future__ import annotations

import hashlib
import json
import logging
import sys
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel

from .repository import RunData

log = logging.getLogger(__name__)

Compute = Callable[["AnalysisCache"], Any]
DEFAULT_MAX_BYTES = 64 * 1024 * 1024
_ENTRY_OVERHEAD_BYTES = 400  # the OrderedDict slots, the key tuple and the recipe closure, roughly


@dataclass(frozen=True, slots=True)
class CachedReply:
    """A finished 200 reply: body bytes, media type, the strong ETag (a hash of the body) and extra headers."""

    body: bytes
    media_type: str
    etag: str  # quoted, e.g. '"3f2a..."' (RFC 9110 entity-tag)
    headers: tuple[tuple[str, str], ...] = ()  # e.g. ("Vary", "Accept") on a negotiated resource

    @classmethod
    def of(cls, body: bytes, media_type: str) -> CachedReply:
        """Return the reply for ``body`` with its ETag (BLAKE2b-128 of the body, quoted)."""
        return cls(body, media_type, '"' + hashlib.blake2b(body, digest_size=16).hexdigest() + '"')


def approx_size(value: Any, _depth: int = 0) -> int:
    """Return roughly how many bytes ``value`` holds (containers walked, shared objects counted again).

    Counting shared objects twice over-estimates, which only makes the bound stricter.
    """
    size = sys.getsizeof(value)
    if _depth > 50:
        return size
    if isinstance(value, dict):
        return size + sum(approx_size(k, _depth + 1) + approx_size(v, _depth + 1) for k, v in value.items())
    if isinstance(value, list | tuple | set | frozenset):
        return size + sum(approx_size(v, _depth + 1) for v in value)
    if isinstance(value, CachedReply):
        return size + len(value.body) + len(value.etag) + 64
    if isinstance(value, BaseModel):  # a typed result (service.schemas.results): its fields
        return size + approx_size(value.__dict__, _depth + 1)
    return size


class AnalysisCache:
    """Thread-safe cache of analysis results keyed by request parameters.

    Parameters
    ----------
    load_runs
        Returns a fresh snapshot of every run from the store.
    hot_keys
        How many recently requested keys to recompute eagerly after a change.
    max_bytes
        Least-recently-used entries are dropped while the cached values weigh more than this
        (the run snapshot itself is not counted: it is needed whatever the bound).
    """

    def __init__(self, load_runs: Callable[[], tuple[RunData, ...]], *, hot_keys: int = 16,
                 max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        self._load_runs = load_runs
        self._hot_keys = hot_keys
        self.max_bytes = max_bytes
        self._compute_lock = threading.RLock()  # one computation at a time: 2 cores, CPU-bound fits
        self._entries: OrderedDict[Hashable, tuple[int, Any, int]] = OrderedDict()  # key -> (gen, value, bytes)
        self._recipes: OrderedDict[Hashable, Compute] = OrderedDict()
        self._snapshot: tuple[int, tuple[RunData, ...]] | None = None
        self.nbytes = 0
        self.generation = 0

    def __len__(self) -> int:
        return len(self._entries)

    def invalidate(self) -> int:
        """Start a new generation (the store changed); return its number."""
        with self._compute_lock:
            self.generation += 1
            return self.generation

    def runs(self) -> tuple[RunData, ...]:
        """Return the snapshot of runs for the current generation (loaded once per generation)."""
        with self._compute_lock:
            gen = self.generation
            if self._snapshot is None or self._snapshot[0] != gen:
                self._snapshot = (gen, self._load_runs())
            return self._snapshot[1]

    def get(self, key: Hashable, compute: Compute) -> Any:
        """Return the value for ``key`` in the current generation, computing it if needed."""
        hit = self._entries.get(key)
        if hit is not None and hit[0] == self.generation:
            self._touch(key)
            return hit[1]
        with self._compute_lock:
            gen = self.generation
            hit = self._entries.get(key)
            if hit is not None and hit[0] == gen:
                return hit[1]
            value = compute(self)
            self._store(key, gen, value, compute)
            return value

    def peek(self, key: Hashable) -> Any | None:
        """Return the value for ``key`` if it is fresh, else None (never computes, never blocks)."""
        hit = self._entries.get(key)
        return hit[1] if hit is not None and hit[0] == self.generation else None

    def get_json(self, key: Hashable, compute: Compute) -> CachedReply:
        """Return ``compute``'s result as a JSON reply with the generation, cached like ``get``.

        A typed result (a pydantic model) is serialised with the fields it was built with (unset
        optional ones are left out, as a dict would not have had them); a dict as it is."""

        def render(cache: AnalysisCache) -> CachedReply:
            value = cache.get(key, compute)
            if isinstance(value, BaseModel):
                body = value.model_copy(update={"generation": cache.generation}).model_dump_json(exclude_unset=True)
                return CachedReply.of(body.encode(), "application/json")
            doc = {**value, "generation": cache.generation}
            return CachedReply.of(json.dumps(doc, separators=(",", ":"), allow_nan=False).encode(),
                                  "application/json")

        return self.get(("json", key), render)

    def remember_url(self, path: str, query: bytes, reply: CachedReply, accept: bytes = b"") -> None:
        """File ``reply`` under the exact request URL and Accept header for the current generation.

        The Accept header is part of the key because ``/ensemble`` and ``/runs/{id}`` answer it
        (JSON, CSV, netCDF: ``service.export.negotiate``); the same header always negotiates the same
        representation (see ``service.http.caching``).  Weighed in full although the body is shared
        with the result's own entry: a stricter bound.
        """
        key = ("url", path, query, accept)
        with self._compute_lock:
            self._store(key, self.generation, reply, None)

    def peek_url(self, path: str, query: bytes, accept: bytes = b"") -> CachedReply | None:
        """Return the fresh reply filed under this URL and Accept header, or None (lock-free: on every GET)."""
        key = ("url", path, query, accept)
        hit = self._entries.get(key)
        if hit is None or hit[0] != self.generation:
            return None
        self._touch(key)
        return hit[1]

    def refresh_hot(self) -> int:
        """Recompute the most recently requested keys for the current generation; return how many."""
        with self._compute_lock:
            hot = list(self._recipes.items())[-self._hot_keys:] if self._hot_keys else []
        done = 0
        for key, compute in reversed(hot):
            try:
                self.get(key, compute)
                done += 1
            except Exception:  # a key that now fails (e.g. its data were excluded) is served on demand
                log.debug("eager recompute of %r failed", key, exc_info=True)
        return done

    def _touch(self, key: Hashable) -> None:
        try:  # least recently *used*: a hit moves the key to the young end (atomic under the GIL)
            self._entries.move_to_end(key)
        except KeyError:  # dropped by another thread meanwhile
            pass

    def _store(self, key: Hashable, gen: int, value: Any, compute: Compute | None) -> None:
        old = self._entries.pop(key, None)
        if old is not None:
            self.nbytes -= old[2]
        size = approx_size(value) + _ENTRY_OVERHEAD_BYTES
        self._entries[key] = (gen, value, size)
        self.nbytes += size
        if compute is not None:
            self._recipes[key] = compute
            self._recipes.move_to_end(key)
        while self.nbytes > self.max_bytes and len(self._entries) > 1:
            dropped, (_, _, dropped_size) = self._entries.popitem(last=False)
            self.nbytes -= dropped_size
            self._recipes.pop(dropped, None)
