"""Fixtures for daq tests against the simulator: a fresh simulated rig and a store per test."""

from __future__ import annotations

import itertools

import pytest

from daq.rig.bench import open_sim_bench
from daq.store import make_engine
from daq.store.writer import RunWriter

_names = itertools.count()


@pytest.fixture
def sim_rig():
    """Return a factory ``(scene, seed) -> (rig, bench)``; rigs and ports are closed afterwards."""
    simulator = pytest.importorskip("simulator")
    opened = []

    def make(scene: str = "ideal", seed: int = 0):
        name = f"daq-test-{next(_names)}"
        rig = simulator.open_rig(name, scene=scene, seed=seed)
        opened.append((name, None))
        bench = open_sim_bench(rig)
        opened[-1] = (name, bench)
        return rig, bench

    yield make
    for name, bench in opened:
        if bench is not None:
            bench.devices.close()
        simulator.close_rig(name)


@pytest.fixture
def store(tmp_path):
    """Return ``(engine, writer, db_url)`` on a fresh SQLite file."""
    url = f"sqlite:///{tmp_path / 'runs.db'}"
    engine = make_engine(url)
    return engine, RunWriter(engine, heartbeat_interval_s=0), url
