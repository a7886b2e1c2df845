"""The coverage benchmark's pooling of pieces (``--dump`` then ``--pool``): the pooled coverage figures in
the statistics guide come from it, so it is checked against counts made by hand on a small set."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # imports the benchmark, which imports the service's fits (~5 s loaded)

# seed: (z_prof, default interval, z_lin, warned 'neither interval')
CAMPAIGNS = {0: (0.1, "profile", 9.0, False), 1: (-0.5, "profile", 9.0, False), 2: (0.9, "profile", 9.0, False),
             3: (1.0, "profile", 9.0, False), 4: (-1.2, "profile", 9.0, True), 5: (1.5, "profile", 9.0, False),
             6: (-2.2, "profile", 9.0, False), 7: (2.5, "profile", 9.0, True), 8: (0.0, "profile", 9.0, False),
             9: (-3.0, "profile", 9.0, True), 10: (0.3, "profile", 9.0, False),
             11: (1.97, "linearised", 0.5, False)}  # served linearised: its z_lin is the default's pivot


def _write(path: Path, seeds: range) -> None:
    with path.open("w", encoding="utf-8") as out:
        for seed in seeds:
            z_prof, kind, z_lin, neither = CAMPAIGNS[seed]
            out.write(json.dumps({"truth": "T", "fills": 1, "seed": seed, "param": "a", "true": 1.0, "estimate": 1.0,
                                  "stderr": 1.0, "z_lin": z_lin, "z_prof": z_prof, "default": kind,
                                  "neither": neither, "chi2": 5.0, "params": {"a": float(seed)}}) + "\n")


def test_pooled_pieces_count_each_campaign_once_and_split_by_the_warning(tmp_path: Path) -> None:
    from benchmarks.bench_coverage import _seed_ranges, pool

    _write(tmp_path / "a.jsonl", range(0, 10))
    _write(tmp_path / "b.jsonl", range(8, 12))  # seeds 8 and 9 twice: counted once
    lines = pool([str(tmp_path / "a.jsonl"), str(tmp_path / "b.jsonl")], ["a", "6"]).splitlines()
    row = lines[2]
    # by hand: default pivots |z| 0.1 0.5 0.9 1.0 1.2 1.5 2.2 2.5 0.0 3.0 0.3 0.5 -> 7 of 12 within 1, 9 within
    # 1.96; sum z^2 = 26.19, rms 1.477; binomial sd at 12: 13.4 % and 6.3 %.  2 ln LR = z_prof^2 sorted:
    # 0 .01 .09 .25 .81 1 1.44 2.25 3.8809 4.84 6.25 9, interpolated at 11 x 0.6827 and 11 x 0.95: 3.08, 7.49.
    # Warned: seeds 4, 7, 9 (none within 1, one within 1.96); the 9 others: 7 and 8; seed 6 misses silently.
    assert row == ("| T | 1 | a | 0-11 | 12 | 58.3 +- 13.4 % | 75.0 +- 6.3 % | 1.48 | 3.08, 7.49 | 3 | 0.0 %, 33.3 % "
                   "| 9 | 77.8 %, 88.9 % | 1 |")
    # split at a = 6 (the fitted value is the seed here): warned 4, 7, 9; seeds 0 1 2 3 5 (|z| <= 1 in 4, all
    # within 1.96, mean z_prof^2 4.32 / 5); seeds 6 8 10 11 (3 within 1 and 1.96; 8.8109 / 4)
    assert lines[6:] == ["| T | 1 | a | warned 'neither interval' | 3 | 25.0 % | 0.0 % | 33.3 % | 5.56 |",
                         "| T | 1 | a | -inf <= a < 6 | 5 | 41.7 % | 80.0 % | 100.0 % | 0.86 |",
                         "| T | 1 | a | 6 <= a < inf | 4 | 33.3 % | 75.0 % | 75.0 % | 2.20 |"]
    assert _seed_ranges([8, 0, 1, 2, 5, 7]) == "0-2, 5, 7-8"
