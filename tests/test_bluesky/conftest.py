"""Fixtures for the Bluesky extra: a RunEngine with a bound on every plan, a simulated rig, a store.

Every test module here starts with ``requires_extra()``: skipped, saying why, when the extra is not
installed (``pip install -e '.[bluesky]'``).  So this file imports no Bluesky at module level.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

EXTRA = ("bluesky", "ophyd_async", "event_model")


def requires_extra() -> None:
    """Skip the calling test module unless the bluesky extra is installed."""
    for module in EXTRA:
        pytest.importorskip(module, reason="the bluesky extra is not installed (pip install -e '.[bluesky]')")

PLAN_TIMEOUT_S = 240.0  # far above a fill on simulated time (seconds); only a hang reaches it


class BoundedRE:
    """A RunEngine whose every plan must end within ``PLAN_TIMEOUT_S``: past it, the plan is halted
    from a watchdog thread and the test fails saying so (never a hang, never a speed assertion)."""

    def __init__(self) -> None:
        from bluesky import RunEngine

        self.engine = RunEngine({}, context_managers=[])  # no SIGINT handler: tests run in any thread
        self.docs: list[tuple[str, dict[str, Any]]] = []
        self.engine.subscribe(lambda name, doc: self.docs.append((name, doc)))

    def __call__(self, plan: Any, *subs: Any, timeout_s: float = PLAN_TIMEOUT_S) -> Any:
        fired = threading.Event()

        def halt() -> None:
            fired.set()
            try:
                self.engine.halt()
            except Exception:  # already idle: the plan ended just then
                pass

        watchdog = threading.Timer(timeout_s, halt)
        watchdog.start()
        try:
            return self.engine(plan, list(subs))
        finally:
            watchdog.cancel()
            if fired.is_set():
                pytest.fail(f"the plan did not end within {timeout_s:g} s: halted by the test's watchdog")

    def close(self) -> None:
        loop = self.engine.loop
        loop.call_soon_threadsafe(loop.stop)
        self.engine._th.join(timeout=10)  # the RunEngine's own loop thread
        loop.close()


@pytest.fixture
def RE() -> Iterator[BoundedRE]:
    engine = BoundedRE()
    yield engine
    engine.close()


@pytest.fixture
def sim_rig(RE: BoundedRE) -> Iterator[Any]:
    from daq.bluesky import open_rig

    rig = open_rig(sim="paper", seed=1)
    yield rig
    rig.close()


@pytest.fixture
def db_url(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'silolab.db'}"
