"""Checks that the column under a fill is still the one that was poured (pure; no I/O, no clock).

A fill assumes one column of M_t grains, poured once, that taps only compact and lowerings
only unload.  Each rule below states what that column can do; a reading outside it means the
column changed under the fill (a second pour, grains added, a knocked tube) or the balance moved:

* **height** (``height_rise_problem``): taps compact, so the gauge's height only falls or stays.
  A rise beyond ``HEIGHT_RISE_TOLERANCE_MM`` (ten standard deviations of a 0.02 mm gauge, and
  twenty of its 0.01 mm print resolution) means grains were added or the column was re-poured.
* **density** (``daq.store.plausibility.density_problem``, the rule an upload is checked by
  too): between the loosest and the densest packing of the grains.  A density below the floor
  means the column holds more grains than M_t says (grains added) or M_t is wrong.
* **apparent mass** (``mass_rise_problem``): a lowering only unloads the plate.  The readings
  after it fall as the column relaxes, or go on rising smoothly where the creep the taps started
  (friction unmobilised again, the plate loaded back over seconds) has not caught up yet.  What
  neither does is jump: between two readings, M_e may rise beyond the trend before it only by
  the balance noise, ``RISE_NOISE_SIGMAS`` standard deviations of it (estimated from the
  readings before, by second differences, which a smooth decay or creep does not enter), and
  never less than ``RISE_FLOOR_G``.  A larger jump is load put on the plate: a second pour.  A
  drift is slow too: 100 g/h moves the reading 0.014 g per 0.5 s reading.  Judged from the third
  reading of a relaxation on (the first two give the trend); a pour before it shows in the
  next step's height.
* **drift** (``balance_drift``): the balance's zero moving.  It shows as the slope of M_e over the
  late half of relaxations that could not relax (steps that timed out): by then a relaxation of
  the column (seconds) is over, and what still moves is the balance, or a creep slower than the
  whole timeout.  Reported in g/h with the steps it affected; it is a warning, not a failure,
  since the plate was zeroed bare before the fill and the rate tells how far later steps are off.
  A drift slower than the relaxation tolerance (``tolerance_g / window_s``, 18 g/h by default)
  lets the steps relax and is not seen this way, nor is a drift up while the column relaxes
  down: the two cancel in the slope.  So the drift is also measured where no column moves, on the
  bare plate just after its zero (``bare_plate_drift``: the least-squares slope of a few seconds
  of readings, reported when it is at least ``DRIFT_REPORT_G_PER_H`` and ``BARE_DRIFT_SIGMAS``
  standard errors): it affects every step's M_e.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["BARE_DRIFT_SIGMAS", "DRIFT_REPORT_G_PER_H", "HEIGHT_RISE_TOLERANCE_MM", "RISE_FLOOR_G",
           "RISE_NOISE_SIGMAS", "DriftReport", "MassRiseWatch", "StepTail", "balance_drift", "bare_plate_drift",
           "height_rise_problem", "late_slope_g_per_s", "mass_rise_problem"]

HEIGHT_RISE_TOLERANCE_MM = 0.2
RISE_FLOOR_G = 0.1  # 100 readability steps of a 1 mg balance; the M_e error bars of a light fill are larger
RISE_NOISE_SIGMAS = 8.0
# Drift worth a warning: over a 15-step fill of about 10 min, 2 g/h moves the last M_e by 0.3 g.
DRIFT_REPORT_G_PER_H = 2.0
BARE_DRIFT_SIGMAS = 4.0  # a bare-plate slope this many standard errors from zero is not noise
LATE_FRACTION = 0.5  # the part of a relaxation window the drift is measured on: its second half


def height_rise_problem(previous_mm: float | None, height_mm: float,
                        tolerance_mm: float = HEIGHT_RISE_TOLERANCE_MM) -> str | None:
    """Return why a height after taps cannot follow ``previous_mm`` (None when it can, or is the first)."""
    if previous_mm is None or height_mm <= previous_mm + tolerance_mm:
        return None
    return (f"the column height rose after taps, {previous_mm:.2f} -> {height_mm:.2f} mm "
            f"(+{height_mm - previous_mm:.2f} mm; taps only compact, tolerance {tolerance_mm:g} mm): "
            "grains were added or the column was poured again")


def _second_difference_g(a: float, b: float, c: float) -> float:
    return abs(c - 2.0 * b + a)


def _noise_sd_g(masses_g: Sequence[float]) -> float:
    """Reading noise (g) from second differences, median |d2| / (0.6745 sqrt 6): blind to a smooth decay."""
    d2 = sorted(_second_difference_g(a, b, c) for a, b, c in zip(masses_g, masses_g[1:], masses_g[2:], strict=False))
    return _noise_from_sorted(d2)


def _noise_from_sorted(d2: Sequence[float]) -> float:
    """``_noise_sd_g`` from the sorted |second differences|."""
    if not d2:
        return 0.0
    mid = len(d2) // 2
    median = d2[mid] if len(d2) % 2 else 0.5 * (d2[mid - 1] + d2[mid])
    return median / (0.6745 * math.sqrt(6.0))


def mass_rise_problem(masses_g: Sequence[float]) -> str | None:
    """Return why the readings of one relaxation (in order) show load put on the plate (None when they do not).

    The newest step ``m[-1] - m[-2]`` is judged against the trend before it: a rise beyond
    ``max(prev_step, 0)`` (the creep the taps started may still be rising, smoothly) by more than
    ``max(RISE_FLOOR_G, RISE_NOISE_SIGMAS x noise)``, the noise estimated from the readings before
    the newest (so that the jump being judged does not widen its own allowance).
    """
    if len(masses_g) < 3:  # no trend yet: the first step after a lowering may still carry the taps' creep
        return None
    return _rise_verdict(masses_g, _noise_sd_g(masses_g[:-1]))


def _rise_verdict(masses_g: Sequence[float], noise_sd_g: float) -> str | None:
    step = masses_g[-1] - masses_g[-2]
    trend = max(masses_g[-2] - masses_g[-3], 0.0)
    allowed = max(RISE_FLOOR_G, RISE_NOISE_SIGMAS * noise_sd_g)
    if step - trend <= allowed:
        return None
    return (f"M_e jumped from {masses_g[-2]:.3f} to {masses_g[-1]:.3f} g between two readings while relaxing "
            f"after the lowering (+{step:.3f} g, {step - trend:.3f} g beyond the trend before it; allowed "
            f"{allowed:.3f} g of noise): load was put on the plate, e.g. grains poured a second time")


class MassRiseWatch:
    """``mass_rise_problem`` fed one reading at a time, as a relaxation reads them.

    Each ``add`` returns what ``mass_rise_problem`` returns for the readings so far, but keeps
    the sorted |second differences| from one reading to the next (one insertion per reading)
    instead of sorting them all again: a relaxation of n readings costs O(n) comparisons per
    reading, not O(n log n) work with every list rebuilt.
    """

    def __init__(self) -> None:
        self.masses_g: list[float] = []
        self._d2: list[float] = []  # sorted |second differences| of the readings before the newest

    def add(self, mass_g: float) -> str | None:
        """Take the next reading; return why the readings show load put on the plate, or None."""
        m = self.masses_g
        m.append(mass_g)
        if len(m) < 3:
            return None
        why = _rise_verdict(m, _noise_from_sorted(self._d2))
        bisect.insort(self._d2, _second_difference_g(m[-3], m[-2], m[-1]))  # for judging the next reading
        return why


def late_slope_g_per_s(times_s: Sequence[float], masses_g: Sequence[float],
                       late_fraction: float = LATE_FRACTION) -> float | None:
    """Return the least-squares slope (g/s) of the last ``late_fraction`` of a relaxation (None if < 3 readings)."""
    if len(times_s) < 3:
        return None
    t_from = times_s[-1] - late_fraction * (times_s[-1] - times_s[0])
    pts = [(t, m) for t, m in zip(times_s, masses_g, strict=True) if t >= t_from]
    if len(pts) < 3:
        pts = list(zip(times_s[-3:], masses_g[-3:], strict=True))
    n = len(pts)
    mt, mm = sum(t for t, _ in pts) / n, sum(m for _, m in pts) / n
    stt = sum((t - mt) ** 2 for t, _ in pts)
    return 0.0 if stt == 0.0 else sum((t - mt) * (m - mm) for t, m in pts) / stt


@dataclass(frozen=True)
class StepTail:
    """The late part of one step's relaxation: its slope (g/s) and whether the step relaxed."""

    step_index: int
    slope_g_per_s: float
    relaxed: bool


