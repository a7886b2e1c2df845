"""Let the test workers finish together: the longest test modules start first.

pytest-xdist's ``worksteal`` scheduler gives each worker a contiguous share of the collected tests
and lets a worker that runs dry take tests from the end of another's. A run ends well when the
tests at the ends of the shares are short; one long module collected late (the real-firmware
tests, a demo) leaves the other workers idle while it finishes. ``tests/conftest.py`` therefore orders the
modules by the seconds they took in a measured run, longest first (tests keep their order within
a module, so module fixtures are built once per worker), from ``tests/data/module_seconds.txt``.

Refresh it from a measurement of the whole suite, ideally with the real firmware::

    python -m pytest -q -n 3 -p no:cacheprovider --durations=0 > durations.log
    python -m scripts.test_order durations.log

A module's time is the sum of its tests' setup, call and teardown. Modules missing from the file
(new ones) run after the measured ones; the order is a matter of speed only, never of outcome.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

from scripts.slow_tests import measured

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "tests" / "data" / "module_seconds.txt"
HEADER = """\
# Seconds each test module took in a measured run of the whole suite (setup + call + teardown of its
# tests), longest first: tests/conftest.py starts the long ones first. Written by
# `python -m scripts.test_order DURATIONS.LOG`, which says how to measure.
"""


def module_seconds(per_test: dict[str, float]) -> dict[str, float]:
    """Sum per-test seconds by module (the node id's path)."""
    total: dict[str, float] = defaultdict(float)
    for node_id, seconds in per_test.items():
        total[node_id.split("::", 1)[0]] += seconds
    return dict(total)


def main(argv: list[str] | None = None) -> int:
    """Write tests/data/module_seconds.txt from a ``--durations=0`` log of the whole suite."""
    parser = argparse.ArgumentParser(prog="python -m scripts.test_order", description=__doc__.splitlines()[0])
    parser.add_argument("log", type=Path, help="the output of `pytest --durations=0` over the whole suite")
    args = parser.parse_args(argv)
    totals = module_seconds(measured(args.log.read_text()))
    if not totals:
        parser.error(f"{args.log}: no durations found (run pytest with --durations=0)")
    rows = sorted(totals.items(), key=lambda row: (-row[1], row[0]))
    TABLE.write_text(HEADER + "".join(f"{seconds:8.2f} {path}\n" for path, seconds in rows))
    print(f"wrote {len(rows)} modules ({sum(totals.values()):.0f} s in all) to {TABLE.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
