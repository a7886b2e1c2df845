"""The column checks on their own (daq/procedure/column_checks.py): pure functions, hand-made readings.

References: closed forms (a straight line's slope, the packing fractions times the grains'
density), and noise drawn here with numpy, whose standard deviation is known.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from daq.procedure.column_checks import (
    MassRiseWatch,
    StepTail,
    _noise_sd_g,
    balance_drift,
    bare_plate_drift,
    height_rise_problem,
    late_slope_g_per_s,
    mass_rise_problem,
)
from daq.store.plausibility import density_problem


def test_a_height_may_fall_or_stay_within_the_gauge_noise_but_not_rise():
    assert height_rise_problem(None, 40.0) is None  # the first step has nothing to compare with
    assert height_rise_problem(40.0, 39.5) is None
    assert height_rise_problem(40.0, 40.15) is None  # 0.15 mm: inside the 0.2 mm tolerance
    why = height_rise_problem(40.0, 57.0)
    assert why is not None and "40.00 -> 57.00 mm" in why and "+17.00 mm" in why


def test_the_density_bounds_are_the_packing_fractions_times_the_grains_density():
    # 2.6 g/cm3 glass: loosest 0.50 x 2.6 = 1.30, densest pi / (3 sqrt 2) x 2.6 = 1.9254 g/cm3
    ceiling = math.pi / (3 * math.sqrt(2)) * 2.6
    assert density_problem(1.31, 2.6) is None and density_problem(1.29, 2.6) is not None
    assert "1.3 g/cm3" in density_problem(1.0, 2.6)
    assert density_problem(ceiling - 1e-6, 2.6) is None and density_problem(ceiling + 1e-3, 2.6) is not None
    assert density_problem(0.2, None) is None  # grains unknown: no bound


def test_the_noise_estimate_matches_the_drawn_noise_and_ignores_a_smooth_decay():
    rng = np.random.default_rng(7)
    t = np.arange(400) * 0.5
    masses = 30.0 + 6.0 * np.exp(-t / 5.0) + rng.normal(0.0, 0.01, t.size)
    assert _noise_sd_g(list(masses)) == pytest.approx(0.01, rel=0.15)


def test_a_relaxation_with_noise_and_drift_shows_no_rise_but_a_pour_does():
    rng = np.random.default_rng(3)
    t = np.arange(120) * 0.5
    # a decay to 30 g, 5 mg of noise, and a 100 g/h drift: nothing the plate was given
    masses = list(30.0 + 5.0 * np.exp(-t / 5.0) + rng.normal(0.0, 0.005, t.size) + 100.0 / 3600.0 * t)
    assert all(mass_rise_problem(masses[: i + 1]) is None for i in range(len(masses)))
    poured = [*masses[:40], masses[39] + 3.0]  # 3 g put on the plate between two readings
    why = mass_rise_problem(poured)
    assert why is not None and "+3.0" in why


def test_the_late_slope_of_a_straight_line_is_its_slope():
    t = [0.5 * i for i in range(21)]
    assert late_slope_g_per_s(t, [2.0 - 0.004 * x for x in t]) == pytest.approx(-0.004, rel=1e-9)
    # an exponential that has died out by the second half leaves only the line's slope
    m = [30.0 + 4.0 * math.exp(-x / 0.5) + 0.007 * x for x in t]
    assert late_slope_g_per_s(t, m) == pytest.approx(0.007, rel=1e-2)  # e^-10 of it is left at t = 5 s
    assert late_slope_g_per_s([0.0, 1.0], [1.0, 2.0]) is None


def test_a_drift_needs_two_timed_out_steps_of_one_sign():
    rate = 25.0 / 3600.0  # g/s
    drift = balance_drift([StepTail(0, rate, False), StepTail(1, 0.9 * rate, False), StepTail(2, 1.1 * rate, False),
                           StepTail(3, -0.004, True)])  # a relaxed step's slope is the relaxation's
    assert drift is not None and drift.rate_g_per_h == pytest.approx(25.0) and drift.steps == (0, 1, 2)
    assert "+25.0 g/h" in drift.describe() and "0, 1, 2" in drift.describe()
    assert balance_drift([StepTail(0, rate, False)]) is None
    assert balance_drift([StepTail(0, rate, False), StepTail(1, -rate, False)]) is None
    assert balance_drift([StepTail(0, 1.0 / 3600, False), StepTail(1, 1.0 / 3600, False)]) is None  # 1 g/h


def test_a_creep_still_rising_after_the_lowering_is_no_jump():
    # the taps unmobilised friction and the plate is still being loaded back (tau 5 s) when the
    # lowering ends: M_e goes on rising smoothly by up to 2 g (as on 'paper' under a piston)
    t = np.arange(40) * 0.5
    masses = list(33.0 + 2.0 * -np.expm1(-t / 5.0))
    assert all(mass_rise_problem(masses[: i + 1]) is None for i in range(len(masses)))
    assert mass_rise_problem([33.0, 34.0]) is None  # two readings give no trend yet: not judged
    assert mass_rise_problem([*masses[:10], masses[9] + 1.0]) is not None  # a jump on top of it is


def test_the_bare_plate_drift_is_the_slope_in_g_per_h_when_it_stands_out_of_the_noise():
    rng = np.random.default_rng(3)
    t = 0.5 * np.arange(8)  # 8 readings, 0.5 s apart
    drifting = 25.0 / 3600.0 * t + rng.normal(0.0, 0.001, t.size)  # 25 g/h under 1 mg of noise
    assert bare_plate_drift(list(t), list(drifting)) == pytest.approx(25.0, rel=0.2)
    assert bare_plate_drift(list(t), list(rng.normal(0.0, 0.001, t.size))) is None  # noise only
    slow = 1.0 / 3600.0 * t  # 1 g/h, exactly: below the 2 g/h worth a warning
    assert bare_plate_drift(list(t), list(slow)) is None
    assert bare_plate_drift(list(t[:3]), list(drifting[:3])) is None  # too few readings to tell


def test_the_rise_watch_fed_one_reading_at_a_time_says_what_the_whole_list_says():
    # the procedure keeps the sorted second differences from one reading to the next instead of
    # judging the whole list again: the verdicts, and their sentences, must be the same
    rng = np.random.default_rng(11)
    t = np.arange(80) * 0.5
    relaxing = list(30.0 + 4.0 * np.exp(-t / 5.0) + rng.normal(0.0, 0.003, t.size))
    poured = [*relaxing[:30], relaxing[29] + 2.0, *(m + 2.0 for m in relaxing[31:])]  # 2 g on the plate at 15 s
    creeping = list(33.0 + 2.0 * -np.expm1(-t / 5.0))  # smooth, rising: never a jump
    steps = list(np.repeat([40.0, 40.5, 41.0, 41.5], 6))  # flat, then jumps of 0.5 g: ties among |d2|
    for masses in (relaxing, poured, creeping, steps, [5.0], [5.0, 5.2]):
        watch = MassRiseWatch()
        verdicts = [watch.add(m) for m in masses]
        assert verdicts == [mass_rise_problem(masses[: i + 1]) for i in range(len(masses))]
        assert watch.masses_g == masses
    watch = MassRiseWatch()
    assert [watch.add(m) for m in poured][30] is not None  # (the pour is seen, at the reading it shows in)
