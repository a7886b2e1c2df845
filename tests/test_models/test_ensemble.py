"""Ensemble averaging at a target density: interpolation, grouping, dispersion."""

from __future__ import annotations

import math

import pytest

from models.ensemble import RunCurve, build_ensemble, value_at_density


def test_interpolates_between_the_bracketing_steps() -> None:
    # 1.50 -> 40, 1.54 -> 38: at 1.51 a quarter of the way: 39.5
    assert value_at_density([1.50, 1.54, 1.58], [40.0, 38.0, 37.0], 1.51) == pytest.approx(39.5)


def test_exact_step_density_is_used_as_is() -> None:
    assert value_at_density([1.50, 1.54], [40.0, 38.0], 1.54) == 38.0


def test_never_extrapolates() -> None:
    assert value_at_density([1.50, 1.54], [40.0, 38.0], 1.56) is None
    assert value_at_density([1.50, 1.54], [40.0, 38.0], 1.49) is None


def test_first_bracketing_pair_wins_when_density_is_not_monotonic() -> None:
    # density rises, falls back, rises: the first crossing of 1.52 is between steps 0 and 1
    assert value_at_density([1.50, 1.54, 1.51, 1.55], [40.0, 36.0, 50.0, 60.0], 1.52) == pytest.approx(38.0)


def test_groups_by_mass_and_overload_with_mean_std_and_sem() -> None:
    runs = [
        RunCurve(1, 100.0, 0.0, [1.50, 1.60], [40.0, 40.0]),
        RunCurve(2, 100.2, 0.0, [1.50, 1.60], [42.0, 42.0]),
        RunCurve(3, 99.9, 0.0, [1.50, 1.60], [44.0, 44.0]),
        RunCurve(4, 100.0, 20.0, [1.50, 1.60], [60.0, 60.0]),
        RunCurve(5, 50.0, 0.0, [1.50, 1.60], [30.0, 30.0]),
        RunCurve(6, 50.0, 0.0, [1.56, 1.60], [30.0, 30.0]),  # does not bracket 1.55
    ]
    ens = build_ensemble(runs, density_g_cm3=1.55, mass_tolerance_g=0.5)
    by_key = {(round(p.overload_g), round(p.mass_total_g)): p for p in ens.points}
    p = by_key[(0, 100)]
    assert p.n == 3 and p.run_ids == (1, 2, 3)
    assert p.mass_apparent_g == pytest.approx(42.0)
    assert p.delta_g == pytest.approx(2.0)  # sample std of 40, 42, 44
    assert p.sem_g == pytest.approx(2.0 / math.sqrt(3))
    assert p.mass_total_g == pytest.approx((100.0 + 100.2 + 99.9) / 3)
    assert by_key[(20, 100)].n == 1 and by_key[(20, 100)].delta_g == 0.0
    assert by_key[(0, 50)].run_ids == (5,)
    assert [rid for rid, _ in ens.skipped] == [6]
    assert "do not bracket 1.5500" in ens.skipped[0][1]
    assert [pt.mass_total_g for pt in ens.curve(0.0)] == pytest.approx([50.0, 100.03333333])


def test_masses_further_apart_than_the_tolerance_are_separate_groups() -> None:
    runs = [RunCurve(i, m, 0.0, [1.5, 1.6], [10.0, 10.0]) for i, m in enumerate([10.0, 10.4, 10.8, 12.0])]
    ens = build_ensemble(runs, density_g_cm3=1.55, mass_tolerance_g=0.5)
    # 10.0-10.4-10.8 chain within 0.5 of each other; 12.0 is its own group
    assert [p.n for p in ens.points] == [3, 1]


def test_bad_target_density_is_rejected() -> None:
    with pytest.raises(ValueError, match="density_g_cm3=-1 g/cm3 must be > 0"):
        build_ensemble([], density_g_cm3=-1.0)
