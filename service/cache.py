"""Results cached per generation of the run store, recomputed when runs land or are excluded.

A *generation* is bumped whenever the store's fingerprint changes (``service.live``).  A
cached value is served only for the generation it was computed in; the keys clients asked
for most recently are recomputed eagerly after a change, so that the next GET (and the SSE
event announcing the change) finds them ready.
"""

from __future__ import annotations

import json
import logging
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

from .repository import RunData

log = logging.getLogger(__name__)

Compute = Callable[["AnalysisCache"], Any]


class AnalysisCache:
    """Thread-safe cache of analysis results keyed by request parameters.

    Parameters
    ----------
    load_runs
        Returns a fresh snapshot of every run from the store.
    hot_keys
        How many recently requested keys to recompute eagerly after a change.
    max_entries
        Least-recently-used entries beyond this are dropped.
    """

    def __init__(self, load_runs: Callable[[], tuple[RunData, ...]], *, hot_keys: int = 16,
                 max_entries: int = 512) -> None:
        self._load_runs = load_runs
        self._hot_keys = hot_keys
        self._max_entries = max_entries
        self._compute_lock = threading.RLock()  # one computation at a time: 2 cores, CPU-bound fits
        self._entries: OrderedDict[Hashable, tuple[int, Any]] = OrderedDict()
        self._recipes: OrderedDict[Hashable, Compute] = OrderedDict()
        self._snapshot: tuple[int, tuple[RunData, ...]] | None = None
        self.generation = 0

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

    def get_json(self, key: Hashable, compute: Compute) -> bytes:
        """Return ``compute``'s dict as JSON bytes with the generation, cached like ``get``."""

        def render(cache: AnalysisCache) -> bytes:
            doc = {**cache.get(key, compute), "generation": cache.generation}
            return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()

        return self.get(("json", key), render)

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

    def _store(self, key: Hashable, gen: int, value: Any, compute: Compute) -> None:
        self._entries[key] = (gen, value)
        self._entries.move_to_end(key)
        self._recipes[key] = compute
        self._recipes.move_to_end(key)
        while len(self._entries) > self._max_entries:
            old, _ = self._entries.popitem(last=False)
            self._recipes.pop(old, None)
