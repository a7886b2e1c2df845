"""Every benchmark script still imports: a benchmark is run by hand, rarely, so a rename elsewhere
would otherwise break it silently (bench_discrimination did, when the mass spacing moved)."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # imports every benchmark: the whole library, ~15 s on a loaded machine

BENCHMARKS = sorted(p.stem for p in (Path(__file__).resolve().parents[1] / "benchmarks").glob("*.py")
                    if p.stem != "__init__")


@pytest.mark.parametrize("name", BENCHMARKS)
def test_the_benchmark_imports(name: str) -> None:
    module = importlib.import_module(f"benchmarks.{name}")
    assert module.__doc__, f"benchmarks/{name}.py says nothing about what it measures"