@dataclass(frozen=True)
class DriftReport:
    """A balance drift: its rate (g/h), the steps it affected, and where it was measured.

    ``source`` is ``"relaxations"`` (the median late slope of the steps that timed out) or
    ``"bare plate"`` (the slope of the bare plate's readings after its zero: every step is affected).
    """

    rate_g_per_h: float
    steps: tuple[int, ...]
    source: str = "relaxations"

    def describe(self) -> str:
        """One sentence for the run's warnings."""
        listed = ", ".join(str(k) for k in self.steps) or "none yet"
        if self.source == "bare plate":
            return (f"balance drift {self.rate_g_per_h:+.1f} g/h measured on the bare plate after its zero, before "
                    f"the pour: it offsets the M_e of step(s) {listed} by the drift since the zero; check the "
                    "balance (temperature, draught, a plate touching) before trusting their M_e")
        return (f"balance drift {self.rate_g_per_h:+.1f} g/h (slope of M_e over the late half of the "
                f"relaxations) in step(s) {listed}, which timed out without relaxing: check the balance (temperature, "
                "draught, a plate touching) before trusting their M_e")


def balance_drift(tails: Sequence[StepTail], report_g_per_h: float = DRIFT_REPORT_G_PER_H) -> DriftReport | None:
    """Return the drift the relaxations show, or None.

    A step counts when it timed out and its late slope is at least ``report_g_per_h`` (a
    relaxation of the column still falling then would have to be slower than the whole
    timeout).  At least two such steps, all of one sign, make a drift; the rate is their median.
    """
    counted = [t for t in tails if abs(t.slope_g_per_s) * 3600.0 >= report_g_per_h and not t.relaxed]
    if len(counted) < 2:
        return None
    signs = {t.slope_g_per_s > 0.0 for t in counted}
    if len(signs) != 1:
        return None
    rates = sorted(t.slope_g_per_s * 3600.0 for t in counted)
    mid = len(rates) // 2
    median = rates[mid] if len(rates) % 2 else 0.5 * (rates[mid - 1] + rates[mid])
    return DriftReport(rate_g_per_h=median, steps=tuple(t.step_index for t in counted))


def bare_plate_drift(times_s: Sequence[float], masses_g: Sequence[float], report_g_per_h: float = DRIFT_REPORT_G_PER_H,
                     sigmas: float = BARE_DRIFT_SIGMAS) -> float | None:
    """Return the drift (g/h) the bare plate's readings show, or None when it is noise or below ``report_g_per_h``.

    The least-squares slope of M_e over time; its standard error from the residuals.  A slope
    counts when it is at least ``report_g_per_h`` and ``sigmas`` standard errors from zero.
    """
    n = len(times_s)
    if n < 4:
        return None
    mt, mm = sum(times_s) / n, sum(masses_g) / n
    stt = sum((t - mt) ** 2 for t in times_s)
    if stt == 0.0:
        return None
    slope = sum((t - mt) * (m - mm) for t, m in zip(times_s, masses_g, strict=True)) / stt
    residual = sum((m - mm - slope * (t - mt)) ** 2 for t, m in zip(times_s, masses_g, strict=True))
    se = math.sqrt(residual / (n - 2) / stt)
    rate_g_per_h = slope * 3600.0
    if abs(rate_g_per_h) < report_g_per_h or abs(slope) < sigmas * se:
        return None
    return rate_g_per_h
