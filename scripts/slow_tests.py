"""Keep the quick subset quick: mark the tests it measured slow, in ``tests/data/slow_tests.txt``.

``pytest -m "not slow"`` is the loop a developer runs after every change, so it must stay well
under a minute on two cores. A test can be marked slow in its module (``@pytest.mark.slow``), or,
when it is one case of a family whose other cases are cheap, or slow only because of what it
computes today, by being listed here: ``tests/conftest.py`` marks every listed node id slow.
CI runs them all the same; nothing is dropped.

Refresh the list from a measurement of the quick subset::

    python -m pytest -q -n 2 -m "not slow" -p no:cacheprovider --durations=0 > durations.log
    python -m scripts.slow_tests durations.log            # adds every test of 0.5 s or more

A test's time is its setup, call and teardown together. Ids already listed stay listed (they
are no longer in the quick subset, so the log cannot show them), unless they no longer exist.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIST = ROOT / "tests" / "data" / "slow_tests.txt"
LINE = re.compile(r"^(\d+(?:\.\d+)?)s (?:setup|call|teardown)\s+(\S+)$")
HEADER = """\
# Tests of the quick subset measured at {threshold} s or more (setup + call + teardown), marked slow by
# tests/conftest.py. Written by `python -m scripts.slow_tests DURATIONS.LOG`, which says how to measure.
"""


def measured(log: str) -> dict[str, float]:
    """Return each test's total seconds from a ``pytest --durations=0`` report."""
    total: dict[str, float] = defaultdict(float)
    for line in log.splitlines():
        match = LINE.match(line.strip())
        if match:
            total[match.group(2)] += float(match.group(1))
    return dict(total)


def listed() -> list[str]:
    """Return the node ids in the list now."""
    if not LIST.exists():
        return []
    return [line.strip() for line in LIST.read_text().splitlines() if line.strip() and not line.startswith("#")]


def existing(ids: list[str]) -> set[str]:
    """Return those of ``ids`` that pytest still collects."""
    out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", "tests"],
                         cwd=ROOT, capture_output=True, text=True).stdout
    collected = {line.strip() for line in out.splitlines() if "::" in line}
    return {i for i in ids if i in collected}


def main(argv: list[str] | None = None) -> int:
    """Add the tests a durations log shows at or above the threshold to tests/data/slow_tests.txt."""
    parser = argparse.ArgumentParser(prog="python -m scripts.slow_tests", description=__doc__.splitlines()[0])
    parser.add_argument("log", type=Path, help="the output of pytest --durations=0 on the quick subset")
    parser.add_argument("--threshold", type=float, default=0.5, metavar="S", help="seconds per test (default 0.5)")
    args = parser.parse_args(argv)
    times = measured(args.log.read_text())
    if not times:
        print(f"{args.log}: no duration lines (run pytest with --durations=0)", file=sys.stderr)
        return 2
    new = {i for i, s in times.items() if s >= args.threshold}
    keep = existing(listed())
    ids = sorted(keep | new)
    LIST.write_text(HEADER.format(threshold=args.threshold) + "\n".join(ids) + "\n")
    print(f"{len(ids)} ids in {LIST.relative_to(ROOT)} ({len(new - keep)} new, {len(keep)} kept)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
